"""Plant conditions: the records and their TOML files, and that a condition reaches the plant
(parameter mismatch, noise, the seeded current) and never the controller."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from asv.conditions import PRESETS, ROBUSTNESS, Condition, load_conditions
from asv.errors import ConfigurationError
from asv.harbour import Scenario, make_scenario
from asv.sim import Disturbance, MeasurementNoise, Plant, PlantConfig, run_episode, scaled_vessel
from asv.vessel import CYBERSHIP_II, VesselModel
from benchmarks.config import BenchConfig, plant_of, scenario_of


# ------------------------------------------------------------------------------- records
def test_the_robustness_suite_holds_the_issues_conditions():
    by_name = {c.name: c for c in ROBUSTNESS}
    assert list(by_name) == [
        "calm",
        "current-0.05",
        "current-0.10",
        "current-0.15",
        "gusts",
        "lag-0.3",
        "lag-0.6",
        "mass-damping-0.7",
        "mass-damping-1.3",
        "noise",
        "traffic-2",
    ]
    assert by_name["traffic-2"].traffic == 2 and by_name["calm"].traffic == 0
    assert [by_name[f"current-{s}"].current_speed for s in ("0.05", "0.10", "0.15")] == [
        0.05,
        0.10,
        0.15,
    ]
    assert by_name["lag-0.6"].thrust_time_constant == 0.6
    assert (by_name["mass-damping-1.3"].mass_scale, by_name["mass-damping-1.3"].damping_scale) == (
        1.3,
        1.3,
    )
    noise = by_name["noise"]
    assert (noise.position_noise, noise.velocity_noise) == (0.02, 0.01)
    assert noise.heading_noise == pytest.approx(math.radians(1.0))
    assert by_name["calm"].plant_config(3) == PlantConfig(
        disturbance=Disturbance(seed=3), noise=MeasurementNoise(seed=3)
    )


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_the_disturbance_presets_give_the_plants_they_always_gave(name):
    """`--disturbance` rows stay identical: the preset's condition builds the same plant (the
    noise record is off in both, only its unused seed differs), and the benchmark uses it."""
    for seed in (0, 17, 123456):
        old = PlantConfig(dt=0.1, max_time=40.0, disturbance=Disturbance.named(name, seed=seed))
        new = PRESETS[name].plant_config(seed, 0.1, 40.0)
        assert not new.noise.std.any()
        assert dataclasses.replace(new, noise=MeasurementNoise()) == old
    config = BenchConfig(scenarios=1, disturbance=name, max_time=40.0)
    scenario = scenario_of(config, 0)
    old = PlantConfig(max_time=40.0, disturbance=Disturbance.named(name, seed=scenario.seed))
    assert dataclasses.replace(plant_of(config, scenario), noise=MeasurementNoise()) == old
    assert "condition" not in config.result_settings()  # old results files still resume


def test_the_current_direction_is_drawn_per_scenario_and_fixed_when_given():
    c = Condition("c", current_speed=0.1)
    directions = {c.current(seed) for seed in range(20)}
    assert len(directions) == 20  # a direction per scenario
    assert c.current(5) == c.current(5)  # seeded
    for seed in range(20):
        assert math.hypot(*c.current(seed)) == pytest.approx(0.1, abs=1e-11)
    # The direction depends on the scenario only: conditions differ in speed alone.
    faster = Condition("d", current_speed=0.15)
    assert np.allclose(np.array(faster.current(4)) / 0.15, np.array(c.current(4)) / 0.1)
    assert Condition("n", current_speed=0.2, current_direction_deg=90.0).current(1) == (0.0, 0.2)
    assert Condition("w", current_speed=0.2, current_direction_deg=180.0).current(1) == (-0.2, 0.0)
    assert Condition("calm").current(3) == (0.0, 0.0)
    assert c.plant_config(8).disturbance.current == c.current(8)


@pytest.mark.parametrize(
    ("changes", "names"),
    [
        ({"current_speed": -0.1}, ("current_speed", "-0.1")),
        ({"current_speed": math.nan}, ("current_speed", "nan")),
        ({"current_speed": "fast"}, ("current_speed", "'fast'")),
        ({"current_speed": True}, ("current_speed", "True")),
        ({"current_direction_deg": math.inf}, ("current_direction_deg", "inf")),
        ({"gust_std": (0.1, 0.2)}, ("gust_std", "(0.1, 0.2)")),
        ({"gust_std": (0.1, -0.2, 0.0)}, ("gust_std", "-0.2")),
        ({"gust_std": 0.3}, ("gust_std", "0.3")),
        ({"gust_period": 0.0}, ("gust_period", "0.0")),
        ({"thrust_time_constant": -0.3}, ("thrust_time_constant", "-0.3")),
        ({"mass_scale": 0.0}, ("mass_scale", "0.0")),
        ({"damping_scale": -1.3}, ("damping_scale", "-1.3")),
        ({"position_noise": -0.02}, ("position_noise", "-0.02")),
        ({"heading_noise": math.inf}, ("heading_noise", "inf")),
        ({"velocity_noise": None}, ("velocity_noise", "None")),
        ({"yaw_rate_noise": -1}, ("yaw_rate_noise", "-1")),
        ({"name": ""}, ("name", "''")),
        ({"name": "a/b"}, ("name", "'a/b'")),
        ({"name": "-x"}, ("name", "'-x'")),
        # Finite but beyond what makes sense, or what the plant can step without overflow.
        ({"current_speed": 1e308}, ("current_speed", "[0, 2]", "1e+308")),
        ({"current_speed": 10**400}, ("current_speed", "finite number")),
        ({"current_direction_deg": 1e300}, ("current_direction_deg", "[-360, 360]")),
        ({"gust_std": (0.1, 1e308, 0.0)}, ("gust_std", "[0, 20]", "1e+308")),
        ({"gust_period": 1e308}, ("gust_period", "[0, 3600]")),
        ({"thrust_time_constant": 1e9}, ("thrust_time_constant", "[0, 60]")),
        ({"mass_scale": 1e-300}, ("mass_scale", "[0.5, 2]")),
        ({"damping_scale": 5.0}, ("damping_scale", "[0.5, 2]")),
        ({"position_noise": 1e308}, ("position_noise", "[0, 10]")),
        ({"heading_noise": 4.0}, ("heading_noise", "[0, 3.14159]")),
        ({"name": "x" * 10_000}, ("name", "1-64 letters")),
    ],
)
def test_a_bad_field_is_refused_naming_field_and_value(changes, names):
    values = {"name": "bad", **changes}
    with pytest.raises(ConfigurationError) as info:
        Condition(**values)
    for text in names:
        assert text in str(info.value)


def test_the_bounds_are_inclusive():
    edge = Condition(
        "edge",
        current_speed=2.0,
        current_direction_deg=-360.0,
        gust_std=(20.0, 0.0, 20.0),
        gust_period=3600.0,
        thrust_time_constant=60.0,
        mass_scale=0.5,
        damping_scale=2.0,
        heading_noise=math.pi,
    )
    assert edge.plant_config(0).mass_scale == 0.5
    assert Condition("n" * 64).name == "n" * 64


def test_a_condition_is_frozen_and_keeps_numbers_as_floats():
    c = Condition("x", current_speed=1, gust_std=[1, 2, 3])
    assert c.current_speed == 1.0 and c.gust_std == (1.0, 2.0, 3.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.current_speed = 0.2  # type: ignore[misc]
    assert hash(c) == hash(Condition("x", current_speed=1.0, gust_std=(1.0, 2.0, 3.0)))


# --------------------------------------------------------------------------------- TOML
GOOD = """
[[condition]]
name = "current-0.10+lag-0.3"
current_speed = 0.10
thrust_time_constant = 0.3

