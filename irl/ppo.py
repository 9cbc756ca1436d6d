"""Reinforcement-learning baselines: PPO (stable-baselines3) on ``asv-docking/Dock-v0``.

Two registered controllers, one per reward of the env (:class:`asv.envs.DockingEnv`):
``ppo-shaped`` (the documented shaped reward: progress to the target pose, docking bonus,
collision penalty, effort and time) and ``ppo-learned`` (the shipped reward model's reward at
the vessel's cell in place of the progress terms). stable-baselines3 is the optional extra
``[rl]``; the controllers and :func:`train_ppo` import it only when used.

The policy sees the env's observation through :func:`egocentric` (a gymnasium
``TransformObservation`` during training, the same function at run time): the target offset in
the body frame (per 5 m), sine and cosine of the heading error, and the body velocities. It
sees no obstacle: the smallest input that can dock in an open basin, chosen to fit the
issue's training budget (30 min a policy on this machine); a policy that reads the feature
maps, as ``bc`` does, is not tried yet. PPO's own defaults otherwise, with ``n_envs``
environments in one process (``DummyVecEnv``).

A checkpoint holds the policy network's weights and its settings only (``torch.save``, read back
with ``weights_only`` and checked against the network's own shapes): never SB3's zip, whose
``data`` part is unpickled with cloudpickle and can run code.

Train (``python -m irl.ppo --reward shaped --out irl/models/ppo-shaped.pt``); the shipped
checkpoints and their commands are in irl/models/README.md.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asv.atomic import atomic_write, check_output_file
from asv.controllers import register
from asv.envs.docking import flat_observation
from asv.errors import ConfigurationError
from asv.harbour import Scenario
from asv.vessel import CYBERSHIP_II
from irl.checkpoints import checkpoint_option, load_checked_state, read_checkpoint, run_command

__all__ = [
    "PPO_VERSION",
    "PpoConfig",
    "PpoController",
    "egocentric",
    "load_ppo",
    "save_ppo",
    "train_ppo",
]

PPO_VERSION = 1
MODELS = Path(__file__).resolve().parent / "models"
N_OBS = 7
MAX_PPO_BYTES = 16 * 1024**2
REWARDS = ("shaped", "learned")


def egocentric(obs: np.ndarray) -> np.ndarray:
    """Policy input (7,) float32 from the env's flat observation (9,): the target offset in
    the body frame (per 5 m), sin and cos of the heading error, u, v (m/s), r (rad/s)."""
    x, y, psi, u, v, r, xt, yt, psit = np.asarray(obs, dtype=np.float64).reshape(9)
    with np.errstate(invalid="ignore", over="ignore"):  # an infinite heading has no sine
        c, s = np.cos(psi), np.sin(psi)
        dx, dy = xt - x, yt - y
        err = psit - psi
        out = [(c * dx + s * dy) / 5, (-s * dx + c * dy) / 5, np.sin(err), np.cos(err), u, v, r]
        out = np.array(out, dtype=np.float64)
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)


@dataclass(frozen=True)
class PpoConfig:
    """Settings of :func:`train_ppo` (PPO's own defaults where not named)."""

    reward: str = "shaped"
    timesteps: int = 200_000
    n_envs: int = 4
    hidden: tuple[int, int] = (64, 64)
    seed: int = 0
    max_time: float = 60.0  # s, an episode's limit in training (the benchmark keeps its own)
    n_steps: int = 2048  # steps per env between updates (PPO's default)

    def __post_init__(self) -> None:
        if self.reward not in REWARDS:
            raise ConfigurationError(f"ppo reward must be one of {REWARDS}, got {self.reward!r}")
        for key, low, high in (
            ("timesteps", 1, 10**8),
            ("n_envs", 1, 64),
            ("seed", 0, 2**31),
            ("n_steps", 2, 1 << 16),
        ):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ConfigurationError(f"ppo {key} must be an integer {low}..{high}")
        hidden = tuple(self.hidden)
        if len(hidden) != 2 or not all(isinstance(h, int) and 8 <= h <= 1024 for h in hidden):
            raise ConfigurationError(f"ppo hidden must be two integers 8..1024, got {hidden!r}")
        object.__setattr__(self, "hidden", hidden)
        if not (isinstance(self.max_time, int | float) and 1.0 <= self.max_time <= 3600.0):
            raise ConfigurationError(f"ppo max_time must be 1..3600 s, got {self.max_time!r}")


def _policy(hidden: tuple[int, int]):
    """A bare SB3 actor-critic policy for the 7-feature input and the env's action box."""
    from gymnasium import spaces  # noqa: PLC0415
    from stable_baselines3.common.policies import ActorCriticPolicy  # noqa: PLC0415

    obs = spaces.Box(-np.inf, np.inf, (N_OBS,), np.float32)
    act = spaces.Box(-1.0, 1.0, (3,), np.float32)
    return ActorCriticPolicy(obs, act, lambda _: 0.0, net_arch=list(hidden))


def _make_env(config: PpoConfig, rank: int):
    import gymnasium as gym  # noqa: PLC0415

    from asv.envs import DockingEnv, EnvConfig  # noqa: PLC0415

    def build():
        env = DockingEnv(EnvConfig(reward=config.reward, max_time=config.max_time))
        space = gym.spaces.Box(-np.inf, np.inf, (N_OBS,), np.float32)
        env = gym.wrappers.TransformObservation(env, egocentric, space)
        env = gym.wrappers.RecordEpisodeStatistics(env)
        env.reset(seed=config.seed * 1000 + rank)
        return env

    return build


def train_ppo(config: PpoConfig = PpoConfig(), progress: bool = False) -> tuple[Any, dict]:
    """Train PPO on the env with ``config.reward``; returns the SB3 model and a record
    (timesteps, seconds, episodes and their outcomes in the last 100)."""
    from stable_baselines3 import PPO  # noqa: PLC0415
    from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: PLC0415

    start = time.perf_counter()
    venv = DummyVecEnv([_make_env(config, k) for k in range(config.n_envs)])
    model = PPO(
        "MlpPolicy",
        venv,
        seed=config.seed,
        n_steps=config.n_steps,
        batch_size=min(64, config.n_steps * config.n_envs),
        policy_kwargs={"net_arch": list(config.hidden)},
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=config.timesteps, progress_bar=progress)
    episodes = list(model.ep_info_buffer)
    return model, {
        "timesteps": int(model.num_timesteps),
        "seconds": round(time.perf_counter() - start, 1),
        "last_episodes": len(episodes),
        "last_mean_return": float(np.mean([e["r"] for e in episodes])) if episodes else None,
        "last_mean_length": float(np.mean([e["l"] for e in episodes])) if episodes else None,
    }


def save_ppo(policy: torch.nn.Module, path: str | Path, config: PpoConfig, record: dict) -> Path:
    """Write the policy's weights and settings atomically (plain types and tensors)."""
    payload = {
        "version": PPO_VERSION,
        "reward": config.reward,
        "hidden": list(config.hidden),
        "state": policy.state_dict(),
        "record": {**record, "config": {**asdict(config), "hidden": list(config.hidden)}},
    }
    path = Path(path)
    atomic_write(path, lambda f: torch.save(payload, f))
    return path


def load_ppo(path: str | Path) -> tuple[Any, str]:
    """The policy saved at ``path`` and the reward it was trained with.

    Raises
    ------
    ConfigurationError
        One line (see :func:`irl.checkpoints.read_checkpoint`); also without the ``[rl]``
        extra.
    """
    try:
        import stable_baselines3  # noqa: F401, PLC0415
    except ImportError:
        raise ConfigurationError(
            "the PPO baselines need stable-baselines3: pip install -e '.[rl]'"
        ) from None
    payload = read_checkpoint(path, "ppo", PPO_VERSION, MAX_PPO_BYTES)
    hidden = payload.get("hidden")
    if not (
        isinstance(hidden, list | tuple)
        and len(hidden) == 2
        and all(isinstance(h, int) and 8 <= h <= 1024 for h in hidden)
    ):
        raise ConfigurationError(f"{path}: hidden must be two integers 8..1024")
    policy = _policy(tuple(hidden))
    load_checked_state(policy, payload.get("state"), path, "ppo")
    return policy.eval(), str(payload.get("reward"))


class PpoController:
    """The simulator's controller protocol around a trained PPO policy (deterministic)."""

    planned_path = None

    def __init__(self, policy: Any, name: str) -> None:
        self.policy = policy
        self.name = name
        self.tau_max = np.asarray(CYBERSHIP_II.tau_max, dtype=float)
        self._scenario: Scenario | None = None
        self._diag: dict[str, float] = {}

    def reset(self, scenario: Scenario) -> None:
        self._scenario = scenario
        self._diag = {}

    def act(self, t: float, state: np.ndarray) -> np.ndarray:
        """Force (3,) N, N, N m within the thrust limits (NaN inputs read as 0)."""
        if self._scenario is None:
            raise RuntimeError("act() before reset()")
        start = time.perf_counter()
        obs = egocentric(flat_observation(np.asarray(state, float), self._scenario.target))
        action, _ = self.policy.predict(obs, deterministic=True)
        self._diag = {"step_ms": 1e3 * (time.perf_counter() - start)}
        return np.clip(np.asarray(action, dtype=float), -1.0, 1.0) * self.tau_max

    def step_diagnostics(self) -> dict[str, float]:
        return dict(self._diag)


def _builder(name: str):
    def build(**options: Any) -> PpoController:
        policy, _ = load_ppo(checkpoint_option(name, options, MODELS / f"{name}.pt"))
        return PpoController(policy, name)

    build.__doc__ = f"The registry's ``{name}``: irl/models/{name}.pt (``path=`` another)."
    return build


for _reward in REWARDS:
    register(f"ppo-{_reward}")(_builder(f"ppo-{_reward}"))


def main(argv: list[str] | None = None) -> int:
    """``python -m irl.ppo --reward shaped|learned --out PATH [--timesteps N]``."""
    p = argparse.ArgumentParser(prog="python -m irl.ppo", description=__doc__.splitlines()[0])
    p.add_argument("--reward", choices=REWARDS, default="shaped")
    p.add_argument("--out", required=True, help="checkpoint to write")
    p.add_argument("--timesteps", type=int, default=PpoConfig.timesteps)
    p.add_argument("--n-envs", type=int, default=PpoConfig.n_envs)
    p.add_argument("--seed", type=int, default=PpoConfig.seed)
    args = p.parse_args(argv)

    def body() -> int:
        config = PpoConfig(args.reward, args.timesteps, args.n_envs, seed=args.seed)
        check_output_file(args.out, "--out")  # before minutes of training
        torch.set_num_threads(1)
        model, record = train_ppo(config)
        save_ppo(model.policy, args.out, config, record)
        print(
            f"ppo-{config.reward}: {record['timesteps']} steps in {record['seconds']} s, last "
            f"{record['last_episodes']} episodes: mean return {record['last_mean_return']}, "
            f"mean length {record['last_mean_length']} -> {args.out}"
        )
        return 0

    return run_command(p.prog, body)


if __name__ == "__main__":
    raise SystemExit(main())
