"""Every measure of rllib_sipo.evaluation.metrics against hand-computed or brute-force values."""

import itertools
import math

import numpy as np
import pytest
import scipy.sparse
from scipy.optimize import linear_sum_assignment, linprog
from scipy.spatial.distance import cdist

from rllib_sipo.evaluation import metrics
from rllib_sipo.evaluation.metrics import (
    action_emd,
    action_jsd,
    action_kl,
    action_l2,
    knn_state_entropy,
    population_diversity,
    population_kernel_matrix,
    rbf_mmd,
    state_emd,
    state_l2,
)

LOG2 = math.log(2.0)


# --- state_l2 ---------------------------------------------------------------------------------------


def test_state_l2_is_the_norm_of_the_concatenated_difference():
    a = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]
    b = [[0.0, 0.0], [1.0, 1.0], [2.0, 3.0]]
    assert state_l2(a, b) == pytest.approx(math.sqrt(1.0 + 9.0), rel=1e-15)
    assert state_l2(a, a) == 0.0


def test_state_l2_rejects_trajectories_of_different_lengths():
    with pytest.raises(ValueError, match=r"traj_a has 3 states and traj_b has 2.*rule.*fix"):
        state_l2(np.zeros((3, 2)), np.zeros((2, 2)))


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((0, 2)), np.zeros((2, 2, 1)), [[0.0, np.nan]]])
def test_state_measures_reject_malformed_state_sets(bad):
    with pytest.raises(ValueError, match=r"state_emd: states_a .*rule"):
        state_emd(bad, np.zeros((1, 2)))


def test_state_measures_reject_different_state_dims():
    with pytest.raises(ValueError, match=r"state_dim 2 .* state_dim 3"):
        state_l2(np.zeros((2, 2)), np.zeros((2, 3)))


# --- state_emd --------------------------------------------------------------------------------------


def test_state_emd_two_point_sets_by_hand():
    # Straight matching costs 1 + 1; the crossed one costs 2 * sqrt(2).
    assert state_emd([[0, 0], [1, 0]], [[0, 1], [1, 1]]) == pytest.approx(2.0, rel=1e-15)
    # Shifting both points right by 1 costs 2; matching (0,0)->(11,0) and (10,0)->(1,0) would cost 20.
    assert state_emd([[0, 0], [10, 0]], [[11, 0], [1, 0]]) == pytest.approx(2.0, rel=1e-15)
    assert state_emd([[3, 4]], [[0, 0]]) == pytest.approx(5.0, rel=1e-15)


