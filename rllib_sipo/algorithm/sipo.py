"""``SIPOConfig`` and ``SIPO``: one SIPO training run (paper Alg. 1, lines 8-28), as PPO is one in RLlib.

``SIPOConfig`` is PPO's config plus SIPO's hyperparameters (:class:`~rllib_sipo.algorithm.settings.SIPOSettings`),
set with ``.training(...)`` like any PPO setting (so YAML ``config:`` blocks and Tune search spaces
work unchanged) and checked in :meth:`SIPOConfig.validate`.

``SIPO`` runs PPO's training step, then one dual ascent step on the multipliers: the learners compute
intrinsic rewards and update policy, value heads and WD critics; on the driver, the learners'
aggregated sums become ``D_j`` (mean intrinsic return of the complete episodes of this batch) and
``lambda_j <- clip(lambda_j + eta (delta - D_j), 0, multiplier_max)`` is pushed to every learner.
Computing ``D_j`` once from aggregated sums keeps it identical with ``num_learners > 1``.

Results carry, under ``result["sipo"]`` (one scalar per archive j; see docs/metrics.md):
``lambda_j``, ``lambda_spread_j`` (max - min of lambda_j over the learners, 0 when healthy),
``diversity_j`` (the measured ``D_j``; also logged as ``D_j``, its name before 0.1.0, for one release),
``constraint_satisfied_j``, ``intrinsic_reward_mean_j``, ``num_archives`` and
``dual_update_skipped``; with ``constraint_mode="filter"`` (reward switching, no dual step) also
``accepted_fraction`` and ``novel_fraction_j``, with ``diversity_measure="mmd"`` (DIPG) ``mmd2_j`` and
``closest_fraction_j``. With several SIPO modules (multi-agent, not shared) the keys are
nested one level deeper by module id.

Config and algorithm share this module, as RLlib's ``ppo.py`` does: each refers to the other.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import math
import warnings
from typing import Any, Dict, List, Literal, Optional, Sequence, Tuple, Union

import numpy as np
from ray.rllib.algorithms.algorithm_config import DEPRECATED_VALUE, NotProvided
from ray.rllib.algorithms.ppo import PPO, PPOConfig
from ray.rllib.core import DEFAULT_POLICY_ID
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.policy.policy import PolicySpec
from ray.rllib.utils.annotations import override
from ray.rllib.utils.metrics import LEARNER_RESULTS

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.env_runner import SIPOMultiAgentEnvRunner
from rllib_sipo.algorithm.joint_population import (
    INNER_ENV_KEY,
    EpisodeMember,
    JointPopulationEnv,
    member_ids,
    probe_feature_dim,
)
from rllib_sipo.algorithm.latent_policy import LatentEnv, latent_env_config
from rllib_sipo.algorithm.learner import SIPOTorchLearner
from rllib_sipo.algorithm.ppo_settings import check_ppo_settings, ppo_settings_of
from rllib_sipo.algorithm.reward_sources import (
    RewardSwitch,
    find_reward_source,
    reward_source_class,
    reward_switch_class,
    takes_dual_step,
)
from rllib_sipo.algorithm.rl_module import SIPOTorchRLModule
from rllib_sipo.algorithm.settings import (
    DEPRECATED_SETTING_NAMES,
    SIPO_SETTING_NAMES,
    SIPOSettings,
    check_settings,
    renamed_settings,
)
from rllib_sipo.archives.format import read_archive_metadata, validate_archive
from rllib_sipo.diversity.episode_diversity import PER_STEP_AGGREGATES
from rllib_sipo.diversity.feature_scale import FEATURE_HIGH, FEATURE_LOW, range_key
from rllib_sipo.diversity.features import FeatureSpec
from rllib_sipo.envs.registration import register_envs
from rllib_sipo.registration import register_algorithm


class MapEveryAgentTo:
    """A picklable ``policy_mapping_fn`` sending every agent to one module id (a shared policy)."""

    def __init__(self, module_id: str):
        self.module_id = module_id

    def __call__(self, agent_id, episode=None, **kwargs) -> str:
        return self.module_id

    def __eq__(self, other) -> bool:
        return isinstance(other, MapEveryAgentTo) and other.module_id == self.module_id


def _stacking_lookback(config: "SIPOConfig", user_value):
    """``max(user value, state_stack - 1)``: stacking k states needs the k - 1 states before an
    episode chunk's first one in the episode's lookback buffer (see ``diversity.features``)."""
    stack = config.state_stack
    if isinstance(stack, int) and not isinstance(stack, bool) and isinstance(user_value, int) and stack >= 1:
        return max(user_value, stack - 1)
    return user_value  # validate() reports a bad state_stack


def _pbt_members(config: "SIPOConfig") -> int:
    """M of PBT (``pbt_members``), 0 for iterative learning (or while the value is still invalid)."""
    value = config.pbt_members
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 2 else 0


def _smerl_latents(config: "SIPOConfig") -> int:
    """M of SMERL (``smerl_latents``), 0 otherwise (or while the value is still invalid)."""
    value = config.smerl_latents
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 2 else 0


def _shared_policies(config: "SIPOConfig", user_value):
    """With ``shared_policy`` set: one module, ``{shared_policy: spec}`` (the user's spec for that id if
    given, else a default one); with ``pbt_members = M``: the M member modules; otherwise the user's
    ``multi_agent(policies=...)``."""
    members = _pbt_members(config)
    if members:
        return {mid: PolicySpec() for mid in member_ids(members)}
    shared = config.shared_policy
    if not shared:
        return user_value
    spec = user_value.get(shared) if isinstance(user_value, dict) else None
    return {shared: spec if spec is not None else PolicySpec()}


def _shared_policy_mapping(config: "SIPOConfig", user_value):
    """With ``shared_policy`` set: every agent maps to it; with ``pbt_members``: every episode to one
    member, in turn (:class:`~rllib_sipo.algorithm.joint_population.EpisodeMember`); otherwise the
    user's ``policy_mapping_fn``."""
    members = _pbt_members(config)
    if members:
        # One instance per validated config: it counts the episodes it dealt.
        return EpisodeMember(members, only=config.__dict__.get(_ROLLOUT_MEMBER))
    shared = config.shared_policy
    return MapEveryAgentTo(shared) if shared else user_value


