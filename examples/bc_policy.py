"""A behaviour-cloned MLP policy for ``asv-docking/Dock-v0``, and its registration as the
controller ``bc-policy`` (a provider module for ``asvdock bench``).

The policy sees the env's flat observation (9,) through :func:`policy_features`: the target
offset in the body frame, the heading error as sine and cosine, and the body velocities. It
knows nothing of the obstacles (no path, no map), which is the point of the example: a
minimal learned baseline next to the NMPC, not a good docking controller.

Used as a provider (the checkpoint from ``ASV_BC_POLICY``, else ``out/examples/bc/policy.pt``)::

    .venv/bin/python -m asv.cli bench --provider examples.bc_policy \\
        --controllers bc-policy,mpc-learned --scenarios 3 --no-oracle

(``python -m`` puts the current directory on the path; every bench worker then imports this
module and finds ``bc-policy`` registered.)
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch

from asv.controllers import register
from asv.envs import PolicyController
from asv.errors import ConfigurationError

DEFAULT_PATH = Path("out/examples/bc/policy.pt")
N_FEATURES = 7


def policy_features(obs: np.ndarray) -> np.ndarray:
    """Features (N, 7) of flat observations (N, 9): target offset in the body frame (m),
    sin and cos of the heading error, u, v (m/s), r (rad/s)."""
    obs = np.atleast_2d(np.asarray(obs, dtype=np.float64))
    x, y, psi, u, v, r, xt, yt, psit = obs.T
    c, s = np.cos(psi), np.sin(psi)
    dx, dy = xt - x, yt - y
    err = psit - psi
    return np.stack([c * dx + s * dy, -s * dx + c * dy, np.sin(err), np.cos(err), u, v, r], axis=1)


class MlpPolicy(torch.nn.Module):
    """features -> hidden tanh layers -> tanh: a normalised force in (-1, 1)^3."""

    def __init__(self, hidden: int = 64, layers: int = 2) -> None:
        super().__init__()
        self.hidden, self.layers = hidden, layers
        dims = [N_FEATURES] + [hidden] * layers
        blocks: list[torch.nn.Module] = []
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            blocks += [torch.nn.Linear(a, b), torch.nn.Tanh()]
        self.net = torch.nn.Sequential(*blocks, torch.nn.Linear(dims[-1], 3), torch.nn.Tanh())
        # Feature scales: metres of offset and small velocities; fixed, not learned.
        self.register_buffer(
            "scale", torch.tensor([0.2, 0.2, 1.0, 1.0, 5.0, 5.0, 5.0], dtype=torch.float32)
        )

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.net(features * self.scale)


class BcPolicy:
    """The env-facing policy: flat observation (9,) -> normalised action (3,) float64."""

    def __init__(self, net: MlpPolicy) -> None:
        self.net = net.eval()

    @torch.no_grad()
    def __call__(self, obs) -> np.ndarray:
        feats = torch.as_tensor(policy_features(obs), dtype=torch.float32)
        return self.net(feats).numpy()[0].astype(np.float64)


def save_policy(policy: MlpPolicy, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(
        {"hidden": policy.hidden, "layers": policy.layers, "state": policy.state_dict()}, tmp
    )
    tmp.replace(path)
    return path


def load_policy(path: str | Path | None = None) -> BcPolicy:
    """The policy saved at ``path`` (default: ``$ASV_BC_POLICY``, else :data:`DEFAULT_PATH`)."""
    path = Path(path or os.environ.get("ASV_BC_POLICY") or DEFAULT_PATH)
    if not path.is_file():
        raise ConfigurationError(
            f"{path}: no behaviour-cloning policy; run python -m examples.behaviour_cloning"
        )
    payload = torch.load(path, map_location="cpu", weights_only=True)
    policy = MlpPolicy(int(payload["hidden"]), int(payload["layers"]))
    policy.load_state_dict(payload["state"])
    return BcPolicy(policy)


@register("bc-policy")
def build_bc_policy(**options) -> PolicyController:
    """The registry's ``bc-policy``: the saved MLP as a controller (``path=`` optional)."""
    options.pop("model", None)  # the benchmark's reward-model option means nothing here
    path = options.pop("path", None)
    if options:
        raise ConfigurationError(f"unknown bc-policy option(s) {sorted(options)}")
    return PolicyController(load_policy(path), name="bc-policy")
