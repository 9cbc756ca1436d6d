"""Speed of the reward-map cost field: the per-step fit and an indicative IPOPT solve.

Run as ``python -m benchmarks.field_speed [--json PATH]``.

Two figures, each for 20 x 20 and 40 x 40 coefficients fitted to the 40 x 40 map of 0.1 m cells:

* ``fit``: median wall time of :func:`mpc.field.fit_coefficients` (cached operators, as at every
  control step).
* ``solve``: a small receding-horizon problem with the field as its only task cost, solved
  warm-started by a plain ``nlpsol`` (IPOPT, SX, coefficients and map centre as parameters):
  a 2-D double integrator (states x, y, vx, vy; inputs ax, ay), N steps of dt, multiple shooting,
  cost ``sum_k -R(p_k) + outside penalty + r |u_k|^2``. A closed loop moves the vessel-centred
  map with the vessel towards a reward peak, so every solve sees new coefficients. Indicative
  only; the real NMPC (vessel model, constraints) comes later.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
from pathlib import Path

import casadi as ca
import numpy as np

from mpc.field import (
    FieldGrid,
    coeffs_symbol,
    coeffs_to_vector,
    field_expr,
    fit_coefficients,
    grid_centre,
    outside_penalty_expr,
)

CELLS = 40
RESOLUTION = 0.1  # m
GOAL = (3.0, 1.5)  # world position of the reward peak, m


def reward_map(centre: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth docking-like reward on the vessel-centred grid.

    Returns ``(values (H, W), x_centres (W,), y_centres (H,))``: a broad pull towards
    :data:`GOAL` plus a sharp peak on it.
    """
    offsets = (np.arange(CELLS) - (CELLS - 1) / 2) * RESOLUTION
    xc, yc = centre[0] + offsets, centre[1] + offsets
    xw, yw = np.meshgrid(xc, yc)
    d2 = (xw - GOAL[0]) ** 2 + (yw - GOAL[1]) ** 2
    values = -0.25 * np.sqrt(d2 + 0.25) + np.exp(-d2 / 0.5)
    return values, xc, yc


def time_fit(grid: FieldGrid, repeats: int) -> dict[str, float]:
    """Median and p90 of one fit, microseconds."""
    values, xc, yc = reward_map((0.0, 0.0))
    fit_coefficients(values, xc, yc, grid)  # fill the operator cache
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fit_coefficients(values, xc, yc, grid)
        samples.append(time.perf_counter() - t0)
    return {
        "median_us": 1e6 * statistics.median(samples),
        "p90_us": 1e6 * float(np.percentile(samples, 90)),
    }


def build_solver(grid: FieldGrid, horizon: int, dt: float) -> tuple[ca.Function, dict]:
    """The receding-horizon NLP; parameters ``[x_init (4), centre (2), coeffs (n_y n_x)]``."""
    c_mat, c_vec = coeffs_symbol(grid)
    x_init = ca.SX.sym("x_init", 4)
    centre = ca.SX.sym("centre", 2)
    xs = ca.SX.sym("X", 4, horizon + 1)
    us = ca.SX.sym("U", 2, horizon)
    a = ca.DM([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]])
    b = ca.DM([[0.5 * dt**2, 0], [0, 0.5 * dt**2], [dt, 0], [0, dt]])
    cost = 0
    cons = [xs[:, 0] - x_init]
    for k in range(horizon):
        cons.append(xs[:, k + 1] - (ca.mtimes(a, xs[:, k]) + ca.mtimes(b, us[:, k])))
        px = xs[0, k + 1] - centre[0]
        py = xs[1, k + 1] - centre[1]
        cost += -field_expr(px, py, c_mat, grid) + outside_penalty_expr(px, py, grid, 10.0)
        cost += 0.05 * ca.sumsqr(us[:, k])
    w = ca.vertcat(ca.vec(xs), ca.vec(us))
    nlp = {"x": w, "p": ca.vertcat(x_init, centre, c_vec), "f": cost, "g": ca.vertcat(*cons)}
    opts = {
        "expand": True,
        "print_time": False,
        "ipopt": {"print_level": 0, "sb": "yes", "max_iter": 200},
    }
    solver = ca.nlpsol("field_bench", "ipopt", nlp, opts)
    n_x = 4 * (horizon + 1)
    big = 1e20
    lbw = np.concatenate([np.tile([-big, -big, -0.5, -0.5], horizon + 1), -np.ones(2 * horizon)])
    bounds = {
        "lbx": lbw,
        "ubx": -lbw,
        "lbg": np.zeros(n_x),
        "ubg": np.zeros(n_x),
    }
    return solver, bounds


