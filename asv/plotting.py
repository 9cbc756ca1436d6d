"""Figures of the harbour, a scenario and an executed trajectory (matplotlib, no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # figures are written to files; no display on these machines
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402

from asv.harbour import Scenario, hull_polygon  # noqa: E402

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
    x0, y0, x1, y1 = scenario.config.bounds
    ax.set_xlim(x0 - 0.3, x1 + 0.3)
    ax.set_ylim(y0 - 0.3, y1 + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")


def draw_trajectory(
    ax,
    scenario: Scenario,
    eta: np.ndarray,
    path: np.ndarray | None = None,
    outline_every_m: float = 1.0,
    colour: str = "#1f77b4",
    label: str = "executed",
) -> None:
    """Planned path (dashed), executed trajectory and hull outlines about every metre."""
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
    # Outlines spaced by distance travelled, not time: turns on the spot would pile them up.
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(eta[:, :2], axis=0).T))])
    marks = np.searchsorted(travelled, np.arange(0.0, travelled[-1], outline_every_m))
    for pose in [*eta[marks], eta[-1]]:
        hull = hull_polygon(scenario.vessel_length, scenario.vessel_beam, tuple(pose))
        _patch(ax, hull, facecolor="none", edgecolor=colour, lw=0.6, alpha=0.8, zorder=3)


def _legend_handles(scenario: Scenario | None = None):
    from matplotlib.patches import Patch

    handles = [
        Patch(facecolor="#f4cccc", edgecolor="#9fb3c8", label="occupied bay"),
        Patch(facecolor="#c44e52", label="moored vessel"),
        Patch(facecolor="#d9ead3", edgecolor="#9fb3c8", label="goal bay (nearest free)"),
        Patch(facecolor="#7f7f7f", label="pier"),
        Patch(facecolor="#1f77b4", edgecolor="k", label="vessel at spawn"),
        Patch(facecolor="none", edgecolor="#2ca02c", ls="--", label="docking target"),
    ]
    kinds = {o.kind for o in scenario.obstacles} if scenario is not None else set()
    handles += [Patch(facecolor=_COLOURS[k], label=_LABELS[k]) for k in _LABELS if k in kinds]
    return handles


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
        handles=handles + _legend_handles(scenario),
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
