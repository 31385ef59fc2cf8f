"""SIPO's hyperparameters, declared once (paper Sec. 5, App. B.6, D, Tables 9-12).

Plain data, no Ray: :class:`SIPOSettings` lists every setting with its type and default, and
:class:`rllib_sipo.algorithm.sipo.SIPOConfig` takes each of them in ``.training(...)``. The
allowed names of the choice-valued settings are declared here (the reward forms next to their math).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, List, Optional, Sequence, Tuple

from rllib_sipo.diversity.coreset import RBF_CORESET_SIZE, RBF_ESTIMATOR_EXACT, RBF_ESTIMATORS
from rllib_sipo.diversity.rbf import RBF_REWARD_FORMS, RBF_SIGMA2_PER_DIM
from rllib_sipo.diversity.wasserstein import WD_CRITIC_HIDDEN, WD_REWARD_FORMS, WD_WEIGHT_CLIP

__all__ = [
    "DIVERSITY_MEASURES",
    "FEATURE_NORMALIZATIONS",
    "INTRINSIC_REWARD_AT",
    "RBF_ESTIMATORS",
    "RBF_REWARD_FORMS",
    "SIPO_SETTING_NAMES",
    "SIPOSettings",
    "WD_REWARD_FORMS",
]

DIVERSITY_MEASURES = ("rbf", "wd")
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
    rbf_gamma: float = RBF_SIGMA2_PER_DIM
    #: "paper": Eq. 7, -(1/H) mean exp(-d^2 / 2 sigma^2) (negative, delta < 0); "log": the authors'
    #: code, -log(mean exp(...) + eps) (a positive novelty, delta > 0).
    rbf_reward_form: str = "log"
    #: Archive chunk size of the vectorized RBF computation (bounds memory to chunk x batch).
    rbf_chunk_size: int = 1024
    #: "exact": the RBF kernel mean over every archived state, O(archive size) per state; "coreset": over a
    #: weighted Gaussian coreset of rbf_coreset_size cells per archive, O(cells) per state (issue 14).
    rbf_estimator: str = RBF_ESTIMATOR_EXACT
    #: Cells per archive of rbf_estimator="coreset" (more: closer to exact and slower; README "Performance").
    rbf_coreset_size: int = RBF_CORESET_SIZE
    #: Wasserstein critic learning rate (Table 12: discriminator lr 1e-4); RMSprop as in WGAN.
    wd_critic_lr: float = 1e-4
    #: Weight clip of the WD critics (Sec. 5.2: [-0.01, 0.01], following Arjovsky et al. 2017).
    wd_clip: float = WD_WEIGHT_CLIP
    #: Hidden layers of each WD critic (App. D.3: 2-layer network with 64 units).
    wd_critic_hidden: Tuple[int, ...] = WD_CRITIC_HIDDEN
    #: "paper": Eq. 8, (1/H)(f(s) - mean f(archive)); "td": authors' code, f(s_{t+1}) - f(s_t).
    wd_reward_form: str = "paper"
    #: H in Eq. 7 and 8 (the "paper" forms divide by it); 1 = no scaling.
    intrinsic_reward_horizon: float = 1.0
    #: EMA decay of the archive heads' value normalization (MAPPO's ValueNorm, App. D.2 "all
    #: practical tricks of Yu et al. 2021"); per training iteration.
    value_norm_decay: float = 0.99
    #: "every_step" (Alg. 1) or "episode_end": only the final state is scored (App. D.1, navigation).
    intrinsic_reward_at: str = "every_step"
    #: Where the diversity features come from (see rllib_sipo.diversity.features): None = whole observation,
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
