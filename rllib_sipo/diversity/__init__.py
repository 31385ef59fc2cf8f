"""The diversity constraint's math: no Ray, only torch and numpy.

The bottom layer of the package (``diversity <- archives <- algorithm <- population <- evaluation <- cli``):

- :mod:`~rllib_sipo.diversity.rbf`: the RBF-kernel intrinsic reward (Eq. 7), both forms.
- :mod:`~rllib_sipo.diversity.coreset`: the same reward from a weighted Gaussian coreset of the archive,
  whose cost per state does not grow with the archive (issue 14).
- :mod:`~rllib_sipo.diversity.wasserstein`: the Wasserstein critics and their reward (Eq. 8), both forms.
- :mod:`~rllib_sipo.diversity.lagrange`: the clipped dual ascent step on the multipliers (Eq. 6).
- :mod:`~rllib_sipo.diversity.episode_diversity`: an episode's ``D`` from its rewards (sum or mean) and
  the start-of-episode archive mask.
- :mod:`~rllib_sipo.diversity.calibration`: ``delta="auto"`` / ``alpha="auto"`` (App. B.6) from an
  archive's self-spread; :mod:`~rllib_sipo.diversity.diagnostics`: active / vacuous / infeasible.
- :mod:`~rllib_sipo.diversity.features`: which part of a state is compared (feature specs, stacking,
  min-max normalization).

The public functions are re-exported here, so ``from rllib_sipo.diversity import rbf_intrinsic_reward``
works as it did when this was one module. They load on first use (PEP 562): the torch-free modules
(``features``, ``feature_scale``, ``diagnostics``), which the YAML checks and the CLI's start use, do not
import torch (about 3 s) through this package.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: Public name -> the submodule that defines it.
_PUBLIC = {
    **dict.fromkeys(
        (
            "RBF_CORESET_SIZE",
            "RBF_ESTIMATORS",
            "RBF_ESTIMATOR_CORESET",
            "RBF_ESTIMATOR_EXACT",
            "RBFCoreset",
            "build_rbf_coreset",
            "rbf_coreset_intrinsic_reward",
            "rbf_coreset_log_mean_kernel",
        ),
        "rllib_sipo.diversity.coreset",
    ),
    "dual_ascent_step": "rllib_sipo.diversity.lagrange",
    **dict.fromkeys(
        (
            "RBF_LOG_EPS",
            "RBF_REWARD_FORMS",
            "RBF_SIGMA2_PER_DIM",
            "rbf_intrinsic_reward",
            "rbf_log_mean_kernel",
            "rbf_sigma2",
        ),
        "rllib_sipo.diversity.rbf",
    ),
    **dict.fromkeys(
        (
            "WD_CRITIC_HIDDEN",
            "WD_REWARD_FORMS",
            "WD_WEIGHT_CLIP",
            "WassersteinCritic",
            "WassersteinCritics",
            "clip_critic_weights_",
            "wasserstein_critic_loss",
            "wd_intrinsic_reward",
        ),
        "rllib_sipo.diversity.wasserstein",
    ),
}

__all__ = [
    "RBF_CORESET_SIZE",
    "RBF_ESTIMATORS",
    "RBF_ESTIMATOR_CORESET",
    "RBF_ESTIMATOR_EXACT",
    "RBF_LOG_EPS",
    "RBF_REWARD_FORMS",
    "RBF_SIGMA2_PER_DIM",
    "RBFCoreset",
    "WD_CRITIC_HIDDEN",
    "WD_REWARD_FORMS",
    "WD_WEIGHT_CLIP",
    "WassersteinCritic",
    "WassersteinCritics",
    "build_rbf_coreset",
    "clip_critic_weights_",
    "dual_ascent_step",
    "rbf_coreset_intrinsic_reward",
    "rbf_coreset_log_mean_kernel",
    "rbf_intrinsic_reward",
    "rbf_log_mean_kernel",
    "rbf_sigma2",
    "wasserstein_critic_loss",
    "wd_intrinsic_reward",
]

if TYPE_CHECKING:  # what IDEs and type checkers see
    from rllib_sipo.diversity.coreset import (
        RBF_CORESET_SIZE,
        RBF_ESTIMATOR_CORESET,
        RBF_ESTIMATOR_EXACT,
        RBF_ESTIMATORS,
        RBFCoreset,
        build_rbf_coreset,
        rbf_coreset_intrinsic_reward,
        rbf_coreset_log_mean_kernel,
    )
    from rllib_sipo.diversity.lagrange import dual_ascent_step
    from rllib_sipo.diversity.rbf import (
        RBF_LOG_EPS,
        RBF_REWARD_FORMS,
        RBF_SIGMA2_PER_DIM,
        rbf_intrinsic_reward,
        rbf_log_mean_kernel,
        rbf_sigma2,
    )
    from rllib_sipo.diversity.wasserstein import (
        WD_CRITIC_HIDDEN,
        WD_REWARD_FORMS,
        WD_WEIGHT_CLIP,
        WassersteinCritic,
        WassersteinCritics,
        clip_critic_weights_,
        wasserstein_critic_loss,
        wd_intrinsic_reward,
    )


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'rllib_sipo.diversity' has no attribute {name!r}")
    value = getattr(importlib.import_module(_PUBLIC[name]), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
