"""Figures of the harbour, a scenario and an executed trajectory (matplotlib, no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # figures are written to files; no display on these machines
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402
from matplotlib.transforms import Bbox  # noqa: E402

from asv.harbour import Scenario, hull_polygon  # noqa: E402

#: One colour per known controller, the same in every figure of every run (bench, dock,
#: compare). Chosen away from the harbour's own colours (greys, reds, browns, yellow), the
#: RRT* path's orange and the target's green.
CONTROLLER_COLOURS = {
    "expert": "#1f77b4",
    "oracle": "#17becf",
    "mpc-learned": "#9467bd",
    "mpc-handcrafted": "#d62728",
    "mpc-learned-local": "#bcbd22",
    "mpc-handcrafted-local": "#000000",
    "bc-policy": "#8c564b",
}
#: Colours of other controllers, picked by a stable hash of the name (:func:`controller_colour`).
FALLBACK_COLOURS = ("#7b4173", "#5254a3", "#8ca252", "#bd9e39", "#ce6dbd", "#e7969c", "#393b79")
#: s between the hull outlines drawn along a trajectory in time: their spacing shows speed.
OUTLINE_EVERY_S = 2.0

# One colour per obstacle kind (asv.harbour.OBSTACLE_KINDS), with its legend label.
_COLOURS = {
    "pier": "#7f7f7f",
    "wall": "#4d4d4d",
    "moored": "#c44e52",
    "alongside": "#8c2d3a",
    "anchored": "#dd8452",
    "pontoon": "#8b6b3d",
    "buoy": "#e5c100",
    "mole": "#3b3b5c",
}
_LABELS = {
    "alongside": "vessel moored alongside",
    "anchored": "anchored boat",
    "pontoon": "pontoon",
    "buoy": "buoy",
    "mole": "mole (narrowed entrance)",
}


def controller_colour(name: str) -> str:
    """The colour of controller ``name`` in every figure: :data:`CONTROLLER_COLOURS`, else one
    of :data:`FALLBACK_COLOURS` chosen by a CRC-32 of the name (stable across runs and
    processes, unlike Python's salted ``hash``)."""
    import zlib

    if name in CONTROLLER_COLOURS:
        return CONTROLLER_COLOURS[name]
    return FALLBACK_COLOURS[zlib.crc32(name.encode()) % len(FALLBACK_COLOURS)]


def _patch(ax, polygon, **kwargs) -> None:
    ax.add_patch(PolygonPatch(np.asarray(polygon.exterior.coords), closed=True, **kwargs))


def draw_scenario(ax, scenario: Scenario, label_bays: bool = True) -> None:
    """Bays (occupied shaded, goal marked), piers and walls, spawn pose and docking target."""
    for bay in scenario.bays:
        occupied = bay.index in scenario.occupied
        is_goal = bay.index == scenario.goal_bay
        face = "#f4cccc" if occupied else ("#d9ead3" if is_goal else "#eef3f8")
        _patch(ax, bay.polygon, facecolor=face, edgecolor="#9fb3c8", lw=0.8, zorder=0)
        if label_bays:
            x, y = bay.polygon.centroid.coords[0]
            text = f"bay {bay.index}" + (" (goal)" if is_goal else "")
            ax.text(
                x,
                y + 1.15 * np.sign(y),
                text,
                ha="center",
                va="center",
                fontsize=7,
                color="#2d6a2d" if is_goal else "#555555",
                zorder=5,
                clip_on=True,  # a zoomed figure must not draw labels of bays outside it
            )
    for obstacle in scenario.obstacles:
        _patch(
            ax,
            obstacle.polygon,
            facecolor=_COLOURS[obstacle.kind],
            edgecolor="none",
            alpha=0.9 if obstacle.kind not in ("moored", "alongside", "anchored") else 0.75,
            zorder=1,
        )
    spawn = hull_polygon(scenario.vessel_length, scenario.vessel_beam, scenario.spawn)
    _patch(ax, spawn, facecolor="#1f77b4", edgecolor="k", lw=0.6, zorder=4)
    u, v, _ = scenario.spawn_velocity
    if u or v:
        # The initial velocity in the world frame, drawn as the way covered in 5 s.
        x, y, psi = scenario.spawn
        c, s = np.cos(psi), np.sin(psi)
        dx, dy = 5.0 * (c * u - s * v), 5.0 * (s * u + c * v)
        ax.annotate(
            "",
            xy=(x + dx, y + dy),
            xytext=(x, y),
            arrowprops={"arrowstyle": "->", "color": "#1f77b4", "lw": 1.2},
            zorder=5,
        )
    target = hull_polygon(scenario.vessel_length, scenario.vessel_beam, scenario.target)
    _patch(ax, target, facecolor="none", edgecolor="#2ca02c", lw=1.2, ls="--", zorder=4)
    if scenario.traffic:
        draw_traffic(ax, scenario)
    x0, y0, x1, y1 = scenario.config.bounds
    ax.set_xlim(x0 - 0.3, x1 + 0.3)
    ax.set_ylim(y0 - 0.3, y1 + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


#: s between the time-marked hulls of traffic (:func:`draw_traffic`).
TRAFFIC_MARK_S = 10.0


def draw_traffic(
    ax, scenario: Scenario, poses: np.ndarray | None = None, dt: float = 0.1, until: float = 150.0
) -> None:
    """Each traffic vessel's path (dotted) and its hull every :data:`TRAFFIC_MARK_S` seconds,
    labelled with the time, so that a reader sees who passed whom.

    ``poses`` (T, M, 3), one row per step of ``dt`` s (an episode's ``traffic``), gives
    where the vessels were (holds included); without it the marks are their plans'
    (:meth:`asv.traffic.TrafficVessel.pose_at_time`) up to ``until`` s.
    """
    for m, vessel in enumerate(scenario.traffic):
        xy = np.asarray(vessel.path)
        ax.plot(xy[:, 0], xy[:, 1], ":", color="#7f7f7f", lw=1.0, zorder=2)
        end = (len(poses) - 1) * dt if poses is not None else until
        for t in np.arange(0.0, end + 1e-9, TRAFFIC_MARK_S):
            if poses is not None:
                pose = poses[min(int(round(t / dt)), len(poses) - 1), m]
            elif vessel.present_at(t):
                pose = vessel.pose_at_time(t)
            else:
                break
            if not np.all(np.isfinite(pose)):
                break
            _patch(ax, vessel.hull(tuple(pose)), facecolor="#bdbdbd", edgecolor="#525252",
                   lw=0.6, alpha=0.6, zorder=2)  # fmt: skip
            ax.text(pose[0], pose[1], f"{t:.0f} s", fontsize=6, ha="center", va="center",
                    color="#252525", zorder=6, clip_on=True)  # fmt: skip


def draw_trajectory(
    ax,
    scenario: Scenario,
    eta: np.ndarray,
    path: np.ndarray | None = None,
    outline_every_m: float = 1.0,
    colour: str = "#1f77b4",
    label: str = "executed",
    t: np.ndarray | None = None,
    outline_every_s: float | None = None,
) -> None:
    """Planned path (dashed), executed trajectory and hull outlines along it.

    Outlines are spaced by ``outline_every_m`` metres travelled, or, when the sample times
    ``t`` (s, one per pose) and ``outline_every_s`` are given, every ``outline_every_s``
    seconds: then their spacing shows the speed, and a vessel that waits piles them up.
    """
    if path is not None and len(path):
        ax.plot(
            path[:, 0],
            path[:, 1],
            "--o",
            color="#ff7f0e",
            lw=1.2,
            ms=2.5,
            label="RRT* path",
            zorder=2,
        )
    ax.plot(eta[:, 0], eta[:, 1], "-", color=colour, lw=1.5, label=label, zorder=3)
    if t is not None and outline_every_s is not None:
        t = np.asarray(t, dtype=float)
        marks = np.searchsorted(t, np.arange(t[0], t[-1], outline_every_s) - 1e-9)
    else:
        # By distance travelled: turns on the spot would pile outlines up in time.
        travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(eta[:, :2], axis=0).T))])
        marks = np.searchsorted(travelled, np.arange(0.0, travelled[-1], outline_every_m))
    for pose in [*eta[marks], eta[-1]]:
        hull = hull_polygon(scenario.vessel_length, scenario.vessel_beam, tuple(pose))
        _patch(ax, hull, facecolor="none", edgecolor=colour, lw=0.6, alpha=0.8, zorder=3)


