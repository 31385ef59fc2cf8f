"""Learner connector piece 1 of 3: per-episode stacked diversity features.

Position: first in the learner pipeline, *before* ``AddOneTsToEpisodesAndTruncate``, because only
there can it still tell whether an episode chunk really ended (that piece marks every chunk
truncated).
Reads: the episodes (observations or infos, with their lookback buffers).
Writes: ``shared_data[SHARED_EPISODE_FEATURES]`` (one ``(T + 1, D)`` array per single-agent
episode chunk, states ``s_0..s_T``) and ``shared_data[SHARED_EPISODE_ENDS]`` (the chunk's last step ends the episode), all in
``single_agent_episode_iterator`` order, which later pieces share.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.utils.annotations import override

from rllib_sipo.algorithm import constants as C
from rllib_sipo.diversity.features import FeatureSpec, episode_state_features


class DiversityFeatures(ConnectorV2):
    def __init__(
        self,
        input_observation_space=None,
        input_action_space=None,
        *,
        feature_spec: FeatureSpec,
        state_stack: int,
        **kwargs,
    ):
        super().__init__(input_observation_space, input_action_space, **kwargs)
        self.feature_spec = feature_spec
        self.state_stack = state_stack

    @override(ConnectorV2)
    def __call__(
        self,
        *,
        rl_module,
        batch: Dict[str, Any],
        episodes: List[Any],
        shared_data: Optional[dict] = None,
        **kwargs,
    ) -> Any:
        assert shared_data is not None, "DiversityFeatures needs the pipeline's shared_data dict."
        features, ends = [], []
        for episode in self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False):
            features.append(episode_state_features(episode, self.feature_spec, self.state_stack))
            ends.append(bool(episode.is_done))
        shared_data[C.SHARED_EPISODE_FEATURES] = features
        shared_data[C.SHARED_EPISODE_ENDS] = ends
        return batch
