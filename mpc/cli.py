"""``asvdock dock``: one closed-loop docking episode with any registered controller.

::

    asvdock dock --seed S --controller NAME [--family paper|varied | --harbour FILE]
                 [--model M] [--max-time S] [--out DIR] [--json PATH]

``NAME`` is a registered controller (``mpc-learned``, ``mpc-handcrafted``, ``expert``, ...) or
the path of a ``.toml``/``.yaml`` NMPC config (see :mod:`mpc.config`). ``--index I`` instead of
``--seed`` takes scenario ``I`` of a dataset split (``--split``, default ``test``; dataset seed
``--dataset-seed``, default 0). ``--family`` (default ``paper``) or ``--harbour FILE`` (a TOML
harbour, :mod:`asv.harbour_file`) say where the scenario comes from, as in ``asvdock bench``:
scenario ``scenario_for(family, seed, index, harbour)`` (:mod:`asv.families`), the vessel
starting at its spawn pose and ``spawn_velocity``. ``--max-time`` defaults to the family's
time limit (:func:`asv.families.episode_time_limit`: 150 s for the paper family, 300 s
otherwise). The figure (``DIR/dock_<controller>_<seed>.png``, ``dock_<controller>_<family>_
<seed>.png`` outside the paper family) shows the trajectory over the harbour with the reward
map at a few instants; the JSON summary has these keys (SI units; ``null`` where undefined):

``outcome``, ``docked``, ``time_to_dock_s`` (null unless docked), ``duration_s``,
``final_pos_err_m``, ``final_heading_err_deg``, ``final_speed_mps``, ``energy`` (integral of
``|tau|^2 dt`` of the applied force, N^2 s), ``steps``, ``solver_failures`` (steps whose
diagnostics flag a failed solve), ``max_iter_steps``, ``fallback_plan_steps``,
``fallback_brake_steps``, ``step_ms_median``, ``step_ms_p95``, ``step_ms_max`` (wall time of
the whole ``act`` call: features, network, soft value, field fit, solve), ``solve_ms_median``,
``solve_ms_p95``, ``solve_ms_max`` (the controller's reported ``solve_ms``, the optimiser
alone; the ``act`` time for a controller that reports none), ``parts_ms_median`` (per part),
``min_clearance_m``, ``max_abs_tau`` (3,) and ``tau_limits_ok`` (of the COMMANDED force,
before the plant saturates it: false when the controller asked for more than the thrusters
give), ``slack_max_m``, ``controller``, ``seed`` (the scenario seed), ``family`` (the
scenario's family, or the user's harbour's name), ``max_time_s``, ``goal_bay``, ``figure``,
``mcap`` (with ``--mcap FILE``: the episode for Foxglove, :mod:`asv.logs.mcap_out`),
``message``, and as in bench ``path_length_m``, ``longest_stall_s`` (s sitting still away
from the target), ``traffic_vessels`` and the traffic measures
(:data:`asv.metrics.TRAFFIC_METRIC_KEYS`, docs/traffic.md). Every measure both commands
report is :func:`asv.metrics.episode_metrics`', the same as in ``asvdock bench``'s rows; the
disturbance is seeded by the scenario as there, so ``dock --index I`` (with the same
``--family``/``--harbour``) repeats the benchmark's episode on scenario ``I``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

__all__ = ["episode_summary", "plot_dock_episode", "register"]

MAP_SNAPSHOT_EVERY_S = 1.0  # s between reward maps kept for the figure
MAP_PANELS = 4  # reward maps drawn


def register(subparsers: Any) -> None:
    """Add the ``dock`` subcommand (argument declarations only; imports happen on run)."""
    from asv.cli import (  # noqa: PLC0415
        add_family_options,
        add_traffic_option,
        cpus_arg,
        max_time_arg,
        seed_arg,
    )
    from mpc.variants_cli import add_set_option  # noqa: PLC0415

    dock = subparsers.add_parser("dock", help="run one closed-loop docking episode")
    which = dock.add_mutually_exclusive_group(required=True)
    which.add_argument("--seed", type=seed_arg, help="scenario seed (asv.families.scenario_for)")
    which.add_argument("--index", type=seed_arg, help="scenario index in a dataset split")
    dock.add_argument("--split", default="test", choices=("train", "test"))
    dock.add_argument("--dataset-seed", type=seed_arg, default=0, help="dataset seed for --index")
    dock.add_argument(
        "--controller", required=True, help="registered controller name or NMPC config file"
    )
    dock.add_argument("--model", help="reward model checkpoint (default: the shipped one)")
    dock.add_argument("--out", help="directory for the figure")
    dock.add_argument("--json", help="write the summary here")
    dock.add_argument(
        "--mcap", metavar="FILE", help="write the episode as MCAP for Foxglove (docs/logs.md)"
    )
    add_family_options(dock, ("paper", "varied"))
    add_traffic_option(dock)
    dock.add_argument(
        "--max-time",
        type=max_time_arg,
        help="episode time limit, s (default: 150 for the paper family, 300 otherwise; at "
        "most 3600)",
    )
    dock.add_argument(
        "--disturbance", default="calm", help="plant disturbance: calm, current or gusts"
    )
    dock.add_argument(
        "--threads",
        type=cpus_arg("--threads"),
        default=1,
        help="torch threads for the reward network (default: 1, as in bench: more threads "
        "only add overhead for one small grid and slow a busy machine down)",
    )
    dock.add_argument("--no-progress", action="store_true", help="no progress line")
    add_set_option(dock)
    dock.set_defaults(func=run_dock)


def _build(name: str, model: str | None, record: bool, overrides: list[str]) -> Any:
    """The controller of ``--controller``: a variant file or a variant with ``--set``
    overrides from its spec (warnings about the spec on stderr), else by name."""
    from asv import controllers  # noqa: PLC0415
    from mpc.variants_cli import is_variant_file, resolve_spec  # noqa: PLC0415

    if is_variant_file(name) or overrides:
        from mpc.config import spec_warnings  # noqa: PLC0415
        from mpc.controller import make_controller  # noqa: PLC0415

        spec = resolve_spec(name, overrides)
        for warning in spec_warnings(spec):
            print(f"asvdock: warning: {warning}", file=sys.stderr)
        options = {"record_maps_every": MAP_SNAPSHOT_EVERY_S} if record else {}
        return make_controller(spec, model=model, **options)
    if name.startswith("mpc") and record:
        return controllers.build(name, model=model, record_maps_every=MAP_SNAPSHOT_EVERY_S)
    return controllers.build(name, model=model)


class _Progress:
    """A controller that moves a progress bar to the simulated time at every ``act``; every
    other attribute is the wrapped controller's (so ``run_episode`` sees it unchanged)."""

    def __init__(self, controller: Any, bar: Any) -> None:
        self._controller = controller
        self._bar = bar

    def __getattr__(self, name: str) -> Any:
        return getattr(self._controller, name)

    def act(self, t: float, state: Any) -> Any:
        self._bar.update(round(t, 1) - self._bar.n)
        return self._controller.act(t, state)


