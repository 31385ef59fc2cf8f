"""SIPO's hyperparameters, declared once (paper Sec. 5, App. B.6, D, Tables 9-12).

Plain data, no Ray: :class:`SIPOSettings` lists every setting with its type and default, and
:class:`rllib_sipo.algorithm.sipo.SIPOConfig` takes each of them in ``.training(...)``. The
allowed names of the choice-valued settings are declared here (the reward forms next to their math).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, List, Optional, Sequence, Tuple

from rllib_sipo.diversity.rbf import RBF_REWARD_FORMS, RBF_SIGMA2_PER_DIM
from rllib_sipo.diversity.wasserstein import WD_CRITIC_HIDDEN, WD_REWARD_FORMS, WD_WEIGHT_CLIP

__all__ = [
    "DIVERSITY_MEASURES",
    "FEATURE_NORMALIZATIONS",
    "INTRINSIC_REWARD_AT",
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
    """SIPO's hyperparameters: name, type and default of each, nothing else.

    What each setting means, with the paper table it comes from, is written once, in the ``Args:``
    block of :meth:`rllib_sipo.algorithm.sipo.SIPOConfig.training` (so ``help()`` and IDEs show
    it where users set it); ``tests/algorithm/test_config.py`` checks that the two list the same
    names with the same types.
    """

    diversity_measure: str = "rbf"
    delta: Optional[float] = None
    alpha: float = 1.0
    lambda_max: float = 1.0
    lambda_lr: float = 0.1
    lambda_init: float = 0.0
    fixed_lambda: bool = False
    lambda_warmup_iters: int = 0
    rbf_sigma2: Optional[float] = None
    rbf_gamma: float = RBF_SIGMA2_PER_DIM
    rbf_reward_form: str = "log"
    rbf_chunk_size: int = 1024
    wd_critic_lr: float = 1e-4
    wd_clip: float = WD_WEIGHT_CLIP
    wd_critic_hidden: Tuple[int, ...] = WD_CRITIC_HIDDEN
    wd_reward_form: str = "paper"
    intrinsic_reward_horizon: float = 1.0
    value_norm_decay: float = 0.99
    intrinsic_reward_at: str = "every_step"
    diversity_features: Any = None
    feature_normalization: str = "minmax"
    feature_bounds: Optional[Tuple[Sequence[float], Sequence[float]]] = None
    state_stack: int = 4
    archives: List[str] = field(default_factory=list)
    archive_max_states: Optional[int] = 20000
    shared_policy: Optional[str] = None


SIPO_SETTING_NAMES = tuple(f.name for f in dataclasses.fields(SIPOSettings))
