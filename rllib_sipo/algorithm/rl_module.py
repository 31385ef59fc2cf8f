"""The SIPO RLModule: PPO's actor-critic with ``1 + K`` value heads and SIPO's training state.

Paper Sec. 5.2 "Implementation": the critic of iteration i has i value heads, one for the env
return and one per diversity constraint (K = i - 1 archives), so each intrinsic return gets its own
accurate baseline. The module also owns everything SIPO must checkpoint with the policy:

* ``sipo_lambdas`` (buffer, K): the Lagrange multipliers lambda_j;
* ``sipo_feature_low`` / ``sipo_feature_high`` (buffers, D): the min-max normalization bounds;
* ``sipo_value_mean`` / ``sipo_value_mean_sq`` (buffers, K) and ``sipo_value_debias`` (scalar
  buffer): exponential moving averages of the archive heads' value targets and of their squares, and
  the weight ``1 - decay^t`` that debiases both (:meth:`SIPOTorchRLModule.value_statistics` turns them
  into a mean and a std). This is MAPPO's value normalization, which the paper's implementation
  includes (App. D.2): archive heads predict *normalized* values, because intrinsic
  returns can be orders of magnitude larger than env returns and PPO's ``vf_clip_param`` (tuned
  for env returns) would otherwise silence their value loss;
* ``sipo_wd_critics`` (:class:`~rllib_sipo.diversity.WassersteinCritics`, K critics batched, SIPO-WD only);
* ``sipo_smerl_discriminator`` (:class:`~rllib_sipo.diversity.smerl.LatentDiscriminator`, SMERL only:
  ``q(z | s)`` on the diversity features, App. D.3).

Buffers and submodules are part of ``state_dict``, so ``save_to_path``/``from_checkpoint`` restore
them exactly. The critics are training-only (``get_non_inference_attributes``) and never shipped to
env runners. MLP by default; the setting ``recurrent_layer="gru"`` (which ``SIPOConfig`` passes in the model
config, with ``use_lstm``) builds the paper's GRU (App. D.2).
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import torch
from ray.rllib.algorithms.ppo.ppo_catalog import PPOCatalog
from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
from ray.rllib.core.columns import Columns
from ray.rllib.core.models.base import CRITIC, ENCODER_OUT
from ray.rllib.core.models.configs import RecurrentEncoderConfig
from ray.rllib.utils.annotations import override

from rllib_sipo.algorithm import constants as C
from rllib_sipo.diversity import WassersteinCritics
from rllib_sipo.diversity.smerl import LatentDiscriminator


class SIPOCatalog(PPOCatalog):
    """PPO's catalog with ``1 + K`` value outputs and an optional GRU encoder (App. D.2)."""

    def __init__(self, observation_space, action_space, model_config_dict, **kwargs):
        layer = model_config_dict.get(C.MODEL_RECURRENT_LAYER)
        if layer is not None and (layer not in ("gru", "lstm") or not model_config_dict.get("use_lstm")):
            raise ValueError(
                f"model_config {C.MODEL_RECURRENT_LAYER}={layer!r} is invalid: it needs 'gru' or 'lstm' "
                f"together with use_lstm=True (got use_lstm={model_config_dict.get('use_lstm')!r}). Fix: "
                f"model_config={{'use_lstm': True, '{C.MODEL_RECURRENT_LAYER}': 'gru', 'lstm_cell_size': 64}}."
            )
        super().__init__(observation_space, action_space, model_config_dict, **kwargs)
        self.vf_head_config.output_layer_dim = 1 + int(model_config_dict.get(C.MODEL_NUM_ARCHIVES, 0))

    @classmethod
    def _get_encoder_config(cls, observation_space, model_config_dict, action_space=None):
        config = super()._get_encoder_config(observation_space, model_config_dict, action_space)
        layer = model_config_dict.get(C.MODEL_RECURRENT_LAYER)
        # RLlib only builds LSTMs from model configs; its recurrent encoder config also takes "gru".
        if layer is not None and isinstance(config, RecurrentEncoderConfig):
            config.recurrent_layer_type = layer
        return config


