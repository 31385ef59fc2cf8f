"""The env runner SIPO samples multi-agent envs with: RLlib's, with each finished episode numpy'ized once.

RLlib 2.61's ``MultiAgentEnvRunner._sample`` converts every episode finished so far in the current
``sample()`` call to numpy (``episode.to_numpy()``) after *every* env step, not once per episode. On an
already converted episode the call only re-validates it, but with short episodes that is
``O(steps x finished episodes)`` work per batch: on CooperativeLandmarks, once the policy reaches its
landmarks in about 5 steps, a 4000-step batch holds ~500-800 episodes and these re-validations took 24 of
the 37 s of a profiled training iteration (``benchmarks/throughput.py --part multi-agent`` times the
sampling: 3.6x faster at 5-step episodes). The single-agent runner converts each episode once, when it
ends. Every multi-agent SIPO run samples with it, PBT's joint population included.

:class:`SIPOMultiAgentEnvRunner` runs RLlib's own ``_sample`` with the conversion switched off and
converts the returned episodes (finished ones and the ongoing chunks) once at its end. Nothing reads a
finished episode between its end and the end of ``_sample`` (its ``on_episode_end`` callback and last
env-to-module pass run before RLlib converts it too), so the returned episodes, the metrics and the
training they feed are the same, bit for bit (``tests/algorithm/test_env_runner.py``).
"""

from __future__ import annotations

from typing import List

from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner


class SIPOMultiAgentEnvRunner(MultiAgentEnvRunner):
    """:class:`MultiAgentEnvRunner` that numpy'izes each sampled episode once, at the end of ``_sample``."""

    def _sample(self, **kwargs) -> List[MultiAgentEpisode]:
        to_numpy, self.episodes_to_numpy = self.episodes_to_numpy, False
        try:
            episodes = super()._sample(**kwargs)
        finally:
            self.episodes_to_numpy = to_numpy
        if to_numpy:
            for episode in episodes:
                episode.to_numpy()
        return episodes


def env_runner_class(config) -> type:
    """The env runner class a SIPO config samples with: the user's ``env_runner_cls`` if set, else
    :class:`SIPOMultiAgentEnvRunner` for a multi-agent config and RLlib's ``SingleAgentEnvRunner`` otherwise."""
    if config.env_runner_cls is not None:
        return config.env_runner_cls
    return SIPOMultiAgentEnvRunner if config.is_multi_agent else SingleAgentEnvRunner