#: Legend labels of the obstacle kinds, in the legend's order.
_KIND_LABELS = {"pier": "pier", "wall": "quay wall", "moored": "moored vessel", **_LABELS}


def legend_handles(scenario: Scenario | None = None, outline_label: str | None = None) -> list:
    """Legend entries of what :func:`draw_scenario` drew: bays, spawn, target, each obstacle
    kind present in ``scenario`` (every kind when None) and its traffic; with
    ``outline_label``, an entry for the hull outlines along the trajectories too."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    kinds = {o.kind for o in scenario.obstacles} if scenario is not None else set(_KIND_LABELS)
    handles = []
    if scenario is None or scenario.occupied:
        handles.append(Patch(facecolor="#f4cccc", edgecolor="#9fb3c8", label="occupied bay"))
    handles += [
        Patch(facecolor="#d9ead3", edgecolor="#9fb3c8", label="goal bay (nearest free)"),
        Patch(facecolor="#1f77b4", edgecolor="k", label="vessel at spawn"),
        Patch(facecolor="none", edgecolor="#2ca02c", ls="--", label="docking target"),
    ]
    handles += [
        Patch(facecolor=_COLOURS[k], label=_KIND_LABELS[k]) for k in _KIND_LABELS if k in kinds
    ]
    if scenario is not None and scenario.traffic:
        label = f"traffic, every {TRAFFIC_MARK_S:.0f} s (labelled: time)"
        handles.append(Patch(facecolor="#bdbdbd", edgecolor="#525252", alpha=0.6, label=label))
        handles.append(Line2D([], [], ls=":", color="#7f7f7f", lw=1.0, label="traffic's path"))
    if outline_label:
        handles.append(Patch(facecolor="none", edgecolor="0.4", lw=0.6, label=outline_label))
    return handles


def zoom_to(ax, scenario: Scenario, points: list[np.ndarray], margin: float = 1.0) -> None:
    """Limit ``ax`` to the box around ``points`` ((N, 2) arrays, m), the spawn and target hulls,
    widened by ``margin`` m and never beyond the harbour's bounds; aspect kept equal by
    widening the shorter side to the axes' shape (more harbour, not a narrower panel)."""
    boxes = [np.asarray(scenario.footprint(p).bounds) for p in (scenario.spawn, scenario.target)]
    xy = np.vstack(
        [b.reshape(2, 2) for b in boxes] + [np.asarray(p).reshape(-1, 2) for p in points]
    )
    lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
    x0, y0, x1, y1 = scenario.config.bounds
    lo = np.maximum(lo, (x0 - 0.3, y0 - 0.3))
    hi = np.minimum(hi, (x1 + 0.3, y1 + 0.3))
    # The box becomes the data limits and the view autoscales to it: with fixed x and y limits
    # matplotlib could not widen one of them to the axes' shape (and logs that it ignores one).
    ax.dataLim = Bbox([lo, hi])
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale(enable=True, tight=True)


