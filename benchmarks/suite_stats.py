"""Success statistics of a suite: Wilson score intervals and the worst cells.

A suite's cell (a condition, or a family and a condition, with one controller) runs a few
dozen episodes, so its success rate alone says little about how sure it is: 20 of 20 is
compatible with a true rate of 84 %. Every cell and every controller's pooled episodes get the
95 % Wilson score interval of their success rate (:func:`wilson_interval`), and the cells are
ranked by its lower bound (:func:`worst_cells`): a cell is among the worst when even its
optimistic reading is low.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from asv.errors import ConfigurationError
from benchmarks.records import EpisodeRecord

#: Confidence level of the suite's intervals.
CONFIDENCE = 0.95
#: How many of the lowest cells ``summary.json`` ``worst_cells`` and report.md list.
WORST_CELLS = 5


def wilson_interval(
    successes: int, trials: int, confidence: float = CONFIDENCE
) -> tuple[float, float] | None:
    """The Wilson score interval of a binomial proportion (no continuity correction).

    With ``p = successes / trials``, ``n = trials`` and ``z`` the normal quantile of
    ``(1 + confidence) / 2`` (1.96 for 95 %), the interval is

        (p + z^2/(2n) -/+ z sqrt(p (1 - p)/n + z^2/(4 n^2))) / (1 + z^2/n),

    computed by :meth:`scipy.stats.binomtest(...).proportion_ci <scipy.stats.binomtest>`
    (``method="wilson"``). Unlike the normal approximation it stays inside [0, 1] and is not
    empty at 0 or n successes: 0/10 gives (0, 0.278), 10/10 (0.722, 1), 7/10 (0.397, 0.892).

    Parameters
    ----------
    successes, trials : int
        Counts, ``0 <= successes <= trials``.
    confidence : float
        Confidence level in (0, 1).

    Returns
    -------
    tuple of float or None
        (lower, upper); None when ``trials`` is 0 (no episode, no rate).

    Raises
    ------
    ConfigurationError
        Counts that are not integers with ``0 <= successes <= trials``, or a confidence
        outside (0, 1).
    """
    counts = (successes, trials)
    if not all(isinstance(c, int) and not isinstance(c, bool) for c in counts) or not (
        0 <= successes <= trials
    ):
        raise ConfigurationError(f"need integers 0 <= successes <= trials, got {counts}")
    if not 0 < confidence < 1:
        raise ConfigurationError(f"confidence must be in (0, 1), got {confidence!r}")
    if trials == 0:
        return None
    from scipy.stats import binomtest  # noqa: PLC0415 - scipy.stats is slow to import

    ci = binomtest(successes, trials).proportion_ci(confidence_level=confidence, method="wilson")
    return (float(ci.low), float(ci.high))


def success_stats(records: Sequence[EpisodeRecord]) -> dict:
    """Episodes, docked, success rate, its 95 % interval and collisions of ``records``.

    Returns
    -------
    dict
        ``episodes``, ``docked``, ``success_rate`` (None for no episode), ``success_ci95``
        ([lower, upper] or None), ``collisions`` (episodes whose status is ``collision``).
    """
    n = len(records)
    docked = sum(r.status == "docked" for r in records)
    interval = wilson_interval(docked, n)
    return {
        "episodes": n,
        "docked": docked,
        "success_rate": docked / n if n else None,
        "success_ci95": None if interval is None else list(interval),
        "collisions": sum(r.status == "collision" for r in records),
    }


def overall_by_controller(
    records: Iterable[Sequence[EpisodeRecord]], rows: Sequence[str]
) -> dict[str, dict]:
    """Every row's :func:`success_stats` over its episodes in all the cells (``records``:
    one sequence of records per cell)."""
    pooled: dict[str, list[EpisodeRecord]] = {name: [] for name in rows}
    for recs in records:
        for r in recs:
            if r.controller in pooled:
                pooled[r.controller].append(r)
    return {name: success_stats(pooled[name]) for name in rows}


def worst_cells(entries: Sequence[dict], count: int = WORST_CELLS) -> list[dict]:
    """The ``count`` entries with the lowest success, worst first.

    Ordered by the lower bound of ``success_ci95``, then the success rate, then more
    collisions first, then the entries' own order (the table's); entries with no episode
    (``success_ci95`` None) are left out.

    Parameters
    ----------
    entries : sequence of dict
        One per (cell, controller), each with at least ``success_ci95``, ``success_rate`` and
        ``collisions`` (the summary's ``worst_cells`` entries also name the cell).
    count : int
        How many to return (fewer when there are fewer entries).
    """
    ranked = [(i, e) for i, e in enumerate(entries) if e["success_ci95"] is not None]
    ranked.sort(
        key=lambda ie: (
            ie[1]["success_ci95"][0],
            ie[1]["success_rate"],
            -ie[1]["collisions"],
            ie[0],
        )
    )
    return [e for _, e in ranked[:count]]
