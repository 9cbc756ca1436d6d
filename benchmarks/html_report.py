"""report.html: a self-contained replay page of a docking benchmark run.

One file that needs no network and no server: the harbour of every scenario, every
controller's episode animated (side by side or overlaid) with a time slider, play/pause and
speed, a toggle per controller, a readout of speed, force against its limits and clearance at
the slider's time, a scenario picker and the summary table.

The page is the template ``replay/page.html`` with ``replay/replay.css`` and
``replay/replay.js`` (plain JS, package data) inlined, and the run's data embedded as JSON in a
``<script type="application/json">``. Everything in the data may be hostile (controller names
come from variant files, messages from exceptions, rows from a results file): the JSON is
escaped so that no ``</script>`` or ``<!--`` can end its element, the script writes every
string with ``textContent`` (never ``innerHTML``), and a Content-Security-Policy allows only
the page's own script and style (by hash): no request leaves the page.

Size: the traces are those of the rows (every ``sample_dt`` = 0.5 s), at most
:data:`MAX_SAMPLES` per episode (longer ones are thinned evenly), positions to the millimetre.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import re
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from benchmarks import report
from benchmarks.config import BenchConfig, scenario_of
from benchmarks.records import SAMPLE_COLUMNS, EpisodeRecord

#: Version of the embedded data (``window.replay`` and the tests read it).
DATA_VERSION = 1
#: Samples kept per episode at most (300 cover the default 150 s limit at 0.5 s).
MAX_SAMPLES = 400
#: Characters kept of an episode's message (a traceback can be long).
MAX_MESSAGE = 300

#: The summary table of the page: header, key in ``summary["controllers"][name]``, digits,
#: percent (``None`` key: the controller's name).
TABLE_COLUMNS = (
    ("controller", None, 0, False),
    ("episodes", "episodes", 0, False),
    ("success", "success_rate", 0, True),
    ("collision", "collision_rate", 0, True),
    ("timeout", "timeout_rate", 0, True),
    ("error", "error_rate", 0, True),
    ("time to dock (s)", "time_to_dock_s_median", 1, False),
    ("ratio to oracle", "time_ratio_to_oracle_median", 2, False),
    ("path (m)", "path_length_m_median", 2, False),
    ("pos err (m)", "final_pos_err_m_median", 3, False),
    ("min clearance (m)", "min_clearance_m_median", 2, False),
    ("step ms median", "step_ms_median", 2, False),
    (report.FRECHET_HEADER, "frechet_to_expert_m_median", 2, False),
)

# Bay fills as asv.plotting.draw_scenario's: occupied, goal, free.
_BAY_FILL = {"occupied": "#f4cccc", "goal": "#d9ead3", "free": "#eef3f8"}


# ------------------------------------------------------------------------------- data
def _numbers(values, digits: int) -> list[float | None]:
    """``values`` rounded to ``digits`` decimals, non-finite ones as None (JSON has no NaN)."""
    rounded = np.round(np.asarray(values, dtype=float).reshape(-1), digits)
    return [float(v) if math.isfinite(v) else None for v in rounded]


def _rings(geometry) -> list[list[list[float | None]]]:
    """The rings (exterior, then holes) of every polygon of a shapely geometry, x y in m."""
    import shapely

    rings = []
    for part in shapely.get_parts(geometry):
        if part.geom_type != "Polygon" or part.is_empty:
            continue
        for ring in (part.exterior, *part.interiors):
            xy = np.asarray(ring.coords, dtype=float)[:, :2]
            rings.append([_numbers(p, 3) for p in xy])
    return rings


def _pose(pose) -> list[float | None]:
    x, y, psi = (float(v) for v in pose[:3])
    return [*_numbers([x, y], 3), *_numbers([psi], 4)]


def scenario_data(scenario) -> dict:
    """The harbour of one scenario as the page draws it (polygons as rings of [x, y] m)."""
    bays = []
    for bay in scenario.bays:
        kind = (
            "occupied"
            if bay.index in scenario.occupied
            else ("goal" if bay.index == scenario.goal_bay else "free")
        )
        bays.append({"rings": _rings(bay.polygon), "fill": _BAY_FILL[kind]})
    from asv.plotting import _COLOURS as OBSTACLE_COLOURS  # one palette with the figures

    obstacles = [
        {"rings": _rings(o.polygon), "fill": OBSTACLE_COLOURS.get(o.kind, "#7f7f7f")}
        for o in scenario.obstacles
    ]
    return {
        "seed": int(scenario.seed),
        "goal_bay": int(scenario.goal_bay),
        "bounds": _numbers(scenario.config.bounds, 3),
        "bays": bays,
        "obstacles": obstacles,
        "spawn": _pose(scenario.spawn),
        "target": _pose(scenario.target),
        "hull": _rings(_hull(scenario))[0],
    }


def _hull(scenario):
    from asv.harbour import hull_polygon

    return hull_polygon(scenario.vessel_length, scenario.vessel_beam, (0.0, 0.0, 0.0))


def _thinned(n: int, limit: int) -> np.ndarray:
    """Indices of at most ``limit`` of ``n`` samples, evenly spread, first and last kept."""
    if n <= limit:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, limit)).astype(int))


def episode_data(record: EpisodeRecord, max_samples: int = MAX_SAMPLES) -> dict:
    """One row's episode for the page: outcome, and its trace and samples as columns.

    A trace that is not (M, 4) (an error row, or a malformed results file) gives an empty
    trajectory; samples that are not (M, 5) (rows written before they existed) give none.
    """
    trace = record.trace
    if not (isinstance(trace, np.ndarray) and trace.ndim == 2 and trace.shape[1] == 4):
        trace = np.zeros((0, 4))
    samples = record.samples
    has_samples = (
        len(trace) > 0
        and isinstance(samples, np.ndarray)
        and samples.shape == (len(trace), len(SAMPLE_COLUMNS))
    )
    keep = _thinned(len(trace), max_samples)
    trace = trace[keep]
    docked_at = record.time_to_dock_s
    out = {
        "controller": str(record.controller),
        "outcome": str(record.outcome),
        "message": str(record.message or "")[:MAX_MESSAGE],
        "time_to_dock_s": None if docked_at is None else _numbers([docked_at], 2)[0],
        "t": _numbers(trace[:, 0], 2),
        "x": _numbers(trace[:, 1], 3),
        "y": _numbers(trace[:, 2], 3),
        "psi": _numbers(trace[:, 3], 4),
        "samples": None,
    }
    if has_samples:
        picked = samples[keep]
        out["samples"] = {
            "speed": _numbers(picked[:, 0], 3),
            "force": [_numbers(picked[:, k], 3) for k in (1, 2, 3)],
            "clearance": _numbers(picked[:, 4], 3),
        }
    return out


def summary_table(summary: dict) -> dict:
    """The page's summary table: header and rows of cells (strings), one row per controller."""
    rows = []
    for name in summary["rows"]:
        block = summary["controllers"][name]
        rows.append(
            [
                str(name)
                if key is None
                else (str(block[key]) if key == "episodes" else report.fmt_cell(block[key], d, p))
                for _, key, d, p in TABLE_COLUMNS
            ]
        )
    return {"header": [c[0] for c in TABLE_COLUMNS], "rows": rows}


