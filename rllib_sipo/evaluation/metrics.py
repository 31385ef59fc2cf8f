"""Evaluation measures of policy diversity: state-based, action-based and population-level.

Pure numpy/scipy functions (no Ray, no torch), used by ``rllib-sipo evaluate``, the benchmarks and the
tests. They score finished policies from their rollouts; the training-time intrinsic rewards live in
:mod:`rllib_sipo.diversity`.

State-based measures (paper Sec. 4.2, Eq. 5, Table 2, App. B.5.3)
    :func:`state_l2`, :func:`state_emd`, :func:`rbf_mmd`, :func:`knn_state_entropy`.
Action-based measures (paper Eq. 10, App. B.5.1, B.5.2), the baselines Table 2 shows to fail
    :func:`action_kl`, :func:`action_jsd`, :func:`action_emd`, :func:`action_l2`.
Population diversity (paper App. B.2, Eq. 9)
    :func:`population_kernel_matrix`, :func:`population_diversity`.

Conventions: a set of states is a 2-D array ``(n_states, state_dim)``; a set of discrete action
distributions is a 2-D array ``(n_states, n_actions)`` whose rows are probability vectors, row ``s``
of two such arrays describing two policies at the *same* state. Every function checks its inputs and
raises ``ValueError`` with the value, the rule and the fix.
"""

from __future__ import annotations

import math
import warnings
from typing import Sequence

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist
from scipy.special import digamma, gammaln, logsumexp, rel_entr

__all__ = [
    "action_emd",
    "action_jsd",
    "action_kl",
    "action_l2",
    "knn_state_entropy",
    "population_diversity",
    "population_kernel_matrix",
    "rbf_mmd",
    "state_emd",
    "state_l2",
]

DEFAULT_KNN_K = 3
"""Neighbour order of :func:`knn_state_entropy` (Kraskov et al. 2004 use k = 3; larger k lowers the
variance and raises the bias)."""

EMD_MAX_ITERATIONS = 10**9
"""Pivot limit of the network simplex in :func:`state_emd`, far above POT's default of 1e5 so that large sets
are never cut short; were it reached, :func:`state_emd` raises instead of returning a non-optimal value."""

PROBABILITY_ATOL = 1e-6
"""Tolerance on ``sum_a p(a|s) = 1`` for action-distribution inputs."""


# --------------------------------------------------------------------------------------------------
# Input checks.
# --------------------------------------------------------------------------------------------------


def _states(fn: str, name: str, value) -> np.ndarray:
    """``value`` as a finite float64 ``(n_states, state_dim)`` array with ``n_states >= 1``."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] == 0 or array.shape[1] == 0:
        raise ValueError(
            f"{fn}: {name} has shape {array.shape}; rule: a set of states is a 2-D array of shape "
            f"(n_states, state_dim) with n_states >= 1 and state_dim >= 1; fix: reshape one state to "
            f"(1, state_dim) and a list of scalar features to (n_states, 1)."
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(
            f"{fn}: {name} contains NaN or inf; rule: states must be finite; fix: drop or repair those rows."
        )
    return array


def _same_dim(fn: str, a: np.ndarray, b: np.ndarray, names: tuple[str, str]) -> None:
    if a.shape[1] != b.shape[1]:
        raise ValueError(
            f"{fn}: {names[0]} has state_dim {a.shape[1]} and {names[1]} has state_dim "
            f"{b.shape[1]}; rule: both sets live in the same state space; fix: use the same "
            f"feature extraction for both."
        )


def _distributions(fn: str, name: str, value) -> np.ndarray:
    """``value`` as a float64 ``(n_states, n_actions)`` array of probability rows."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] == 0 or array.shape[1] == 0:
        raise ValueError(
            f"{fn}: {name} has shape {array.shape}; rule: action distributions are a 2-D array of shape "
            f"(n_states, n_actions), one probability vector per state; fix: stack pi(.|s) for every "
            f"state s into rows."
        )
    sums = array.sum(axis=1)
    if not (
        np.all(np.isfinite(array)) and np.all(array >= 0.0) and np.allclose(sums, 1.0, rtol=0.0, atol=PROBABILITY_ATOL)
    ):
        worst = int(np.argmax(np.abs(sums - 1.0))) if np.all(np.isfinite(sums)) else 0
        raise ValueError(
            f"{fn}: {name} is not a set of probability vectors (row {worst} sums to {sums[worst]!r}); "
            f"rule: entries >= 0 and every row sums to 1 (within {PROBABILITY_ATOL}); fix: pass "
            f"probabilities, e.g. softmax(logits), not logits or log-probabilities."
        )
    return array


