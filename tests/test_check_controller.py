"""The controller conformance checker (asv.sim.check_controller): it catches each kind of bad
controller with the check's name, and every registered controller passes it."""

from __future__ import annotations

import numpy as np
import pytest

from asv import controllers
from asv.check import CHECKS, ControllerCheckError, odd_states
from asv.errors import AsvError
from asv.harbour import make_scenario
from asv.sim import check_controller
from asv.vessel import CYBERSHIP_II

TAU_MAX = np.array(CYBERSHIP_II.tau_max)
SCENARIO = make_scenario(0)


class Good:
    """A PD-like controller on the body velocity: finite and bounded on every state."""

    name = "good"

    def __init__(self) -> None:
        self.ready = False

    def reset(self, scenario) -> None:
        self.ready = True
        self.k = 0

    def act(self, t, state):
        if not self.ready:
            raise RuntimeError("act() before reset()")
        self.k += 1
        nu = np.nan_to_num(np.asarray(state[3:], dtype=float), nan=0.0)
        return list(np.clip(-nu, -TAU_MAX, TAU_MAX))  # any array-like is fine

    def step_diagnostics(self):
        return {"k": self.k, "unknown": float("nan")}


class WrongShape(Good):
    def act(self, t, state):
        super().act(t, state)  # raises before reset, as it should
        return np.zeros(4)


class NanOnNanVelocity(Good):
    def act(self, t, state):
        return -np.asarray(state[3:], dtype=float)  # NaN in, NaN out


class OverLimit(Good):
    def act(self, t, state):
        super().act(t, state)
        return 2 * TAU_MAX


class RaisesOnInfHeading(Good):
    def act(self, t, state):
        if np.isinf(state[2]):
            raise OverflowError("cannot unwrap an infinite heading")
        return super().act(t, state)


class NotDeterministic(Good):
    """Keeps a counter that reset() forgets to clear."""

    calls = 0

    def reset(self, scenario):
        self.ready = True
        self.k = 0

    def act(self, t, state):
        NotDeterministic.calls += 1
        return np.array([0.001 * NotDeterministic.calls, 0.0, 0.0])


class BadDiagnostics(Good):
    def step_diagnostics(self):
        return {"solve_ms": float("inf")}


class DiagnosticsNotNumbers(Good):
    def step_diagnostics(self):
        return {"status": "ok"}


class ResetRaises(Good):
    def reset(self, scenario):
        raise ValueError("no map")


class GarbageBeforeReset(Good):
    def act(self, t, state):
        if not self.ready:
            return np.array([np.nan, 0.0, 0.0])
        return super().act(t, state)


class PoisonedByOddState(Good):
    """Answers an odd state with a finite force but keeps its NaN velocity: the next nominal
    step gets NaN."""

    def reset(self, scenario):
        super().reset(scenario)
        self.last = np.zeros(3)

    def act(self, t, state):
        nu = np.asarray(state[3:], dtype=float)
        out = np.clip(-(nu + self.last) / 2, -TAU_MAX, TAU_MAX)
        self.last = nu
        return np.nan_to_num(out, nan=0.0) if not np.all(np.isfinite(state)) else out


def test_a_good_controller_passes_every_check():
    report = check_controller(Good)
    assert report.controller == "good"
    assert set(report.checks) == set(CHECKS)
    # 2 passes of 5 nominal steps; each odd state alone, then one nominal step; then each
    # odd state between two nominal steps.
    assert report.states == 10 + len(odd_states(SCENARIO)) + 1 + 3 * len(odd_states(SCENARIO))
    assert all(f <= m for f, m in zip(report.max_abs_force, TAU_MAX, strict=True))


