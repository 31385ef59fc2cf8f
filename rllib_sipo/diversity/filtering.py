"""The filter ablation: RSPO-style trajectory filtering in place of SIPO's dual ascent (paper Sec. 6.3, Table 5).

SIPO turns the constraint ``D_j >= delta`` (Eq. 2) into a Lagrangian and learns the multipliers by
gradient ascent (Eq. 6). The *filter* ablation ("replacing GDA with the filtering-based method",
Sec. 6.3; App. D.4: every other hyperparameter as in the WD setting) enforces it per trajectory instead,
as RSPO's reward switching does (Zhou et al., 2022): an episode whose own diversity ``D_j`` against
some archive ``j`` is below ``delta`` is *not novel enough* and gets no task reward, so it trains on the
intrinsic objective only; a novel episode keeps its task reward. Nothing is learned about the
multipliers: the intrinsic rewards of every episode weigh ``alpha * lambda_j`` with ``lambda_j`` held at
``lambda_init`` (the tuned examples use the WD setting's ``lambda_max``, the strongest weight its dual
ascent can reach).

Why every episode keeps its intrinsic reward (not only the filtered ones, as a strict switch would):
with a positive novelty (the log-form RBF, Eq. 8's critic) a switch would pay the filtered episodes an
intrinsic reward and the novel ones none beyond their task reward, so an episode that ends novel but
off a goal would earn less than one that stays close to an archive: the switch would reward failing
the filter.

An episode's ``D_j`` is its own intrinsic return under ``diversity_aggregate`` (the sum, or the mean
per scored state) over the steps the batch holds of it. A chunk with no scored state (a running
episode with ``intrinsic_reward_at="episode_end"``) is not judged and keeps its task reward. Pure numpy,
no Ray.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from rllib_sipo.diversity.episode_diversity import check_aggregate

#: Accepted ``constraint_mode`` values: SIPO's GDA (Eq. 6) or the filter ablation (this module).
CONSTRAINT_MODES = ("lagrangian", "filter")


def chunk_diversities(rewards: np.ndarray, lengths: Sequence[int], scored: np.ndarray, aggregate: str) -> np.ndarray:
    """Per episode chunk and archive, ``D_j`` of its scored per-step ``rewards`` ``(sum T_i, K)``: ``(n_chunks, K)``.

    ``lengths``: real steps per chunk, laid end to end in ``rewards``; ``scored``: ``(sum T_i,)`` which
    steps the intrinsic reward scored. ``"sum"`` sums them, ``"mean"`` averages them; NaN for a chunk
    with no scored step.
    """
    check_aggregate(aggregate)
    rewards = np.asarray(rewards, dtype=np.float64)
    lengths = np.asarray(lengths, dtype=np.int64)
    scored = np.asarray(scored, dtype=bool)
    if rewards.ndim != 2 or len(rewards) != int(lengths.sum()) or scored.shape != (len(rewards),):
        raise ValueError(
            f"chunk_diversities: rewards {rewards.shape}, scored {scored.shape} and lengths summing to "
            f"{int(lengths.sum())} must describe the same steps; pass (sum T_i, K), (sum T_i,) and T_i per chunk."
        )
    chunk = np.repeat(np.arange(len(lengths)), lengths)[scored]
    sums = np.zeros((len(lengths), rewards.shape[1]))
    np.add.at(sums, chunk, rewards[scored])
    counts = np.bincount(chunk, minlength=len(lengths)).astype(np.float64)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        values = sums / counts if aggregate == "mean" else sums
    return np.where(counts > 0, values, np.nan)


def below_threshold(diversities: np.ndarray, delta: float) -> np.ndarray:
    """``(n_chunks, K)`` bool: ``D_j < delta`` (the constraint of archive ``j`` fails); NaN (not judged) is not below."""
    diversities = np.asarray(diversities, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        return np.nan_to_num(diversities, nan=np.inf) < delta


def novel_episodes(diversities: np.ndarray, delta: float) -> np.ndarray:
    """``(n_chunks,)`` bool: the chunk is novel enough against every archive (keeps its task reward)."""
    return ~below_threshold(diversities, delta).any(axis=1)


def task_reward_mask(novel: Sequence[bool], lengths: Sequence[int]) -> np.ndarray:
    """Per step ``(sum T_i,)`` float32: 1.0 on the steps of novel chunks, 0.0 on the filtered ones."""
    return np.repeat(np.asarray(novel, dtype=np.float32), np.asarray(lengths, dtype=np.int64))