def _joint_env(config: "SIPOConfig", user_value):
    """With ``pbt_members``: :class:`~rllib_sipo.algorithm.joint_population.JointPopulationEnv` around the
    user's env (so M member modules share the run); with ``smerl_latents``:
    :class:`~rllib_sipo.algorithm.latent_policy.LatentEnv` (the latent appended); otherwise the user's env."""
    if user_value is None:
        return user_value
    if _smerl_latents(config):
        return LatentEnv
    return JointPopulationEnv if _pbt_members(config) else user_value


def _joint_env_config(config: "SIPOConfig", user_value):
    """With ``pbt_members``: the user's env_config plus the env to wrap (read by ``JointPopulationEnv``); with
    ``smerl_latents``: plus the env, M and the fixed latent of a copy that plays one member (``LatentEnv``)."""
    env = config.user_setting("env")
    if env is None:
        return user_value
    if _smerl_latents(config):
        return latent_env_config(env, user_value, _smerl_latents(config), config.__dict__.get(_ROLLOUT_MEMBER))
    if not _pbt_members(config):
        return user_value
    return {**dict(user_value or {}), INNER_ENV_KEY: env}


#: The PPO config attributes RLlib reads whose value follows from SIPO's settings, each with its
#: derivation ``derive(config, user_value)``. ``SIPOConfig.validate()`` sets them, as RLlib's own
#: configs settle their values there: RLlib validates the config it builds an algorithm from (its own
#: copy) before any env runner, learner or module spec reads it.
DERIVED_RLLIB_SETTINGS = {
    "episode_lookback_horizon": _stacking_lookback,
    "policies": _shared_policies,
    "policy_mapping_fn": _shared_policy_mapping,
    "env": _joint_env,
    "env_config": _joint_env_config,
}


#: Private attribute of the archive-metadata cache (kept out of to_dict/get_state, see below).
_ARCHIVE_METADATA_CACHE = "_sipo_archive_metadata_cache"
#: Private attribute of the PBT feature-dim cache (same treatment).
_FEATURE_DIM_CACHE = "_sipo_feature_dim_cache"
#: Private attribute: with ``pbt_members``, the member whose rollouts a copied config samples
#: (:func:`rllib_sipo.algorithm.collect.collect_archive`); None = every member in turn.
_ROLLOUT_MEMBER = C.ROLLOUT_MEMBER
#: Private attribute: ``{name: (user's value, derived value)}`` of the last ``validate()``, for each of
#: :data:`DERIVED_RLLIB_SETTINGS` (see ``SIPOConfig.user_setting``).
_DERIVATION_RECORD = "_sipo_derived_settings"
_PRIVATE_ATTRIBUTES = (_ARCHIVE_METADATA_CACHE, _FEATURE_DIM_CACHE, _DERIVATION_RECORD)