class SIPOTorchRLModule(DefaultPPOTorchRLModule):
    """PPO RLModule with a multi-head critic, the multipliers, normalization bounds and WD critics."""

    def __init__(self, *args, **kwargs):
        kwargs["catalog_class"] = kwargs.get("catalog_class") or SIPOCatalog
        super().__init__(*args, **kwargs)

    @override(DefaultPPOTorchRLModule)
    def setup(self):
        super().setup()
        num_archives = self.num_archives
        feature_dim = int(self.model_config.get(C.MODEL_FEATURE_DIM, 0))
        self.register_buffer(C.MODULE_LAMBDAS, torch.zeros(num_archives))
        self.register_buffer(C.MODULE_FEATURE_LOW, torch.zeros(feature_dim))
        self.register_buffer(C.MODULE_FEATURE_HIGH, torch.zeros(feature_dim))
        self.register_buffer(C.MODULE_VALUE_MEAN, torch.zeros(num_archives))
        self.register_buffer(C.MODULE_VALUE_MEAN_SQ, torch.zeros(num_archives))
        self.register_buffer(C.MODULE_VALUE_DEBIAS, torch.zeros(()))
        if not self.inference_only and self.model_config.get(C.MODEL_USE_WD) and num_archives:
            hidden = tuple(self.model_config.get(C.MODEL_WD_HIDDEN, (64, 64)))
            setattr(self, C.MODULE_WD_CRITICS, WassersteinCritics(num_archives, feature_dim, hidden))
        latents = int(self.model_config.get(C.MODEL_SMERL_LATENTS, 0))
        if not self.inference_only and latents:
            setattr(self, C.MODULE_SMERL_DISCRIMINATOR, LatentDiscriminator(latents, feature_dim))

    @property
    def num_archives(self) -> int:
        return int(self.model_config.get(C.MODEL_NUM_ARCHIVES, 0))

    @property
    def wd_critics(self) -> Optional[WassersteinCritics]:
        return getattr(self, C.MODULE_WD_CRITICS, None)

    @property
    def smerl_discriminator(self) -> Optional[LatentDiscriminator]:
        return getattr(self, C.MODULE_SMERL_DISCRIMINATOR, None)

    @property
    def lambdas(self) -> torch.Tensor:
        return getattr(self, C.MODULE_LAMBDAS)

    def set_lambdas(self, values) -> None:
        self.lambdas.copy_(torch.as_tensor(values, dtype=self.lambdas.dtype))

    @property
    def feature_bounds(self):
        return getattr(self, C.MODULE_FEATURE_LOW), getattr(self, C.MODULE_FEATURE_HIGH)

    def set_feature_bounds(self, low, high) -> None:
        current_low, current_high = self.feature_bounds
        current_low.copy_(torch.as_tensor(low, dtype=current_low.dtype))
        current_high.copy_(torch.as_tensor(high, dtype=current_high.dtype))

    @override(DefaultPPOTorchRLModule)
    def get_non_inference_attributes(self) -> List[str]:
        training_only = [C.MODULE_WD_CRITICS] if self.wd_critics is not None else []
        if self.smerl_discriminator is not None:
            training_only.append(C.MODULE_SMERL_DISCRIMINATOR)
        return super().get_non_inference_attributes() + training_only

    def value_statistics(self):
        """Debiased running (mean, std) of the archive heads' value targets, each ``(K,)``."""
        debias = torch.clamp(getattr(self, C.MODULE_VALUE_DEBIAS), min=1e-5)
        mean = getattr(self, C.MODULE_VALUE_MEAN) / debias
        mean_sq = getattr(self, C.MODULE_VALUE_MEAN_SQ) / debias
        std = torch.sqrt(torch.clamp(mean_sq - mean**2, min=1e-2))
        return mean, std

    def update_value_statistics(self, targets: torch.Tensor, decay: float) -> None:
        """EMA update (MAPPO's ValueNorm) with one batch of archive-head targets ``(N, K)``."""
        targets = targets.to(getattr(self, C.MODULE_VALUE_MEAN).dtype)
        for name, batch_value in (
            (C.MODULE_VALUE_MEAN, targets.mean(0)),
            (C.MODULE_VALUE_MEAN_SQ, (targets**2).mean(0)),
        ):
            buffer = getattr(self, name)
            buffer.mul_(decay).add_((1.0 - decay) * batch_value)
        debias = getattr(self, C.MODULE_VALUE_DEBIAS)
        debias.mul_(decay).add_(1.0 - decay)

    def normalize_values(self, values: torch.Tensor) -> torch.Tensor:
        """Archive-head values ``(..., K)`` in the heads' normalized space."""
        mean, std = self.value_statistics()
        return (values - mean) / std

    def value_head_outputs(self, batch: Dict[str, Any], embeddings: Optional[Any] = None) -> torch.Tensor:
        """Raw outputs of all heads, ``(..., 1 + K)``: env value, then normalized archive values."""
        if embeddings is None:
            if hasattr(self.encoder, "critic_encoder"):
                batch_ = batch
                if self.is_stateful():
                    batch_ = dict(batch)
                    batch_[Columns.STATE_IN] = batch[Columns.STATE_IN][CRITIC]
                embeddings = self.encoder.critic_encoder(batch_)[ENCODER_OUT]
            else:
                embeddings = self.encoder(batch)[ENCODER_OUT][CRITIC]
        return self.vf(embeddings)

    def compute_multi_head_values(self, batch: Dict[str, Any], embeddings: Optional[Any] = None) -> torch.Tensor:
        """Value predictions of all heads, ``(..., 1 + K)``: column 0 env return, column j archive j
        (archive heads de-normalized to the intrinsic returns' scale)."""
        out = self.value_head_outputs(batch, embeddings)
        if not self.num_archives:
            return out
        mean, std = self.value_statistics()
        return torch.cat([out[..., :1], out[..., 1:] * std + mean], dim=-1)

    @override(DefaultPPOTorchRLModule)
    def compute_values(self, batch: Dict[str, Any], embeddings: Optional[Any] = None) -> torch.Tensor:
        """The env-return head only, so RLlib code that expects one value per timestep still works."""
        return self.value_head_outputs(batch, embeddings)[..., 0]
