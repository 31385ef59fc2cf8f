"""``SIPOConfig`` and ``SIPO``: one SIPO training run (paper Alg. 1, lines 8-28), as PPO is one in RLlib.

``SIPOConfig`` is PPO's config plus SIPO's hyperparameters (:class:`~rllib_sipo.algorithm.settings.SIPOSettings`),
set with ``.training(...)`` like any PPO setting (so YAML ``config:`` blocks and Tune search spaces
work unchanged) and checked in :meth:`SIPOConfig.validate`.

``SIPO`` runs PPO's training step, then one dual ascent step on the multipliers: the learners compute
intrinsic rewards and update policy, value heads and WD critics; on the driver, the learners'
aggregated sums become ``D_j`` (mean intrinsic return of the complete episodes of this batch) and
``lambda_j <- clip(lambda_j + eta (delta - D_j), 0, lambda_max)`` is pushed to every learner.
Computing ``D_j`` once from aggregated sums keeps it identical with ``num_learners > 1``.

Results carry, under ``result["sipo"]`` (one scalar per archive j; see docs/metrics.md):
``lambda_j``, ``D_j``, ``constraint_satisfied_j``, ``intrinsic_reward_mean_j``, ``num_archives``
and ``dual_update_skipped``. With several SIPO modules (multi-agent, not shared) the keys are
nested one level deeper by module id.

Config and algorithm share this module, as RLlib's ``ppo.py`` does: each refers to the other.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Dict, List

import numpy as np
from ray.rllib.algorithms.algorithm_config import DEPRECATED_VALUE
from ray.rllib.algorithms.ppo import PPO, PPOConfig
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import LEARNER_RESULTS

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.learner import SIPOTorchLearner
from rllib_sipo.algorithm.rl_module import SIPOTorchRLModule
from rllib_sipo.algorithm.settings import SIPO_SETTING_NAMES, SIPOSettings, check_settings
from rllib_sipo.archives.format import read_archive_metadata, validate_archive
from rllib_sipo.diversity.features import FeatureSpec


class MapEveryAgentTo:
    """A picklable ``policy_mapping_fn`` sending every agent to one module id (a shared policy)."""

    def __init__(self, module_id: str):
        self.module_id = module_id

    def __call__(self, agent_id, episode=None, **kwargs) -> str:
        return self.module_id

    def __eq__(self, other) -> bool:
        return isinstance(other, MapEveryAgentTo) and other.module_id == self.module_id


class SIPOConfig(PPOConfig):
    """PPO's config plus SIPO's settings (:class:`SIPOSettings`).

    Example::

        config = (
            SIPOConfig()
            .environment("Navigation2D", env_config={"num_landmarks": 4})
            .training(diversity_measure="rbf", delta=0.5, alpha=1.0, archives=["run/archive_1.parquet"])
        )
        algo = config.build_algo()
    """

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class or SIPO)
        for f in dataclasses.fields(SIPOSettings):
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            setattr(self, f.name, default)
        # Stacking needs the k - 1 states before an episode chunk's first state (features.py).
        self.episode_lookback_horizon = max(self.episode_lookback_horizon, self.state_stack - 1)

    @override(PPOConfig)
    def training(self, **kwargs) -> "SIPOConfig":
        """PPO's ``training(...)`` plus every :class:`SIPOSettings` field as a keyword."""
        for name in SIPO_SETTING_NAMES:
            if name in kwargs:
                value = kwargs.pop(name)
                setattr(self, name, list(value) if name == "archives" else value)
        if "state_stack" in self.__dict__:
            self.episode_lookback_horizon = max(self.episode_lookback_horizon, int(self.state_stack) - 1)
        if getattr(self, "shared_policy", None):
            self.multi_agent(policies={self.shared_policy}, policy_mapping_fn=MapEveryAgentTo(self.shared_policy))
        return super().training(**kwargs)

    @override(PPOConfig)
    def update_from_dict(self, config_dict) -> "SIPOConfig":
        """PPO's ``update_from_dict`` (YAML ``config:`` blocks, Tune trials), with SIPO's settings
        routed through :meth:`training` so derived values (the lookback for stacking) follow."""
        super().update_from_dict(config_dict)
        sipo = {k: v for k, v in config_dict.items() if k in SIPO_SETTING_NAMES}
        return self.training(**sipo) if sipo else self

    def sipo_settings(self) -> SIPOSettings:
        """The SIPO settings as one dataclass (for logging and manifests)."""
        return SIPOSettings(**{name: getattr(self, name) for name in SIPO_SETTING_NAMES})

    @property
    def feature_spec(self) -> FeatureSpec:
        return FeatureSpec(self.diversity_features)

    @property
    def num_archives(self) -> int:
        return len(self.archives)

    def archive_metadata(self):
        """Metadata of every archive (reads only the Parquet footers: milliseconds)."""
        try:
            return [read_archive_metadata(p) for p in self.archives]
        except FileNotFoundError as error:
            raise FileNotFoundError(
                f"{error} The config (or the checkpoint being restored) lists archives={list(self.archives)!r}. "
                "If the run directory was moved, rebuild the algorithm with the archives' new paths and restore "
                "the checkpoint into it: config = rllib_sipo.evaluation.rollouts.checkpoint_config(checkpoint, "
                "archives=[...]); algo = config.build_algo(); algo.restore_from_path(checkpoint) "
                "('rllib-sipo evaluate' does this from the run directory's manifest)."
            ) from None

    def stacked_feature_dim(self) -> int:
        """Dimension of one (stacked) feature vector, from the archives; 0 without archives."""
        metas = self.archive_metadata()
        return metas[0].stacked_dim if metas else 0

    @override(PPOConfig)
    def get_default_rl_module_spec(self) -> RLModuleSpec:
        return RLModuleSpec(module_class=SIPOTorchRLModule)

    @override(PPOConfig)
    def get_default_learner_class(self):
        return SIPOTorchLearner

    @property
    @override(PPOConfig)
    def _model_config_auto_includes(self) -> Dict[str, Any]:
        return super()._model_config_auto_includes | {
            C.MODEL_NUM_ARCHIVES: self.num_archives,
            C.MODEL_FEATURE_DIM: self.stacked_feature_dim() if self.archives else 0,
            C.MODEL_USE_WD: self.diversity_measure == "wd",
            C.MODEL_WD_HIDDEN: tuple(self.wd_critic_hidden),
        }

    @override(PPOConfig)
    def get_state(self) -> Dict[str, Any]:
        """RLlib's state, plus every attribute it dropped because it equals ``-1``.

        ``AlgorithmConfig.get_state`` removes each attribute ``== DEPRECATED_VALUE`` (the int ``-1``,
        RLlib's placeholder for deprecated settings), so ``delta=-1`` (or ``-1.0``) vanished from
        checkpoints and came back as the default ``None``. Real settings that equal ``-1`` are put
        back; RLlib's deprecated placeholders stay out (they are ``-1`` in a fresh config too).
        """
        state = super().get_state()
        fresh = type(self)().__dict__
        for key, value in self.__dict__.items():
            if key in state or key in ("algo_class", "_is_frozen"):
                continue  # kept by RLlib, or never part of the state
            placeholder = type(fresh.get(key)) is int and fresh[key] == DEPRECATED_VALUE
            if not placeholder:
                state[key] = value
        return state

    @override(PPOConfig)
    def validate(self) -> None:
        super().validate()
        self._validate_sipo_settings()

    def _validate_sipo_settings(self) -> None:
        """RLlib-side rules here; every SIPO setting's rule in :func:`~rllib_sipo.algorithm.settings.check_settings`."""
        if self.framework_str != "torch":
            self._value_error(
                f"SIPOConfig: framework={self.framework_str!r} is invalid: SIPO is torch only. Fix: .framework('torch')."
            )
        if not (self.enable_rl_module_and_learner and self.enable_env_runner_and_connector_v2):
            self._value_error(
                "SIPOConfig: the old API stack is not supported. Fix: keep RLlib's default new API stack (.api_stack(...) with both flags True)."
            )
        if self._validate_config:  # RLlib's switch for all validation errors (config.experimental)
            check_settings({name: getattr(self, name) for name in SIPO_SETTING_NAMES})
        if self.episode_lookback_horizon < self.state_stack - 1:
            self._value_error(
                f"SIPOConfig: episode_lookback_horizon={self.episode_lookback_horizon} is invalid: "
                f"stacking {self.state_stack} states needs >= {self.state_stack - 1}. Fix: "
                f".env_runners(episode_lookback_horizon={self.state_stack - 1})."
            )
        if self.archives:
            self._validate_archives()

    def _validate_archives(self) -> None:
        metas = self.archive_metadata()
        for path, meta in zip(self.archives, metas):
            validate_archive(meta, path=path, feature_spec=self.feature_spec, state_stack=self.state_stack)
        dims = {m.stacked_dim for m in metas}
        if len(dims) != 1:
            self._value_error(
                f"SIPOConfig: archives={self.archives} have different feature dimensions {sorted(dims)}. "
                "Fix: use archives collected with the same diversity_features and state_stack."
            )
        if self.feature_bounds is not None and len(self.feature_bounds[0]) != dims.pop():
            fail_dim = len(self.feature_bounds[0])
            self._value_error(
                f"SIPOConfig: feature_bounds has {fail_dim} entries per side, but the archives' stacked "
                f"features have {metas[0].stacked_dim}. Fix: give one bound per stacked feature."
            )