class SIPOConfig(PPOConfig):
    """PPO's config plus SIPO's settings (:class:`SIPOSettings`).

    Example::

        config = (
            SIPOConfig()
            .environment("Navigation2D", env_config={"num_landmarks": 4})
            .training(diversity_measure="rbf", delta=0.5, alpha=1.0, archives=["run/archive_1.parquet"])
        )
        algo = config.build_algo()

    Some PPO settings follow from SIPO's (:data:`DERIVED_RLLIB_SETTINGS`); ``validate()`` sets them:
    ``episode_lookback_horizon`` is at least ``state_stack - 1``, and ``shared_policy`` makes
    ``policies`` one module and ``policy_mapping_fn`` map every agent to it. With ``pbt_members = M``
    (PBT, :mod:`rllib_sipo.algorithm.joint_population`) ``policies`` are the M members, each episode
    maps to one of them, ``env`` is the user's env wrapped in ``JointPopulationEnv`` (``env_config``
    carries the user's env); ``train_batch_size_per_learner`` is M x the user's at any time.
    ``to_dict()``, ``get_state()`` (Tune trials, YAML, checkpoints) and ``user_setting(name)`` keep the
    values the user set, so a copy validated again derives from its own current settings.
    """

    def __init__(self, algo_class=None):
        super().__init__(algo_class=algo_class or SIPO)
        for f in dataclasses.fields(SIPOSettings):
            default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            setattr(self, f.name, default)

    @override(PPOConfig)
    def training(
        self,
        *,
        diversity_measure: str = NotProvided,
        constraint_mode: str = NotProvided,
        filter_intrinsic: str = NotProvided,
        action_novelty_form: str = NotProvided,
        delta: Union[float, Literal["auto"], None] = NotProvided,
        alpha: Union[float, Literal["auto"]] = NotProvided,
        multiplier_max: float = NotProvided,
        multiplier_lr: float = NotProvided,
        multiplier_lr_scale: str = NotProvided,
        multiplier_decrease_scale: float = NotProvided,
        multiplier_init: float = NotProvided,
        hold_multipliers: bool = NotProvided,
        multiplier_warmup_iters: int = NotProvided,
        rbf_sigma2: Optional[float] = NotProvided,
        rbf_variance_per_dim: float = NotProvided,
        rbf_reward_form: str = NotProvided,
        rbf_chunk_size: int = NotProvided,
        rbf_estimator: str = NotProvided,
        rbf_coreset_size: int = NotProvided,
        wd_critic_lr: float = NotProvided,
        wd_clip: float = NotProvided,
        wd_critic_hidden: Tuple[int, ...] = NotProvided,
        wd_reward_form: str = NotProvided,
        wd_estimator: str = NotProvided,
        intrinsic_reward_horizon: float = NotProvided,
        value_norm_decay: float = NotProvided,
        diversity_aggregate: str = NotProvided,
        diversity_quantile: Optional[float] = NotProvided,
        intrinsic_reward_cap: Optional[float] = NotProvided,
        intrinsic_min_return: Optional[float] = NotProvided,
        archive_start_fraction: float = NotProvided,
        intrinsic_reward_at: str = NotProvided,
        diversity_features: Any = NotProvided,
        feature_normalization: str = NotProvided,
        feature_bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = NotProvided,
        state_stack: int = NotProvided,
        archives: List[str] = NotProvided,
        archive_policy_checkpoints: List[str] = NotProvided,
        archive_max_states: Optional[int] = NotProvided,
        shared_policy: Optional[str] = NotProvided,
        pbt_members: int = NotProvided,
        dvd_embedding: str = NotProvided,
        dvd_horizon: Optional[int] = NotProvided,
        dvd_sigma2: Optional[float] = NotProvided,
        dvd_arms: Tuple[float, ...] = NotProvided,
        smerl_latents: int = NotProvided,
        smerl_return_threshold: Optional[float] = NotProvided,
        recurrent_layer: Optional[str] = NotProvided,
        **kwargs,
    ) -> "SIPOConfig":
        """Sets the training related configuration: SIPO's settings, then PPO's.

        Every SIPO setting is a field of :class:`~rllib_sipo.algorithm.settings.SIPOSettings`
        (its type and default); what it means is written here, once. The old names of the settings
        renamed in 0.1.0 (``lambda_init``, ``lambda_max``, ``lambda_lr``, ``lambda_lr_scale``,
        ``lambda_decrease_scale``, ``lambda_warmup_iters``, ``fixed_lambda``, ``rbf_gamma``:
        :data:`~rllib_sipo.setting_names.DEPRECATED_SETTING_NAMES`) still work for one release, with a
        DeprecationWarning; an old name together with its new one is an error.

        Args:
            diversity_measure: "rbf" (SIPO-RBF, Eq. 7), "wd" (SIPO-WD, Eq. 8), "ce" or "mmd". "ce": the
                CE ablation's action-based measure (Sec. 6.3, App. D.4: delta 3.8, alpha 1/1000 of the
                WD setting's), r_int_j = -log pi_j(a_t | s_t) of the new policy's action under archived
                policy j (rllib_sipo.diversity.action_novelty); needs archive_policy_checkpoints.
                "mmd": the DIPG baseline (App. D.3; rllib_sipo.diversity.mmd), the MMD with SIPO-RBF's
                kernel (rbf_sigma2 / rbf_variance_per_dim) and features against the closest archive (smallest MMD,
                chosen per batch), maximized by policy gradient with the per-state witness reward
                2 (mu_P(s) - mu_Q(s)) weighted by alpha (the paper: 0.1); no threshold (delta may be
                None), no dual step (lambda_j reports the choice: 1 for the closest archive, else 0).
            constraint_mode: "lagrangian": the constraint D_j >= delta by gradient descent-ascent on
                the multipliers (Eq. 6, Alg. 1); "filter": reward switching instead, no dual step
                (RSPO, Zhou et al. 2022, and the paper's filter ablation, Sec. 6.3): a trajectory whose
                own D_j is below delta for some archive gets no task reward, the multipliers stay at
                multiplier_init (rllib_sipo.diversity.reward_switching). RSPO = diversity_measure "ce" +
                constraint_mode "filter"; the filter ablation = a state measure + "filter".
            filter_intrinsic: constraint_mode "filter" only: which trajectories get the intrinsic
                reward against archive j: "rejected" (those not novel against j: RSPO's switch),
                "rejection_rate" (all, scaled by the batch's fraction not novel against j: the
                authors' RSPO code by default) or "every" (all, unscaled: the filter ablation's
                example, so that ending novel but off a goal never earns less than staying near an
                archive).
            action_novelty_form: diversity_measure "ce" only: "nll": -log pi_j(a|s) (the paper's CE);
                "rspo": the authors' RSPO code, the same for discrete actions and ||a - mu_j(s)||^2 / 2
                for Gaussian ones (the log-density scaled by sigma^2, without constants).
            delta: Diversity threshold delta of the constraint D_j >= delta (Eq. 2). Required once
                archives are given: it depends on the env and reward form; App. B.6 sets
                delta = 1.2-1.4 x D(pi_0, pi_1). "auto" (population driver only): chosen after
                policy 1 from archive 1's self-spread (rllib_sipo.population.calibration).
            alpha: Intrinsic reward scale alpha (Alg. 1 line 21). Table 9: 1.0 for SIPO-WD in 3v1
                and corner. "auto" (population driver only): App. B.6's balance
                max J = alpha * c2 * multiplier_max * delta, from policy 1's returns.
            multiplier_max: Upper clip lambda_max of every multiplier (Table 12: 1; Table 10, navigation:
                10). Was ``lambda_max``.
            multiplier_lr: Dual ascent step eta_lambda (Table 12: 0.1; Table 10, navigation: 0.5). Was
                ``lambda_lr``.
            multiplier_lr_scale: "absolute": the dual step is multiplier_lr * (delta - D_j) (Eq. 6, Alg. 1
                line 23); "delta": multiplier_lr * (delta - D_j) / |delta|, so a deficit of one delta
                moves lambda_j by multiplier_lr whatever the scale of D (for delta="auto"). Was
                ``lambda_lr_scale``.
            multiplier_decrease_scale: Factor in (0, 1] on the dual step of a met constraint (D_j > delta),
                which lowers lambda_j; 1 is Eq. 6. Below 1 the multiplier of a policy that just met
                the constraint by a detour falls slowly, so the policy is not pulled back to the
                archived strategy before it settles (issue 26: with 1, policy 2 took the maze's detour
                and returned to the straight corridor as lambda_1 fell to 0). Was ``lambda_decrease_scale``.
            multiplier_init: Initial multiplier (Alg. 1 line 6: 0; App. D.4 fix-L ablation: 0.2 with
                hold_multipliers=True). Was ``lambda_init``.
            hold_multipliers: Keep the multipliers at multiplier_init (the paper's fix-L ablation, Sec. 6.3).
                Was ``fixed_lambda``.
            multiplier_warmup_iters: Iterations before the first dual step (the multipliers stay at
                multiplier_init meanwhile). Was ``lambda_warmup_iters``.
            rbf_sigma2: Explicit RBF variance sigma^2; None = rbf_variance_per_dim x stacked feature dim
                (authors' code).
            rbf_variance_per_dim: Per-dimension RBF variance: sigma^2 = rbf_variance_per_dim x stacked
                feature dim (Table 9: 0.02; App. B.6 "performs robustly well"). Was ``rbf_gamma``.
            rbf_reward_form: "paper": Eq. 7, -(1/H) mean exp(-d^2 / 2 sigma^2) (negative,
                delta < 0); "log": the authors' code, -log(mean exp(...) + eps) (a positive
                novelty, delta > 0).
            rbf_chunk_size: Archive chunk size of the vectorized RBF computation (bounds memory to
                chunk x batch).
            rbf_estimator: "exact": the RBF kernel mean over every archived state, O(archive size)
                per state; "coreset": over a weighted Gaussian coreset of each archive, O(cells) per
                state whatever the archive size (issue 14, rllib_sipo.diversity.coreset).
            rbf_coreset_size: Cells per archive of rbf_estimator="coreset" (more: closer to exact and
                slower; README "Intrinsic rewards whose cost does not grow with the archive").
            wd_critic_lr: Wasserstein critic learning rate (Table 12: discriminator lr 1e-4);
                RMSprop as in WGAN.
            wd_clip: Weight clip of the WD critics (Sec. 5.2: [-0.01, 0.01], following Arjovsky
                et al. 2017).
            wd_critic_hidden: Hidden layers of each WD critic (App. D.3: 2-layer network with 64
                units).
            wd_reward_form: "paper": Eq. 8, (1/H)(f(s) - mean f(archive)); "td": authors' code,
                f(s_{t+1}) - f(s_t).
            wd_estimator: How SIPO-WD gets the potential f of Eq. 8. "critic" (default, the
                paper): a weight-clipped critic trained by RMSprop (wd_clip, wd_critic_lr,
                wd_critic_hidden). "exact": the optimal-transport potential between each batch's
                scored states and the archive (POT; rllib_sipo.diversity.wasserstein_exact), which
                keeps pointing away from an archive the policy overlaps; D_j is then the exact W_1
                in feature units. Meant for episode-end scoring or small archives (N x M per batch).
            intrinsic_reward_horizon: H in Eq. 7 and 8 (the "paper" forms and DIPG divide by it); 1 = no
                scaling. Another value is refused where the reward has no 1/H (RBF "log", WD "td", CE).
            value_norm_decay: EMA decay of the archive heads' value normalization (MAPPO's
                ValueNorm, App. D.2 "all practical tricks of Yu et al. 2021"); per training
                iteration.
            diversity_aggregate: How an episode's intrinsic rewards make its D_j: "sum" (Eq. 7/8
                summed over the actual length), "mean" (each reward divided by its episode's length:
                Eq. 7/8 with H = the episode's own length; D_j = the batch's mean reward per scored
                state, the authors' per-step quantity; length-independent) or "excess" (D_j as "mean";
                each step is paid r_t - delta, undivided: the same constraint with a Markov reward, so
                failing early does not escape it; what delta: auto takes where episodes run to the time
                limit).
            diversity_quantile: None: D_j is the mean over episodes (Eq. 2). A number q in (0, 1):
                D_j is the q-quantile of the batch's complete episodes' intrinsic returns, so the
                constraint asks a share 1 - q of the episodes to differ (issue 26: with the mean, a
                policy that mostly repeats the archived route and sometimes explores meets delta).
            intrinsic_reward_cap: None, or c >= 1: each state's intrinsic reward is at most c x |delta|
                (log-form SIPO-RBF, SIPO-WD), so novelty beyond the threshold is not paid without
                bound (issue 26: log-form RBF novelty grows with the squared distance, and a policy
                wandering far from the maze's goal outbid every route that reached it).
            intrinsic_min_return: None or a task return: intrinsic rewards are paid only to episodes
                whose task return reaches it, and only once they end (SMERL's gate, Kumar et al.
                2020, App. D.3), so novelty never pays for failing the task.
            archive_start_fraction: Drop archive states with timestep <= this fraction of the mean
                archive episode length (every policy starts there; the authors' code: 0.05).
                0 keeps every state.
            intrinsic_reward_at: "every_step" (Alg. 1) or "episode_end": only the final state is
                scored (App. D.1, navigation).
            diversity_features: Where the diversity features come from (see
                rllib_sipo.diversity.features): None = whole observation, [indices],
                {"slice": [a, b]}, "info:KEY" (e.g. "info:global_state"), "fn:NAME".
            feature_normalization: "minmax": scale every feature to [-1, 1] with bounds from the
                archives (authors' code) or feature_bounds; "none": raw features.
            feature_bounds: Optional fixed (low, high) bounds per stacked feature (lists of equal
                length) for "minmax".
            state_stack: Number of recent states stacked into one feature vector (Sec. 5.2: 4).
                The env runners' ``episode_lookback_horizon`` is at least ``state_stack - 1``
                (the states stacked before a chunk's first one), whatever it is set to.
            archives: Archive paths (or pyarrow URIs) of the earlier policies 1..i-1; empty =
                plain PPO (iteration 1).
            archive_policy_checkpoints: diversity_measure "ce" only: the final Algorithm checkpoint of
                each archive's policy, in the order of archives (the population driver fills it from
                population.json's checkpoint_path records); the learner reads each archived RLModule
                from it (rllib_sipo.algorithm.archive_policies).
            archive_max_states: Uniform subsample cap on the states used from each archive
                (bounds the reward's cost).
            shared_policy: Multi-agent envs: the module id of ONE policy shared by every agent
                (paper Sec. 5.2: an agent-ID-conditioned policy shared across agents). Then
                ``policies`` is that one module and ``policy_mapping_fn`` maps every agent to it,
                so YAML files need no Python mapping function. None = configure
                ``multi_agent()`` yourself.
            pbt_members: 0 = iterative learning (the paper's IL, Eq. 2: this run is one policy,
                constrained by ``archives``). M >= 2 = population-based training (PBT, Eq. 1; Sec. 4.1,
                Table 1, the PBT ablation of Table 5): M member modules ``member_1..member_M`` trained
                jointly in this run, episodes dealt to the members in turn, each member constrained
                against the other members' states of the same batch (its own multipliers, value heads
                and WD critics; rllib_sipo.algorithm.joint_population). No archives; delta and alpha
                numbers; feature_bounds or feature_normalization="none". Give the run M x a policy's
                IL env steps (the population driver does) for IL's total budget.
            dvd_embedding: diversity_measure "dvd" only (DvD, App. D.3; rllib_sipo.algorithm.reward_sources.dvd):
                the behavioural embedding of an episode. "actions": its actions along the trajectory,
                concatenated (App. D.3: one-hot for discrete actions; the action vector for continuous
                ones); "states": the diversity features (diversity_features, normalized) of its reached states.
            dvd_horizon: diversity_measure "dvd" only: the number H of steps an embedding covers (longer
                episodes are truncated, shorter ones padded with zero rows); None = the env's time limit
                (spec.max_episode_steps or its max_episode_steps attribute).
            dvd_sigma2: diversity_measure "dvd" only: sigma^2 of DvD's RBF kernel between the members'
                embeddings; None = the embedding's length (App. D.3).
            dvd_arms: diversity_measure "dvd" only: the diversity weights the Thompson-sampling bandit
                chooses from each iteration (DvD: [0, 0.5]); one arm = a fixed weight. The intrinsic
                advantage is weighted by alpha x the chosen weight.
            smerl_latents: 0 = not SMERL. M >= 2 = the SMERL baseline (Kumar et al. 2020; App. D.3), with
                diversity_measure "smerl" (``method: smerl``): one policy conditioned on a one-hot latent z
                of M values appended to the observation (drawn per episode; rllib_sipo.algorithm.latent_policy),
                a discriminator q(z | s) on the diversity features (2 layers of 64, Adam at lr), and the
                intrinsic reward alpha * (log q(z | s) + log M) (alpha 0.1; + log M = -log p(z), as DIAYN and the authors' code) on one extra value head, paid only to
                episodes whose task return reaches smerl_return_threshold. Each latent is one policy of the
                population (archives, evaluation); train_batch_size_per_learner is M x the user's, and the
                driver gives the run M x a policy's env steps. diversity_features must exclude the latent.
            smerl_return_threshold: SMERL only, required: the task return an episode must reach for its
                intrinsic reward to be paid (App. D.3: 0.9 x the task's success return, e.g. 0.9 on
                Navigation2D).
            recurrent_layer: None = the encoder RLlib's ``model_config`` asks for (an MLP by default);
                "gru" = the paper's recurrent policy and critic (App. D.2: a GRU encoder), "lstm" = an LSTM.
                Sets ``model_config`` ``use_lstm=True`` (its ``lstm_cell_size``, ``max_seq_len`` apply).
                Replaces ``model_config={"sipo_recurrent_layer": ...}``, still read with a DeprecationWarning.
            **kwargs: PPO's and RLlib's training settings, forwarded to ``PPOConfig.training()``
                (and the old names of renamed SIPO settings, see above).

        Returns:
            This updated SIPOConfig object.
        """
        given = {
            name: value for name, value in locals().items() if name in SIPO_SETTING_NAMES and value is not NotProvided
        }
        old = {name: kwargs.pop(name) for name in DEPRECATED_SETTING_NAMES if name in kwargs}
        settings = renamed_settings({**given, **old}, where="SIPOConfig.training()")
        super().training(**kwargs)
        for name, value in settings.items():
            listed = name in ("archives", "archive_policy_checkpoints") and isinstance(value, tuple)
            setattr(self, name, list(value) if listed else value)
        return self

    @override(PPOConfig)
    def to_dict(self) -> Dict[str, Any]:
        with self._user_settings_in_place():
            config = super().to_dict()
        for private in _PRIVATE_ATTRIBUTES:
            config.pop(private, None)
        return config

    def user_setting(self, name: str) -> Any:
        """The value the user gave the RLlib attribute ``name`` of :data:`DERIVED_RLLIB_SETTINGS`.

        Before ``validate()`` that is the attribute itself. After it, the attribute holds the derived
        value and this returns the one it was derived from; a value the user set since (e.g. a later
        ``.multi_agent(policies=...)``) is the user's again. (An int the user set to exactly the derived
        value cannot be told apart from it and counts as derived.)
        """
        current = self.__dict__.get(name)
        user, derived = self.__dict__.get(_DERIVATION_RECORD, {}).get(name, (current, current))
        return user if derived is current else current

    def _derive_rllib_settings(self) -> None:
        """Sets each of :data:`DERIVED_RLLIB_SETTINGS` from the user's value and the current settings.

        All derivations read the user's values (one reads another's: PBT's env_config carries the
        user's env), so they are computed first and set together. Written into ``__dict__`` as
        ``validate()`` may run on a config RLlib has frozen.
        """
        user = {name: self.user_setting(name) for name in DERIVED_RLLIB_SETTINGS}
        record = {name: (user[name], derive(self, user[name])) for name, derive in DERIVED_RLLIB_SETTINGS.items()}
        for name, (_, derived) in record.items():
            self.__dict__[name] = derived
        self.__dict__[_DERIVATION_RECORD] = record

    @contextlib.contextmanager
    def _user_settings_in_place(self):
        """The user's values in the derived attributes while RLlib's ``to_dict``/``get_state`` read
        ``vars(self)``; the derived values are back afterwards."""
        user = {name: self.user_setting(name) for name in DERIVED_RLLIB_SETTINGS if name in self.__dict__}
        derived = {name: self.__dict__[name] for name in user}
        self.__dict__.update(user)
        try:
            yield
        finally:
            self.__dict__.update(derived)

    @override(PPOConfig)
    def update_from_dict(self, config_dict: Dict[str, Any]) -> "SIPOConfig":
        """RLlib's, with the old names of renamed settings mapped to the new ones, silently: this is how
        Tune's trial params (and a checkpoint's config without its class) come back, recorded with the
        names of the version that wrote them. The entries users write in go through ``training()`` or
        :mod:`rllib_sipo.population.experiment`, which warn."""
        return super().update_from_dict(renamed_settings(config_dict, where="SIPOConfig", warn=False))

    @classmethod
    @override(PPOConfig)
    def from_state(cls, state: Dict[str, Any]) -> "SIPOConfig":
        """RLlib's, with the old names of renamed settings in ``state`` (a checkpoint written before the
        rename) mapped to the new ones, silently; without it they would be stray attributes and the
        restored config would hold the defaults."""
        return super().from_state(renamed_settings(state, where="SIPOConfig checkpoint", warn=False))

    def sipo_settings(self) -> SIPOSettings:
        """The SIPO settings as one dataclass (for logging and manifests)."""
        return SIPOSettings(**{name: getattr(self, name) for name in SIPO_SETTING_NAMES})

    @property
    def feature_spec(self) -> FeatureSpec:
        return FeatureSpec(self.diversity_features)

    @property
    def train_batch_size_per_learner(self) -> int:
        """RLlib's, times M with ``pbt_members = M``: each member then trains on about the user's batch per
        iteration (IL's per-policy batch), so an iteration takes one IL iteration's steps per member."""
        value = PPOConfig.train_batch_size_per_learner.fget(self)
        members = _pbt_members(self) or _smerl_latents(self)
        return value * members if members and isinstance(value, int) else value

    @train_batch_size_per_learner.setter
    def train_batch_size_per_learner(self, value: int) -> None:
        PPOConfig.train_batch_size_per_learner.fset(self, value)

    @property
    def num_archives(self) -> int:
        """K, the constraints (archive heads) of each module: the archives, or with PBT the other M - 1 members
        (DvD: one head, the population's diversity; SMERL: one head, log q(z | s))."""
        if _smerl_latents(self):
            return 1  # SMERL's one intrinsic head, log q(z | s)
        members = _pbt_members(self)
        if members:  # one head per peer, or the source's own count (DvD: 1, the population's log det K)
            source = find_reward_source(self.diversity_measure)
            return source.pbt_heads(members - 1) if source is not None else members - 1
        return len(self.archives)

    @property
    def records_feature_range(self) -> bool:
        """Whether the learner logs the range of the features it trains on (policy 1 of a population).

        True without archives when ``feature_normalization="minmax"`` has no ``feature_bounds``: the
        driver then takes the population's scale from this range where the observation space gives
        none (:mod:`rllib_sipo.diversity.feature_scale`). Not for PBT (its members need the bounds
        from the start) nor for a source that scores actions ("ce").
        """
        return (
            not self.archives
            and not _pbt_members(self)
            and not _smerl_latents(self)
            and self.feature_normalization == "minmax"
            and self.feature_bounds is None
            and getattr(find_reward_source(self.diversity_measure), "scores_states", True)
        )

    def archive_metadata(self):
        """Metadata of every archive: read once per list of paths (the Parquet footers) and cached.

        ``validate()`` and the model config (feature dim) ask for it repeatedly; the cache is keyed
        by the paths, so changing ``archives`` reads again. It travels with copies and pickles of
        this config (to env runners and learners), not with ``get_state``/``to_dict``, so a
        restored checkpoint or a Tune trial reads the files again (and fails clearly if they moved).
        """
        key = tuple(self.archives)
        cached = self.__dict__.get(_ARCHIVE_METADATA_CACHE)
        if cached is not None and cached[0] == key:
            return list(cached[1])
        try:
            metas = [read_archive_metadata(p) for p in key]
        except FileNotFoundError as error:
            raise FileNotFoundError(
                f"{error} The config (or the checkpoint being restored) lists archives={list(self.archives)!r}. "
                "If the run directory was moved, rebuild the algorithm with the archives' new paths and restore "
                "the checkpoint into it: config = rllib_sipo.evaluation.rollouts.checkpoint_config(checkpoint, "
                "archives=[...]); algo = config.build_algo(); algo.restore_from_path(checkpoint) "
                "('rllib-sipo evaluate' does this from the run directory's manifest)."
            ) from None
        self.__dict__[_ARCHIVE_METADATA_CACHE] = (key, metas)
        return list(metas)

    def stacked_feature_dim(self) -> int:
        """Dimension of one (stacked) feature vector, from the archives; 0 without archives. With PBT:
        from ``feature_bounds`` if given, else from one reset of the env (cached like the metadata)."""
        if _pbt_members(self) or _smerl_latents(self):
            if self.feature_bounds is not None:
                return len(self.feature_bounds[0])
            user_env = self.user_setting("env")
            user_env_config = {
                k: v for k, v in (self.user_setting("env_config") or {}).items() if not str(k).startswith("_sipo_")
            }
            key = (repr(user_env), repr(sorted((user_env_config or {}).items())), repr(self.diversity_features))
            key = key + (self.state_stack,)
            cached = self.__dict__.get(_FEATURE_DIM_CACHE)
            if cached is None or cached[0] != key:
                dim = probe_feature_dim(user_env, user_env_config or {}, self.feature_spec, self.state_stack)
                cached = (key, dim)
                self.__dict__[_FEATURE_DIM_CACHE] = cached
            return cached[1]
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
        source = find_reward_source(self.diversity_measure)  # None for a measure validate() refuses
        return super()._model_config_auto_includes | {
            C.MODEL_NUM_ARCHIVES: self.num_archives,
            C.MODEL_FEATURE_DIM: self.stacked_feature_dim() if self.num_archives else 0,
            C.MODEL_USE_WD: source is not None and source.uses_critics(self),
            C.MODEL_WD_HIDDEN: tuple(self.wd_critic_hidden),
            C.MODEL_SMERL_LATENTS: _smerl_latents(self),
            **({"use_lstm": True, C.MODEL_RECURRENT_LAYER: self.recurrent_layer} if self.recurrent_layer else {}),
        }

    @override(PPOConfig)
    def get_state(self) -> Dict[str, Any]:
        """RLlib's state, plus every attribute it dropped because it equals ``-1``.

        ``AlgorithmConfig.get_state`` removes each attribute ``== DEPRECATED_VALUE`` (the int ``-1``,
        RLlib's placeholder for deprecated settings), so ``delta=-1`` (or ``-1.0``) vanished from
        checkpoints and came back as the default ``None``. Real settings that equal ``-1`` are put
        back; RLlib's deprecated placeholders stay out (they are ``-1`` in a fresh config too).
        The archive-metadata cache stays out (see :meth:`archive_metadata`), and the derived RLlib
        attributes hold the user's values (``user_setting``).
        """
        with self._user_settings_in_place():
            state = super().get_state()
            fresh = type(self)().__dict__
            for key, value in self.__dict__.items():
                if key in state or key in ("algo_class", "_is_frozen", *_PRIVATE_ATTRIBUTES):
                    continue  # kept by RLlib, or never part of the state
                placeholder = type(fresh.get(key)) is int and fresh[key] == DEPRECATED_VALUE
                if not placeholder:
                    state[key] = value
        for private in _PRIVATE_ATTRIBUTES:
            state.pop(private, None)
        return state

    @override(PPOConfig)
    def validate(self) -> None:
        if self._validate_config:  # PPO's ranges first: RLlib's own checks assume them (issue 27)
            check_ppo_settings(ppo_settings_of(self))
        self._validate_shared_policy()
        # Before RLlib's checks, which read the policies and the env (DERIVED_RLLIB_SETTINGS).
        self._derive_rllib_settings()
        super().validate()
        self._validate_sipo_settings()
        self._warn_old_recurrent_layer_key()
        if self.env_runner_cls is None and self.is_multi_agent:
            # RLlib's MultiAgentEnvRunner re-validates every finished episode after every env step;
            # ours converts each once (same episodes, faster; rllib_sipo.algorithm.env_runner).
            self.env_runner_cls = SIPOMultiAgentEnvRunner

    def _warn_old_recurrent_layer_key(self) -> None:
        """``model_config={"sipo_recurrent_layer": ...}`` was the only user knob outside the settings."""
        old = self.model_config.get(C.MODEL_RECURRENT_LAYER)
        if old is not None and self.recurrent_layer is None:
            warnings.warn(
                f"model_config {{'{C.MODEL_RECURRENT_LAYER}': {old!r}}} is deprecated and goes in the next release: "
                f"use .training(recurrent_layer={old!r}) (YAML: config: {{recurrent_layer: {old}}}), which also "
                "sets use_lstm=True.",
                DeprecationWarning,
                stacklevel=3,
            )

    def _validate_shared_policy(self) -> None:
        """``shared_policy`` replaces ``policies``: a ``multi_agent(policies=...)`` naming other modules
        would be ignored, so it is an error rather than a silent override."""
        shared = self.shared_policy
        user_policies = set(self.user_setting("policies") or ())
        if shared and user_policies - {shared, DEFAULT_POLICY_ID}:
            self._value_error(
                f"SIPOConfig: shared_policy={shared!r} maps every agent to one module, but "
                f"multi_agent(policies=...) lists {sorted(user_policies)}. Fix: drop shared_policy and keep your "
                f"multi_agent() setup, or drop multi_agent(policies=...) (or list only {shared!r})."
            )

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
        if self.archives:
            self._validate_archives()
        mode = str(getattr(self.gym_env_vectorize_mode, "value", self.gym_env_vectorize_mode)).lower()
        if _pbt_members(self) and mode == "vector_entry_point":
            self._value_error(
                f"SIPOConfig: gym_env_vectorize_mode={self.gym_env_vectorize_mode!r} cannot be used with "
                f"pbt_members={self.pbt_members}: PBT runs the env as a multi-agent env, which RLlib vectorizes "
                "itself. Fix: drop gym_env_vectorize_mode (or set it to 'sync')."
            )
        if _smerl_latents(self) and mode == "vector_entry_point":
            self._value_error(
                f"SIPOConfig: gym_env_vectorize_mode={self.gym_env_vectorize_mode!r} cannot be used with "
                f"smerl_latents={self.smerl_latents}: SMERL wraps each env copy to append its latent, and the env's "
                "vector entry point builds unwrapped copies. Fix: drop gym_env_vectorize_mode (or set it to 'sync')."
            )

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


