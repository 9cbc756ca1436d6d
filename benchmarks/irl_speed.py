"""Speed of the MEDIRL inner loop: soft value iteration plus expected SVF, batched vs per sample.

Run ``python -m benchmarks.irl_speed [--batch 16 --grid 40 --horizon 60 --repeats 7]``.

Three implementations of the same computation (a batch of reward maps, one start cell and one
horizon per sample, as in a MEDIRL training step) are timed in the same process, with one
torch thread and with torch's default number of threads:

* ``batched``: ``irl.mdp.soft_value_iteration`` over the whole batch (to the largest horizon),
  then ``irl.mdp.expected_svf`` with per-sample horizons;
* ``torch_loop``: a Python loop over the samples calling the same functions with B = 1 (each
  to its own horizon), the straightforward baseline;
* ``numpy_loop``: a pure-numpy per-sample implementation (next-state index gathers and
  ``np.bincount``; a dense (S, A, S) matrix would be 184 MB for 40 x 40);
* ``exp``: the training path, ``irl.mdp.soft_values_exp`` then ``irl.mdp.expected_svf_exp``
  (exp space, two small matrix products a step, float64 with a per-step rescale).

All three are checked to agree before timing. The figure is the median wall time over the
repeats, after one warm-up call; the implementations are interleaved round-robin so that
background load on a shared machine affects them alike.

JSON (``--json PATH``), stable keys::

    {"benchmark": "irl_speed", "schema_version": 1,
     "config": {"batch", "grid", "horizon", "horizons", "discount", "dtype", "repeats", "seed"},
     "machine": {"cpu_count", "torch_default_threads", "loadavg_1min_start",
                 "loadavg_1min_end"},
     "runs": [{"threads", "batched_s", "batched_vi_s", "batched_svf_s", "torch_loop_s",
               "numpy_loop_s", "speedup_vs_torch_loop", "speedup_vs_numpy_loop",
               "batched_per_sample_ms", "exp_s", "exp_vi_s", "exp_svf_s",
               "exp_speedup_vs_batched"}, ...],
     "max_abs_diff": {"torch_loop", "numpy_loop", "exp"}}

On a shared machine under load, torch's default OpenMP busy-waiting can make the
multi-thread figures collapse (seen here: 5 s instead of 0.15 s per batch at load 4 on 2
cores); ``OMP_WAIT_POLICY=PASSIVE`` in the environment, or one thread, avoids it.

With ``--train-data DIR`` it also times a full training run (``asvdock train`` with its
defaults on that dataset) and adds ``"training": {"total_s", "feature_s", "train_s",
"n_fit_samples", "epochs", "threads"}``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable

import numpy as np
import torch

from irl import mdp

SCHEMA_VERSION = 1


def _median_times(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median wall time of each function, the functions interleaved round-robin.

    Interleaving makes background load (a shared machine) hit every implementation alike, so
    the ratios stay fair even when the absolute times are noisy.
    """
    for fn in fns.values():
        fn()  # warm-up: allocator, thread pool
    times: dict[str, list[float]] = {name: [] for name in fns}
    names = list(fns)
    for rep in range(repeats):
        for name in names[rep % len(names) :] + names[: rep % len(names)]:
            t0 = time.perf_counter()
            fns[name]()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def batched(
    reward: torch.Tensor, starts: torch.Tensor, horizons: torch.Tensor, discount: float
) -> torch.Tensor:
    """One batched value iteration to max(horizons), then one batched expected SVF."""
    with torch.no_grad():
        _, log_pi = mdp.soft_value_iteration(reward, int(horizons.max()), discount)
        return mdp.expected_svf(log_pi, starts, horizons, discount)


def torch_loop(
    reward: torch.Tensor, starts: torch.Tensor, horizons: torch.Tensor, discount: float
) -> torch.Tensor:
    """The same functions, called once per sample with B = 1 (each to its own horizon)."""
    out = []
    with torch.no_grad():
        for b in range(reward.shape[0]):
            _, log_pi = mdp.soft_value_iteration(reward[b : b + 1], int(horizons[b]), discount)
            out.append(mdp.expected_svf(log_pi, starts[b : b + 1], horizons[b : b + 1], discount))
    return torch.cat(out)


