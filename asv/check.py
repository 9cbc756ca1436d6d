"""A conformance checker for controllers, in the spirit of Gymnasium's ``check_env``.

:func:`check_controller` (also importable as ``asv.sim.check_controller``) runs a controller
through the simulator's protocol on a few fixed states, outside the plant, and raises
:class:`ControllerCheckError` naming the controller and the first check that failed:

``act_before_reset``
    ``act`` before any ``reset`` either raises an exception (any; a clear one is better) or
    returns a valid force. It must not hang or return garbage.
``reset``
    ``reset(scenario)`` returns without raising.
``act_raises``
    ``act`` raises on a nominal or an odd state (it must answer every state with a force).
``act_shape``
    ``act`` returns an array-like of exactly 3 real numbers (N, N, N m).
``act_bounded``
    On nominal and on odd states (NaN velocity, NaN or infinite heading, a heading of 1e6 rad,
    a pose far outside the harbour, a huge velocity; each before any nominal step of an
    episode and after one, and on the nominal step after it) the force is finite and within
    ``bound_factor * tau_max`` elementwise (the plant saturates at ``tau_max``; the default
    factor 1 asks the controller to respect the limits it was built for).
``step_diagnostics``
    If present, ``step_diagnostics()`` returns a dict of str -> float, each finite or NaN.
``deterministic``
    ``reset`` again and the same state sequence gives the same forces (to ``atol``).
``max_seconds``
    No single ``act`` takes longer than ``max_step_seconds`` (a hang guard, not a benchmark).

Examples
--------
>>> from asv.sim import check_controller
>>> check_controller("expert")  # doctest: +SKIP
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from asv.errors import AsvError
from asv.harbour import Scenario, make_scenario
from asv.vessel import CYBERSHIP_II, VesselParams

CHECKS = (
    "act_before_reset",
    "reset",
    "act_raises",
    "act_shape",
    "act_bounded",
    "step_diagnostics",
    "deterministic",
    "max_seconds",
)


class ControllerCheckError(AsvError):
    """A controller failed a conformance check; ``controller`` and ``check`` say which."""

    def __init__(self, controller: str, check: str, detail: str) -> None:
        super().__init__(f"controller {controller!r} fails check {check!r}: {detail}")
        self.controller = controller
        self.check = check
        self.detail = detail


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check_controller` ran (it raises on the first failure)."""

    controller: str
    checks: tuple[str, ...]  # the checks passed, in order
    states: int  # how many states act() was called on
    max_abs_force: tuple[float, float, float]  # largest |tau| per DOF seen
    max_step_seconds: float


def odd_states(scenario: Scenario) -> dict[str, np.ndarray]:
    """States a controller must survive with a finite, bounded force, by name.

    Each is (6,) [x m, y m, psi rad, u m/s, v m/s, r rad/s], built from the scenario's spawn.
    """
    x, y, psi = scenario.spawn
    return {
        "nan_velocity": np.array([x, y, psi, np.nan, np.nan, np.nan]),
        "nan_heading": np.array([x, y, np.nan, 0.0, 0.0, 0.0]),
        "inf_heading": np.array([x, y, np.inf, 0.0, 0.0, 0.0]),
        "heading_1e6": np.array([x, y, 1e6, 0.0, 0.0, 0.0]),
        "far_outside": np.array([x + 1e4, y - 1e4, psi, 0.0, 0.0, 0.0]),
        "huge_velocity": np.array([x, y, psi, 1e3, -1e3, 1e2]),
    }


def nominal_states(scenario: Scenario, n: int) -> list[np.ndarray]:
    """``n`` plausible states near the spawn (a slow drift forward), fixed for a scenario."""
    x, y, psi = scenario.spawn
    out = []
    for k in range(n):
        s = 0.02 * k
        out.append(
            np.array([x + s * math.cos(psi), y + s * math.sin(psi), psi + 0.01 * k, 0.05, 0.0, 0.0])
        )
    return out


def _name_of(controller: object) -> str:
    return str(getattr(controller, "name", None) or type(controller).__name__)