def mark_separation(ax, separation, colour: str, slot: int = 0) -> None:
    """Mark where a trajectory is farthest from the reference: a cross on the trajectory, a
    dotted line to the nearest point of the reference and the distance (m).

    ``separation`` has ``point`` and ``nearest`` ((x, y), m) and ``distance_m``, as
    :class:`benchmarks.metrics.Separation`. ``slot`` moves the label down by one line per
    step, so that the labels of several controllers marked near one place stay apart.
    """
    (px, py), (nx, ny) = separation.point, separation.nearest
    ax.plot([px, nx], [py, ny], ":", color=colour, lw=1.4, zorder=7)
    ax.plot([px], [py], "X", color=colour, mec="k", mew=0.6, ms=8, zorder=8)
    ax.annotate(
        f"{separation.distance_m:.2f} m",
        (px, py),
        xytext=(8, 6 - 13 * slot),
        textcoords="offset points",
        fontsize=8,
        color=colour,
        fontweight="bold",
        bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
        zorder=9,
    )


def draw_comparison(
    ax,
    scenario: Scenario,
    runs: list[tuple[str, np.ndarray, str]],
    path: np.ndarray | None = None,
    separations: dict | None = None,
    outline_every_s: float = OUTLINE_EVERY_S,
    zoom: bool = True,
    legend_fontsize: float = 7.5,
) -> None:
    """Several controllers' trajectories on one scenario, each in its :func:`controller_colour`.

    Parameters
    ----------
    ax : matplotlib Axes
    scenario : Scenario
    runs : list of (name, trace, label)
        Controller name, its trajectory (M, 4) [t s, x m, y m, psi rad] and legend label.
    path : (P, 2) array, optional
        The reference's planned (RRT*) path, m.
    separations : dict, optional
        Controller name -> where it is farthest from the reference
        (:class:`benchmarks.metrics.Separation`); marked with :func:`mark_separation`.
    outline_every_s : float
        s between hull outlines.
    zoom : bool
        Limit the axes to the trajectories, spawn and target (:func:`zoom_to`).
    """
    from matplotlib.lines import Line2D

    draw_scenario(ax, scenario)
    for i, (name, trace, label) in enumerate(runs):
        draw_trajectory(
            ax,
            scenario,
            trace[:, 1:4],
            path if i == 0 else None,
            colour=controller_colour(name),
            label=label,
            t=trace[:, 0],
            outline_every_s=outline_every_s,
        )
    marked = [(n, s) for n, s in (separations or {}).items() if s is not None]
    for slot, (name, separation) in enumerate(marked):
        mark_separation(ax, separation, controller_colour(name), slot)
    if zoom:
        points = [trace[:, 1:3] for _, trace, _ in runs]
        zoom_to(ax, scenario, points + ([path] if path is not None and len(path) else []))
    handles, _ = ax.get_legend_handles_labels()
    if marked:
        handles.append(
            Line2D(
                [],
                [],
                ls=":",
                marker="X",
                color="0.3",
                mec="k",
                label="farthest from expert's path",
            )
        )
    outlines = f"hull every {outline_every_s:g} s (its run's colour)"
    ax.legend(
        handles=handles + legend_handles(scenario, outlines),
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=legend_fontsize,
        framealpha=0.9,
    )


def save_figure(fig, out: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` to ``out`` (parent directories created) and close it; returns the path."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def plot_episode(
    scenario: Scenario,
    eta: np.ndarray,
    path: np.ndarray | None,
    out: str | Path,
    title: str = "",
) -> Path:
    """Write a PNG of one scenario and its executed trajectory; returns the path."""
    fig, ax = plt.subplots(figsize=(11, 6.5), constrained_layout=True)
    draw_scenario(ax, scenario)
    draw_trajectory(ax, scenario, eta, path)
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(
        handles=handles + legend_handles(scenario),
        loc="center left",
        bbox_to_anchor=(1.01, 0.5),
        fontsize=8,
        framealpha=0.9,
    )
    ax.set_title(
        title
        or f"scenario seed {scenario.seed}: occupied {list(scenario.occupied)}, "
        f"goal bay {scenario.goal_bay}",
        fontsize=9,
    )
    return save_figure(fig, out, dpi=130)