[[condition]]
name = "east-gusty"
current_speed = 0.05
current_direction_deg = 0.0
gust_std = [0.3, 0.2, 0.1]
"""


def test_a_good_file_gives_its_conditions_combinations_included(tmp_path):
    path = tmp_path / "conditions.toml"
    path.write_text(GOOD)
    combined, gusty = load_conditions(path)
    assert combined == Condition(
        "current-0.10+lag-0.3", current_speed=0.1, thrust_time_constant=0.3
    )
    plant = combined.plant_config(11)
    assert plant.thrust_time_constant == 0.3 and math.hypot(*plant.disturbance.current) == (
        pytest.approx(0.1)
    )
    assert gusty.gust_std == (0.3, 0.2, 0.1) and gusty.current(0) == (0.05, 0.0)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('[[condition]]\nname = "a"\ncurrent = 0.1\n', "unknown key(s) ['current']"),
        ('[[condition]]\nname = "a"\nmass_scale = -1.3\n', "mass_scale must be > 0, got -1.3"),
        ('[[condition]]\nname = "a"\nlag = "slow"\n', "unknown key(s) ['lag']"),
        ('[[condition]]\nname = "a"\nthrust_time_constant = "slow"\n', "'slow'"),
        ('[[condition]]\nname = "a"\n[[condition]]\nname = "a"\n', "'a' appears twice"),
        ("[[condition]]\ncurrent_speed = 0.1\n", "condition 1 has no name"),
        ("title = 'x'\n", "unknown top-level key(s) ['title']"),
        ("", "no [[condition]] table"),
        ("condition = 3\n", "no [[condition]] table"),
        ("[[condition]\nname = 'a'\n", "not valid TOML"),
    ],
)
def test_a_bad_file_is_one_line_naming_the_file(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigurationError) as info:
        load_conditions(path)
    assert str(path) in str(info.value) and message in str(info.value)
    assert "\n" not in str(info.value)


HOSTILE_FILES = [
    # 1 MiB and more: refused before it is read.
    ("big", "# " + "x" * (1 << 20) + "\n", "too large"),
    # tomllib recurses once per level: 3,000 levels overflow its stack.
    ("deep", "x = " + "[" * 3000 + "]" * 3000 + "\n", "nested deeper than 16"),
    ("long", '[[condition]]\nname = "' + "a" * 10_000 + '"\n', "a string of 10000 characters"),
    ("many", '[[condition]]\nname = "c"\n' * 65, "65 [[condition]] tables, at most 64"),
    ("huge-int", '[[condition]]\nname = "a"\ncurrent_speed = ' + "9" * 400 + "\n", "finite"),
]


@pytest.mark.parametrize(("name", "text", "message"), HOSTILE_FILES)
def test_a_hostile_file_is_one_line_naming_the_file(tmp_path, name, text, message):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    with pytest.raises(ConfigurationError) as info:
        load_conditions(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)
    assert "\n" not in str(info.value) and len(str(info.value)) < 600


def test_random_bytes_and_a_missing_file_are_one_line_naming_the_file(tmp_path):
    path = tmp_path / "noise.toml"
    path.write_bytes(np.random.default_rng(0).bytes(300))
    for target in (path, tmp_path / "missing.toml"):
        with pytest.raises(ConfigurationError) as info:
            load_conditions(target)
        assert str(target) in str(info.value) and "\n" not in str(info.value)


# ---------------------------------------------------------- the plant, not the controller
class Recorder:
    """Records everything the simulator hands it; pushes gently ahead."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def reset(self, scenario) -> None:
        self.calls.append(("reset", scenario))

    def act(self, t, state):
        self.calls.append(("act", t, np.array(state)))
        return np.array([0.5, 0.0, 0.0])


