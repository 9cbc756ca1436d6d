"""Behaviour cloning of the expert demonstrations: the registered controller ``bc``.

The baseline a learning-for-control reader asks for first: a policy fitted to the expert's
forces by regression, with no cost, no model and no planning. To be a fair baseline it sees
what the reward model sees of the harbour, not just the target: the environment, goal
proximity and goal region channels of the vessel-centred 4 m feature grid
(:func:`asv.features.feature_maps`), pooled 2 x 2 to 20 x 20 cells, plus the target offset, the
heading and the body velocities. A small CNN maps them to the normalised force in (-1, 1)^3
(times the thrust limits: always within them).

Training (:func:`train_policy`, ``python -m irl.bc --data DIR --out PATH``): the commanded
forces of the training split (``tau_cmd``: with DART noise, the expert's decision, not the
injected force), every ``stride``-th step, mean squared error, Adam; the checkpoint with the
best loss on the test split's demonstrations is kept. The shipped ``irl/models/bc.pt`` and the
command that made it: irl/models/README.md.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asv.atomic import atomic_write, check_output_file
from asv.controllers import register
from asv.errors import ConfigurationError
from asv.features import GridSpec, feature_maps
from asv.harbour import Scenario
from asv.vessel import CYBERSHIP_II
from irl.checkpoints import checkpoint_option, load_checked_state, read_checkpoint, run_command

__all__ = [
    "BC_VERSION",
    "BcController",
    "BcNetwork",
    "BcTrainConfig",
    "load_policy",
    "policy_inputs",
    "save_policy",
    "train_policy",
]

BC_VERSION = 1
DEFAULT_PATH = Path(__file__).resolve().parent / "models" / "bc.pt"
#: The feature channels the policy sees: environment, goal proximity, goal region.
CHANNELS = (0, 1, 2)
POOL = 2
N_VECTOR = 9
#: A behaviour-cloning checkpoint is a few hundred KB; a larger file is not one.
MAX_BC_BYTES = 16 * 1024**2


def policy_inputs(
    scenario: Scenario, states: np.ndarray, grid: GridSpec | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The policy's inputs for states (N, 6) [x, y, psi, u, v, r] in ``scenario``.

    Returns
    -------
    maps : (N, 3, 20, 20) float32
        Environment, goal proximity and goal region around each state, 2 x 2 mean-pooled.
    vector : (N, 9) float32
        Target offset in the world frame (m), cos and sin of the heading, sin and cos of the
        heading error to the target pose, u, v (m/s), r (rad/s).
    """
    grid = grid or GridSpec()
    states = np.atleast_2d(np.asarray(states, dtype=float))
    n = grid.size // POOL
    maps = np.empty((len(states), len(CHANNELS), n, n), dtype=np.float32)
    for i, s in enumerate(states):
        full = feature_maps(scenario, s, None, grid)[list(CHANNELS)]
        maps[i] = full.reshape(len(CHANNELS), n, POOL, n, POOL).mean(axis=(2, 4))
    tx, ty, tpsi = scenario.target
    psi = states[:, 2]
    err = tpsi - psi
    vector = np.stack(
        [
            tx - states[:, 0],
            ty - states[:, 1],
            np.cos(psi),
            np.sin(psi),
            np.sin(err),
            np.cos(err),
            states[:, 3],
            states[:, 4],
            states[:, 5],
        ],
        axis=1,
    ).astype(np.float32)
    return maps, vector


class BcNetwork(torch.nn.Module):
    """maps (N, 3, 20, 20) and vector (N, 9) -> normalised force (N, 3) in (-1, 1).

    Two strided convolutions (16 and 32 channels) over the maps, then one hidden layer of
    ``hidden`` units over their output and the vector; about 60,000 weights at 64.
    """

    def __init__(self, hidden: int = 64) -> None:
        super().__init__()
        if isinstance(hidden, bool) or not isinstance(hidden, int) or not 8 <= hidden <= 1024:
            raise ConfigurationError(f"bc hidden width must be an integer 8..1024, got {hidden!r}")
        self.hidden = hidden
        c = len(CHANNELS)
        self.conv = torch.nn.Sequential(
            torch.nn.Conv2d(c, 16, 3, stride=2, padding=1),
            torch.nn.ReLU(),
            torch.nn.Conv2d(16, 32, 3, stride=2, padding=1),
            torch.nn.ReLU(),
            torch.nn.Flatten(),
        )
        n = GridSpec().size // POOL
        flat = 32 * math.ceil(math.ceil(n / 2) / 2) ** 2
        self.head = torch.nn.Sequential(
            torch.nn.Linear(flat + N_VECTOR, hidden),
            torch.nn.Tanh(),
            torch.nn.Linear(hidden, 3),
            torch.nn.Tanh(),
        )
        # Fixed input scales: metres of offset, unit trigonometry, small velocities.
        self.register_buffer(
            "scale", torch.tensor([0.2, 0.2, 1, 1, 1, 1, 5, 5, 5], dtype=torch.float32)
        )

    def forward(self, maps: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.conv(maps), vector * self.scale], dim=1))


