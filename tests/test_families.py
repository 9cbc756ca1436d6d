"""Harbour families: the frozen ``paper`` family, the ``varied`` sampler, the registry."""

from __future__ import annotations

import hashlib
import json

import pytest

from asv.harbour import make_scenario

# Computed on the code before harbour families existed (commit 451fb42): the paper family
# must keep giving exactly these scenarios, or the paper's figures and results change.
PAPER_PINS = [
    (
        0,
        (10.75924287040327, 2.0637778863886087, 0.6700123395200417),
        (2, 3, 4, 6),
        1,
        "1f7d45fe40048f94",
    ),
    (
        7,
        (4.601995418934705, 1.867767226981309, -3.108509769305549),
        (3, 4, 6, 7),
        1,
        "01f8b5737d81b3a2",
    ),
    (
        1680122868,  # scenario_seed(0, "test", 3), a dataset's seed
        (8.234933911061916, -1.8499181059292908, -0.8956837592142657),
        (0, 2, 3, 4),
        6,
        "5ffd898910597625",
    ),
]


def _obstacle_digest(scenario) -> str:
    obs = json.dumps([[o.kind, list(o.polygon.exterior.coords)] for o in scenario.obstacles])
    return hashlib.sha256(obs.encode()).hexdigest()[:16]


@pytest.mark.parametrize(("seed", "spawn", "occupied", "goal", "digest"), PAPER_PINS)
def test_paper_scenarios_are_bit_for_bit_those_of_before(seed, spawn, occupied, goal, digest):
    scenario = make_scenario(seed)
    assert scenario.spawn == spawn  # exact floats
    assert scenario.occupied == occupied
    assert scenario.goal_bay == goal
    assert _obstacle_digest(scenario) == digest


def test_plant_and_episode_start_with_the_spawn_velocity():
    import dataclasses

    import numpy as np

    from asv.sim import Plant

    nu0 = (0.2, -0.1, 0.05)
    sc = dataclasses.replace(make_scenario(4), spawn_velocity=nu0)
    state = Plant().reset(sc)
    np.testing.assert_array_equal(state, [*sc.spawn, *nu0])
    np.testing.assert_array_equal(Plant().reset(make_scenario(4))[3:], 0.0)


# ------------------------------------------------------------------------------ varied family
import math  # noqa: E402

import numpy as np  # noqa: E402
import shapely  # noqa: E402
from shapely.geometry import LineString, Point  # noqa: E402

from asv.errors import ConfigurationError  # noqa: E402
from asv.families import (  # noqa: E402
    BLOCKING_KINDS,
    CLUTTER_KINDS,
    FAMILIES,
    VARIED,
    draw_varied,
    family_of_index,
    family_scenario,
    scenario_for,
)
from asv.harbour import harbour_bays, scenario_from_dict, scenario_to_dict  # noqa: E402
from asv.planner import PlannerConfig, footprint_radius, pre_docking_point  # noqa: E402
from asv.shortest_path import FreeSpace  # noqa: E402
from asv.vessel import CYBERSHIP_II  # noqa: E402

VARIED_SEEDS = range(1000, 1030)  # not the seeds looked at while the sampler was written
RADIUS = footprint_radius(CYBERSHIP_II.length, CYBERSHIP_II.beam) + PlannerConfig().safety_margin


@pytest.fixture(scope="module")
def varied():  # about 10 s
    return [draw_varied(s) for s in VARIED_SEEDS]


