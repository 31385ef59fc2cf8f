"""SIPO-WD's reward source (Sec. 5.2, Eq. 8): a Kantorovich potential's score of each reached state.

Column j of step t is :func:`~rllib_sipo.diversity.wd_intrinsic_reward` of ``f_j(s_{t+1})`` against the
mean of ``f_j`` over archive j (``wd_reward_form``: the paper's ``(f_j(s) - E_archive f_j) / H``, or the
authors' temporal difference ``f_j(s_{t+1}) - f_j(s_t)``, which telescopes over an episode).
``wd_estimator`` says where ``f_j`` comes from:

* ``"critic"``: the module's K weight-clipped critics (:class:`~rllib_sipo.diversity.WassersteinCritics`),
  trained by the learner on exactly the states rewarded here, so the connector writes them into the
  batch (``trains_critics``);
* ``"exact"``: the optimal-transport potential between this batch's scored states of the module and
  archive j, solved per batch (:mod:`rllib_sipo.diversity.wasserstein_exact`); no critic.
"""

from __future__ import annotations

import torch

from rllib_sipo.algorithm.reward_sources.base import StateArchiveSource
from rllib_sipo.diversity import wd_intrinsic_reward
from rllib_sipo.diversity.wasserstein_exact import KantorovichPotential

#: The ``wd_estimator`` whose potential is a trained critic (the other: "exact").
CRITIC_ESTIMATOR = "critic"


class WDSource(StateArchiveSource):
    """``diversity_measure="wd"``: Eq. 8 against each archive, from the critics or the exact potential."""

    measure = "wd"

    def __init__(self, archives, *, form: str, horizon: float, estimator: str):
        super().__init__(archives)
        self.form = form
        self.horizon = horizon
        self.estimator = estimator
        self.trains_critics = estimator == CRITIC_ESTIMATOR

    @classmethod
    def from_config(cls, config, *, archives, device) -> "WDSource":
        return cls(
            archives, form=config.wd_reward_form, horizon=config.intrinsic_reward_horizon, estimator=config.wd_estimator
        )

    @classmethod
    def uses_critics(cls, config) -> bool:
        return config.wd_estimator == CRITIC_ESTIMATOR

    def rewards_against(self, states, prev_states, module_id, module, archives) -> torch.Tensor:
        if not self.trains_critics:
            return self._exact_rewards(states, prev_states, archives)
        # All K critics at once: scores (K, N) -> rewards (N, K).
        critics = module.wd_critics
        archive_means = torch.stack([critics.score(j, archive).mean() for j, archive in enumerate(archives)])
        prev_scores = critics(prev_states).T if self.form == "td" else None
        return wd_intrinsic_reward(critics(states).T, prev_scores, archive_means, form=self.form, horizon=self.horizon)

    def _exact_rewards(self, states, prev_states, archives) -> torch.Tensor:
        """``(N, K)`` Eq. 8 rewards under each archive's exact potential, fit on these scored ``states``."""
        columns = []
        for archive in archives:
            potential = KantorovichPotential(states, archive)
            columns.append(
                wd_intrinsic_reward(
                    potential(states),
                    potential(prev_states) if self.form == "td" else None,
                    potential.archive_mean,
                    form=self.form,
                    horizon=self.horizon,
                )
            )
        return torch.stack(columns, dim=-1) if columns else states.new_zeros((len(states), 0))
