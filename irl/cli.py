"""``asvdock train``, ``train-route``, ``evaluate`` and ``reward-figure``."""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

from asv.cli import (
    check_figure_file,
    check_json_option,
    check_output_file,
    cpus_arg,
    int_range,
    positive_float,
    positive_int,
    seed_arg,
    write_json,
)
from asv.errors import ConfigurationError

# Limits of this module's numbers (besides asv.cli's), listed in the README's "Bad input".
MAX_ROLLOUTS = 1000
"""Largest ``evaluate --rollouts``: the rollouts of a batch are one (batch, rollouts, steps, 2)
tensor, some 40 MB at this limit."""
MAX_STATE_POSITION_M = 10_000.0
"""Largest ``|x|``, ``|y|`` of ``reward-figure --state``, m: 10 km, wider than any harbour."""
MAX_STATE_HEADING_RAD = 1000.0
"""Largest ``|psi|`` of ``--state``, rad (it is wrapped to (-pi, pi])."""
MAX_STATE_SPEED = 10.0
"""Largest ``|u|``, ``|v|`` (m/s) and ``|r|`` (rad/s) of ``--state``: ten times the vessel's
top speed."""


def register(sub) -> None:
    """Declare the irl subcommands (train, evaluate, reward-figure, ...).

    Length: one ``add_argument`` per option of each command, in the order ``--help`` prints
    them; split up, a command's options would be read in several places.
    """
    tr = sub.add_parser("train", help="train a reward network by MEDIRL on a dataset")
    tr.add_argument("--data", required=True, help="dataset directory (asvdock generate)")
    tr.add_argument("--out", required=True, help="checkpoint file to write (.pt)")
    # No `choices`: listing them would import torch just to parse; NetworkConfig rejects an
    # unknown name with the list of known ones.
    tr.add_argument(
        "--variant", default="two-stage", help="two-stage, env-only, one-stage or linear"
    )
    tr.add_argument("--epochs", type=positive_int, default=None, help="default: TrainConfig's")
    tr.add_argument(
        "--demos",
        type=positive_int,
        default=None,
        help="train on the first N training demonstrations only (default: all)",
    )
    tr.add_argument(
        "--kinematic-frame",
        default="world",
        help="velocity channels as the network sees them: world, goal or speed",
    )
    tr.add_argument(
        "--rotate-velocity-p",
        type=_probability,
        default=0.0,
        help="probability that a training sample's velocity is rotated by a random angle",
    )
    tr.add_argument(
        "--drop-kinematics-p",
        type=_probability,
        default=0.0,
        help="probability that a training sample's velocity and yaw rate are set to zero",
    )
    tr.add_argument(
        "--drop-env-p",
        type=_probability,
        default=None,
        help="probability that a training sample's environment channels are blanked "
        "(Zhang's augmentation; default: TrainConfig's)",
    )
    tr.add_argument(
        "--traffic-channels",
        action="store_true",
        help="also read the predicted traffic occupancy (now, +2 s, +4 s; docs/traffic.md)",
    )
    tr.add_argument("--seed", type=seed_arg, default=0)
    tr.add_argument("--threads", type=cpus_arg("--threads"), default=2, help="torch CPU threads")
    tr.add_argument("--json", help="write the training summary here")
    tr.add_argument("--no-progress", action="store_true")
    tr.set_defaults(func=_train)

    rt = sub.add_parser(
        "train-route",
        help="learn a route cost over the whole basin by MaxEnt IRL (irl.route; the NMPC's "
        "cost_to_go learned_route)",
    )
    rt.add_argument("--data", required=True, help="dataset directory (asvdock generate)")
    rt.add_argument("--out", required=True, help="route model file to write (.json)")
    rt.add_argument(
        "--resolution", type=positive_float, default=0.5, help="basin lattice, m (0.2 to 1)"
    )
    rt.add_argument("--l2", type=_l2_arg, default=1e-2, help="L2 weight on the features' weights")
    rt.add_argument(
        "--demos", type=positive_int, default=None, help="the first N training demonstrations"
    )
    rt.add_argument("--json", help="write the training report here")
    rt.set_defaults(func=_train_route)

    ev = sub.add_parser("evaluate", help="NLL and Hausdorff distances on the test split")
    ev.add_argument("--data", required=True, help="dataset directory")
    ev.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    ev.add_argument(
        "--baselines",
        default="",
        help="comma-separated NAME=CHECKPOINT pairs of other trained models (ablations)",
    )
    ev.add_argument(
        "--family",
        default=None,
        choices=("paper", "varied"),
        help="score only the test demonstrations of this harbour family (a mixed dataset's "
        "half; default: all)",
    )
    ev.add_argument(
        "--rollouts",
        type=int_range(1, MAX_ROLLOUTS),
        default=20,
        help=f"policy rollouts per sample (at most {MAX_ROLLOUTS})",
    )
    ev.add_argument("--seed", type=seed_arg, default=0, help="seed of the validation split")
    ev.add_argument("--threads", type=cpus_arg("--threads"), default=2, help="torch CPU threads")
    ev.add_argument("--json", help="write the table here")
    ev.set_defaults(func=_evaluate)

    fig = sub.add_parser(
        "reward-figure", help="environment map, reward map and SVF for chosen states"
    )
    fig.add_argument(
        "--seed", type=seed_arg, default=None, help="scenario seed (default: a preset)"
    )
    fig.add_argument(
        "--family",
        default="paper",
        choices=("paper", "varied"),
        help="harbour family of the scenario (default: paper; varied's preset seed has a "
        "shortest path that bends round clutter)",
    )
    fig.add_argument(
        "--route",
        default=None,
        help="a route model (route-rules, route-expert or a file): add a row over the whole "
        "basin with its cost, route and pace, and the harbour rules' lanes and slow zones",
    )
    fig.add_argument(
        "--case",
        default="all",
        choices=("front", "between", "inside", "bend", "all"),
        help="state in front of the free goal bay, between an occupied and a free bay, "
        "inside the bay, before the shortest path's first bend round clutter, or all of the "
        "family's (paper: front, between, inside; varied: bend, front, inside)",
    )
    fig.add_argument(
        "--state",
        type=_state_arg,
        default=None,
        help="x,y,psi[,u,v,r] instead of a case (m, rad, m/s, rad/s; |x|, |y| <= "
        f"{MAX_STATE_POSITION_M:g} m, |psi| <= {MAX_STATE_HEADING_RAD:g} rad, |u|, |v|, |r| <= "
        f"{MAX_STATE_SPEED:g})",
    )
    fig.add_argument("--model", default=None, help="checkpoint (default: the shipped model)")
    fig.add_argument("--out", required=True, help="figure file (.png, .pdf, .svg ...)")
    fig.add_argument("--json", help="write a summary here")
    fig.set_defaults(func=_figure)


