"""What a benchmark run measures (:class:`BenchConfig`), and the scenario and plant of an
episode, rebuilt from the configuration alone (so a worker needs nothing else)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from asv.conditions import PRESETS, Condition
from asv.errors import ConfigurationError
from asv.families import HarbourSpec
from asv.traffic import drawn_count
from benchmarks.oracle import OracleConfig
from benchmarks.records import EXPERT, ORACLE
from benchmarks.settings import DEFAULT_CONTROLLERS, DISTURBANCES


@dataclass(frozen=True)
class BenchConfig:
    """What a benchmark run measures. Fields in :meth:`result_settings` determine results."""

    scenarios: int = 10  # the first N scenarios of the split
    seed: int = 0  # dataset seed the scenarios are rebuilt from
    split: str = "test"
    controllers: tuple[str, ...] = DEFAULT_CONTROLLERS  # besides the expert (always run)
    oracle: bool = True  # run the oracle row
    disturbance: str = "calm"  # a preset of asv.sim.Disturbance.named
    model: str | None = None  # reward checkpoint for learned controllers; None: shipped model
    max_time: float = 150.0  # s, episode time limit
    dt: float = 0.1  # s, control period
    sample_dt: float = 0.5  # s, trajectory sampling for similarity metrics and stored traces
    providers: tuple[str, ...] = ()  # extra modules that register controllers (imported first)
    oracle_config: OracleConfig = field(default_factory=OracleConfig)
    # The plant condition (asv.conditions); None: the --disturbance preset's. The robustness
    # suite runs one BenchConfig per condition.
    condition: Condition | None = None
    # Where the scenarios come from (asv.families): a family, or a user's harbour (a
    # HarbourSpec from --harbour FILE), which then wins over the family.
    family: str = "paper"
    harbour: HarbourSpec | None = None
    # NMPC rows given as specs (mpc.config.ControllerSpec: a variant file, or a variant with
    # --set overrides), each run under its own name; a name in ``controllers`` that has a spec
    # here is built from it instead of from the registry.
    specs: tuple[Any, ...] = ()
    # The --set assignments the specs were made with: recorded in the summary's row settings
    # (their effect is in the specs, and so in the rows' definitions).
    overrides: tuple[str, ...] = ()
    # Moving vessels drawn into every scenario (asv.traffic_draw.with_traffic, seeded by the
    # scenario): 0..asv.traffic.MAX_DRAWN_TRAFFIC.
    traffic: int = 0

    def __post_init__(self) -> None:
        from asv.dataset import SPLIT_IDS
        from asv.families import FAMILIES

        if self.family not in FAMILIES:
            raise ConfigurationError(
                f"unknown harbour family {self.family!r}; known: {', '.join(FAMILIES)}"
            )
        if self.harbour is not None and not isinstance(self.harbour, HarbourSpec):
            raise ConfigurationError(
                f"harbour must be an asv.families.HarbourSpec, got {self.harbour!r}"
            )

        if self.seed < 0:
            raise ConfigurationError(f"--seed must be >= 0, got {self.seed}")
        drawn_count(self.traffic, "--traffic")
        if self.scenarios < 1:
            raise ConfigurationError(f"--scenarios must be >= 1, got {self.scenarios}")
        if self.split not in SPLIT_IDS:
            raise ConfigurationError(f"unknown split {self.split!r}; known: {sorted(SPLIT_IDS)}")
        if self.disturbance not in DISTURBANCES:
            raise ConfigurationError(
                f"unknown disturbance {self.disturbance!r}; known: {', '.join(DISTURBANCES)}"
            )
        if self.condition is not None and not isinstance(self.condition, Condition):
            raise ConfigurationError(
                f"condition must be an asv.conditions.Condition, got {self.condition!r}"
            )
        for name in ("max_time", "dt", "sample_dt"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigurationError(f"{name} must be positive, got {value}")
        if self.sample_dt < self.dt:
            raise ConfigurationError(f"sample_dt {self.sample_dt} must be >= dt {self.dt}")
        names = [getattr(spec, "name", None) for spec in self.specs]
        stray = [n for n in names if n not in self.controllers]
        if stray or len(set(names)) != len(names):
            raise ConfigurationError(
                f"controller specs {names} must be distinct and among the controllers "
                f"{list(self.controllers)}"
            )
        bad = [c for c in self.controllers if c in (EXPERT, ORACLE) or not c]
        if bad or len(set(self.controllers)) != len(self.controllers):
            raise ConfigurationError(
                f"controllers {list(self.controllers)} must be distinct names other than "
                f"{EXPERT!r} and {ORACLE!r} (those two rows are set by the runner)"
            )

    @property
    def rows(self) -> tuple[str, ...]:
        """Controllers in table order: expert, oracle (when on), then the others."""
        return (EXPERT, *((ORACLE,) if self.oracle else ()), *self.controllers)

    @property
    def plant_condition(self) -> Condition:
        """The condition every episode's plant is built from."""
        return self.condition if self.condition is not None else PRESETS[self.disturbance]

    def result_settings(self) -> dict:
        """The command-line settings every row depends on (checked before resuming: another
        value is refused, since it asks for another benchmark).

        What a user edits in a file (a variant, the model, the harbour, the conditions) is not
        here but in each row's definition (:func:`benchmarks.definitions.row_definitions`), so
        that an edit reruns exactly the rows it affects. ``family`` is absent for the paper
        family, so earlier paper results still resume.
        """
        settings = {
            "seed": self.seed,
            "split": self.split,
            "disturbance": self.disturbance,
            "max_time": self.max_time,
            "dt": self.dt,
            "sample_dt": self.sample_dt,
        }
        if self.family != "paper":
            settings["family"] = self.family
        if self.traffic:
            settings["traffic"] = self.traffic
        return settings


def scenario_of(config: BenchConfig, index: int):
    """Scenario ``index`` of the configured split and family (the dataset's, attempt 0)."""
    from asv.dataset import scenario_seed
    from asv.families import scenario_for
    from asv.traffic_draw import with_traffic

    seed = scenario_seed(config.seed, config.split, index)
    return with_traffic(scenario_for(config.family, seed, index, config.harbour), config.traffic)


def plant_of(config: BenchConfig, scenario):
    """The plant of every episode on ``scenario``: the condition's gusts, noise and current
    direction are seeded by the scenario, so every controller meets the same realisation."""
    return config.plant_condition.plant_config(scenario.seed, config.dt, config.max_time)