@pytest.mark.slow
def test_varied_layouts_stay_in_their_ranges_and_cover_them(varied):
    cfgs = [d.scenario.config for d in varied]
    for name, (lo, hi) in (
        ("bay_width", VARIED.bay_width),
        ("bay_depth", VARIED.bay_depth),
        ("waterway_width", VARIED.waterway_width),
        ("pier_width", VARIED.pier_width),
    ):
        values = np.array([getattr(c, name) for c in cfgs])
        assert values.min() >= lo and values.max() <= hi, name
        # Drawn across the range, not stuck in a corner of it.
        assert values.max() - values.min() > 0.6 * (hi - lo), name
    n = [c.n_bays_per_side for c in cfgs]
    assert min(n) >= 2 and max(n) <= 6 and len(set(n)) >= 4
    for d in varied:
        sc = d.scenario
        assert len(sc.occupied) == sc.config.n_occupied
        share = len(sc.occupied) / sc.config.n_bays
        # 25-75 % of the bays, rounded to whole bays and leaving one free.
        assert 0.25 - 0.5 / sc.config.n_bays <= share <= 0.75 + 0.5 / sc.config.n_bays
        assert sc.goal_bay not in sc.occupied
        assert sc.family == "varied"


@pytest.mark.slow
def test_varied_clutter_is_in_the_waterway_and_of_every_kind(varied):
    kinds = set()
    for d in varied:
        sc = d.scenario
        half = sc.config.waterway_width / 2
        x0, _, x1, _ = sc.config.bounds
        clutter = [o for o in sc.obstacles if o.kind in CLUTTER_KINDS]
        assert clutter, f"seed {sc.seed} has no clutter"
        for o in clutter:
            bx0, by0, bx1, by1 = o.polygon.bounds
            assert -half - 1e-9 <= by0 and by1 <= half + 1e-9 and x0 < bx0 and bx1 < x1
            kinds.add(o.kind)
    assert kinds == set(CLUTTER_KINDS)


@pytest.mark.slow
def test_varied_spawn_is_clear_with_a_moving_start(varied):
    speeds, away = [], 0
    for d in varied:
        sc = d.scenario
        union = shapely.union_all([o.polygon for o in sc.obstacles])
        foot = sc.footprint(sc.spawn)
        assert not sc.in_collision(sc.spawn)
        assert foot.distance(union) >= sc.config.spawn_clearance
        # The planner's point test: the centre keeps the grown radius (plus its lattice error).
        assert Point(sc.spawn[:2]).distance(union) >= RADIUS + 0.045
        u, v, r = sc.spawn_velocity
        speeds.append(math.hypot(u, v))
        assert abs(r) <= VARIED.spawn_yaw_rate
        c, s = math.cos(sc.spawn[2]), math.sin(sc.spawn[2])
        world = np.array([c * u - s * v, s * u + c * v])
        to_goal = np.subtract(sc.target[:2], sc.spawn[:2])
        away += float(world @ to_goal) < 0
    assert min(speeds) >= VARIED.spawn_speed[0] - 1e-12
    assert max(speeds) <= VARIED.spawn_speed[1] + 1e-12
    assert 0.2 * len(varied) <= away <= 0.8 * len(varied)  # some starts move away from the goal


@pytest.mark.slow
def test_varied_goal_is_the_nearest_free_bay_by_water(varied):
    """Reference: a second shortest-path computation per free bay with shapely checks."""
    bends = 0
    for d in varied[:8]:
        sc = d.scenario
        free = FreeSpace([o.polygon for o in sc.obstacles], sc.config.bounds, RADIUS + 0.06)
        union = shapely.union_all([o.polygon for o in sc.obstacles])
        best = None
        for bay in harbour_bays(sc.config):
            if bay.index in sc.occupied:
                continue
            a = (bay.target[0], bay.side * (sc.config.waterway_width / 2 - 1.3))
            if not free.contains(a) or union.distance(LineString([a, bay.target[:2]])) < RADIUS:
                continue
            try:
                length = free.path(sc.spawn[:2], a).length
            except Exception:  # noqa: BLE001 (unreachable bay: skipped, as the sampler does)
                continue
            if best is None or length < best[0] - 1e-9:
                best = (length, bay.index)
        assert best is not None and sc.goal_bay == best[1], sc.seed
        path = free.path(sc.spawn[:2], pre_docking_point(sc, 1.3))
        bends += path.bends > 0
    assert bends >= 2  # clutter makes paths bend


