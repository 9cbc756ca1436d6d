"""Demonstrations with recoveries, measured: the expert under DART-style force noise, and its
steady-state offset at the target under plant conditions (does it need an integral term?).

Run ``python -m benchmarks.demo_recoveries [--scenarios 30] [--dart-noise 1.0]
[--start-speed 0.45] [--steady-scenarios 10] [--json PATH]``.

Part 1 (``recoveries``): on paper-family scenarios drawn from a seed used nowhere else
(``scenario_seed(2026, "test", i)``), the expert is recorded as ``asvdock generate`` records
it, without and with force noise: success, replans per demonstration and the share of samples
(every 3 s) whose velocity points more than 45 deg away from the next 1 m of the trajectory
(:mod:`asv.recoveries`).

Part 1b (``moving_starts``): the same scenarios from a spawn that is not at rest (up to
``--start-speed`` m/s in any direction), on the plant reset to that state: success and replans.

Part 2 (``steady``): the expert in the robustness suite's ``calm``, ``current-0.15`` and
``mass-damping-1.3`` conditions (:data:`asv.conditions.ROBUSTNESS`, applied by the plant), run
past docking until 40 s after its reference has ended; the final position and heading error at
the target, against the offset a PD must hold in a current, ``e = tau_hold / Kp`` per body axis
with ``tau_hold = C(nu_r) nu_r + D(nu_r) nu_r`` at the relative velocity ``nu_r = -R^T v_c``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics

import numpy as np

from asv.conditions import ROBUSTNESS
from asv.dataset import scenario_seed
from asv.expert import RrtStarPdExpert
from asv.harbour import make_scenario
from asv.recoveries import pooled, velocity_turn_angles
from asv.sim import ForceNoise, Plant, PlantConfig, run_episode
from asv.vessel import wrap_angle

MEASURE_SEED = 2026  # scenario seeds of this script, never used while developing
SETTLE_S = 40.0  # s the vessel is held at the target after its reference has ended


def recoveries(n: int, fraction: float) -> dict:
    """Success, replans and velocity-against-next-move angles, noise off and on."""
    out = {}
    for label, noise in (("off", ForceNoise()), ("on", ForceNoise(fraction=fraction))):
        stats, outcomes, replans, injected, durations = [], [], [], [], []
        for i in range(n):
            scenario = make_scenario(scenario_seed(MEASURE_SEED, "test", i))
            expert = RrtStarPdExpert()
            ep = run_episode(scenario, expert, PlantConfig(force_noise=noise))
            outcomes.append(ep.outcome)
            replans.append(len(expert.diagnostics.replan_times))
            durations.append(ep.duration)
            injected.append(float(np.mean(np.any(ep.tau_injected != 0, axis=1))))
            stats.append(velocity_turn_angles(ep.eta, ep.nu, PlantConfig().dt, every_s=3.0))
        p = pooled(stats)
        out[label] = {
            "fraction": noise.fraction,
            "scenarios": n,
            "docked": outcomes.count("docked"),
            "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
            "replans_per_demo": statistics.mean(replans),
            "demos_with_replans": sum(r > 0 for r in replans),
            "share_of_steps_noisy": statistics.mean(injected),
            "duration_median_s": statistics.median(durations),
            "samples": p.samples,
            "samples_at_rest": p.at_rest,
            "samples_moving": len(p.angles_deg),
            "share_moving_above_45deg": p.share_above(45.0),
            "share_all_above_45deg": float(np.sum(p.angles_deg > 45.0)) / p.samples,
            "angle_median_deg": float(np.median(p.angles_deg)),
            "angle_p90_deg": float(np.percentile(p.angles_deg, 90)),
        }
    return out


def fly_from(scenario, expert, config: PlantConfig, nu0: np.ndarray) -> tuple[str, np.ndarray]:
    """:func:`asv.sim.run_episode` from the spawn moving at ``nu0`` (body frame: u, v m/s, r
    rad/s); returns the outcome and the states (N+1, 6)."""
    moving = dataclasses.replace(scenario, spawn_velocity=tuple(float(v) for v in nu0))
    episode = run_episode(moving, expert, config)
    return episode.outcome, np.hstack([episode.eta, episode.nu])


def moving_starts(n: int, max_speed: float) -> dict:
    """The expert from a spawn that is not at rest: speed uniform in [0, max_speed] m/s in a
    uniform direction, yaw rate uniform in +-0.05 rad/s (seeded per scenario)."""
    outcomes, replans, stats = [], [], []
    for i in range(n):
        scenario = make_scenario(scenario_seed(MEASURE_SEED, "test", i))
        rng = np.random.default_rng((scenario.seed, 5))
        speed, angle = rng.uniform(0.0, max_speed), rng.uniform(-math.pi, math.pi)
        nu0 = np.array([speed * math.cos(angle), speed * math.sin(angle), rng.uniform(-0.05, 0.05)])
        expert = RrtStarPdExpert()
        outcome, states = fly_from(scenario, expert, PlantConfig(), nu0)
        outcomes.append(outcome)
        replans.append(len(expert.diagnostics.replan_times))
        stats.append(velocity_turn_angles(states[:, :3], states[:, 3:], 0.1, every_s=3.0))
    p = pooled(stats)
    return {
        "max_speed": max_speed,
        "scenarios": n,
        "docked": outcomes.count("docked"),
        "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
        "replans_per_demo": statistics.mean(replans),
        "demos_with_replans": sum(r > 0 for r in replans),
        "samples": p.samples,
        "samples_at_rest": p.at_rest,
        "share_moving_above_45deg": p.share_above(45.0),
    }


def predicted_offset(expert: RrtStarPdExpert, plant: Plant, target_psi: float) -> float:
    """Position offset (m) the PD holds at rest against the plant's current at the target."""
    vc = np.asarray(plant.config.disturbance.current, dtype=float)
    c, s = math.cos(target_psi), math.sin(target_psi)
    nu_r = -np.array([c * vc[0] + s * vc[1], -s * vc[0] + c * vc[1], 0.0])
    tau_hold = plant.model.inverse_dynamics(nu_r, np.zeros(3))
    e = tau_hold / np.asarray(expert.gains.kp)
    return float(math.hypot(e[0], e[1]))


