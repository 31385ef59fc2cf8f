"""SIPO-RBF's reward source (Sec. 5.2, Eq. 7): a kernel density novelty of each reached state.

Column j of step t is :func:`~rllib_sipo.diversity.rbf_intrinsic_reward` of ``s_{t+1}`` against archive
j's normalized states (``rbf_reward_form``: the paper's ``-mean_x k(s, x) / H`` or the authors'
``-log(mean_x k(s, x) + eps)``), with ``k(s, x) = exp(-||s - x||^2 / (2 sigma^2))``. With
``rbf_estimator="coreset"`` the kernel mean runs over one weighted ``rbf_coreset_size``-cell coreset per
archive instead (:mod:`rllib_sipo.diversity.coreset`), built the first time a module's normalized
archives are used and again only when they change (PBT's peers, every batch).
"""

from __future__ import annotations

from typing import Any, Dict

import torch

from rllib_sipo.algorithm.reward_sources.base import StateArchiveSource
from rllib_sipo.diversity import (
    RBF_ESTIMATOR_CORESET,
    build_rbf_coreset,
    rbf_coreset_intrinsic_reward,
    rbf_intrinsic_reward,
    rbf_sigma2,
)


def kernel_sigma2(config, archives) -> float:
    """``sigma^2`` of the RBF kernel: ``rbf_sigma2``, or ``rbf_variance_per_dim * feature_dim`` (the authors')."""
    if config.rbf_sigma2 is not None:
        return config.rbf_sigma2
    return rbf_sigma2(archives.feature_dim, gamma=config.rbf_variance_per_dim)


class RBFSource(StateArchiveSource):
    """``diversity_measure="rbf"``: Eq. 7 against each archive, exactly or through a coreset."""

    measure = "rbf"

    def __init__(
        self,
        archives,
        *,
        sigma2: float,
        form: str,
        horizon: float,
        chunk_size: int,
        estimator: str,
        coreset_size: int,
    ):
        super().__init__(archives)
        self.sigma2 = sigma2
        self.form = form
        self.horizon = horizon
        self.chunk_size = chunk_size
        self.estimator = estimator
        self.coreset_size = coreset_size
        #: module id -> (the normalized archives the coresets were built from, one coreset per archive).
        self._coresets: Dict[Any, tuple] = {}

    @classmethod
    def from_config(cls, config, *, archives, device) -> "RBFSource":
        return cls(
            archives,
            sigma2=kernel_sigma2(config, archives),
            form=config.rbf_reward_form,
            horizon=config.intrinsic_reward_horizon,
            chunk_size=config.rbf_chunk_size,
            estimator=config.rbf_estimator,
            coreset_size=config.rbf_coreset_size,
        )

    def coresets(self, module_id, module) -> list:
        """One coreset per normalized archive, rebuilt only when the normalized archives change."""
        archives = self.archives.normalized(module_id, module)
        cached = self._coresets.get(module_id)
        if cached is None or cached[0] is not archives:
            cached = (archives, [build_rbf_coreset(a, size=self.coreset_size) for a in archives])
            self._coresets[module_id] = cached
        return cached[1]

    def rewards_against(self, states, prev_states, module_id, module, archives) -> torch.Tensor:
        # The coreset estimator scores against each archive's coreset, the exact one against the archive itself.
        if self.estimator == RBF_ESTIMATOR_CORESET:
            reward, targets = rbf_coreset_intrinsic_reward, self.coresets(module_id, module)
        else:
            reward, targets = rbf_intrinsic_reward, archives
        columns = [
            reward(states, target, sigma2=self.sigma2, form=self.form, horizon=self.horizon, chunk_size=self.chunk_size)
            for target in targets
        ]
        return torch.stack(columns, dim=-1) if columns else states.new_zeros((len(states), 0))
