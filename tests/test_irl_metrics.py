"""Tests of irl.metrics against scipy's directed Hausdorff distance and a plain numpy MHD.

References: ``hausdorff(a, b) = max(h(a, b), h(b, a))`` with ``h`` from
``scipy.spatial.distance.directed_hausdorff``; the modified Hausdorff distance (Dubuisson and
Jain 1994) of point SETS, ``max(mean_{p in A} min_{q in B} |p - q|, mean_{q in B} min_{p in A}
|p - q|)``, written below with numpy over the distinct points of each set.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from scipy.spatial.distance import directed_hausdorff

from asv.errors import ConfigurationError
from irl.metrics import hausdorff, modified_hausdorff, paired_difference

MHD_BUG = (
    "irl/metrics.py:47-55 (_mean_over_distinct): `tail` compares points[1:] with the last "
    "point, and the last point always equals itself, so the last point (with its padding) is "
    "always given weight 0: MHD averages over every point but the last. E.g. A = [(0,0), (1,0)], "
    "B = [(0,1)] gives 1.0 instead of (1 + sqrt 2) / 2. Fix: compare points[..., :-1, :] with "
    "points[..., -1:, :] (a point is padding when it AND its predecessor equal the last point)."
)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def ref_hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    return max(directed_hausdorff(a, b)[0], directed_hausdorff(b, a)[0])


def ref_mhd(a: np.ndarray, b: np.ndarray) -> float:
    a = np.unique(a, axis=0)
    b = np.unique(b, axis=0)
    d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    return max(d.min(axis=1).mean(), d.min(axis=0).mean())


def batched_ref(fn, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Apply a (N, 2) x (M, 2) reference over broadcast batch dimensions."""
    batch = np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
    a = np.broadcast_to(a, batch + a.shape[-2:])
    b = np.broadcast_to(b, batch + b.shape[-2:])
    out = np.zeros(batch)
    for idx in itertools.product(*(range(n) for n in batch)):
        out[idx] = fn(a[idx], b[idx])
    return out


SHAPES = [
    ((5, 2), (7, 2)),
    ((1, 2), (4, 2)),
    ((3, 5, 2), (3, 8, 2)),
    ((2, 1, 6, 2), (2, 4, 6, 2)),  # (B, 1, L, 2) demo vs (B, n, L, 2) rollouts
    ((2, 4, 6, 2), (2, 1, 9, 2)),
    ((4, 3, 2), (3, 2)),  # batch against one set
]


def random_sets(shape_a, shape_b, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2, 2, shape_a), rng.uniform(-2, 2, shape_b)


@pytest.mark.parametrize(("shape_a", "shape_b"), SHAPES)
def test_hausdorff_against_scipy(shape_a, shape_b):
    a, b = random_sets(shape_a, shape_b, 0)
    got = hausdorff(torch.from_numpy(a), torch.from_numpy(b))
    ref = batched_ref(ref_hausdorff, a, b)
    assert got.shape == ref.shape and got.dtype == torch.float64
    np.testing.assert_allclose(got.numpy(), ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("shape_a", "shape_b"), SHAPES)
def test_modified_hausdorff_shape(shape_a, shape_b):
    a, b = random_sets(shape_a, shape_b, 1)
    got = modified_hausdorff(torch.from_numpy(a), torch.from_numpy(b))
    assert got.shape == np.broadcast_shapes(shape_a[:-2], shape_b[:-2])
    assert got.dtype == torch.float64


@pytest.mark.parametrize(("shape_a", "shape_b"), SHAPES)
def test_modified_hausdorff_against_numpy(shape_a, shape_b):
    a, b = random_sets(shape_a, shape_b, 1)
    got = modified_hausdorff(torch.from_numpy(a), torch.from_numpy(b))
    np.testing.assert_allclose(got.numpy(), batched_ref(ref_mhd, a, b), rtol=1e-12)


def test_modified_hausdorff_by_hand():
    a = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    b = torch.tensor([[0.0, 1.0]])
    # a -> b: 1 and sqrt 2, mean (1 + sqrt 2) / 2; b -> a: 1.
    assert float(modified_hausdorff(a, b)) == pytest.approx((1 + np.sqrt(2)) / 2)


