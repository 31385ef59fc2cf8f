"""Learner connector piece (policy 1 of a population only): the range of the diversity features it visits.

Position: right after :class:`~rllib_sipo.algorithm.connectors.diversity_features.DiversityFeatures`,
which the learner puts into policy 1's pipeline only for this piece (policy 1 has no archive to score).
Reads: ``shared_data[SHARED_EPISODE_FEATURES]``, the stacked features of every state of the batch's
episode chunks (exploration included: these are the states PPO trained on).
Writes: nothing into the batch; logs, per stacked feature dim ``d``, the batch's smallest and largest
value (``sipo_visited_low_d`` with ``reduce="min"``, ``sipo_visited_high_d`` with ``reduce="max"``) under
:data:`~rllib_sipo.algorithm.constants.FEATURE_RANGE_MODULE`, which the algorithm reports per iteration as
``sipo/feature_low_d`` / ``sipo/feature_high_d``. The population driver takes the population's feature
scale from them (:mod:`rllib_sipo.diversity.feature_scale`) when no observation-space bound applies.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.utils.annotations import override

from rllib_sipo.algorithm import constants as C
from rllib_sipo.diversity.feature_scale import range_key


class FeatureRange(ConnectorV2):
    @override(ConnectorV2)
    def __call__(
        self,
        *,
        rl_module,
        batch: Dict[str, Any],
        episodes: List[Any],
        shared_data: Optional[dict] = None,
        metrics=None,
        **kwargs,
    ) -> Any:
        assert shared_data is not None and C.SHARED_EPISODE_FEATURES in shared_data, (
            "FeatureRange reads the features DiversityFeatures puts into shared_data: place it right after that piece."
        )
        features = [f for f in shared_data[C.SHARED_EPISODE_FEATURES] if len(f)]
        if metrics is None or not features:
            return batch
        states = np.concatenate(features, axis=0)
        for d, (low, high) in enumerate(zip(states.min(axis=0), states.max(axis=0))):
            metrics.log_value((C.FEATURE_RANGE_MODULE, range_key(C.FEATURE_RANGE_LOW, d)), float(low), reduce="min")
            metrics.log_value((C.FEATURE_RANGE_MODULE, range_key(C.FEATURE_RANGE_HIGH, d)), float(high), reduce="max")
        return batch
