"""How one episode's intrinsic rewards become its diversity ``D_j`` (paper Sec. 5.2), and which states count.

Sec. 5.2 defines ``D_S(pi_i, pi_j) = E[sum_{h=1}^{H} r_int(s_h)]`` with rewards scaled by ``1/H``
(Eq. 7, 8): for episodes of the full horizon ``H`` that is the *mean* reward per step. When
episodes end early (a goal is reached), the two readings part:

- ``"sum"``: ``D = sum_t r_t`` (Eq. 7/8 summed over the episode's actual length). Length-dependent:
  with a positive novelty (log-form RBF, WD) a policy raises ``D`` by wandering longer, and early,
  long random episodes put ``D`` far above any threshold tuned on short converged ones (issue 15).
- ``"mean"``: ``D = (1/T) sum_t r_t``, the mean reward per scored step. Length-independent: an
  episode's ``D`` says how far its states are from the archive, not how many there are. The
  authors' code measures the same per-step quantity: it sums the intrinsic reward over its rollout
  buffer and compares the sum with ``threshold * buffer_length`` (``rkhspo.py``, ``wdpo.py``), i.e. the
  mean reward per step of the batch against a per-step threshold. Training pays each step ``r_t / T``.
- ``"excess"``: ``D`` as ``"mean"``, but training pays each step ``r_t - delta``, its excess over the
  threshold, undivided. ``D >= delta`` holds exactly when ``sum_t (r_t - delta) >= 0``, so the
  constraint is the same; the reward is Markov, where ``r_t / T`` is not: from the middle of an episode
  the cost still to come under ``r_t / T`` is the whole budget times the share of steps left, and
  ending the episode now cuts it to zero, so a policy on a survival task learns to fail at once
  (CartPole: the pole dropped within 10 steps, docs/results/own_envs.md). Under the excess, ending
  early only saves the steps spent *below* the threshold, against the task's reward for those steps.

Start-of-episode states: every policy starts in the same states, so their novelty is the same for
every policy and only dilutes ``D``; the authors' code drops the states of the first 5% of an
average episode from each archive (``warmup_fraction: 0.05``): :func:`episode_start_mask`.

Pure numpy, no Ray.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

#: Accepted ``diversity_aggregate`` values (see the module docstring).
EPISODE_AGGREGATES = ("mean", "sum", "excess")
#: The aggregates whose ``D`` is the mean reward per scored step (they differ in what training pays).
PER_STEP_AGGREGATES = ("mean", "excess")
#: Fraction of an average episode whose first states the authors' code drops from archives.
AUTHORS_START_FRACTION = 0.05


def check_aggregate(aggregate: str) -> None:
    if aggregate not in EPISODE_AGGREGATES:
        raise ValueError(
            f"diversity_aggregate={aggregate!r} is not an episode aggregate; choose one of {EPISODE_AGGREGATES} "
            "('mean': reward per step, length-independent; 'sum': episode sum, Eq. 7/8 over the actual length; "
            "'excess': D per step as 'mean', each step paid its excess over delta)."
        )


def aggregate_episode(rewards: np.ndarray, aggregate: str) -> float:
    """One episode's ``D`` from its per-step intrinsic rewards: their mean or sum (NaN for no steps)."""
    check_aggregate(aggregate)
    rewards = np.asarray(rewards, dtype=np.float64).reshape(-1)
    if rewards.size == 0:
        return float("nan")
    return float(rewards.mean() if aggregate in PER_STEP_AGGREGATES else rewards.sum())


def aggregate_episodes(
    per_step: np.ndarray, episode_index: np.ndarray, num_episodes: int, aggregate: str
) -> np.ndarray:
    """Per-episode ``D`` of rows ``per_step`` ``(N,)`` or ``(N, K)`` labelled by ``episode_index`` ``(N,)``.

    Returns ``(num_episodes,)`` or ``(num_episodes, K)``; an episode with no rows gets NaN.
    """
    check_aggregate(aggregate)
    per_step = np.asarray(per_step, dtype=np.float64)
    squeeze = per_step.ndim == 1
    values = per_step[:, None] if squeeze else per_step
    sums = np.zeros((num_episodes, values.shape[1]))
    np.add.at(sums, np.asarray(episode_index, dtype=np.int64), values)
    counts = np.bincount(np.asarray(episode_index, dtype=np.int64), minlength=num_episodes).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_step_mean = aggregate in PER_STEP_AGGREGATES
        out = sums / counts[:, None] if per_step_mean else np.where(counts[:, None] > 0, sums, np.nan)
    return out[:, 0] if squeeze else out


def episode_start_mask(episode_ids: Sequence[int], timesteps: Sequence[int], fraction: float) -> np.ndarray:
    """Archive rows to keep: those with ``timestep > fraction * mean episode length`` (authors' ``warmup_mask``).

    ``timesteps`` are 1-based (row ``t`` is the state reached by step ``t - 1``, as in the archive
    format). ``fraction = 0`` keeps every row; an episode shorter than the cut loses all its rows.
    """
    if not (isinstance(fraction, (int, float)) and not isinstance(fraction, bool) and 0.0 <= fraction < 1.0):
        raise ValueError(
            f"archive_start_fraction={fraction!r} must be a number in [0, 1); "
            f"e.g. {AUTHORS_START_FRACTION} (the authors' code) or 0 to keep every state."
        )
    episode_ids = np.asarray(episode_ids)
    timesteps = np.asarray(timesteps)
    if episode_ids.shape != timesteps.shape:
        raise ValueError(f"episode_ids {episode_ids.shape} and timesteps {timesteps.shape} must align (one per row).")
    if fraction == 0.0 or len(timesteps) == 0:
        return np.ones(len(timesteps), dtype=bool)
    mean_length = len(timesteps) / len(np.unique(episode_ids))
    return timesteps > fraction * mean_length
