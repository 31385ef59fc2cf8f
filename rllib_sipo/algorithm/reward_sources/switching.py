"""Reward switching, applied after any source: RSPO (Zhou et al. 2022, App. D.3) and the filter ablation (Sec. 6.3).

With ``constraint_mode="filter"`` the ``IntrinsicRewards`` piece hands each module's rewards, after the
source, the cap, the gate and the aggregate, to :meth:`RewardSwitch.apply`: every chunk is judged by its
own ``D_j(tau)`` against ``delta`` (:func:`~rllib_sipo.diversity.reward_switching.reward_switch`, the rule
and the ``filter_intrinsic`` choices), its intrinsic rewards are switched and a per-step task-reward mask
is returned, which ``MultiHeadGAE`` applies to the env reward. The source does not know about it: RSPO
is the CE source plus this switch, the filter ablation a state source plus it. There is no dual step
(the multipliers stay at ``multiplier_init``).

Learner metrics (``reduce="sum"``): ``sipo_num_judged_trajectories``, ``sipo_num_accepted_trajectories``
and ``sipo_num_novel_trajectories_j``; the driver reports ``accepted_fraction`` and ``novel_fraction_j``
(:meth:`RewardSwitch.result_metrics`).
"""

from __future__ import annotations

import math
from typing import Dict, Optional, Sequence, Type

import numpy as np

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.reward_sources.base import Peek
from rllib_sipo.diversity.reward_switching import CONSTRAINT_MODES, reward_switch, trajectory_novelty

#: The ``constraint_mode`` that switches rewards (the other, "lagrangian", is SIPO's GDA, Eq. 6).
SWITCHING_MODE = "filter"


class RewardSwitch:
    """The switch of one learner: ``delta``, ``filter_intrinsic`` and the ``diversity_aggregate`` of ``D_j(tau)``."""

    def __init__(self, *, delta: Optional[float], filter_intrinsic: str, aggregate: str):
        if delta is None:
            raise ValueError("IntrinsicRewards: constraint_mode='filter' needs delta.")
        self.delta = delta
        self.filter_intrinsic = filter_intrinsic
        self.aggregate = aggregate

    @classmethod
    def from_config(cls, config) -> "RewardSwitch":
        return cls(delta=config.delta, filter_intrinsic=config.filter_intrinsic, aggregate=config.diversity_aggregate)

    def apply(
        self,
        per_step: np.ndarray,
        rewards: np.ndarray,
        lengths: Sequence[int],
        scored: np.ndarray,
        module_id,
        metrics,
    ):
        """Reward switching of one module's chunks: :func:`~rllib_sipo.diversity.reward_switching.reward_switch`
        on each chunk's own ``D_j(tau)`` (from the unscaled ``per_step`` rewards ``(sum T_i, K)``, aggregated
        like ``D_j``). Returns the switched intrinsic ``rewards`` ``(sum T_i, K)`` and the per-step
        task-reward mask ``(sum T_i,)``."""
        novelty = trajectory_novelty(per_step, lengths, scored, self.aggregate)
        masks = reward_switch(novelty, self.delta, intrinsic=self.filter_intrinsic)
        step_chunk = np.repeat(np.arange(len(lengths)), lengths)
        if metrics is not None:
            metrics.log_value((module_id, C.NUM_JUDGED_TRAJECTORIES), int(masks.judged.sum()), reduce="sum")
            accepted = int((masks.judged & (masks.task > 0)).sum())
            metrics.log_value((module_id, C.NUM_ACCEPTED_TRAJECTORIES), accepted, reduce="sum")
            for j in range(masks.novel.shape[1]):
                key = C.per_archive_key(C.NUM_NOVEL_TRAJECTORIES, j + 1)
                metrics.log_value((module_id, key), int(masks.novel[:, j].sum()), reduce="sum")
        switched = (rewards * masks.intrinsic[step_chunk]).astype(np.float32)
        return switched, masks.task[step_chunk]

    @staticmethod
    def result_metrics(peek: Peek, num_archives: int) -> Dict[str, float]:
        """This iteration's fraction of judged trajectories that kept their task reward (``accepted_fraction``)
        and that were novel against archive j (``novel_fraction_j``), from the learners' summed counts (NaN
        when none was judged)."""
        judged = peek(C.NUM_JUDGED_TRAJECTORIES)
        counts = {C.ACCEPTED_FRACTION: peek(C.NUM_ACCEPTED_TRAJECTORIES)}
        for j in range(1, num_archives + 1):
            key = C.per_archive_key(C.NOVEL_FRACTION, j)
            counts[key] = peek(C.per_archive_key(C.NUM_NOVEL_TRAJECTORIES, j))
        return {key: count / judged if judged else math.nan for key, count in counts.items()}


def reward_switch_class(constraint_mode: str) -> Optional[Type[RewardSwitch]]:
    """:class:`RewardSwitch` for ``constraint_mode="filter"``, None for ``"lagrangian"`` (no switching)."""
    if constraint_mode not in CONSTRAINT_MODES:
        raise ValueError(
            f"constraint_mode={constraint_mode!r} is not one of {CONSTRAINT_MODES}. Fix: 'lagrangian' (SIPO's "
            "GDA, Eq. 6) or 'filter' (reward switching: RSPO and the filter ablation)."
        )
    return RewardSwitch if constraint_mode == SWITCHING_MODE else None


def build_reward_switch(config) -> Optional[RewardSwitch]:
    """The learner's switch under ``config`` (None without reward switching)."""
    switch = reward_switch_class(config.constraint_mode)
    return None if switch is None else switch.from_config(config)