def _same_shape(fn: str, a: np.ndarray, b: np.ndarray, names: tuple[str, str], what: str) -> None:
    if a.shape != b.shape:
        raise ValueError(
            f"{fn}: {names[0]} has shape {a.shape} and {names[1]} has shape {b.shape}; rule: "
            f"{what}; fix: evaluate both policies on the same states, in the same order."
        )


def _positive(fn: str, name: str, value) -> float:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float, np.number))
        or not np.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"{fn}: {name}={value!r}; rule: it must be a finite number > 0; fix: pass e.g. {name}=1.0.")
    return float(value)


# --------------------------------------------------------------------------------------------------
# State-based measures.
# --------------------------------------------------------------------------------------------------


def state_l2(traj_a, traj_b) -> float:
    """State L2 norm between two time-aligned trajectories (paper Table 2, App. B.5.3).

    ``D = || concat_h s_h^a - concat_h s_h^b ||_2 = sqrt(sum_h ||s_h^a - s_h^b||^2)``: the coordinates of
    each trajectory are concatenated into one embedding vector ("similar to action L2 norm, we
    concatenate the coordinates instead of actions") and the two embeddings are compared. Row ``h`` of
    each array is the state at timestep ``h``, so both trajectories must have the same length.
    """
    fn = "state_l2"
    a = _states(fn, "traj_a", traj_a)
    b = _states(fn, "traj_b", traj_b)
    _same_dim(fn, a, b, ("traj_a", "traj_b"))
    if a.shape[0] != b.shape[0]:
        raise ValueError(
            f"{fn}: traj_a has {a.shape[0]} states and traj_b has {b.shape[0]}; rule: the state L2 norm "
            f"compares time-aligned trajectories of equal length (App. B.5.3); fix: truncate both to "
            f"the shorter length, or use state_emd, which accepts sets of different sizes."
        )
    return float(np.linalg.norm(a - b))


def state_emd(states_a, states_b) -> float:
    """Exact earth mover's distance between two sets of states, Euclidean ground cost (App. B.5.3).

    Equal sizes (``n = m``), the paper's case: every state carries unit mass and the value is the
    minimum total cost ``min_gamma sum_ij gamma_ij ||a_i - b_j||_2`` over ``gamma >= 0`` with unit row and
    column sums. That is the App. B.5.3 linear program (there written on the stacked ``14 x 14`` cost
    matrix with marginals ``a = [1_7; 0_7]``, ``b = [0_7; 1_7]``, which reduces to this ``7 x 7``
    problem). Its polytope is the Birkhoff polytope, whose vertices are permutations, so the optimum is
    an assignment.

    Unequal sizes: unit masses cannot balance, so each side carries total mass ``min(n, m)``, spread
    uniformly (``min(n, m)/n`` per state of ``states_a``, ``min(n, m)/m`` per state of ``states_b``). This
    keeps the paper's unit-mass reading wherever it can: no state carries more than one unit, every state
    of the smaller set carries exactly one, and the result equals the unit-mass value when ``n = m``. In
    terms of the 1-Wasserstein distance between the two empirical distributions,
    ``state_emd = min(n, m) * W1``; divide by ``min(n, m)`` for a per-state (mean) cost.

    Both cases are one exact transport problem, solved by POT's network simplex (:func:`ot.emd2`,
    Bonneel et al. 2011) on the ``n x m`` cost matrix: ``800 x 850`` states in about 0.5 s where the
    general LP solver used before took 70 s, and faster than the Hungarian assignment at ``n = m``
    (``benchmarks/state_emd.py``). ``RuntimeError`` if the solver stops before optimality.
    """
    fn = "state_emd"
    a = _states(fn, "states_a", states_a)
    b = _states(fn, "states_b", states_b)
    _same_dim(fn, a, b, ("states_a", "states_b"))
    import ot  # POT loads its torch backend: only here, so the other measures stay light to import

    cost = cdist(a, b, metric="euclidean")
    n, m = cost.shape
    with warnings.catch_warnings():  # POT warns when it stops early; the error below says more
        warnings.simplefilter("ignore", UserWarning)
        w1, log = ot.emd2(np.full(n, 1.0 / n), np.full(m, 1.0 / m), cost, numItermax=EMD_MAX_ITERATIONS, log=True)
    if log["warning"] is not None:
        raise RuntimeError(
            f"{fn}: the network simplex did not reach the optimal transport of {n} x {m} states "
            f"({log['warning']}); rule: the value is exact or not returned; fix: subsample the states "
            f"(e.g. rllib-sipo evaluate --max-states) or raise rllib_sipo.evaluation.metrics.EMD_MAX_ITERATIONS."
        )
    return float(w1) * min(n, m)