@pytest.mark.parametrize(
    "controller, check, words",
    [
        (WrongShape, "act_shape", "(4,)"),
        (NanOnNanVelocity, "act_bounded", "nan_velocity"),
        (OverLimit, "act_bounded", "exceeds"),
        (RaisesOnInfHeading, "act_raises", "inf_heading"),
        (NotDeterministic, "deterministic", "after the second"),
        (BadDiagnostics, "step_diagnostics", "solve_ms"),
        (DiagnosticsNotNumbers, "step_diagnostics", "status"),
        (ResetRaises, "reset", "no map"),
        (GarbageBeforeReset, "act_before_reset", "non-finite"),
    ],
)
def test_each_defect_is_named(controller, check, words):
    with pytest.raises(ControllerCheckError) as info:
        check_controller(controller)
    err = info.value
    assert isinstance(err, AsvError)
    assert err.check == check and check in CHECKS
    assert err.controller == "good"
    assert f"'good' fails check '{check}'" in str(err)
    assert words in str(err)


def test_an_odd_state_that_poisons_the_next_step_is_caught():
    with pytest.raises(ControllerCheckError, match="nominal step after the odd states"):
        check_controller(PoisonedByOddState, odd=["nan_velocity"])


def test_an_instance_and_a_bound_factor():
    # An instance is checked as it is; a bound factor of 2 admits twice the limits.
    report = check_controller(OverLimit(), bound_factor=2.0, odd=["nan_velocity"])
    assert report.max_abs_force == tuple(2 * TAU_MAX)
    with pytest.raises(ControllerCheckError, match="unknown odd states"):
        check_controller(Good(), odd=["upside_down"])


def test_a_slow_act_is_reported():
    class Slow(Good):
        def act(self, t, state):
            import time

            time.sleep(0.02)
            return super().act(t, state)

    with pytest.raises(ControllerCheckError, match="max_seconds"):
        check_controller(Slow, steps=1, max_step_seconds=0.01)


def test_odd_states_are_odd():
    states = odd_states(SCENARIO)
    assert np.isnan(states["nan_velocity"][3:]).all()
    assert np.isnan(states["nan_heading"][2]) and np.isinf(states["inf_heading"][2])
    assert states["heading_1e6"][2] == 1e6
    assert SCENARIO.in_collision(states["far_outside"])  # outside the basin
    assert np.abs(states["huge_velocity"][3:]).min() >= 100


def _shipped(name: str) -> bool:
    """Registered by the package, not by a test module registering a fixture of its own."""
    module = getattr(controllers._REGISTRY[name], "__module__", "")  # noqa: SLF001
    return not module.rpartition(".")[2].startswith("test_")


# NMPC variants build a solver (seconds; mpc-learned-fast compiles C code on first use), the
# oracle solves an OCP at every reset: slow. The expert plans in about half a second.
#: Checked in make test-acceptance (CI runs it), to keep make test's one-worker file short:
#: overlays that switch a part off (the same controller code as their base), and the rows
#: that take longest to build or to run (the oracle's OCP, MPPI, the learned route, the
#: rules, the compiled variant). make test keeps the expert, the two headline NMPCs, the
#: real-time form and the learned policies.
CI_ONLY = {
    "mpc-learned-no-observer",
    "mpc-handcrafted-no-observer",
    "mpc-learned-no-value",
    "mpc-learned-map-only",
    "mpc-learned-local",
    "mpc-handcrafted-local",
    "oracle",
    "expert-rules",
    "mpc-learned-route",
    "mpc-handcrafted-rules",
    "mppi-learned",
    "mppi-handcrafted",
    "mpc-learned-fast",
}
REGISTERED = [
    name
    if name == "expert"
    else pytest.param(
        name,
        marks=[pytest.mark.slow, *([pytest.mark.acceptance] if name in CI_ONLY else [])],
    )
    for name in controllers.names()
    if _shipped(name)
]


@pytest.mark.parametrize("name", REGISTERED)
def test_every_registered_controller_passes(name):
    assert CI_ONLY <= set(controllers.names()), "a CI_ONLY name is no longer registered"
    report = check_controller(name, SCENARIO, steps=3)
    assert report.controller == name
    assert set(report.checks) == set(CHECKS)
    assert np.all(np.array(report.max_abs_force) <= TAU_MAX + 1e-9)