def time_solve(grid: FieldGrid, horizon: int, dt: float, steps: int) -> dict[str, float]:
    """Closed loop of ``steps`` warm-started solves; wall times in ms."""
    t0 = time.perf_counter()
    solver, bounds = build_solver(grid, horizon, dt)
    build_s = time.perf_counter() - t0
    state = np.zeros(4)
    n_states = 4 * (horizon + 1)
    w0 = np.zeros(n_states + 2 * horizon)
    times, eval_times, iters, failures = [], [], [], 0
    for _ in range(steps):
        values, xc, yc = reward_map((state[0], state[1]))
        centre = grid_centre(xc, yc)
        coeffs = fit_coefficients(values, xc, yc, grid)
        p = np.concatenate([state, centre, coeffs_to_vector(coeffs)])
        t1 = time.perf_counter()
        sol = solver(x0=w0, p=p, **bounds)
        times.append(time.perf_counter() - t1)
        stats = solver.stats()
        iters.append(stats["iter_count"])
        # Time inside CasADi's generated functions (cost, constraints and their derivatives);
        # the rest is IPOPT itself.
        eval_times.append(sum(v for k, v in stats.items() if k.startswith("t_wall_nlp_")))
        failures += not stats["success"]
        w = np.asarray(sol["x"]).ravel()
        xs = w[:n_states].reshape(horizon + 1, 4)
        us = w[n_states:].reshape(horizon, 2)
        # Apply the first step, then shift the solution one step for the warm start.
        state = xs[1].copy()
        w0 = np.concatenate(
            [np.vstack([xs[1:], xs[-1:]]).ravel(), np.vstack([us[1:], us[-1:]]).ravel()]
        )
    return {
        "build_s": build_s,
        "median_ms": 1e3 * statistics.median(times),
        "p90_ms": 1e3 * float(np.percentile(times, 90)),
        "max_ms": 1e3 * max(times),
        "eval_median_ms": 1e3 * statistics.median(eval_times),
        "mean_iter": float(np.mean(iters)),
        "failures": failures,
        "final_distance_to_goal_m": float(np.hypot(state[0] - GOAL[0], state[1] - GOAL[1])),
    }


def field_instructions(grid: FieldGrid) -> int:
    """SX instructions of one field evaluation (a size indicator)."""
    p = ca.SX.sym("p", 2)
    c = ca.SX.sym("c", *grid.shape)
    return ca.Function("f", [p, c], [field_expr(p[0], p[1], c, grid)]).n_instructions()


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.field_speed", description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 40], help="coefficients/axis")
    parser.add_argument("--fit-repeats", type=int, default=2000)
    parser.add_argument("--steps", type=int, default=30, help="closed-loop solves per size")
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--dt", type=float, default=0.2, help="s")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)

    _, xc, yc = reward_map((0.0, 0.0))
    results: dict = {
        "machine": {"python": platform.python_version(), "casadi": ca.__version__},
        "map_cells": CELLS,
        "horizon": args.horizon,
        "dt": args.dt,
        "sizes": {},
    }
    for n in args.sizes:
        grid = FieldGrid.covering(xc, yc, n_x=n, n_y=n)
        entry = {
            "field_sx_instructions": field_instructions(grid),
            "fit": time_fit(grid, args.fit_repeats),
            "solve": time_solve(grid, args.horizon, args.dt, args.steps),
        }
        results["sizes"][f"{n}x{n}"] = entry
        fit, solve = entry["fit"], entry["solve"]
        print(
            f"{n:>2}x{n:<2} coeffs: fit median {fit['median_us']:7.1f} us (p90 "
            f"{fit['p90_us']:.1f}) | solve median {solve['median_ms']:6.2f} ms, p90 "
            f"{solve['p90_ms']:6.2f} ms, max {solve['max_ms']:6.2f} ms (function evals "
            f"{solve['eval_median_ms']:.2f} ms), "
            f"{solve['mean_iter']:.1f} iter, {solve['failures']} failed | build "
            f"{solve['build_s']:.2f} s | {entry['field_sx_instructions']} SX instr/eval"
        )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2))
    return results


if __name__ == "__main__":
    main()
