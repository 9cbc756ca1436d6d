"""Tests of irl.model: the handcrafted baseline against a reward written out by hand, the
prediction API, and the checkpoint format (round trip, atomic save, rejected files).

Hand-chosen states use scenario seed 0 (goal bay 1: x in [3.8, 6.8], y in [4, 7], target
(5.3, 5.5); bays 0 and 1 free; north piers at x in [k * 3.4, k * 3.4 + 0.4], y in [4, 7]).
"""

from __future__ import annotations

import contextlib
import math
import os
import re

import numpy as np
import pytest
import torch

from asv.errors import ConfigurationError
from asv.features import CHANNEL_NAMES, FeatureNormaliser, GridSpec, feature_maps
from asv.harbour import make_scenario
from irl.model import (
    CHECKPOINT_VERSION,
    HandcraftedRewardModel,
    HandcraftedWeights,
    LearnedRewardModel,
    default_model_path,
    load_model,
    save_checkpoint,
)
from irl.network import NetworkConfig, build_network

GRID = GridSpec()
SMALL_NET = NetworkConfig(stage1_widths=(8, 8, 8, 4), stage2_widths=(8,))

PREDICT_SVF_BUG = (
    "irl/model.py:92: GridSpec.world_to_cell returns cells[:, ::-1] (asv/features.py:95), a "
    "negative-stride view, and torch.as_tensor rejects it (ValueError: 'At least one stride "
    "in the given numpy array is negative'), so predict() with the default with_svf=True "
    "always fails. Fix: return np.ascontiguousarray(cells[:, ::-1]) from world_to_cell (or "
    "copy in predict)."
)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def scenario():
    sc = make_scenario(0)
    assert sc.goal_bay == 1 and 0 not in sc.occupied and 1 not in sc.occupied
    assert sc.target[:2] == pytest.approx((5.3, 5.5))
    return sc


def state_at(x, y, psi=math.pi / 2, u=0.0, v=0.0, r=0.0):
    return np.array([x, y, psi, u, v, r], dtype=float)


# ------------------------------------------------------------------- handcrafted reward
def ref_handcrafted(features: np.ndarray, centre, target, goal=1.0, obstacle=5.0, n=5):
    """r = -goal * d / goal_scale - obstacle * near, written out with the documented default
    weights (goal 1, obstacle 5, radius 0.5 m = n = 5 cells): d is the distance (m) of each
    cell centre to the target, near the mean obstacle fraction over the in-grid cells of the
    (2 n + 1)^2 box around each cell."""
    xs, ys = GRID.cell_centres(centre)
    d = np.hypot(xs[None, :] - target[0], ys[:, None] - target[1])
    env = features[0].astype(np.float64)
    near = np.zeros_like(env)
    for i in range(GRID.size):
        for j in range(GRID.size):
            near[i, j] = env[max(0, i - n) : i + n + 1, max(0, j - n) : j + n + 1].mean()
    return -goal * d / GRID.goal_scale - obstacle * near


