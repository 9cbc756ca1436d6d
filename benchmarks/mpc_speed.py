"""Per-step time of the NMPC variants, split into its parts, and what the solver options do.

Run as ``python -m benchmarks.mpc_speed [--model M] [--json PATH]`` for the real-time
comparison: whole closed-loop episodes of ``mpc-learned-ipopt`` (IPOPT) and ``mpc-learned``
(real-time iteration) on the same first ``--scenarios`` (10) test-split scenarios, one variant
after the other in one process: the whole step's median / p95 / max, its preparation and
feedback phases, and the docking results (``--suboptimality`` adds the RTI step's cost
against IPOPT's on the same states).

``--parts [--sweep] [--jit]`` times the parts instead: each configuration runs closed-loop
episodes (``asv.sim.run_episode``, calm water) from the spawn of the first ``--scenarios``
test-split scenarios for ``--seconds`` each, so every solve is warm-started as in use, and
reports the median and 95th percentile (ms) of:

* ``features``: the feature maps (:func:`asv.features.feature_maps`);
* ``network``: the reward network;
* ``value``: the soft value ``V_K`` (:func:`mpc.controller.soft_value_last`);
* ``fit``: map normalisation and the two B-spline fits;
* ``solve``: the NLP solve;
* ``step``: the whole ``act`` call as the simulator times it (all of the above plus parameter
  assembly, warm start and bookkeeping);
* ``step_cpu``: the CPU time of the same call (process time): what the step costs when the
  machine is not shared; wall-clock figures above it mean other processes took the core.

PyTorch runs on one thread (``torch.set_num_threads(1)``); CasADi and IPOPT are
single-threaded. ``--sweep`` adds the option variants documented in docs/mpc.md (warm start,
barrier parameter, slack form, Hessian approximation, field size, value horizon, solvers);
``--jit`` adds a JIT-compiled variant (slow to build). Timings on a shared machine are noisy:
compare configurations from the same run, and read the load average printed with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PARTS = ("features", "network", "value", "fit", "solve", "step", "step_cpu")


@dataclass(frozen=True)
class Case:
    """One configuration to time: a variant and a change to its spec."""

    label: str
    variant: str
    change: Callable | None = None  # spec -> spec
    steps_factor: float = 1.0  # fraction of --seconds to run (slow solvers run shorter)


def _mpc(**changes):
    def apply(spec):
        mpc = spec.mpc
        solver = dataclasses.replace(mpc.solver, **changes.pop("solver", {}))
        cons = dataclasses.replace(mpc.constraints, **changes.pop("constraints", {}))
        return dataclasses.replace(
            spec, mpc=dataclasses.replace(mpc, solver=solver, constraints=cons, **changes)
        )

    return apply


def _drop(*names):
    def apply(spec):
        return dataclasses.replace(spec, terms=tuple(t for t in spec.terms if t.name not in names))

    return apply


def _both(*fns):
    def apply(spec):
        for f in fns:
            spec = f(spec)
        return spec

    return apply


BASE = [
    Case("mpc-handcrafted-ipopt", "mpc-handcrafted-ipopt"),
    Case("mpc-learned-ipopt", "mpc-learned-ipopt"),
    Case("mpc-learned-fast", "mpc-learned-fast"),  # compiles its NLP on the first run
]

SWEEP = [
    Case(
        "learned: cold start (no warm start)",
        "mpc-learned-ipopt",
        _mpc(solver={"warm_start": False}),
    ),
    Case("learned: warm start, mu_init 1e-2", "mpc-learned-ipopt", _mpc(solver={"mu_init": 1e-2})),
    Case(
        "learned: L1 slack with bound s >= 0",
        "mpc-learned-ipopt",
        _mpc(constraints={"slack_l1": 1e3}),
    ),
    Case("learned: hard collision", "mpc-learned-ipopt", _mpc(constraints={"collision": "hard"})),
    Case(
        "learned: no collision constraint",
        "mpc-learned-ipopt",
        _mpc(constraints={"collision": "off"}),
    ),
    Case("learned: n_boxes 3", "mpc-learned-ipopt", _mpc(constraints={"n_boxes": 3})),
    Case(
        "learned: limited-memory Hessian",
        "mpc-learned-ipopt",
        _mpc(solver={"hessian": "limited-memory"}),
        0.3,
    ),
    Case("learned: reward field 12 x 12", "mpc-learned-ipopt", _mpc(reward_field=(12, 12))),
    Case("learned: value horizon K = 30", "mpc-learned-ipopt", _mpc(value_horizon=30)),
    Case("learned: horizon N = 30", "mpc-learned-ipopt", _mpc(horizon=30)),
    Case(
        "learned: warm solves capped at 2 iterations",
        "mpc-learned-ipopt",
        _mpc(solver={"warm_max_iter": 2}),
    ),
    Case(
        "handcrafted: sqpmethod + qrqp",
        "mpc-handcrafted-ipopt",
        _mpc(solver={"name": "sqpmethod"}),
        0.1,
    ),
    Case(
        "handcrafted: fatrop (hard collision, no smoothness)",
        "mpc-handcrafted-ipopt",
        _both(
            _drop("smoothness"), _mpc(solver={"name": "fatrop"}, constraints={"collision": "hard"})
        ),
        0.3,
    ),
    Case(
        "handcrafted: ipopt (hard collision, no smoothness)",
        "mpc-handcrafted-ipopt",
        _both(_drop("smoothness"), _mpc(constraints={"collision": "hard"})),
    ),
]

JIT = [
    Case("handcrafted: jit", "mpc-handcrafted-ipopt", _mpc(solver={"jit": True})),
    Case("learned: jit", "mpc-learned-ipopt", _mpc(solver={"jit": True})),
]


def _stats(values: np.ndarray) -> dict[str, float]:
    if len(values) == 0:
        return {"median": float("nan"), "p95": float("nan")}
    return {"median": float(np.median(values)), "p95": float(np.percentile(values, 95))}


def run_case(case: Case, model: str, scenarios: list, seconds: float) -> dict:
    """Time one configuration over the scenarios; returns the figures."""
    from asv.sim import PlantConfig, run_episode  # noqa: PLC0415
    from mpc.controller import VARIANTS, make_controller  # noqa: PLC0415

    spec = VARIANTS[case.variant]
    if case.change is not None:
        spec = case.change(spec)
    t0 = time.perf_counter()
    ctl = make_controller(spec, model=model)
    build_s = time.perf_counter() - t0
    parts: dict[str, list] = {p: [] for p in PARTS}
    iters, failures, max_iter, outcomes = [], 0, 0, []
    plant = PlantConfig(max_time=max(0.5, seconds * case.steps_factor))
    for scenario in scenarios:
        ep = run_episode(scenario, ctl, plant)
        d = ep.diagnostics
        for p in PARTS:
            if p != "step":
                parts[p].extend(d.get(f"{p}_ms", []))
        parts["step"].extend(1e3 * ep.step_seconds)
        iters.extend(d.get("iterations", []))
        failures += ctl.failures
        max_iter += int(np.sum(d.get("status", np.zeros(0)) == 1))
        outcomes.append(ep.outcome)
    cfg = spec.mpc
    return {
        "label": case.label,
        "variant": case.variant,
        "build_s": build_s,
        "steps": len(parts["step"]),
        "ms": {p: _stats(np.asarray(v, float)) for p, v in parts.items()},
        "iterations_median": float(np.median(iters)) if iters else float("nan"),
        "solver_failures": failures,
        "max_iter_steps": max_iter,
        "outcomes": outcomes,
        "horizon": cfg.horizon,
        "dt": cfg.dt,
        "integrator": f"RK4, {cfg.substeps} substep(s) per step",
        "solver": dataclasses.asdict(cfg.solver),
        "constraints": dataclasses.asdict(cfg.constraints),
        "reward_field": list(cfg.reward_field),
        "value_field": list(cfg.value_field),
        "value_horizon": cfg.value_horizon,
        "n_variables": ctl.nlp.layout.size,
        "n_constraints": len(ctl.nlp.lbg),
    }


MAX_SCENARIOS = 1000  # test-split scenarios a run may ask for

RT_PARTS = (
    "step", "step_cpu", "prep", "feedback", "solve", "features", "network", "value", "fit"
)  # fmt: skip


def _pct(values) -> dict[str, float]:
    v = np.asarray(values, float)
    if v.size == 0:
        return {"median": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(np.max(v)),
    }


def run_realtime(
    variant: str, model: str, scenarios: list, disturbance: str = "calm", traffic: int = 0
) -> dict:
    """Whole closed-loop episodes of one variant: step time split, outcomes, times to dock.
    ``traffic`` vessels are drawn into each scenario (:func:`asv.traffic_draw.with_traffic`)."""
    from asv.sim import Disturbance, PlantConfig, run_episode  # noqa: PLC0415
    from asv.traffic_draw import with_traffic  # noqa: PLC0415
    from mpc.controller import make_controller  # noqa: PLC0415

    t0 = time.perf_counter()
    ctl = make_controller(variant, model=model)
    build_s = time.perf_counter() - t0
    parts: dict[str, list] = {p: [] for p in RT_PARTS}
    later: list[float] = []  # every step but each episode's first (a cold IPOPT solve)
    episodes = []
    for scenario in scenarios:
        scenario = with_traffic(scenario, traffic) if traffic else scenario
        plant = PlantConfig(disturbance=Disturbance.named(disturbance, seed=scenario.seed))
        ep = run_episode(scenario, ctl, plant)
        d = ep.diagnostics
        parts["step"].extend(1e3 * ep.step_seconds)
        later.extend(1e3 * ep.step_seconds[1:])
        later.extend(1e3 * ep.step_seconds[1:])
        for p in RT_PARTS[1:]:
            parts[p].extend(d.get(f"{p}_ms", []))
        episodes.append(
            {
                "seed": scenario.seed,
                "outcome": ep.outcome,
                "time_s": ep.duration,
                "rti_steps": int(np.sum(d.get("rti", np.zeros(0)))),
                "steps": len(ep.step_seconds),
                "ipopt_fallbacks": int(d["ipopt_fallbacks"][-1]) if "ipopt_fallbacks" in d else 0,
                "solver_failures": int(ctl.failures),
            }
        )
    docked = [e["time_s"] for e in episodes if e["outcome"] == "docked"]
    return {
        "variant": variant,
        "disturbance": disturbance,
        "traffic": traffic,
        "build_s": build_s,
        "ms": {p: _pct(v) for p, v in parts.items()},
        "max_after_first_ms": float(np.max(later, initial=0.0)),
        "episodes": episodes,
        "docked": len(docked),
        "collisions": sum(e["outcome"] == "collision" for e in episodes),
        "median_time_to_dock_s": float(np.median(docked)) if docked else float("nan"),
    }


def suboptimality(model: str, scenarios: list, every: int = 5) -> dict:
    """The RTI step's cost against IPOPT's on the same OCP, start, parameters and bounds,
    at every ``every``-th RTI step of closed-loop episodes of ``mpc-learned``."""
    from asv.sim import run_episode  # noqa: PLC0415
    from mpc.controller import make_controller  # noqa: PLC0415

    ctl = make_controller("mpc-learned", model=model)
    ctl.strategy.reference_every = every  # the RTI strategy logs IPOPT beside it
    log = []
    for scenario in scenarios:
        run_episode(scenario, ctl)
        log.extend(ctl.strategy.reference_log)
    rti = np.array([r["rti_cost"] for r in log])
    ref = np.array([r["ipopt_cost"] for r in log])
    # Relative to the cost's own scale at that state (costs cross zero: the learned terms).
    gap = (rti - ref) / np.maximum(np.abs(ref), 1.0)
    return {
        "states": len(log),
        "cost_gap": _pct(gap),
        "rti_below_ipopt": int(np.sum(rti < ref - 1e-9)),
        "u0_diff_ratio": _pct([r["u0_diff"] for r in log]),
    }


def realtime_table(results: list[dict]) -> str:
    """Markdown: step time split (median / p95 / max, ms) and docking per variant."""
    head = (
        "| variant | disturbance | traffic | whole step | step CPU | preparation | feedback |"
        " solve/QP | max after the first step | docked | collisions | median time to dock s |"
        " RTI steps | IPOPT fallbacks |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for r in results:
        cells = []
        for p in ("step", "step_cpu", "prep", "feedback", "solve"):
            s = r["ms"][p]
            cells.append(
                "-"
                if not s["median"] > 0
                else f"{s['median']:.2f} / {s['p95']:.2f} / {s['max']:.1f}"
            )
        eps = r["episodes"]
        rti = sum(e["rti_steps"] for e in eps)
        total = sum(e["steps"] for e in eps)
        rows.append(
            f"| {r['variant']} | {r['disturbance']} | {r.get('traffic', 0)} | "
            + " | ".join(cells)
            + f" | {r.get('max_after_first_ms', float('nan')):.1f} | "
            f"{r['docked']} / {len(eps)} | {r['collisions']} | "
            f"{r['median_time_to_dock_s']:.1f} | {rti} / {total} | "
            f"{sum(e['ipopt_fallbacks'] for e in eps)} |"
        )
    return "\n".join(rows)


def traffic_ratios(results: list[dict]) -> dict[str, float]:
    """Per variant, the median whole step with traffic over the median without."""
    steps = {(r["variant"], bool(r.get("traffic"))): r["ms"]["step"]["median"] for r in results}
    busy = [v for v, with_traffic in steps if with_traffic and (v, False) in steps]
    return {v: steps[v, True] / steps[v, False] for v in busy}


def table(results: list[dict]) -> str:
    """A Markdown table of the results (median / p95 in ms)."""
    head = (
        "| configuration | features | network | value | fit | solve | whole step | step CPU |"
        " iters | failures | build s |\n|---|---|---|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for r in results:
        cells = []
        for p in PARTS:
            s = r["ms"][p]
            cells.append("-" if not s["median"] > 0 else f"{s['median']:.1f} / {s['p95']:.1f}")
        rows.append(
            f"| {r['label']} | " + " | ".join(cells) + f" | {r['iterations_median']:.0f} | "
            f"{r['solver_failures']} | {r['build_s']:.1f} |"
        )
    return "\n".join(rows)


def _write_json(path: str | None, payload: dict) -> None:
    """The results as JSON at ``path`` (its folder made); nothing for None."""
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(payload, indent=2, default=str) + "\n")


def _realtime(args: argparse.Namespace, machine: dict) -> int:
    """The default run: IPOPT against the real-time variant on the same scenarios."""
    from asv.dataset import scenario_seed  # noqa: PLC0415
    from asv.harbour import make_scenario  # noqa: PLC0415

    n = args.scenarios or 10
    scenarios = [make_scenario(scenario_seed(0, "test", i)) for i in range(n)]
    results = []
    # With --traffic, each variant runs without and with traffic, one after the other, so
    # that the ratio of their step times comes from the same process and the same load.
    levels = (0, args.traffic) if args.traffic else (0,)
    for variant, traffic in ((v, n) for v in args.variants.split(",") for n in levels):
        r = run_realtime(variant, args.model, scenarios, args.disturbance, traffic)
        results.append(r)
        s = r["ms"]
        print(
            f"{variant} (traffic {traffic}): step {s['step']['median']:.2f} / "
            f"{s['step']['p95']:.2f} / "
            f"{s['step']['max']:.1f} ms (CPU {s['step_cpu']['median']:.2f} / "
            f"{s['step_cpu']['p95']:.2f} / {s['step_cpu']['max']:.1f}), "
            f"docked {r['docked']} / {n}, median time to dock "
            f"{r['median_time_to_dock_s']:.1f} s, times "
            f"{[round(e['time_s'], 1) for e in r['episodes']]}",
            flush=True,
        )
    payload = {"machine": machine, "args": vars(args), "realtime": results}
    if args.traffic:
        payload["traffic_step_ratio"] = ratios = traffic_ratios(results)
        for variant, ratio in ratios.items():
            print(f"{variant}: step with traffic / without, medians: {ratio:.2f}")
    if args.suboptimality:
        payload["suboptimality"] = sub = suboptimality(args.model, scenarios)
        print(f"RTI against IPOPT on {sub['states']} states: {sub}")
    machine["load_average_end"] = list(os.getloadavg())
    print()
    print(realtime_table(results))
    print(f"\nmachine: {machine}")
    _write_json(args.json, payload)
    return 0


def _parts(args: argparse.Namespace, machine: dict) -> int:
    """``--parts`` / ``--sweep`` / ``--jit``: the step split into its parts, per case."""
    from asv.dataset import scenario_seed  # noqa: PLC0415
    from asv.harbour import make_scenario  # noqa: PLC0415

    scenarios = [make_scenario(scenario_seed(0, "test", i)) for i in range(args.scenarios or 2)]
    cases = BASE + (SWEEP if args.sweep else []) + (JIT if args.jit else [])
    if args.only:
        cases = [c for c in cases if args.only in c.label]
    results = []
    for case in cases:
        r = run_case(case, args.model, scenarios, args.seconds)
        results.append(r)
        s = r["ms"]
        print(
            f"{r['label']}: step {s['step']['median']:.1f} / {s['step']['p95']:.1f} ms, "
            f"solve {s['solve']['median']:.1f} / {s['solve']['p95']:.1f} ms, "
            f"{r['iterations_median']:.0f} iterations, {r['solver_failures']} failures",
            flush=True,
        )
    print()
    print(table(results))
    print(f"\nmachine: {machine}")
    _write_json(args.json, {"machine": machine, "args": vars(args), "results": results})
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--model", default="default", help="reward model: default, handcrafted, random or a path"
    )
    parser.add_argument(
        "--scenarios",
        type=int,
        default=None,
        help="test-split scenarios (default: 10 for the real-time comparison, 2 for --parts)",
    )
    parser.add_argument(
        "--parts",
        action="store_true",
        help="time the parts of mpc-handcrafted-ipopt, mpc-learned-ipopt and mpc-learned-fast over "
        "--seconds of closed loop (instead of the real-time comparison)",
    )
    parser.add_argument(
        "--variants",
        default="mpc-learned-ipopt,mpc-learned",
        help="real-time comparison: the variants, comma-separated",
    )
    parser.add_argument(
        "--disturbance", default="calm", help="real-time comparison: calm, current or gusts"
    )
    parser.add_argument(
        "--traffic",
        type=int,
        default=0,
        help="real-time comparison: also run every variant with this many drawn traffic "
        "vessels (0-3) and print the ratio of the step medians",
    )
    parser.add_argument(
        "--suboptimality",
        action="store_true",
        help="also compare RTI steps with IPOPT on the same states (untimed)",
    )
    parser.add_argument("--seconds", type=float, default=12.0, help="simulated s per episode")
    parser.add_argument("--sweep", action="store_true", help="also time the option variants")
    parser.add_argument("--jit", action="store_true", help="also time JIT-compiled variants")
    parser.add_argument("--only", help="run only cases whose label contains this text")
    parser.add_argument("--json", help="write the results here")
    args = parser.parse_args(argv)
    from asv.errors import ConfigurationError  # noqa: PLC0415
    from asv.traffic import drawn_count  # noqa: PLC0415
    from mpc.config import load_spec  # noqa: PLC0415
    from mpc.registry import VARIANTS  # noqa: PLC0415

    if args.scenarios is not None and not 1 <= args.scenarios <= MAX_SCENARIOS:
        parser.error(f"--scenarios must be an integer in 1..{MAX_SCENARIOS}, got {args.scenarios}")
    try:
        drawn_count(args.traffic, "--traffic")
        for name in args.variants.split(","):  # before any episode: a bad name costs nothing
            if name not in VARIANTS:
                load_spec(name)
    except ConfigurationError as exc:
        parser.error(str(exc))

    import casadi  # noqa: PLC0415
    import torch  # noqa: PLC0415

    torch.set_num_threads(1)
    machine = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "torch_threads": torch.get_num_threads(),
        "casadi": casadi.__version__,
        "torch": torch.__version__,
    }
    return (
        _parts(args, machine) if args.parts or args.sweep or args.jit else _realtime(args, machine)
    )


if __name__ == "__main__":
    raise SystemExit(main())