def _run_with_progress(scenario, controller, plant, show: bool):
    """``run_episode`` with a one-line progress bar on stderr over simulated seconds."""
    from tqdm import tqdm  # noqa: PLC0415

    from asv.sim import run_episode  # noqa: PLC0415

    if not show:
        return run_episode(scenario, controller, plant)
    label = getattr(controller, "name", "controller")
    with tqdm(
        total=round(plant.max_time, 1), desc=f"dock {label}", unit="sim s", file=sys.stderr
    ) as bar:
        return run_episode(scenario, _Progress(controller, bar), plant)


def run_dock(args: argparse.Namespace) -> int:
    """Run the episode, write the figure and the summary; 0 whatever the outcome."""
    from asv.cli import (  # noqa: PLC0415
        check_json_option,
        check_model_option,
        check_output_dir,
        harbour_option,
        write_json,
    )
    from asv.dataset import scenario_seed  # noqa: PLC0415
    from asv.errors import ConfigurationError  # noqa: PLC0415
    from asv.families import episode_time_limit, scenario_for  # noqa: PLC0415
    from asv.sim import Disturbance, PlantConfig  # noqa: PLC0415
    from asv.threads import limit_torch_threads  # noqa: PLC0415
    from asv.traffic_draw import with_traffic  # noqa: PLC0415

    if args.out:
        check_output_dir(args.out, "--out")
    check_json_option(args.json)
    if args.mcap:
        from asv.cli import check_output_file  # noqa: PLC0415

        check_output_file(args.mcap, "--mcap")
    if args.index is not None:
        if args.index < 0:
            raise ConfigurationError(f"--index must be >= 0, got {args.index}")
        seed = scenario_seed(args.dataset_seed, args.split, args.index)
    else:
        seed = args.seed
    if seed < 0:
        raise ConfigurationError(f"--seed must be >= 0, got {seed}")
    family = args.family or "paper"
    spec = harbour_option(args)  # reads and checks the file before any work
    check_model_option(args.model)  # now, even for a controller that does not read it
    max_time = episode_time_limit(family, spec) if args.max_time is None else args.max_time
    if not (math.isfinite(max_time) and max_time > 0):
        raise ConfigurationError(f"--max-time must be > 0 s, got {max_time}")
    # The benchmark's scenario of item --index (its family alternation, its seed), or --seed's.
    scenario = with_traffic(scenario_for(family, seed, args.index or 0, spec), args.traffic)
    # Seeded by the scenario, as in the benchmark: every controller meets the same gusts.
    disturbance = Disturbance.named(args.disturbance, seed=scenario.seed)
    plant = PlantConfig(max_time=max_time, disturbance=disturbance)
    record = bool(args.out or args.mcap)  # the reward maps of the figure and the MCAP file
    controller = _build(args.controller, args.model, record, args.overrides)
    limit_torch_threads(args.threads)  # as bench: one thread unless asked (the step time)
    episode = _run_with_progress(scenario, controller, plant, not args.no_progress)
    label = getattr(controller, "name", args.controller)
    summary = episode_summary(scenario, episode, controller, plant)
    summary.update(
        {
            "controller": str(label),
            "seed": int(seed),
            "family": scenario.family,
            "max_time_s": float(max_time),
            "overrides": list(args.overrides),
            "threads": int(args.threads),
        }
    )
    if args.out:
        where = "" if scenario.family == "paper" else f"_{_safe(scenario.family)}"
        fig = Path(args.out) / f"dock_{_safe(Path(str(label)).stem)}{where}_{seed}.png"
        plot_dock_episode(scenario, episode, controller, fig, _title(summary), str(label))
        summary["figure"] = str(fig)
    if args.mcap:  # the harbour, the pose, the commanded force and the kept reward maps
        from asv.logs.mcap_out import track_from_episode, write_episode_mcap  # noqa: PLC0415

        snaps = getattr(controller, "map_snapshots", None) or []
        write_episode_mcap(args.mcap, scenario, [track_from_episode(str(label), episode, snaps)])
        summary["mcap"] = str(args.mcap)
    print(_title(summary))
    write_json(args.json, summary)
    return 0


