"""The baselines table of docs/benchmark.md and the README from a benchmark's summary.json.

Run ``python -m benchmarks.baselines_table out/baselines-paper/summary.json`` after the
``asvdock bench`` command in docs/benchmark.md ("Baselines"); it prints one markdown table:
per controller, episodes docked, collisions, timeouts, the time ratio to the oracle (median
and p90), the compute per step (median / p95) and what the controller was trained on.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from benchmarks.report import RULE_COLUMNS, fmt_cell

#: What each controller learned from, and what that cost (irl/models/README.md, docs/irl.md).
TRAINING = {
    "expert": "none: the demonstrator (RRT* + PD)",
    "expert-rules": "none: the harbour-master demonstrator",
    "oracle": "none (OCP with full knowledge)",
    "mpc-learned": "reward model: 500 + 100 demos (355 s), 680 s",
    "mpc-handcrafted": "none",
    "mpc-handcrafted-rules": "none (the rules written by hand)",
    "mpc-learned-route": "the reward model; route: 120 + 20 expert-rules demos (843 s), 62 s",
    "mpc-learned-route-expert": "the reward model; route: 120 + 20 expert demos (262 s), 54 s",
    "mppi-learned": "the same reward model",
    "mppi-handcrafted": "none",
    "bc": "150 + 30 demos (190 s), 133 s",
    "ppo-shaped": "606,208 env steps, 537 s",
    "ppo-learned": "122,880 env steps, 672 s",
}


def baselines_table(summary: dict) -> str:
    """The markdown table of one family's run (``summary`` as ``asvdock bench --json``)."""
    head = (
        "| controller | docked | collisions | timeouts | time ratio to the oracle (median / "
        "p90) | step ms (median / p95) | training |"
    )
    lines = [head, "|---|---|---|---|---|---|---|"]
    for name in summary["rows"]:
        c = summary["controllers"][name]
        episodes = c["episodes"]
        collisions = round(c["collision_rate"] * episodes)
        timeouts = round(c["timeout_rate"] * episodes)
        ratio = (
            f"{fmt_cell(c['time_ratio_to_oracle_median'], 2)} / "
            f"{fmt_cell(c['time_ratio_to_oracle_p90'], 2)}"
        )
        step = f"{fmt_cell(c['step_ms_median'], 2)} / {fmt_cell(c['step_ms_p95'], 2)}"
        cells = [f"`{name}`", f"{c['docked']}/{episodes}", str(collisions), str(timeouts)]
        cells += [ratio, step, TRAINING.get(name, "-")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def learning_table(summary: dict) -> str:
    """What learning adds: per controller, docked, the time ratio to the oracle and every
    harbour-rule measure (:data:`benchmarks.report.RULE_COLUMNS`), one markdown table."""
    head = "| controller | docked | time ratio to the oracle (median / p90) | "
    head += " | ".join(h for h, *_ in RULE_COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(RULE_COLUMNS) + 3)]
    for name in summary["rows"]:
        c = summary["controllers"][name]
        ratio = (
            f"{fmt_cell(c['time_ratio_to_oracle_median'], 2)} / "
            f"{fmt_cell(c['time_ratio_to_oracle_p90'], 2)}"
        )
        cells = [f"`{name}`", f"{c['docked']}/{c['episodes']}", ratio]
        cells += [fmt_cell(c.get(key), digits, pct) for _, key, digits, pct in RULE_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("summary", nargs="+", help="summary.json of an asvdock bench run")
    parser.add_argument(
        "--rules", action="store_true", help="the harbour rules' table (what learning adds)"
    )
    args = parser.parse_args(argv)
    for path in args.summary:
        summary = json.loads(Path(path).read_text())
        scenarios = summary.get("settings", {}).get("scenarios", "?")
        print(f"**{scenarios} scenarios** ({path})\n")
        print(learning_table(summary) if args.rules else baselines_table(summary))
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
