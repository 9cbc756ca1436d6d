"""Defaults of the docking benchmark, light to import (the CLI reads them when it parses)."""

DISTURBANCES = ("calm", "current", "gusts")  # the names of asv.sim.Disturbance.named presets
DEFAULT_CONTROLLERS = ("mpc-learned", "mpc-handcrafted")  # besides the expert and the oracle
ENGINES = ("local", "ray")  # where episodes run (benchmarks.engines)
