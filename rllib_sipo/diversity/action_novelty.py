"""Action-based novelty against an archived policy: the CE ablation (paper Sec. 6.3, App. D.4) and RSPO's measure.

The paper's CE ablation replaces SIPO's state distance by the cross-entropy of the new policy's actions
under each archived policy ``pi_j``: the intrinsic reward of step t is ``-log pi_j(a_t | s_t)``, where
``a_t`` is the action the new policy took in ``s_t`` (form ``"nll"``). A step is novel against ``pi_j``
when ``pi_j`` would rarely have taken that action there.

RSPO (Zhou et al. 2022) measures the same negative log-likelihood for discrete actions. For Gaussian
actions the authors' code (``rspo/distributions.py``, ``FixedNormal.likelihoods``) scales each
dimension's log-density by the variance and drops its constants, ``(log N(a; mu, sigma) + log sigma +
log sqrt(2 pi)) * sigma^2 = -(a - mu)^2 / 2``, so the novelty is ``||a - mu_j(s)||^2 / 2``: the distance
of the action from the archived policy's mean action, whatever that policy's (possibly tiny) standard
deviation (form ``"rspo"``; the same as ``"nll"`` for discrete actions).

Pure torch, no Ray: the archived policies' action distributions are evaluated by
:class:`rllib_sipo.algorithm.archive_policies.ArchivePolicies`.
"""

from __future__ import annotations

import torch

#: Accepted ``action_novelty_form`` values (see the module docstring).
ACTION_NOVELTY_FORMS = ("nll", "rspo")


def nll_novelty(log_probs: torch.Tensor) -> torch.Tensor:
    """``-log pi_j(a_t | s_t)`` from the archived policy's log-probabilities of the taken actions."""
    return -log_probs


def rspo_gaussian_novelty(actions: torch.Tensor, means: torch.Tensor) -> torch.Tensor:
    """RSPO's Gaussian novelty ``sum_d (a_d - mu_d)^2 / 2`` (``(N, A)`` actions and means -> ``(N,)``)."""
    if actions.shape != means.shape:
        raise ValueError(f"actions {tuple(actions.shape)} and means {tuple(means.shape)} must have the same shape.")
    return 0.5 * (actions - means).pow(2).sum(dim=-1)
