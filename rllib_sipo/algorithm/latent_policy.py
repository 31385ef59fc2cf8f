"""SMERL (``smerl_latents = M``): one latent-conditioned policy whose M latents are the population's policies.

SMERL (Kumar et al. 2020; the paper's baseline, App. D.3) trains a single PPO policy ``pi(a | s, z)`` on
the observation with a one-hot latent ``z`` of ``M`` values appended, for M x a policy's env steps (so the
population spends the same frames as SIPO's M policies). :class:`LatentEnv` wraps the user's env:

* **z per episode.** Every reset draws ``z`` uniformly from ``0..M-1`` with the env's own generator
  (seeded by the first seeded reset, as RLlib seeds its envs), so each latent gets about ``1/M`` of the
  episodes; ``env_config[LATENT_FIXED_KEY] = k`` fixes ``z = k`` (the rollouts of one latent: its
  archive, its evaluation).
* **The observation** is the user's (a 1-D ``Box``) with the one-hot of ``z`` appended at its end, so the
  diversity features (observation indices of the user's observation, an info key) never see ``z``; the
  info carries ``z`` under :data:`LATENT_INFO_KEY`.

The learner reads each episode's ``z`` back from its observations' last M columns
(:func:`rllib_sipo.diversity.smerl.latents_of`): the discriminator ``q(z | s)`` and the intrinsic reward
``log q(z | s)`` (:mod:`rllib_sipo.algorithm.reward_sources.smerl`). For the population driver, latent
``k - 1`` is policy ``k`` (as PBT's member ``k``, :func:`~rllib_sipo.algorithm.joint_population.member_id`):
its archive and evaluation roll out the one module with ``z`` fixed (:func:`fixed_latent_env_config`).
"""

from __future__ import annotations

from typing import Any, Dict, Optional

import gymnasium as gym
import numpy as np

#: The env_config keys under which :class:`LatentEnv` receives the user's env, M, and a fixed latent.
LATENT_ENV_KEY = "_sipo_smerl_env"
LATENT_COUNT_KEY = "_sipo_smerl_latents"
LATENT_FIXED_KEY = "_sipo_smerl_latent"
#: The info key of the episode's latent.
LATENT_INFO_KEY = "smerl_latent"
_PRIVATE_KEYS = (LATENT_ENV_KEY, LATENT_COUNT_KEY, LATENT_FIXED_KEY)


def with_latent(observation, latent: int, num_latents: int) -> np.ndarray:
    """``observation`` (flattened, float32) with the one-hot of ``latent`` (``num_latents`` columns) appended."""
    one_hot = np.zeros(num_latents, dtype=np.float32)
    one_hot[int(latent)] = 1.0
    return np.concatenate([np.asarray(observation, dtype=np.float32).reshape(-1), one_hot])


class LatentEnv(gym.Env):
    """The user's single-agent env with a per-episode latent ``z`` one-hot appended to its observation.

    ``env_config[LATENT_ENV_KEY]`` is the user's env descriptor (a Tune-registered name, an env class or a
    Gymnasium id), ``env_config[LATENT_COUNT_KEY]`` is M, ``env_config[LATENT_FIXED_KEY]`` (optional) the
    latent every episode plays; the rest of ``env_config`` is the user's.
    """

    def __init__(self, env_config: Optional[Dict[str, Any]] = None):
        super().__init__()
        from ray.rllib.env.multi_agent_env import MultiAgentEnv

        from rllib_sipo.ray_compat import make_env_like_env_runners

        env_config = dict(env_config or {})
        descriptor = env_config.pop(LATENT_ENV_KEY, None)
        num_latents = env_config.pop(LATENT_COUNT_KEY, None)
        fixed = env_config.pop(LATENT_FIXED_KEY, None)
        if descriptor is None or not isinstance(num_latents, int) or num_latents < 2:
            raise ValueError(
                f"LatentEnv needs env_config[{LATENT_ENV_KEY!r}] (the env to wrap) and env_config[{LATENT_COUNT_KEY!r}] "
                f"(M >= 2, got {num_latents!r}); SIPOConfig sets both from config.env and smerl_latents."
            )
        if fixed is not None and not (isinstance(fixed, int) and 0 <= fixed < num_latents):
            raise ValueError(f"env_config[{LATENT_FIXED_KEY!r}]={fixed!r} must be a latent in 0..{num_latents - 1}.")
        inner = make_env_like_env_runners(descriptor, env_config)
        space = inner.observation_space
        if isinstance(inner, MultiAgentEnv) or isinstance(getattr(inner, "unwrapped", None), MultiAgentEnv):
            raise ValueError(
                "SMERL (smerl_latents) wraps a single-agent env: the latent is appended to its observation, and "
                f"{descriptor!r} is a multi-agent env. Fix: use a single-agent env, or another method."
            )
        if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
            raise ValueError(
                f"SMERL (smerl_latents) appends the latent's one-hot to a 1-D Box observation, and {descriptor!r} "
                f"observes {space!r}. Fix: flatten the observation with a wrapper, or use another method."
            )
        self.inner = inner
        self.num_latents = int(num_latents)
        self.fixed_latent = fixed
        self.observation_space = gym.spaces.Box(
            low=np.concatenate([space.low.astype(np.float32), np.zeros(num_latents, np.float32)]),
            high=np.concatenate([space.high.astype(np.float32), np.ones(num_latents, np.float32)]),
            dtype=np.float32,
        )
        self.action_space = inner.action_space
        self.latent = 0 if fixed is None else fixed
        self._rng = np.random.default_rng()

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.latent = int(self._rng.integers(self.num_latents)) if self.fixed_latent is None else self.fixed_latent
        observation, info = self.inner.reset(seed=seed, options=options)
        return self._observe(observation), {**info, LATENT_INFO_KEY: self.latent}

    def step(self, action):
        observation, reward, terminated, truncated, info = self.inner.step(action)
        return self._observe(observation), reward, terminated, truncated, {**info, LATENT_INFO_KEY: self.latent}

    def _observe(self, observation) -> np.ndarray:
        return with_latent(observation, self.latent, self.num_latents)

    def render(self):
        return self.inner.render()

    def close(self):
        self.inner.close()


def latent_env_config(user_env: Any, user_env_config: Optional[Dict[str, Any]], num_latents: int, member=None):
    """The env_config of :class:`LatentEnv` around ``user_env``: ``member`` (1-based policy index, None: every
    latent in turn) fixes ``z = member - 1``."""
    config = {**dict(user_env_config or {}), LATENT_ENV_KEY: user_env, LATENT_COUNT_KEY: int(num_latents)}
    if member is not None:
        config[LATENT_FIXED_KEY] = int(member) - 1
    return config


def unwrap_latent_env(env: Any, env_config: Dict[str, Any]):
    """The user's env and env_config from a :class:`LatentEnv` config (anything else unchanged)."""
    if env is not LatentEnv:
        return env, env_config
    inner = env_config.get(LATENT_ENV_KEY)
    return inner, {k: v for k, v in env_config.items() if k not in _PRIVATE_KEYS}


__all__ = [
    "LATENT_COUNT_KEY",
    "LATENT_ENV_KEY",
    "LATENT_FIXED_KEY",
    "LATENT_INFO_KEY",
    "LatentEnv",
    "latent_env_config",
    "unwrap_latent_env",
    "with_latent",
]
