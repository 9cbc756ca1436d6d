"""Defaults of the docking benchmark, light to import (the CLI reads them when it parses)."""

DISTURBANCES = ("calm", "current", "gusts")  # the names of asv.sim.Disturbance.named presets
DEFAULT_CONTROLLERS = ("mpc-learned", "mpc-handcrafted")  # besides the expert and the oracle
ENGINES = ("local", "ray")  # where episodes run (benchmarks.engines)
SUITES = ("robustness", "generalisation")  # the names of asv.conditions.SUITES
SUITE_SCENARIOS = 20  # scenarios per condition of a suite
GENERALISATION_SCENARIOS = 100  # scenarios per (family, condition) cell of the generalisation suite
QUICK_SCENARIOS = 5  # with --quick
#: Suites whose cells are (family, condition): each of these harbour families under each of
#: the suite's conditions (results ``OUT/<family>/<condition>/``); a suite not named here runs
#: the scenarios of ``--family`` (results ``OUT/<condition>/``).
SUITE_FAMILIES: dict[str, tuple[str, ...]] = {"generalisation": ("paper", "varied")}
#: Scenarios per cell of a named suite without --scenarios or --quick (SUITE_SCENARIOS if absent).
SUITE_DEFAULT_SCENARIOS: dict[str, int] = {"generalisation": GENERALISATION_SCENARIOS}
#: Default --out of a named suite (out/suite if absent).
SUITE_OUT: dict[str, str] = {"generalisation": "out/generalisation"}
