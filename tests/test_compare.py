"""``asvdock compare`` and the shared comparison figure pieces of asv.plotting."""

from __future__ import annotations

import json
import subprocess
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.colors import to_hex  # noqa: E402

from asv import plotting  # noqa: E402
from asv.cli import main  # noqa: E402
from asv.harbour import make_scenario  # noqa: E402
from benchmarks.compare import ROW_KEYS  # noqa: E402
from benchmarks.metrics import Separation  # noqa: E402


def _png_size(path) -> tuple[int, int]:
    from PIL import Image

    with Image.open(path) as image:
        return image.size


@pytest.mark.slow
def test_compare_writes_figure_and_table_and_empties_frechet_without_reference(tmp_path, capsys):
    """A 5 s limit: the expert (about 56 s to dock here) times out, so the similarity
    columns are empty for every row, and the command warns in the terminal and the table."""
    out, summary_path = tmp_path / "cmp", tmp_path / "s.json"
    argv = ["compare", "--index", "0", "--controllers", "mpc-handcrafted,expert"]
    argv += ["--max-time", "5", "--out", str(out), "--json", str(summary_path)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert err.count("asvdock: warning:") == 2 and "did not dock in 1 of 1" in err
    summary = json.loads(summary_path.read_text())
    assert summary["controllers"] == ["expert", "mpc-handcrafted"]  # the reference first
    assert summary["reference_docked"] is False and len(summary["warnings"]) == 2
    for row in summary["rows"]:
        assert tuple(sorted(row)) == tuple(sorted(ROW_KEYS))
        assert row["outcome"] == "timeout" and row["duration_s"] == pytest.approx(5.0)
        for key in ("frechet_to_expert_m", "dtw_to_expert_m", "max_separation_m"):
            assert row[key] is None
    table = (out / "compare_paper_test_00.md").read_text()
    assert "**Warning:**" in table and "Fréchet to expert, closed loop (m)" in table
    line = next(x for x in table.splitlines() if x.startswith("| mpc-handcrafted |"))
    assert line.split(" | ")[5:8] == ["-", "-", "-"]  # Frechet, DTW, max separation
    width, height = _png_size(summary["figure"])
    assert width > 800 and height > 800


def test_compare_of_the_expert_alone_against_itself(tmp_path):
    summary_path = tmp_path / "s.json"
    argv = ["compare", "--index", "0", "--controllers", "expert", "--out", str(tmp_path)]
    assert main([*argv, "--json", str(summary_path)]) == 0
    summary = json.loads(summary_path.read_text())
    (row,) = summary["rows"]
    assert summary["reference_docked"] and summary["warnings"] == []
    assert row["outcome"] == "docked"
    assert row["frechet_to_expert_m"] == 0.0 and row["max_separation_m"] == 0.0
    assert row["max_separation_t_s"] is None  # no place to name against itself


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--controllers", "expert,nope"], "unknown controller(s) nope"),
        (["--index", "-1"], "--index"),
        (["--max-time", "0"], "max-time"),
        (["--harbour", "missing.toml"], "missing.toml"),
    ],
)
def test_compare_bad_input_is_one_line_before_any_episode(tmp_path, capsys, extra, message):
    argv = ["compare", "--index", "0", "--out", str(tmp_path / "o"), *extra]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------ plotting
def test_controller_colours_are_fixed_distinct_and_stable_across_processes():
    known = plotting.CONTROLLER_COLOURS
    assert len(set(known.values())) == len(known)
    assert plotting.controller_colour("expert") == known["expert"]
    # Python's own hash() is salted per process: a fallback built on it would change.
    code = "from asv.plotting import controller_colour as c; print(c('my-policy'), c('x'))"
    colours = set()
    for salt in ("1", "2"):
        env = {"PYTHONHASHSEED": salt, "MPLBACKEND": "Agg"}
        run = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True
        )
        colours.add(run.stdout.strip())
    assert colours == {
        f"{plotting.controller_colour('my-policy')} {plotting.controller_colour('x')}"
    }


def _trace(xy, dt=0.5):
    xy = np.asarray(xy, dtype=float)
    return np.column_stack([dt * np.arange(len(xy)), xy, np.zeros(len(xy))])


def test_comparison_overlay_legend_zoom_and_hulls_every_two_seconds():
    scenario = make_scenario(0)
    x0, y0 = scenario.spawn[:2]
    tx, ty = scenario.target[:2]
    # 10 s at 0.5 s samples, straight from the spawn to the target.
    line = np.linspace([x0, y0], [tx, ty], 21)
    other = line + [0.3, 0.0]
    separation = Separation(0.3, 10, tuple(other[10]), tuple(line[10]))
    fig, ax = plt.subplots(figsize=(9, 6))
    plotting.draw_comparison(
        ax,
        scenario,
        [("expert", _trace(line), "expert: docked"), ("mpc-learned", _trace(other), "learned")],
        path=line[::5],
        separations={"mpc-learned": separation},
    )
    fig.canvas.draw()
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    for wanted in (
        "expert: docked",
        "learned",
        "RRT* path",
        "farthest from expert's path",
        "docking target",
        "vessel at spawn",
        "pier",
        "quay wall",
        "moored vessel",
        "hull every 2 s (its run's colour)",
    ):
        assert wanted in labels
    assert "buoy" not in labels  # not in the paper harbour
    # Zoomed: everything drawn is inside, and the view is smaller than the harbour.
    (xa, xb), (ya, yb) = ax.get_xlim(), ax.get_ylim()
    for x, y in (*line, *other, (x0, y0), (tx, ty)):
        assert xa <= x <= xb and ya <= y <= yb
    bx0, by0, bx1, by1 = scenario.config.bounds
    assert (xb - xa) * (yb - ya) < 0.5 * (bx1 - bx0) * (by1 - by0)
    # Outlines at t = 0, 2, 4, 6, 8 s and the end: six unfilled hulls per run.
    for name in ("expert", "mpc-learned"):
        colour = plotting.controller_colour(name)
        hulls = [
            p
            for p in ax.patches
            if p.get_facecolor()[3] == 0 and to_hex(p.get_edgecolor()) == colour
        ]
        assert len(hulls) == 6
    plt.close(fig)
