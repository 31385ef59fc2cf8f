"""``SIPOConfig``: PPO's config plus SIPO's hyperparameters (paper Sec. 5, App. B.6, D, Tables 9-12).

Every SIPO hyperparameter is declared once, in :class:`SIPOSettings`, with its type, default, a
docstring line and the paper table it comes from. ``SIPOConfig`` takes them in ``.training(...)``
like any PPO setting (so YAML ``config:`` blocks and Tune search spaces work unchanged) and
checks each in :meth:`SIPOConfig.validate`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core.rl_module.rl_module import RLModuleSpec
from ray.rllib.utils.annotations import override

from rllib_sipo import constants as C
from rllib_sipo.features import FeatureSpec

DIVERSITY_MEASURES = ("rbf", "wd")
RBF_REWARD_FORMS = ("paper", "log")
WD_REWARD_FORMS = ("paper", "td")
FEATURE_NORMALIZATIONS = ("minmax", "none")
INTRINSIC_REWARD_AT = ("every_step", "episode_end")


@dataclass
class SIPOSettings:
    """SIPO's hyperparameters, with defaults. ``SIPOConfig.training(<name>=...)`` sets each."""

    #: "rbf" (SIPO-RBF, Eq. 7) or "wd" (SIPO-WD, Eq. 8).
    diversity_measure: str = "rbf"
    #: Diversity threshold delta of the constraint D_j >= delta (Eq. 2). Required once archives are
    #: given: it depends on the env and reward form; App. B.6 sets delta = 1.2-1.4 x D(pi_0, pi_1).
    delta: Optional[float] = None
    #: Intrinsic reward scale alpha (Alg. 1 line 21). Table 9: 1.0 for SIPO-WD in 3v1 and corner.
    alpha: float = 1.0
    #: Upper clip of every multiplier (Table 12: 1; Table 10, navigation: 10).
    lambda_max: float = 1.0
    #: Dual ascent step eta_lambda (Table 12: 0.1; Table 10, navigation: 0.5).
    lambda_lr: float = 0.1
    #: Initial multiplier (Alg. 1 line 6: 0; App. D.4 fix-L ablation: 0.2 with fixed_lambda=True).
    lambda_init: float = 0.0
    #: Keep the multipliers at lambda_init (the paper's fix-L ablation, Sec. 6.3).
    fixed_lambda: bool = False
    #: Iterations before the first dual step (the multipliers stay at lambda_init meanwhile).
    lambda_warmup_iters: int = 0
    #: Explicit RBF variance sigma^2; None = rbf_gamma x stacked feature dim (authors' code).
    rbf_sigma2: Optional[float] = None
    #: Per-dimension RBF variance (Table 9: sigma^2 = 0.02; App. B.6 "performs robustly well").
    rbf_gamma: float = 0.02
    #: "paper": Eq. 7, -(1/H) mean exp(-d^2 / 2 sigma^2) (negative, delta < 0); "log": the authors'
    #: code, -log(mean exp(...) + eps) (a positive novelty, delta > 0).
    rbf_reward_form: str = "log"
    #: Archive chunk size of the vectorized RBF computation (bounds memory to chunk x batch).
    rbf_chunk_size: int = 1024
    #: Wasserstein critic learning rate (Table 12: discriminator lr 1e-4); RMSprop as in WGAN.
    wd_critic_lr: float = 1e-4
    #: Weight clip of the WD critics (Sec. 5.2: [-0.01, 0.01], following Arjovsky et al. 2017).
    wd_clip: float = 0.01
    #: Hidden layers of each WD critic (App. D.3: 2-layer network with 64 units).
    wd_critic_hidden: Tuple[int, ...] = (64, 64)
    #: "paper": Eq. 8, (1/H)(f(s) - mean f(archive)); "td": authors' code, f(s_{t+1}) - f(s_t).
    wd_reward_form: str = "paper"
    #: H in Eq. 7 and 8 (the "paper" forms divide by it); 1 = no scaling.
    intrinsic_reward_horizon: float = 1.0
    #: EMA decay of the archive heads' value normalization (MAPPO's ValueNorm, App. D.2 "all
    #: practical tricks of Yu et al. 2021"); per training iteration.
    value_norm_decay: float = 0.99
    #: "every_step" (Alg. 1) or "episode_end": only the final state is scored (App. D.1, navigation).
    intrinsic_reward_at: str = "every_step"
    #: Where the diversity features come from (see rllib_sipo.features): None = whole observation,
    #: [indices], {"slice": [a, b]}, "info:KEY" (e.g. "info:global_state"), "fn:NAME".
    diversity_features: Any = None
    #: "minmax": scale every feature to [-1, 1] with bounds from the archives (authors' code) or
    #: feature_bounds; "none": raw features.
    feature_normalization: str = "minmax"
    #: Optional fixed (low, high) bounds per stacked feature (lists of equal length) for "minmax".
    feature_bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None
    #: Number of recent states stacked into one feature vector (Sec. 5.2: 4).
    state_stack: int = 4
    #: Archive paths (or pyarrow URIs) of the earlier policies 1..i-1; empty = plain PPO (iteration 1).
    archives: List[str] = field(default_factory=list)
    #: Uniform subsample cap on the states used from each archive (bounds the reward's cost).
    archive_max_states: Optional[int] = 20000
    #: Multi-agent envs: the module id of ONE policy shared by every agent (paper Sec. 5.2: an
    #: agent-ID-conditioned policy shared across agents). Sets ``multi_agent(policies=..., policy_mapping_fn=...)``
    #: so that YAML files need no Python mapping function. None = configure multi_agent() yourself.
    shared_policy: Optional[str] = None


