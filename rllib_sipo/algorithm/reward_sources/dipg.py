"""DIPG's reward source (Masood & Doshi-Velez 2019; App. D.3): MMD witness rewards against the closest archive.

Column j of a scored step is the witness of ``MMD^2(P, Q_j)`` at the reached state,
``2 (mu_P(s) - mu_Qj(s)) / H`` (:func:`~rllib_sipo.diversity.mmd.mmd_witness_rewards`), with SIPO-RBF's
kernel, ``mu_P`` over this module's scored states of the batch and ``mu_Qj`` over archive j. DIPG has
no threshold and no dual step (``takes_dual_step = False``): after every module's rewards,
:meth:`DIPGSource.end_batch` sets each module's multipliers to the one-hot choice of the archive with
the smallest ``MMD^2`` (:func:`~rllib_sipo.diversity.mmd.closest_archive_weights`), which
``MultiHeadGAE`` then reads as the weights, so the loss acts against that archive only. With several
learners the choice is made from every shard's ``MMD^2`` (:func:`mmd2_over_learners`), the same on all.

Learner metrics (``reduce="sum"``): ``sipo_mmd2_j`` (this shard's ``MMD^2``) and
``sipo_closest_archive_count_j``; the driver reports them as ``mmd2_j`` and ``closest_fraction_j``
(:meth:`DIPGSource.option_metrics`).
"""

from __future__ import annotations

import math
from typing import Any, Dict, Optional

import torch

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.reward_sources.base import Peek, RewardSource, SourceInput
from rllib_sipo.algorithm.reward_sources.sipo_rbf import kernel_sigma2
from rllib_sipo.diversity.mmd import closest_archive_weights, mmd_witness_rewards, self_similarity


def mmd2_over_learners(rl_module, batch_mmd2: Dict[str, Any]) -> Dict[str, torch.Tensor]:
    """DIPG's ``(K,)`` MMD^2 per module, from this learner's shard alone or, with several learners, agreed on.

    ``batch_mmd2``: module id -> (this shard's MMD^2, its number of scored states). With ``num_learners > 1``
    each learner's connector sees one shard of the batch, so shards could choose different "closest"
    archives; here the shards' MMD^2 are averaged, weighted by their scored states, with one
    ``torch.distributed.all_reduce`` per batch over every SIPO module of the MultiRLModule (the same
    tensor shape on every learner, also where a shard lacks a module), as RLlib's own update plan syncs.
    Modules no learner scored a state for get NaNs (their choice is kept).
    """
    if not (
        torch.distributed.is_available()
        and torch.distributed.is_initialized()
        and torch.distributed.get_world_size() > 1
    ):
        return {mid: mmd2 for mid, (mmd2, _) in batch_mmd2.items()}
    # Archives per SIPO module, in one order on every learner.
    archives = {mid: getattr(rl_module[mid].unwrapped(), "num_archives", 0) for mid in sorted(rl_module.keys())}
    archives = {mid: k for mid, k in archives.items() if k}
    width = max(archives.values())
    device = next(iter(rl_module[next(iter(archives))].unwrapped().buffers())).device
    sums = torch.zeros((len(archives), width + 1), dtype=torch.float64, device=device)
    for row, mid in enumerate(archives):
        mmd2, count = batch_mmd2.get(mid, (None, 0))
        if count:  # a shard without scored states has NaN MMD^2 and adds nothing
            sums[row, : len(mmd2)] = mmd2.to(torch.float64) * count
            sums[row, width] = count
    torch.distributed.all_reduce(sums)
    agreed = {}
    for row, (mid, k) in enumerate(archives.items()):
        count = sums[row, width]
        agreed[mid] = sums[row, :k] / count if count > 0 else torch.full((k,), math.nan, device=device)
    return agreed