def rbf_mmd(states_a, states_b, *, sigma2: float, unbiased: bool = False) -> float:
    """Squared maximum mean discrepancy with the RBF kernel ``k(x, y) = exp(-||x - y||^2 / (2 sigma2))``.

    The kernel is the one of the paper's RBF intrinsic reward (Eq. 7), with ``sigma2 = sigma^2``.
    Default: the biased (V-statistic) estimate ``mean K_aa + mean K_bb - 2 mean K_ab`` (Gretton et al.
    2012, Eq. 5), which is >= 0 and exactly 0 for identical sets. ``unbiased=True`` drops the diagonals
    of ``K_aa`` and ``K_bb`` (Gretton et al. 2012, Eq. 3): unbiased, but it can be negative and needs at
    least 2 states per set.
    """
    fn = "rbf_mmd"
    a = _states(fn, "states_a", states_a)
    b = _states(fn, "states_b", states_b)
    _same_dim(fn, a, b, ("states_a", "states_b"))
    sigma2 = _positive(fn, "sigma2", sigma2)

    def kernel(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.exp(-cdist(x, y, metric="sqeuclidean") / (2.0 * sigma2))

    k_aa, k_bb, k_ab = kernel(a, a), kernel(b, b), kernel(a, b)
    if not unbiased:
        return float(k_aa.mean() + k_bb.mean() - 2.0 * k_ab.mean())
    n, m = len(a), len(b)
    if n < 2 or m < 2:
        raise ValueError(
            f"{fn}: unbiased=True needs at least 2 states per set (got {n} and {m}); rule: "
            f"the unbiased estimate averages over pairs of distinct states; fix: pass more "
            f"states or use unbiased=False."
        )
    within_a = (k_aa.sum() - np.trace(k_aa)) / (n * (n - 1))
    within_b = (k_bb.sum() - np.trace(k_bb)) / (m * (m - 1))
    return float(within_a + within_b - 2.0 * k_ab.mean())


def knn_state_entropy(states, *, k: int = DEFAULT_KNN_K) -> float:
    """Kozachenko-Leonenko k-nearest-neighbour estimate of the differential entropy of the states (nats).

    ``H = psi(N) - psi(k) + log V_d + (d / N) sum_i log r_i``, with ``N`` states of dimension ``d``,
    ``r_i`` the Euclidean distance from state ``i`` to its ``k``-th nearest other state, ``V_d =
    pi^(d/2) / Gamma(d/2 + 1)`` the volume of the unit ``d``-ball and ``psi`` the digamma function
    (Kozachenko & Leonenko 1987; Kraskov et al. 2004, Eq. 20). Neighbours come from
    :class:`scipy.spatial.cKDTree`. The estimate assumes a continuous distribution: repeated states
    make some ``r_i = 0`` (entropy ``-inf``), which raises ``ValueError``.
    """
    fn = "knn_state_entropy"
    x = _states(fn, "states", states)
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"{fn}: k={k!r}; rule: k is an integer >= 1; fix: pass e.g. k={DEFAULT_KNN_K}.")
    n, d = x.shape
    if n <= k:
        raise ValueError(
            f"{fn}: {n} states with k={k}; rule: the estimator needs more than k states; "
            f"fix: pass at least k + 1 states or lower k."
        )
    distances, _ = cKDTree(x).query(x, k=k + 1)
    radii = distances[:, k]
    if np.any(radii <= 0.0):
        raise ValueError(
            f"{fn}: {int(np.sum(radii <= 0.0))} of {n} states have their k-th nearest neighbour at "
            f"distance 0 (k={k}); rule: the Kozachenko-Leonenko estimator needs distinct states (a "
            f"continuous distribution); fix: raise k above the largest number of copies of one state, or "
            f"deduplicate the states."
        )
    log_unit_ball = 0.5 * d * math.log(math.pi) - gammaln(0.5 * d + 1.0)
    return float(digamma(n) - digamma(k) + log_unit_ball + d * np.mean(np.log(radii)))


