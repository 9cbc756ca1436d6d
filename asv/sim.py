"""Closed-loop simulation of any controller against the same plant.

The controller protocol is deliberately tiny (like Gymnasium's ``Env``, the other way round):

* ``reset(scenario)``: called once before the episode (plan, build solvers, ...);
* ``act(t, state) -> tau``: generalised force (3,) for ``state`` = [x, y, psi, u, v, r];
* optionally ``planned_path`` (an (P, 2) array or None) and ``step_diagnostics() -> dict`` of
  scalars (solve time, solver status, ...) read after every ``act``.

The plant integrates the vessel model generated from the one symbolic definition in
:mod:`asv.vessel`, with what a controller does not know: actuator saturation (always), optional
first-order thruster lag, a constant current and random force gusts (seeded), force noise on
the executed force (seeded per scenario, DART-style: :class:`ForceNoise`), plant parameters
that differ from the controllers' model (mass and damping scale factors) and measurement noise
(seeded: the controller is given the noisy state, while the plant and the outcome checks use
the true one). :mod:`asv.conditions` names such plant conditions. A scenario's traffic
(:mod:`asv.traffic`) moves with the plant; a controller that has ``observe_traffic(obs)`` is
given a :class:`asv.traffic.TrafficObservation` before every ``act`` (what is there now, never
the plans). Outcomes are kept apart: ``docked``, ``collision`` (with the harbour),
``traffic_collision`` (the hull touches a traffic vessel's), ``timeout``,
``planner_failure``, ``solver_failure`` (the controller's optimiser left it without a usable
control: :class:`asv.errors.SolverFailure`), ``controller_error`` (any other exception, a
bug included) and ``invalid_state`` (NaN or infinite state or force).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from asv.errors import ConfigurationError, PlanningFailure, SolverFailure
from asv.harbour import DockingTolerance, Scenario
from asv.traffic import TrafficState
from asv.vessel import CYBERSHIP_II, VesselParams, lag_thrust, vessel_model, wrap_angle

OUTCOMES = (
    "docked",
    "collision",
    "traffic_collision",
    "timeout",
    "planner_failure",
    "solver_failure",
    "controller_error",
    "invalid_state",
)


@runtime_checkable
class Controller(Protocol):
    """What :func:`run_episode` needs of a controller."""

    def reset(self, scenario: Scenario) -> None: ...

    def act(self, t: float, state: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Disturbance:
    """Environmental disturbances; all off by default (calm water)."""

    current: tuple[float, float] = (0.0, 0.0)  # m/s, constant current in the world frame
    gust_std: tuple[float, float, float] = (0.0, 0.0, 0.0)  # N, N, N m: gust force std per DOF
    gust_period: float = 2.0  # s, a new random body-frame gust force is drawn this often
    seed: int = 0  # seeds the gusts

    def __post_init__(self) -> None:
        values = (*self.current, *self.gust_std, self.gust_period)
        if (
            len(self.current) != 2
            or len(self.gust_std) != 3
            or not all(math.isfinite(v) for v in values)
        ):
            raise ConfigurationError(
                f"current needs 2 and gust_std 3 finite values, got {self.current}, {self.gust_std}"
            )
        if min(self.gust_std) < 0 or self.gust_period <= 0:
            raise ConfigurationError(
                f"gust_std must be >= 0 and gust_period > 0, got {self.gust_std}, "
                f"{self.gust_period}"
            )

    @classmethod
    def named(cls, name: str, seed: int = 0) -> Disturbance:
        """Preset by name: ``calm``, ``current`` (0.05 m/s across the waterway and 0.05 m/s
        along it) or ``gusts`` (0.3 N, 0.2 N, 0.1 N m std every 2 s)."""
        presets = {
            "calm": cls(seed=seed),
            "current": cls(current=(0.05, -0.05), seed=seed),
            "gusts": cls(gust_std=(0.3, 0.2, 0.1), seed=seed),
        }
        if name not in presets:
            raise ConfigurationError(f"unknown disturbance {name!r}; known: {sorted(presets)}")
        return presets[name]


#: Random streams of the plant, each seeded by ``(seed, stream)`` so that turning noise on does
#: not change the gusts (those keep ``default_rng(seed)``, the stream of earlier versions).
NOISE_STREAM = 1
#: Stream of the injected force noise: ``default_rng((seed, scenario seed, FORCE_NOISE_STREAM))``.
FORCE_NOISE_STREAM = 3


def _nonnegative(owner: str, name: str, value: object) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value < 0:
        raise ConfigurationError(f"{owner}.{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class MeasurementNoise:
    """Gaussian noise on the state a controller is given; all off by default.

    One independent draw per control step and component (``numpy.random.default_rng((seed,
    NOISE_STREAM))``); the heading is wrapped after the noise is added.
    """

    position: float = 0.0  # m, std of x and of y
    heading: float = 0.0  # rad, std of psi
    velocity: float = 0.0  # m/s, std of u and of v
    yaw_rate: float = 0.0  # rad/s, std of r
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("position", "heading", "velocity", "yaw_rate"):
            _nonnegative("MeasurementNoise", name, getattr(self, name))

    @property
    def std(self) -> np.ndarray:
        """Std per state component [x, y, psi, u, v, r] (6,)."""
        p, h, v, r = self.position, self.heading, self.velocity, self.yaw_rate
        return np.array([p, p, h, v, v, r], dtype=float)


@dataclass(frozen=True)
class ForceNoise:
    """Force noise added to the executed force, DART-style; off by default (``fraction`` 0).

    The controller does not see it: the plant adds it to the commanded force before the
    saturation and the thruster lag, so the vessel is pushed off what its controller asked for
    and the controller corrects from there, as in DART (Laskey et al. 2017), where the
    demonstrator's intended action stays the label (``Episode.tau_cmd``) and the executed one
    differs (``Episode.tau``).

    Time is cut into windows of ``window_s``; each is noisy with probability ``on_fraction``,
    so there are clean stretches between the noisy ones. In a noisy window the force is
    piecewise constant: every ``hold_s`` from the window's start a new value per DOF, uniform in
    ``[-fraction, fraction] * tau_max``; the sum with the commanded force is saturated by the
    plant (:meth:`Plant.step`). The schedule is drawn at :meth:`Plant.reset` from
    ``default_rng((seed, scenario.seed, FORCE_NOISE_STREAM))``, so it depends on the scenario
    alone and a dataset's bytes do not depend on the worker count.
    """

    fraction: float = 0.0  # of each force limit (X, Y, N): the noise's amplitude per DOF
    hold_s: float = 2.0  # s, a new value is drawn this often in a noisy window
    window_s: float = 10.0  # s, length of the windows that are noisy or clean as a whole
    on_fraction: float = 0.5  # probability that a window is noisy
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("fraction", "hold_s", "window_s", "on_fraction"):
            _nonnegative("ForceNoise", name, getattr(self, name))
        if self.fraction > 1 or self.on_fraction > 1:
            raise ConfigurationError(
                f"ForceNoise.fraction and on_fraction must be in [0, 1], got {self.fraction}, "
                f"{self.on_fraction}"
            )
        if self.hold_s <= 0 or self.window_s < self.hold_s:
            raise ConfigurationError(
                f"ForceNoise needs hold_s > 0 and window_s >= hold_s, got hold_s={self.hold_s}, "
                f"window_s={self.window_s}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigurationError(f"ForceNoise.seed must be an integer >= 0, got {self.seed!r}")

    @property
    def active(self) -> bool:
        return self.fraction > 0 and self.on_fraction > 0


def force_noise_schedule(
    noise: ForceNoise, scenario_seed: int, dt: float, n_steps: int, tau_max: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The injected force of every control step and the noisy windows (see :class:`ForceNoise`).

    Parameters
    ----------
    noise : ForceNoise
    scenario_seed : int
        Seeds the schedule with ``noise.seed``.
    dt : float
        Control period, s; ``hold_s`` and ``window_s`` are rounded to whole periods (>= 1).
    n_steps : int
        Control steps to cover.
    tau_max : (3,) array
        Force limits, N and N m.

    Returns
    -------
    forces : (n_steps, 3) array
        N, N, N m; zero outside the noisy windows (and everywhere when the noise is off).
    windows : (W, 2) array
        Start and end (s) of each stretch of noisy windows (neighbours joined), in order.
    """
    if not noise.active or n_steps <= 0:
        return np.zeros((max(n_steps, 0), 3)), np.zeros((0, 2))
    hold = max(1, round(noise.hold_s / dt))
    window = max(hold, round(noise.window_s / dt))
    rng = np.random.default_rng((noise.seed, int(scenario_seed), FORCE_NOISE_STREAM))
    n_windows = -(-n_steps // window)
    holds = -(-window // hold)  # holds per window; each window starts a new hold
    # One row of draws per window (on/off, then its levels), so that the schedule of a
    # shorter run is the start of a longer one's.
    draws = rng.random((n_windows, 1 + 3 * holds))
    on = draws[:, 0] < noise.on_fraction
    levels = (2.0 * draws[:, 1:] - 1.0).reshape(n_windows, holds, 3)
    k = np.arange(n_steps)
    w = k // window
    forces = levels[w, (k % window) // hold] * on[w][:, None]
    forces = forces * noise.fraction * np.asarray(tau_max, dtype=float)
    # Neighbouring noisy windows are one stretch of noise: record each run of them once.
    edges = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1) * window, np.flatnonzero(edges == -1) * window
    windows = np.stack([starts, np.minimum(ends, n_steps)], axis=1) * dt
    return forces, windows.reshape(-1, 2).astype(float)


def scaled_vessel(vessel: VesselParams, mass_scale: float, damping_scale: float) -> VesselParams:
    """``vessel`` with its whole inertia (rigid body and added mass) and its damping scaled.

    ``mass_scale`` multiplies m, Iz and every added-mass derivative (xg is kept, so
    ``M = M_RB + M_A`` is scaled by exactly that factor, and the Coriolis matrix, built from M,
    with it); ``damping_scale`` multiplies every damping derivative, so ``D(nu)`` is scaled by
    exactly that factor. Geometry, force limits and thruster lag are kept.
    """
    if mass_scale == 1.0 and damping_scale == 1.0:
        return vessel
    mass = ("m", "Iz", "X_udot", "Y_vdot", "Y_rdot", "N_vdot", "N_rdot")
    damping = tuple(
        f.name
        for f in dataclasses.fields(VesselParams)
        if f.name[0] in "XYN" and "dot" not in f.name
    )
    changes = {name: getattr(vessel, name) * mass_scale for name in mass}
    changes.update({name: getattr(vessel, name) * damping_scale for name in damping})
    return dataclasses.replace(vessel, **changes)


@dataclass(frozen=True)
class PlantConfig:
    """How the plant is simulated."""

    dt: float = 0.1  # s, control period (the force is held over it)
    substeps: int = 2  # RK4 sub-steps per control period
    max_time: float = 150.0  # s before the episode is a timeout
    thrust_time_constant: float | None = None  # s; None takes the vessel's own value
    disturbance: Disturbance = field(default_factory=Disturbance)
    tolerance: DockingTolerance = field(default_factory=DockingTolerance)
    # The plant's vessel against the controllers' (see scaled_vessel); 1.0: the same.
    mass_scale: float = 1.0
    damping_scale: float = 1.0
    noise: MeasurementNoise = field(default_factory=MeasurementNoise)
    force_noise: ForceNoise = field(default_factory=ForceNoise)  # DART-style, on the executed force

    def __post_init__(self) -> None:
        finite = math.isfinite(self.dt) and math.isfinite(self.max_time)
        if not finite or self.dt <= 0 or self.max_time <= 0:
            raise ConfigurationError(
                f"dt and max_time must be positive and finite, got {self.dt}, {self.max_time}"
            )
        if int(self.substeps) != self.substeps or self.substeps < 1:
            raise ConfigurationError(f"substeps must be an integer >= 1, got {self.substeps}")
        lag = self.thrust_time_constant
        if lag is not None and not (math.isfinite(lag) and lag >= 0):
            raise ConfigurationError(f"thrust_time_constant must be >= 0, got {lag}")
        for name in ("mass_scale", "damping_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f"PlantConfig.{name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class Episode:
    """Record of one closed-loop run.

    Arrays have one row per control step k = 0..N (``tau`` and ``diagnostics`` N rows: the
    force applied from t[k] to t[k+1]).
    """

    t: np.ndarray  # (N+1,) s
    eta: np.ndarray  # (N+1, 3) x, y (m), psi (rad, wrapped)
    nu: np.ndarray  # (N+1, 3) u, v (m/s), r (rad/s)
    tau: np.ndarray  # (N, 3) applied (saturated, lagged) force
    tau_cmd: np.ndarray  # (N, 3) commanded force, before saturation and lag
    outcome: str
    path: np.ndarray | None  # (P, 2) the controller's planned path, if it has one
    diagnostics: dict[str, np.ndarray]  # per-step controller diagnostics, (N,) each
    message: str = ""  # why an error outcome happened
    reset_seconds: float = 0.0  # wall time of controller.reset (planning, solver build)
    step_seconds: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) act() time
    # (N, 3) force noise the plant added to tau_cmd (ForceNoise); None: zeros, none injected
    tau_injected: np.ndarray | None = None
    # (W, 2) start and end (s) of the noisy windows within the episode
    noise_windows: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    # (N+1, M, 3) pose of each traffic vessel at each step, NaN once gone; None: no traffic
    traffic: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.outcome not in OUTCOMES:
            raise ConfigurationError(f"unknown outcome {self.outcome!r}; known: {OUTCOMES}")
        n = len(self.t)
        if self.eta.shape != (n, 3) or self.nu.shape != (n, 3):
            raise ConfigurationError(
                f"eta {self.eta.shape} and nu {self.nu.shape} must be ({n}, 3) to match t"
            )
        if self.tau.shape != (max(n - 1, 0), 3):
            raise ConfigurationError(f"tau {self.tau.shape} must be ({n - 1}, 3)")
        if self.tau_injected is None:
            object.__setattr__(self, "tau_injected", np.zeros_like(self.tau))
        if self.tau_injected.shape != self.tau.shape:
            raise ConfigurationError(
                f"tau_injected {self.tau_injected.shape} must be {self.tau.shape} like tau"
            )
        if self.noise_windows.ndim != 2 or self.noise_windows.shape[1] != 2:
            raise ConfigurationError(
                f"noise_windows {self.noise_windows.shape} must be (W, 2): start, end in s"
            )

    @property
    def docked(self) -> bool:
        return self.outcome == "docked"

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0


class Plant:
    """The plant as one stepping object: the vessel under a :class:`PlantConfig`.

    :func:`run_episode` and :class:`asv.envs.DockingEnv` both step this object, so a controller
    and a learning agent meet the same saturation, thruster lag, current and gusts (the gusts
    drawn from ``numpy.random.default_rng(disturbance.seed)`` in the same order), and the
    same force noise (:class:`ForceNoise`, drawn at :meth:`reset` for the scenario).

    The plant's vessel is ``vessel`` scaled by the config's ``mass_scale`` and ``damping_scale``
    (:func:`scaled_vessel`; :attr:`vessel`); the nominal one is :attr:`nominal`, the model the
    controllers are built on. :attr:`state` is the true state; :meth:`measure` gives the state
    a controller is told, with the config's measurement noise.

    Parameters
    ----------
    config : PlantConfig, optional
    vessel : VesselParams
        The nominal vessel (the controllers' model).

    Examples
    --------
    >>> from asv.harbour import make_scenario
    >>> plant = Plant()
    >>> state = plant.reset(make_scenario(0))
    >>> applied = plant.step([1.0, 0.0, 0.0])  # advances plant.state by one control period
    """

    def __init__(self, config: PlantConfig | None = None, vessel: VesselParams = CYBERSHIP_II):
        self.config = config or PlantConfig()
        cfg = self.config
        self.nominal = vessel
        self.vessel = scaled_vessel(vessel, cfg.mass_scale, cfg.damping_scale)
        self.model = vessel_model(self.vessel)
        self.lag = (
            self.vessel.thrust_time_constant
            if cfg.thrust_time_constant is None
            else (cfg.thrust_time_constant)
        )
        dist = cfg.disturbance
        self._gust_every = max(1, round(dist.gust_period / cfg.dt))
        self._current = np.asarray(dist.current, dtype=float)
        self.n_steps = int(math.ceil(cfg.max_time / cfg.dt - 1e-9))  # steps before a timeout
        self.scenario: Scenario | None = None
        self.traffic = TrafficState(())
        self.state = np.zeros(6)
        self.k = 0
        # The force-noise schedule of the episode, drawn at reset (ForceNoise).
        self.injected = np.zeros((0, 3))  # (n_steps, 3) N, N, N m
        self.noise_windows = np.zeros((0, 2))  # (W, 2) s

    @property
    def t(self) -> float:
        """Time (s) of the current state: ``k * dt``."""
        return self.k * self.config.dt

    def reset(self, scenario: Scenario, state: np.ndarray | None = None) -> np.ndarray:
        """Put the vessel at the spawn pose and velocity (or at ``state`` (6,)); a copy back.

        Restarts time, the thruster's internal force and the gust and noise generators.
        """
        self.scenario = scenario
        if state is None:
            state = np.array([*scenario.spawn, *scenario.spawn_velocity], dtype=float)
        self.state = np.array(state, dtype=float).reshape(6)
        self.k = 0
        self._rng = np.random.default_rng(self.config.disturbance.seed)
        self._noise_rng = np.random.default_rng((self.config.noise.seed, NOISE_STREAM))
        self._gust = np.zeros(3)
        self._tau_actual = np.zeros(3)
        self.traffic = TrafficState(scenario.traffic)
        self.injected, self.noise_windows = force_noise_schedule(
            self.config.force_noise,
            scenario.seed,
            self.config.dt,
            self.n_steps,
            np.asarray(self.model.tau_max),
        )
        return self.state.copy()

    def injected_force(self) -> np.ndarray:
        """The force noise (3,) the next :meth:`step` adds to the command (zero past the
        schedule's end, which a Gymnasium episode may run beyond)."""
        if self.k < len(self.injected):
            return self.injected[self.k].copy()
        return np.zeros(3)

    def step(self, tau_cmd: np.ndarray) -> np.ndarray:
        """Hold the commanded force (3,) (N, N, N m) for one control period.

        Adds the injected force noise of this period (:class:`ForceNoise`; zero when off),
        saturates the sum to the vessel's limits, passes it through the thruster lag, adds the
        current and the gust of this period, and integrates. Returns the applied force (3,),
        the mean over the period; the new state is :attr:`state`.
        """
        cfg, lag = self.config, self.lag
        tau_cmd = np.asarray(tau_cmd, dtype=float)
        if self.config.force_noise.active:
            tau_cmd = tau_cmd + self.injected_force()
        tau_sat = self.model.saturate(tau_cmd)
        if lag:
            # The force held over the step is the mean of the exact first-order response;
            # the thruster's force becomes its value at the end of the step.
            decay = math.exp(-cfg.dt / lag)
            applied = tau_sat + (self._tau_actual - tau_sat) * (lag / cfg.dt) * (1 - decay)
            self._tau_actual = lag_thrust(self._tau_actual, tau_sat, cfg.dt, lag)
        else:
            applied = self._tau_actual = tau_sat
        dist = cfg.disturbance
        if self.k % self._gust_every == 0 and any(dist.gust_std):
            self._gust = self._rng.normal(0.0, dist.gust_std)
        self.state = self.model.step(
            self.state,
            applied,
            cfg.dt,
            current=self._current,
            tau_ext=self._gust,
            substeps=cfg.substeps,
        )
        self.k += 1
        if len(self.traffic):
            self.traffic.step(cfg.dt, self.scenario.footprint(self.state))
        return np.array(applied)

    def measure(self) -> np.ndarray:
        """The state (6,) as a controller measures it: :attr:`state` plus the configured noise
        (a new draw at every call; an exact copy when the noise is off), heading wrapped."""
        std = self.config.noise.std
        if not std.any():
            return self.state.copy()
        measured = self.state + self._noise_rng.normal(0.0, 1.0, 6) * std
        measured[2] = wrap_angle(float(measured[2]))
        return measured

    def in_collision(self) -> bool:
        """The footprint touches an obstacle or leaves the basin."""
        return self.scenario.in_collision(self.state)

    def in_traffic_collision(self) -> bool:
        """The footprint touches a traffic vessel's hull."""
        if not len(self.traffic):
            return False
        foot = self.scenario.footprint(self.state)
        return any(foot.intersects(h) for h in self.traffic.hulls().values())

    def is_docked(self) -> bool:
        """The harbour's docked predicate under the configured tolerance."""
        return self.scenario.is_docked(self.state[:3], self.state[3:], self.config.tolerance)


def run_episode(
    scenario: Scenario,
    controller: Controller,
    plant: PlantConfig | None = None,
    vessel: VesselParams = CYBERSHIP_II,
) -> Episode:
    """Run ``controller`` from the scenario's spawn (moving at its ``spawn_velocity``, at rest
    unless the scenario says otherwise) until an outcome.

    Terminates on docked (the harbour's docked predicate), collision (footprint against the
    obstacles at every step), timeout, or an error. A controller that raises is recorded as
    ``controller_error`` (``planner_failure`` when its planner gave up, ``solver_failure`` when
    its optimiser did), never propagated; ``KeyboardInterrupt`` always propagates. The plant is
    a :class:`Plant`: the controller's ``act`` is given :meth:`Plant.measure` (the noisy
    state), while the outcome checks and the recorded trajectory are the true state.
    ``vessel`` is the nominal vessel; the plant's own is scaled as ``plant`` says.
    """
    sim = Plant(plant, vessel)
    state = sim.reset(scenario)
    record = _Record(
        states=[state.copy()], traffic=[sim.traffic.poses()] if len(sim.traffic) else []
    )
    outcome, message, path = "timeout", "", None

    t0 = time.perf_counter()
    try:
        controller.reset(scenario)
    except PlanningFailure as exc:
        outcome, message = "planner_failure", str(exc)
    except Exception as exc:  # noqa: BLE001 - any controller error is a recorded outcome
        outcome, message = "controller_error", f"reset: {type(exc).__name__}: {exc}"
    reset_seconds = time.perf_counter() - t0
    if outcome == "timeout":
        path = getattr(controller, "planned_path", None)
        outcome, message = _fly(controller, sim, record)
    return record.episode(sim, outcome, message, path, reset_seconds)


class _EpisodeEnd(Exception):
    """An outcome reached inside a step (``outcome``, ``message``)."""

    def __init__(self, outcome: str, message: str = "") -> None:
        super().__init__(outcome, message)
        self.outcome, self.message = outcome, message


@dataclass
class _Record:
    """What an episode records step by step (true states, forces, diagnostics, times)."""

    states: list = field(default_factory=list)
    taus: list = field(default_factory=list)
    cmds: list = field(default_factory=list)
    diags: list = field(default_factory=list)
    step_times: list = field(default_factory=list)
    traffic: list = field(default_factory=list)  # (M, 3) traffic poses per state

    def episode(
        self, sim: Plant, outcome: str, message: str, path: Any, reset_seconds: float
    ) -> Episode:
        dt = sim.config.dt
        states_arr = np.array(self.states)
        states_arr[:, 2] = wrap_angle(states_arr[:, 2])
        n = len(states_arr)
        # What the plant injected into the steps that were taken, and the windows begun then.
        windows = sim.noise_windows[sim.noise_windows[:, 0] < (n - 1) * dt]
        windows = np.minimum(windows, (n - 1) * dt)
        keys = sorted({key for d in self.diags for key in d})
        diagnostics = {
            key: np.array([float(d.get(key, np.nan)) for d in self.diags], dtype=float)
            for key in keys
        }
        return Episode(
            t=np.arange(n) * dt,
            eta=states_arr[:, :3],
            nu=states_arr[:, 3:],
            tau=np.array(self.taus).reshape(-1, 3),
            tau_cmd=np.array(self.cmds).reshape(-1, 3),
            outcome=outcome,
            path=None if path is None else np.asarray(path, dtype=float),
            diagnostics=diagnostics,
            message=message,
            reset_seconds=reset_seconds,
            step_seconds=np.array(self.step_times),
            tau_injected=sim.injected[: n - 1].copy(),
            noise_windows=windows,
            traffic=np.array(self.traffic).reshape(n, -1, 3) if len(sim.traffic) else None,
        )


def _fly(controller: Controller, sim: Plant, record: _Record) -> tuple[str, str]:
    """Step ``controller`` on ``sim`` until an outcome; (outcome, message)."""
    dt = sim.config.dt
    observe = getattr(controller, "observe_traffic", None) if len(sim.traffic) else None
    try:
        for k in range(sim.n_steps):
            t = k * dt
            if (outcome := _check_state(sim)) is not None:
                return outcome, ""
            if observe is not None:
                _observe(observe, sim, t)
            cmd, diag, elapsed = _act(controller, t, sim.measure())
            record.diags.append(diag)
            record.step_times.append(elapsed)
            applied = sim.step(cmd)
            record.cmds.append(cmd)
            record.taus.append(applied)
            record.states.append(sim.state.copy())
            if len(sim.traffic):
                record.traffic.append(sim.traffic.poses())
            if not np.all(np.isfinite(sim.state)):
                return "invalid_state", f"non-finite state at t={t + dt:.2f}"
    except _EpisodeEnd as end:
        return end.outcome, end.message
    # The loop ran out: check the final state once more before calling it a timeout.
    return _check_state(sim) or "timeout", ""


def _check_state(sim: Plant) -> str | None:
    """The outcome the state has reached (collision, traffic collision, docked), or None."""
    if sim.in_collision():
        return "collision"
    if sim.in_traffic_collision():
        return "traffic_collision"
    if sim.is_docked():
        return "docked"
    return None


def _observe(observe: Any, sim: Plant, t: float) -> None:
    """Give the controller this step's traffic observation; a failure ends the episode."""
    try:
        observe(sim.traffic.observe())
    except Exception as exc:  # noqa: BLE001
        message = f"observe_traffic at t={t:.2f}: {type(exc).__name__}: {exc}"
        raise _EpisodeEnd("controller_error", message) from None


def _act(controller: Controller, t: float, measured: np.ndarray) -> tuple[np.ndarray, dict, float]:
    """One ``act`` and its diagnostics: (force (3,), diagnostics, seconds); a controller that
    fails raises :class:`_EpisodeEnd` with its outcome."""
    s0 = time.perf_counter()
    try:
        cmd = np.asarray(controller.act(t, measured), dtype=float).reshape(3)
    except SolverFailure as exc:
        raise _EpisodeEnd("solver_failure", f"act at t={t:.2f}: {exc}") from None
    except Exception as exc:  # noqa: BLE001
        message = f"act at t={t:.2f}: {type(exc).__name__}: {exc}"
        raise _EpisodeEnd("controller_error", message) from None
    elapsed = time.perf_counter() - s0
    if not np.all(np.isfinite(cmd)):
        raise _EpisodeEnd("invalid_state", f"non-finite force {cmd} at t={t:.2f}")
    get_diag = getattr(controller, "step_diagnostics", None)
    try:
        diag = dict(get_diag()) if get_diag else {}
    except Exception as exc:  # noqa: BLE001
        message = f"step_diagnostics at t={t:.2f}: {type(exc).__name__}: {exc}"
        raise _EpisodeEnd("controller_error", message) from None
    return cmd, diag, elapsed


# The conformance checker lives in its own module; it is part of the simulator's API.
from asv.check import ControllerCheckError, check_controller  # noqa: E402, F401