@dataclass(frozen=True)
class BcTrainConfig:
    """Settings of :func:`train_policy`."""

    epochs: int = 8
    batch: int = 256
    lr: float = 3e-4
    weight_decay: float = 1e-2
    hidden: int = 64
    stride: int = 2  # every stride-th step of a demonstration (0.2 s at the 0.1 s period)
    seed: int = 0

    def __post_init__(self) -> None:
        for key, low, high in (("epochs", 1, 10000), ("batch", 1, 1 << 16), ("stride", 1, 1000)):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ConfigurationError(
                    f"bc {key} must be an integer {low}..{high}, got {value!r}"
                )
        if not (isinstance(self.lr, int | float) and 0 < self.lr <= 1):
            raise ConfigurationError(f"bc lr must be in (0, 1], got {self.lr!r}")
        if not (isinstance(self.weight_decay, int | float) and 0 <= self.weight_decay <= 1):
            raise ConfigurationError(
                f"bc weight_decay must be in [0, 1], got {self.weight_decay!r}"
            )


def demo_arrays(demos: Sequence[Any], stride: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inputs and targets of every ``stride``-th step: maps, vectors, normalised forces."""
    tau_max = np.asarray(CYBERSHIP_II.tau_max, dtype=float)
    maps, vectors, actions = [], [], []
    for demo in demos:
        states = np.hstack([np.asarray(demo.eta, float), np.asarray(demo.nu, float)])[:-1]
        tau = getattr(demo, "tau_cmd", None)
        tau = np.asarray(demo.tau if tau is None else tau, dtype=float).reshape(-1, 3)
        if not len(tau):
            continue
        pick = np.arange(0, len(tau), stride)
        m, v = policy_inputs(demo.scenario, states[pick])
        maps.append(m)
        vectors.append(v)
        actions.append(np.clip(tau[pick] / tau_max, -1, 1).astype(np.float32))
    if not actions:
        raise ConfigurationError("no demonstration steps to learn from")
    return np.concatenate(maps), np.concatenate(vectors), np.concatenate(actions)


def train_policy(
    train_demos: Sequence[Any], val_demos: Sequence[Any], config: BcTrainConfig = BcTrainConfig()
) -> tuple[BcNetwork, dict]:
    """Fit :class:`BcNetwork` to the demonstrations' commanded forces (see module docstring).

    Returns the network with the best validation loss and a record of the fit (losses per
    epoch, the mean-action baseline, sample counts, seconds).
    """
    torch.manual_seed(config.seed)
    start = time.perf_counter()
    x_m, x_v, y = (torch.from_numpy(a) for a in demo_arrays(train_demos, config.stride))
    v_m, v_v, v_y = (torch.from_numpy(a) for a in demo_arrays(val_demos, config.stride))
    features_s = time.perf_counter() - start
    net = BcNetwork(config.hidden)
    opt = torch.optim.AdamW(net.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    gen = torch.Generator().manual_seed(config.seed)
    best, best_state, history = math.inf, None, []
    for _ in range(config.epochs):
        net.train()
        order = torch.randperm(len(y), generator=gen)
        for k in range(0, len(y), config.batch):
            idx = order[k : k + config.batch]
            loss = torch.mean((net(x_m[idx], x_v[idx]) - y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
        net.eval()
        with torch.no_grad():
            val = float(torch.mean((net(v_m, v_v) - v_y) ** 2))
        history.append(round(val, 5))
        if val < best:
            best, best_state = val, {k: t.clone() for k, t in net.state_dict().items()}
    net.load_state_dict(best_state)
    net.eval()
    with torch.no_grad():
        train_mse = float(torch.mean((net(x_m, x_v) - y) ** 2))
    return net, {
        "train_samples": len(y),
        "val_samples": len(v_y),
        "train_mse": train_mse,
        "val_mse": best,
        "val_mse_mean_action": float(torch.mean((v_y - y.mean(0)) ** 2)),
        "val_history": history,
        "features_s": round(features_s, 1),
        "seconds": round(time.perf_counter() - start, 1),
    }


def save_policy(net: BcNetwork, path: str | Path, record: dict | None = None) -> Path:
    """Write the network atomically: weights, width, version and the fit record (plain types,
    so that it loads with ``weights_only``)."""
    payload = {"version": BC_VERSION, "hidden": net.hidden, "state": net.state_dict()}
    payload["record"] = dict(record or {})
    path = Path(path)
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def load_policy(path: str | Path | None = None) -> BcNetwork:
    """The network saved at ``path`` (default: the shipped ``irl/models/bc.pt``).

    Raises
    ------
    ConfigurationError
        One line: missing, too large, not a bc checkpoint, another version, or weights whose
        names or shapes are not the network's (checked before any is copied).
    """
    path = Path(path) if path is not None else DEFAULT_PATH
    payload = read_checkpoint(path, "bc", BC_VERSION, MAX_BC_BYTES)
    net = BcNetwork(payload.get("hidden"))
    load_checked_state(net, payload.get("state"), path, "bc")
    return net.eval()


class BcController:
    """The simulator's controller protocol around a :class:`BcNetwork`.

    Parameters
    ----------
    net : BcNetwork
    name : str
    """

    planned_path = None

    def __init__(self, net: BcNetwork, name: str = "bc") -> None:
        self.net = net.eval()
        self.name = name
        self.tau_max = np.asarray(CYBERSHIP_II.tau_max, dtype=float)
        self._scenario: Scenario | None = None
        self._diag: dict[str, float] = {}

    def reset(self, scenario: Scenario) -> None:
        self._scenario = scenario
        self._diag = {}

    @torch.no_grad()
    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        """Force (3,) N, N, N m; zero for a state with NaN or infinite entries (no map can
        be drawn around it)."""
        if self._scenario is None:
            raise RuntimeError("act() before reset()")
        start = time.perf_counter()
        state = np.asarray(state, dtype=float).reshape(6)
        if not np.all(np.isfinite(state)):
            self._diag = {"step_ms": 0.0, "fallback": 1.0}
            return np.zeros(3)
        maps, vector = policy_inputs(self._scenario, state[None])
        action = self.net(torch.from_numpy(maps), torch.from_numpy(vector)).numpy()[0]
        self._diag = {"step_ms": 1e3 * (time.perf_counter() - start), "fallback": 0.0}
        return np.clip(action.astype(float), -1.0, 1.0) * self.tau_max

    def step_diagnostics(self) -> dict[str, float]:
        return dict(self._diag)


@register("bc")
def build_bc(**options: Any) -> BcController:
    """The registry's ``bc``: the shipped checkpoint (``path=`` another one)."""
    return BcController(load_policy(checkpoint_option("bc", options, DEFAULT_PATH)))


def main(argv: list[str] | None = None) -> int:
    """``python -m irl.bc --data DIR --out PATH``: train and save a policy."""
    from asv.dataset import load  # noqa: PLC0415

    p = argparse.ArgumentParser(prog="python -m irl.bc", description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="dataset directory (asvdock generate)")
    p.add_argument("--out", required=True, help="checkpoint to write")
    p.add_argument("--epochs", type=int, default=BcTrainConfig.epochs)
    p.add_argument("--seed", type=int, default=BcTrainConfig.seed)
    args = p.parse_args(argv)

    def body() -> int:
        config = BcTrainConfig(epochs=args.epochs, seed=args.seed)
        check_output_file(args.out, "--out")  # before minutes of features and fitting
        torch.set_num_threads(1)
        net, record = train_policy(load(args.data, "train"), load(args.data, "test"), config)
        record["config"] = asdict(config)
        save_policy(net, args.out, record)
        print(
            f"bc: {record['train_samples']} samples, {config.epochs} epochs in "
            f"{record['seconds']} s (features {record['features_s']} s): validation MSE "
            f"{record['val_mse']:.4f} (mean action {record['val_mse_mean_action']:.4f}) "
            f"-> {args.out}"
        )
        return 0

    return run_command(p.prog, body)


if __name__ == "__main__":
    raise SystemExit(main())