# --------------------------------------------------------------------------------------------------
# Action-based measures (the baselines of Table 2).
# --------------------------------------------------------------------------------------------------


def action_kl(p, q) -> float:
    """Mean over states of ``KL(p(.|s) || q(.|s)) = sum_a p(a|s) log(p(a|s) / q(a|s))`` (App. B.5.1, Eq. 10).

    ``p`` and ``q`` are ``(n_states, n_actions)`` action distributions of two policies on the same
    states, the rows being draws from the state proposal ``q(s)`` of Eq. 10 (repeat a row to weight it).
    The value is ``+inf`` as soon as ``p`` puts mass on an action that ``q`` gives probability 0 at
    some state, e.g. two deterministic policies that disagree anywhere (App. B.5.1).
    """
    fn = "action_kl"
    p = _distributions(fn, "p", p)
    q = _distributions(fn, "q", q)
    _same_shape(fn, p, q, ("p", "q"), "one action distribution per state for each policy")
    return float(rel_entr(p, q).sum(axis=1).mean())


def _trajectory_probs(fn: str, name: str, value) -> list[np.ndarray]:
    """A list of ``(T_k, 2)`` float64 arrays from one array or a sequence of arrays."""
    if isinstance(value, np.ndarray) and value.ndim != 3:
        value = [value]
    trajectories = [np.asarray(t, dtype=np.float64) for t in value]
    if not trajectories:
        raise ValueError(
            f"{fn}: {name} is empty; rule: at least one trajectory per policy; fix: roll the policy out at least once."
        )
    for k, t in enumerate(trajectories):
        if t.ndim != 2 or t.shape[0] == 0 or t.shape[1] != 2:
            raise ValueError(
                f"{fn}: {name}[{k}] has shape {t.shape}; rule: each trajectory is an array (T, 2) with "
                f"column 0 = pi_a(a_t|s_t) and column 1 = pi_b(a_t|s_t) for its taken actions a_t; fix: "
                f"np.stack([prob_under_a, prob_under_b], axis=1)."
            )
        if not (np.all(np.isfinite(t)) and np.all(t >= 0.0) and np.all(t <= 1.0 + PROBABILITY_ATOL)):
            raise ValueError(
                f"{fn}: {name}[{k}] holds values outside [0, 1]; rule: entries are "
                f"probabilities; fix: pass probabilities, not logits or log-probabilities."
            )
    return trajectories


def _local_log_probs(log_probs: np.ndarray, gamma: float) -> np.ndarray:
    """``log pi_hat(tau, t) = sum_t' gamma^|t - t'| log pi(a_t'|s_t')`` for every ``t`` (``0^0 = 1``)."""
    steps = np.arange(len(log_probs))
    weights = np.power(gamma, np.abs(steps[:, None] - steps[None, :]).astype(np.float64))
    weighted = np.multiply(weights, log_probs[None, :], out=np.zeros_like(weights), where=weights > 0.0)
    return weighted.sum(axis=1)