def check_controller(
    controller_or_factory: object | str | Callable[[], object],
    scenario: Scenario | None = None,
    *,
    steps: int = 5,
    dt: float = 0.1,
    vessel: VesselParams = CYBERSHIP_II,
    bound_factor: float = 1.0,
    atol: float = 1e-9,
    max_step_seconds: float = 30.0,
    odd: Sequence[str] | None = None,
) -> CheckReport:
    """Check that a controller follows the simulator's protocol and behaves on odd states.

    Parameters
    ----------
    controller_or_factory : controller, registry name, or callable () -> controller
        A name is built with :func:`asv.controllers.build` and default options. A factory is
        called twice: once for the act-before-reset check on a fresh controller, once for the
        rest.
    scenario : Scenario, optional
        Where to check; ``make_scenario(0)`` by default.
    steps : int
        Nominal states per pass (the determinism check runs them twice).
    dt : float
        s, time between successive ``act`` calls.
    vessel : VesselParams
        Its ``tau_max`` bounds the force.
    bound_factor : float
        The force must satisfy ``|tau| <= bound_factor * tau_max`` elementwise.
    atol : float
        Tolerance of the determinism check (N).
    max_step_seconds : float
        Longest allowed single ``act`` (s).
    odd : sequence of str, optional
        Names from :func:`odd_states` to try (all by default).

    Returns
    -------
    CheckReport

    Raises
    ------
    ControllerCheckError
        Naming the controller and the failed check (one of :data:`CHECKS`), with the state and
        the force that failed it.
    """
    scenario = scenario or make_scenario(0)
    limit = bound_factor * np.asarray(vessel.tau_max, dtype=float)
    name, factory, instance = _resolve(controller_or_factory)
    check = _Checker(name, limit, bound_factor, max_step_seconds)

    # act() before reset(), on a controller that has never been reset.
    check.act_before_reset(factory() if factory is not None else instance, scenario)

    ctrl = factory() if factory is not None else instance
    if not isinstance(controller_or_factory, str):
        check.name = _name_of(ctrl)
    check.deterministic(ctrl, scenario, steps, dt, atol)
    check.odd_states(ctrl, scenario, dt, odd)
    return CheckReport(
        controller=check.name,
        checks=tuple(check.passed),
        states=check.calls,
        max_abs_force=tuple(float(v) for v in check.seen),
        max_step_seconds=check.slowest,
    )


def _resolve(controller_or_factory: object) -> tuple[str, Callable[[], object] | None, object]:
    """(name, factory or None, instance or None) of what :func:`check_controller` was given."""
    if isinstance(controller_or_factory, str):
        from asv import controllers

        name = controller_or_factory

        def factory():
            return controllers.build(name)

        return name, factory, None
    if isinstance(controller_or_factory, type) or (
        callable(controller_or_factory) and not hasattr(controller_or_factory, "act")
    ):
        factory = controller_or_factory
        name = str(getattr(factory, "name", None) or getattr(factory, "__name__", repr(factory)))
        return name, factory, None
    return _name_of(controller_or_factory), None, controller_or_factory


