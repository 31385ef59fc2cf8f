"""Learner connector piece 2 of 3: one intrinsic reward per timestep and per archive.

Position: right after ``AddOneTsToEpisodesAndTruncate`` (so every episode chunk already has its
artificial extra timestep) and before RLlib's batching pieces.
Reads: ``shared_data`` written by :class:`~rllib_sipo.algorithm.connectors.DiversityFeatures`; the
archives (:class:`~rllib_sipo.algorithm.archive_states.ArchiveStates`, shared with the learner's
WD critic loss), the module's normalization bounds and WD critics.
Writes, per single-agent episode chunk of T real steps (T + 1 rows):

* ``INTRINSIC_REWARDS`` ``(T + 1, K)``: ``r_int_j`` of step t against archive j, from the learner's
  reward source (:mod:`rllib_sipo.algorithm.reward_sources`, one per ``diversity_measure``: the reached
  state ``s_{t+1}`` under RBF Eq. 7, WD Eq. 8 or DIPG's MMD witness; the action ``a_t`` under CE, App.
  D.3-D.4); 0 on the artificial row. With ``intrinsic_reward_at="episode_end"`` only the final state of
  an ended episode is scored (App. D.1, navigation).
* ``TASK_REWARD_MASK`` ``(T + 1,)`` (``constraint_mode="filter"`` only): 1 if the chunk keeps its task
  reward, else 0; ``INTRINSIC_REWARDS`` are then the switched ones
  (:class:`~rllib_sipo.algorithm.reward_sources.RewardSwitch`, after the source, cap and aggregate).
* ``FEATURES`` ``(T + 1, D)`` and ``SCORED_MASK`` ``(T + 1,)`` (when the source ``trains_critics``:
  SIPO-WD with critics): the normalized scored states, so the learner trains each critic on exactly the
  states it rewards.

What differs between measures lives in the source: its per-state rewards, its caches, what it computes
over every module's input before scoring any (DvD's population ``log det K``, ``prepare_batch``) and what it
does after the batch (DIPG sets the multipliers to the closest archive's one-hot weights,
:mod:`rllib_sipo.algorithm.reward_sources.dipg`). This piece does what every measure shares: which steps
are scored, the cap, the ``intrinsic_min_return`` gate, the aggregate, the sums behind ``D_j``, the switch.

Metrics (per module, ``reduce="sum"``, so they add up over learners): ``sipo_episode_diversity_sum_j``
(sum over complete episodes of their intrinsic return against archive j),
``sipo_num_complete_episodes``, and the sum/count behind ``sipo_intrinsic_reward_mean_j`` (all
before any switching); the switch's and the source's own (``constraint_mode="filter"``:
``sipo_num_judged_trajectories``, ``sipo_num_accepted_trajectories``, ``sipo_num_novel_trajectories_j``;
"mmd": ``sipo_mmd2_j`` and ``sipo_closest_archive_count_j``).

The row bookkeeping is plain numpy, unit-tested on hand-built inputs: :func:`scored_rows` (which
feature row each step reaches, which steps are scored), :func:`pad_chunks` (one zero row per chunk
for the artificial step) and :func:`diversity_sums` (the sums behind ``D_j``).
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
import torch
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.utils.annotations import override

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.archive_states import ArchiveStates
from rllib_sipo.algorithm.joint_population import PeerStates, member_index
from rllib_sipo.algorithm.reward_sources import RewardSource, RewardSwitch, SourceInput
from rllib_sipo.algorithm.reward_sources.base import episode_key
from rllib_sipo.diversity.episode_diversity import check_aggregate


@dataclass(frozen=True)
class ScoredRows:
    """Where one module's per-step rewards come from, for its episode chunks laid end to end.

    Chunk i has ``T_i`` real steps and ``T_i + 1`` feature rows (states ``s_0..s_T``); the rows of
    all chunks are concatenated. ``reached[n]`` is the feature row of the state ``s_{t+1}`` that
    step n (step t of its chunk) reaches, so ``reached[n] - 1`` is ``s_t``; ``scored[n]`` says
    whether the intrinsic reward scores that state (else its reward is 0).
    """

    lengths: np.ndarray  # (n_chunks,) int64: T_i
    reached: np.ndarray  # (sum T_i,) int64
    scored: np.ndarray  # (sum T_i,) bool


def scored_rows(lengths: Sequence[int], ends: Sequence[bool], *, episode_end_only: bool) -> ScoredRows:
    """The :class:`ScoredRows` of chunks with ``lengths`` real steps.

    Every step is scored (Alg. 1), or with ``episode_end_only`` only the last step of a chunk that
    ends its episode (``ends[i]``: terminated or env-truncated; App. D.1, navigation).
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    chunk_of_step = np.repeat(np.arange(len(lengths)), lengths)
    # Step n of chunk i sits at row n + i of the concatenated steps (each earlier chunk adds one
    # row, its s_0); the state it reaches is the next row.
    reached = np.arange(int(lengths.sum()), dtype=np.int64) + chunk_of_step + 1
    scored = np.ones(len(reached), dtype=bool)
    if episode_end_only:
        scored[:] = False
        last_steps = np.cumsum(lengths) - 1
        scored[last_steps[np.asarray(ends, dtype=bool) & (lengths > 0)]] = True
    return ScoredRows(lengths=lengths, reached=reached, scored=scored)