def action_jsd(trajectories_a, trajectories_b, *, gamma: float, base: float = math.e) -> float:
    """Generalized Jensen-Shannon divergence ``JSD_gamma`` of Lupu et al. (2021) for two policies.

    With ``pi_hat_gamma(tau, t) = prod_t' pi(a_t'|s_t')^(gamma^|t - t'|)`` (a local action kernel; the
    dynamics cancel in the ratio) and ``T`` the length of ``tau``::

        JSD_gamma = -1/2 sum_{i in {a, b}} E_{tau ~ pi_i} [ 1/T sum_t
                         log( (pi_hat_a(tau, t) + pi_hat_b(tau, t)) / (2 pi_hat_i(tau, t)) ) ].

    ``gamma = 1`` uses whole-trajectory probabilities (the ``JSD_1`` formula of App. B.5.1);
    ``gamma = 0`` uses the current action only and counts, in units of ``log 2``, how often the other
    policy would pick another action (``JSD_0``); any ``gamma`` in ``[0, 1]`` is accepted.

    Inputs: ``trajectories_a`` are rollouts of ``pi_a`` and ``trajectories_b`` rollouts of ``pi_b``, each
    one array or a sequence of arrays ``(T_k, 2)``: for the action ``a_t`` taken at step ``t``, column 0
    is ``pi_a(a_t|s_t)`` and column 1 is ``pi_b(a_t|s_t)`` (same column order for both lists). The
    expectation over ``tau ~ pi_i`` is the mean over the given rollouts; a deterministic policy needs
    just its one trajectory. ``base`` sets the log unit: ``e`` (nats, default) or 2 (bits, where a
    deterministic disagreement costs 1 and ``JSD_0`` is the fraction of disagreeing steps).
    """
    fn = "action_jsd"
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float, np.number)) or not 0.0 <= gamma <= 1.0:
        raise ValueError(
            f"{fn}: gamma={gamma!r}; rule: 0 <= gamma <= 1 (the paper uses 0 and 1); fix: pass gamma=0 or gamma=1."
        )
    base = _positive(fn, "base", base)
    if base == 1.0:
        raise ValueError(f"{fn}: base=1 has no logarithm; rule: base > 0 and != 1; fix: base=math.e or 2.")
    total = 0.0
    for own, name, value in ((0, "trajectories_a", trajectories_a), (1, "trajectories_b", trajectories_b)):
        per_trajectory = []
        for k, probs in enumerate(_trajectory_probs(fn, name, value)):
            if np.any(probs[:, own] <= 0.0):
                raise ValueError(
                    f"{fn}: {name}[{k}] gives probability 0 to an action under its own policy (column "
                    f"{own}); rule: trajectories of pi_i contain only actions pi_i can take; fix: check "
                    f"the column order (0 = pi_a, 1 = pi_b) and which policy generated the trajectory."
                )
            with np.errstate(divide="ignore"):
                log_probs = np.log(probs)
            local = np.stack([_local_log_probs(log_probs[:, j], float(gamma)) for j in (0, 1)], axis=1)
            log_mixture = logsumexp(local, axis=1) - math.log(2.0)
            per_trajectory.append(np.mean(log_mixture - local[:, own]))
        total += -0.5 * float(np.mean(per_trajectory))
    return total / math.log(base)


def action_emd(p, q) -> float:
    """Mean over states of the earth mover's distance between action distributions (App. B.5.1).

    With the discrete ground metric on actions (cost 1 between different actions, 0 otherwise), the
    1-Wasserstein distance between ``p(.|s)`` and ``q(.|s)`` is their total variation
    ``1/2 sum_a |p(a|s) - q(a|s)|``: 1 where two deterministic policies disagree and 0 where they
    agree, as App. B.5.1 says ("it equals to JSD_0"). Inputs and state weighting as in :func:`action_kl`.
    """
    fn = "action_emd"
    p = _distributions(fn, "p", p)
    q = _distributions(fn, "q", q)
    _same_shape(fn, p, q, ("p", "q"), "one action distribution per state for each policy")
    return float(0.5 * np.abs(p - q).sum(axis=1).mean())


