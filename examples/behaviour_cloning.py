"""Behaviour cloning on expert demonstrations, evaluated in ``asv-docking/Dock-v0`` and in
``asvdock bench`` beside the NMPC. Plain torch, no extra dependency.

One command from a fresh clone (``make example`` does the same)::

    .venv/bin/python -m examples.behaviour_cloning

Steps, each printed with its numbers (and all written to ``OUT/summary.json``):

1. generate a small expert dataset (:func:`asv.dataset.generate`, RRT* + PD);
2. turn it into transitions in the env's layout (:func:`asv.dataset.to_transitions`) and fit
   the MLP of :mod:`examples.bc_policy` to the expert's normalised force (mean squared error);
3. roll the policy out in :class:`asv.envs.DockingEnv` on a few seeds, next to the expert
   (the same registry controller, as a policy through :class:`asv.envs.ControllerPolicy`);
4. run the closed-loop benchmark with ``bc-policy`` registered by the provider module
   :mod:`examples.bc_policy` beside ``mpc-learned``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from asv.dataset import GenerationConfig, generate, load, to_transitions
from asv.envs import ControllerPolicy, DockingEnv, rollout
from examples.bc_policy import BcPolicy, MlpPolicy, policy_features, save_policy


@dataclass(frozen=True)
class Settings:
    n_train: int = 20  # expert demonstrations to learn from
    n_test: int = 5  # held-out demonstrations for the validation loss
    seed: int = 0
    epochs: int = 40
    batch: int = 256
    lr: float = 2e-3
    hidden: int = 64
    eval_seeds: tuple[int, ...] = (0, 1, 2, 3, 4)  # env reset seeds
    bench_scenarios: int = 3  # 0: no benchmark
    bench_controllers: tuple[str, ...] = ("bc-policy", "mpc-learned")
    workers: int = 2
    out: str = "out/examples/bc"


QUICK = Settings(
    n_train=2, n_test=1, epochs=2, eval_seeds=(0,), bench_scenarios=1,
    bench_controllers=("bc-policy",), workers=1,
)  # fmt: skip


def make_dataset(s: Settings) -> Path:
    data = Path(s.out) / "data"
    config = GenerationConfig(n_train=s.n_train, n_test=s.n_test, seed=s.seed)
    generate(data, config, workers=s.workers, progress=False)
    return data


def arrays(demos) -> tuple[torch.Tensor, torch.Tensor]:
    tr = to_transitions(demos)
    x = torch.as_tensor(policy_features(tr.obs), dtype=torch.float32)
    y = torch.as_tensor(tr.acts, dtype=torch.float32)
    return x, y


def train(s: Settings, data: Path) -> tuple[MlpPolicy, dict]:
    torch.manual_seed(s.seed)
    x, y = arrays(load(data, "train"))
    xv, yv = arrays(load(data, "test"))
    net = MlpPolicy(hidden=s.hidden)
    opt = torch.optim.Adam(net.parameters(), lr=s.lr)
    gen = torch.Generator().manual_seed(s.seed)
    t0 = time.perf_counter()
    for _ in range(s.epochs):
        order = torch.randperm(len(x), generator=gen)
        for k in range(0, len(x), s.batch):
            idx = order[k : k + s.batch]
            loss = torch.mean((net(x[idx]) - y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    with torch.no_grad():
        train_mse = float(torch.mean((net(x) - y) ** 2))
        val_mse = float(torch.mean((net(xv) - yv) ** 2))
        # The floor to beat: predicting the mean action.
        baseline = float(torch.mean((yv - y.mean(0)) ** 2))
    return net, {
        "train_transitions": len(x),
        "val_transitions": len(xv),
        "train_mse": train_mse,
        "val_mse": val_mse,
        "val_mse_mean_action": baseline,
        "train_seconds": time.perf_counter() - t0,
    }


def evaluate(policy, seeds, expert: bool = False) -> list[dict]:
    env = DockingEnv()
    rows = []
    for seed in seeds:
        t0 = time.perf_counter()
        agent = ControllerPolicy("expert") if expert else policy
        out = rollout(env, agent, seed=seed)
        last = out["infos"][-1]
        rows.append(
            {
                "seed": seed,
                "scenario_seed": last["scenario_seed"],
                "outcome": out["outcome"],
                "return": round(out["return"], 2),
                "steps": len(out["actions"]),
                "final_distance_m": round(last["distance_m"], 3),
                "wall_s": round(time.perf_counter() - t0, 2),
            }
        )
    return rows


def bench(s: Settings, policy_path: Path) -> dict:
    from benchmarks.docking import BenchConfig, run_benchmark
    from benchmarks.report import markdown_table

    os.environ["ASV_BC_POLICY"] = str(policy_path.resolve())  # read by every worker
    config = BenchConfig(
        scenarios=s.bench_scenarios,
        controllers=s.bench_controllers,
        oracle=False,
        providers=("examples.bc_policy",),
    )
    summary = run_benchmark(
        config,
        Path(s.out) / "bench",
        workers=s.workers,
        progress=False,
        fresh=True,
        figures=False,
        gif=False,
    )
    print(markdown_table(summary))
    return summary


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="tiny settings (a smoke test)")
    p.add_argument("--out", help="output directory (default: out/examples/bc)")
    p.add_argument("--no-bench", action="store_true", help="skip the benchmark step")
    args = p.parse_args(argv)
    s = QUICK if args.quick else Settings()
    if args.out:
        s = Settings(**{**s.__dict__, "out": args.out})
    if args.no_bench:
        s = Settings(**{**s.__dict__, "bench_scenarios": 0})
    torch.set_num_threads(1)
    start = time.perf_counter()
    t0 = time.perf_counter()
    data = make_dataset(s)
    print(f"1. {s.n_train} + {s.n_test} expert demonstrations in {time.perf_counter() - t0:.0f} s")
    net, fit = train(s, data)
    path = save_policy(net, Path(s.out) / "policy.pt")
    print(
        f"2. behaviour cloning on {fit['train_transitions']} transitions, {s.epochs} epochs, "
        f"{fit['train_seconds']:.0f} s: train MSE {fit['train_mse']:.4f}, held-out MSE "
        f"{fit['val_mse']:.4f} (mean action: {fit['val_mse_mean_action']:.4f}); saved {path}"
    )
    policy = BcPolicy(net)
    rows = evaluate(policy, s.eval_seeds)
    expert_rows = evaluate(None, s.eval_seeds, expert=True)
    print("3. in the env (seed: bc-policy | expert)")
    for a, b in zip(rows, expert_rows, strict=True):
        print(
            f"   seed {a['seed']}: {a['outcome']} at {a['final_distance_m']} m, return "
            f"{a['return']} | {b['outcome']} at {b['final_distance_m']} m, return {b['return']}"
        )
    summary = {"settings": s.__dict__, "fit": fit, "env": rows, "env_expert": expert_rows}
    if s.bench_scenarios:
        print("4. asvdock bench, provider examples.bc_policy:")
        result = bench(s, path)
        summary["bench"] = result["controllers"] if "controllers" in result else result
    summary["wall_s"] = round(time.perf_counter() - start, 1)
    out = Path(s.out) / "summary.json"
    out.write_text(json.dumps(summary, indent=2, default=str))
    print(f"done in {summary['wall_s']:.0f} s; {out}")
    return summary


if __name__ == "__main__":
    main()