def pad_chunks(values: np.ndarray, lengths: Sequence[int]) -> List[np.ndarray]:
    """Splits per-step ``values`` ``(sum T_i, ...)`` into chunks of ``T_i + 1`` rows, the last row 0
    (the artificial timestep ``AddOneTsToEpisodesAndTruncate`` appended, masked out of the loss)."""
    chunks, offset = [], 0
    for length in lengths:
        padded = np.zeros((length + 1,) + values.shape[1:], values.dtype)
        padded[:length] = values[offset : offset + length]
        chunks.append(padded)
        offset += length
    return chunks


@dataclass(frozen=True)
class DiversitySums:
    """One module's batch sums behind ``D_j`` and ``intrinsic_reward_mean_j`` (summed over learners)."""

    num_complete_episodes: int
    episode_diversity_sum: np.ndarray  # (K,): sum over complete episodes of sum_t r_int_j
    num_scored_states: int
    intrinsic_reward_sum: np.ndarray  # (K,): sum of r_int_j over the scored steps
    #: (K,) with ``diversity_quantile`` q: the q-quantile over complete episodes of their intrinsic return
    #: (NaN without a complete episode); None otherwise.
    episode_diversity_quantile: Optional[np.ndarray] = None


def chunk_sums(values: np.ndarray, lengths: Sequence[int]) -> np.ndarray:
    """Per chunk, the float64 sum of its rows of per-step ``values`` ``(sum T_i, K)``: ``(num_chunks, K)``."""
    values = np.asarray(values, dtype=np.float64)
    values = values[:, None] if values.ndim == 1 else values
    sums = np.zeros((len(lengths), values.shape[1]))
    np.add.at(sums, np.repeat(np.arange(len(lengths)), lengths), values)
    return sums


def whole_episode_diversity(
    episode_ids: Sequence[Any],
    t_started: Sequence[int],
    ends: Sequence[bool],
    rewards: np.ndarray,
    rows: ScoredRows,
    running: Dict[Any, Tuple[np.ndarray, int]],
    aggregate: str,
) -> Tuple[np.ndarray, np.ndarray]:
    """Per chunk, the ``D`` of its whole episode (Sec. 5.2: ``sum_h r_int(s_h)``, or its mean per scored step
    with ``aggregate="mean"``) where the chunk ends an episode this learner saw from ``t = 0``, and whether it did.

    An episode longer than one batch's rollout fragment (MiniGrid's 256 steps against 250 steps per env
    per batch) never lies in one batch whole; counting only single-chunk episodes then leaves ``D_j``
    NaN and ``lambda_j`` frozen, and otherwise biases ``D_j`` towards short episodes. ``running`` carries,
    by episode id, the per-step reward sum ``(K,)`` and scored-step count of the episodes whose chunks
    did not end yet; the episode's last chunk completes it. ``rewards`` are the undivided per-step rewards
    ``(sum T_i, K)``. An entry whose episode sent no chunk this batch is dropped (every running episode
    sends one per batch, unless another learner got it), so ``running`` stays as large as the envs.
    Returns ``totals`` ``(num_chunks, K)`` (NaN where not complete) and ``complete`` ``(num_chunks,)``.
    """
    check_aggregate(aggregate)
    sums = chunk_sums(rewards, rows.lengths)
    counts = chunk_sums(rows.scored, rows.lengths)[:, 0]
    totals = np.full(sums.shape, np.nan)
    complete = np.zeros(len(sums), dtype=bool)
    seen = set()
    for i, (episode_id, start, ended) in enumerate(zip(episode_ids, t_started, ends)):
        seen.add(episode_id)
        earlier = (np.zeros(sums.shape[1]), 0) if start == 0 else running.pop(episode_id, None)
        if earlier is None:  # began before this learner saw it: not a whole episode
            continue
        total, count = earlier[0] + sums[i], earlier[1] + int(counts[i])
        if not ended:
            running[episode_id] = (total, count)
            continue
        totals[i] = total if aggregate == "sum" else total / max(count, 1)
        complete[i] = True
    for stale in set(running) - seen:
        del running[stale]
    return totals, complete