class DIPGSource(RewardSource):
    """``diversity_measure="mmd"``: witness rewards and ``MMD^2`` per archive; the closest archive's weight."""

    measure = "mmd"
    takes_dual_step = False

    def __init__(self, archives, *, sigma2: float, horizon: float, chunk_size: int):
        self.archives = archives
        self.sigma2 = sigma2
        self.horizon = horizon
        self.chunk_size = chunk_size
        #: module id -> (the normalized archives, their self-similarities ``mean k(y, y')``).
        self._self_similarities: Dict[Any, tuple] = {}
        #: This batch's module id -> ((K,) MMD^2 of this shard, its number of scored states).
        self._batch_mmd2: Dict[Any, tuple] = {}

    @classmethod
    def from_config(cls, config, *, archives, device) -> "DIPGSource":
        return cls(
            archives,
            sigma2=kernel_sigma2(config, archives),
            horizon=config.intrinsic_reward_horizon,
            chunk_size=config.rbf_chunk_size,
        )

    def archive_self_similarities(self, module_id, module) -> list:
        """``mean k(y, y')`` over each normalized archive (the archive-only term of ``MMD^2``), computed once
        per module and normalized archives (``O(M^2)`` per archive, at the first batch)."""
        archives = self.archives.normalized(module_id, module)
        cached = self._self_similarities.get(module_id)
        if cached is None or cached[0] is not archives:
            values = [self_similarity(a, sigma2=self.sigma2, chunk_size=self.chunk_size) for a in archives]
            cached = (archives, values)
            self._self_similarities[module_id] = cached
        return cached[1]

    def begin_batch(self) -> None:
        self._batch_mmd2 = {}

    def scored_rewards(self, batch: SourceInput) -> Optional[torch.Tensor]:
        """``(n_scored, K)`` witness rewards; also keeps this shard's ``MMD^2`` for :meth:`end_batch` (NaN
        without a scored state)."""
        with torch.no_grad():
            rewards, mmd2 = mmd_witness_rewards(
                batch.states[batch.chosen],
                self.archives.normalized(batch.module_id, batch.module),
                sigma2=self.sigma2,
                archive_self_similarities=self.archive_self_similarities(batch.module_id, batch.module),
                horizon=self.horizon,
                chunk_size=self.chunk_size,
            )
        self._batch_mmd2[batch.module_id] = (mmd2, int(batch.chosen.numel()))
        return rewards

    def end_batch(self, rl_module, metrics) -> None:
        """DIPG acts against the closest archive: each module's multipliers become the one-hot choice
        (smallest MMD^2) of :func:`mmd2_over_learners`, so every learner picks the same archive."""
        batch_mmd2 = self._batch_mmd2
        for module_id, mmd2 in mmd2_over_learners(rl_module, batch_mmd2).items():
            module = rl_module[module_id].unwrapped()
            weights = closest_archive_weights(mmd2)
            if not bool(weights.any()):
                continue  # no scored state on any learner: keep the previous choice
            module.set_lambdas(weights)
            if metrics is not None and module_id in batch_mmd2:  # each learner reports its own shard's batch
                own = batch_mmd2[module_id][0].tolist()
                for j, (value, weight) in enumerate(zip(own, weights.tolist()), start=1):
                    metrics.log_value((module_id, C.per_archive_key(C.MMD2_BATCH, j)), float(value), reduce="sum")
                    metrics.log_value((module_id, C.per_archive_key(C.CLOSEST_ARCHIVE_COUNT, j)), weight, reduce="sum")

    @classmethod
    def option_metrics(cls, peek: Peek, j: int, num_archives: int) -> Dict[str, float]:
        """``mmd2_j``: the mean over learner batches of their ``MMD^2`` against archive j; ``closest_fraction_j``:
        the fraction of learner batches that chose archive j."""
        batches = sum(peek(C.per_archive_key(C.CLOSEST_ARCHIVE_COUNT, k)) for k in range(1, num_archives + 1))
        mmd2 = peek(C.per_archive_key(C.MMD2_BATCH, j))
        closest = peek(C.per_archive_key(C.CLOSEST_ARCHIVE_COUNT, j))
        return {
            C.MMD2: mmd2 / batches if batches else math.nan,
            C.CLOSEST_FRACTION: closest / batches if batches else math.nan,
        }
