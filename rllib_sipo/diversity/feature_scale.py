"""The population's feature scale: the min-max bounds every policy of a population normalizes with.

``feature_normalization: minmax`` maps each diversity feature to ``[-1, 1]`` before the kernel or the
critic sees it (the authors' code), so the bounds decide what "near" means: SIPO-RBF's kernel width
``sigma^2 = rbf_variance_per_dim x dim`` and the ``auto`` threshold's two kernel widths are fractions of them.
Bounds taken from archive 1 alone stretch every dimension that archive happens not to cover: on a
maze whose straight corridor spans 4.2 m in x and 0.69 m in y, y was stretched 6x, the kernel was
about 7 cm wide across the corridor, and a second policy a little to one side of the same corridor
met ``delta``. The scale here depends on the *task*, not on what one policy did:

1. ``feature_bounds`` when the user gives them (:data:`SOURCE_CONFIG`);
2. else the observation space's bounds at the feature dims, where the features are observation
   dims and the space is a ``Box`` whose bounds there are finite and of a plausible size
   (:func:`space_bounds`, :data:`SOURCE_OBSERVATION_SPACE`);
3. else the range of every state policy 1 visited while it trained, exploration included, as the
   learner logged it per iteration (:func:`training_range`, :data:`SOURCE_POLICY_1_TRAINING`): the
   authors' code takes its bounds over archive *and* training batch for the same reason.

The population driver chooses the scale once, after policy 1, records it in the manifest
(:data:`FEATURE_SCALE`) and gives it to policies 2..M as ``feature_bounds``, so every resume,
``rllib-sipo calibrate`` and the ``auto`` calibration measure in the same units. Pure numpy, no Ray.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from rllib_sipo.diversity.features import FeatureSpec

#: Manifest key of the recorded scale (written once after policy 1, read on every resume).
FEATURE_SCALE = "feature_scale"
SOURCE_CONFIG = "feature_bounds"
SOURCE_OBSERVATION_SPACE = "observation_space"
SOURCE_POLICY_1_TRAINING = "policy_1_training"
SOURCES = (SOURCE_CONFIG, SOURCE_OBSERVATION_SPACE, SOURCE_POLICY_1_TRAINING)
#: An observation-space bound at or beyond this magnitude is a placeholder for "unbounded" (many envs
#: declare ``Box(-inf, inf)`` or ``float32`` max), not an extent the task reaches.
MAX_SPACE_BOUND = 1e6
#: Result keys (per stacked feature dim ``d``) of the range policy 1's learner saw in one iteration.
FEATURE_LOW, FEATURE_HIGH = "feature_low", "feature_high"

Bounds = Tuple[np.ndarray, np.ndarray]


def range_key(name: str, dim: int) -> str:
    """``range_key("feature_low", 0) == "feature_low_0"``: one scalar result per stacked feature dim."""
    return f"{name}_{dim}"


@dataclass
class FeatureScale:
    """Min-max bounds ``(low, high)`` per stacked feature dim, and where they came from (one of :data:`SOURCES`)."""

    low: List[float]
    high: List[float]
    source: str

    def __post_init__(self):
        if self.source not in SOURCES:
            raise ValueError(f"FeatureScale source={self.source!r}; choose one of {SOURCES}.")
        if len(self.low) != len(self.high) or not self.low:
            raise ValueError(
                f"FeatureScale needs one low and one high per feature dim; got {len(self.low)} and {len(self.high)}."
            )
        self.low = [float(v) for v in self.low]
        self.high = [float(v) for v in self.high]

    @property
    def bounds(self) -> List[List[float]]:
        """The value of ``feature_bounds`` that applies this scale: ``[[low, ...], [high, ...]]``."""
        return [list(self.low), list(self.high)]

    def to_dict(self) -> Dict[str, Any]:
        return {"low": list(self.low), "high": list(self.high), "source": self.source}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "FeatureScale":
        return cls(list(data["low"]), list(data["high"]), str(data["source"]))

    def describe(self) -> str:
        spans = ", ".join(f"[{lo:.3g}, {hi:.3g}]" for lo, hi in zip(self.low, self.high))
        return f"feature scale from {self.source.replace('_', ' ')}: {spans}"


def space_bounds(space: Any, spec: FeatureSpec, state_stack: int) -> Optional[Bounds]:
    """The bounds of the stacked features from a ``Box`` observation space, or None where it gives none.

    None when the features are not observation dims (``info:``/``fn:`` features), the space is not a
    ``Box``, or any bound at a feature dim is infinite or at least :data:`MAX_SPACE_BOUND` in magnitude.
    The features of ``state_stack`` stacked states are ``k`` copies of one state's (oldest first).
    """
    if spec.uses_infos or not (hasattr(space, "low") and hasattr(space, "high")):
        return None
    low, high = (np.asarray(b, dtype=np.float64).reshape(1, -1) for b in (space.low, space.high))
    try:
        low, high = (spec.extract(b)[0].astype(np.float64) for b in (low, high))
    except (IndexError, ValueError):
        return None
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        return None
    if np.any(np.abs(low) >= MAX_SPACE_BOUND) or np.any(np.abs(high) >= MAX_SPACE_BOUND):
        return None
    return np.tile(low, state_stack), np.tile(high, state_stack)


def union_bounds(bounds: Sequence[Optional[Bounds]]) -> Optional[Bounds]:
    """The smallest box holding every box of ``bounds`` (per-agent spaces); None if any is None."""
    if not bounds or any(b is None for b in bounds):
        return None
    lows, highs = zip(*bounds)
    return np.min(np.stack(lows), axis=0), np.max(np.stack(highs), axis=0)


def training_range(results: Sequence[Mapping[str, Any]], dim: Optional[int] = None) -> Optional[Bounds]:
    """The range of the features over every iteration's logged range (:data:`FEATURE_LOW`/:data:`FEATURE_HIGH`).

    ``results``: per iteration, a mapping with ``feature_low_d`` / ``feature_high_d`` per dim ``d``
    (the ``sipo`` block of a training result); iterations or dims without a finite value are skipped.
    ``dim``: the number of dims (default: as many consecutive ``feature_low_d`` keys as the first result
    that has one). None if no iteration logged a finite range.
    """
    if dim is None:
        dim = next((_count_dims(r) for r in results if _count_dims(r)), 0)
    if not dim:
        return None
    low, high = np.full(dim, np.inf), np.full(dim, -np.inf)
    for result in results:
        for d in range(dim):
            lo, hi = result.get(range_key(FEATURE_LOW, d)), result.get(range_key(FEATURE_HIGH, d))
            if _finite(lo):
                low[d] = min(low[d], float(lo))
            if _finite(hi):
                high[d] = max(high[d], float(hi))
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        return None
    return low, high


def _count_dims(result: Mapping[str, Any]) -> int:
    d = 0
    while range_key(FEATURE_LOW, d) in result:
        d += 1
    return d


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def choose_feature_scale(
    *,
    feature_bounds: Optional[Sequence[Sequence[float]]] = None,
    observation_bounds: Optional[Bounds] = None,
    training_bounds: Optional[Bounds] = None,
) -> Optional[FeatureScale]:
    """The scale by the module docstring's order of sources; None when no source has bounds."""
    if feature_bounds is not None:
        return FeatureScale(list(feature_bounds[0]), list(feature_bounds[1]), SOURCE_CONFIG)
    if observation_bounds is not None:
        return FeatureScale(list(observation_bounds[0]), list(observation_bounds[1]), SOURCE_OBSERVATION_SPACE)
    if training_bounds is not None:
        return FeatureScale(list(training_bounds[0]), list(training_bounds[1]), SOURCE_POLICY_1_TRAINING)
    return None
