"""Grid MDP of the vessel-centred map: soft value iteration and state visitation, batched.

This module holds pure array functions (no optimiser, no state), in the manner of the
``imitation`` library's ``mce_partition_fh`` / ``mce_occupancy_measures``; ``irl.train`` owns
the loops. Everything works on a batch of B reward maps at once in torch (CPU), with loops over
time only, never over cells or samples.

Grid and actions
----------------
* An ``H x W`` grid (default in the project: 40 x 40 cells of 0.1 m). A cell is ``(i, j)``:
  row ``i`` along the grid's y axis, column ``j`` along its x axis. The flattened state is
  ``s = i * W + j``.
* Nine deterministic actions, ``ACTIONS[a] = (di, dj)``: index 0 is *stay*, then the eight
  neighbours in row-major order. Action ``a`` moves ``(i, j)`` to ``(i + di, j + dj)``.
* **A move that would leave the grid is invalid**: it is masked with ``-inf`` in the
  log-sum-exp and the policy gives it probability exactly 0. There is no "bounce back" (as in
  Zhang et al., where off-edge moves stay put): demonstration chains end at the edge of the map
  (the vessel leaves the local window), so the agent never needs an off-grid move, and counting
  a bounce as extra *stay* probability would bias the edge cells. *Stay* is always valid, so
  every state has at least one valid action and no value is ``-inf``.
* ``transition_matrix`` gives the dense ``(S, A, S)`` matrix for small grids: an invalid
  ``(s, a)`` is a row of zeros, and ``valid_action_mask`` says which ``(s, a)`` are valid. The
  batched code uses the same mask, as an additive ``0 / -inf`` term on Q.

Conventions (maximum causal entropy, finite horizon)
----------------------------------------------------
* State-only reward ``r(s)``, received at the **current** state (never ``r(s')``).
* Finite horizon, soft (log-sum-exp) backups, never a hard max.
* Discount ``gamma`` in (0, 1]; default ``gamma = 1.0``. With a finite horizon and a stay action
  the undiscounted problem is well defined, and with ``gamma = 1`` the policy is exactly the
  maximum-entropy path distribution ``P(c_0..c_L) ~ exp(sum_t r(c_t))`` (Zhang et al. used 0.9,
  but with a hard max). Any ``gamma`` in (0, 1] is supported.
* Value iteration is indexed by **time-to-go** ``k`` so that one pass serves demonstrations of
  every length up to ``K = max_horizon``::

      V_0(s)    = r(s)                                   (last state: no move left)
      Q_k(s, a) = r(s) + gamma * V_{k-1}(s'(s, a))       valid a, k >= 1; -inf if invalid
      V_k(s)    = logsumexp_a Q_k(s, a)
      pi_k(a|s) = exp(Q_k(s, a) - V_k(s))                pi_0 uniform over the valid actions

  ``pi_0`` is never used to move (the last state of a chain takes no action); it is uniform by
  the ``imitation`` library's convention for its last step.
* A sample with horizon ``L`` (the number of moves, so ``L + 1`` states) uses ``pi_{L-t}`` at
  step ``t = 0..L-1``. Expected state visitation frequency (SVF)::

      D_0     = one-hot start cell (or a given initial distribution)
      D_{t+1} = sum_a D_t(s) pi_{L-t}(a|s), moved by a,      t = 0..L-1
      E[mu]   = sum_{t=0}^{L} gamma^t D_t                    (sums to L + 1 when gamma = 1)

  The demonstration SVF of a chain ``c_0..c_L`` is ``mu_D = sum_t gamma^t onehot(c_t)``,
  normalised the same way (same total ``sum_{t=0}^{L} gamma^t``).
* Mapping to ``imitation``'s ``mce_partition_fh`` for a horizon ``H = L + 1``: its time index
  is ``t = H - 1 - k``; its ``Q[H-1] = r`` and ``Q[t] = r + gamma * T @ V[t+1]`` are our
  ``Q_0`` and ``Q_k``, its ``D[0..L]`` are our ``D_0..D_L``. One deliberate difference: it sets
  ``V[H-1] = logsumexp_a r = r + log(A)``, whereas here ``V_0 = r``. With every action always
  valid the difference is a constant and the policies agree; with edge masking ``log(n_valid)``
  would vary by cell and make edge cells look worse, and it would add the entropy of a final
  move that is never taken. ``V_0 = r`` keeps the value equal to the log-partition function of
  the ``L + 1`` visited states whose visitation ``E[mu]`` counts.
* Consequence: ``V_L(c_0)`` is differentiable in ``r`` with ``dV_L(c_0)/dr = E[mu]`` for any
  gamma, and for ``gamma = 1`` the demonstration log-likelihood is
  ``sum_t log pi_{L-t}(a_t|c_t) = sum_t r(c_t) - V_L(c_0)``.

MEDIRL gradient
---------------
The MEDIRL loss (negative demonstration log-likelihood) has gradient ``-(mu_D - E[mu])`` with
respect to the reward map, so a trainer computes ``E[mu]`` under ``torch.no_grad()`` and calls
``reward.backward(-(mu_D - mu_E))``, which backpropagates into the reward network without
differentiating through value iteration.

Tensor layouts
--------------
* reward ``(B, H, W)``; values ``V`` ``(B, K + 1, H, W)``;
* ``log_pi`` ``(B, K + 1, A, H, W)``: the action axis before the spatial axes, so that every
  neighbour shift is a slice of a contiguous ``(H, W)`` plane and one time-to-go ``k`` of all
  samples is one gather. ``-inf`` for invalid actions, never NaN;
* cells ``(..., 2)`` long tensors of ``(row i, col j)``.

Everything is float32 by default and follows the reward's dtype (float64 works).

:func:`soft_value_last` is the one exception to "batched torch": the NMPC needs only ``V_K`` of
one map per control step, and computes it in numpy in exp space (two small matrix products per
backup), in float64 (or float32, for maps of a small value range).
"""

from __future__ import annotations

from irl.mdp.demonstrations import demo_actions, demo_log_likelihood, demo_svf, pad_paths
from irl.mdp.exp_space import ExpValues, demo_log_likelihood_exp, expected_svf_exp, soft_values_exp
from irl.mdp.grid import ACTIONS, N_ACTIONS, STAY, PathsLike, transition_matrix, valid_action_mask
from irl.mdp.sampling import sample_rollouts
from irl.mdp.svf import expected_svf
from irl.mdp.values import soft_value_iteration, soft_value_last

__all__ = [
    "ACTIONS",
    "N_ACTIONS",
    "STAY",
    "PathsLike",
    "valid_action_mask",
    "transition_matrix",
    "soft_value_iteration",
    "soft_value_last",
    "expected_svf",
    "ExpValues",
    "soft_values_exp",
    "expected_svf_exp",
    "demo_log_likelihood_exp",
    "pad_paths",
    "demo_svf",
    "demo_actions",
    "demo_log_likelihood",
    "sample_rollouts",
]
