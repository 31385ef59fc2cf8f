"""``SIPOTorchLearner``: PPO's learner plus SIPO's archive heads, WD critics and multipliers.

* ``build`` loads the archives once into one :class:`~rllib_sipo.algorithm.archive_states.ArchiveStates`
  (subsampled to ``archive_max_states``, on the learner's device), which both the
  ``IntrinsicRewards`` connector piece and the WD critic loss use; chooses the measure's reward source
  once (:func:`~rllib_sipo.algorithm.reward_sources.build_reward_source`; for ``diversity_measure="ce"``
  it holds the archived policies, loaded lazily from ``archive_policy_checkpoints``) and, with
  ``constraint_mode="filter"``, the reward switch; sets the normalization bounds and ``multiplier_init``
  in the module, and puts SIPO's connector pieces into the learner pipeline (see
  :mod:`rllib_sipo.algorithm.connectors`).
* The loss is RLlib's PPO loss (whose value term covers the env head) plus the value loss of every
  archive head and, for SIPO-WD, the critics' dual objective (Eq. 8, Alg. 1 line 25). The critics
  have their own RMSprop optimizer; their weights are clipped to ``[-wd_clip, wd_clip]`` after
  every step (Sec. 5.2). SMERL (``diversity_measure="smerl"``): one intrinsic head, the multiplier held
  at 1, no archives (the features' bounds only), and the discriminator's cross-entropy on the scored
  states against their episodes' latents, with its own Adam at the policy's ``lr`` (App. D.3: the
  critic's learning rate).
* :meth:`apply_dual_update` is called by the algorithm with the *aggregated* ``D_j`` (the same on
  every learner), so all learners take the same dual step (not where the source or the switch takes
  none, :func:`~rllib_sipo.algorithm.reward_sources.takes_dual_step`: reward switching and DIPG, whose
  multipliers are the closest-archive choice its source makes per batch; nor with ``hold_multipliers``).
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np
import torch
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.connectors.learner import AddOneTsToEpisodesAndTruncate
from ray.rllib.core.columns import Columns
from ray.rllib.utils.annotations import override

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.archive_states import ArchiveStates, FeatureSpace
from rllib_sipo.algorithm.connectors import DiversityFeatures, FeatureRange, IntrinsicRewards, MultiHeadGAE
from rllib_sipo.algorithm.joint_population import PeerStates, empty_bounds
from rllib_sipo.algorithm.reward_sources import build_reward_source, build_reward_switch
from rllib_sipo.diversity import clip_critic_weights_, wasserstein_critic_loss
from rllib_sipo.diversity.lagrange import dual_ascent_step
from rllib_sipo.diversity.smerl import discriminator_accuracy, discriminator_loss, latents_of


class SIPOTorchLearner(PPOTorchLearner):
    @override(PPOTorchLearner)
    def build(self) -> None:
        super().build()
        config = self.config
        #: The archives (and their normalized copies), shared by the connector and the WD loss; with PBT
        #: (pbt_members) the other members' states of each batch instead (joint_population.PeerStates).
        self._sipo_archives: Optional[ArchiveStates] = None
        if config.pbt_members:
            dim = config.stacked_feature_dim()
            bounds = config.feature_bounds if config.feature_bounds is not None else empty_bounds(dim)
            self._sipo_archives = PeerStates(
                config.pbt_members,
                *bounds,
                normalize=config.feature_normalization == "minmax",
                max_states=config.archive_max_states,
            )
        elif config.smerl_latents:
            # SMERL: no archive, one intrinsic head; only the features' space (feature_bounds or none).
            dim = config.stacked_feature_dim()
            bounds = config.feature_bounds if config.feature_bounds is not None else empty_bounds(dim)
            self._sipo_archives = FeatureSpace(*bounds, normalize=config.feature_normalization == "minmax")
        elif config.archives:
            self._sipo_archives = ArchiveStates.from_config(config, self._device)
        # SMERL weighs its one head by alpha alone (no constraint, no dual step): its multiplier is 1.
        multiplier = 1.0 if config.smerl_latents else config.multiplier_init
        for module in self._sipo_modules().values():
            module.set_lambdas(np.full(module.num_archives, multiplier))
            if self._sipo_archives is not None:
                self._sipo_archives.install(module)
            if module.wd_critics is not None:
                clip_critic_weights_(module.wd_critics, config.wd_clip)

        pipeline = self._learner_connector
        if pipeline is None or not config.add_default_connectors_to_learner_pipeline:
            return
        pipeline.remove("GeneralAdvantageEstimation")
        pipeline.append(
            MultiHeadGAE(
                gamma=config.gamma,
                lambda_=config.lambda_,
                # Without archives alpha weighs nothing (and may still be "auto": chosen after policy 1).
                alpha=config.alpha if config.num_archives else 0.0,
                value_norm_decay=config.value_norm_decay,
            )
        )
        if config.records_feature_range:
            # Policy 1 of a population: the range of the states it trains on becomes the population's
            # feature scale where the observation space gives none (rllib_sipo.diversity.feature_scale).
            pipeline.prepend(FeatureRange())
            pipeline.prepend(DiversityFeatures(feature_spec=config.feature_spec, state_stack=config.state_stack))
        if self._sipo_archives is not None:
            # The measure's reward source and the switch are chosen here, once (reward_sources).
            intrinsic = IntrinsicRewards(
                archives=self._sipo_archives,
                source=build_reward_source(config, archives=self._sipo_archives, device=self._device),
                episode_end_only=config.intrinsic_reward_at == "episode_end",
                aggregate=config.diversity_aggregate,
                quantile=config.diversity_quantile,
                novelty_cap=config.intrinsic_reward_cap,
                min_return=config.smerl_return_threshold if config.smerl_latents else config.intrinsic_min_return,
                switch=build_reward_switch(config),
                delta=config.delta,
            )
            pipeline.insert_after(AddOneTsToEpisodesAndTruncate, intrinsic)
            pipeline.prepend(DiversityFeatures(feature_spec=config.feature_spec, state_stack=config.state_stack))

    def _sipo_modules(self) -> Dict[str, Any]:
        """The SIPO modules among the learner's modules (unwrapped), by module id."""
        return {
            mid: m.unwrapped() for mid, m in self.module.items() if hasattr(m.unwrapped(), "compute_multi_head_values")
        }

    @override(PPOTorchLearner)
    def configure_optimizers_for_module(self, module_id, config=None) -> None:
        module = self._module[module_id].unwrapped()
        critics = getattr(module, "wd_critics", None)
        critic_params = list(critics.parameters()) if critics is not None else []
        discriminator = getattr(module, "smerl_discriminator", None)
        discriminator_params = list(discriminator.parameters()) if discriminator is not None else []
        own_ids = {id(p) for p in critic_params + discriminator_params}
        params = [p for p in self.get_parameters(self._module[module_id]) if id(p) not in own_ids]
        self.register_optimizer(
            module_id=module_id, optimizer=torch.optim.Adam(params), params=params, lr_or_lr_schedule=config.lr
        )
        own_optimizers = (
            # RMSprop, as WGAN's weight-clipped critic (Arjovsky et al. 2017), at Table 12's lr.
            (C.WD_OPTIMIZER_NAME, torch.optim.RMSprop, critic_params, config.wd_critic_lr),
            # App. D.3: "the learning rate of the discriminator is the same as the learning rate of the critic".
            (C.SMERL_OPTIMIZER_NAME, torch.optim.Adam, discriminator_params, config.lr),
        )
        for name, optimizer_class, own_params, lr in own_optimizers:
            if own_params:
                self.register_optimizer(
                    module_id=module_id,
                    optimizer_name=name,
                    optimizer=optimizer_class(own_params),
                    params=own_params,
                    lr_or_lr_schedule=lr,
                )

    @override(PPOTorchLearner)
    def compute_loss_for_module(self, *, module_id, config, batch, fwd_out):
        total_loss = super().compute_loss_for_module(module_id=module_id, config=config, batch=batch, fwd_out=fwd_out)
        module = self.module[module_id].unwrapped()
        if not getattr(module, "num_archives", 0):
            return total_loss
        mask = batch[Columns.LOSS_MASK] if Columns.LOSS_MASK in batch else None

        def masked_mean(x):
            return x[mask].mean(dim=0) if mask is not None else x.mean(dim=0)

        # Value loss of the archive heads (head 0 is in PPO's loss), in their normalized space
        # (value normalization, see rl_module.py), clipped like PPO's.
        outputs = module.value_head_outputs(batch, embeddings=fwd_out.get(Columns.EMBEDDINGS))
        targets = module.normalize_values(batch[C.MULTI_HEAD_VALUE_TARGETS][..., 1:])
        head_loss = torch.pow(outputs[..., 1:] - targets, 2.0)
        head_loss = masked_mean(torch.clamp(head_loss, 0, config.vf_clip_param))
        total_loss = total_loss + config.vf_loss_coeff * head_loss.sum()
        for j in range(module.num_archives):
            self.metrics.log_value((module_id, C.per_archive_key(C.VALUE_LOSS_PER_HEAD, j + 1)), head_loss[j], window=1)
        if module.wd_critics is not None:
            total_loss = total_loss + self._wd_critic_loss(module_id, module, batch)
        if module.smerl_discriminator is not None:
            total_loss = total_loss + self._smerl_discriminator_loss(module_id, module, batch)
        return total_loss

    def _smerl_discriminator_loss(self, module_id, module, batch) -> torch.Tensor:
        """SMERL's discriminator cross-entropy on this minibatch's scored states (the reached state of each
        step) against their episodes' latents (the one-hot the step's observation ends with)."""
        scored = batch[C.SCORED_MASK].reshape(-1).bool()
        if Columns.LOSS_MASK in batch:
            scored = scored & batch[Columns.LOSS_MASK].reshape(-1).bool()
        states = batch[C.FEATURES].reshape(-1, batch[C.FEATURES].shape[-1])[scored]
        discriminator = module.smerl_discriminator
        if len(states) == 0:
            return sum(p.sum() for p in discriminator.parameters()) * 0.0  # keeps every grad defined
        observations = batch[Columns.OBS].reshape(-1, batch[Columns.OBS].shape[-1])[scored]
        latents = latents_of(observations, discriminator.num_latents)
        loss = discriminator_loss(discriminator, states, latents)
        self.metrics.log_value((module_id, C.SMERL_DISCRIMINATOR_LOSS), loss.detach(), window=1)
        self.metrics.log_value(
            (module_id, C.SMERL_DISCRIMINATOR_ACCURACY),
            discriminator_accuracy(discriminator, states, latents),
            window=1,
        )
        return loss

    def _wd_critic_loss(self, module_id, module, batch) -> torch.Tensor:
        """Sum over archives of the critics' loss on this minibatch's scored states vs archive states.

        All K critics run as one batched network: every critic scores the same policy states, and
        critic ``j`` scores as many states drawn (with replacement) from archive ``j``.
        """
        scored = batch[C.SCORED_MASK].reshape(-1).bool()
        if Columns.LOSS_MASK in batch:
            scored = scored & batch[Columns.LOSS_MASK].reshape(-1).bool()
        states = batch[C.FEATURES].reshape(-1, batch[C.FEATURES].shape[-1])[scored]
        critics = module.wd_critics
        if len(states) == 0:
            return sum(p.sum() for p in critics.parameters()) * 0.0  # keeps every grad defined
        samples = self._sipo_archives.sample(module_id, module, len(states), fallback=states)
        losses = wasserstein_critic_loss(critics, states, samples)
        for j, loss in enumerate(losses.detach()):
            self.metrics.log_value((module_id, C.per_archive_key(C.WD_CRITIC_LOSS, j + 1)), loss, window=1)
        return losses.sum()

    @override(PPOTorchLearner)
    def apply_gradients(self, gradients_dict) -> None:
        super().apply_gradients(gradients_dict)
        for module in self._sipo_modules().values():
            if module.wd_critics is not None:
                clip_critic_weights_(module.wd_critics, self.config.wd_clip)

    def get_lambdas(self) -> Dict[str, List[float]]:
        return {mid: m.lambdas.cpu().tolist() for mid, m in self._sipo_modules().items()}

    def set_all_lambdas(self, values: List[float]) -> Dict[str, List[float]]:
        """Every SIPO module's multipliers set to ``values`` (DvD: the bandit's diversity weight, chosen on
        the driver for the iteration, :class:`~rllib_sipo.algorithm.reward_sources.DvDWeight`)."""
        for module in self._sipo_modules().values():
            module.set_lambdas(np.asarray(values, dtype=np.float64))
        return self.get_lambdas()

    def apply_dual_update(self, diversities: Dict[str, List[float]]) -> Dict[str, List[float]]:
        """One dual ascent step per module from the aggregated ``D_j`` (Alg. 1 line 23)."""
        config = self.config
        lr = config.multiplier_lr / abs(config.delta) if config.multiplier_lr_scale == "delta" else config.multiplier_lr
        for module_id, values in diversities.items():
            module = self._sipo_modules()[module_id]
            module.set_lambdas(
                dual_ascent_step(
                    module.lambdas.cpu().numpy(),
                    np.asarray(values),
                    delta=config.delta,
                    lr=lr,
                    lambda_max=config.multiplier_max,
                    decrease_scale=config.multiplier_decrease_scale,
                )
            )
        return self.get_lambdas()
