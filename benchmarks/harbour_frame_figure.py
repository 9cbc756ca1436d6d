"""The harbour's coordinate frame, drawn on the paper's harbour (docs/harbours.md).

One scenario of the paper family (:func:`asv.harbour.make_scenario`) drawn as every figure of
the project draws it (:func:`asv.plotting.draw_scenario`), with the frame's conventions on
top: the origin and the x and y axes, where the first pier and the first bay start, the
waterway, the bay numbering, the heading psi of the spawn (counter-clockwise from the x axis)
and of the docking targets (+pi/2 into a north bay, -pi/2 into a south bay).

Run ``python -m benchmarks.harbour_frame_figure`` (writes docs/results/harbour_frame.png).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Arc  # noqa: E402

from asv.harbour import Scenario, make_scenario  # noqa: E402
from asv.plotting import draw_scenario, save_figure  # noqa: E402

#: The scenario drawn: its spawn heads north-east in mid-waterway, away from the origin, so
#: that the heading's arc and the origin's marks do not overlap.
SEED = 26
OUT = Path("docs/results/harbour_frame.png")
_FRAME = "#c0392b"  # the frame's marks, apart from the harbour's own colours
_NOTE = {"fontsize": 8, "color": "#222222", "zorder": 7}


def _arrow(ax, start, end, colour: str = _FRAME, width: float = 1.6) -> None:
    ax.annotate(
        "",
        xy=end,
        xytext=start,
        arrowprops={"arrowstyle": "-|>", "color": colour, "lw": width},
        zorder=7,
    )


def draw_frame(ax, scenario: Scenario) -> None:
    """The frame's marks on an axes where ``scenario`` is drawn (world frame, m)."""
    cfg = scenario.config
    half = cfg.waterway_width / 2
    # Origin and axes: x east along the waterway, y north, from the first pier's west face.
    ax.plot(0.0, 0.0, "o", color=_FRAME, ms=5, zorder=8)
    _arrow(ax, (0.0, 0.0), (2.4, 0.0))
    _arrow(ax, (0.0, 0.0), (0.0, 2.4))
    ax.text(2.5, -0.1, "x (east)", va="top", color=_FRAME, fontsize=9, zorder=7)
    ax.text(0.15, 2.5, "y (north)", color=_FRAME, fontsize=9, zorder=7)
    ax.text(0.1, -0.25, "origin (0, 0)", ha="left", va="top", **_NOTE)
    # Where the structure starts: the first pier's west face at x = 0, the first bay at
    # x = pier_width, the row ends at x = row_length.
    for x in (0.0, cfg.pier_width, cfg.row_length):
        ax.plot([x, x], [-half - cfg.bay_depth - 0.9, half + cfg.bay_depth + 0.9], ":", lw=0.8,
                color=_FRAME, zorder=6)  # fmt: skip
    ax.text(-0.1, half + cfg.bay_depth + 1.0, "x = 0: west face of the first pier", ha="right",
            **_NOTE)  # fmt: skip
    ax.text(cfg.pier_width + 0.1, -half - cfg.bay_depth - 1.0, f"x = {cfg.pier_width:g} m: bays 0 "
            f"and {cfg.n_bays_per_side} start", va="top", **_NOTE)  # fmt: skip
    ax.text(cfg.row_length, half + cfg.bay_depth + 1.0, f"x = {cfg.row_length:g} m = row_length",
            ha="center", **_NOTE)  # fmt: skip
    # The waterway: centred on y = 0, waterway_width wide (marked beyond the east end wall).
    x_label = cfg.bounds[2] + 0.5
    _arrow(ax, (x_label, 0.0), (x_label, half), "#2c7fb8", 1.0)
    _arrow(ax, (x_label, 0.0), (x_label, -half), "#2c7fb8", 1.0)
    ax.text(x_label + 0.15, 0.4, f"waterway\n{cfg.waterway_width:g} m\n(y = ±{half:g})",
            color="#2c7fb8", fontsize=8, zorder=7)  # fmt: skip
    # Headings: psi from the x axis, counter-clockwise.
    x, y, psi = scenario.spawn
    ax.plot([x, x + 1.6], [y, y], "-", color=_FRAME, lw=0.9, zorder=7)
    _arrow(ax, (x, y), (x + 1.6 * math.cos(psi), y + 1.6 * math.sin(psi)))
    ax.add_patch(Arc((x, y), 2.0, 2.0, theta1=0.0, theta2=math.degrees(psi), color=_FRAME,
                     lw=1.0, zorder=7))  # fmt: skip
    ax.text(x + 1.3, y + 0.7, f"psi = {psi:.2f} rad\n(counter-clockwise from x)", **_NOTE)
    north = next(b for b in scenario.bays if b.side > 0 and b.index not in scenario.occupied)
    south = next(b for b in scenario.bays if b.side < 0 and b.index not in scenario.occupied)
    for bay, text in ((north, "psi = +pi/2"), (south, "psi = -pi/2")):
        bx, by, bpsi = bay.target
        _arrow(ax, (bx, by - 0.9 * math.sin(bpsi)), (bx, by + 0.9 * math.sin(bpsi)), "#2ca02c")
        ax.text(bx + 0.3, by - 0.5 * math.sin(bpsi), text, color="#2d6a2d", fontsize=8, zorder=7)
    ax.text(cfg.row_length / 2, half + cfg.bay_depth + 1.9,
            f"north row: bays 0..{cfg.n_bays_per_side - 1} west to east", ha="center",
            **_NOTE)  # fmt: skip
    ax.text(cfg.row_length / 2, -half - cfg.bay_depth - 1.9,
            f"south row: bays {cfg.n_bays_per_side}..{cfg.n_bays - 1} west to east",
            ha="center", va="top", **_NOTE)  # fmt: skip


def plot(out: Path = OUT, seed: int = SEED) -> Path:
    """Write the figure of scenario ``seed`` of the paper family to ``out``."""
    scenario = make_scenario(seed)
    fig, ax = plt.subplots(figsize=(11, 7.5), constrained_layout=True)
    draw_scenario(ax, scenario)
    draw_frame(ax, scenario)
    x0, y0, x1, y1 = scenario.config.bounds
    ax.set_xlim(x0 - 3.2, x1 + 3.2)  # room for the notes beyond the basin
    ax.set_ylim(y0 - 2.6, y1 + 2.6)
    ax.set_title(
        f"The harbour's frame (paper harbour, scenario seed {seed}: occupied bays "
        f"{list(scenario.occupied)} shaded, goal bay {scenario.goal_bay}; units m, rad)",
        fontsize=9,
    )
    return save_figure(fig, out, dpi=130)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT, help=f"PNG to write (default {OUT})")
    parser.add_argument("--seed", type=int, default=SEED, help="paper scenario drawn")
    args = parser.parse_args(argv)
    print(plot(args.out, args.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