def exp_space(
    reward: torch.Tensor, starts: torch.Tensor, horizons: torch.Tensor, discount: float
) -> torch.Tensor:
    """The training path: exp-space values to max(horizons), then the exp-space SVF."""
    values = mdp.soft_values_exp(reward, int(horizons.max()), discount)
    return mdp.expected_svf_exp(values, starts, horizons)


def _no_grad(fn: Callable[..., object], *args: object) -> object:
    with torch.no_grad():
        return fn(*args)


def _next_state_index(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(S, A) next state (the state itself where invalid) and the (S, A) validity mask."""
    mask = mdp.valid_action_mask((h, w))
    ii, jj = np.divmod(np.arange(h * w), w)
    nxt = np.empty((h * w, mdp.N_ACTIONS), dtype=np.int64)
    for a, (di, dj) in enumerate(mdp.ACTIONS):
        nxt[:, a] = (ii + di) * w + (jj + dj)
    return np.where(mask, nxt, np.arange(h * w)[:, None]), mask


def numpy_loop(
    reward: np.ndarray, starts: np.ndarray, horizons: np.ndarray, discount: float
) -> np.ndarray:
    """Pure numpy, one sample at a time, same conventions as irl.mdp."""
    batch, h, w = reward.shape
    nxt, mask = _next_state_index(h, w)
    neg = np.where(mask, 0.0, -np.inf).astype(reward.dtype)
    out = np.zeros_like(reward)
    for b in range(batch):
        r = reward[b].reshape(-1)
        n_moves = int(horizons[b])
        values = [r]
        log_pis = []
        for _ in range(n_moves):
            q = r[:, None] + discount * values[-1][nxt] + neg
            qmax = q.max(1)
            v = qmax + np.log(np.exp(q - qmax[:, None]).sum(1))
            values.append(v)
            log_pis.append(q - v[:, None])
        d = np.zeros(h * w, dtype=reward.dtype)
        d[starts[b, 0] * w + starts[b, 1]] = 1.0
        mu = d.copy()
        for t in range(n_moves):
            pi = np.exp(log_pis[n_moves - t - 1])  # pi_{L-t} is log_pis[L-t-1]
            d = np.bincount(nxt.ravel(), weights=(d[:, None] * pi).ravel(), minlength=h * w)
            mu += discount ** (t + 1) * d
        out[b] = mu.reshape(h, w)
    return out


def _check_agreement(reward, starts, horizons, discount, torch_dtype, np_args) -> dict:
    """Max abs differences of the loops and the exp-space form from the batched reference;
    raises when they disagree (a benchmark of wrong code would time nothing useful)."""
    ref = batched(reward, starts, horizons, discount)
    diff = {
        "torch_loop": float((torch_loop(reward, starts, horizons, discount) - ref).abs().max()),
        "numpy_loop": float(np.abs(numpy_loop(*np_args) - ref.numpy()).max()),
    }
    tol = 1e-3 if torch_dtype == torch.float32 else 1e-9
    # The exp-space path computes in float64 from the same rewards: its reference is the
    # float64 logsumexp path (float32 rounding of the reference alone reaches 1e-3).
    ref64 = batched(reward.to(torch.float64), starts, horizons, discount)
    diff["exp"] = float((exp_space(reward, starts, horizons, discount) - ref64).abs().max())
    if max(diff["torch_loop"], diff["numpy_loop"]) > tol or diff["exp"] > 1e-9:
        raise RuntimeError(f"implementations disagree: max abs differences {diff}")
    return diff


def _run_record(threads: int, t: dict[str, float], batch: int) -> dict:
    """One thread count's median times (s) and the speed-ups they give."""
    t_batched, t_loop, t_np = t["batched"], t["torch_loop"], t["numpy_loop"]
    return {
        "threads": threads,
        "batched_s": t_batched,
        "batched_vi_s": t["vi"],
        "batched_svf_s": t["svf"],
        "torch_loop_s": t_loop,
        "numpy_loop_s": t_np,
        "speedup_vs_torch_loop": t_loop / t_batched,
        "speedup_vs_numpy_loop": t_np / t_batched,
        "batched_per_sample_ms": 1e3 * t_batched / batch,
        "exp_s": t["exp"],
        "exp_vi_s": t["exp_vi"],
        "exp_svf_s": t["exp_svf"],
        "exp_speedup_vs_batched": t_batched / t["exp"],
    }


def run(
    batch: int, grid: int, horizon: int, repeats: int, discount: float, dtype: str, seed: int
) -> dict:
    """Time the three implementations; returns the JSON-ready summary."""
    torch_dtype = {"float32": torch.float32, "float64": torch.float64}[dtype]
    gen = torch.Generator().manual_seed(seed)
    reward = torch.randn(batch, grid, grid, generator=gen, dtype=torch_dtype)
    starts = torch.randint(0, grid, (batch, 2), generator=gen)
    # Demonstration-like spread of lengths: between half and all of the horizon.
    horizons = torch.randint(max(horizon // 2, 0), horizon + 1, (batch,), generator=gen)
    horizons[-1] = horizon
    np_args = (reward.numpy(), starts.numpy(), horizons.numpy(), discount)

    diff = _check_agreement(reward, starts, horizons, discount, torch_dtype, np_args)
    k_max = int(horizons.max())
    default_threads = torch.get_num_threads()
    load_start = os.getloadavg()[0]
    runs = []
    try:
        for threads in sorted({1, default_threads}):
            torch.set_num_threads(threads)
            with torch.no_grad():
                _, log_pi = mdp.soft_value_iteration(reward, k_max, discount)
            values = mdp.soft_values_exp(reward, k_max, discount)
            t = _median_times(
                {
                    "batched": lambda: batched(reward, starts, horizons, discount),
                    "vi": lambda: _no_grad(mdp.soft_value_iteration, reward, k_max, discount),
                    "svf": lambda lp=log_pi: _no_grad(
                        mdp.expected_svf, lp, starts, horizons, discount
                    ),
                    "torch_loop": lambda: torch_loop(reward, starts, horizons, discount),
                    "numpy_loop": lambda: numpy_loop(*np_args),
                    "exp": lambda: exp_space(reward, starts, horizons, discount),
                    "exp_vi": lambda: mdp.soft_values_exp(reward, k_max, discount),
                    "exp_svf": lambda ev=values: mdp.expected_svf_exp(ev, starts, horizons),
                },
                repeats,
            )
            del log_pi, values
            runs.append(_run_record(threads, t, batch))
    finally:
        torch.set_num_threads(default_threads)
    return {
        "benchmark": "irl_speed",
        "schema_version": SCHEMA_VERSION,
        "config": {
            "batch": batch,
            "grid": grid,
            "horizon": horizon,
            "horizons": horizons.tolist(),
            "discount": discount,
            "dtype": dtype,
            "repeats": repeats,
            "seed": seed,
        },
        "machine": {
            "cpu_count": os.cpu_count(),
            "torch_default_threads": default_threads,
            "loadavg_1min_start": load_start,
            "loadavg_1min_end": os.getloadavg()[0],
        },
        "runs": runs,
        "max_abs_diff": diff,
    }


def _write_json_atomic(path: str, payload: dict) -> None:
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=directory, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(payload, f, indent=2)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.irl_speed",
        description="Batched vs per-sample soft value iteration + expected SVF.",
    )
    parser.add_argument("--batch", type=int, default=16, help="samples per batch (16)")
    parser.add_argument("--grid", type=int, default=40, help="grid side in cells (40)")
    parser.add_argument("--horizon", type=int, default=60, help="largest horizon in moves (60)")
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats; median (7)")
    parser.add_argument("--discount", type=float, default=1.0, help="gamma in (0, 1] (1.0)")
    parser.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", metavar="PATH", help="write the figures as JSON here")
    parser.add_argument(
        "--train-data",
        metavar="DIR",
        help="also time a full training run (asvdock train) on this dataset (about 15 min)",
    )
    args = parser.parse_args(argv)
    for name in ("batch", "grid", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    if args.horizon < 0:
        parser.error(f"--horizon must be >= 0, got {args.horizon}")
    if not 0.0 < args.discount <= 1.0:
        parser.error(f"--discount must be in (0, 1], got {args.discount}")

    result = run(
        args.batch, args.grid, args.horizon, args.repeats, args.discount, args.dtype, args.seed
    )
    cfg = result["config"]
    print(
        f"irl_speed: batch {cfg['batch']}, {cfg['grid']}x{cfg['grid']} grid, horizons "
        f"{min(cfg['horizons'])}..{cfg['horizon']}, gamma {cfg['discount']}, {cfg['dtype']}, "
        f"median of {cfg['repeats']}"
    )
    print(
        f"{'threads':>7} {'batched':>9} {'(VI':>8} {'+ SVF)':>8} {'torch loop':>11} "
        f"{'numpy loop':>11} {'x torch':>8} {'x numpy':>8} {'exp':>9} {'(VI':>8} {'+ SVF)':>8} "
        f"{'x batched':>9}"
    )
    for r in result["runs"]:
        print(
            f"{r['threads']:>7} {r['batched_s'] * 1e3:>7.1f}ms {r['batched_vi_s'] * 1e3:>6.1f}ms "
            f"{r['batched_svf_s'] * 1e3:>6.1f}ms {r['torch_loop_s'] * 1e3:>9.1f}ms "
            f"{r['numpy_loop_s'] * 1e3:>9.1f}ms {r['speedup_vs_torch_loop']:>7.2f}x "
            f"{r['speedup_vs_numpy_loop']:>7.2f}x {r['exp_s'] * 1e3:>7.1f}ms "
            f"{r['exp_vi_s'] * 1e3:>6.1f}ms {r['exp_svf_s'] * 1e3:>6.1f}ms "
            f"{r['exp_speedup_vs_batched']:>8.2f}x"
        )
    mach = result["machine"]
    print(
        f"{mach['cpu_count']} CPUs, 1-min load average {mach['loadavg_1min_start']:.2f} at start,"
        f" {mach['loadavg_1min_end']:.2f} at end (a loaded machine makes multi-thread times noisy)"
    )
    print(
        f"max |difference| vs batched: torch loop {result['max_abs_diff']['torch_loop']:.2e}, "
        f"numpy loop {result['max_abs_diff']['numpy_loop']:.2e}, "
        f"exp (against float64 batched) {result['max_abs_diff']['exp']:.2e}"
    )
    if args.train_data:
        result["training"] = _time_training(args.train_data)
        tr = result["training"]
        print(
            f"full training run: {tr['total_s']:.0f} s ({tr['feature_s']:.0f} s features, "
            f"{tr['train_s']:.0f} s MEDIRL, {tr['n_fit_samples']} samples x {tr['epochs']} epochs)"
        )
    if args.json:
        _write_json_atomic(args.json, result)
    return 0


def _time_training(data_dir: str) -> dict:
    """Run ``asvdock train`` with its defaults on ``data_dir`` and report its wall time."""
    from asv.cli import main as cli_main

    with tempfile.TemporaryDirectory() as tmp:
        summary = os.path.join(tmp, "train.json")
        t0 = time.perf_counter()
        cli_main(
            [
                "train",
                "--data",
                data_dir,
                "--out",
                os.path.join(tmp, "m.pt"),
                "--json",
                summary,
                "--no-progress",
            ]
        )
        total = time.perf_counter() - t0
        with open(summary) as f:
            info = json.load(f)
    return {
        "total_s": total,
        "feature_s": info["feature_seconds"],
        "train_s": info["train_seconds"],
        "n_fit_samples": info["n_fit_samples"],
        "epochs": info["train_config"]["epochs"],
        "threads": torch.get_num_threads(),
    }


if __name__ == "__main__":
    sys.exit(main())
