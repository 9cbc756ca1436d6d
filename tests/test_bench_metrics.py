"""Benchmark metrics against hand-computed values and shapely geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from asv.harbour import make_scenario
from benchmarks import metrics
from benchmarks.docking import EpisodeRecord
from benchmarks.report import CONTROLLER_KEYS, controller_summary, time_ratios


def test_frechet_of_parallel_lines_is_their_distance():
    x = np.linspace(0.0, 5.0, 11)
    a = np.column_stack([x, np.zeros_like(x)])
    b = np.column_stack([x, np.full_like(x, 0.7)])
    assert metrics.frechet_distance(a, b) == pytest.approx(0.7)


def test_frechet_sees_order_not_only_shape():
    # The same points walked backwards: the leash must span the whole segment.
    x = np.linspace(0.0, 4.0, 9)
    a = np.column_stack([x, np.zeros_like(x)])
    assert metrics.frechet_distance(a, a[::-1]) == pytest.approx(4.0)


def test_dtw_is_mean_matched_distance():
    x = np.linspace(0.0, 3.0, 4)
    a = np.column_stack([x, np.zeros_like(x)])
    b = np.column_stack([x, np.full_like(x, 0.5)])
    assert metrics.dtw_distance(a, b) == pytest.approx(0.5)
    # Against a 4x denser copy of the line, each dense sample matches its nearest coarse one:
    # per metre 0, 0.25, 0.5, 0.25 (3 m) plus the final 0, over 13 matched pairs.
    dense = np.column_stack([np.linspace(0.0, 3.0, 13), np.zeros(13)])
    assert metrics.dtw_distance(a, dense) == pytest.approx(3.0 / 13)


def test_path_length_of_known_polyline():
    xy = np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 0.0], [0.0, 0.0]])  # 5 + 4 + 3
    assert metrics.path_length(xy) == pytest.approx(12.0)
    assert metrics.path_length(xy[:1]) == 0.0


def test_energy_of_constant_force():
    tau = np.tile([1.0, -2.0, 0.5], (50, 1))  # |tau|^2 = 5.25, held 50 x 0.1 s
    assert metrics.control_energy(tau, 0.1) == pytest.approx(5.25 * 5.0)


def test_subsample_keeps_spacing_and_last_sample():
    t = np.arange(0.0, 2.05, 0.1)  # 21 samples, last at 2.0 s
    values = np.arange(len(t))
    ts, vs = metrics.subsample(t, values, 0.5)
    assert ts == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0])
    assert list(vs) == [0, 5, 10, 15, 20]
    ts, _ = metrics.subsample(t[:-1], values[:-1], 0.5)  # last sample off the grid is kept
    assert ts[-1] == pytest.approx(1.9)


def test_percentiles_ignore_nan_and_handle_empty():
    assert metrics.percentiles(np.array([])) == (None, None, None)
    med, p95, mx = metrics.percentiles(np.array([1.0, 2.0, np.nan, 3.0, 4.0, 100.0]))
    assert med == 3.0 and mx == 100.0
    assert p95 == pytest.approx(np.percentile([1, 2, 3, 4, 100], 95))


def test_solver_failures_from_either_convention():
    assert metrics.count_solver_failures({"solver_success": np.array([1, 0, 1, 0, 0])}) == 3
    assert metrics.count_solver_failures({"solver_failed": np.array([0, 1, 0])}) == 1
    assert metrics.count_solver_failures({"solve_ms": np.array([1.0, 2.0])}) == 0


def test_min_clearance_matches_shapely():
    scenario = make_scenario(7)
    x0, y0, x1, y1 = scenario.config.bounds
    poses = np.array([[6.0, 0.0, 0.0], [6.0, 3.0, 0.0], [6.0, -2.0, math.pi / 2]])
    expected = []
    for x, y, psi in poses:  # independent footprint: the hull drawn by hand
        c, s = math.cos(psi), math.sin(psi)
        half_l, half_b = scenario.vessel_length / 2, scenario.vessel_beam / 2
        body = [(-half_l, -half_b), (half_l / 2, -half_b), (half_l, 0), (half_l / 2, half_b)]
        body.append((-half_l, half_b))
        hull = Polygon([(x + c * bx - s * by, y + s * bx + c * by) for bx, by in body])
        expected.append(hull.distance(scenario.obstacle_union))
    assert metrics.min_clearance(scenario, poses) == pytest.approx(min(expected))


def _record(scenario, controller, time_to_dock, status="docked", **kw):
    base = dict(
        scenario=scenario,
        controller=controller,
        scenario_seed=scenario,
        goal_bay=0,
        outcome=status,
        status=status,
        message="",
        n_steps=10,
        duration_s=time_to_dock or 150.0,
        time_to_dock_s=time_to_dock,
        path_length_m=10.0,
        energy=1.0,
        final_pos_err_m=0.1,
        final_heading_err_deg=1.0,
        min_clearance_m=0.5,
        solver_failures=0,
        frechet_to_expert_m=0.2,
        dtw_to_expert_m=0.1,
        step_ms=np.array([1.0, 2.0, 3.0]),
    )
    base.update(kw)
    return EpisodeRecord(**base)


def test_time_ratio_and_summary_by_hand():
    records = [
        _record(0, "oracle", 10.0),
        _record(1, "oracle", None, status="error"),  # no oracle time: excluded from ratios
        _record(0, "mpc", 30.0, path_length_m=12.0),
        _record(1, "mpc", 40.0, path_length_m=14.0),
        _record(2, "mpc", None, status="collision"),
    ]
    ratios = time_ratios(records)
    assert ratios[(0, "mpc")] == pytest.approx(3.0)
    assert ratios[(1, "mpc")] is None and ratios[(2, "mpc")] is None
    summary = controller_summary([r for r in records if r.controller == "mpc"], ratios)
    assert tuple(summary) == CONTROLLER_KEYS
    assert summary["success_rate"] == pytest.approx(2 / 3)
    assert summary["collision_rate"] == pytest.approx(1 / 3)
    assert summary["time_to_dock_s_median"] == pytest.approx(35.0)  # docked only
    assert summary["path_length_m_median"] == pytest.approx(13.0)
    assert summary["time_ratio_to_oracle_median"] == pytest.approx(3.0)
    assert summary["time_ratio_episodes"] == 1
    assert summary["solve_ms_median"] == pytest.approx(2.0)  # pooled act() times


def test_the_ratio_tail_and_the_farthest_timeout_by_hand():
    """p90 by linear interpolation over the docked episodes' ratios, their max, and the
    largest final distance among timeouts (collisions and docked episodes do not count)."""
    records = [_record(i, "oracle", 10.0) for i in range(6)]
    records += [_record(i, "mpc", t) for i, t in enumerate((10.0, 20.0, 30.0, 40.0))]
    records += [
        _record(4, "mpc", None, status="timeout", final_pos_err_m=3.5),
        _record(5, "mpc", None, status="timeout", final_pos_err_m=0.4),
        _record(6, "mpc", None, status="collision", final_pos_err_m=9.0),
    ]
    ratios = time_ratios(records)
    summary = controller_summary([r for r in records if r.controller == "mpc"], ratios)
    # ratios 1, 2, 3, 4: the 90th percentile lies 0.7 of the way from 3 to 4
    assert summary["time_ratio_to_oracle_p90"] == pytest.approx(3.7)
    assert summary["time_ratio_to_oracle_max"] == pytest.approx(4.0)
    assert summary["timeout_pos_err_m_max"] == pytest.approx(3.5)
    docked_only = controller_summary([r for r in records[6:10]], ratios)
    assert docked_only["timeout_pos_err_m_max"] is None


# ------------------------------------------------------------------ trajectory comparison
def _line(*points):
    return np.asarray(points, dtype=float)


def test_max_separation_is_to_the_reference_polyline_not_its_samples():
    reference = _line((0, 0), (5, 0), (10, 0))  # sparse samples of the x axis
    # (2.5, 0.3) is 2.5 m from the nearest reference sample but 0.3 m from the polyline.
    xy = _line((0, 0), (2.5, 0.3), (5, 2.0), (7, 1.0), (10, 0))
    sep = metrics.max_separation(xy, reference)
    assert sep.distance_m == pytest.approx(2.0)
    assert sep.index == 2 and sep.point == (5.0, 2.0)
    assert sep.nearest == pytest.approx((5.0, 0.0))


def test_max_separation_beyond_the_reference_end_and_degenerate_inputs():
    reference = _line((0, 0), (10, 0))
    sep = metrics.max_separation(_line((5, 1.5), (12, 0)), reference)
    assert sep.distance_m == pytest.approx(2.0) and sep.index == 1
    assert sep.nearest == pytest.approx((10.0, 0.0))  # the reference's end point
    point = metrics.max_separation(_line((3, 4), (0, 1)), _line((0, 0), (0, 0)))
    assert point.distance_m == pytest.approx(5.0) and point.nearest == (0.0, 0.0)
    assert metrics.max_separation(np.zeros((0, 2)), reference) is None
    assert metrics.max_separation(reference, np.zeros((0, 2))) is None


def test_heading_to_course_by_hand():
    t = np.arange(5) * 0.5
    along_x = np.column_stack([0.2 * t, np.zeros(5)])
    cases = {  # heading psi while moving +x at 0.2 m/s -> expected offset (rad)
        0.0: 0.0,  # bow first
        math.pi / 2: -math.pi / 2,  # crabbing to starboard
        math.pi: math.pi,  # astern
    }
    for psi, expected in cases.items():
        eta = np.column_stack([along_x, np.full(5, psi)])
        assert metrics.heading_to_course(t, eta) == pytest.approx(np.full(5, expected))
        assert metrics.ground_velocity(t, eta) == pytest.approx(np.tile([0.2, 0.0], (5, 1)))
    still = np.column_stack([np.ones(5), np.ones(5), np.zeros(5)])
    assert np.isnan(metrics.heading_to_course(t, still)).all()


def _traced(scenario, controller, status, xy, **kw):
    xy = np.asarray(xy, dtype=float)
    trace = np.column_stack([0.5 * np.arange(len(xy)), xy, np.zeros(len(xy))])
    docked = status == "docked"
    return _record(scenario, controller, 20.0 if docked else None, status=status, trace=trace, **kw)


def _two_scenarios():
    """Scenario 0: the expert timed out (its path cut off); scenario 1: it docked."""
    return [
        _traced(0, "expert", "timeout", [(0, 0), (1, 0)], frechet_to_expert_m=0.0),
        _traced(0, "mpc", "docked", [(0, 0), (4, 0)], frechet_to_expert_m=3.0),
        _traced(1, "expert", "docked", [(0, 0), (4, 0)], frechet_to_expert_m=0.0),
        _traced(1, "mpc", "docked", [(0, 0), (2, 0.5), (4, 0)], frechet_to_expert_m=0.5),
    ]


def test_similarity_is_empty_where_the_reference_did_not_dock(tmp_path):
    from benchmarks.config import BenchConfig
    from benchmarks.report import markdown_table, scenario_table, summarise, write_csv

    config = BenchConfig(scenarios=2, controllers=("mpc",), oracle=False, max_time=40.0)
    summary = summarise(_two_scenarios(), config)
    rows = {(e["scenario"], e["controller"]): e for e in summary["episodes"]}
    for who in ("expert", "mpc"):
        assert rows[(0, who)]["frechet_to_expert_m"] is None
        assert rows[(0, who)]["dtw_to_expert_m"] is None
        assert rows[(0, who)]["max_separation_m"] is None
    assert rows[(1, "mpc")]["frechet_to_expert_m"] == pytest.approx(0.5)
    assert rows[(1, "mpc")]["max_separation_m"] == pytest.approx(0.5)  # (2, 0.5) off the x axis
    assert rows[(1, "expert")]["max_separation_m"] == pytest.approx(0.0)
    # The median leaves scenario 0 out: 0.5, not the median of 3.0 and 0.5.
    assert summary["controllers"]["mpc"]["frechet_to_expert_m_median"] == pytest.approx(0.5)
    mpc_line = next(line for line in markdown_table(summary).splitlines() if "| mpc |" in line)
    assert mpc_line.rstrip(" |").split(" | ")[-2:] == ["0.50", "0.10"]  # Frechet, DTW
    first = next(
        line for line in scenario_table(summary["episodes"]).splitlines() if "| 0 |" in line
    )
    assert first.rstrip(" |").split(" | ")[-2:] == ["-", "-"]
    write_csv(tmp_path / "e.csv", summary)
    import csv

    csv_rows = list(csv.DictReader(open(tmp_path / "e.csv")))
    assert csv_rows[1]["frechet_to_expert_m"] == "" and csv_rows[1]["max_separation_m"] == ""
    assert float(csv_rows[3]["frechet_to_expert_m"]) == pytest.approx(0.5)
    # Warned twice: --max-time 40 s is below the paper expert's median, and scenario 0.
    assert len(summary["warnings"]) == 2
    assert "62.1 s" in summary["warnings"][0] and "0 (timeout)" in summary["warnings"][1]


def test_max_time_warning_only_below_the_family_median():
    from benchmarks.report import EXPERT_MEDIAN_TIME_S, max_time_warning

    assert max_time_warning("paper", None, 40.0) is not None
    assert max_time_warning("paper", None, 150.0) is None
    assert max_time_warning("varied", None, EXPERT_MEDIAN_TIME_S["varied"]) is None
    assert max_time_warning("varied", None, 100.0) is not None
    assert max_time_warning("paper", object(), 10.0) is None  # a user's harbour: unknown


def test_terminal_table_is_compact():
    from benchmarks.config import BenchConfig
    from benchmarks.report import summarise, terminal_table

    config = BenchConfig(scenarios=2, controllers=("mpc",), oracle=False)
    lines = terminal_table(summarise(_two_scenarios(), config)).splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header == ["controller", "success", "time (s)", "ratio", "Frechet (m)", "step ms"]
    mpc = [c.strip() for c in lines[3].strip("|").split("|")]
    assert mpc == ["mpc", "100 %", "20.0", "-", "0.50", "2.00"]
    assert len({len(line) for line in lines}) == 1  # aligned columns
