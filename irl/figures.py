"""Figures like the paper's: environment map, learned reward map and expected SVF side by side."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from asv.errors import ConfigurationError  # noqa: E402
from asv.harbour import Scenario, make_scenario  # noqa: E402
from asv.plotting import save_figure  # noqa: E402
from irl.model import RewardModel, load_model  # noqa: E402

CASES = ("front", "between", "inside")


def _neighbour_occupied(scenario: Scenario) -> int | None:
    """An occupied bay next to the goal bay on the same side, if any."""
    n = scenario.config.n_bays_per_side
    row, k = divmod(scenario.goal_bay, n)
    for dk in (-1, 1):
        other = row * n + k + dk
        if 0 <= k + dk < n and other in scenario.occupied:
            return other
    return None


def preset_seed() -> int:
    """The first scenario seed whose goal bay has an occupied neighbour on its side."""
    for seed in range(1000):
        if _neighbour_occupied(make_scenario(seed)) is not None:
            return seed
    raise ConfigurationError("no preset scenario found")  # pragma: no cover


def case_state(scenario: Scenario, case: str) -> tuple[np.ndarray, np.ndarray]:
    """A vessel state (6,) and 5 s of straight-line history (K, 2) for a named case.

    ``front``: 1.2 m out from the goal bay's entrance on its axis, heading in at 0.15 m/s;
    ``between``: 1.2 m out in front of the pier between the goal bay and an occupied
    neighbour; ``inside``: at the docking target, at rest.
    """
    tx, ty, tpsi = scenario.target
    side = 1.0 if ty > 0 else -1.0
    entrance = side * scenario.config.waterway_width / 2
    if case == "inside":
        state = np.array([tx, ty, tpsi, 0.0, 0.0, 0.0])
    elif case in ("front", "between"):
        x = tx
        if case == "between":
            other = _neighbour_occupied(scenario)
            if other is None:
                raise ConfigurationError(
                    f"seed {scenario.seed}: no occupied bay beside the goal bay; pick a seed "
                    "where there is one (the default seed has one)"
                )
            ox = scenario.bays[other].target[0]
            x = 0.5 * (tx + ox)  # in front of the pier between them
        state = np.array([x, entrance - side * 1.2, tpsi, 0.15, 0.0, 0.0])
    else:
        raise ConfigurationError(f"unknown case {case!r}; known: {CASES}")
    heading = np.array([math.cos(state[2]), math.sin(state[2])])
    speed = max(state[3], 0.15)
    history = state[None, :2] - np.linspace(5.0, 0.0, 26)[:, None] * speed * heading
    if case == "inside":
        history = state[None, :2] - np.linspace(5.0, 0.0, 26)[:, None] * 0.02 * heading
    return state, history


def _panel(ax, image, xs, ys, title, cmap, log=False):
    extent = (xs[0] - 0.05, xs[-1] + 0.05, ys[0] - 0.05, ys[-1] + 0.05)
    data = np.log10(np.maximum(image, 1e-4)) if log else image
    im = ax.imshow(data, origin="lower", extent=extent, cmap=cmap, interpolation="nearest")
    ax.set_title(title, fontsize=8)
    ax.set_xticks([])
    ax.set_yticks([])
    plt.colorbar(im, ax=ax, fraction=0.046, pad=0.02)


def parse_state(text: str) -> np.ndarray:
    """A vessel state (6,) from ``"x,y,psi"`` or ``"x,y,psi,u,v,r"`` (SI units; u, v, r = 0).

    Raises
    ------
    ConfigurationError
        Not 3 or 6 comma-separated finite numbers.
    """
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (3, 6) or not all(math.isfinite(v) for v in values):
        raise ConfigurationError(
            f"--state wants 3 or 6 finite numbers x,y,psi[,u,v,r] (m, rad, m/s, rad/s), "
            f"got {text!r}"
        )
    return np.array(values + [0.0] * (6 - len(values)))


def reward_figure(
    out: str | Path,
    seed: int | None = None,
    case: str = "all",
    state: str | np.ndarray | None = None,
    model_path: str | None = None,
    model: RewardModel | None = None,
) -> dict:
    """Draw environment / reward / SVF rows for the chosen states; returns a summary.

    ``state`` (a (6,) or (3,) array, or its text for :func:`parse_state`) replaces the cases.
    """
    if isinstance(state, str):
        state = parse_state(state)
    elif state is not None:
        state = parse_state(",".join(str(float(v)) for v in np.ravel(state)))
    seed = preset_seed() if seed is None else seed
    scenario = make_scenario(seed)
    model = model or load_model(model_path)
    rows = []
    if state is not None:
        rows.append(("state", state, None))
    else:
        for name in CASES if case == "all" else (case,):
            st, hist = case_state(scenario, name)
            rows.append((name, st, hist))
    fig, axes = plt.subplots(
        len(rows), 3, figsize=(10, 3.2 * len(rows)), squeeze=False, constrained_layout=True
    )
    summary = {"seed": seed, "cases": {}}
    for r, (name, st, hist) in enumerate(rows):
        feats = model.features(scenario, st, hist)
        pred = model.predict(scenario, st, hist, with_svf=True)
        env = np.clip(feats[0] + 0.5 * feats[2] + 0.3 * feats[3], 0, 1.5)
        xs, ys = pred.x_centres, pred.y_centres
        _panel(
            axes[r, 0],
            env,
            xs,
            ys,
            f"{name}: environment (obstacles, goal bay, past path)",
            "Greys",
        )
        _panel(axes[r, 1], pred.reward, xs, ys, "learned reward", "viridis")
        _panel(
            axes[r, 2],
            pred.svf,
            xs,
            ys,
            f"expected SVF, {pred.horizon} moves (log10)",
            "magma",
            log=True,
        )
        for ax in axes[r]:
            ax.plot(st[0], st[1], "c+", ms=10, mew=2)
        peak = np.unravel_index(np.argmax(pred.svf), pred.svf.shape)
        summary["cases"][name] = {
            "state": st.tolist(),
            "svf_peak_xy": [float(xs[peak[1]]), float(ys[peak[0]])],
            "svf_at_start_cell_fraction": float(
                pred.svf[pred.svf.shape[0] // 2, pred.svf.shape[1] // 2] / pred.svf.sum()
            ),
        }
    fig.suptitle(
        f"scenario seed {seed}: occupied bays {list(scenario.occupied)}, goal bay "
        f"{scenario.goal_bay}",
        fontsize=9,
    )
    save_figure(fig, out, dpi=120)
    return summary