def _first_result(results):
    """The value of the first learner's answer in a ``RemoteCallResults``."""
    for result in results:
        return result.get()
    raise RuntimeError("No learner answered the SIPO dual-update call; check the learners' health.")


class SIPO(PPO):
    """State-based Intrinsic-reward Policy Optimization (Tune trainable name ``"SIPO"``)."""

    @classmethod
    @override(PPO)
    def get_default_config(cls) -> SIPOConfig:
        return SIPOConfig()

    @override(PPO)
    def training_step(self) -> None:
        super().training_step()
        self._sipo_dual_step()

    def _peek_learner(self, module_id: str, key: str, default=0.0) -> float:
        return float(self.metrics.peek((LEARNER_RESULTS, module_id, key), default=default))

    def measured_diversities(self, module_id: str) -> Dict[str, List[float]]:
        """This iteration's ``D_j`` and mean intrinsic reward per archive, from the learners' sums.

        ``diversity_aggregate="sum"``: ``D_j`` is the mean intrinsic return of the batch's complete
        episodes (NaN without one). ``"mean"``: the mean reward per scored state of the whole batch
        (the authors' per-step quantity), measured even when no episode fits in one batch.
        """
        num_episodes = self._peek_learner(module_id, C.NUM_COMPLETE_EPISODES)
        num_states = self._peek_learner(module_id, C.NUM_SCORED_STATES)
        diversities, rewards = [], []
        for j in range(1, self.config.num_archives + 1):
            total = self._peek_learner(module_id, C.per_archive_key(C.DIVERSITY_SUM, j))
            reward_sum = self._peek_learner(module_id, C.per_archive_key(C.INTRINSIC_REWARD_SUM, j))
            rewards.append(reward_sum / num_states if num_states else math.nan)
            if self.config.diversity_aggregate == "mean":
                diversities.append(rewards[-1])
            else:
                diversities.append(total / num_episodes if num_episodes else math.nan)
        return {"D": diversities, "r": rewards}

    def _sipo_dual_step(self) -> None:
        config: SIPOConfig = self.config
        self.metrics.log_value((C.RESULTS_KEY, C.NUM_ARCHIVES), config.num_archives, window=1)
        if not config.num_archives:
            return
        current = _first_result(self.learner_group.foreach_learner(lambda learner: learner.get_lambdas()))
        module_ids = sorted(current)
        measured = {mid: self.measured_diversities(mid) for mid in module_ids}
        step_now = not config.fixed_lambda and self.training_iteration >= config.lambda_warmup_iters
        diversities = {mid: measured[mid]["D"] for mid in module_ids}
        lambdas = (
            _first_result(self.learner_group.foreach_learner(lambda learner: learner.apply_dual_update(diversities)))
            if step_now
            else current
        )
        for mid in module_ids:
            prefix = (C.RESULTS_KEY,) if len(module_ids) == 1 else (C.RESULTS_KEY, mid)
            skipped = (not step_now) or all(np.isnan(measured[mid]["D"]))
            self.metrics.log_value(prefix + (C.DUAL_UPDATE_SKIPPED,), float(skipped), window=1)
            for j in range(config.num_archives):
                d = measured[mid]["D"][j]
                values = {
                    C.LAMBDA: lambdas[mid][j],
                    C.DIVERSITY: d,
                    C.CONSTRAINT_SATISFIED: math.nan if math.isnan(d) else float(d >= config.delta),
                    C.INTRINSIC_REWARD: measured[mid]["r"][j],
                }
                for name, value in values.items():
                    self.metrics.log_value(prefix + (C.per_archive_key(name, j + 1),), value, window=1)