@pytest.mark.slow
def test_varied_has_long_paths_from_the_far_end(varied):
    lengths = [
        math.dist(d.scenario.spawn[:2], d.scenario.target[:2]) for d in varied
    ]  # a lower bound of the path length
    assert max(lengths) >= 10.0
    assert np.median(lengths) >= 4.0


@pytest.mark.slow
def test_varied_blocking_item_lies_across_the_straight_way_to_the_goal(varied):
    """The sampler puts an anchored boat, a pontoon or a line of buoys across the straight way
    from the spawn to the goal's pre-docking point. Measured over these 60 scenarios: the
    way to the final goal is cut by such an item in 26 (43 %). The rest: no block drawn
    (BLOCK_SHARE, 11), a way under 4.7 m with no room for one (14), the block made another bay
    nearer by water (9, so the final straight way is another). With the item placed at random
    instead (same count and kinds, tried by hand), 3 of 60 (5 %) are cut."""
    scenarios = [d.scenario for d in varied] + [draw_varied(s).scenario for s in range(1030, 1060)]
    cut = 0
    for sc in scenarios:
        way = LineString([sc.spawn[:2], pre_docking_point(sc, PlannerConfig().approach_distance)])
        cut += any(way.intersects(o.polygon) for o in sc.obstacles if o.kind in BLOCKING_KINDS)
    assert len(scenarios) == 60
    assert cut >= 23, f"{cut} of 60 straight ways cut"  # 38 %, a little below the 43 % measured


@pytest.mark.slow
def test_varied_is_deterministic_and_round_trips(varied):
    again = draw_varied(VARIED_SEEDS[3])
    assert again.scenario == varied[3].scenario
    assert again.rejected == varied[3].rejected
    sc = varied[3].scenario
    back = scenario_from_dict(json.loads(json.dumps(scenario_to_dict(sc))))
    assert back == sc and back.spawn_velocity == sc.spawn_velocity
    assert [o.kind for o in back.obstacles] == [o.kind for o in sc.obstacles]


def test_registry_and_mixed_index():
    assert set(FAMILIES) == {"paper", "varied"}
    assert family_scenario("paper", 5) == make_scenario(5)
    assert family_scenario("varied", 5) == draw_varied(5).scenario
    assert [family_of_index("mixed", i) for i in range(4)] == ["paper", "varied"] * 2
    assert scenario_for("mixed", 9, index=2) == make_scenario(9)
    assert scenario_for("mixed", 9, index=3).family == "varied"
    with pytest.raises(ConfigurationError, match="unknown harbour family 'harbor'.*paper"):
        family_scenario("harbor", 0)
    with pytest.raises(ConfigurationError, match="seed"):
        draw_varied(-1)


# ---------------------------------------------------------------------- command line, configs
from pathlib import Path  # noqa: E402

from asv.cli import main  # noqa: E402
from asv.dataset import GenerationConfig, load, load_manifest, scenario_seed  # noqa: E402
from benchmarks.config import BenchConfig, scenario_of  # noqa: E402

MARINA = Path(__file__).resolve().parents[1] / "examples" / "harbours" / "marina.toml"


@pytest.mark.slow
def test_generate_mixed_records_the_family_per_index_and_in_the_manifest(tmp_path):
    out = tmp_path / "mixed"
    args = ["generate", "--out", str(out), "--n-train", "2", "--n-test", "0"]
    assert main([*args, "--family", "mixed", "--no-progress"]) == 0
    manifest = load_manifest(out)
    assert manifest["family"] == "mixed" and manifest["harbour_file"] is None
    demos = load(out, "train")
    assert [d.scenario.family for d in demos] == ["paper", "varied"]
    # The varied demonstration starts with its spawn velocity, recorded in nu[0].
    np.testing.assert_array_equal(demos[1].nu[0], demos[1].scenario.spawn_velocity)
    seed = scenario_seed(0, "train", 1, demos[1].attempt)
    assert demos[1].scenario == draw_varied(seed).scenario


