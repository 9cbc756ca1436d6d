"""The oracle OCP: its corridor against shapely geometry, its solution against the plant's own
numeric model and the harbour's collision test, and its tracked run in the simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import box

from asv import controllers
from asv.dataset import scenario_seed
from asv.harbour import make_scenario
from asv.planner import PlannerConfig, make_edge_checker, plan_path
from asv.reference import build_reference
from asv.sim import run_episode
from asv.vessel import CYBERSHIP_II, VesselModel
from benchmarks.oracle import OracleConfig, OracleController, corridor, solve_min_time

# Test scenario 3 of seed 0: a short docking (the expert needs about 35 s).
SCENARIO = make_scenario(scenario_seed(0, "test", 3))


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 11, 12])
def test_corridor_boxes_are_free_water_that_holds_spawn_and_target(seed):
    scenario = make_scenario(seed)
    waterway, column = corridor(scenario)
    for b in (waterway, column):
        assert box(*b).intersection(scenario.obstacle_union).area == pytest.approx(0.0, abs=1e-12)
    assert box(*column).contains(scenario.footprint(scenario.target))
    assert box(*waterway).contains(scenario.footprint(scenario.spawn))
    assert box(*column).intersects(box(*waterway))


@pytest.fixture(scope="module")
def solved():
    model = VesselModel(CYBERSHIP_II)
    checker = make_edge_checker(SCENARIO, PlannerConfig())
    plan = plan_path(SCENARIO, PlannerConfig(), checker)
    warm = build_reference(plan.points, SCENARIO.spawn[2], model, checker)
    config = OracleConfig()
    return warm, config, solve_min_time(SCENARIO, warm, config)


def test_ocp_reaches_target_at_rest_faster_than_expert_within_limits(solved):
    warm, config, sol = solved
    assert sol.status == "Solve_Succeeded"
    np.testing.assert_allclose(sol.x[0], [*SCENARIO.spawn, 0, 0, 0], atol=1e-8)
    target = np.array(SCENARIO.target)
    assert sol.x[-1, :2] == pytest.approx(target[:2], abs=1e-6)
    assert math.cos(sol.x[-1, 2] - target[2]) == pytest.approx(1.0, abs=1e-9)
    assert np.abs(sol.x[-1, 3:]).max() < 1e-6
    assert sol.duration < 0.6 * warm.duration  # the expert flies slowly on purpose
    limit = config.thrust_fraction * np.array(CYBERSHIP_II.tau_max)
    assert np.all(np.abs(sol.tau) <= limit + 1e-6)


def test_ocp_nodes_are_collision_free_with_margin(solved):
    _, config, sol = solved
    for pose in sol.x[:, :3]:
        assert not SCENARIO.in_collision(pose)
        assert SCENARIO.clearance(pose) >= config.margin - 1e-6


def test_ocp_states_follow_the_simulators_dynamics(solved):
    # Integrate each interval with the plant's numeric model (fine RK4 sub-steps): an
    # independent check that the transcription uses the one definition of the dynamics.
    _, _, sol = solved
    model = VesselModel(CYBERSHIP_II)
    for k in range(0, len(sol.tau), 7):
        h = sol.t[k + 1] - sol.t[k]
        if h < 1e-6:
            continue
        x = model.step(sol.x[k], sol.tau[k], h, substeps=20)
        x[2] = sol.x[k + 1, 2] + math.remainder(x[2] - sol.x[k + 1, 2], 2 * math.pi)
        np.testing.assert_allclose(x, sol.x[k + 1], atol=2e-3)


def test_registered_oracle_docks_in_the_simulator_near_its_ocp_time():
    import benchmarks.oracle  # noqa: F401 - registers "oracle"

    oracle = controllers.build("oracle", model=None)
    assert isinstance(oracle, OracleController)
    episode = run_episode(SCENARIO, oracle)
    assert episode.outcome == "docked", episode.message
    assert 0.8 * oracle.solution.duration <= episode.duration <= oracle.solution.duration + 5.0


def test_bad_oracle_config_is_refused():
    from asv.errors import ConfigurationError

    with pytest.raises(ConfigurationError, match="thrust_fraction"):
        OracleConfig(thrust_fraction=1.5)
    with pytest.raises(ConfigurationError, match="nodes"):
        OracleConfig(nodes=(1, 40))
