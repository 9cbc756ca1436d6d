"""How long the expert takes: one 10,000-iteration RRT* plan, one PD episode, dataset throughput.

Run ``python -m benchmarks.expert_generation [--seeds 8] [--dataset 12] [--workers 2]
[--rules-family varied]``. Figures are medians over the seeds, measured in one process (wall
time, ``time.perf_counter``); the dataset part runs ``asv.dataset.generate`` end to end, as
``asvdock generate`` does. The rules part plans each of ``--seeds`` training scenarios of
``--rules-family`` with the paper's expert and with ``expert-rules`` (``reset``: checker,
RRT*, reference), paired, and reports both medians and their ratio: what the rules cost per
plan.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

from asv.dataset import GenerationConfig, generate, scenario_seed
from asv.expert import RrtStarPdExpert
from asv.expert_rules import RulesExpert
from asv.families import scenario_for
from asv.harbour import make_scenario
from asv.planner import PlannerConfig, make_edge_checker, plan_path
from asv.sim import run_episode


def _median(values):
    return statistics.median(values) if values else float("nan")


def _rules_plan_times(n: int, family: str) -> tuple[list[float], list[float]]:
    """Wall time of ``reset`` (checker, RRT*, reference) of the paper's expert and of
    expert-rules on the first ``n`` training scenarios of ``family``, paired."""
    plain_s, rules_s = [], []
    for index in range(n):
        scenario = scenario_for(family, scenario_seed(0, "train", index), index, None)
        for expert, times in ((RrtStarPdExpert(), plain_s), (RulesExpert(), rules_s)):
            t0 = time.perf_counter()
            expert.reset(scenario)
            times.append(time.perf_counter() - t0)
    return plain_s, rules_s


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=8, help="scenarios to time plan and episode")
    parser.add_argument("--dataset", type=int, default=12, help="demonstrations for throughput")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--rules-family", default="varied", help="harbour family of the rules expert's timing"
    )
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args(argv)

    config = PlannerConfig()
    field_s, plan_s, episode_s, sim_s, steps = [], [], [], [], []
    for seed in range(args.seeds):
        scenario = make_scenario(1000 + seed)
        t0 = time.perf_counter()
        checker = make_edge_checker(scenario, config)
        t1 = time.perf_counter()
        plan_path(scenario, config, checker)
        t2 = time.perf_counter()
        field_s.append(t1 - t0)
        plan_s.append(t2 - t1)
        t3 = time.perf_counter()
        episode = run_episode(scenario, RrtStarPdExpert())
        episode_s.append(time.perf_counter() - t3)
        sim_s.append(episode_s[-1] - episode.reset_seconds)
        steps.append(len(episode.tau))

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        n_train = max(1, args.dataset - args.dataset // 10)
        generate(
            Path(tmp),
            GenerationConfig(n_train=n_train, n_test=args.dataset - n_train, seed=12345),
            workers=args.workers,
            progress=False,
        )
        dataset_s = time.perf_counter() - t0

    plain_s, rules_s = _rules_plan_times(args.seeds, args.rules_family)
    figures = {
        "rrt_star_iterations": config.iterations,
        "clearance_field_s_median": _median(field_s),
        "plan_s_median": _median(plan_s),
        "episode_s_median": _median(episode_s),
        "episode_sim_only_s_median": _median(sim_s),
        "episode_steps_median": _median(steps),
        "dataset_demos": args.dataset,
        "dataset_workers": args.workers,
        "dataset_s": dataset_s,
        "dataset_demos_per_s": args.dataset / dataset_s,
        "projected_550_demos_s": 550 * dataset_s / args.dataset,
        "rules_family": args.rules_family,
        "plan_expert_s_median": _median(plain_s),
        "plan_expert_rules_s_median": _median(rules_s),
        "plan_rules_to_expert_ratio_median": _median(
            [r / p for r, p in zip(rules_s, plain_s, strict=True)]
        ),
    }
    for key, value in figures.items():
        print(f"{key:32s} {value:.3f}" if isinstance(value, float) else f"{key:32s} {value}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return figures


if __name__ == "__main__":
    main()
