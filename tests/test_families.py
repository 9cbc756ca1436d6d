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
