"""Figures like the paper's: environment map, learned reward map and expected SVF side by side."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from asv.errors import ConfigurationError  # noqa: E402
from asv.families import CLUTTER_KINDS, family_scenario  # noqa: E402
from asv.harbour import Scenario, make_scenario  # noqa: E402
from asv.plotting import save_figure  # noqa: E402
from irl.model import RewardModel, load_model  # noqa: E402

CASES = ("front", "between", "inside", "bend")
#: The cases ``case="all"`` draws, per harbour family.
ALL_CASES = {"paper": ("front", "between", "inside"), "varied": ("bend", "front", "inside")}
#: m, how far before the bend (along the path) the ``bend`` case puts the vessel: inside the
#: 4 m window's half-width, so the bend and the clutter it turns round are in view.
BEND_LEAD = 1.5


def _neighbour_occupied(scenario: Scenario) -> int | None:
    """An occupied bay next to the goal bay on the same side, if any."""
    n = scenario.config.n_bays_per_side
    row, k = divmod(scenario.goal_bay, n)
    for dk in (-1, 1):
        other = row * n + k + dk
        if 0 <= k + dk < n and other in scenario.occupied:
            return other
    return None


def clutter_bend(scenario: Scenario, min_turn_deg: float = 20.0) -> tuple[np.ndarray, int] | None:
    """The exact shortest path from the spawn to the pre-docking point and its first bend
    round clutter.

    A bend round an obstacle is a run of consecutive path vertices whose nearest obstacle is
    that one (the path follows its polygonised grown outline); it counts when the obstacle is
    clutter (moored alongside, anchored, pontoon, buoy, mole) and the path turns there by at
    least ``min_turn_deg`` (incoming against outgoing segment).

    Returns
    -------
    (points, k) or None
        ``points`` (P, 2), m, the path of :func:`asv.shortest_path.planner_free_space` (the
        planner's own configuration space); ``k`` the index of the bend's first vertex. None
        when the path turns round no clutter.
    """
    from shapely.geometry import Point  # noqa: PLC0415

    from asv.planner import PlannerConfig, pre_docking_point  # noqa: PLC0415 (OMPL import)
    from asv.shortest_path import planner_free_space  # noqa: PLC0415

    planner = PlannerConfig()
    space = planner_free_space(scenario, planner)
    start = (float(scenario.spawn[0]), float(scenario.spawn[1]))
    points = space.path(start, pre_docking_point(scenario, planner.approach_distance)).points
    nearest = [
        min(range(len(scenario.obstacles)), key=lambda j: scenario.obstacles[j].polygon.distance(p))
        for p in map(Point, points[1:-1])
    ]
    k = 1
    while k < len(points) - 1:
        end = k  # the run of vertices on the same obstacle's outline
        while end + 1 < len(points) - 1 and nearest[end] == nearest[k - 1]:
            end += 1
        a, b = points[k] - points[k - 1], points[end + 1] - points[end]
        turn = abs(math.degrees(math.atan2(a[0] * b[1] - a[1] * b[0], a @ b)))
        if scenario.obstacles[nearest[k - 1]].kind in CLUTTER_KINDS and turn >= min_turn_deg:
            return points, k
        k = end + 1
    return None


def preset_seed(family: str = "paper") -> int:
    """The preset scenario seed of a family.

    ``paper``: the first seed whose goal bay has an occupied neighbour on its side;
    ``varied``: the first seed whose exact shortest path bends round clutter at least
    :data:`BEND_LEAD` m from the spawn.
    """
    for seed in range(1000):
        if family == "paper":
            if _neighbour_occupied(make_scenario(seed)) is not None:
                return seed
            continue
        bend = clutter_bend(family_scenario(family, seed))
        if bend is not None and _path_distance(bend[0], bend[1]) >= BEND_LEAD:
            return seed
    raise ConfigurationError(f"no preset scenario found for family {family!r}")  # pragma: no cover


def _path_distance(points: np.ndarray, k: int) -> float:
    """Length (m) of the polyline ``points`` from its start to vertex ``k``."""
    return float(np.sum(np.linalg.norm(np.diff(points[: k + 1], axis=0), axis=1)))


def _point_along(points: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """The point (2,) at arc length ``s`` (m, clipped to the path) and the unit tangent there."""
    seg = np.diff(points, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    s = float(np.clip(s, 0.0, lengths.sum()))
    i = int(np.searchsorted(np.cumsum(lengths), s, side="left"))
    i = min(i, len(seg) - 1)
    before = float(np.sum(lengths[:i]))
    tangent = seg[i] / lengths[i]
    return points[i] + (s - before) * tangent, tangent


def bend_state(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """The ``bend`` case: on the exact shortest path, :data:`BEND_LEAD` m before its first
    bend round clutter, heading along the path at 0.15 m/s, with 5 s of that path behind it.

    Returns
    -------
    state : (6,) x, y (m), psi (rad), u, v (m/s), r (rad/s)
    history : (26, 2) m, the last 5 s of positions, oldest first
    """
    bend = clutter_bend(scenario)
    if bend is None:
        raise ConfigurationError(
            f"{scenario.family} seed {scenario.seed}: the shortest path to the goal turns round "
            "no clutter; pick another seed (the varied family's default has such a bend)"
        )
    points, k = bend
    s = max(_path_distance(points, k) - BEND_LEAD, 0.0)
    (x, y), tangent = _point_along(points, s)
    speed = 0.15
    state = np.array([x, y, math.atan2(tangent[1], tangent[0]), speed, 0.0, 0.0])
    history = np.array([_point_along(points, s - d)[0] for d in np.linspace(5.0, 0.0, 26) * speed])
    return state, history


def case_state(scenario: Scenario, case: str) -> tuple[np.ndarray, np.ndarray]:
    """A vessel state (6,) and 5 s of straight-line history (K, 2) for a named case.

    ``front``: 1.2 m out from the goal bay's entrance on its axis, heading in at 0.15 m/s;
    ``between``: 1.2 m out in front of the pier between the goal bay and an occupied
    neighbour; ``inside``: at the docking target, at rest; ``bend``: before the shortest
    path's first bend round clutter (:func:`bend_state`).
    """
    if case == "bend":
        return bend_state(scenario)
    tx, ty, tpsi = scenario.target
    side = 1.0 if ty > 0 else -1.0
    entrance = side * scenario.config.waterway_width / 2
    if case == "inside":
        state = np.array([tx, ty, tpsi, 0.0, 0.0, 0.0])
    elif case in ("front", "between"):
        x = tx
        if case == "between":
            other = _neighbour_occupied(scenario)
            if other is None:
                raise ConfigurationError(
                    f"seed {scenario.seed}: no occupied bay beside the goal bay; pick a seed "
                    "where there is one (the default seed has one)"
                )
            ox = scenario.bays[other].target[0]
            x = 0.5 * (tx + ox)  # in front of the pier between them
        state = np.array([x, entrance - side * 1.2, tpsi, 0.15, 0.0, 0.0])
    else:
        raise ConfigurationError(f"unknown case {case!r}; known: {CASES}")
    heading = np.array([math.cos(state[2]), math.sin(state[2])])
    speed = max(state[3], 0.15)
    history = state[None, :2] - np.linspace(5.0, 0.0, 26)[:, None] * speed * heading
    if case == "inside":
        history = state[None, :2] - np.linspace(5.0, 0.0, 26)[:, None] * 0.02 * heading
    return state, history


def _panel(ax, image, xs, ys, title, cmap, log=False):
    extent = (xs[0] - 0.05, xs[-1] + 0.05, ys[0] - 0.05, ys[-1] + 0.05)
    data = np.log10(np.maximum(image, 1e-4)) if log else image
    im = ax.imshow(data, origin="lower", extent=extent, cmap=cmap, interpolation="nearest")
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    plt.colorbar(im, ax=ax, fraction=0.046, pad=0.02)


def parse_state(text: str) -> np.ndarray:
    """A vessel state (6,) from ``"x,y,psi"`` or ``"x,y,psi,u,v,r"`` (SI units; u, v, r = 0).

    Raises
    ------
    ConfigurationError
        Not 3 or 6 comma-separated finite numbers.
    """
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (3, 6) or not all(math.isfinite(v) for v in values):
        raise ConfigurationError(
            f"--state wants 3 or 6 finite numbers x,y,psi[,u,v,r] (m, rad, m/s, rad/s), "
            f"got {text!r}"
        )
    return np.array(values + [0.0] * (6 - len(values)))


def _outline(ax, geometry, **style) -> None:
    """Draw the boundary of a shapely (multi)polygon."""
    for polygon in getattr(geometry, "geoms", [geometry]):
        if not polygon.is_empty:
            x, y = polygon.exterior.xy
            ax.plot(x, y, **style)


def _route_row(axes, scenario: Scenario, route: str) -> dict:
    """The whole basin under a learned route (:mod:`irl.route`): its cost per metre with the
    soft value's route from the spawn, and its pace; the lanes' centre lines dashed, the rules'
    slow zones outlined (what the harbour-master keeps to, for comparison)."""
    import shapely

    from asv.planner import ClearanceField
    from asv.rules import DEFAULT_RULES, slow_zone
    from irl.route import BasinMDP, greedy_route, load_route, pace_features, route_features

    model = load_route(route)
    lattice = ClearanceField(scenario, 0.1)
    xx, yy = lattice.lattice_points()
    xs, ys = xx[0], yy[:, 0]
    # Open water: the lattice counts the inside of a hull as its distance to the hull's edge.
    water = (lattice.values > 0) & ~shapely.contains_xy(scenario.obstacle_union, xx, yy)
    cost = np.where(water, model.cost(route_features(scenario, xx, yy)), np.nan)
    # The soft value's own route on the training lattice (the NMPC follows the least-cost
    # path on its finer one, mpc.costs.CostToGo, a floor above this module).
    mdp = BasinMDP.build(scenario, model.resolution)
    start = mdp.cell(*scenario.spawn[:2])
    path = greedy_route(mdp, model.cost(mdp.features), start)
    _panel(axes[0], cost, xs, ys, f"{route}: learned cost per metre, soft route", "viridis")
    axes[0].plot(path[:, 0], path[:, 1], "w-", lw=1.5)
    summary = {"route": route, "route_points": len(path)}
    if model.pace is not None:
        pace = np.where(water, model.pace_limit(pace_features(scenario, xx, yy)), np.nan)
        _panel(axes[1], pace, xs, ys, f"learned pace (m/s), cruise {model.cruise:.2f}", "magma")
        summary["pace_mps_min"] = float(np.nanmin(pace))
    else:
        axes[1].set_axis_off()
    _panel(axes[2], np.where(water, 0.0, 1.0), xs, ys, "harbour rules: lanes, slow zones", "Greys")
    zone = slow_zone(scenario, DEFAULT_RULES.slow_zone)
    half = scenario.config.waterway_width / 2
    for ax in axes:
        _outline(ax, zone, color="tab:red", lw=0.8)
        for lane_y in (-half / 2, half / 2):
            ax.plot([xs[0], xs[-1]], [lane_y, lane_y], color="tab:cyan", ls="--", lw=0.8)
        ax.plot(*scenario.spawn[:2], "c+", ms=10, mew=2)
    return summary


def reward_figure(
    out: str | Path,
    seed: int | None = None,
    case: str = "all",
    state: str | np.ndarray | None = None,
    model_path: str | None = None,
    model: RewardModel | None = None,
    family: str = "paper",
    route: str | None = None,
) -> dict:
    """Draw environment / reward / SVF rows for the chosen states; returns a summary.

    ``state`` (a (6,) or (3,) array, or its text for :func:`parse_state`) replaces the cases.
    ``family`` is the harbour family of scenario ``seed`` (:mod:`asv.families`); ``case="all"``
    draws its :data:`ALL_CASES`. ``route`` (a route model, :mod:`irl.route`) adds a row over the
    whole basin: the learned cost with its route from the spawn, the learned pace, and the
    harbour rules' lane centre lines and slow zones.
    """
    if isinstance(state, str):
        state = parse_state(state)
    elif state is not None:
        state = parse_state(",".join(str(float(v)) for v in np.ravel(state)))
    seed = preset_seed(family) if seed is None else seed
    scenario = family_scenario(family, seed)
    model = model or load_model(model_path)
    rows = []
    if state is not None:
        rows.append(("state", state, None))
    else:
        for name in ALL_CASES[family] if case == "all" else (case,):
            st, hist = case_state(scenario, name)
            rows.append((name, st, hist))
    n_rows = len(rows) + (route is not None)
    fig, axes = plt.subplots(
        n_rows, 3, figsize=(10, 3.2 * n_rows), squeeze=False, constrained_layout=True
    )
    summary = {"family": family, "seed": seed, "cases": {}}
    for r, (name, st, hist) in enumerate(rows):
        feats = model.features(scenario, st, hist)
        pred = model.predict(scenario, st, hist, with_svf=True)
        env = np.clip(feats[0] + 0.5 * feats[2] + 0.3 * feats[3], 0, 1.5)
        xs, ys = pred.x_centres, pred.y_centres
        _panel(
            axes[r, 0],
            env,
            xs,
            ys,
            f"{name}: environment (obstacles, goal bay, past path)",
            "Greys",
        )
        _panel(axes[r, 1], pred.reward, xs, ys, "learned reward", "viridis")
        _panel(
            axes[r, 2],
            pred.svf,
            xs,
            ys,
            f"expected SVF, {pred.horizon} moves (log10)",
            "magma",
            log=True,
        )
        # The exact shortest path the window has to see round (one visibility graph per row).
        path = clutter_bend(scenario)[0] if name == "bend" else None
        for ax in axes[r]:
            ax.plot(st[0], st[1], "c+", ms=10, mew=2)
            if path is not None:
                ax.plot(path[:, 0], path[:, 1], "c--", lw=1)
                ax.set_xlim(xs[0] - 0.05, xs[-1] + 0.05)
                ax.set_ylim(ys[0] - 0.05, ys[-1] + 0.05)
        peak = np.unravel_index(np.argmax(pred.svf), pred.svf.shape)
        summary["cases"][name] = {
            "state": st.tolist(),
            "svf_peak_xy": [float(xs[peak[1]]), float(ys[peak[0]])],
            "svf_at_start_cell_fraction": float(
                pred.svf[pred.svf.shape[0] // 2, pred.svf.shape[1] // 2] / pred.svf.sum()
            ),
        }
    if route is not None:
        summary["route"] = _route_row(axes[-1], scenario, route)
    fig.suptitle(
        f"{family} scenario seed {seed}: occupied bays {list(scenario.occupied)}, goal bay "
        f"{scenario.goal_bay}",
        fontsize=9,
    )
    save_figure(fig, out, dpi=120)
    return summary
