"""docs/mpc.md, "Adding a map-based cost term", run as written: the section's Python block
defines a term in mpc.costs' namespace, its TOML block is the variant line; the term is
registered, the overlay resolved, one closed-loop step flown, and the term's cost in the NLP
checked against the fitted field evaluated independently (numpy spline) at the plan's end."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

import mpc.costs
from asv.dataset import scenario_seed
from asv.errors import ConfigurationError
from asv.harbour import make_scenario
from mpc.config import TermSpec
from mpc.controller import make_controller
from mpc.field import field_numpy, outside_penalty_numpy
from mpc.registry import VARIANTS

DOC = Path(__file__).resolve().parents[1] / "docs" / "mpc.md"
SECTION = "## Adding a map-based cost term"


def _blocks() -> tuple[str, str]:
    text = DOC.read_text()
    start = text.index(SECTION)
    section = text[start : text.index("\n## ", start + len(SECTION))]
    python = re.findall(r"```python\n(.*?)```", section, re.S)
    toml = re.findall(r"```toml\n(.*?)```", section, re.S)
    assert len(python) == 1 and len(toml) == 1, "the walk-through has one block of each"
    return python[0], toml[0]


@pytest.fixture
def terminal_reward(monkeypatch):
    """The walk-through's term, defined where the doc puts it and registered by name."""
    code, _ = _blocks()
    namespace = dict(vars(mpc.costs))
    before = set(namespace)
    exec(compile(code, f"{DOC}:{SECTION}", "exec"), namespace)  # our own docs, not input
    new = [namespace[k] for k in set(namespace) - before]
    (cls,) = [v for v in new if isinstance(v, type) and issubclass(v, mpc.costs.CostTerm)]
    monkeypatch.setitem(mpc.costs.TERMS, cls.name, cls)
    return cls


# mpc-learned is the real-time form: the term's field_uses keeps its field out of the graph
# (a mismatch would warn).
@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_the_walkthrough_term_flies_from_its_two_blocks(terminal_reward, tmp_path):
    _, toml = _blocks()
    name = re.search(r'^name = "(.+)"', toml, re.M).group(1)
    path = tmp_path / f"{name}.toml"
    path.write_text(toml)
    ctl = make_controller(path, model="default")
    assert ctl.name == name and "terminal_reward" in ctl.nlp.term_keys
    assert "reward" in ctl.map_kinds
    scenario = make_scenario(scenario_seed(0, "test", 2))
    ctl.reset(scenario)
    state = np.array([*scenario.spawn, 0.1, 0.0, 0.0])
    tau = ctl.act(0.0, state)
    assert np.all(np.isfinite(tau)) and ctl.step_diagnostics()["fallback"] == 0.0

    # The term's cost in the NLP at the plan, from the maps this step used, against the
    # numpy twin of the field: -R~(x_N - centre) + outside penalty.
    maps, grid = ctl._maps, ctl.context.reward_grid
    params = ctl.nlp.params
    p = np.zeros(params.size)
    p[params.slices["weights"]] = 1.0
    p[params.slices["reward_coeffs"]] = maps.reward_coeffs
    p[params.slices["reward_centre"]] = maps.centre
    i = ctl.nlp.term_keys.index("terminal_reward")
    got = float(np.asarray(ctl.nlp.term_costs(ctl.plan.w, p)).ravel()[i])
    x_n = ctl.last_plan[-1]
    px, py = x_n[0] - maps.centre[0], x_n[1] - maps.centre[1]
    coeffs = np.asarray(maps.reward_coeffs).reshape(grid.n_y, grid.n_x, order="F")
    want = -float(field_numpy(px, py, coeffs, grid)) + float(
        outside_penalty_numpy(px, py, grid, terminal_reward().outside_weight)
    )
    assert got == pytest.approx(want, rel=1e-9, abs=1e-12)
    assert abs(want) > 1e-6  # the field is not flat there: the check can fail


def test_a_term_that_reads_a_map_the_pipeline_does_not_compute_is_refused(
    terminal_reward, monkeypatch
):
    class RouteMapTerm(terminal_reward):
        name = "route_map"
        maps = ("route",)

    monkeypatch.setitem(mpc.costs.TERMS, "route_map", RouteMapTerm)
    base = VARIANTS["mpc-handcrafted"]
    bad = dataclasses.replace(base, terms=(*base.terms, TermSpec("route_map", 1.0)))
    with pytest.raises(ConfigurationError, match=r"route_map.*\['route'\].*\['reward', 'value'\]"):
        make_controller(bad)
