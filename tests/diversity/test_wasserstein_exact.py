"""The exact Kantorovich potential of SIPO-WD (``wd_estimator="exact"``) against brute-force references."""

import numpy as np
import pytest
import torch
from scipy.optimize import linprog
from scipy.spatial.distance import cdist

from rllib_sipo.diversity.calibration import fit_potential, wd_split_half
from rllib_sipo.diversity.wasserstein import wd_intrinsic_reward
from rllib_sipo.diversity.wasserstein_exact import EXACT_MAX_ARCHIVE_STATES, KantorovichPotential


def _w1_by_linear_program(x, y):
    """W_1 between uniform point sets by the transport LP (scipy HiGHS), the brute-force reference."""
    n, m = len(x), len(y)
    cost = cdist(x, y).ravel()
    rows = np.zeros((n + m, n * m))
    for i in range(n):
        rows[i, i * m : (i + 1) * m] = 1.0
    for k in range(m):
        rows[n + k, k::m] = 1.0
    marginals = np.concatenate([np.full(n, 1.0 / n), np.full(m, 1.0 / m)])
    return linprog(cost, A_eq=rows, b_eq=marginals, bounds=(0, None), method="highs").fun


@pytest.mark.parametrize("sizes", [(30, 20), (7, 40), (25, 25)])
def test_mean_reward_is_the_exact_w1(sizes):
    """The paper form's mean over the fitted states equals W_1 from the transport LP (LP duality)."""
    rng = np.random.default_rng(sum(sizes))
    x, y = rng.normal(size=(sizes[0], 3)), rng.normal(loc=0.7, size=(sizes[1], 3))
    potential = KantorovichPotential(x, y)
    rewards = wd_intrinsic_reward(potential(torch.from_numpy(x)), None, potential.archive_mean, form="paper")
    assert float(rewards.mean()) == pytest.approx(_w1_by_linear_program(x, y), rel=1e-9)


def test_hand_computed_potential_of_a_one_point_archive():
    """Archive {1} on a line, states {0, 2}: W_1 = 1 and both states are paid their distance 1; a state never
    fitted on (5) is paid its distance 4, so the reward still points away from the archive."""
    potential = KantorovichPotential(np.array([[0.0], [2.0]]), np.array([[1.0]]))
    rewards = potential(torch.tensor([[0.0], [2.0], [5.0], [1.0]], dtype=torch.float64)) - potential.archive_mean
    np.testing.assert_allclose(rewards.numpy(), [1.0, 1.0, 4.0, 0.0], atol=1e-12)


def test_overlapping_batch_still_pays_exploring_states_by_distance():
    """The case the critic fails (measured on navigation): 95% of the batch sits on the archive's spot. The
    exact potential still pays each exploring state its distance from the spot, so two exploring states
    rank by how far they went."""
    rng = np.random.default_rng(0)
    spot = np.array([0.4, -0.3])
    archive = spot + 0.01 * rng.normal(size=(20, 2))
    exploring = np.array([[0.0, 0.8], [-0.8, 0.2], [0.9, 0.9]])
    batch = np.concatenate([spot + 0.01 * rng.normal(size=(60, 2)), exploring])
    potential = KantorovichPotential(batch, archive)
    paid = (potential(torch.from_numpy(exploring)) - potential.archive_mean).numpy()
    np.testing.assert_allclose(paid, np.linalg.norm(exploring - spot, axis=1), atol=0.05)


def test_potential_is_one_lipschitz():
    rng = np.random.default_rng(3)
    potential = KantorovichPotential(rng.normal(size=(40, 2)), rng.normal(size=(15, 2)) + 1.0)
    probe = torch.from_numpy(rng.normal(scale=3.0, size=(200, 2)))
    scores = potential(probe).numpy()
    distances = cdist(probe.numpy(), probe.numpy())
    assert np.all(np.abs(scores[:, None] - scores[None, :]) <= distances + 1e-9)


def test_large_archive_is_thinned_the_same_way_every_time():
    rng = np.random.default_rng(1)
    archive = rng.normal(size=(EXACT_MAX_ARCHIVE_STATES + 500, 2))
    states = rng.normal(size=(50, 2))
    first, second = KantorovichPotential(states, archive), KantorovichPotential(states, archive)
    assert first._archive.shape == (EXACT_MAX_ARCHIVE_STATES, 2)
    assert first.archive_mean == second.archive_mean


def test_potential_keeps_the_states_dtype_and_device():
    potential = KantorovichPotential(np.zeros((3, 2)), np.ones((2, 2)))
    out = potential(torch.zeros((4, 2), dtype=torch.float32))
    assert out.dtype == torch.float32 and out.shape == (4,)


@pytest.mark.parametrize(
    "states, archive, match",
    [
        (np.zeros((3, 2)), np.zeros((2, 3)), r"states \(3, 2\) and archive \(2, 3\)"),
        (np.zeros((0, 2)), np.zeros((2, 2)), "got 0 states, 2 archive states"),
        (np.zeros((3, 2)), np.zeros((0, 2)), "got 3 states, 0 archive states"),
    ],
)
def test_errors_name_the_shapes(states, archive, match):
    with pytest.raises(ValueError, match=match):
        KantorovichPotential(states, archive)


def test_fit_potential_exact_and_bad_estimator():
    f, reference_mean = fit_potential(torch.tensor([[0.0], [2.0]]), torch.tensor([[1.0]]), estimator="exact")
    assert float(f(torch.tensor([[3.0]])) - reference_mean) == pytest.approx(2.0)
    with pytest.raises(ValueError, match=r"estimator='critics'; choose one of \('critic', 'exact'\)"):
        fit_potential(torch.zeros((2, 1)), torch.zeros((2, 1)), estimator="critics")


def test_exact_split_half_of_one_spot_is_zero_and_each_half_averages_its_w1():
    """Self-spread (calibration) under the exact estimator: episodes all ending on one point give 0; otherwise
    each half's mean equals the LP's W_1 between the halves (the halves as ``wd_split_half`` draws them)."""
    same = [np.array([[0.2, 0.2]]) for _ in range(8)]
    spread = wd_split_half(same, form="paper", aggregate="sum", estimator="exact")
    np.testing.assert_allclose(spread.values, 0.0, atol=1e-12)
    rng = np.random.default_rng(5)
    episodes = [rng.normal(loc=k % 2, size=(1, 2)) for k in range(9)]
    values = wd_split_half(episodes, form="paper", aggregate="sum", estimator="exact", seed=4).values
    order = np.random.default_rng(4).permutation(len(episodes))
    halves = [order[: len(episodes) // 2], order[len(episodes) // 2 :]]
    for own, other in (halves, halves[::-1]):
        w1 = _w1_by_linear_program(
            np.concatenate([episodes[i] for i in own]), np.concatenate([episodes[i] for i in other])
        )
        assert values[own].mean() == pytest.approx(w1, rel=1e-6)  # episodes are stored as float32
