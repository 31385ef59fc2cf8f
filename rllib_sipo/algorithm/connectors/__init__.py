"""SIPO's learner ConnectorV2 pieces, in pipeline order.

``DiversityFeatures`` (first, before ``AddOneTsToEpisodesAndTruncate``) -> RLlib's
``AddOneTsToEpisodesAndTruncate`` -> ``IntrinsicRewards`` -> RLlib's default pieces
(batching, ``NumpyToTensor``) -> ``MultiHeadGAE`` (last, replacing ``GeneralAdvantageEstimation``).
``SIPOTorchLearner.build`` puts them there. Policy 1 of a population that needs a feature scale has
``DiversityFeatures`` -> ``FeatureRange`` instead (no archive, so no intrinsic reward).
"""

from rllib_sipo.algorithm.connectors.diversity_features import DiversityFeatures
from rllib_sipo.algorithm.connectors.feature_range import FeatureRange
from rllib_sipo.algorithm.connectors.intrinsic_rewards import IntrinsicRewards
from rllib_sipo.algorithm.connectors.multi_head_gae import MultiHeadGAE

__all__ = ["DiversityFeatures", "FeatureRange", "IntrinsicRewards", "MultiHeadGAE"]