def action_l2(actions_a, actions_b) -> float:
    """L2 norm between two policies' action embeddings on a set of states (App. B.5.2; DvD).

    Following Parker-Holder et al. (2020b), each policy is embedded as the concatenation of its actions
    on a fixed set of states, and ``D = ||vec(actions_a) - vec(actions_b)||_2``. Inputs are
    ``(n_states, action_dim)`` arrays (or ``(n_states,)`` for scalar actions), row ``s`` of both being the
    two policies' actions (e.g. their mean or an embedding of the discrete action) at the same state.
    """
    fn = "action_l2"
    a = np.asarray(actions_a, dtype=np.float64)
    b = np.asarray(actions_b, dtype=np.float64)
    for name, array in (("actions_a", a), ("actions_b", b)):
        if array.ndim not in (1, 2) or array.shape[0] == 0 or not np.all(np.isfinite(array)):
            raise ValueError(
                f"{fn}: {name} has shape {array.shape} (or non-finite entries); rule: a finite "
                f"array (n_states, action_dim) or (n_states,) with n_states >= 1; fix: stack one "
                f"action embedding per state into rows."
            )
    _same_shape(fn, a, b, ("actions_a", "actions_b"), "both policies are embedded on the same states")
    return float(np.linalg.norm(a - b))


# --------------------------------------------------------------------------------------------------
# Population diversity (App. B.2).
# --------------------------------------------------------------------------------------------------


def population_kernel_matrix(trajectories: Sequence, *, sigma_hat: float) -> np.ndarray:
    """The ``M x M`` matrix of App. B.2, Eq. 9, one row and column per policy.

    ``K_ij = 1/H sum_{h < H} exp(-||s_h^i - s_h^j||^2 / (2 sigma_hat^2))``: the RBF similarity of the
    two policies' states at the same timestep ``h``, averaged over time. ``trajectories`` holds one
    ``(H_i, d)`` array per policy; trajectories are aligned by truncating all of them to the shortest
    length ``H = min_i H_i`` (timesteps after one policy's episode ended have no partner state).
    ``K_ii = 1`` and ``0 < K_ij <= 1``; for stochastic policies Eq. 9's expectation is the mean of this
    matrix over several paired rollouts. The paper uses ``sigma_hat`` = 1 (Table 3), 0.4 (Table 6) and
    0.15 (Table 7).
    """
    fn = "population_kernel_matrix"
    sigma_hat = _positive(fn, "sigma_hat", sigma_hat)
    if isinstance(trajectories, np.ndarray) and trajectories.ndim == 2:
        raise ValueError(
            f"{fn}: got one 2-D array {trajectories.shape}; rule: pass one (H_i, d) trajectory "
            f"per policy (a list, or an array (M, H, d)); fix: wrap a single trajectory in a "
            f"list."
        )
    arrays = [_states(fn, f"trajectories[{i}]", t) for i, t in enumerate(trajectories)]
    if not arrays:
        raise ValueError(f"{fn}: no trajectories; rule: at least one policy; fix: pass M >= 1 trajectories.")
    for i, array in enumerate(arrays[1:], start=1):
        _same_dim(fn, arrays[0], array, ("trajectories[0]", f"trajectories[{i}]"))
    horizon = min(len(array) for array in arrays)
    stacked = np.stack([array[:horizon] for array in arrays])
    squared = np.sum((stacked[:, None, :, :] - stacked[None, :, :, :]) ** 2, axis=-1)
    return np.exp(-squared / (2.0 * sigma_hat**2)).mean(axis=-1)


def population_diversity(trajectories: Sequence, *, sigma_hat: float) -> float:
    """Population diversity ``det(K)`` of App. B.2 (after Parker-Holder et al. 2020b).

    ``K`` is :func:`population_kernel_matrix`. The determinant is 1 when every pair of policies is far
    apart (``K = I``) and 0 when two policies visit the same states (two equal rows), so it rewards a
    population whose members are all mutually different.
    """
    return float(np.linalg.det(population_kernel_matrix(trajectories, sigma_hat=sigma_hat)))