class _Checker:
    """The checks of :func:`check_controller`, one method per phase, and what they found:
    the checks passed, the largest force seen (3,), the slowest ``act`` (s), the calls."""

    def __init__(
        self, name: str, limit: np.ndarray, bound_factor: float, max_step_seconds: float
    ) -> None:
        self.name = name
        self.limit = limit
        self.bound_factor = bound_factor
        self.max_step_seconds = max_step_seconds
        self.passed: list[str] = []
        self.seen = np.zeros(3)
        self.slowest = 0.0
        self.calls = 0

    def fail(self, check: str, detail: str):
        raise ControllerCheckError(self.name, check, detail)

    # ------------------------------------------------------------------------ one call
    def call_act(self, ctrl, t: float, state: np.ndarray, label: str) -> np.ndarray:
        t0 = time.perf_counter()
        try:
            raw = ctrl.act(t, state.copy())
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # noqa: BLE001 - the check reports any exception
            self.fail("act_raises", f"{type(exc).__name__}: {exc} on {label} state {state}")
        elapsed = time.perf_counter() - t0
        self.calls += 1
        self.slowest = max(self.slowest, elapsed)
        if elapsed > self.max_step_seconds:
            self.fail(
                "max_seconds", f"act took {elapsed:.1f} s > {self.max_step_seconds} s on {label}"
            )
        return self.validate(raw, state, label)

    def validate(self, raw, state, label, check: str | None = None) -> np.ndarray:
        try:
            tau = np.asarray(raw, dtype=float)
        except (TypeError, ValueError) as exc:
            self.fail(check or "act_shape", f"act returned {raw!r}, not numbers ({exc}) on {label}")
        if tau.shape != (3,):
            self.fail(
                check or "act_shape", f"act returned shape {tau.shape}, expected (3,), on {label}"
            )
        if not np.all(np.isfinite(tau)):
            self.fail(check or "act_bounded", f"non-finite force {tau} on {label} state {state}")
        if np.any(np.abs(tau) > self.limit + 1e-9):
            self.fail(
                check or "act_bounded",
                f"force {tau} exceeds {self.bound_factor} * tau_max = {self.limit} on {label} "
                f"state {state}",
            )
        np.maximum(self.seen, np.abs(tau), out=self.seen)
        return tau

    def diagnostics(self, ctrl, label: str) -> None:
        get = getattr(ctrl, "step_diagnostics", None)
        if get is None:
            return
        try:
            diag = get()
        except Exception as exc:  # noqa: BLE001
            self.fail("step_diagnostics", f"raised {type(exc).__name__}: {exc} after {label}")
        if not isinstance(diag, dict):
            self.fail(
                "step_diagnostics", f"returned {type(diag).__name__}, not a dict, after {label}"
            )
        for key, value in diag.items():
            ok = isinstance(key, str)
            try:
                number = float(value)
            except (TypeError, ValueError):
                ok = False
            else:
                ok = ok and (math.isfinite(number) or math.isnan(number))
            if not ok:
                self.fail(
                    "step_diagnostics", f"entry {key!r}: {value!r} is not a finite-or-NaN float"
                )

    def reset(self, ctrl, scenario: Scenario) -> None:
        try:
            ctrl.reset(scenario)
        except Exception as exc:  # noqa: BLE001
            self.fail("reset", f"reset raised {type(exc).__name__}: {exc}")

    # -------------------------------------------------------------------------- phases
    def act_before_reset(self, fresh, scenario: Scenario) -> None:
        """act() on a controller never reset: raising is an allowed answer, a force must be
        valid."""
        state = nominal_states(scenario, 1)[0]
        try:
            raw = fresh.act(0.0, state)
        except KeyboardInterrupt:
            raise
        except Exception:  # noqa: BLE001, S110 - raising is an allowed answer here
            pass
        else:
            self.validate(raw, state, "act before reset", "act_before_reset")
        self.passed.append("act_before_reset")

    def deterministic(self, ctrl, scenario: Scenario, steps: int, dt: float, atol: float) -> None:
        """Two passes over the nominal states, each after a reset, give the same forces."""

        def run_pass() -> list[np.ndarray]:
            self.reset(ctrl, scenario)
            forces = []
            for k, state in enumerate(nominal_states(scenario, steps)):
                forces.append(self.call_act(ctrl, k * dt, state, f"nominal step {k}"))
                self.diagnostics(ctrl, f"nominal step {k}")
            return forces

        first = run_pass()
        self.passed += ["reset", "act_raises", "act_shape"]
        second = run_pass()
        for k, (a, b) in enumerate(zip(first, second, strict=True)):
            if not np.allclose(a, b, rtol=0.0, atol=atol):
                self.fail(
                    "deterministic", f"step {k}: {a} after the first reset, {b} after the second"
                )
        self.passed.append("deterministic")

    def odd_states(self, ctrl, scenario: Scenario, dt: float, odd: Sequence[str] | None) -> None:
        """Odd states in two episodes (a reset costs a plan or a solver set-up, so only two):
        first all of them one after the other before any nominal step (no plan, no history:
        the non-finite ones first, which leave an optimiser without a solution), then each
        after a nominal step, with a nominal step after each (an odd state must not poison
        the next)."""
        chosen = odd_states(scenario)
        names = list(chosen) if odd is None else list(odd)
        unknown = sorted(set(names) - set(chosen))
        if unknown:
            raise ControllerCheckError(
                self.name, "odd", f"unknown odd states {unknown}; known {chosen}"
            )
        nominal = nominal_states(scenario, 2)
        self.reset(ctrl, scenario)
        t = 0.0
        for label in names:
            where = f"{label} before any nominal step"
            self.call_act(ctrl, t, chosen[label], where)
            self.diagnostics(ctrl, where)
            t += dt
        self.call_act(ctrl, t, nominal[0], "nominal step after the odd states")
        self.reset(ctrl, scenario)
        t = 0.0
        for label in names:
            self.call_act(ctrl, t, nominal[0], f"nominal step before {label}")
            self.call_act(ctrl, t + dt, chosen[label], label)
            self.diagnostics(ctrl, label)
            self.call_act(ctrl, t + 2 * dt, nominal[1], f"nominal step after {label}")
            t += 3 * dt
        self.passed += ["act_bounded", "step_diagnostics", "max_seconds"]