class TestHandcrafted:
    @pytest.mark.parametrize("centre", [(5.3, 3.0), (3.65, 5.55), (1.0, -5.0), (10.0, 0.5)])
    def test_reward_against_hand_formula(self, scenario, centre):
        m = HandcraftedRewardModel(GRID, horizon=10)
        feats = feature_maps(scenario, state_at(*centre), None, GRID)
        got = m.reward_maps(feats[None])
        assert got.shape == (1, 40, 40)
        ref = ref_handcrafted(feats, centre, scenario.target)
        np.testing.assert_allclose(got[0].numpy(), ref, atol=2e-5)

    def test_higher_closer_to_the_goal(self, scenario):
        # Vessel in the waterway below bay 1; column 20 (x = 5.35) runs north to the bay mouth
        # with no obstacle within 0.5 m, so the reward rises monotonically towards the goal.
        m = HandcraftedRewardModel(GRID, horizon=10)
        r = m.reward_maps(feature_maps(scenario, state_at(5.3, 3.0), None, GRID)[None])[0]
        col = r[:, 20].numpy()
        assert np.all(np.diff(col) > 0)
        assert int(np.argmax(col)) == 39

    def test_lower_next_to_an_obstacle(self, scenario):
        # Grid centre (5.3, 3.0): cell (i, j) centre is (3.35 + .1 j, 1.05 + .1 i).
        # A = (35, 6) at (3.95, 4.55), 0.15 m from pier 1's east face; B = (28, 20) at
        # (5.35, 3.85), open water. Both are sqrt(2.725) m from the target (5.3, 5.5).
        m = HandcraftedRewardModel(GRID, horizon=10)
        r = m.reward_maps(feature_maps(scenario, state_at(5.3, 3.0), None, GRID)[None])[0]
        xs, ys = GRID.cell_centres((5.3, 3.0))
        assert (xs[6], ys[35]) == pytest.approx((3.95, 4.55))
        assert (xs[20], ys[28]) == pytest.approx((5.35, 3.85))
        d = math.sqrt(2.725)
        assert float(r[28, 20]) == pytest.approx(-d / 2.0, abs=1e-5)  # no obstacle term
        assert float(r[35, 6]) < float(r[28, 20]) - 0.5
        # Without the obstacle weight both are the same.
        m0 = HandcraftedRewardModel(GRID, 10, weights=HandcraftedWeights(obstacle=0.0))
        r0 = m0.reward_maps(feature_maps(scenario, state_at(5.3, 3.0), None, GRID)[None])[0]
        assert float(r0[35, 6]) == pytest.approx(float(r0[28, 20]), abs=1e-5)
        assert torch.all(r <= r0 + 1e-6)

    @pytest.mark.parametrize(
        ("horizon", "discount"), [(0, 1.0), (-1, 1.0), (10, 0.0), (10, 1.5), (10, -0.5)]
    )
    def test_invalid_horizon_or_discount(self, horizon, discount):
        with pytest.raises(ConfigurationError):
            HandcraftedRewardModel(GRID, horizon, discount)


# -------------------------------------------------------------------------------- predict
class TestPredict:
    def test_shapes_and_centres_without_svf(self, scenario):
        m = HandcraftedRewardModel(GRID, horizon=12)
        st = state_at(5.3, 3.0)
        p = m.predict(scenario, st, with_svf=False)
        assert p.reward.shape == p.value.shape == (40, 40)
        assert p.svf is None and p.horizon == 12
        xs, ys = GRID.cell_centres((5.3, 3.0))
        np.testing.assert_array_equal(p.x_centres, xs)
        np.testing.assert_array_equal(p.y_centres, ys)
        feats = feature_maps(scenario, st, None, GRID)
        np.testing.assert_allclose(p.reward, m.reward_maps(feats[None])[0].numpy(), rtol=1e-6)
        assert np.all(np.isfinite(p.value))
        # With gamma = 1, V_K(s) is the log-sum-exp over paths from s of their summed reward,
        # so it is at least that of staying put K times: (K + 1) r(s).
        assert np.all(p.value >= (12 + 1) * p.reward - 1e-6)

    def test_history_reaches_the_features(self, scenario):
        m = HandcraftedRewardModel(GRID, horizon=5)
        hist = np.array([[4.0, 3.05], [5.3, 3.05]])
        # The handcrafted reward ignores the history; the features carry it.
        feats = m.features(scenario, state_at(5.3, 3.0), hist)
        assert feats[3].sum() > 0

    def test_svf_sums_to_horizon_plus_one(self, scenario):
        for horizon in (1, 7, 30):
            p = HandcraftedRewardModel(GRID, horizon).predict(scenario, state_at(5.3, 3.0))
            assert p.svf.shape == (40, 40)
            assert p.svf.min() >= 0
            assert p.svf.sum() == pytest.approx(horizon + 1, rel=1e-9)

    def test_svf_starts_at_the_vessel_cell(self, scenario):
        p = HandcraftedRewardModel(GRID, 1).predict(scenario, state_at(5.3, 3.0))
        # One move: the start cell (20, 20) holds 1 + P(stay), its 8 neighbours the rest.
        assert p.svf[20, 20] >= 1.0
        assert p.svf[19:22, 19:22].sum() == pytest.approx(2.0)

    def test_svf_stays_near_the_vessel_in_the_dock(self, scenario):
        ii, jj = np.indices((40, 40))
        near = np.maximum(np.abs(ii - 20), np.abs(jj - 20)) <= 3
        horizon = 40
        # At the docking target the goal term pulls back and the piers push away: the
        # visitation stays around the vessel's cell (20, 20).
        docked = HandcraftedRewardModel(GRID, horizon).predict(scenario, state_at(5.3, 5.5))
        assert np.unravel_index(np.argmax(docked.svf), (40, 40)) == (20, 20)
        assert docked.svf[near].sum() / (horizon + 1) > 0.8
        # Flat reward from the same cell: a random walk, far more spread out.
        flat = HandcraftedRewardModel(GRID, horizon, weights=HandcraftedWeights(0.0, 0.0))
        walk = flat.predict(scenario, state_at(5.3, 5.5)).svf
        assert walk[near].sum() / (horizon + 1) < 0.65
        # In the waterway 4.5 m south of the target the mass heads north (rows > 20).
        away = HandcraftedRewardModel(GRID, horizon).predict(scenario, state_at(5.3, 1.0)).svf
        assert away[near].sum() / (horizon + 1) < 0.3
        assert (away * ii).sum() / away.sum() > 25


