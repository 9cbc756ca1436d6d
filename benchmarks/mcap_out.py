"""``asvdock bench --mcap-dir DIR``: one MCAP file per benchmark scenario, for Foxglove.

Each file (``DIR/scenario_000.mcap``, ...) holds the scenario's harbour and every row's run on
it as the benchmark stores the row (:class:`benchmarks.records.EpisodeRecord`): the pose at
every ``trace`` sample (``sample_dt`` apart) and ``|X|, |Y|, |N|`` of the applied force over
the limits at the same samples; topics and schemas in :mod:`asv.logs.mcap_out`. Rows keep no
reward map and no force vector: ``asvdock dock --index I --controller NAME --mcap FILE``
writes one row's episode in full.

The rows are read back from ``OUT/episodes.jsonl`` (the results file the run just wrote), with
the results file's own rule: per scenario and row the first stored row whose definition is
the row's today (:func:`benchmarks.definitions.row_definitions`).
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.config import BenchConfig, scenario_of


def current_records(out_dir: str | Path, config: BenchConfig) -> dict[int, list]:
    """The rows of this run's scenarios and rows in ``OUT/episodes.jsonl``, by scenario."""
    from benchmarks.definitions import row_definitions  # noqa: PLC0415
    from benchmarks.records import EpisodeRecord  # noqa: PLC0415

    definitions = row_definitions(config)
    rows = set(config.rows)
    chosen: dict[tuple[int, str], EpisodeRecord] = {}
    with open(Path(out_dir) / "episodes.jsonl") as f:
        for line in f:
            data = json.loads(line)
            if data.get("type") != "episode":
                continue
            record = EpisodeRecord.from_dict(data)
            current = record.definition == definitions.get(record.controller, record.definition)
            if record.controller in rows and record.scenario < config.scenarios and current:
                chosen.setdefault(record.key, record)
    by_scenario: dict[int, list] = {}
    order = {name: k for k, name in enumerate(config.rows)}
    for (scenario, _), record in sorted(chosen.items(), key=lambda kv: (kv[0][0], order[kv[0][1]])):
        by_scenario.setdefault(scenario, []).append(record)
    return by_scenario


def write_bench_mcap(out_dir: str | Path, mcap_dir: str | Path, config: BenchConfig) -> list[Path]:
    """Write ``mcap_dir/scenario_III.mcap`` for every scenario of the run; returns the paths."""
    from asv.logs.mcap_out import track_from_record, write_episode_mcap  # noqa: PLC0415

    mcap_dir = Path(mcap_dir)
    mcap_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for index, records in current_records(out_dir, config).items():
        tracks = [t for t in (track_from_record(r) for r in records) if t is not None]
        path = mcap_dir / f"scenario_{index:03d}.mcap"
        write_episode_mcap(path, scenario_of(config, index), tracks)
        written.append(path)
    return written
