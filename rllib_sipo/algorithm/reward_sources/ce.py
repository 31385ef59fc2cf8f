"""The action measure's reward source: the archived policies' novelty of each taken action (App. D.3-D.4).

``diversity_measure="ce"`` scores the action, not a state: column j of step t is the novelty of ``a_t``
in ``s_t`` under archived policy ``pi_j`` (``action_novelty_form``: ``"nll"``, ``-log pi_j(a_t | s_t)``,
the paper's CE ablation, Sec. 6.3; ``"rspo"``, the authors' RSPO form; see
:mod:`rllib_sipo.diversity.action_novelty`). With the ``"filter"`` constraint mode (reward switching,
:mod:`rllib_sipo.algorithm.reward_sources.switching`) this source is RSPO's (Zhou et al. 2022, App. D.3).
The archived policies are read from ``archive_policy_checkpoints`` the first time a module needs them
(:class:`~rllib_sipo.algorithm.archive_policies.ArchivePolicies`).
"""

from __future__ import annotations

from typing import Optional

import torch

from rllib_sipo.algorithm.archive_policies import ArchivePolicies, episode_observations_and_actions
from rllib_sipo.algorithm.reward_sources.base import RewardSource, SourceInput


class ActionNoveltySource(RewardSource):
    """``diversity_measure="ce"``: ``(n_scored, K)`` action novelties under the archived policies."""

    measure = "ce"
    scores_states = False

    def __init__(self, archive_policies):
        if archive_policies is None:
            raise ValueError(
                "ActionNoveltySource: diversity_measure='ce' needs the archived policies (archive_policies)."
            )
        self.archive_policies = archive_policies

    @classmethod
    def from_config(cls, config, *, archives, device) -> "ActionNoveltySource":
        return cls(ArchivePolicies(config.archive_policy_checkpoints, device, form=config.action_novelty_form))

    def scored_rewards(self, batch: SourceInput) -> Optional[torch.Tensor]:
        # Step t of a chunk scores its action a_t in s_t under every archived policy.
        observations, actions = episode_observations_and_actions(batch.episodes)
        if not batch.scored.any():
            return None
        return self.archive_policies.novelty(batch.module_id, observations[batch.scored], actions[batch.scored])