def test_family_and_harbour_enter_the_fingerprint():
    from asv.harbour_file import load_harbour

    paper = GenerationConfig().fingerprint()
    assert GenerationConfig(family="varied").fingerprint() != paper
    marina = GenerationConfig(harbour_spec=load_harbour(MARINA))
    assert marina.fingerprint() not in (paper, GenerationConfig(family="varied").fingerprint())
    with pytest.raises(Exception, match="unknown harbour family 'nope'"):
        GenerationConfig(family="nope")


def test_bench_scenarios_follow_the_family_and_harbour():
    from asv.harbour_file import load_harbour
    from benchmarks.definitions import row_definitions

    paper = BenchConfig()
    assert scenario_of(paper, 2) == make_scenario(scenario_seed(0, "test", 2))
    assert "family" not in paper.result_settings()  # earlier paper results still resume
    varied = BenchConfig(family="varied")
    assert scenario_of(varied, 2) == draw_varied(scenario_seed(0, "test", 2)).scenario
    assert varied.result_settings()["family"] == "varied"
    marina = BenchConfig(harbour=load_harbour(MARINA))
    assert scenario_of(marina, 0).family == "marina"
    # The harbour's fields define every row (benchmarks.definitions): an edited harbour
    # file reruns them, where another family is other settings.
    assert "harbour" not in marina.result_settings()
    assert row_definitions(marina)["expert"] != row_definitions(paper)["expert"]
    with pytest.raises(ConfigurationError, match="unknown harbour family"):
        BenchConfig(family="mixed")


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["generate", "--family", "varied", "--harbour", str(MARINA)], "give one of them"),
        (["bench", "--family", "varied", "--harbour", str(MARINA)], "give one of them"),
        (["generate", "--harbour", "/nope.toml"], "--harbour /nope.toml: no such file"),
        (["bench", "--harbour", "/nope.toml"], "--harbour /nope.toml: no such file"),
        (["plot", "--data", "d", "--family", "varied"], "with --seed, not --data"),
        (["plot", "--seed", "1", "--harbour", "/nope.toml"], "no such file"),
        (["generate", "--family", "harbour"], "invalid choice"),
    ],
)
def test_family_options_refuse_bad_input_in_one_line(tmp_path, capsys, argv, message):
    if argv[0] == "generate":
        argv = [*argv, "--out", str(tmp_path / "data")]
    elif argv[0] == "bench":
        argv = [*argv, "--out", str(tmp_path / "bench"), "--no-progress"]
    else:
        argv = [*argv, "--out", str(tmp_path / "fig.png")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("asvdock: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "data").exists() and not (tmp_path / "bench").exists()


@pytest.mark.slow
def test_plot_draws_a_varied_scenario(tmp_path):
    out = tmp_path / "varied.png"
    summary = tmp_path / "plot.json"
    assert (
        main(
            ["plot", "--seed", "3", "--family", "varied", "--out", str(out)]
            + ["--json", str(summary)]
        )
        == 0
    )
    assert out.stat().st_size > 10_000
    assert json.loads(summary.read_text())["family"] == "varied"


@pytest.mark.parametrize(
    ("extra", "limit"),
    [([], 150.0), (["--family", "varied"], 300.0), (["--harbour", str(MARINA)], 300.0)]
    + [(["--family", "varied", "--max-time", "200"], 200.0)],
)
def test_generate_time_limit_follows_the_family(tmp_path, extra, limit):
    out = tmp_path / "empty"
    argv = ["generate", "--out", str(out), "--n-train", "0", "--n-test", "0", "--no-progress"]
    assert main([*argv, *extra]) == 0
    manifest = load_manifest(out)
    assert manifest["plant"]["max_time"] == limit
    if not extra:  # the default dataset's fingerprint does not change with families
        assert manifest["config_sha256"] == GenerationConfig(n_train=0, n_test=0).fingerprint()