def test_the_controller_gets_the_noisy_state_and_the_record_is_true():
    scenario = make_scenario(3)
    noise = Condition(
        "n", position_noise=0.02, heading_noise=0.01, velocity_noise=0.01, yaw_rate_noise=0.01
    )
    recorder = Recorder()
    episode = run_episode(scenario, recorder, noise.plant_config(scenario.seed, max_time=20.0))
    # The controller is told the scenario and states only: nothing of the condition.
    assert [type(c[1]) for c in recorder.calls[:1]] == [Scenario]
    assert all(len(c) == 3 and c[2].shape == (6,) for c in recorder.calls[1:])
    seen = np.array([c[2] for c in recorder.calls[1:]])
    true = np.column_stack([episode.eta, episode.nu])[: len(seen)]
    error = seen - true
    error[:, 2] = (error[:, 2] + math.pi) % (2 * math.pi) - math.pi
    std = error.std(axis=0)
    assert np.allclose(std, [0.02, 0.02, 0.01, 0.01, 0.01, 0.01], rtol=0.25), std
    assert np.all(np.abs(error.mean(axis=0)) < 0.3 * np.array([0.02, 0.02, 0.01, 0.01, 0.01, 0.01]))
    # The same plant without noise: the controller sees the true state exactly, and the true
    # trajectory is the same whether the controller was told noisy states or not (the push
    # ignores the state), so the noise never reached the plant's dynamics.
    quiet = Recorder()
    calm = run_episode(scenario, quiet, Condition("q").plant_config(scenario.seed, max_time=20.0))
    assert np.array_equal(
        np.array([c[2] for c in quiet.calls[1:]]), np.column_stack([calm.eta, calm.nu])[:-1]
    )
    assert np.array_equal(calm.eta, episode.eta) and np.array_equal(calm.nu, episode.nu)