def _every_result(results) -> list:
    """The values of every learner's answer in a ``RemoteCallResults`` (at least one)."""
    values = [result.get() for result in results]
    if not values:
        raise RuntimeError("No learner answered the SIPO dual-update call; check the learners' health.")
    return values


def lambda_spread(per_learner: Sequence[Dict[str, List[float]]]) -> Dict[str, List[float]]:
    """Per module and archive, ``max - min`` of ``lambda_j`` over the learners' answers: 0 while every
    learner holds the same multipliers (they all take the same dual step from the aggregated D_j)."""
    return {
        mid: [float(np.ptp([answer[mid][j] for answer in per_learner])) for j in range(len(per_learner[0][mid]))]
        for mid in per_learner[0]
    }


class SIPO(PPO):
    """State-based Intrinsic-reward Policy Optimization (Tune trainable name ``"SIPO"``)."""

    def __init__(self, config: Optional[SIPOConfig] = None, env=None, **kwargs):
        # Tune keeps env names in the Ray cluster, which forgets them in a ray.init after a ray.shutdown;
        # RLlib looks config.env up as the algorithm is built (rllib_sipo.registration).
        register_envs()
        super().__init__(config=config, env=env, **kwargs)

    @classmethod
    @override(PPO)
    def get_default_config(cls) -> SIPOConfig:
        return SIPOConfig()

    def _source_driver(self):
        """The reward source's driver-side companion (DvD's bandit), built once; None for the other measures."""
        if not hasattr(self, "_sipo_source_driver"):
            source = reward_source_class(self.config.diversity_measure)
            self._sipo_source_driver = source.driver(self.config) if self.config.num_archives else None
        return self._sipo_source_driver

    @override(PPO)
    def training_step(self) -> None:
        driver = self._source_driver()
        if driver is not None:
            driver.before_iteration(self)
        super().training_step()
        self._sipo_dual_step()
        if driver is not None:
            driver.after_iteration(self)

    @override(PPO)
    def get_state(self, *args, **kwargs) -> Dict[str, Any]:
        """RLlib's state, plus the reward source's driver state (DvD's bandit), so a restore continues it."""
        state = super().get_state(*args, **kwargs)
        driver = self._source_driver()
        if driver is not None:
            state[C.DVD_BANDIT_STATE] = driver.get_state()
        return state

    @override(PPO)
    def set_state(self, state: Dict[str, Any]) -> None:
        super().set_state(state)
        driver = self._source_driver()
        if driver is not None and C.DVD_BANDIT_STATE in state:
            driver.set_state(state[C.DVD_BANDIT_STATE])

    def _peek_learner(self, module_id: str, key: str, default=0.0) -> float:
        return float(self.metrics.peek((LEARNER_RESULTS, module_id, key), default=default))

    def measured_diversities(self, module_id: str) -> Dict[str, List[float]]:
        """This iteration's ``D_j`` and mean intrinsic reward per archive, from the learners' sums.

        ``diversity_aggregate="sum"``: ``D_j`` is the mean intrinsic return of the batch's complete
        episodes (NaN without one); with ``diversity_quantile`` q, their q-quantile (either aggregate). ``"mean"``: the mean reward per scored state of the whole batch
        (the authors' per-step quantity), measured even when no episode fits in one batch.
        """
        num_episodes = self._peek_learner(module_id, C.NUM_COMPLETE_EPISODES)
        num_states = self._peek_learner(module_id, C.NUM_SCORED_STATES)
        diversities, rewards = [], []
        for j in range(1, self.config.num_archives + 1):
            total = self._peek_learner(module_id, C.per_archive_key(C.DIVERSITY_SUM, j))
            reward_sum = self._peek_learner(module_id, C.per_archive_key(C.INTRINSIC_REWARD_SUM, j))
            rewards.append(reward_sum / num_states if num_states else math.nan)
            if self.config.diversity_quantile is not None:
                key = (LEARNER_RESULTS, module_id, C.per_archive_key(C.DIVERSITY_QUANTILE, j))
                diversities.append(float(self.metrics.peek(key)) if num_episodes and key in self.metrics else math.nan)
            elif self.config.diversity_aggregate in PER_STEP_AGGREGATES:
                diversities.append(rewards[-1])
            else:
                diversities.append(total / num_episodes if num_episodes else math.nan)
        return {"D": diversities, "r": rewards}

    def switching_fractions(self, module_id: str) -> Dict[str, float]:
        """``constraint_mode="filter"``: this iteration's fraction of judged trajectories that kept their
        task reward (``accepted_fraction``) and that were novel against archive j (``novel_fraction_j``),
        from the learners' summed counts (NaN when none was judged)."""
        return RewardSwitch.result_metrics(lambda key: self._peek_learner(module_id, key), self.config.num_archives)

    def _sipo_dual_step(self) -> None:
        config: SIPOConfig = self.config
        self.metrics.log_value((C.RESULTS_KEY, C.NUM_ARCHIVES), config.num_archives, window=1)
        if config.records_feature_range:
            self._log_feature_range()
        if not config.num_archives:
            return
        current = _every_result(self.learner_group.foreach_learner(lambda learner: learner.get_lambdas()))
        module_ids = sorted(current[0])
        measured = {mid: self.measured_diversities(mid) for mid in module_ids}
        # GDA only: reward switching (RSPO and the filter ablation) and DIPG's source take no dual step
        # (Sec. 6.3, App. D.3); the multipliers stay.
        step_now = (
            takes_dual_step(config)
            and not config.hold_multipliers
            and self.training_iteration >= config.multiplier_warmup_iters
        )
        diversities = {mid: measured[mid]["D"] for mid in module_ids}
        # Every learner takes the same step from the same aggregated D_j; their answers give the
        # reported multipliers (the first learner's) and how far the learners disagree (0 if healthy).
        per_learner = (
            _every_result(self.learner_group.foreach_learner(lambda learner: learner.apply_dual_update(diversities)))
            if step_now
            else current
        )
        lambdas, spread = per_learner[0], lambda_spread(per_learner)
        for mid in module_ids:
            prefix = (C.RESULTS_KEY,) if len(module_ids) == 1 else (C.RESULTS_KEY, mid)
            skipped = (not step_now) or all(np.isnan(measured[mid]["D"]))
            self.metrics.log_value(prefix + (C.DUAL_UPDATE_SKIPPED,), float(skipped), window=1)
            if reward_switch_class(config.constraint_mode) is not None:
                for key, value in self.switching_fractions(mid).items():
                    self.metrics.log_value(prefix + (key,), value, window=1)
            for j in range(config.num_archives):
                d = measured[mid]["D"][j]
                values = {
                    C.LAMBDA: lambdas[mid][j],
                    C.LAMBDA_SPREAD: spread[mid][j],
                    C.DIVERSITY: d,
                    C.CONSTRAINT_SATISFIED: (
                        math.nan if math.isnan(d) or config.delta is None else float(d >= config.delta)
                    ),
                    C.INTRINSIC_REWARD: measured[mid]["r"][j],
                    **self._option_metrics(mid, j + 1),
                }
                # The old names too, for one release (C.RENAMED_RESULT_NAMES: D_j beside diversity_j).
                values.update({old: values[new] for new, old in C.RENAMED_RESULT_NAMES.items() if new in values})
                for name, value in values.items():
                    self.metrics.log_value(prefix + (C.per_archive_key(name, j + 1),), value, window=1)

    def _log_feature_range(self) -> None:
        """``sipo/feature_low_d`` / ``sipo/feature_high_d``: this iteration's range of the visited features
        (from the learners' ``FeatureRange`` piece; absent in an iteration whose batch had no state)."""
        for d in itertools.count():
            low_key = range_key(C.FEATURE_RANGE_LOW, d)
            if (LEARNER_RESULTS, C.FEATURE_RANGE_MODULE, low_key) not in self.metrics:
                return
            low = self.metrics.peek((LEARNER_RESULTS, C.FEATURE_RANGE_MODULE, low_key))
            high_key = range_key(C.FEATURE_RANGE_HIGH, d)
            high = self.metrics.peek((LEARNER_RESULTS, C.FEATURE_RANGE_MODULE, high_key), default=math.nan)
            self.metrics.log_value((C.RESULTS_KEY, range_key(FEATURE_LOW, d)), float(low), window=1)
            self.metrics.log_value((C.RESULTS_KEY, range_key(FEATURE_HIGH, d)), float(high), window=1)

    def _option_metrics(self, module_id: str, j: int) -> Dict[str, float]:
        """The reward source's own per-archive metrics (DIPG: ``mmd2_j``, ``closest_fraction_j``), from the
        learners' summed counts (:meth:`~rllib_sipo.algorithm.reward_sources.RewardSource.option_metrics`)."""
        config: SIPOConfig = self.config
        source = reward_source_class(config.diversity_measure)
        return source.option_metrics(lambda key: self._peek_learner(module_id, key), j, config.num_archives)


def register_with_ray() -> None:
    """Registers ``"SIPO"`` and every env name with Tune now (idempotent): loading this module does it once,
    and the driver again before it starts trials (:mod:`rllib_sipo.registration`)."""
    register_algorithm(SIPO)


# `from rllib_sipo import SIPOConfig` makes "SIPO" and the env names known to Tune.
register_with_ray()
