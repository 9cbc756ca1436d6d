"""Tests of irl.mdp against independent dense references.

Two references live in this file and share no code with irl.mdp beyond ``transition_matrix``
and ``valid_action_mask`` (which are themselves checked against explicit coordinates):

* a dense numpy maximum causal entropy recursion written in the ``imitation`` library's time
  indexing (t = 0..H-1 with H = L + 1, Q[H-1] = r, Q[t] = r + g T @ V[t+1], loops over time,
  the occupancy recursion with time as the outer loop), using ``scipy.special.logsumexp``;
* brute-force enumeration of every path on a tiny grid, for gamma = 1, where the maximum
  entropy path distribution is P(c_0..c_L) ~ exp(sum_t r(c_t)).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from scipy.special import logsumexp

from irl import mdp

# --------------------------------------------------------------------------------------------
# Independent dense references
# --------------------------------------------------------------------------------------------


def ref_partition(trans: np.ndarray, mask: np.ndarray, r: np.ndarray, horizon_moves: int, g: float):
    """Dense MCE recursion, imitation-style time index t = 0..L (H = L + 1 steps).

    Returns V (H, S) and pi (H, S, A). V[H-1] = r: the last state takes no move (imitation
    uses logsumexp_a r there, which only differs by log(n_valid)); pi[H-1] is uniform over the
    valid actions.
    """
    n_steps = horizon_moves + 1
    n_s, n_a = mask.shape
    neg = np.where(mask, 0.0, -np.inf)
    q = np.zeros((n_steps, n_s, n_a))
    v = np.zeros((n_steps, n_s))
    q[n_steps - 1] = r[:, None] + neg
    v[n_steps - 1] = r
    for t in reversed(range(n_steps - 1)):
        q[t] = r[:, None] + g * (trans @ v[t + 1]) + neg
        v[t] = logsumexp(q[t], axis=1)
    pi = np.exp(q - v[:, :, None])
    pi[n_steps - 1] = mask / mask.sum(1, keepdims=True)
    return v, pi


def ref_occupancy(trans: np.ndarray, pi: np.ndarray, d0: np.ndarray, horizon_moves: int, g: float):
    """D[0] = d0, D[t+1] = sum_a (D[t] * pi[t, :, a]) @ T[:, a, :]; returns sum_t g^t D[t]."""
    d = np.zeros((horizon_moves + 1, d0.size))
    d[0] = d0
    for t in range(horizon_moves):
        for a in range(trans.shape[1]):
            d[t + 1] += (d[t] * pi[t, :, a]) @ trans[:, a, :]
    return (g ** np.arange(horizon_moves + 1))[:, None] * d


def random_chain(rng: np.random.Generator, h: int, w: int, n_moves: int, start=None) -> np.ndarray:
    """A random valid 8-neighbour chain of n_moves moves."""
    cur = np.array(start if start is not None else (rng.integers(h), rng.integers(w)))
    chain = [cur.copy()]
    for _ in range(n_moves):
        while True:
            di, dj = mdp.ACTIONS[rng.integers(mdp.N_ACTIONS)]
            ni, nj = cur[0] + di, cur[1] + dj
            if 0 <= ni < h and 0 <= nj < w:
                break
        cur = np.array([ni, nj])
        chain.append(cur.copy())
    return np.stack(chain)


GRIDS = [(3, 4), (5, 5)]
DISCOUNTS = [1.0, 0.9]

# --------------------------------------------------------------------------------------------
# Grid structure
# --------------------------------------------------------------------------------------------


def test_actions_constant():
    assert mdp.ACTIONS[mdp.STAY] == (0, 0)
    assert len(set(mdp.ACTIONS)) == 9
    assert set(mdp.ACTIONS) == {(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)}


@pytest.mark.parametrize("shape", [(1, 1), (3, 4), (4, 2)])
def test_transition_matrix_and_mask(shape):
    h, w = shape
    trans = mdp.transition_matrix(shape)
    mask = mdp.valid_action_mask(shape)
    assert trans.shape == (h * w, 9, h * w) and mask.shape == (h * w, 9)
    for i, j, a in itertools.product(range(h), range(w), range(9)):
        di, dj = mdp.ACTIONS[a]
        s = i * w + j
        on_grid = 0 <= i + di < h and 0 <= j + dj < w
        assert mask[s, a] == on_grid
        if on_grid:
            assert trans[s, a, (i + di) * w + (j + dj)] == 1.0 and trans[s, a].sum() == 1.0
        else:
            assert not trans[s, a].any()  # invalid move: a row of zeros


# --------------------------------------------------------------------------------------------
# Value iteration, policy and expected SVF against the dense reference
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", GRIDS)
@pytest.mark.parametrize("g", DISCOUNTS)
def test_value_policy_svf_match_dense_reference(shape, g):
    h, w = shape
    rng = np.random.default_rng(hash((shape, g)) % 2**32)
    trans = mdp.transition_matrix(shape)
    mask = mdp.valid_action_mask(shape)
    batch, k_max = 3, 7
    reward = torch.from_numpy(rng.normal(size=(batch, h, w)) * 2.0)
    values, log_pi = mdp.soft_value_iteration(reward, k_max, g)
    assert values.shape == (batch, k_max + 1, h, w)
    assert log_pi.shape == (batch, k_max + 1, 9, h, w)
    assert values.dtype == torch.float64 and not torch.isnan(log_pi).any()
    for b, n_moves in itertools.product(range(batch), [0, 1, 4, k_max]):
        r = reward[b].numpy().reshape(-1)
        v_ref, pi_ref = ref_partition(trans, mask, r, n_moves, g)
        for k in range(n_moves + 1):
            t = n_moves - k  # imitation time index of time-to-go k
            np.testing.assert_allclose(values[b, k].numpy().reshape(-1), v_ref[t], atol=1e-5)
            pi = log_pi[b, k].exp().numpy().reshape(9, -1).T  # (S, A)
            np.testing.assert_allclose(pi, pi_ref[t], atol=1e-5)
        start = (int(rng.integers(h)), int(rng.integers(w)))
        d0 = np.zeros(h * w)
        d0[start[0] * w + start[1]] = 1.0
        mu_ref = ref_occupancy(trans, pi_ref, d0, n_moves, g).sum(0)
        mu = mdp.expected_svf(log_pi[b : b + 1], torch.tensor([start]), torch.tensor([n_moves]), g)
        np.testing.assert_allclose(mu[0].numpy().reshape(-1), mu_ref, atol=1e-5)
        np.testing.assert_allclose(mu.sum().item(), sum(g**t for t in range(n_moves + 1)))


@pytest.mark.parametrize("g", DISCOUNTS)
def test_initial_distribution_matches_reference(g):
    h, w = 4, 3
    rng = np.random.default_rng(3)
    trans, mask = mdp.transition_matrix((h, w)), mdp.valid_action_mask((h, w))
    reward = torch.from_numpy(rng.normal(size=(2, h, w)))
    d0 = rng.random((2, h, w))
    d0 /= d0.sum((1, 2), keepdims=True)
    _, log_pi = mdp.soft_value_iteration(reward, 5, g)
    mu = mdp.expected_svf(log_pi, torch.from_numpy(d0), torch.tensor([5, 3]), g)
    for b, n_moves in enumerate([5, 3]):
        _, pi_ref = ref_partition(trans, mask, reward[b].numpy().reshape(-1), n_moves, g)
        mu_ref = ref_occupancy(trans, pi_ref, d0[b].reshape(-1), n_moves, g).sum(0)
        np.testing.assert_allclose(mu[b].numpy().reshape(-1), mu_ref, atol=1e-5)


def test_brute_force_path_distribution_gamma_one():
    """gamma = 1: the policy is the max-ent distribution over all L-move paths."""
    h, w, n_moves = 2, 3, 4
    rng = np.random.default_rng(7)
    r = rng.normal(size=(h, w)) * 1.5
    start = (1, 0)
    paths, log_weights = [], []
    for acts in itertools.product(range(9), repeat=n_moves):
        cells = [start]
        for a in acts:
            di, dj = mdp.ACTIONS[a]
            i, j = cells[-1][0] + di, cells[-1][1] + dj
            if not (0 <= i < h and 0 <= j < w):
                break
            cells.append((i, j))
        else:
            paths.append(cells)
            log_weights.append(sum(r[c] for c in cells))
    log_weights = np.array(log_weights)
    log_z = logsumexp(log_weights)
    prob = np.exp(log_weights - log_z)
    mu_bf = np.zeros((h, w))
    for p, cells in zip(prob, paths, strict=True):
        for c in cells:
            mu_bf[c] += p

    values, log_pi = mdp.soft_value_iteration(torch.from_numpy(r)[None], n_moves, 1.0)
    assert values[0, n_moves][start].item() == pytest.approx(log_z, abs=1e-9)
    mu = mdp.expected_svf(log_pi, torch.tensor([start]), n_moves)
    np.testing.assert_allclose(mu[0].numpy(), mu_bf, atol=1e-9)
    # Log-likelihood of a few paths = their log-probability under the path distribution.
    pick = rng.choice(len(paths), size=5, replace=False)
    chains = torch.tensor([paths[i] for i in pick])
    ll = mdp.demo_log_likelihood(log_pi.expand(5, -1, -1, -1, -1), chains)
    np.testing.assert_allclose(ll.numpy(), log_weights[pick] - log_z, atol=1e-9)


@pytest.mark.parametrize("g", DISCOUNTS)
def test_variable_horizons_match_per_sample(g):
    h, w = 5, 5
    rng = np.random.default_rng(11)
    batch = 5
    horizons = torch.tensor([0, 3, 8, 1, 6])
    reward = torch.from_numpy(rng.normal(size=(batch, h, w)))
    starts = torch.from_numpy(rng.integers(0, 5, size=(batch, 2)))
    _, log_pi = mdp.soft_value_iteration(reward, int(horizons.max()), g)
    mu = mdp.expected_svf(log_pi, starts, horizons, g)
    for b in range(batch):
        _, lp_b = mdp.soft_value_iteration(reward[b : b + 1], int(horizons[b]), g)
        mu_b = mdp.expected_svf(lp_b, starts[b : b + 1], horizons[b : b + 1], g)
        torch.testing.assert_close(mu[b], mu_b[0], atol=1e-12, rtol=0)
        total = sum(g**t for t in range(int(horizons[b]) + 1))
        assert mu[b].sum().item() == pytest.approx(total, abs=1e-10)


@pytest.mark.parametrize("g", DISCOUNTS)
def test_value_gradient_is_expected_svf(g):
    """dV_L(c_0)/dr = E[mu]: the SVF is the exact gradient of the soft value (any gamma)."""
    rng = np.random.default_rng(5)
    reward = torch.tensor(rng.normal(size=(3, 4, 5)), requires_grad=True)
    horizons = torch.tensor([6, 2, 4])
    starts = torch.tensor([[0, 0], [2, 3], [3, 4]])
    values, log_pi = mdp.soft_value_iteration(reward, 6, g)
    values[torch.arange(3), horizons, starts[:, 0], starts[:, 1]].sum().backward()
    with torch.no_grad():
        mu = mdp.expected_svf(log_pi, starts, horizons, g)
    torch.testing.assert_close(reward.grad, mu, atol=1e-10, rtol=0)


def test_demo_nll_gradient_is_svf_difference():
    """gamma = 1: d(-log-likelihood)/dr = -(mu_D - E[mu]), the MEDIRL gradient."""
    rng = np.random.default_rng(2)
    h, w = 4, 4
    chains = [random_chain(rng, h, w, n) for n in (5, 2, 0)]
    paths, lengths = mdp.pad_paths(chains)
    reward = torch.tensor(rng.normal(size=(3, h, w)), requires_grad=True)
    _, log_pi = mdp.soft_value_iteration(reward, 5)
    (-mdp.demo_log_likelihood(log_pi, paths, lengths).sum()).backward()
    with torch.no_grad():
        mu_e = mdp.expected_svf(log_pi, paths[:, 0], lengths)
    mu_d = mdp.demo_svf(paths, (h, w), lengths=lengths, dtype=torch.float64)
    torch.testing.assert_close(reward.grad, -(mu_d - mu_e), atol=1e-10, rtol=0)


def test_float32_default_no_nan_and_finite_gradients():
    # Seeded: an unseeded draw made this test depend on which tests ran before it.
    gen = torch.Generator().manual_seed(7)
    reward = torch.randn(2, 6, 7, generator=gen, requires_grad=True)
    values, log_pi = mdp.soft_value_iteration(reward, 10)
    assert values.dtype == torch.float32 and log_pi.dtype == torch.float32
    assert not torch.isnan(log_pi).any() and torch.isfinite(values).all()
    torch.testing.assert_close(log_pi.exp().sum(2), torch.ones(2, 11, 6, 7))
    weights = torch.randn(log_pi.shape, generator=gen)
    (values[:, -1].sum() + log_pi.exp().mul(weights).sum()).backward()
    assert torch.isfinite(reward.grad).all()
    mu = mdp.expected_svf(log_pi.detach(), torch.tensor([[0, 0], [5, 6]]), 10)
    assert mu.dtype == torch.float32
    # 11 steps of float32 sums over 42 cells: round-off of a few 1e-6 relative.
    torch.testing.assert_close(mu.sum((1, 2)), torch.full((2,), 11.0), rtol=1e-5, atol=0)


# --------------------------------------------------------------------------------------------
# Behaviour
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("start", [(2, 3), (0, 0), (4, 6)])
def test_docked_vessel_stays(start):
    reward = torch.full((1, 5, 7), -10.0, dtype=torch.float64)
    reward[0, start[0], start[1]] = 0.0
    n_moves = 12
    _, log_pi = mdp.soft_value_iteration(reward, n_moves)
    mu = mdp.expected_svf(log_pi, torch.tensor([start]), n_moves)
    assert mu[0][start].item() > 0.99 * (n_moves + 1)


@pytest.mark.parametrize("shape", [(3, 4), (1, 5), (6, 1)])
def test_off_grid_moves_have_zero_probability(shape):
    h, w = shape
    _, log_pi = mdp.soft_value_iteration(torch.randn(2, h, w, dtype=torch.float64) * 5, 6, 0.9)
    pi = log_pi.exp()
    mask = torch.from_numpy(mdp.valid_action_mask(shape)).T.reshape(9, h, w)
    assert torch.all(pi[:, :, ~mask] == 0.0)
    assert torch.all(torch.isneginf(log_pi[:, :, ~mask]))
    for i, j in [(0, 0), (0, w - 1), (h - 1, 0), (h - 1, w - 1)]:
        for a, (di, dj) in enumerate(mdp.ACTIONS):
            if not (0 <= i + di < h and 0 <= j + dj < w):
                assert torch.all(pi[:, :, a, i, j] == 0.0)
    # Uniform last-step policy over the valid actions only.
    torch.testing.assert_close(pi[:, 0], (mask / mask.sum(0)).expand(2, -1, -1, -1).double())


# --------------------------------------------------------------------------------------------
# Demonstrations
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("g", DISCOUNTS)
def test_demo_svf_normalisation_and_forms(g):
    rng = np.random.default_rng(4)
    h, w = 5, 5
    chains = [random_chain(rng, h, w, n) for n in (7, 0, 3)]
    mu_list = mdp.demo_svf(chains, (h, w), g, dtype=torch.float64)
    paths, lengths = mdp.pad_paths(chains)
    assert paths.shape == (3, 8, 2) and lengths.tolist() == [7, 0, 3]
    torch.testing.assert_close(mdp.demo_svf(paths, (h, w), g, lengths, torch.float64), mu_list)
    for b, chain in enumerate(chains):
        ref = np.zeros((h, w))
        for t, (i, j) in enumerate(chain):
            ref[i, j] += g**t
        np.testing.assert_allclose(mu_list[b].numpy(), ref, atol=1e-12)
        assert mu_list[b].sum().item() == pytest.approx(sum(g**t for t in range(len(chain))))
    # Same normalisation as the expected SVF of the same horizons and starts.
    _, log_pi = mdp.soft_value_iteration(torch.randn(3, h, w, dtype=torch.float64), 7, g)
    mu_e = mdp.expected_svf(log_pi, paths[:, 0], lengths, g)
    torch.testing.assert_close(mu_e.sum((1, 2)), mu_list.sum((1, 2)))
    # Padding past a chain's end is ignored, whatever it holds.
    garbage = paths.clone()
    garbage[1, 1:] = -7
    torch.testing.assert_close(mdp.demo_svf(garbage, (h, w), g, lengths, torch.float64), mu_list)


@pytest.mark.parametrize("g", DISCOUNTS)
def test_demo_log_likelihood_matches_dense_reference(g):
    rng = np.random.default_rng(9)
    h, w = 3, 4
    trans, mask = mdp.transition_matrix((h, w)), mdp.valid_action_mask((h, w))
    lengths = [6, 1, 0, 4]
    chains = [random_chain(rng, h, w, n) for n in lengths]
    reward = torch.from_numpy(rng.normal(size=(4, h, w)) * 2)
    _, log_pi = mdp.soft_value_iteration(reward, 6, g)
    ll = mdp.demo_log_likelihood(log_pi, chains)
    paths, lens = mdp.pad_paths(chains)
    torch.testing.assert_close(mdp.demo_log_likelihood(log_pi, paths, lens), ll)
    for b, chain in enumerate(chains):
        n_moves = len(chain) - 1
        _, pi_ref = ref_partition(trans, mask, reward[b].numpy().reshape(-1), n_moves, g)
        ref = 0.0
        for t in range(n_moves):
            s = chain[t, 0] * w + chain[t, 1]
            s_next = chain[t + 1, 0] * w + chain[t + 1, 1]
            a = int(np.flatnonzero(trans[s, :, s_next])[0])
            ref += np.log(pi_ref[t, s, a])
        assert ll[b].item() == pytest.approx(ref, abs=1e-8)
    actions, _ = mdp.demo_actions(chains, (h, w))
    for t in range(lengths[0]):
        di, dj = mdp.ACTIONS[int(actions[0, t])]
        assert (chains[0][t + 1] - chains[0][t]).tolist() == [di, dj]


def test_invalid_demo_chains_raise():
    ok = np.array([[0, 0], [1, 1], [1, 1], [2, 1]])
    jump = np.array([[0, 0], [1, 1], [3, 1]])
    with pytest.raises(ValueError, match=r"sample 1, step 1.*8-neighbour"):
        mdp.demo_svf([ok, jump], (5, 5))
    with pytest.raises(ValueError, match=r"sample 0, step 2.*outside"):
        mdp.demo_svf([np.array([[0, 0], [0, 1], [0, 2]])], (5, 2))
    with pytest.raises(ValueError, match="sample 1"):
        mdp.demo_log_likelihood(torch.zeros(2, 4, 9, 5, 5), [ok, jump])
    with pytest.raises(ValueError, match="length of sample 0"):
        mdp.demo_svf(torch.zeros(1, 3, 2, dtype=torch.long), (5, 5), lengths=torch.tensor([3]))
    with pytest.raises(ValueError, match="integer"):
        mdp.demo_svf([np.zeros((3, 2))], (5, 5))


def test_bad_arguments_raise():
    _, log_pi = mdp.soft_value_iteration(torch.zeros(2, 3, 3), 4)
    with pytest.raises(ValueError, match="horizon of sample 1 is 5"):
        mdp.expected_svf(log_pi, torch.zeros(2, 2, dtype=torch.long), torch.tensor([1, 5]))
    with pytest.raises(ValueError, match="outside"):
        mdp.expected_svf(log_pi, torch.tensor([[0, 0], [3, 0]]), 2)
    with pytest.raises(ValueError, match="discount"):
        mdp.soft_value_iteration(torch.zeros(1, 3, 3), 2, 0.0)
    with pytest.raises(ValueError, match="NaN"):
        mdp.soft_value_iteration(torch.full((1, 3, 3), float("nan")), 2)
    with pytest.raises(ValueError, match="sum to 1"):
        mdp.expected_svf(log_pi, torch.ones(2, 3, 3), 2)


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------


def test_sample_rollouts_valid_and_match_expected_svf():
    h, w = 3, 4
    rng = np.random.default_rng(1)
    reward = torch.from_numpy(rng.normal(size=(2, h, w)))
    horizons = torch.tensor([5, 2])
    starts = torch.tensor([[0, 0], [1, 2]])
    _, log_pi = mdp.soft_value_iteration(reward, 5, 0.9)
    n = 20000
    roll = mdp.sample_rollouts(log_pi, starts, horizons, n, torch.Generator().manual_seed(0))
    assert roll.shape == (2, n, 6, 2) and roll.dtype == torch.long
    assert torch.equal(roll[:, :, 0], starts[:, None].expand(2, n, 2))
    assert (roll[..., 0] >= 0).all() and (roll[..., 0] < h).all()
    assert (roll[..., 1] >= 0).all() and (roll[..., 1] < w).all()
    assert (roll.diff(dim=2).abs().amax(-1) <= 1).all()
    assert (roll[1, :, 2:] == roll[1, :, 2:3]).all()  # finished chains repeat their last cell
    again = mdp.sample_rollouts(log_pi, starts, horizons, n, torch.Generator().manual_seed(0))
    assert torch.equal(roll, again)
    # Empirical (undiscounted) visitation vs the expected SVF with gamma = 1 of the same policy.
    mu = mdp.expected_svf(log_pi, starts, horizons, 1.0)
    for b, n_moves in enumerate(horizons.tolist()):
        cells = roll[b, :, : n_moves + 1].reshape(-1, 2)
        emp = torch.zeros(h * w, dtype=torch.float64)
        emp.scatter_add_(0, cells[:, 0] * w + cells[:, 1], torch.ones(len(cells), dtype=emp.dtype))
        torch.testing.assert_close(emp.view(h, w) / n, mu[b], atol=0.05, rtol=0)


def test_sample_rollouts_from_distribution():
    h, w = 3, 3
    d0 = torch.zeros(1, h, w, dtype=torch.float64)
    d0[0, 0, 0], d0[0, 2, 2] = 0.25, 0.75
    _, log_pi = mdp.soft_value_iteration(torch.zeros(1, h, w, dtype=torch.float64), 3)
    roll = mdp.sample_rollouts(log_pi, d0, 3, 4000, torch.Generator().manual_seed(1))
    first = roll[0, :, 0]
    share = (first == torch.tensor([2, 2])).all(-1).double().mean().item()
    assert ((first == torch.tensor([0, 0])).all(-1) | (first == torch.tensor([2, 2])).all(-1)).all()
    assert share == pytest.approx(0.75, abs=0.03)


def test_autograd_paths_match_no_grad_paths_and_gradcheck():
    rng = np.random.default_rng(12)
    reward = torch.tensor(rng.normal(size=(2, 3, 4)))
    starts, horizons = torch.tensor([[0, 0], [2, 1]]), torch.tensor([4, 2])
    with torch.no_grad():
        v_ng, lp_ng = mdp.soft_value_iteration(reward, 4, 0.9)
        mu_ng = mdp.expected_svf(lp_ng, starts, horizons, 0.9)
    leaf = reward.clone().requires_grad_()
    v_g, lp_g = mdp.soft_value_iteration(leaf, 4, 0.9)
    mu_g = mdp.expected_svf(lp_g, starts, horizons, 0.9)
    assert mu_g.requires_grad
    torch.testing.assert_close(v_g.detach(), v_ng, atol=0, rtol=0)
    torch.testing.assert_close(lp_g.detach(), lp_ng, atol=0, rtol=0)
    torch.testing.assert_close(mu_g.detach(), mu_ng, atol=1e-14, rtol=0)

    def svf_of(r):
        return mdp.expected_svf(mdp.soft_value_iteration(r, 4, 0.9)[1], starts, horizons, 0.9)

    assert torch.autograd.gradcheck(svf_of, (leaf,))


# --------------------------------------------------------------------------------------------
# soft_value_last: V_K alone, numpy, float64 and float32
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", GRIDS)
@pytest.mark.parametrize("g", DISCOUNTS)
def test_soft_value_last_matches_dense_reference(shape, g):
    h, w = shape
    rng = np.random.default_rng(h * w)
    r = rng.normal(size=shape)
    v_ref, _ = ref_partition(
        mdp.transition_matrix(shape), mdp.valid_action_mask(shape), r.ravel(), 6, g
    )
    # The reference's time index t = 0 is 6 moves to go.
    np.testing.assert_allclose(mdp.soft_value_last(r, 6, g), v_ref[0].reshape(h, w), rtol=1e-12)
    np.testing.assert_allclose(mdp.soft_value_last(r, 0, g), r, rtol=1e-12)


@pytest.mark.parametrize(("horizon", "discount"), [(1, 1.0), (60, 1.0), (25, 0.9)])
def test_soft_value_last_matches_soft_value_iteration(horizon, discount):
    rng = np.random.default_rng(horizon)
    reward = rng.normal(size=(3, 40, 40)) * 1.5 - 2.0
    ref = mdp.soft_value_iteration(torch.tensor(reward), horizon, discount)[0][:, horizon]
    got = mdp.soft_value_last(reward, horizon, discount)
    assert got.dtype == np.float64 and got.shape == (3, 40, 40)
    np.testing.assert_allclose(got, ref.numpy(), rtol=1e-11, atol=1e-10)
    # A stack is the maps one by one (each map has its own scale).
    np.testing.assert_allclose(got[1], mdp.soft_value_last(reward[1], horizon, discount), rtol=0)
    rect = reward[0, :7, :11]
    ref = mdp.soft_value_iteration(torch.tensor(rect)[None], horizon, discount)[0][0, horizon]
    np.testing.assert_allclose(
        mdp.soft_value_last(rect, horizon, discount), ref.numpy(), rtol=1e-11
    )


@pytest.mark.parametrize(
    ("scale", "offset", "horizon", "discount"),
    [
        (1.5, -2.0, 60, 1.0),  # the NMPC's case
        (0.3, 60.0, 200, 1.0),  # V ~ 1e4: exp(V) overflows either precision without the rescale
        (0.3, -80.0, 200, 0.95),  # exp(r) alone underflows float32
    ],
)
def test_soft_value_last_float32_equals_float64(scale, offset, horizon, discount):
    rng = np.random.default_rng(7)
    reward = rng.normal(size=(40, 40)) * scale + offset
    v64 = mdp.soft_value_last(reward, horizon, discount)
    v32 = mdp.soft_value_last(reward.astype(np.float32), horizon, discount)
    assert v32.dtype == np.float32 and np.all(np.isfinite(v32))
    # float32 resolves ~1e-7 of the value; slack for K backups of rounding. (The maps'
    # values all lie within 87 nats of their best cell, float32's range below the floor.)
    assert np.ptp(v64) < 80
    np.testing.assert_allclose(v32, v64, rtol=1e-6, atol=1e-6 * np.abs(v64).max())
    ref = mdp.soft_value_iteration(torch.tensor(reward)[None], horizon, discount)[0][0, horizon]
    np.testing.assert_allclose(v64, ref.numpy(), rtol=1e-11)


def test_soft_value_last_floor_spares_the_rest_of_the_map():
    # A wall of -1000 per move: its exact values are far below either floor; the result stays
    # finite and the cells away from the wall are exact in both precisions.
    harsh = np.zeros((20, 20))
    harsh[:, :5] = -1000.0
    ref = mdp.soft_value_iteration(torch.tensor(harsh)[None], 30)[0][0, 30].numpy()
    for dtype, rtol in ((np.float64, 1e-12), (np.float32, 1e-6)):
        v = mdp.soft_value_last(harsh.astype(dtype), 30)
        assert v.dtype == dtype and np.all(np.isfinite(v))
        np.testing.assert_allclose(v[:, 6:], ref[:, 6:], rtol=rtol, atol=1e-5)
        assert np.all(v[:, :5] < v[:, 6:].min() - 80)  # floored cells stay far below


def test_soft_value_last_rejects_bad_input():
    with pytest.raises(ValueError, match="finite"):
        mdp.soft_value_last(np.array([[0.0, np.nan]]), 2)
    with pytest.raises(ValueError, match="shape"):
        mdp.soft_value_last(np.zeros(4), 2)
    with pytest.raises(ValueError, match="horizon"):
        mdp.soft_value_last(np.zeros((3, 3)), -1)
    with pytest.raises(ValueError, match="discount"):
        mdp.soft_value_last(np.zeros((3, 3)), 2, 1.5)


# --------------------------------------------------------------------------------------------
# The exp-space training path against the dense reference and the logsumexp implementation
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", GRIDS)
@pytest.mark.parametrize("g", DISCOUNTS)
def test_exp_space_values_and_svf_match_dense_reference(shape, g):
    h, w = shape
    rng = np.random.default_rng(17)
    trans, mask = mdp.transition_matrix(shape), mdp.valid_action_mask(shape)
    reward = torch.from_numpy(rng.normal(size=(3, h, w)) * 2.0)
    ev = mdp.soft_values_exp(reward, 7, g)
    values = ev.values()
    for b, n_moves in itertools.product(range(3), [0, 1, 4, 7]):
        v_ref, pi_ref = ref_partition(trans, mask, reward[b].numpy().reshape(-1), n_moves, g)
        for k in range(n_moves + 1):
            np.testing.assert_allclose(
                values[b, k].numpy().reshape(-1), v_ref[n_moves - k], atol=1e-9
            )
        start = (int(rng.integers(h)), int(rng.integers(w)))
        d0 = np.zeros(h * w)
        d0[start[0] * w + start[1]] = 1.0
        mu_ref = ref_occupancy(trans, pi_ref, d0, n_moves, g).sum(0)
        one = mdp.ExpValues(
            ev.z[b : b + 1], ev.log_scale[b : b + 1], ev.step_max[b : b + 1], ev.e[b : b + 1], g
        )
        mu = mdp.expected_svf_exp(one, torch.tensor([start]), torch.tensor([n_moves]))
        np.testing.assert_allclose(mu[0].numpy().reshape(-1), mu_ref, atol=1e-9)


@pytest.mark.parametrize("g", DISCOUNTS)
@pytest.mark.parametrize("scale", [1.0, 5.0])
def test_exp_space_training_quantities_match_logsumexp(g, scale):
    # The training batch shape: 40 x 40, horizons 0..60 in one batch, rewards whose value maps
    # span about 470 nats at scale 5 (more than float32 exp space could hold, less than the
    # 690 of float64).
    rng = np.random.default_rng(5)
    reward = torch.from_numpy(rng.normal(size=(6, 40, 40)) * scale)
    hor = torch.tensor([60, 45, 30, 1, 0, 17])
    start = torch.from_numpy(rng.integers(0, 40, (6, 2)))
    values, log_pi = mdp.soft_value_iteration(reward, 60, g)
    ev = mdp.soft_values_exp(reward.float(), 60, g)
    if g == 1.0 and scale > 1:
        assert float(values[:, 60].amax() - values[:, 60].amin()) > 200
    mu_ref = mdp.expected_svf(log_pi, start, hor, g)
    # float32 rewards in, float64 inside: the reward's own rounding (1e-7 relative) is all.
    np.testing.assert_allclose(ev.values().numpy(), values.numpy(), rtol=1e-6, atol=1e-4 * scale)
    np.testing.assert_allclose(
        mdp.expected_svf_exp(ev, start, hor).numpy(), mu_ref.numpy(), atol=1e-4
    )
    paths = mdp.sample_rollouts(log_pi, start, hor, 1, torch.Generator().manual_seed(0))[:, 0]
    ll_ref = mdp.demo_log_likelihood(log_pi, paths, hor)
    ll = mdp.demo_log_likelihood_exp(ev, reward.float(), paths, hor)
    np.testing.assert_allclose(ll.numpy(), ll_ref.numpy(), rtol=1e-5, atol=1e-3 * scale)


def test_exp_space_svf_from_a_distribution_keeps_its_mass():
    rng = np.random.default_rng(2)
    reward = torch.from_numpy(rng.normal(size=(2, 6, 5)))
    d0 = torch.from_numpy(rng.random((2, 6, 5)))
    d0 /= d0.sum((1, 2), keepdim=True)
    ev = mdp.soft_values_exp(reward, 9, 1.0)
    mu = mdp.expected_svf_exp(ev, d0, torch.tensor([9, 4]))
    _, log_pi = mdp.soft_value_iteration(reward, 9, 1.0)
    torch.testing.assert_close(mu, mdp.expected_svf(log_pi, d0, torch.tensor([9, 4])))
    np.testing.assert_allclose(mu.sum((1, 2)).numpy(), [10.0, 5.0])