# ---------------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def train_features(scenario):
    states = [state_at(5.3, 3.0, 1.2, 0.2, 0.01, 0.05), state_at(3.0, 1.0, 0.3, 0.1, 0.0, -0.1)]
    states.append(state_at(5.3, 5.4, 1.57, 0.02, 0.0, 0.0))
    hist = np.array([[4.8, 2.0], [5.3, 3.0]])
    return np.stack([feature_maps(scenario, s, hist, GRID) for s in states])


@pytest.fixture(scope="module")
def learned(train_features):
    torch.manual_seed(0)
    net = build_network(SMALL_NET)
    norm = FeatureNormaliser.fit(train_features)
    return LearnedRewardModel(net, norm, GRID, horizon=25, discount=0.95, info={"note": "t"})


@pytest.fixture
def ckpt(tmp_path, learned):
    path = tmp_path / "model.pt"
    save_checkpoint(path, learned)
    return path


def _payload(path):
    return torch.load(path, map_location="cpu", weights_only=True)


@contextlib.contextmanager
def _raises_naming(path):
    """ConfigurationError naming ``path`` in one line, without terminal escape codes (torch's
    own text for a bad file runs over many lines with ANSI colour codes)."""
    with pytest.raises(ConfigurationError, match=re.escape(str(path))) as info:
        yield info
    message = str(info.value)
    assert "\n" not in message and "\x1b" not in message, message