def diversity_sums(
    rewards: np.ndarray,
    rows: ScoredRows,
    is_complete: Sequence[bool],
    quantile: Optional[float] = None,
    episode_totals: Optional[np.ndarray] = None,
) -> DiversitySums:
    """The sums of per-step ``rewards`` ``(sum T_i, K)``, in float64 (and, given ``quantile``, that quantile
    of the complete episodes' intrinsic returns).

    ``D_j`` (Sec. 5.2: ``E[sum_h r_int_j(s_h)]``) is an expectation over whole episodes, so only
    chunks that complete an episode (``is_complete``) count: with their own rewards' sum, or with
    ``episode_totals`` ``(num_chunks, K)``, their whole episode's ``D`` across batches
    (:func:`whole_episode_diversity`).
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    per_episode = chunk_sums(rewards, rows.lengths) if episode_totals is None else np.asarray(episode_totals)
    complete = np.asarray(is_complete, dtype=bool)
    archives = range(rewards.shape[1])  # column by column: numpy's pairwise sum of a 1-D array
    quantiles = None
    if quantile is not None:
        quantiles = np.array(
            [np.quantile(per_episode[complete, j], quantile) if complete.any() else np.nan for j in archives]
        )
    return DiversitySums(
        num_complete_episodes=int(complete.sum()),
        episode_diversity_sum=np.array([per_episode[complete, j].sum() for j in archives]),
        num_scored_states=int(rows.scored.sum()),
        intrinsic_reward_sum=np.array([rewards[rows.scored, j].sum() for j in archives]),
        episode_diversity_quantile=quantiles,
    )


def episode_divisors(lengths: Sequence[int], t_started: Sequence[int], *, episode_end_only: bool) -> np.ndarray:
    """Per step, the number of scored states of its episode: the ``"mean"`` aggregate divides each reward
    by it (Eq. 7/8 with ``H`` = the episode's own length; :mod:`rllib_sipo.diversity.episode_diversity`).

    Every-step rewards: ``t_started + T_i`` (the episode's length, exact for a chunk that ends its
    episode, the length so far for a running one). Episode-end rewards: 1 (one scored state).
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    if episode_end_only:
        return np.ones(int(lengths.sum()))
    totals = np.maximum(1, np.asarray(t_started, dtype=np.int64) + lengths)
    return np.repeat(totals, lengths).astype(np.float64)


def excess_rewards(per_step: np.ndarray, scored: np.ndarray, delta: float) -> np.ndarray:
    """``diversity_aggregate="excess"``: each scored step is paid ``r_t - delta`` (its excess over the per-step
    threshold), every other step 0 (:mod:`rllib_sipo.diversity.episode_diversity`). ``per_step`` ``(N, K)``,
    ``scored`` ``(N,)``."""
    mask = np.asarray(scored, dtype=bool)[:, None]
    return np.where(mask, per_step - np.float32(delta), np.float32(0.0)).astype(np.float32)


def successful_steps(
    episode_ids: Sequence[Any],
    chunk_returns: Sequence[float],
    done: Sequence[bool],
    lengths: Sequence[int],
    running: Dict[Any, float],
    min_return: float,
) -> np.ndarray:
    """Per step, whether its chunk's intrinsic rewards are paid under ``intrinsic_min_return`` (SMERL's gate).

    A chunk is paid when it ends its episode and the episode's whole task return (this chunk's plus the
    earlier chunks' that ``running`` kept by episode id) is at least ``min_return``: an episode that fails
    the task is no other strategy *for* it, however novel its states. A chunk whose episode goes on is
    not paid (its outcome is not known yet) and adds its return to ``running``.
    """
    paid = []
    for episode_id, chunk_return, ended, length in zip(episode_ids, chunk_returns, done, lengths):
        total = running.pop(episode_id, 0.0) + float(chunk_return)
        if not ended:
            running[episode_id] = total
        paid.append(np.full(int(length), bool(ended) and total >= min_return))
    return np.concatenate(paid) if paid else np.zeros(0, dtype=bool)


def log_diversity_sums(metrics, module_id, sums: DiversitySums) -> None:
    """Logs the sums with ``reduce="sum"``, so they add up over minibatches and learners."""
    metrics.log_value((module_id, C.NUM_COMPLETE_EPISODES), sums.num_complete_episodes, reduce="sum")
    metrics.log_value((module_id, C.NUM_SCORED_STATES), sums.num_scored_states, reduce="sum")
    for j, (diversity, reward) in enumerate(zip(sums.episode_diversity_sum, sums.intrinsic_reward_sum), start=1):
        metrics.log_value((module_id, C.per_archive_key(C.DIVERSITY_SUM, j)), float(diversity), reduce="sum")
        metrics.log_value((module_id, C.per_archive_key(C.INTRINSIC_REWARD_SUM, j)), float(reward), reduce="sum")
    if sums.episode_diversity_quantile is not None:
        # One value per learner batch, averaged over learners (exact with one learner, the default).
        for j, value in enumerate(sums.episode_diversity_quantile, start=1):
            if np.isfinite(value):
                metrics.log_value((module_id, C.per_archive_key(C.DIVERSITY_QUANTILE, j)), float(value), reduce="mean")


class IntrinsicRewards(ConnectorV2):
    def __init__(
        self,
        input_observation_space=None,
        input_action_space=None,
        *,
        archives: ArchiveStates | PeerStates,
        source: RewardSource,
        episode_end_only: bool,
        aggregate: str = "sum",
        quantile: Optional[float] = None,
        novelty_cap: Optional[float] = None,
        min_return: Optional[float] = None,
        switch: Optional[RewardSwitch] = None,
        delta: Optional[float] = None,
        **kwargs,
    ):
        """``archives``: the learner's :class:`ArchiveStates` (already restricted to final states when
        ``episode_end_only``), used to normalize the features; ``source``: the measure's
        :class:`~rllib_sipo.algorithm.reward_sources.RewardSource` (built once by the learner,
        :func:`~rllib_sipo.algorithm.reward_sources.build_reward_source`), which scores the steps against
        each archive; ``aggregate``: ``diversity_aggregate`` (``"mean"`` divides each reward by its episode's
        length, :func:`episode_divisors`); ``quantile``: ``diversity_quantile`` (also log that quantile of the
        complete episodes' intrinsic returns); ``novelty_cap``: ``intrinsic_reward_cap`` (each state's reward
        is at most that many ``|delta|``); ``min_return``: ``intrinsic_min_return`` (:func:`successful_steps`);
        ``switch``: with ``constraint_mode="filter"`` the
        :class:`~rllib_sipo.algorithm.reward_sources.RewardSwitch` applied to each chunk's rewards after all
        of that (None: no switching); ``delta``: the threshold (the cap's unit, ``"excess"``). With PBT
        ``archives`` is the learner's :class:`~rllib_sipo.algorithm.joint_population.PeerStates`: every batch
        first stores each member's scored states there, then scores each member against the others'."""
        super().__init__(input_observation_space, input_action_space, **kwargs)
        self.archives = archives
        self.source = source
        self.episode_end_only = episode_end_only
        check_aggregate(aggregate)
        self.aggregate = aggregate
        self.quantile = quantile
        self.min_return = min_return
        #: intrinsic_min_return: task return so far of the episodes whose chunks did not end yet, by episode id.
        self._running_returns: Dict[Any, float] = {}
        #: D_j across batches: per module, the intrinsic sums of the episodes whose chunks did not end yet.
        self._running_diversity: Dict[Any, Dict[Any, Tuple[np.ndarray, int]]] = {}
        self.novelty_cap = None if novelty_cap is None else float(novelty_cap) * abs(float(delta))
        self.switch = switch
        self.delta = delta

    @override(ConnectorV2)
    def __call__(
        self,
        *,
        rl_module,
        batch: Dict[str, Any],
        episodes: List[Any],
        shared_data: Optional[dict] = None,
        metrics=None,
        **kwargs,
    ) -> Any:
        assert shared_data is not None and C.SHARED_EPISODE_FEATURES in shared_data, (
            "IntrinsicRewards needs DiversityFeatures earlier in the learner pipeline."
        )
        features = shared_data.pop(C.SHARED_EPISODE_FEATURES)
        ends = shared_data.pop(C.SHARED_EPISODE_ENDS)
        sa_episodes = list(self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False))
        assert len(sa_episodes) == len(features), "Episode order changed between SIPO's connector pieces."
        by_module = defaultdict(list)
        for i, episode in enumerate(sa_episodes):
            by_module[episode.module_id or DEFAULT_MODULE_ID].append(i)

        prepared = {}
        for module_id, indices in by_module.items():
            module = rl_module[module_id].unwrapped()
            chunks = [sa_episodes[i] for i in indices]
            rows = scored_rows(
                [len(features[i]) - 1 for i in indices],
                [ends[i] for i in indices],
                episode_end_only=self.episode_end_only,
            )
            assert all(len(e) == n + 1 for e, n in zip(chunks, rows.lengths)), (
                "IntrinsicRewards must run after AddOneTsToEpisodesAndTruncate."
            )
            states = chosen = None
            if self.source.scores_states:
                device = module.lambdas.device
                states = self.archives.normalize(
                    torch.from_numpy(np.concatenate([features[i] for i in indices])).to(device), module
                )
                chosen = torch.from_numpy(rows.reached[rows.scored]).to(device)
            prepared[module_id] = (module, indices, chunks, rows, states, chosen)
        if isinstance(self.archives, PeerStates) and self.source.scores_states:
            # PBT: this batch's scored states of every member are the archives.
            self.archives.set_batch(
                {member_index(mid): states[chosen] for mid, (_, _, _, _, states, chosen) in prepared.items()}
            )

        inputs = {
            module_id: SourceInput(module_id, module, chunks, rows.scored, states=states, chosen=chosen)
            for module_id, (module, _, chunks, rows, states, chosen) in prepared.items()
        }
        self.source.begin_batch()
        self.source.prepare_batch(inputs)  # a measure over the whole population sees every module first (DvD)
        for module_id, (module, indices, chunks, rows, states, _) in prepared.items():
            device = module.lambdas.device
            rewards = torch.zeros((len(rows.reached), module.num_archives), device=device)
            scored_rewards = self.source.scored_rewards(inputs[module_id])
            if scored_rewards is not None:
                rewards[torch.from_numpy(rows.scored).to(device)] = scored_rewards.to(rewards.dtype)
            per_step = rewards.cpu().numpy().astype(np.float32)
            if self.novelty_cap is not None:
                per_step = np.minimum(per_step, np.float32(self.novelty_cap))
            if self.min_return is not None:
                paid = successful_steps(
                    [episode_key(e.id_) for e in chunks],
                    [e.get_return() for e in chunks],
                    [ends[i] for i in indices],
                    rows.lengths,
                    self._running_returns,
                    self.min_return,
                )
                per_step = per_step * paid[:, None].astype(np.float32)
            else:
                paid = None
            rewards_np = per_step
            if self.aggregate == "mean":
                divisors = episode_divisors(
                    rows.lengths, [e.t_started for e in chunks], episode_end_only=self.episode_end_only
                )
                rewards_np = (per_step / divisors[:, None]).astype(np.float32)
            elif self.aggregate == "excess" and module.num_archives:
                paid_steps = rows.scored if paid is None else rows.scored & paid
                rewards_np = excess_rewards(per_step, paid_steps, float(self.delta))
            if self.switch is not None:
                switched, task_mask = self.switch.apply(
                    per_step, rewards_np, rows.lengths, rows.scored, module_id, metrics
                )
                self._add(batch, C.INTRINSIC_REWARDS, switched, rows, chunks)
                self._add(batch, C.TASK_REWARD_MASK, task_mask, rows, chunks)
            else:
                self._add(batch, C.INTRINSIC_REWARDS, rewards_np, rows, chunks)
            if self.source.trains_critics:  # SIPO-WD's critics train on exactly the states they reward
                reached = states[torch.from_numpy(rows.reached).to(device)].cpu().numpy().astype(np.float32)
                self._add(batch, C.FEATURES, reached, rows, chunks)
                self._add(batch, C.SCORED_MASK, rows.scored, rows, chunks)
            if metrics is not None:
                totals, complete = whole_episode_diversity(
                    [episode_key(e.id_) for e in chunks],
                    [e.t_started for e in chunks],
                    [ends[i] for i in indices],
                    per_step,
                    rows,
                    self._running_diversity.setdefault(module_id, {}),
                    self.aggregate,
                )
                sums = diversity_sums(rewards_np, rows, complete, self.quantile, episode_totals=totals)
                if rewards_np is not per_step:  # intrinsic_reward_mean_j stays the mean reward before division
                    raw = diversity_sums(per_step, rows, complete)
                    sums = dataclasses.replace(sums, intrinsic_reward_sum=raw.intrinsic_reward_sum)
                log_diversity_sums(metrics, module_id, sums)
        self.source.end_batch(rl_module, metrics)
        return batch

    def _add(self, batch, column: str, values: np.ndarray, rows: ScoredRows, chunks) -> None:
        for chunk, episode in zip(pad_chunks(values, rows.lengths), chunks):
            self.add_n_batch_items(batch, column, chunk, len(chunk), episode)
