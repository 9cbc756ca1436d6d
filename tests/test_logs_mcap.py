"""Episodes as MCAP with Foxglove schemas (asv.logs.mcap_out, dock --mcap, bench --mcap-dir).

Every file is read back with the ``mcap`` reader and its protobuf decoder: each channel must
have a schema and every message must decode with it, the counts must be the episode's steps,
and the decoded values must be the episode's own (pose, force, reward grid).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from asv.cli import main
from asv.harbour import make_scenario
from asv.logs.mcap_out import (
    Track,
    read_back,
    topic_name,
    track_from_episode,
    track_from_record,
    write_episode_mcap,
)
from asv.sim import PlantConfig, run_episode


class _Push:
    """A controller that pushes forward and turns: a known force at every step."""

    def reset(self, scenario):
        self.k = 0

    def act(self, t, state):
        self.k += 1
        return np.array([1.0, 0.01 * self.k, 0.2])


class _Maps:
    def __init__(self, centre, seed):
        self.x_centres = centre[0] + np.linspace(-1.95, 1.95, 40)
        self.y_centres = centre[1] + np.linspace(-1.95, 1.95, 40)
        self.reward = np.random.default_rng(seed).normal(size=(40, 40))


@pytest.fixture(scope="module")
def episode():
    scenario = make_scenario(0)
    return scenario, run_episode(scenario, _Push(), PlantConfig(max_time=2.0))


def _yaw(pose) -> float:
    q = pose.orientation
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))


def test_every_channel_decodes_and_counts_are_steps(tmp_path, episode):
    scenario, ep = episode
    maps = [(0.0, _Maps(ep.eta[0], 0)), (1.0, _Maps(ep.eta[10], 1))]
    path = tmp_path / "e.mcap"
    counts = write_episode_mcap(path, scenario, [track_from_episode("mpc-learned", ep, maps)])
    back = read_back(path)
    assert set(back) == set(counts)
    for topic, entry in back.items():
        assert entry["schema"] and entry["schema"].startswith("foxglove."), topic
        assert entry["encoding"] == "protobuf"
        assert entry["messages"] == counts[topic]
    n = len(ep.t)
    assert n == 21
    expected = {
        "/harbour": ("foxglove.SceneUpdate", 1),
        "/mpc-learned/pose": ("foxglove.PoseInFrame", n),
        "/mpc-learned/tf": ("foxglove.FrameTransform", n),
        "/mpc-learned/hull": ("foxglove.SceneUpdate", n),
        "/mpc-learned/force": ("foxglove.Vector3", n - 1),
        "/mpc-learned/moment": ("foxglove.Vector3", n - 1),
        "/mpc-learned/reward": ("foxglove.Grid", 2),
    }
    assert {t: (e["schema"], e["messages"]) for t, e in back.items()} == expected


def _messages(path, topic):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=[topic])]


def test_decoded_values_are_the_episode(tmp_path, episode):
    scenario, ep = episode
    snap = _Maps(ep.eta[5], 2)
    path = tmp_path / "e.mcap"
    write_episode_mcap(path, scenario, [track_from_episode("expert", ep, [(0.5, snap)])])
    poses = _messages(path, "/expert/pose")
    for k, (log_time, msg) in enumerate(poses):
        assert log_time == round(ep.t[k] * 1e9)
        assert msg.frame_id == "world"
        assert (msg.pose.position.x, msg.pose.position.y) == pytest.approx(tuple(ep.eta[k, :2]))
        assert math.remainder(_yaw(msg.pose) - ep.eta[k, 2], 2 * math.pi) == pytest.approx(
            0, abs=1e-9
        )
    forces = [m for _, m in _messages(path, "/expert/force")]
    moments = [m for _, m in _messages(path, "/expert/moment")]
    np.testing.assert_allclose([[f.x, f.y] for f in forces], ep.tau_cmd[:, :2])
    np.testing.assert_allclose([m.z for m in moments], ep.tau_cmd[:, 2])
    [(log_time, grid)] = _messages(path, "/expert/reward")
    assert log_time == 500_000_000 and grid.column_count == 40
    assert grid.cell_size.x == pytest.approx(0.1) and grid.cell_stride == 4
    assert grid.pose.position.x == pytest.approx(snap.x_centres[0] - 0.05)
    assert grid.pose.position.y == pytest.approx(snap.y_centres[0] - 0.05)
    assert [(f.name, f.offset) for f in grid.fields] == [("reward", 0)]
    data = np.frombuffer(grid.data, dtype="<f4").reshape(40, 40)
    np.testing.assert_allclose(data, snap.reward.astype(np.float32))  # row i is y_centres[i]


def test_harbour_scene(tmp_path, episode):
    scenario, ep = episode
    path = tmp_path / "e.mcap"
    write_episode_mcap(path, scenario, [track_from_episode("expert", ep)])
    [(_, scene)] = _messages(path, "/harbour")
    ids = [e.id for e in scene.entities]
    assert len(ids) == len(scenario.obstacles) + len(scenario.bays) + 1 and "target" in ids
    goal = next(e for e in scene.entities if e.id == f"bay-{scenario.goal_bay}")
    assert goal.texts[0].text.endswith("(goal)")
    pier = next(e for e in scene.entities if e.id.endswith("-pier"))
    # A filled pier: triangles whose area is the pier's (a 0.4 m x 3 m box).
    pts = np.array([[p.x, p.y] for p in pier.triangles[0].points]).reshape(-1, 3, 2)
    a, b, c = pts[:, 0], pts[:, 1], pts[:, 2]
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0]).sum()
    assert area == pytest.approx(0.4 * 3.0)


def test_bench_rows_and_names(tmp_path, episode):
    from benchmarks.records import EpisodeRecord

    scenario, ep = episode
    trace = np.column_stack([ep.t[::5], ep.eta[::5]])
    samples = np.column_stack(
        [np.zeros(len(trace)), np.full((len(trace), 3), 0.5), np.ones(len(trace))]
    )
    fields = {f: None for f in EpisodeRecord.__dataclass_fields__}
    fields.update(scenario=0, controller="no-heading.toml", scenario_seed=0, goal_bay=0)
    fields.update(outcome="timeout", status="timeout", message="", n_steps=20, duration_s=2.0)
    fields.update(solver_failures=0, trace=trace, samples=samples, definition="", reset_s=0.0)
    fields.update(wall_s=0.0)
    record = EpisodeRecord(**fields)
    track = track_from_record(record)
    assert track.force_kind == "applied_fraction" and len(track.t) == len(trace)
    counts = write_episode_mcap(tmp_path / "b.mcap", scenario, [track, track])
    assert counts["/no-heading/force_fraction"] == len(trace)
    assert counts["/no-heading_2/pose"] == len(trace)  # two runs of one name stay apart
    assert read_back(tmp_path / "b.mcap")["/no-heading/force_fraction"]["messages"] == len(trace)
    assert track_from_record(EpisodeRecord(**{**fields, "trace": None})) is None
    assert topic_name("a b/c") == "a_b_c" and topic_name("mpc-learned") == "mpc-learned"


def test_empty_run(tmp_path, episode):
    scenario, _ = episode
    empty = Track("x", np.zeros(1), np.zeros((1, 3)), np.zeros(0), np.zeros((0, 3)))
    counts = write_episode_mcap(tmp_path / "e.mcap", scenario, [empty])
    assert counts["/x/pose"] == 1 and counts["/x/force"] == 0
    assert read_back(tmp_path / "e.mcap")["/x/pose"]["messages"] == 1


@pytest.mark.slow
def test_dock_writes_the_full_episode(tmp_path):
    out = tmp_path / "d.mcap"
    argv = ["dock", "--seed", "0", "--controller", "expert", "--max-time", "3", "--no-progress"]
    assert main([*argv, "--mcap", str(out), "--json", str(tmp_path / "d.json")]) == 0
    summary = json.loads((tmp_path / "d.json").read_text())
    back = read_back(out)
    assert summary["mcap"] == str(out)
    assert back["/expert/pose"]["messages"] == summary["steps"] + 1
    assert back["/expert/force"]["messages"] == summary["steps"]


@pytest.mark.slow
def test_dock_learned_writes_reward_grids(tmp_path):
    out = tmp_path / "d.mcap"
    argv = ["dock", "--seed", "0", "--controller", "mpc-learned", "--max-time", "1.5"]
    assert main([*argv, "--no-progress", "--mcap", str(out)]) == 0
    back = read_back(out)
    assert back["/mpc-learned/reward"]["schema"] == "foxglove.Grid"
    assert back["/mpc-learned/reward"]["messages"] == 2  # one a second, as the figure's
    assert back["/mpc-learned/pose"]["messages"] == 16


@pytest.mark.slow
def test_bench_writes_one_file_per_scenario(tmp_path):
    out, mcap = tmp_path / "bench", tmp_path / "mcap"
    argv = ["bench", "--scenarios", "2", "--controllers", "expert", "--no-oracle"]
    argv += ["--max-time", "4", "--out", str(out), "--mcap-dir", str(mcap), "--no-figures"]
    assert main([*argv, "--no-progress", "--workers", "1"]) == 0
    rows = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()[1:]]
    for row in rows:
        back = read_back(mcap / f"scenario_{row['scenario']:03d}.mcap")
        assert back["/expert/pose"]["messages"] == len(row["trace"])
        assert back["/expert/force_fraction"]["messages"] == len(row["trace"])


def test_bad_mcap_paths_are_one_line(tmp_path, capsys):
    argv = ["dock", "--seed", "0", "--controller", "expert", "--mcap", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--mcap" in err[0] and "is a directory" in err[0]
    (tmp_path / "f").write_text("x")
    argv = ["bench", "--controllers", "expert", "--mcap-dir", str(tmp_path / "f")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--mcap-dir" in err[0]
