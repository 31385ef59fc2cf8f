"""SMERL's reward source (Kumar et al. 2020; App. D.3): ``log q(z | s) + log M`` of the discriminator, one column.

``diversity_measure="smerl"`` (with ``smerl_latents = M``, :mod:`rllib_sipo.algorithm.latent_policy`): the
module's one intrinsic head (K = 1, the second of App. D.3's "2 value heads") is paid, per scored step,
``log q(z | s_{t+1}) + log M`` of the reached state's normalized features under the module's discriminator
(:class:`~rllib_sipo.diversity.smerl.LatentDiscriminator`), ``z`` the episode's latent, read from the
one-hot its observations end with. ``MultiHeadGAE`` weighs the head by ``alpha`` (App. D.3: 0.1) x the
multiplier, which the learner holds at 1 (SMERL has no constraint and no dual step). The return threshold
(``smerl_return_threshold``) is the connector's ``min_return`` gate: an episode whose task return is below
it gets 0. The learner trains the discriminator on exactly these scored states (``trains_critics``: the
connector writes ``FEATURES`` and ``SCORED_MASK``), by cross-entropy against their episodes' latents.

Learner metrics (``reduce="sum"``, so they add up over learners): ``sipo_smerl_num_correct`` and
``sipo_smerl_num_judged``, the scored states whose most likely latent under the discriminator is their own,
out of all scored states, *before* the learner trains on them; the driver reports their ratio as
``discriminator_accuracy_1`` (chance: ``1 / M``; :meth:`SMERLSource.option_metrics`).
"""

from __future__ import annotations

import math
from collections import defaultdict
from typing import Dict, Optional

import numpy as np
import torch

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.reward_sources.base import Peek, RewardSource, SourceInput
from rllib_sipo.diversity.smerl import latents_of, smerl_intrinsic_reward


def chunk_latents(episodes, num_latents: int) -> np.ndarray:
    """The latent of each episode chunk (from its first observation's one-hot)."""
    return np.array(
        [int(latents_of(np.asarray(e.get_observations(0), dtype=np.float32), num_latents)) for e in episodes],
        dtype=np.int64,
    )


class SMERLSource(RewardSource):
    """``diversity_measure="smerl"``: ``log q(z | s) + log M`` of each scored state, ``(n_scored, 1)``."""

    measure = "smerl"
    takes_dual_step = False
    trains_critics = True

    def __init__(self, num_latents: int):
        self.num_latents = int(num_latents)
        #: This batch's (correct, judged) counts per module id.
        self._counts: Dict[str, list] = defaultdict(lambda: [0, 0])

    @classmethod
    def from_config(cls, config, *, archives, device) -> "SMERLSource":
        return cls(config.smerl_latents)

    def scored_rewards(self, batch: SourceInput) -> Optional[torch.Tensor]:
        if not len(batch.chosen):
            return None
        # Step n of chunk i has chunk i's latent; the chunks have len(e) - 1 real steps each (the connector
        # asserts it: the artificial step of AddOneTsToEpisodesAndTruncate).
        lengths = [len(e) - 1 for e in batch.episodes]
        per_step = np.repeat(chunk_latents(batch.episodes, self.num_latents), lengths)[batch.scored]
        latents = torch.from_numpy(per_step).to(batch.states.device)
        discriminator = batch.module.smerl_discriminator
        states = batch.states[batch.chosen]
        with torch.no_grad():
            counts = self._counts[batch.module_id]
            counts[0] += int((discriminator(states).argmax(-1) == latents).sum())
            counts[1] += len(latents)
            return smerl_intrinsic_reward(discriminator, states, latents)[:, None]

    def begin_batch(self) -> None:
        self._counts.clear()

    def end_batch(self, rl_module, metrics) -> None:
        if metrics is None:
            return
        for module_id, (correct, judged) in self._counts.items():
            metrics.log_value((module_id, C.SMERL_NUM_CORRECT), correct, reduce="sum")
            metrics.log_value((module_id, C.SMERL_NUM_JUDGED), judged, reduce="sum")

    @classmethod
    def option_metrics(cls, peek: Peek, j: int, num_archives: int) -> Dict[str, float]:
        """``discriminator_accuracy_1``: the share of this iteration's scored states the discriminator assigned
        to their own latent before training on them (NaN without a scored state)."""
        judged = peek(C.SMERL_NUM_JUDGED)
        return {C.DISCRIMINATOR_ACCURACY: peek(C.SMERL_NUM_CORRECT) / judged if judged else math.nan}
