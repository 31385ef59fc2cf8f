"""SMERL's discriminator and intrinsic reward (Kumar et al. 2020; the paper's baseline, App. D.3).

Pure torch, no Ray; unit-tested in ``tests/diversity/test_smerl.py``.

SMERL trains one policy ``pi(a | s, z)`` conditioned on a one-hot latent ``z`` of ``M`` values, and a
discriminator ``q(z | s)`` that guesses the latent from a visited state. The policy's intrinsic reward is
``alpha * (log q(z | s) - log p(z))`` with the uniform ``p(z) = 1 / M`` (DIAYN's lower bound of the mutual
information ``I(S; Z)``; the authors' code adds the same ``log M``), paid only to the episodes whose task
return reaches a threshold (SMERL's "structured" max-ent: diversity among near-optimal policies). The
constant matters under the threshold: without it every paid reward would be negative, so reaching the goal
would cost a successful episode what a failed one never pays; with it a state pays when the discriminator
tells its latent better than chance. App. D.3: the discriminator is a feed-forward network of
2 layers of 64 units on SIPO-WD's input (the diversity features), trained at the critic's learning rate;
alpha is 0.1 and the threshold is 0.9 x the task's success return.

:class:`LatentDiscriminator` is the network; :func:`smerl_intrinsic_reward` is ``log q(z | s)`` of given
states and latents; :func:`discriminator_loss` is its cross-entropy on them (what the learner minimizes),
:func:`discriminator_accuracy` the share it guesses right (chance: ``1 / M``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import Tensor

#: Hidden layers of the discriminator (App. D.3: "a 2-layer feed-forward network with 64 hidden units").
SMERL_DISCRIMINATOR_HIDDEN = (64, 64)
#: App. D.3: "the scaling factor of intrinsic rewards is 0.1".
SMERL_ALPHA = 0.1
#: App. D.3: the threshold for diversification is 0.9 x the task's success return.
SMERL_THRESHOLD_FRACTION = 0.9


class LatentDiscriminator(torch.nn.Module):
    """``q(z | s)``: a ReLU MLP from a ``feature_dim`` state to the logits of ``num_latents`` latents."""

    def __init__(self, num_latents: int, feature_dim: int, hidden: Sequence[int] = SMERL_DISCRIMINATOR_HIDDEN):
        super().__init__()
        for value, name in ((num_latents, "num_latents"), (feature_dim, "feature_dim")):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}; pass the latent count / feature width.")
        layers, width = [], feature_dim
        for h in hidden:
            layers += [torch.nn.Linear(width, int(h)), torch.nn.ReLU()]
            width = int(h)
        layers.append(torch.nn.Linear(width, num_latents))
        self.net = torch.nn.Sequential(*layers)
        self.num_latents = num_latents

    def forward(self, states: Tensor) -> Tensor:
        """Logits ``(N, M)`` of ``states`` ``(N, D)``."""
        return self.net(states)

    def log_probs(self, states: Tensor) -> Tensor:
        """``log q(. | s)`` ``(N, M)``."""
        return torch.log_softmax(self(states), dim=-1)


def _check_latents(latents: Tensor, num_latents: int) -> Tensor:
    latents = torch.as_tensor(latents).long().reshape(-1)
    if len(latents) and (int(latents.min()) < 0 or int(latents.max()) >= num_latents):
        raise ValueError(
            f"latents must lie in [0, {num_latents}), got [{int(latents.min())}, {int(latents.max())}]: the latent "
            "of each state is its episode's index into the one-hot, and the discriminator has one logit per latent."
        )
    return latents


def smerl_intrinsic_reward(discriminator: LatentDiscriminator, states: Tensor, latents: Tensor) -> Tensor:
    """``log q(z_n | s_n) + log M`` ``(N,)``: SMERL's reward before ``alpha`` and the return threshold (at most
    ``log M``; positive where the discriminator assigns the state's own latent more than chance, ``1 / M``)."""
    latents = _check_latents(latents, discriminator.num_latents).to(states.device)
    log_q = discriminator.log_probs(states).gather(-1, latents[:, None])[:, 0]
    return log_q + math.log(discriminator.num_latents)


def discriminator_loss(discriminator: LatentDiscriminator, states: Tensor, latents: Tensor) -> Tensor:
    """The cross-entropy ``-mean_n log q(z_n | s_n)`` the discriminator minimizes (scalar)."""
    latents = _check_latents(latents, discriminator.num_latents).to(states.device)
    return torch.nn.functional.cross_entropy(discriminator(states), latents)


def discriminator_accuracy(discriminator: LatentDiscriminator, states: Tensor, latents: Tensor) -> float:
    """The share of ``states`` whose most likely latent is their own (NaN without a state)."""
    latents = _check_latents(latents, discriminator.num_latents).to(states.device)
    if not len(latents):
        return float("nan")
    with torch.no_grad():
        return float((discriminator(states).argmax(-1) == latents).float().mean())


def latents_of(observations, num_latents: int) -> Tensor:
    """The latent of each row of ``observations`` ``(..., d + M)`` whose last ``M`` columns are its one-hot."""
    observations = torch.as_tensor(observations)
    return observations[..., -num_latents:].argmax(-1)


__all__ = [
    "LatentDiscriminator",
    "SMERL_ALPHA",
    "SMERL_DISCRIMINATOR_HIDDEN",
    "SMERL_THRESHOLD_FRACTION",
    "discriminator_accuracy",
    "discriminator_loss",
    "latents_of",
    "smerl_intrinsic_reward",
]
