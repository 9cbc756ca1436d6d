"""The behaviour-cloning example (examples/): its pieces by hand, and the whole script on tiny
settings (the full run is `make example`, not part of the suite)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from asv.harbour import make_scenario
from asv.sim import PlantConfig, check_controller, run_episode


def test_policy_features_by_hand():
    from examples.bc_policy import policy_features

    psi = math.pi / 2  # heading north: body x is world y
    obs = np.array([1.0, 2.0, psi, 0.1, -0.2, 0.3, 1.0, 5.0, 0.0])
    f = policy_features(obs)[0]
    np.testing.assert_allclose(
        f, [3.0, 0.0, math.sin(-psi), math.cos(-psi), 0.1, -0.2, 0.3], atol=1e-12
    )


def test_saved_policy_loads_registers_and_conforms(tmp_path, monkeypatch):
    import torch

    from asv import controllers
    from examples.bc_policy import MlpPolicy, load_policy, save_policy

    torch.manual_seed(0)
    net = MlpPolicy(hidden=8)
    path = save_policy(net, tmp_path / "p.pt")
    obs = np.array([1.0, 2.0, 0.3, 0.1, -0.2, 0.3, 1.0, 5.0, 0.0])
    with torch.no_grad():
        from examples.bc_policy import policy_features

        expected = net(torch.as_tensor(policy_features(obs), dtype=torch.float32)).numpy()[0]
    np.testing.assert_allclose(load_policy(path)(obs), expected, rtol=1e-6)
    monkeypatch.setenv("ASV_BC_POLICY", str(path))
    assert "bc-policy" in controllers.names()
    check_controller("bc-policy", steps=2)
    ep = run_episode(make_scenario(0), controllers.build("bc-policy"), PlantConfig(max_time=1.0))
    assert len(ep.t) > 1 and np.all(np.isfinite(ep.tau_cmd))


def test_missing_policy_file_is_a_clear_error(tmp_path):
    from asv.errors import ConfigurationError
    from examples.bc_policy import load_policy

    with pytest.raises(ConfigurationError, match="examples.behaviour_cloning"):
        load_policy(tmp_path / "none.pt")


@pytest.mark.slow
def test_example_runs_on_tiny_settings(tmp_path):
    from examples.behaviour_cloning import main

    summary = main(["--quick", "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["fit"]["train_transitions"] == summary["fit"]["train_transitions"] > 100
    assert len(saved["env"]) == 1 and saved["env_expert"][0]["outcome"] == "docked"
    assert set(saved["bench"]) == {"expert", "bc-policy"}
    assert (tmp_path / "policy.pt").is_file()
