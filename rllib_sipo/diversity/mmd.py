"""DIPG's diversity: the MMD between the new policy's states and an archived policy's (paper App. D.3).

DIPG (Masood & Doshi-Velez, "Diversity-Inducing Policy Gradient: Using Maximum Mean Discrepancy to Find
a Set of Diverse Policies", IJCAI 2019) maximizes ``J(pi) + c * MMD^2(P, Q)`` by policy gradient, with
``P`` the states the new policy visits and ``Q`` the states of the *closest* earlier policy. The SIPO
paper's baseline (App. D.3) uses the same RBF kernel variance and the same state features as SIPO-RBF,
the coefficient ``c = 0.1`` (swept over {0.1, 0.5, 0.9}; larger values were unstable) and no
Lagrangian. Pure torch, no Ray.

The kernel is SIPO-RBF's, ``k(x, y) = exp(-||x - y||^2 / (2 sigma^2))``, and the squared MMD is

    MMD^2(P, Q) = E_{x, x' ~ P} k(x, x') - 2 E_{x ~ P, y ~ Q} k(x, y) + E_{y, y' ~ Q} k(y, y').

**The per-state reward (derivation).** Write ``mu_P(x) = E_{x' ~ P} k(x, x')`` and
``mu_Q(x) = E_{y ~ Q} k(x, y)`` (the kernel mean embeddings evaluated at ``x``). ``P = P_theta`` is the
policy's state distribution; only the first two terms depend on ``theta``. By the score-function
identity ``grad E_{x ~ P} g(x) = E_{x ~ P}[g(x) grad log p_theta(x)]``, and since both ``x`` and ``x'``
of the first term are drawn from ``P_theta`` (so it contributes twice):

    grad_theta MMD^2 = E_{x ~ P}[ grad log p_theta(x) * 2 (mu_P(x) - mu_Q(x)) ].

This is a policy gradient with the per-state reward ``r(x) = 2 (mu_P(x) - mu_Q(x))``: twice the
(unnormalized) MMD witness function of ``P`` against ``Q``. It is high for states far from the archive
(small ``mu_Q``) and, through ``mu_P``, for states where the policy's own states concentrate: the MMD
grows both by moving away from ``Q`` and by not spreading over it. ``mu_P`` is estimated from the
batch being trained on and held fixed during the update, as a baseline-free reward (DIPG's code treats
its kernel terms as constants too). With ``P`` the state-visitation distribution, ``E_{x ~ P} r(x)`` is
an episode's *mean* reward per state, so ``diversity_aggregate="mean"`` (or ``1/H``) gives the MMD
gradient's scale; with one scored state per episode (``intrinsic_reward_at="episode_end"``) the two
agree.

Estimates here are the plug-in (V-statistic) ones over the given samples: ``mu_P`` averages over
every state of the batch, the state itself included (which adds the same ``1/N`` to every reward), and
:func:`mmd2` is the squared MMD of the two empirical distributions (``>= 0``).

Facts read from the authors' code (``dtak/DIPG-public``, ``dipg.py``): a Gaussian kernel
``exp(-||x - y||^2 / (2 h^2))`` with ``h = 1``; the archived policy compared against is the one of
largest kernel similarity (the closest); ``mmd_alpha = 0.2`` by default (the SIPO paper uses 0.1);
kernel terms standardized per trajectory; trajectories compared step by step (aligned by timestep,
padded with the final state). Here states are compared as distributions, unaligned, because the SIPO
paper's DIPG uses SIPO-RBF's state input (App. D.3). That code adds ``alpha * log_prob * (2 - 2 k_t)``
to REINFORCE's loss, which as a reward is ``-alpha (2 - 2 k_t)`` (favouring similar states); we follow
the paper's stated objective, maximizing the MMD.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor

from rllib_sipo.diversity.checks import check_positive
from rllib_sipo.diversity.rbf import rbf_log_mean_kernel

#: DIPG's MMD coefficient in the SIPO paper's comparison (App. D.3: swept {0.1, 0.5, 0.9}, 0.1 kept).
DIPG_MMD_COEFFICIENT = 0.1


def rbf_mean_kernel(states, others, *, sigma2: float, chunk_size: int = 1024) -> Tensor:
    """``mean_y exp(-||s - y||^2 / (2 sigma2))`` over the rows ``y`` of ``others``, for each row ``s`` of ``states``."""
    return rbf_log_mean_kernel(states, others, sigma2=sigma2, chunk_size=chunk_size).exp()


def self_similarity(states, *, sigma2: float, chunk_size: int = 1024) -> float:
    """``mean_{y, y'} k(y, y')`` over all ordered pairs of rows of ``states`` (pairs of a row with itself included):
    the term of ``MMD^2`` that only the archive contributes. ``O(M^2)``: compute it once per archive."""
    return float(rbf_mean_kernel(states, states, sigma2=sigma2, chunk_size=chunk_size).mean())


def mmd2(
    states, archive, *, sigma2: float, archive_self_similarity: float | None = None, chunk_size: int = 1024
) -> float:
    """The squared MMD of the two empirical state distributions (V-statistic, ``>= 0`` up to rounding)."""
    own = float(rbf_mean_kernel(states, states, sigma2=sigma2, chunk_size=chunk_size).mean())
    cross = float(rbf_mean_kernel(states, archive, sigma2=sigma2, chunk_size=chunk_size).mean())
    if archive_self_similarity is None:
        archive_self_similarity = self_similarity(archive, sigma2=sigma2, chunk_size=chunk_size)
    return own - 2.0 * cross + archive_self_similarity


def mmd_witness_rewards(
    states,
    archives: Sequence[Tensor],
    *,
    sigma2: float,
    archive_self_similarities: Sequence[float] | None = None,
    horizon: float = 1.0,
    chunk_size: int = 1024,
) -> tuple[Tensor, Tensor]:
    """DIPG's per-state rewards against every archive and the squared MMDs (module docstring).

    Returns ``rewards`` ``(N, K)``, column ``j`` = ``2 (mu_P(s) - mu_Qj(s)) / horizon`` with ``mu_P`` over
    the rows of ``states`` (the batch's own states), and ``mmd2`` ``(K,)`` float64, ``MMD^2`` of
    ``states`` against archive ``j``. ``archive_self_similarities``: the archives'
    :func:`self_similarity` (computed here when None).
    """
    check_positive(horizon, "horizon", "pass the episode horizon H (or 1.0 for no scaling).")
    states = torch.as_tensor(states)
    if states.shape[0] == 0:
        return states.new_zeros((0, len(archives))), torch.full((len(archives),), float("nan"), dtype=torch.float64)
    own = rbf_mean_kernel(states, states, sigma2=sigma2, chunk_size=chunk_size)
    if archive_self_similarities is None:
        archive_self_similarities = [self_similarity(a, sigma2=sigma2, chunk_size=chunk_size) for a in archives]
    columns, distances = [], []
    for archive, archive_self in zip(archives, archive_self_similarities):
        cross = rbf_mean_kernel(states, archive, sigma2=sigma2, chunk_size=chunk_size)
        columns.append((own - cross) * (2.0 / horizon))
        distances.append(float(own.double().mean()) - 2.0 * float(cross.double().mean()) + float(archive_self))
    rewards = torch.stack(columns, dim=-1) if columns else states.new_zeros((len(states), 0))
    return rewards, torch.tensor(distances, dtype=torch.float64)


def closest_archive_weights(mmd2_values) -> Tensor:
    """One-hot ``(K,)`` weights on the archive of smallest ``MMD^2`` (DIPG's closest policy; ties: the
    lowest index). All zero when every value is NaN (no state measured)."""
    values = torch.as_tensor(mmd2_values, dtype=torch.float64)
    weights = torch.zeros(len(values), dtype=torch.float64)
    finite = ~torch.isnan(values)
    if bool(finite.any()):
        weights[int(torch.where(finite, values, torch.inf).argmin())] = 1.0
    return weights
