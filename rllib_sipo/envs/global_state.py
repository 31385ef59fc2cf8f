"""Global state for any PettingZoo ``ParallelEnv``: ``info["global_state"] = env.state()`` for every agent.

SIPO's multi-agent diversity features are the *global* state (paper Sec. 5.2, "Implementation": "the
input of r_int is the global state, which contains the state information of all the agents"). RLlib's
episodes record observations and infos per agent, so the feature spec ``"info:global_state"`` reads
the global state from each agent's info dict. PettingZoo envs expose it as ``state()`` but do not put
it into infos; :class:`GlobalStateInfo` does, after ``reset`` and after every ``step``, for every
agent that gets an observation (a fresh float32 copy per step, shared by that step's agents)::

    from mpe2 import simple_spread_v4
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env
    from rllib_sipo.envs.global_state import GlobalStateInfo

    register_env("spread", lambda cfg: ParallelPettingZooEnv(GlobalStateInfo(simple_spread_v4.parallel_env(**cfg))))
    config = SIPOConfig().environment("spread").training(diversity_features="info:global_state", shared_policy="p")

The env's own info entries are kept; an env whose infos already hold the key is refused (the
wrapper would silently replace them).
"""

from __future__ import annotations

from typing import Any, Dict

import numpy as np
from pettingzoo.utils import BaseParallelWrapper

#: The info key the wrapper writes (and SIPO's ``diversity_features="info:global_state"`` reads).
GLOBAL_STATE_KEY = "global_state"


class GlobalStateInfo(BaseParallelWrapper):
    """Wraps a PettingZoo ``ParallelEnv`` so every agent's info holds ``key: env.state()`` (float32)."""

    def __init__(self, env, key: str = GLOBAL_STATE_KEY):
        super().__init__(env)
        if not callable(getattr(env, "state", None)):
            raise TypeError(
                f"GlobalStateInfo: {env!r} has no state() method; it needs a PettingZoo env with a global state."
            )
        self.key = key

    def _global_state(self) -> np.ndarray:
        try:
            state = self.env.state()
        except NotImplementedError:
            raise NotImplementedError(
                f"GlobalStateInfo: {self.env!r}.state() is not implemented; this env has no global state. "
                "Use per-agent diversity features instead (e.g. diversity_features=[indices])."
            ) from None
        return np.array(state, dtype=np.float32).reshape(-1)

    def _with_state(self, observations: Dict[Any, Any], infos: Dict[Any, dict]) -> Dict[Any, dict]:
        state = self._global_state()
        out = {}
        for agent in set(observations) | set(infos):
            info = dict(infos.get(agent) or {})
            if self.key in info:
                raise ValueError(
                    f"GlobalStateInfo: the env's info for {agent!r} already has {self.key!r}; pass another key "
                    f"(GlobalStateInfo(env, key=...)) or use diversity_features='info:{self.key}' without the wrapper."
                )
            info[self.key] = state
            out[agent] = info
        return out

    def reset(self, seed=None, options=None):
        observations, infos = self.env.reset(seed=seed, options=options)
        return observations, self._with_state(observations, infos)

    def step(self, actions):
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return observations, rewards, terminations, truncations, self._with_state(observations, infos)