def _safe(text: str) -> str:
    """``text`` with every character but letters, digits and ``-_.`` replaced by ``_``."""
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in text)


def _title(s: dict) -> str:
    where = "" if s["family"] == "paper" else f"{s['family']} "
    t = f"{s['controller']} {where}seed {s['seed']}: {s['outcome']} after {s['duration_s']:.1f} s"
    step = "n/a" if s["step_ms_median"] is None else f"{s['step_ms_median']:.1f} ms"
    return (
        f"{t}, final error {s['final_pos_err_m']:.3f} m / {s['final_heading_err_deg']:.1f} deg, "
        f"step {step} median, {s['solver_failures']} solver failures"
    )


def episode_summary(scenario: Any, episode: Any, controller: Any, plant: Any) -> dict:
    """The documented summary of one episode (see the module docstring).

    ``controller`` is unused (kept for callers): everything is read from the episode record.
    """
    import numpy as np  # noqa: PLC0415

    from asv.metrics import TRAFFIC_METRIC_KEYS, episode_metrics  # noqa: PLC0415
    from asv.vessel import CYBERSHIP_II  # noqa: PLC0415

    diag = episode.diagnostics
    # What bench's rows report too, by the same definitions (asv.metrics, floor 1).
    m = episode_metrics(scenario, episode, plant.dt)
    timings = tuple(f"{k}_ms_{s}" for k in ("step", "solve") for s in ("median", "p95", "max"))

    def count(key: str, value: float) -> int:
        return int(np.sum(diag[key] == value)) if key in diag else 0

    parts = {}
    for key in ("features_ms", "network_ms", "value_ms", "fit_ms", "solve_ms"):
        if key in diag and len(diag[key]):
            parts[key.removesuffix("_ms")] = float(np.median(diag[key]))
    tau_max = np.asarray(CYBERSHIP_II.tau_max)
    # The commanded force: the plant saturates what it applies, so the applied force is always
    # within the limits and could not tell a controller that asks for too much.
    tau_cmd = np.asarray(episode.tau_cmd, dtype=float).reshape(-1, 3)
    max_abs = np.abs(tau_cmd).max(axis=0) if len(tau_cmd) else np.zeros(3)
    return {
        **{k: m[k] for k in ("outcome", "docked", "time_to_dock_s", "duration_s")},
        **{k: m[k] for k in ("final_pos_err_m", "final_heading_err_deg", "final_speed_mps")},
        "energy": m["energy"],
        "steps": m["n_steps"],
        "solver_failures": m["solver_failures"],
        "max_iter_steps": count("status", 1.0),
        "fallback_plan_steps": count("fallback", 1.0),
        "fallback_brake_steps": count("fallback", 2.0),
        **{k: m[k] for k in timings},
        "parts_ms_median": parts,
        "min_clearance_m": m["min_clearance_m"],
        "path_length_m": m["path_length_m"],
        "longest_stall_s": m["longest_stall_s"],
        "max_abs_tau": [float(v) for v in max_abs],
        "tau_limits_ok": bool(np.all(max_abs <= tau_max + 1e-9)),
        "slack_max_m": float(np.max(diag["slack_max_m"])) if "slack_max_m" in diag else 0.0,
        "goal_bay": int(scenario.goal_bay),
        "traffic_vessels": len(scenario.traffic),
        **{k: m[k] for k in TRAFFIC_METRIC_KEYS},
        "message": episode.message,
    }