def steady(n: int) -> dict:
    """Final errors at the target, held past docking, per condition."""
    conditions = {c.name: c for c in ROBUSTNESS}
    out = {}
    for name in ("calm", "current-0.15", "mass-damping-1.3"):
        rows = []
        for i in range(n):
            scenario = make_scenario(scenario_seed(MEASURE_SEED, "train", i))
            config = conditions[name].plant_config(seed=scenario.seed)
            docked = run_episode(scenario, RrtStarPdExpert(), config)
            expert = RrtStarPdExpert()
            plant = Plant(config)
            plant.reset(scenario)
            expert.reset(scenario)
            end = expert.diagnostics.reference.duration + SETTLE_S
            collided = False
            while plant.t < end:
                plant.step(expert.act(plant.t, plant.measure()))
                if plant.in_collision():
                    collided = True
                    break
            x = plant.state
            rows.append(
                {
                    "outcome": docked.outcome,
                    "docking_error_m": float(math.dist(docked.eta[-1, :2], scenario.target[:2])),
                    "final_error_m": float(math.dist(x[:2], scenario.target[:2])),
                    "final_heading_error_deg": math.degrees(
                        abs(wrap_angle(float(x[2]) - scenario.target[2]))
                    ),
                    "predicted_offset_m": predicted_offset(expert, plant, scenario.target[2]),
                    "collided_while_held": collided,
                }
            )
        finals = [r["final_error_m"] for r in rows]
        out[name] = {
            "scenarios": n,
            "docked": sum(r["outcome"] == "docked" for r in rows),
            "final_error_median_m": statistics.median(finals),
            "final_error_max_m": max(finals),
            "final_heading_error_max_deg": max(r["final_heading_error_deg"] for r in rows),
            "predicted_offset_max_m": max(r["predicted_offset_m"] for r in rows),
            "docking_error_median_m": statistics.median(r["docking_error_m"] for r in rows),
            "collisions_while_held": sum(r["collided_while_held"] for r in rows),
            "rows": rows,
        }
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", type=int, default=30, help="scenarios of part 1")
    parser.add_argument("--dart-noise", type=float, default=1.0, help="noise fraction of part 1")
    parser.add_argument("--start-speed", type=float, default=0.45, help="m/s, part 1b's most")
    parser.add_argument("--steady-scenarios", type=int, default=10, help="scenarios of part 2")
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args(argv)
    result = {
        "recoveries": recoveries(args.scenarios, args.dart_noise),
        "moving_starts": moving_starts(args.scenarios, args.start_speed),
        "steady": steady(args.steady_scenarios),
    }
    m = result["moving_starts"]
    print(
        f"moving start (up to {m['max_speed']} m/s): docked {m['docked']}/{m['scenarios']} "
        f"{m['outcomes']}, replans/demo {m['replans_per_demo']:.2f} ({m['demos_with_replans']} "
        f"demos replanned), moving samples > 45 deg {100 * m['share_moving_above_45deg']:.1f} %"
    )
    for label, r in result["recoveries"].items():
        print(
            f"noise {label} (fraction {r['fraction']}): docked {r['docked']}/{r['scenarios']}, "
            f"replans/demo {r['replans_per_demo']:.2f}, noisy steps "
            f"{100 * r['share_of_steps_noisy']:.0f} %, samples {r['samples']} "
            f"({r['samples_at_rest']} at rest), moving samples > 45 deg "
            f"{100 * r['share_moving_above_45deg']:.1f} % (of all samples "
            f"{100 * r['share_all_above_45deg']:.1f} %), angle median "
            f"{r['angle_median_deg']:.1f} p90 {r['angle_p90_deg']:.1f} deg"
        )
    for name, r in result["steady"].items():
        print(
            f"{name}: docked {r['docked']}/{r['scenarios']}, final error median "
            f"{r['final_error_median_m']:.4f} max {r['final_error_max_m']:.4f} m (predicted "
            f"offset max {r['predicted_offset_max_m']:.4f} m), heading max "
            f"{r['final_heading_error_max_deg']:.2f} deg, error at docking median "
            f"{r['docking_error_median_m']:.3f} m, collisions while held "
            f"{r['collisions_while_held']}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2, sort_keys=True)
    return result


if __name__ == "__main__":
    main()