def _train(args: argparse.Namespace) -> int:
    check_output_file(args.out, "--out")
    check_json_option(args.json)
    import torch

    from asv.dataset import load, load_manifest
    from asv.features import N_ENV_CHANNELS, TRAFFIC_CHANNEL_NAMES
    from irl.model import save_checkpoint
    from irl.samples import samples_from_demos
    from irl.train import TrainConfig, split_by_demo, train

    torch.set_num_threads(args.threads)
    base = TrainConfig()
    n_env = N_ENV_CHANNELS + (len(TRAFFIC_CHANNEL_NAMES) if args.traffic_channels else 0)
    config = dataclasses.replace(
        base,
        network=dataclasses.replace(base.network, variant=args.variant, n_env_channels=n_env),
        traffic_channels=args.traffic_channels,
        epochs=base.epochs if args.epochs is None else args.epochs,
        seed=args.seed,
        kinematic_frame=args.kinematic_frame,
        rotate_velocity_p=args.rotate_velocity_p,
        drop_kinematics_p=args.drop_kinematics_p,
        drop_env_p=base.drop_env_p if args.drop_env_p is None else args.drop_env_p,
    )
    manifest = load_manifest(args.data)
    t0 = time.perf_counter()
    demos = load(args.data, "train")
    samples = samples_from_demos(
        demos[: args.demos], config.grid, config.samples, config.traffic_channels
    )
    fit, val = split_by_demo(samples, config.val_fraction, config.seed)
    feature_s = time.perf_counter() - t0
    model, info = train(fit, val, config, progress=not args.no_progress)
    info.update(
        {
            "dataset": str(args.data),
            "dataset_seed": manifest["seed"],
            "feature_seconds": feature_s,
            "total_seconds": time.perf_counter() - t0,
            "command": _train_command(args),
        }
    )
    model.info = info
    save_checkpoint(args.out, model)
    print(
        f"{args.variant}: best validation NLL/step {info['best_val_nll']:.4f} "
        f"({len(fit)} fit, {len(val)} validation samples) in {info['total_seconds']:.0f} s "
        f"-> {args.out}"
    )
    write_json(
        args.json, {k: v for k, v in info.items() if k != "history"} | {"history": info["history"]}
    )
    return 0


