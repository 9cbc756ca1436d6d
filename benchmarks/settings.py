"""Defaults of the docking benchmark, light to import (the CLI reads them when it parses)."""

DISTURBANCES = ("calm", "current", "gusts")  # the names of asv.sim.Disturbance.named presets
DEFAULT_CONTROLLERS = ("mpc-learned", "mpc-handcrafted")  # besides the expert and the oracle
ENGINES = ("local", "ray")  # where episodes run (benchmarks.engines)
SUITES = ("robustness",)  # the names of asv.conditions.SUITES
SUITE_SCENARIOS = 20  # scenarios per condition of a suite
QUICK_SCENARIOS = 5  # with --quick