def _subtitle(summary: dict) -> str:
    s, run = summary["settings"], summary.get("run", {})
    when = f"{run['date']}; " if run.get("date") else ""
    return (
        f"{when}{s['scenarios']} scenario(s) of the {s['split']} split (seed {s['seed']}), "
        f"disturbance {s['disturbance']}, time limit {s['max_time']:g} s, traces every "
        f"{s['sample_dt']:g} s"
    )


def page_data(
    summary: dict,
    records: Sequence[EpisodeRecord],
    config: BenchConfig,
    max_samples: int = MAX_SAMPLES,
) -> dict:
    """Everything the page shows, JSON-ready: rows and colours, the summary table, warnings,
    and per scenario its harbour and every row's episode (in table order)."""
    from asv.plotting import controller_colour
    from asv.vessel import CYBERSHIP_II

    order = {name: k for k, name in enumerate(summary["rows"])}
    names = list(summary["rows"]) + sorted({r.controller for r in records} - set(order), key=str)
    scenarios = []
    for index in sorted({r.scenario for r in records if 0 <= r.scenario < config.scenarios}):
        rows = sorted(
            (r for r in records if r.scenario == index),
            key=lambda r: (order.get(r.controller, len(order)), str(r.controller)),
        )
        scenario = scenario_of(config, index)
        scenarios.append(
            {
                "index": int(index),
                **scenario_data(scenario),
                "episodes": [episode_data(r, max_samples) for r in rows],
            }
        )
    return {
        "version": DATA_VERSION,
        "title": "Docking benchmark replay",
        "subtitle": _subtitle(summary),
        "controllers": [{"name": str(n), "colour": controller_colour(str(n))} for n in names],
        "force_limits": _numbers(CYBERSHIP_II.tau_max, 3),
        "table": summary_table(summary),
        "warnings": [str(w) for w in summary.get("warnings", [])],
        "scenarios": scenarios,
    }


# ------------------------------------------------------------------------------- page
#: Characters that could end or confuse the data's <script> element, or a JS line (U+2028,
#: U+2029 are escaped by ensure_ascii already), as JSON escapes: JSON.parse restores them.
_UNSAFE = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026"}


def embed_json(data: dict) -> str:
    """``data`` as JSON text safe inside ``<script type="application/json">``: ASCII only, no
    ``<``, ``>`` or ``&`` (escaped as ``\\u003c`` ...), so no ``</script>`` or ``<!--`` can
    appear; ``JSON.parse`` of the element's text gives ``data`` back. NaN is refused."""
    text = json.dumps(data, ensure_ascii=True, allow_nan=False, separators=(",", ":"))
    return re.sub(r"[<>&]", lambda m: _UNSAFE[m.group(0)], text)


def _asset(name: str) -> str:
    return (resources.files("benchmarks") / "replay" / name).read_text(encoding="utf-8")


def _sha256(text: str) -> str:
    return base64.b64encode(hashlib.sha256(text.encode("utf-8")).digest()).decode("ascii")


def render(data: dict) -> str:
    """The page's HTML: the template with its style, script and data filled in once.

    The placeholders are filled in one pass over the template, so a ``{{...}}`` inside the
    data stays text.
    """
    style, script = _asset("replay.css"), _asset("replay.js")
    csp = (
        "default-src 'none'; "
        f"script-src 'sha256-{_sha256(script)}'; "
        f"style-src 'sha256-{_sha256(style)}'; "
        "img-src 'none'; base-uri 'none'; form-action 'none'"
    )
    fill = {"CSP": csp, "STYLE": style, "SCRIPT": script, "DATA": embed_json(data)}
    return re.sub(r"\{\{([A-Z]+)\}\}", lambda m: fill[m.group(1)], _asset("page.html"))


def write_html(
    path: Path,
    summary: dict,
    records: Sequence[EpisodeRecord],
    config: BenchConfig,
    max_samples: int = MAX_SAMPLES,
) -> Path:
    """Write report.html for a benchmark run (see the module's docstring); returns ``path``."""
    path = Path(path)
    path.write_text(render(page_data(summary, records, config, max_samples)), encoding="utf-8")
    return path