def test_single_points():
    a = torch.tensor([[0.0, 0.0]])
    b = torch.tensor([[3.0, 4.0]])
    assert float(hausdorff(a, b)) == pytest.approx(5.0)
    assert float(modified_hausdorff(a, b)) == pytest.approx(5.0)


def pad(chain: torch.Tensor, length: int) -> torch.Tensor:
    return torch.cat([chain, chain[-1:].expand(length - len(chain), 2)])


def cells_chain(rng, n):
    """A chain of n distinct 8-neighbour cells (monotone, so it never revisits a cell)."""
    sign = rng.choice([-1, 1], size=2)
    steps = rng.integers(0, 2, size=(n - 1, 2))
    steps[np.all(steps == 0, axis=1)] = [1, 0]  # no stay moves
    return torch.from_numpy(np.concatenate([[[20, 20]], 20 + np.cumsum(steps * sign, 0)]))


def test_padding_changes_neither_distance():
    rng = np.random.default_rng(5)
    for _ in range(20):
        a = cells_chain(rng, int(rng.integers(2, 12))).to(torch.float64) * 0.1
        b = cells_chain(rng, int(rng.integers(2, 12))).to(torch.float64) * 0.1
        for la, lb in ((len(a) + 5, len(b)), (len(a), len(b) + 3), (30, 30)):
            pa, pb = pad(a, la), pad(b, lb)
            assert float(hausdorff(pa, pb)) == pytest.approx(float(hausdorff(a, b)), abs=1e-12)
            assert float(modified_hausdorff(pa, pb)) == pytest.approx(
                float(modified_hausdorff(a, b)), abs=1e-12
            )


def test_padding_in_a_batch_of_different_lengths():
    """Chains of different lengths padded together (as irl.train does) give each chain's own
    distances; the batch entries do not interact."""
    rng = np.random.default_rng(6)
    chains = [cells_chain(rng, n).to(torch.float64) for n in (3, 7, 12)]
    demo = cells_chain(rng, 9).to(torch.float64)
    batch = torch.stack([pad(c, 12) for c in chains])
    hd = hausdorff(batch, demo[None])
    mhd = modified_hausdorff(batch, demo[None])
    for n, c in enumerate(chains):
        assert float(hd[n]) == pytest.approx(float(hausdorff(c, demo)), abs=1e-12)
        assert float(mhd[n]) == pytest.approx(float(modified_hausdorff(c, demo)), abs=1e-12)


def test_padded_chains_against_numpy_sets():
    rng = np.random.default_rng(7)
    for _ in range(10):
        a = cells_chain(rng, int(rng.integers(2, 10))).to(torch.float64)
        b = cells_chain(rng, int(rng.integers(2, 10))).to(torch.float64)
        got = float(modified_hausdorff(pad(a, 15), pad(b, 12)))
        assert got == pytest.approx(ref_mhd(a.numpy(), b.numpy()), rel=1e-12)


def test_hausdorff_of_padded_chains_against_scipy():
    rng = np.random.default_rng(8)
    for _ in range(10):
        a = cells_chain(rng, int(rng.integers(2, 10))).to(torch.float64)
        b = cells_chain(rng, int(rng.integers(2, 10))).to(torch.float64)
        got = float(hausdorff(pad(a, 15), pad(b, 12)))
        assert got == pytest.approx(ref_hausdorff(a.numpy(), b.numpy()), rel=1e-12)


def test_identical_chains_give_zero():
    rng = np.random.default_rng(9)
    a = cells_chain(rng, 10).to(torch.float64) * 0.1
    assert float(hausdorff(a, a)) == 0.0
    assert float(modified_hausdorff(a, a)) == 0.0
    batch = torch.stack([a, a.flip(0)])  # same set, other order
    np.testing.assert_array_equal(hausdorff(batch, a[None]).numpy(), [0.0, 0.0])
    np.testing.assert_array_equal(modified_hausdorff(batch, a[None]).numpy(), [0.0, 0.0])