class TestCheckpointRoundTrip:
    def test_round_trip_gives_identical_rewards(self, ckpt, learned, train_features, scenario):
        loaded = load_model(ckpt)
        assert isinstance(loaded, LearnedRewardModel)
        assert loaded.grid == GRID and loaded.horizon == 25 and loaded.discount == 0.95
        assert loaded.normaliser == learned.normaliser
        assert loaded.network.config == learned.network.config
        assert loaded.info == {"note": "t"}
        with torch.no_grad():
            a = learned.reward_maps(train_features)
            b = loaded.reward_maps(train_features)
        assert a.shape == (3, 40, 40)
        assert torch.equal(a, b)
        st = state_at(4.0, 2.0, 0.5, 0.1)
        pa = learned.predict(scenario, st, with_svf=False)
        pb = loaded.predict(scenario, st, with_svf=False)
        np.testing.assert_array_equal(pa.reward, pb.reward)
        np.testing.assert_array_equal(pa.value, pb.value)

    def test_kinematic_frame_round_trips_and_reaches_the_rewards(
        self, tmp_path, learned, train_features
    ):
        goal = LearnedRewardModel(
            learned.network, learned.normaliser, GRID, 25, kinematic_frame="goal"
        )
        path = tmp_path / "goal.pt"
        save_checkpoint(path, goal)
        loaded = load_model(path)
        assert loaded.kinematic_frame == "goal"
        with torch.no_grad():
            a, b = goal.reward_maps(train_features), loaded.reward_maps(train_features)
            world = learned.reward_maps(train_features)
        assert torch.equal(a, b)
        assert not torch.equal(a, world)  # the network sees other velocity channels

    def test_checkpoint_without_kinematic_frame_is_world(self, tmp_path, ckpt, train_features):
        # Checkpoints written before the option (the shipped one) saw the raw world channels.
        payload = _payload(ckpt)
        del payload["kinematic_frame"]
        path = tmp_path / "old.pt"
        torch.save(payload, path)
        old = load_model(path)
        assert old.kinematic_frame == "world"
        with torch.no_grad():
            direct = old.network(torch.as_tensor(old.normaliser.apply(train_features)))
            np.testing.assert_array_equal(old.reward_maps(train_features).numpy(), direct.numpy())

    def test_shipped_model_loads_as_before(self, train_features):
        shipped = load_model(None)
        payload = torch.load(default_model_path(), map_location="cpu", weights_only=True)
        assert shipped.kinematic_frame == payload.get("kinematic_frame", "world")
        with torch.no_grad():
            x = torch.as_tensor(shipped.normaliser.apply(train_features))
            if shipped.kinematic_frame == "world":
                np.testing.assert_array_equal(
                    shipped.reward_maps(train_features).numpy(), shipped.network(x).numpy()
                )

    def test_unknown_kinematic_frame(self, learned):
        with pytest.raises(ConfigurationError, match="kinematic frame"):
            LearnedRewardModel(learned.network, learned.normaliser, GRID, 5, kinematic_frame="x")

    def test_network_is_in_eval_mode(self, ckpt):
        assert not load_model(ckpt).network.training

    def test_same_grid_is_accepted(self, ckpt):
        assert load_model(ckpt, grid=GridSpec()).grid == GRID

    def test_info_with_numpy_values_round_trips_as_plain_values(self, tmp_path, learned):
        m = LearnedRewardModel(
            learned.network,
            learned.normaliser,
            GRID,
            10,
            info={"best": np.float64(0.5), "step": np.int64(3), "pair": (1, 2), "h": [1.0]},
        )
        path = tmp_path / "info.pt"
        save_checkpoint(path, m)
        info = load_model(path).info
        assert info == {"best": 0.5, "step": 3, "pair": [1, 2], "h": [1.0]}

    def test_default_network_checkpoint_is_small(self, tmp_path, train_features):
        torch.manual_seed(0)
        net = build_network(NetworkConfig())
        m = LearnedRewardModel(net, FeatureNormaliser.fit(train_features), GRID, 60)
        path = tmp_path / "default.pt"
        save_checkpoint(path, m)
        assert path.stat().st_size < 5 * 1024 * 1024
        loaded = load_model(path)
        with torch.no_grad():
            assert torch.equal(m.reward_maps(train_features), loaded.reward_maps(train_features))

    def test_save_creates_parent_directories(self, tmp_path, learned):
        path = tmp_path / "a" / "b" / "m.pt"
        save_checkpoint(path, learned)
        assert path.is_file()
        load_model(str(path))  # str paths work too

    def test_save_leaves_no_temp_file(self, tmp_path, learned):
        save_checkpoint(tmp_path / "m.pt", learned)
        save_checkpoint(tmp_path / "m.pt", learned)  # overwrite in place
        assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]

    def test_failed_save_keeps_the_old_file_and_removes_the_temp(
        self, tmp_path, learned, monkeypatch
    ):
        path = tmp_path / "m.pt"
        save_checkpoint(path, learned)
        before = path.read_bytes()

        def fail(*args, **kwargs):
            raise OSError("disk full")

        monkeypatch.setattr(os, "replace", fail)  # wherever the atomic write lives
        with pytest.raises(OSError, match="disk full"):
            save_checkpoint(path, learned)
        assert path.read_bytes() == before
        assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pt"]
        monkeypatch.undo()
        load_model(path)