def _l2_arg(text: str) -> float:
    value = float(text) if text.strip() else math.nan
    if not (math.isfinite(value) and 0.0 <= value <= 100.0):
        raise argparse.ArgumentTypeError(f"must be a number from 0 to 100, got {text!r}")
    return value


def _train_route(args: argparse.Namespace) -> int:
    check_output_file(args.out, "--out")
    check_json_option(args.json)
    from asv.dataset import load, load_manifest
    from irl.route import (
        RESOLUTION_RANGE,
        RouteTrainConfig,
        describe,
        fit_pace,
        route_nll,
        save_route,
    )
    from irl.route import train_route as fit_route

    lo, hi = RESOLUTION_RANGE
    if not lo <= args.resolution <= hi:
        raise ConfigurationError(f"--resolution must be from {lo} to {hi} m, got {args.resolution}")
    manifest = load_manifest(args.data)
    t0 = time.perf_counter()
    train = load(args.data, "train")[: args.demos]
    model, report = fit_route(train, RouteTrainConfig(resolution=args.resolution, l2=args.l2))
    pace, pace_report = fit_pace([d for d in train if d.outcome == "docked"])
    report["pace"] = pace_report
    report.update(
        {
            "dataset": str(args.data),
            "dataset_seed": manifest["seed"],
            "expert": manifest.get("expert", "expert"),
            "family": manifest.get("family"),
            "train_seconds": round(time.perf_counter() - t0, 1),
        }
    )
    test = load(args.data, "test")
    if test:
        nll, used, left_out = route_nll(model, test)
        report.update(
            {"test_nll_per_demo": round(nll, 4), "test_used": used, "test_left_out": left_out}
        )
    model = dataclasses.replace(model, trained_on=dict(report), pace=pace)
    save_route(model, args.out)
    print(
        f"route: NLL/demo {report['nll_per_demo']:.3f} on {report['used']} training "
        f"demonstrations ({report['left_out']} left out)"
        + (f", {report['test_nll_per_demo']:.3f} on {report['test_used']} test" if test else "")
        + f", {report['iterations']} L-BFGS iterations in {report['train_seconds']:.0f} s "
        f"-> {args.out}\n{describe(model)}"
    )
    write_json(args.json, report)
    return 0