SIPO_SETTING_NAMES = tuple(f.name for f in dataclasses.fields(SIPOSettings))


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
        from rllib_sipo.algorithm import SIPO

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
        from rllib_sipo.archive import read_archive_metadata

        try:
            return [read_archive_metadata(p) for p in self.archives]
        except FileNotFoundError as error:
            raise FileNotFoundError(
                f"{error} The config (or the checkpoint being restored) lists archives={list(self.archives)!r}. "
                "If the run directory was moved, rebuild the algorithm with the archives' new paths and restore "
                "the checkpoint into it: config = rllib_sipo.evaluation.checkpoint_config(checkpoint, "
                "archives=[...]); algo = config.build_algo(); algo.restore_from_path(checkpoint) "
                "('rllib-sipo evaluate' does this from the run directory's manifest)."
            ) from None

    def stacked_feature_dim(self) -> int:
        """Dimension of one (stacked) feature vector, from the archives; 0 without archives."""
        metas = self.archive_metadata()
        return metas[0].stacked_dim if metas else 0

    @override(PPOConfig)
    def get_default_rl_module_spec(self) -> RLModuleSpec:
        from rllib_sipo.rl_module import SIPOTorchRLModule

        return RLModuleSpec(module_class=SIPOTorchRLModule)

    @override(PPOConfig)
    def get_default_learner_class(self):
        from rllib_sipo.learner import SIPOTorchLearner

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
    def validate(self) -> None:
        super().validate()
        self._validate_sipo_settings()

    def _validate_sipo_settings(self) -> None:
        def fail(name: str, rule: str, fix: str) -> None:
            self._value_error(f"SIPOConfig: {name}={getattr(self, name)!r} is invalid: {rule}. Fix: {fix}.")

        def choice(name: str, allowed: Sequence[str]) -> None:
            if getattr(self, name) not in allowed:
                fail(name, f"it must be one of {list(allowed)}", f"set {name} to one of {list(allowed)}")

        def positive(name: str, allow_zero: bool = False) -> None:
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and (
                value >= 0 if allow_zero else value > 0
            )
            if not ok:
                fail(name, "it must be a number " + (">= 0" if allow_zero else "> 0"), f"pass a {'non-negative' if allow_zero else 'positive'} number")

        if self.framework_str != "torch":
            self._value_error(f"SIPOConfig: framework={self.framework_str!r} is invalid: SIPO is torch only. Fix: .framework('torch').")
        if not (self.enable_rl_module_and_learner and self.enable_env_runner_and_connector_v2):
            self._value_error("SIPOConfig: the old API stack is not supported. Fix: keep RLlib's default new API stack (.api_stack(...) with both flags True).")
        choice("diversity_measure", DIVERSITY_MEASURES)
        choice("rbf_reward_form", RBF_REWARD_FORMS)
        choice("wd_reward_form", WD_REWARD_FORMS)
        choice("feature_normalization", FEATURE_NORMALIZATIONS)
        choice("intrinsic_reward_at", INTRINSIC_REWARD_AT)
        positive("alpha", allow_zero=True)
        positive("lambda_max", allow_zero=True)
        positive("lambda_lr", allow_zero=True)
        positive("lambda_init", allow_zero=True)
        positive("rbf_gamma")
        positive("wd_critic_lr")
        positive("wd_clip")
        positive("intrinsic_reward_horizon")
        positive("lambda_warmup_iters", allow_zero=True)
        if not (isinstance(self.value_norm_decay, (int, float)) and 0.0 <= self.value_norm_decay < 1.0):
            fail("value_norm_decay", "it must lie in [0, 1)", "pass e.g. 0.99")
        if self.lambda_init > self.lambda_max:
            fail("lambda_init", f"it must lie in [0, lambda_max={self.lambda_max}]", "lower lambda_init or raise lambda_max")
        if self.rbf_sigma2 is not None:
            positive("rbf_sigma2")
        if not isinstance(self.rbf_chunk_size, int) or self.rbf_chunk_size < 1:
            fail("rbf_chunk_size", "it must be an int >= 1", "pass e.g. 1024")
        if not isinstance(self.state_stack, int) or self.state_stack < 1:
            fail("state_stack", "it must be an int >= 1 (1 = no stacking)", "pass e.g. 4 (paper Sec. 5.2)")
        if self.episode_lookback_horizon < self.state_stack - 1:
            self._value_error(
                f"SIPOConfig: episode_lookback_horizon={self.episode_lookback_horizon} is invalid: "
                f"stacking {self.state_stack} states needs >= {self.state_stack - 1}. Fix: "
                f".env_runners(episode_lookback_horizon={self.state_stack - 1})."
            )
        if self.archive_max_states is not None and (not isinstance(self.archive_max_states, int) or self.archive_max_states < 1):
            fail("archive_max_states", "it must be None (all states) or an int >= 1", "pass e.g. 20000")
        if not isinstance(self.wd_critic_hidden, (list, tuple)) or not all(isinstance(h, int) and h > 0 for h in self.wd_critic_hidden):
            fail("wd_critic_hidden", "it must be a list of positive ints", "pass e.g. [64, 64]")
        if self.feature_bounds is not None:
            ok = isinstance(self.feature_bounds, (list, tuple)) and len(self.feature_bounds) == 2 and len(self.feature_bounds[0]) == len(self.feature_bounds[1])
            if not ok:
                fail("feature_bounds", "it must be (low, high), two lists of equal length", "pass [[lows...], [highs...]] or None")
        try:
            self.feature_spec
        except ValueError as error:
            self._value_error(f"SIPOConfig: {error}")
        if not isinstance(self.archives, (list, tuple)) or not all(isinstance(p, str) for p in self.archives):
            fail("archives", "it must be a list of archive paths (str)", "pass e.g. ['run/archive_1.parquet']")
        if self.archives:
            if self.delta is None or isinstance(self.delta, bool) or not isinstance(self.delta, (int, float)):
                fail(
                    "delta",
                    f"with {len(self.archives)} archive(s) the constraint D_j >= delta needs a number",
                    "set delta, e.g. 1.2-1.4 x the diversity between two unconstrained policies (paper App. B.6)",
                )
            self._validate_archives()

    def _validate_archives(self) -> None:
        from rllib_sipo.archive import validate_archive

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