def _surge_reference(scale_m: float, scale_d: float, thrust: float, t_end: float) -> tuple:
    """u(t) from rest under constant thrust, integrated independently (scipy, exact |u|):
    (scale_m M11) du/dt = X - scale_d (-X_u - X_uu |u| - X_uuu u^2) u."""
    p = CYBERSHIP_II
    m11 = p.m - p.X_udot

    def rhs(_t, y):
        u = y[0]
        d = -p.X_u - p.X_uu * abs(u) - p.X_uuu * u * u
        return [(thrust - scale_d * d * u) / (scale_m * m11)]

    times = np.arange(0.0, t_end + 1e-9, 0.1)
    sol = solve_ivp(rhs, (0, t_end), [0.0], t_eval=times, rtol=1e-10, atol=1e-12)
    return times, sol.y[0]


def _surge_run(condition: Condition, thrust: float, t_end: float) -> np.ndarray:
    scenario = make_scenario(0)
    plant = Plant(condition.plant_config(0, max_time=t_end))
    plant.reset(scenario, state=np.zeros(6))
    speeds = [0.0]
    for _ in range(int(round(t_end / 0.1))):
        plant.step([thrust, 0.0, 0.0])
        speeds.append(plant.state[3])
    return np.array(speeds)


@pytest.mark.parametrize(("mass", "damping"), [(1.3, 1.0), (1.0, 1.3), (1.3, 1.3), (0.7, 0.7)])
def test_the_plants_mass_and_damping_follow_the_condition(mass, damping):
    """Surge step response of the scaled plant against an independent integration, and the
    physics: heavier is slower to respond, more damped is slower at the end."""
    thrust, t_end = 1.5, 80.0
    run = _surge_run(Condition("p", mass_scale=mass, damping_scale=damping), thrust, t_end)
    times, reference = _surge_reference(mass, damping, thrust, t_end)
    assert np.allclose(run, reference, atol=2e-4), np.abs(run - reference).max()
    nominal = _surge_run(Condition("calm"), thrust, t_end)
    k2 = int(round(2.0 / 0.1))
    if mass > 1 and damping == 1:
        assert run[k2] < 0.85 * nominal[k2]  # the heavier hull accelerates slower ...
        assert run[-1] == pytest.approx(nominal[-1], abs=1e-3)  # ... to the same top speed
    if damping > 1:
        top = VesselModel(scaled_vessel(CYBERSHIP_II, mass, damping)).steady_surge_speed(thrust)
        assert run[-1] == pytest.approx(top, abs=1e-3) and top < nominal[-1] - 0.02


def test_the_plant_keeps_the_nominal_vessel_for_the_controllers():
    plant = Plant(Condition("p", mass_scale=1.3, damping_scale=0.7).plant_config(0))
    assert plant.nominal is CYBERSHIP_II
    assert np.allclose(plant.vessel.mass_matrix(), 1.3 * CYBERSHIP_II.mass_matrix())
    assert plant.vessel.X_uu == pytest.approx(0.7 * CYBERSHIP_II.X_uu)
    assert plant.vessel.xg == CYBERSHIP_II.xg and plant.vessel.tau_max == CYBERSHIP_II.tau_max
    assert scaled_vessel(CYBERSHIP_II, 1.0, 1.0) is CYBERSHIP_II
    with pytest.raises(ConfigurationError, match="mass_scale"):
        PlantConfig(mass_scale=0.0)