def _state_arg(text: str) -> str:
    """argparse type of ``--state``: 3 or 6 finite numbers within the limits above (the text
    itself is handed on to :func:`irl.figures.parse_state`)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (3, 6) or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(
            f"wants 3 or 6 finite numbers x,y,psi[,u,v,r] (m, rad, m/s, rad/s), got {text[:60]!r}"
        )
    limits = (MAX_STATE_POSITION_M,) * 2 + (MAX_STATE_HEADING_RAD,) + (MAX_STATE_SPEED,) * 3
    for name, value, limit in zip("x y psi u v r".split(), values, limits, strict=False):
        if abs(value) > limit:
            raise argparse.ArgumentTypeError(f"{name} = {value:g}: |{name}| must be <= {limit:g}")
    return text


def _probability(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a probability in [0, 1], got {text!r}"
        ) from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a probability in [0, 1], got {text!r}")
    return value


def _train_command(args: argparse.Namespace) -> str:
    """The command line that reproduces a training run, defaults left out."""
    parts = [f"asvdock train --data DATA --out {args.out} --variant {args.variant}"]
    parts.append(f"--seed {args.seed}")
    if args.epochs is not None:
        parts.append(f"--epochs {args.epochs}")
    if args.demos is not None:
        parts.append(f"--demos {args.demos}")
    if args.kinematic_frame != "world":
        parts.append(f"--kinematic-frame {args.kinematic_frame}")
    if args.rotate_velocity_p:
        parts.append(f"--rotate-velocity-p {args.rotate_velocity_p:g}")
    if args.drop_kinematics_p:
        parts.append(f"--drop-kinematics-p {args.drop_kinematics_p:g}")
    if args.drop_env_p is not None:
        parts.append(f"--drop-env-p {args.drop_env_p:g}")
    if args.traffic_channels:
        parts.append("--traffic-channels")
    return " ".join(parts)


def _parse_baselines(text: str) -> dict[str, str]:
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        if "=" not in item:
            raise ConfigurationError(f"--baselines wants NAME=CHECKPOINT pairs, got {item!r}")
        name, path = item.split("=", 1)
        out[name] = path
    return out


def _evaluate(args: argparse.Namespace) -> int:
    check_json_option(args.json)
    baselines = _parse_baselines(args.baselines)
    import torch

    from asv.dataset import load
    from irl.counterfactual import evaluate_counterfactual
    from irl.model import load_model
    from irl.samples import samples_from_demos
    from irl.train import (
        SCORES,
        EvalConfig,
        TrainConfig,
        sample_scores,
        score_means,
        split_by_demo,
        tune_handcrafted,
    )

    torch.set_num_threads(args.threads)
    train_demos = load(args.data, "train")
    test_demos = load(args.data, "test")
    if args.family is not None:
        test_demos = [d for d in test_demos if d.scenario.family == args.family]
        if not test_demos:
            raise ConfigurationError(
                f"{args.data}: no {args.family} demonstrations in the test split"
            )
    main = load_model(args.model)
    # Named after its architecture: a checkpoint of any variant can be the reference.
    models = {f"{main.network.config.variant} (this model)": main}
    for name, path in baselines.items():
        models[name] = load_model(path, grid=main.grid)
    cfg = TrainConfig(seed=args.seed)
    # The hand-crafted baseline picks its weights on the same validation demonstrations the
    # learned models were selected on: never on the test split.
    traffic = main.traffic_channels  # every other model reads the first nine channels
    train_samples = samples_from_demos(train_demos, main.grid, cfg.samples, traffic)
    _, val = split_by_demo(train_samples, cfg.val_fraction, cfg.seed)
    handcrafted, tuning = tune_handcrafted(val, main.grid, main.horizon, main.discount)
    models["hand-crafted"] = handcrafted
    test = samples_from_demos(test_demos, main.grid, cfg.samples, traffic)
    table, scores = {}, {}
    for name, model in models.items():
        scores[name] = sample_scores(model, test, EvalConfig(rollouts=args.rollouts))
        table[name] = score_means(scores[name])
        table[name]["counterfactual"] = evaluate_counterfactual(model, test)
    # Each other model against this one, paired on the same samples; the interval resamples
    # whole test demonstrations (their samples are correlated).
    main_name = next(iter(models))
    for name in list(models)[1:]:
        table[name]["difference_from_this_model"] = {
            s: _difference(scores[name][s], scores[main_name][s], test.demo_index) for s in SCORES
        }
    rules = _print_evaluation(table, test_demos)
    write_json(
        args.json,
        {
            "table": table,
            "handcrafted_weights": dataclasses.asdict(handcrafted.weights),
            "handcrafted_tuning": tuning,
            "family": args.family,
            "n_test_demonstrations": len(test_demos),
            "n_test_samples": len(test),
            "rollouts": args.rollouts,
            "demonstration_rules": rules,
        },
    )
    return 0


def _print_evaluation(table: dict, test_demos: list) -> dict:
    """Print ``asvdock evaluate``'s tables; returns how the test demonstrations keep the
    harbour rules (:mod:`asv.metrics`), which the data carries."""
    from asv.metrics import rule_metrics, rule_summary

    print(f"{'model':24s} {'NLL/step':>9s} {'Hausdorff m':>12s} {'mod. Hausdorff m':>17s}")
    for name, row in table.items():
        print(
            f"{name:24s} {row['nll_per_step']:9.4f} {row['hausdorff_m']:12.3f} "
            f"{row['modified_hausdorff_m']:17.3f}"
        )
    print(_counterfactual_table(table))
    print(_difference_table(table))
    rules = rule_summary(rule_metrics(d.scenario, d.t, d.eta) for d in test_demos)
    print(
        "test demonstrations' harbour rules: "
        + ", ".join(f"{k} {'-' if v is None else f'{v:.3f}'}" for k, v in rules.items())
    )
    return rules


def _difference(other, this, demo_index) -> dict[str, float | None]:
    """Mean paired difference and its interval; no interval from a single demonstration."""
    import numpy as np

    from irl.metrics import paired_difference

    if len(np.unique(demo_index)) < 2:
        return {"mean": float(np.mean(other - this)), "low": None, "high": None}
    mean, low, high = paired_difference(other, this, demo_index)
    return {"mean": mean, "low": low, "high": high}


def _difference_table(table: dict) -> str:
    """The paired differences as text: NLL and modified Hausdorff, mean (low .. high)."""
    lines = [
        "difference from this model (other minus this; 95 % bootstrap interval over the test "
        "demonstrations):",
        f"{'model':24s} {'NLL/step':>26s} {'mod. Hausdorff m':>26s}",
    ]
    for name, row in table.items():
        diff = row.get("difference_from_this_model")
        if diff is None:
            continue
        cells = [
            f"{d['mean']:+.3f} "
            + ("(no interval)" if d["low"] is None else f"({d['low']:+.3f} .. {d['high']:+.3f})")
            for d in (diff["nll_per_step"], diff["modified_hausdorff_m"])
        ]
        lines.append(f"{name:24s} {cells[0]:>26s} {cells[1]:>26s}")
    return "\n".join(lines)


def _counterfactual_table(table: dict) -> str:
    """The counterfactual turns as text: median / 90th percentile (deg) per velocity rotation."""
    first = next(iter(table.values()))["counterfactual"]
    rotations = list(first["rotations"])
    lines = [
        f"counterfactual turn from the expert's direction, median / p90 deg, on "
        f"{first['n_samples']} test states under way (velocity rotated by):",
        f"{'model':24s} " + " ".join(f"{r + ' deg':>13s}" for r in rotations),
    ]
    for name, row in table.items():
        cells = row["counterfactual"]["rotations"]
        lines.append(
            f"{name:24s} "
            + " ".join(
                f"{cells[r]['median_deg']:6.1f}/{cells[r]['p90_deg']:6.1f}" for r in rotations
            )
        )
    return "\n".join(lines)


def _figure(args: argparse.Namespace) -> int:
    check_figure_file(args.out)
    check_json_option(args.json)
    from irl.figures import parse_state, reward_figure

    if args.route is not None:
        from irl.route import load_route

        load_route(args.route)  # a bad route file fails before the network runs

    state = None if args.state is None else parse_state(args.state)
    summary = reward_figure(
        args.out,
        seed=args.seed,
        case=args.case,
        state=state,
        model_path=args.model,
        family=args.family,
        route=args.route,
    )
    print(f"wrote {args.out}")
    write_json(args.json, summary)
    return 0
