"""Reward switching instead of gradient descent-ascent: RSPO (Zhou et al. 2022) and the paper's filter ablation.

With ``constraint_mode="filter"`` there is no Lagrangian and no dual step. Each trajectory tau of the
batch is judged against each archive j by its own diversity ``D_j(tau)`` (its intrinsic rewards against
archive j, aggregated by ``diversity_aggregate`` as for the batch's ``D_j``):

- ``novel_j(tau) = D_j(tau) >= delta``;
- the task reward of tau is kept only if tau is novel against *every* archive, else it is 0
  (RSPO Sec. 4: "reward switching"; the paper's filter ablation, Sec. 6.3, App. D.4);
- the intrinsic reward against archive j (weighted by ``alpha * lambda_j`` with the multipliers fixed at
  ``multiplier_init``) is, with ``filter_intrinsic``:

  - ``"rejected"``: kept on the trajectories that are *not* novel against archive j, 0 on the others:
    the switch of RSPO's paper (a rejected trajectory is trained on the novelty objective only);
  - ``"rejection_rate"``: kept on every trajectory, scaled by the batch's fraction of trajectories that
    are not novel against archive j: the authors' RSPO code by default (``rspo/multi_agent/agent.py``,
    ``use_dynamic_prediction_alpha``: ``alphas[2] = 1 - efficiency_ref``, no exploration filter), which
    also gives novel trajectories an exploration term while the archive still rejects many;
  - ``"every"``: kept on every trajectory, unscaled: the filter ablation's example
    (``tuned_examples/navigation_4_filter.yaml``). With a positive novelty (log-form RBF, WD) the strict
    switch pays a rejected trajectory an intrinsic reward that a novel one does not get, so an episode
    that ends novel but off a goal earns less than one that stays near an archive: the switch would
    reward failing the filter. Keeping the intrinsic reward everywhere removes that incentive.

A trajectory with no scored step (e.g. an unfinished chunk with ``intrinsic_reward_at="episode_end"``)
is not judged: it keeps its task reward and gets no intrinsic weight change.

The authors' code judges a trajectory by the discounted sum (gamma 0.995) of its per-step novelty; here it
is the package's ``D_j(tau)`` (sum or per-step mean), so one ``delta`` means the same under GDA and
switching. An episode split across two batches is judged per chunk, on the steps each batch holds.

Pure numpy, no Ray. This is the one rule both the filter ablation and RSPO use.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from rllib_sipo.diversity.episode_diversity import aggregate_episodes

#: Accepted ``constraint_mode`` values: "lagrangian" (SIPO's GDA, Eq. 6) or "filter" (reward switching).
CONSTRAINT_MODES = ("lagrangian", "filter")
#: Accepted ``filter_intrinsic`` values (see the module docstring).
FILTER_INTRINSIC = ("rejected", "rejection_rate", "every")


@dataclass(frozen=True)
class SwitchMasks:
    """The switching decision of a batch of ``n`` trajectories against ``K`` archives."""

    judged: np.ndarray  # (n,) bool: the trajectory has a scored step (a finite novelty)
    novel: np.ndarray  # (n, K) bool: D_j(tau) >= delta (False where not judged)
    task: np.ndarray  # (n,) float32: 1 keeps the task reward, 0 removes it
    intrinsic: np.ndarray  # (n, K) float32: factor of r_int_j


def trajectory_novelty(per_step: np.ndarray, lengths: Sequence[int], scored: np.ndarray, aggregate: str) -> np.ndarray:
    """``(n, K)``: each trajectory's ``D_j(tau)`` from its per-step rewards ``(sum T_i, K)``.

    Only scored steps count; a trajectory without one gets NaN.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    chunk = np.repeat(np.arange(len(lengths)), lengths)
    scored = np.asarray(scored, dtype=bool)
    per_step = np.asarray(per_step, dtype=np.float64).reshape(len(chunk), -1)
    return aggregate_episodes(per_step[scored], chunk[scored], len(lengths), aggregate)


def reward_switch(novelty: np.ndarray, delta: float, *, intrinsic: str = "rejected") -> SwitchMasks:
    """The masks of :class:`SwitchMasks` for trajectory novelties ``(n, K)`` (NaN = not judged)."""
    if intrinsic not in FILTER_INTRINSIC:
        raise ValueError(f"filter_intrinsic={intrinsic!r}; choose one of {FILTER_INTRINSIC}.")
    novelty = np.asarray(novelty, dtype=np.float64)
    if novelty.ndim != 2:
        raise ValueError(f"novelty must be (trajectories, archives), got shape {novelty.shape}.")
    judged = np.all(np.isfinite(novelty), axis=1)
    novel = np.zeros(novelty.shape, dtype=bool)
    novel[judged] = novelty[judged] >= delta
    task = np.where(judged, novel.all(axis=1), True).astype(np.float32)
    if intrinsic == "rejected":
        factor = np.where(judged[:, None], ~novel, 1.0)
    elif intrinsic == "every":
        factor = np.ones(novelty.shape)
    else:
        rate = 1.0 - novel[judged].mean(axis=0) if judged.any() else np.ones(novelty.shape[1])
        factor = np.broadcast_to(rate, novelty.shape)
    return SwitchMasks(judged=judged, novel=novel, task=task, intrinsic=np.asarray(factor, dtype=np.float32))
