"""SMERL's math (rllib_sipo.diversity.smerl) against hand-computed discriminator outputs.

How these were seen to fail: without ``+ log M`` the reward of a state the discriminator calls at chance is
``-log M``, not 0; gathering along the wrong axis picks another latent's log-probability.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rllib_sipo.diversity.smerl import (
    LatentDiscriminator,
    discriminator_accuracy,
    discriminator_loss,
    latents_of,
    smerl_intrinsic_reward,
)

W = np.array([[1.0, -2.0], [0.5, 0.0], [-1.0, 3.0]], dtype=np.float32)  # (M=3, D=2)
B = np.array([0.1, -0.2, 0.3], dtype=np.float32)
STATES = np.array([[0.5, 0.25], [-1.0, 2.0], [0.0, 0.0], [2.0, -1.0]], dtype=np.float32)
LATENTS = np.array([0, 2, 1, 0])


def linear_discriminator() -> LatentDiscriminator:
    """q(z | s) = softmax(W s + b): no hidden layer, weights set by hand."""
    discriminator = LatentDiscriminator(3, 2, hidden=())
    (layer,) = [m for m in discriminator.modules() if isinstance(m, torch.nn.Linear)]
    with torch.no_grad():
        layer.weight.copy_(torch.from_numpy(W))
        layer.bias.copy_(torch.from_numpy(B))
    return discriminator


def hand_log_softmax(states: np.ndarray) -> np.ndarray:
    logits = states.astype(np.float64) @ W.T.astype(np.float64) + B
    return logits - np.log(np.exp(logits).sum(axis=1, keepdims=True))


def test_reward_is_log_q_of_the_states_own_latent_plus_log_m():
    rewards = smerl_intrinsic_reward(linear_discriminator(), torch.from_numpy(STATES), torch.from_numpy(LATENTS))
    expected = hand_log_softmax(STATES)[np.arange(4), LATENTS] + math.log(3)
    np.testing.assert_allclose(rewards.detach().numpy(), expected, rtol=1e-5, atol=1e-6)
    # A state at chance (q = 1/M for every latent) pays exactly 0.
    flat = LatentDiscriminator(3, 2, hidden=())
    for p in flat.parameters():
        torch.nn.init.zeros_(p)
    assert smerl_intrinsic_reward(flat, torch.ones(2, 2), torch.tensor([0, 2])).abs().max() < 1e-7


def test_loss_and_accuracy_are_the_cross_entropy_and_share_of_argmax_hits():
    discriminator = linear_discriminator()
    states, latents = torch.from_numpy(STATES), torch.from_numpy(LATENTS)
    log_q = hand_log_softmax(STATES)
    assert float(discriminator_loss(discriminator, states, latents)) == pytest.approx(
        -log_q[np.arange(4), LATENTS].mean(), rel=1e-5
    )
    hits = (log_q.argmax(axis=1) == LATENTS).mean()
    assert discriminator_accuracy(discriminator, states, latents) == pytest.approx(hits)
    assert 0 < hits < 1  # the example tells right from wrong
    with pytest.raises(ValueError, match="latents must lie in"):
        smerl_intrinsic_reward(discriminator, states, torch.tensor([0, 1, 2, 3]))


def test_default_discriminator_is_two_layers_of_64_and_learns_separable_latents():
    discriminator = LatentDiscriminator(2, 2)
    widths = [m.out_features for m in discriminator.modules() if isinstance(m, torch.nn.Linear)]
    assert widths == [64, 64, 2]  # App. D.3
    torch.manual_seed(0)
    states = torch.cat([torch.randn(64, 2) + 2, torch.randn(64, 2) - 2])
    latents = torch.cat([torch.zeros(64), torch.ones(64)]).long()
    optimizer = torch.optim.Adam(discriminator.parameters(), lr=1e-2)
    for _ in range(100):
        optimizer.zero_grad()
        discriminator_loss(discriminator, states, latents).backward()
        optimizer.step()
    assert discriminator_accuracy(discriminator, states, latents) > 0.95


def test_latents_are_read_from_the_observations_last_columns():
    observations = np.array([[0.3, -0.2, 0, 1, 0], [1.0, 0.0, 0, 0, 1], [0.0, 9.0, 1, 0, 0]], dtype=np.float32)
    assert latents_of(observations, 3).tolist() == [1, 2, 0]
