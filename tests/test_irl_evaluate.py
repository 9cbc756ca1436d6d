"""`asvdock evaluate` end to end on a tiny dataset: the table, the counterfactual and the
paired differences against the first model, checked against the table's own means."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from asv.cli import main
from asv.dataset import GenerationConfig, generate
from asv.planner import PlannerConfig

PAPER_ONLY = Path(__file__).resolve().parents[1] / "irl" / "models" / "paper-only.pt"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("eval") / "ds"
    config = GenerationConfig(n_train=2, n_test=3, seed=4, planner=PlannerConfig(iterations=300))
    generate(out, config, workers=1, progress=False)
    return out


def test_evaluate_writes_the_table_and_each_models_difference_from_the_first(
    tiny, tmp_path, capsys
):
    out = tmp_path / "eval.json"
    argv = ["evaluate", "--data", str(tiny), "--rollouts", "2", "--threads", "1"]
    argv += ["--baselines", f"paper-only={PAPER_ONLY}", "--json", str(out)]
    assert main(argv) == 0  # the shipped model, a two-stage network, is the reference
    printed = capsys.readouterr().out
    assert "difference from this model" in printed and "paper-only" in printed
    result = json.loads(out.read_text())
    table = result["table"]
    assert set(table) == {"two-stage (this model)", "paper-only", "hand-crafted"}
    main_row = table["two-stage (this model)"]
    assert "difference_from_this_model" not in main_row
    for name in ("paper-only", "hand-crafted"):
        for score in ("nll_per_step", "hausdorff_m", "modified_hausdorff_m"):
            diff = table[name]["difference_from_this_model"][score]
            # Paired on the same samples: the mean difference is the difference of the means.
            assert diff["mean"] == pytest.approx(table[name][score] - main_row[score], abs=1e-12)
            assert diff["low"] <= diff["mean"] <= diff["high"]
    assert result["n_test_demonstrations"] == 3
    # The test demonstrations' harbour rules, as asv.metrics measures them one by one.
    from asv.dataset import load
    from asv.metrics import rule_metrics, rule_summary

    demos = load(tiny, "test")
    expected = rule_summary(rule_metrics(d.scenario, d.t, d.eta) for d in demos)
    assert result["demonstration_rules"] == expected
    assert "test demonstrations' harbour rules" in printed


def test_a_single_test_demonstration_gives_differences_without_an_interval(tmp_path, capsys):
    # A bootstrap over one demonstration would be an interval of zero width: none is given.
    config = GenerationConfig(n_train=2, n_test=1, seed=4, planner=PlannerConfig(iterations=300))
    generate(tmp_path / "ds", config, workers=1, progress=False)
    out = tmp_path / "e.json"
    argv = ["evaluate", "--data", str(tmp_path / "ds"), "--rollouts", "1", "--json", str(out)]
    assert main(argv) == 0
    assert "(no interval)" in capsys.readouterr().out
    diff = json.loads(out.read_text())["table"]["hand-crafted"]["difference_from_this_model"]
    assert diff["nll_per_step"]["low"] is None and diff["nll_per_step"]["high"] is None