class TestCheckpointRejected:
    def test_missing_file(self, tmp_path):
        path = tmp_path / "nope.pt"
        with _raises_naming(path):
            load_model(path)

    def test_directory(self, tmp_path):
        with _raises_naming(tmp_path):
            load_model(tmp_path)

    def test_random_bytes(self, tmp_path):
        path = tmp_path / "junk.pt"
        path.write_bytes(np.random.default_rng(0).bytes(4096))
        with _raises_naming(path):
            load_model(path)

    def test_empty_file(self, tmp_path):
        path = tmp_path / "empty.pt"
        path.write_bytes(b"")
        with _raises_naming(path):
            load_model(path)

    def test_truncated_checkpoint(self, tmp_path, ckpt):
        path = tmp_path / "cut.pt"
        data = ckpt.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        with _raises_naming(path):
            load_model(path)

    @pytest.mark.parametrize("obj", [{"a": 1}, [1, 2, 3], torch.zeros(3)])
    def test_foreign_torch_file(self, tmp_path, obj):
        path = tmp_path / "foreign.pt"
        torch.save(obj, path)
        with _raises_naming(path):
            load_model(path)

    def test_wrong_format_tag(self, tmp_path, ckpt):
        payload = _payload(ckpt)
        payload["format"] = "someone-elses-model"
        path = tmp_path / "fmt.pt"
        torch.save(payload, path)
        with _raises_naming(path):
            load_model(path)

    @pytest.mark.parametrize("version", [CHECKPOINT_VERSION + 1, 0, "1", None])
    def test_wrong_version(self, tmp_path, ckpt, version):
        payload = _payload(ckpt)
        payload["version"] = version
        path = tmp_path / "ver.pt"
        torch.save(payload, path)
        with _raises_naming(path):
            load_model(path)

    @pytest.mark.parametrize(
        "channels",
        [list(reversed(CHANNEL_NAMES)), list(CHANNEL_NAMES[:-1]), [*CHANNEL_NAMES, "extra"]],
    )
    def test_mismatched_channels(self, tmp_path, ckpt, channels):
        payload = _payload(ckpt)
        payload["channels"] = channels
        path = tmp_path / "chan.pt"
        torch.save(payload, path)
        with _raises_naming(path):
            load_model(path)

    @pytest.mark.parametrize(
        "grid",
        [
            GridSpec(size=32),
            GridSpec(resolution=0.05),
            GridSpec(goal_scale=1.0),
            GridSpec(history_s=3.0),
            GridSpec(subsamples=3),
        ],
    )
    def test_caller_grid_differs(self, ckpt, grid):
        with _raises_naming(ckpt):
            load_model(ckpt, grid=grid)

    def test_weights_that_do_not_fit(self, tmp_path, ckpt):
        payload = _payload(ckpt)
        key = next(k for k, v in payload["state_dict"].items() if v.ndim == 4)
        payload["state_dict"][key] = torch.zeros(3, 3, 3, 3)
        path = tmp_path / "weights.pt"
        torch.save(payload, path)
        with _raises_naming(path):
            load_model(path)

    @pytest.mark.parametrize("field", ["state_dict", "normaliser", "grid"])
    def test_missing_field(self, tmp_path, ckpt, field):
        payload = _payload(ckpt)
        del payload[field]
        path = tmp_path / "partial.pt"
        torch.save(payload, path)
        with _raises_naming(path):
            load_model(path)

    def test_checkpoint_written_by_save_is_not_pickled_code(self, ckpt):
        # weights_only loading works on it: plain containers and tensors only.
        payload = _payload(ckpt)
        assert payload["version"] == CHECKPOINT_VERSION
        assert list(payload["channels"]) == list(CHANNEL_NAMES)
        assert os.path.getsize(ckpt) > 0
