"""Learner connector piece 2 of 3: one intrinsic reward per timestep and per archive.

Position: right after ``AddOneTsToEpisodesAndTruncate`` (so every episode chunk already has its
artificial extra timestep) and before RLlib's batching pieces.
Reads: ``shared_data`` written by :class:`~rllib_sipo.algorithm.connectors.DiversityFeatures`; the module's
normalization bounds and WD critics.
Writes, per single-agent episode chunk of T real steps (T + 1 rows):

* ``INTRINSIC_REWARDS`` ``(T + 1, K)``: ``r_int_j`` of step t scores the reached state ``s_{t+1}``
  against archive j (RBF Eq. 7 or WD Eq. 8, see :mod:`rllib_sipo.diversity`); 0 on the artificial
  row. With ``intrinsic_reward_at="episode_end"`` only the final state of an ended episode is
  scored (App. D.1, navigation).
* ``FEATURES`` ``(T + 1, D)`` and ``SCORED_MASK`` ``(T + 1,)`` (SIPO-WD only): the normalized
  scored states, so the learner trains each critic on exactly the states it rewards.

Metrics (per module, ``reduce="sum"``, so they add up over learners): ``sipo_episode_diversity_sum_j``
(sum over complete episodes of their intrinsic return against archive j),
``sipo_num_complete_episodes``, and the sum/count behind ``sipo_intrinsic_reward_mean_j``.
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import torch
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.utils.annotations import override

from rllib_sipo.algorithm import constants as C
from rllib_sipo.diversity import (
    RBF_CORESET_SIZE,
    RBF_ESTIMATOR_CORESET,
    RBF_ESTIMATOR_EXACT,
    build_rbf_coreset,
    rbf_coreset_intrinsic_reward,
    rbf_intrinsic_reward,
    wd_intrinsic_reward,
)
from rllib_sipo.diversity.features import minmax_normalize


class IntrinsicRewards(ConnectorV2):
    def __init__(
        self,
        input_observation_space=None,
        input_action_space=None,
        *,
        archive_states: Sequence[torch.Tensor],
        diversity_measure: str,
        normalize: bool,
        rbf_sigma2: float,
        rbf_reward_form: str,
        rbf_chunk_size: int,
        wd_reward_form: str,
        horizon: float,
        episode_end_only: bool,
        rbf_estimator: str = RBF_ESTIMATOR_EXACT,
        rbf_coreset_size: int = RBF_CORESET_SIZE,
        **kwargs,
    ):
        """``archive_states``: one raw (unnormalized) ``(N_j, D)`` tensor per archive, on the
        learner's device, already restricted to final states when ``episode_end_only``.
        ``rbf_estimator="coreset"``: SIPO-RBF scores states against a ``rbf_coreset_size``-cell coreset of each
        normalized archive (:mod:`rllib_sipo.diversity.coreset`), built once per normalization."""
        super().__init__(input_observation_space, input_action_space, **kwargs)
        self.archive_states = list(archive_states)
        self.diversity_measure = diversity_measure
        self.normalize = normalize
        self.rbf_sigma2 = rbf_sigma2
        self.rbf_reward_form = rbf_reward_form
        self.rbf_chunk_size = rbf_chunk_size
        self.wd_reward_form = wd_reward_form
        self.horizon = horizon
        self.episode_end_only = episode_end_only
        self.rbf_estimator = rbf_estimator
        self.rbf_coreset_size = rbf_coreset_size
        self._coresets: Dict[Any, tuple] = {}
        # Normalized archives per module, recomputed only when that module's bounds change
        # (e.g. after a checkpoint restore), never per training step.
        self._normalized_cache: Dict[Any, tuple] = {}

    def normalized_archives(self, module_id, module) -> List[torch.Tensor]:
        """The archives in the module's normalized feature space (cached)."""
        if not self.normalize:
            return self.archive_states
        low, high = module.feature_bounds
        cached = self._normalized_cache.get(module_id)
        if cached is None or not (torch.equal(cached[0], low) and torch.equal(cached[1], high)):
            archives = [minmax_normalize(a, low, high) for a in self.archive_states]
            cached = (low.clone(), high.clone(), archives)
            self._normalized_cache[module_id] = cached
        return cached[2]

    def rbf_coresets(self, module_id, module) -> list:
        """One coreset per normalized archive, rebuilt only when the normalized archives change."""
        archives = self.normalized_archives(module_id, module)
        cached = self._coresets.get(module_id)
        if cached is None or cached[0] is not archives:
            cached = (archives, [build_rbf_coreset(a, size=self.rbf_coreset_size) for a in archives])
            self._coresets[module_id] = cached
        return cached[1]

    def _normalize(self, states: torch.Tensor, module) -> torch.Tensor:
        return minmax_normalize(states, *module.feature_bounds) if self.normalize else states

    def rewards_for_states(self, states: torch.Tensor, prev_states: torch.Tensor, module_id, module) -> torch.Tensor:
        """``(N, K)`` intrinsic rewards of normalized ``states`` (``prev_states``: TD form of WD)."""
        archives = self.normalized_archives(module_id, module)
        with torch.no_grad():
            if self.diversity_measure == "wd":
                # All K critics at once: scores (K, N) -> rewards (N, K).
                critics = module.wd_critics
                archive_means = torch.stack([critics.score(j, archive).mean() for j, archive in enumerate(archives)])
                prev_scores = critics(prev_states).T if self.wd_reward_form == "td" else None
                return wd_intrinsic_reward(
                    critics(states).T,
                    prev_scores,
                    archive_means,
                    form=self.wd_reward_form,
                    horizon=self.horizon,
                )
            if self.rbf_estimator == RBF_ESTIMATOR_CORESET:
                columns = [
                    rbf_coreset_intrinsic_reward(
                        states,
                        coreset,
                        sigma2=self.rbf_sigma2,
                        form=self.rbf_reward_form,
                        horizon=self.horizon,
                        chunk_size=self.rbf_chunk_size,
                    )
                    for coreset in self.rbf_coresets(module_id, module)
                ]
                return torch.stack(columns, dim=-1) if columns else states.new_zeros((len(states), 0))
            columns = [
                rbf_intrinsic_reward(
                    states,
                    archive,
                    sigma2=self.rbf_sigma2,
                    form=self.rbf_reward_form,
                    horizon=self.horizon,
                    chunk_size=self.rbf_chunk_size,
                )
                for archive in archives
            ]
        return torch.stack(columns, dim=-1) if columns else states.new_zeros((len(states), 0))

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
        is_complete = shared_data.pop(C.SHARED_EPISODE_IS_COMPLETE)
        ends = shared_data.pop(C.SHARED_EPISODE_ENDS)
        sa_episodes = list(self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False))
        assert len(sa_episodes) == len(features), "Episode order changed between SIPO's connector pieces."

        by_module = defaultdict(list)
        for i, episode in enumerate(sa_episodes):
            by_module[episode.module_id or DEFAULT_MODULE_ID].append(i)

        for module_id, indices in by_module.items():
            module = rl_module[module_id].unwrapped()
            lengths = [len(features[i]) - 1 for i in indices]
            for i, length in zip(indices, lengths):
                assert len(sa_episodes[i]) == length + 1, (
                    "IntrinsicRewards must run after AddOneTsToEpisodesAndTruncate."
                )
            device = module.lambdas.device
            states_all = self._normalize(
                torch.from_numpy(np.concatenate([features[i] for i in indices])).to(device), module
            )
            starts = np.concatenate([[0], np.cumsum(np.asarray(lengths) + 1)[:-1]]).astype(np.int64)
            scored = np.concatenate([s + 1 + np.arange(n) for s, n in zip(starts, lengths)]).astype(np.int64)
            scored_mask = np.ones(len(scored), dtype=bool)
            if self.episode_end_only:
                last_rows = np.cumsum(lengths) - 1
                scored_mask[:] = False
                ended = np.asarray([ends[i] for i in indices], dtype=bool) & (np.asarray(lengths) > 0)
                scored_mask[last_rows[ended]] = True
            rewards = torch.zeros((len(scored), module.num_archives), device=device)
            chosen = torch.from_numpy(scored[scored_mask]).to(device)
            if len(chosen):
                rewards[torch.from_numpy(scored_mask).to(device)] = self.rewards_for_states(
                    states_all[chosen], states_all[chosen - 1], module_id, module
                )
            # Only SIPO-WD trains on the scored states; RBF needs no copy of them in the batch.
            scored_states = states_all[torch.from_numpy(scored).to(device)] if self.diversity_measure == "wd" else None
            self._add_to_batch(batch, [sa_episodes[i] for i in indices], lengths, rewards, scored_states, scored_mask)
            if metrics is not None:
                self._log(metrics, module_id, rewards, lengths, [is_complete[i] for i in indices], scored_mask)
        return batch

    def _add_to_batch(self, batch, episodes, lengths, rewards, scored_states, scored_mask) -> None:
        """Per episode: the rewards (and, for SIPO-WD, the scored states and their mask), padded by one row."""
        rewards_np = rewards.cpu().numpy().astype(np.float32)
        wd = scored_states is not None
        states_np = scored_states.cpu().numpy().astype(np.float32) if wd else None
        offset = 0
        for episode, length in zip(episodes, lengths):
            rows = slice(offset, offset + length)
            offset += length
            padded = np.zeros((length + 1, rewards_np.shape[1]), np.float32)
            padded[:length] = rewards_np[rows]
            self.add_n_batch_items(batch, C.INTRINSIC_REWARDS, padded, length + 1, episode)
            if wd:
                padded_states = np.zeros((length + 1, states_np.shape[1]), np.float32)
                padded_states[:length] = states_np[rows]
                mask = np.zeros(length + 1, dtype=bool)
                mask[:length] = scored_mask[rows]
                self.add_n_batch_items(batch, C.FEATURES, padded_states, length + 1, episode)
                self.add_n_batch_items(batch, C.SCORED_MASK, mask, length + 1, episode)

    @staticmethod
    def _log(metrics, module_id, rewards: torch.Tensor, lengths, is_complete, scored_mask) -> None:
        rewards_np = rewards.cpu().numpy().astype(np.float64)
        episode_index = np.repeat(np.arange(len(lengths)), lengths)
        complete = np.asarray(is_complete, dtype=bool)
        per_episode = np.zeros((len(lengths), rewards_np.shape[1]))
        np.add.at(per_episode, episode_index, rewards_np)
        metrics.log_value((module_id, C.NUM_COMPLETE_EPISODES), int(complete.sum()), reduce="sum")
        metrics.log_value((module_id, C.NUM_SCORED_STATES), int(scored_mask.sum()), reduce="sum")
        for j in range(rewards_np.shape[1]):
            archive = j + 1
            metrics.log_value(
                (module_id, C.per_archive_key(C.DIVERSITY_SUM, archive)),
                float(per_episode[complete, j].sum()),
                reduce="sum",
            )
            metrics.log_value(
                (module_id, C.per_archive_key(C.INTRINSIC_REWARD_SUM, archive)),
                float(rewards_np[scored_mask, j].sum()),
                reduce="sum",
            )