@pytest.mark.parametrize("seed", range(10))
def test_state_emd_equals_brute_force_permutation_search(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    best = min(cost[np.arange(5), list(perm)].sum() for perm in itertools.permutations(range(5)))
    assert state_emd(a, b) == pytest.approx(best, rel=1e-12)
    assert state_emd(b, a) == pytest.approx(best, rel=1e-12)


def test_state_emd_unequal_sizes_by_hand():
    # min(n, m) = 1 unit of mass; the two states of the larger set carry 1/2 each.
    assert state_emd([[0, 0], [4, 0]], [[1, 0]]) == pytest.approx(0.5 * 1 + 0.5 * 3, rel=1e-9)
    # Three states of 1/3 each, at distances 1, 2 and 3.
    assert state_emd([[0, 0]], [[1, 0], [0, 2], [3, 0]]) == pytest.approx(2.0, rel=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_state_emd_lp_path_matches_assignment_path(seed):
    # Every state of `a` duplicated carries 1/2 + 1/2 = one unit of the min(2n, n) = n total, so the
    # LP (unequal sizes) must equal the assignment (equal sizes) on the original set.
    rng = np.random.default_rng(100 + seed)
    a, c = rng.uniform(size=(4, 2)), rng.uniform(size=(4, 2))
    assert state_emd(np.concatenate([a, a]), c) == pytest.approx(state_emd(a, c), rel=1e-7)
    assert state_emd(c, np.concatenate([a, a, a])) == pytest.approx(state_emd(a, c), rel=1e-7)


def transport_lp(a, b):
    """The exact transport LP with mass min(n, m) per side, solved by HiGHS: state_emd before POT (issue 14)."""
    cost = cdist(a, b)
    n, m = cost.shape
    if n == m:
        rows, cols = linear_sum_assignment(cost)
        return float(cost[rows, cols].sum())
    mass = float(min(n, m))
    row_sums = scipy.sparse.kron(scipy.sparse.eye(n), np.ones((1, m)))
    col_sums = scipy.sparse.kron(np.ones((1, n)), scipy.sparse.eye(m))
    result = linprog(
        cost.ravel(),
        A_eq=scipy.sparse.vstack([row_sums, col_sums]).tocsr(),
        b_eq=np.concatenate([np.full(n, mass / n), np.full(m, mass / m)]),
        bounds=(0.0, None),
        method="highs",
    )
    assert result.status == 0, result.message
    return float(result.fun)


@pytest.mark.parametrize("n, m", [(7, 11), (20, 13), (30, 45), (60, 60), (1, 9), (40, 39)])
def test_state_emd_matches_the_transport_lp(n, m):
    """POT's network simplex against the former implementation (HiGHS LP / Hungarian assignment).

    Seen to fail with the mass scaled by max(n, m) instead of min(n, m), and with uniform weights 1 / min(n, m).
    """
    rng = np.random.default_rng(n * 1000 + m)
    a, b = rng.normal(size=(n, 3)), rng.normal(size=(m, 3)) + 0.5
    assert state_emd(a, b) == pytest.approx(transport_lp(a, b), rel=1e-9)
    assert state_emd(b, a) == pytest.approx(transport_lp(a, b), rel=1e-9)


def test_state_emd_raises_when_the_solver_stops_early(monkeypatch):
    """A pivot limit too small for the problem: the value is not returned (seen to fail without the check)."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(40, 2)), rng.normal(size=(50, 2))
    monkeypatch.setattr(metrics, "EMD_MAX_ITERATIONS", 3)
    with pytest.raises(
        RuntimeError, match=r"state_emd: the network simplex did not reach the optimal transport of 40 x 50"
    ):
        state_emd(a, b)


def test_state_emd_is_zero_for_identical_sets_in_any_order():
    a = np.random.default_rng(0).normal(size=(6, 2))
    assert state_emd(a, a[::-1]) == 0.0


# --- rbf_mmd ----------------------------------------------------------------------------------------


def test_rbf_mmd_is_zero_for_identical_sets():
    a = np.random.default_rng(1).normal(size=(20, 3))
    assert rbf_mmd(a, a.copy(), sigma2=0.5) == pytest.approx(0.0, abs=1e-15)


def test_rbf_mmd_by_hand():
    # k(0, 1) = exp(-1 / (2 * 0.5)) = e^-1.
    e = math.exp(-1.0)
    assert rbf_mmd([[0.0]], [[1.0]], sigma2=0.5) == pytest.approx(2.0 - 2.0 * e, rel=1e-14)
    # Unbiased, same two points on both sides: e + e - 2 * (1 + 1 + 2e)/4 = e - 1 < 0.
    assert rbf_mmd([[0.0], [1.0]], [[1.0], [0.0]], sigma2=0.5, unbiased=True) == pytest.approx(e - 1.0, rel=1e-14)


def test_rbf_mmd_errors():
    with pytest.raises(ValueError, match=r"sigma2=0.*> 0"):
        rbf_mmd([[0.0]], [[1.0]], sigma2=0)
    with pytest.raises(ValueError, match=r"unbiased=True needs at least 2 states"):
        rbf_mmd([[0.0]], [[1.0], [2.0]], sigma2=1.0, unbiased=True)


# --- knn_state_entropy ------------------------------------------------------------------------------


def test_knn_entropy_of_a_uniform_square_is_close_to_zero():
    states = np.random.default_rng(0).uniform(size=(4000, 2))
    assert knn_state_entropy(states) == pytest.approx(0.0, abs=0.03)


def test_knn_entropy_of_a_gaussian_is_close_to_the_analytic_value():
    std, d = 2.0, 3
    states = np.random.default_rng(1).normal(scale=std, size=(4000, d))
    analytic = 0.5 * d * math.log(2.0 * math.pi * math.e * std**2)
    assert knn_state_entropy(states, k=5) == pytest.approx(analytic, abs=0.05)


def test_knn_entropy_scales_exactly_like_differential_entropy():
    states = np.random.default_rng(2).normal(size=(50, 2))
    assert knn_state_entropy(3.0 * states) == pytest.approx(knn_state_entropy(states) + 2 * math.log(3.0), rel=1e-12)


def test_knn_entropy_by_hand_on_a_line():
    # Points 0, 1, 3 with k = 1: radii 1, 1, 2; d = 1, V_1 = 2, psi(3) - psi(1) = 1 + 1/2.
    expected = 1.5 + math.log(2.0) + (math.log(1) + math.log(1) + math.log(2)) / 3
    assert knn_state_entropy([[0.0], [1.0], [3.0]], k=1) == pytest.approx(expected, rel=1e-14)


def test_knn_entropy_errors():
    with pytest.raises(ValueError, match=r"2 of 3 states .* distance 0.*fix"):
        knn_state_entropy([[0.0], [0.0], [5.0]], k=1)
    with pytest.raises(ValueError, match=r"needs more than k states"):
        knn_state_entropy(np.zeros((3, 1)), k=3)
    with pytest.raises(ValueError, match=r"k=0"):
        knn_state_entropy(np.arange(5.0)[:, None], k=0)


# --- action_kl / action_emd -------------------------------------------------------------------------


def test_action_kl_by_hand():
    p = [[0.5, 0.5], [1.0, 0.0]]
    q = [[0.25, 0.75], [0.5, 0.5]]
    first = 0.5 * math.log(0.5 / 0.25) + 0.5 * math.log(0.5 / 0.75)
    second = math.log(1.0 / 0.5)  # 0 log 0 = 0
    assert action_kl(p, q) == pytest.approx((first + second) / 2, rel=1e-14)
    assert action_kl(p, p) == 0.0


def test_action_kl_is_infinite_on_disjoint_support():
    assert action_kl([[1.0, 0.0], [0.5, 0.5]], [[0.0, 1.0], [0.5, 0.5]]) == math.inf


def test_action_emd_is_the_mean_total_variation():
    p = [[1.0, 0.0, 0.0], [0.2, 0.3, 0.5]]
    q = [[0.0, 1.0, 0.0], [0.2, 0.5, 0.3]]
    assert action_emd(p, q) == pytest.approx((1.0 + 0.2) / 2, rel=1e-14)


def test_action_distribution_errors():
    with pytest.raises(ValueError, match=r"action_kl: p is not a set of probability vectors.*logits"):
        action_kl([[2.0, -1.0]], [[0.5, 0.5]])
    with pytest.raises(ValueError, match=r"action_emd: p has shape \(1, 2\) and q has shape \(2, 2\)"):
        action_emd([[0.5, 0.5]], [[0.5, 0.5], [1.0, 0.0]])
    with pytest.raises(ValueError, match=r"action_kl: q has shape \(2,\)"):
        action_kl([[0.5, 0.5]], [0.5, 0.5])


# --- action_jsd -------------------------------------------------------------------------------------


def test_jsd_of_deterministic_policies_counts_disagreements():
    # Two steps each; the policies agree on the first step of each trajectory and disagree on the second.
    on_a = np.array([[1.0, 1.0], [1.0, 0.0]])
    on_b = np.array([[1.0, 1.0], [0.0, 1.0]])
    assert action_jsd(on_a, on_b, gamma=0) == pytest.approx(0.5 * LOG2, rel=1e-14)
    assert action_jsd(on_a, on_b, gamma=0, base=2) == pytest.approx(0.5, rel=1e-14)
    # One disagreement makes the whole trajectories mutually impossible.
    assert action_jsd([on_a], [on_b], gamma=1) == pytest.approx(LOG2, rel=1e-14)
    # Identical policies: every taken action has probability 1 under both.
    same = np.ones((2, 2))
    assert action_jsd(same, same, gamma=1) == 0.0


def test_jsd_one_step_stochastic_by_hand():
    on_a = [[0.8, 0.2]]
    on_b = [[0.3, 0.6]]
    expected = -0.5 * math.log(1.0 / 1.6) - 0.5 * math.log(0.9 / 1.2)
    for gamma in (0.0, 0.5, 1.0):
        assert action_jsd([np.array(on_a)], [np.array(on_b)], gamma=gamma) == pytest.approx(expected, rel=1e-14)


def test_jsd_intermediate_gamma_by_hand():
    # pi_hat(t) = prod_t' p_t'^(0.5^|t - t'|) on a 2-step trajectory of pi_a; pi_b's trajectory mirrors it.
    on_a = np.array([[0.5, 0.25], [1.0, 0.5]])
    hat_a = [0.5 * 1.0**0.5, 0.5**0.5 * 1.0]
    hat_b = [0.25 * 0.5**0.5, 0.25**0.5 * 0.5]
    term = np.mean([math.log((ha + hb) / (2 * ha)) for ha, hb in zip(hat_a, hat_b)])
    assert action_jsd(on_a, on_a[:, ::-1].copy(), gamma=0.5) == pytest.approx(-term, rel=1e-14)


def test_jsd_averages_over_rollouts():
    agree, disagree = np.array([[1.0, 1.0]]), np.array([[1.0, 0.0]])
    # pi_a: one agreeing and one disagreeing rollout; pi_b: one agreeing rollout.
    assert action_jsd([agree, disagree], [agree], gamma=1) == pytest.approx(0.25 * LOG2, rel=1e-14)


def test_jsd_errors():
    ok = np.array([[1.0, 1.0]])
    with pytest.raises(ValueError, match=r"gamma=2.*0 <= gamma <= 1"):
        action_jsd(ok, ok, gamma=2)
    with pytest.raises(ValueError, match=r"trajectories_b\[0\] gives probability 0 .* own policy \(column 1\)"):
        action_jsd(ok, np.array([[1.0, 0.0]]), gamma=0)
    with pytest.raises(ValueError, match=r"trajectories_a\[0\] has shape \(1, 3\)"):
        action_jsd(np.ones((1, 3)), ok, gamma=0)
    with pytest.raises(ValueError, match=r"trajectories_a is empty"):
        action_jsd([], ok, gamma=0)
    with pytest.raises(ValueError, match=r"outside \[0, 1\]"):
        action_jsd(np.array([[1.0, -0.5]]), ok, gamma=0)


# --- action_l2 --------------------------------------------------------------------------------------


def test_action_l2_by_hand():
    right, down = [1.0, 0.0], [0.0, -1.0]
    assert action_l2([right, down, down], [down, down, right]) == pytest.approx(2.0, rel=1e-15)
    assert action_l2([0.5, 1.0], [0.5, 3.0]) == pytest.approx(2.0, rel=1e-15)


def test_action_l2_rejects_different_state_sets():
    with pytest.raises(ValueError, match=r"actions_a has shape \(2, 2\) and actions_b has shape \(3, 2\)"):
        action_l2(np.zeros((2, 2)), np.zeros((3, 2)))


# --- population diversity (App. B.2) ----------------------------------------------------------------


def test_population_diversity_is_one_for_far_apart_policies():
    trajectories = [np.full((4, 2), 100.0 * i) for i in range(3)]
    np.testing.assert_array_equal(population_kernel_matrix(trajectories, sigma_hat=1.0), np.eye(3))
    assert population_diversity(trajectories, sigma_hat=1.0) == 1.0


def test_population_diversity_is_zero_for_identical_policies():
    trajectory = np.random.default_rng(0).normal(size=(6, 2))
    assert population_diversity([trajectory, trajectory.copy(), trajectory + 50.0], sigma_hat=1.0) == pytest.approx(
        0.0, abs=1e-12
    )


def test_population_kernel_by_hand_and_truncation():
    a = np.array([[0.0, 0.0], [0.0, 0.0], [999.0, 0.0]])  # the third state has no partner: dropped
    b = np.array([[1.0, 0.0], [0.0, 0.0]])
    k_ab = (math.exp(-1.0 / 2.0) + 1.0) / 2.0
    np.testing.assert_allclose(population_kernel_matrix([a, b], sigma_hat=1.0), [[1.0, k_ab], [k_ab, 1.0]], rtol=1e-14)
    assert population_diversity([a, b], sigma_hat=1.0) == pytest.approx(1.0 - k_ab**2, rel=1e-12)
    # sigma_hat enters squared: halving it quarters the exponent's denominator.
    k_half = (math.exp(-1.0 / 0.5) + 1.0) / 2.0
    assert population_diversity([a, b], sigma_hat=0.5) == pytest.approx(1.0 - k_half**2, rel=1e-12)


def test_population_errors():
    with pytest.raises(ValueError, match=r"one 2-D array"):
        population_diversity(np.zeros((3, 2)), sigma_hat=1.0)
    with pytest.raises(ValueError, match=r"sigma_hat=0"):
        population_diversity([np.zeros((3, 2))], sigma_hat=0.0)
    with pytest.raises(ValueError, match=r"no trajectories"):
        population_diversity([], sigma_hat=1.0)
    with pytest.raises(ValueError, match=r"trajectories\[1\] has state_dim 3"):
        population_diversity([np.zeros((3, 2)), np.zeros((3, 3))], sigma_hat=1.0)
