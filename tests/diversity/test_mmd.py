"""DIPG's MMD reward (rllib_sipo.diversity.mmd) against brute-force numpy on small cases.

How these tests were seen to fail: with the witness reward's sign flipped (mu_Q - mu_P) the reward and
the finite-difference gradient of MMD^2 disagree in sign; without the factor 2 they disagree by 2x; with
the archive's self term left out of ``mmd2`` the brute-force comparison fails; with ``argmax`` for the
closest archive the two-archive case fails.
"""

import numpy as np
import pytest
import torch

from rllib_sipo.diversity.mmd import closest_archive_weights, mmd2, mmd_witness_rewards, self_similarity


def kernel(a, b, sigma2):
    d2 = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    return np.exp(-d2 / (2 * sigma2))


def brute_mmd2(x, y, sigma2):
    return kernel(x, x, sigma2).mean() - 2 * kernel(x, y, sigma2).mean() + kernel(y, y, sigma2).mean()


def test_mmd2_and_witness_rewards_match_brute_force():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(7, 3))
    archives = [rng.normal(loc=0.5, size=(5, 3)), rng.normal(loc=-2.0, size=(9, 3))]
    sigma2 = 0.7
    rewards, distances = mmd_witness_rewards(
        torch.tensor(x), [torch.tensor(a) for a in archives], sigma2=sigma2, horizon=2.0
    )
    assert rewards.shape == (7, 2)
    for j, a in enumerate(archives):
        expected = 2 * (kernel(x, x, sigma2).mean(1) - kernel(x, a, sigma2).mean(1)) / 2.0
        np.testing.assert_allclose(rewards[:, j].numpy(), expected, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(distances[j].item(), brute_mmd2(x, a, sigma2), rtol=1e-9)
        assert mmd2(torch.tensor(x), torch.tensor(a), sigma2=sigma2) == pytest.approx(
            brute_mmd2(x, a, sigma2), rel=1e-9
        )
        assert self_similarity(torch.tensor(a), sigma2=sigma2) == pytest.approx(kernel(a, a, sigma2).mean(), rel=1e-9)


def test_witness_reward_is_the_policy_gradient_of_mmd2():
    """The reward is dMMD^2/dw for the weights w of P's samples (the score-function view of the
    derivation): perturbing the weight of state i by eps changes MMD^2 by eps * (r_i - mean_k r_k)."""
    rng = np.random.default_rng(1)
    x, y, sigma2 = rng.normal(size=(6, 2)), rng.normal(loc=1.0, size=(8, 2)), 0.5
    rewards, _ = mmd_witness_rewards(torch.tensor(x), [torch.tensor(y)], sigma2=sigma2)
    r = rewards[:, 0].numpy()

    def weighted_mmd2(w):
        kxx, kxy, kyy = kernel(x, x, sigma2), kernel(x, y, sigma2), kernel(y, y, sigma2)
        return w @ kxx @ w - 2 * w @ kxy.mean(1) + kyy.mean()

    w = np.full(6, 1 / 6)
    eps = 1e-6
    for i in range(6):
        # Move eps of probability mass onto state i from the others, evenly (the weights stay a distribution).
        dw = -np.full(6, eps / 5)
        dw[i] = eps
        numeric = (weighted_mmd2(w + dw) - weighted_mmd2(w - dw)) / (2 * eps)
        assert numeric == pytest.approx(r[i] - (r.sum() - r[i]) / 5, rel=1e-5, abs=1e-9)


def test_closest_archive_is_the_smallest_mmd():
    """Two archives at different distances: the near one (its states around the batch's) is chosen."""
    rng = np.random.default_rng(2)
    x = rng.normal(scale=0.1, size=(20, 2))
    near, far = rng.normal(loc=0.3, scale=0.1, size=(30, 2)), rng.normal(loc=2.0, scale=0.1, size=(30, 2))
    for order, expected in (([far, near], [0.0, 1.0]), ([near, far], [1.0, 0.0])):
        _, distances = mmd_witness_rewards(torch.tensor(x), [torch.tensor(a) for a in order], sigma2=0.2)
        assert distances.argmin().item() == expected.index(1.0)
        np.testing.assert_array_equal(closest_archive_weights(distances).numpy(), expected)
    np.testing.assert_array_equal(closest_archive_weights([float("nan"), float("nan")]).numpy(), [0.0, 0.0])
    np.testing.assert_array_equal(closest_archive_weights([float("nan"), 0.3, 0.3]).numpy(), [0.0, 1.0, 0.0])
