"""The project's exception hierarchy, in one place.

Every error a user can cause (bad configuration, corrupt file, impossible scenario) is one of
these, so a command line can print a one-line message and exit non-zero, and a library user can
catch ``AsvError`` alone.
"""

from __future__ import annotations


class AsvError(Exception):
    """Base class of all errors raised on purpose by asv-docking."""


class ConfigurationError(AsvError, ValueError):
    """A configuration that cannot work (values carried in the message)."""


class ScenarioError(AsvError):
    """A scenario could not be built (for example no free spawn pose exists)."""


class DatasetError(AsvError):
    """A dataset file is missing, truncated, foreign or of an unknown schema version."""


class PlanningFailure(AsvError):
    """The planner found no path (a counted outcome, not a crash)."""


class OracleFailure(AsvError):
    """The oracle's OCP did not converge (a recorded outcome of the oracle row, not a crash)."""


class SolverFailure(AsvError):
    """A controller's optimiser gave no usable control and no fallback is left.

    Raised by a controller's ``act`` (never for a bug in its own code, which surfaces as
    whatever it is); :func:`asv.sim.run_episode` records it as the outcome ``solver_failure``.
    """