def test_integer_cells_are_accepted():
    a = torch.tensor([[0, 0], [0, 1], [0, 2]])
    b = torch.tensor([[3, 0], [3, 1], [3, 2]])
    assert float(hausdorff(a, b)) == pytest.approx(3.0)
    assert float(modified_hausdorff(a, b)) == pytest.approx(3.0)


@pytest.mark.parametrize("sep", [0.1, 0.35, 2.0])
def test_parallel_lines_give_their_separation(sep):
    x = torch.linspace(0.0, 3.0, 31, dtype=torch.float64)
    a = torch.stack([x, torch.zeros_like(x)], -1)
    b = torch.stack([x, torch.full_like(x, sep)], -1)
    assert float(hausdorff(a, b)) == pytest.approx(sep, rel=1e-12)
    assert float(modified_hausdorff(a, b)) == pytest.approx(sep, rel=1e-12)
    # A shorter parallel line: Hausdorff is set by the uncovered end of the longer one.
    c = b[:11]  # x in [0, 1]
    assert float(hausdorff(a, c)) == pytest.approx(np.hypot(2.0, sep), rel=1e-12)
    assert float(hausdorff(a, c)) == pytest.approx(ref_hausdorff(a.numpy(), c.numpy()))


def test_symmetric():
    a, b = random_sets((4, 6, 2), (4, 9, 2), 3)
    ta, tb = torch.from_numpy(a), torch.from_numpy(b)
    np.testing.assert_allclose(hausdorff(ta, tb).numpy(), hausdorff(tb, ta).numpy())
    np.testing.assert_allclose(
        modified_hausdorff(ta, tb).numpy(), modified_hausdorff(tb, ta).numpy()
    )


# ------------------------------------------------------------------ paired differences
def test_a_constant_difference_has_an_interval_of_zero_width():
    rng = np.random.default_rng(1)
    b = rng.normal(size=60)
    groups = np.repeat(np.arange(12), 5)
    mean, low, high = paired_difference(b + 0.25, b, groups)
    assert (mean, low, high) == pytest.approx((0.25, 0.25, 0.25))


def test_the_interval_resamples_groups_not_samples():
    # Differences constant within each of G groups of k samples, N(0, 1) between groups: the
    # pooled mean's standard error is 1 / sqrt(G), not 1 / sqrt(G k) as for independent samples,
    # so the 95 % interval is about +-1.96 / sqrt(G) wide around the mean.
    rng = np.random.default_rng(2)
    n_groups, k = 400, 5
    group_diff = rng.normal(size=n_groups)
    groups = np.repeat(np.arange(n_groups), k)
    a, b = np.repeat(group_diff, k), np.zeros(n_groups * k)
    mean, low, high = paired_difference(a, b, groups, n_boot=4000)
    assert mean == pytest.approx(group_diff.mean())
    half = 1.96 * group_diff.std() / np.sqrt(n_groups)
    assert (high - low) / 2 == pytest.approx(half, rel=0.1)
    assert low < mean < high


def test_the_group_labels_may_be_any_values_in_any_order():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=30), rng.normal(size=30)
    labels = np.repeat([7, 3, 11], 10)
    order = rng.permutation(30)
    first = paired_difference(a, b, labels)
    # A renaming of the groups changes neither the mean nor the groups that are resampled.
    renamed = paired_difference(a, b, np.repeat([0, 1, 2], 10))
    assert first[0] == pytest.approx(renamed[0])
    shuffled = paired_difference(a[order], b[order], labels[order])
    assert shuffled[0] == pytest.approx(first[0])


@pytest.mark.parametrize(
    ("a", "b", "groups", "message"),
    [
        (np.zeros(4), np.zeros(3), np.arange(4), "three"),
        (np.zeros(4), np.zeros(4), np.zeros(4), "two groups"),
        (np.array([0.0, np.nan]), np.zeros(2), np.arange(2), "non-finite"),
        (np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), "three"),
    ],
)
def test_bad_input_to_paired_difference_is_a_clear_error(a, b, groups, message):
    with pytest.raises(ConfigurationError, match=message):
        paired_difference(a, b, groups)