def plot_dock_episode(
    scenario: Any,
    episode: Any,
    controller: Any,
    out: str | Path,
    title: str = "",
    name: str | None = None,
) -> Path:
    """Harbour, trajectory and reward maps at a few instants (PNG).

    The top panel draws the maps translucently where they were (4 m squares on the vessel's
    path), the trajectory in the controller's colour of every figure (``name``, default its
    ``name`` attribute) with hull outlines every 2 s; the bottom row shows each map with the
    vessel's hull at that instant. Controllers without a reward map get the top panel only.
    """
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from asv.harbour import hull_polygon  # noqa: PLC0415
    from asv.plotting import (  # noqa: PLC0415
        controller_colour,
        draw_scenario,
        draw_trajectory,
        save_figure,
    )

    snaps = list(getattr(controller, "map_snapshots", []) or [])
    if len(snaps) > MAP_PANELS:
        pick = np.linspace(0, len(snaps) - 1, MAP_PANELS).round().astype(int)
        snaps = [snaps[i] for i in pick]
    fig = plt.figure(figsize=(10, 9 if snaps else 6.5), constrained_layout=True)
    grid = fig.add_gridspec(
        2 if snaps else 1, max(1, len(snaps)), height_ratios=[2.2, 1][: 1 + bool(snaps)]
    )
    ax = fig.add_subplot(grid[0, :])
    draw_scenario(ax, scenario)
    for _, m in snaps:
        ext = _extent(m)
        ax.imshow(m.reward, origin="lower", extent=ext, cmap="viridis", alpha=0.45, zorder=2)
    label = name if name is not None else str(getattr(controller, "name", ""))
    draw_trajectory(
        ax,
        scenario,
        episode.eta,
        None,
        colour=controller_colour(label),
        label=label,
        t=episode.t,
        outline_every_s=2.0,
    )
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    ax.set_title(title, fontsize=9)
    t = episode.t
    for i, (t_snap, m) in enumerate(snaps):
        sub = fig.add_subplot(grid[1, i])
        im = sub.imshow(m.reward, origin="lower", extent=_extent(m), cmap="viridis")
        k = int(np.argmin(np.abs(t - t_snap)))
        hull = hull_polygon(scenario.vessel_length, scenario.vessel_beam, tuple(episode.eta[k]))
        sub.plot(*hull.exterior.xy, color="w", lw=1.0)
        ext = _extent(m)
        tx, ty, _ = scenario.target
        if ext[0] <= tx <= ext[1] and ext[2] <= ty <= ext[3]:
            sub.plot([tx], [ty], "r+", ms=8)
        sub.set_xlim(ext[0], ext[1])
        sub.set_ylim(ext[2], ext[3])
        sub.set_title(f"reward map, t = {t[k]:.1f} s", fontsize=8)
        sub.tick_params(labelsize=6)
        fig.colorbar(im, ax=sub, shrink=0.8).ax.tick_params(labelsize=6)
    return save_figure(fig, out, dpi=120)


def _extent(m: Any) -> tuple[float, float, float, float]:
    hx = 0.5 * (m.x_centres[1] - m.x_centres[0])
    hy = 0.5 * (m.y_centres[1] - m.y_centres[0])
    return (m.x_centres[0] - hx, m.x_centres[-1] + hx, m.y_centres[0] - hy, m.y_centres[-1] + hy)
