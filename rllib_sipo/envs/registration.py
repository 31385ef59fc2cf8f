"""Registers the package's environments with gymnasium and with RLlib (Tune's env registry)."""

import gymnasium as gym

NAVIGATION_2D_GYM_ID = "SIPO/Navigation2D-v0"
GRID_WORLD_GYM_ID = "SIPO/GridWorld-v0"

NAVIGATION_2D_RLLIB_NAME = "Navigation2D"
GRID_WORLD_RLLIB_NAME = "GridWorld"
COOPERATIVE_LANDMARKS_RLLIB_NAME = "CooperativeLandmarks"
HUMANOID_RLLIB_NAME = "SIPOHumanoid"
FOOTBALL_RLLIB_NAME = "Football"


def _make_cooperative_landmarks(env_config):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from rllib_sipo.envs.multi_agent import CooperativeLandmarks

    return ParallelPettingZooEnv(CooperativeLandmarks(**dict(env_config or {})))


def _make_football(env_config):
    """GRF as an RLlib multi-agent env; gfootball is imported only here (optional extra ``football``)."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    from rllib_sipo.envs.football import Football

    return ParallelPettingZooEnv(Football(**dict(env_config or {})))


def _make_humanoid(env_config):
    from rllib_sipo.envs.humanoid import make_humanoid

    return make_humanoid(env_config)


def _make_navigation(env_config):
    """Navigation2D; with ``num_envs`` in the config (RLlib's ``gym_env_vectorize_mode: vector_entry_point``)
    the array-stepped :class:`~rllib_sipo.envs.navigation_vector.Navigation2DVector` of that many copies."""
    from rllib_sipo.envs.navigation import Navigation2D

    config = dict(env_config or {})
    if "num_envs" in config:
        from rllib_sipo.envs.navigation_vector import Navigation2DVector

        return Navigation2DVector(config.pop("num_envs"), **config)
    return Navigation2D(**config)


def _make_grid_world(env_config):
    from rllib_sipo.envs.gridworld import GridWorld

    return GridWorld(**dict(env_config or {}))


def register_gym_envs() -> None:
    """Registers the single-agent envs under their gymnasium ids (no Ray; idempotent)."""
    if NAVIGATION_2D_GYM_ID not in gym.registry:
        gym.register(id=NAVIGATION_2D_GYM_ID, entry_point="rllib_sipo.envs.navigation:Navigation2D")
    if GRID_WORLD_GYM_ID not in gym.registry:
        gym.register(id=GRID_WORLD_GYM_ID, entry_point="rllib_sipo.envs.gridworld:GridWorld")


def register_envs() -> None:
    """Registers every env under its gymnasium id and its RLlib name (Tune's env registry; idempotent).

    Loading ``SIPOConfig`` and building a ``SIPO`` algorithm call this (:mod:`rllib_sipo.registration`).
    """
    from ray.tune.registry import register_env

    register_gym_envs()
    register_env(NAVIGATION_2D_RLLIB_NAME, _make_navigation)
    register_env(GRID_WORLD_RLLIB_NAME, _make_grid_world)
    register_env(COOPERATIVE_LANDMARKS_RLLIB_NAME, _make_cooperative_landmarks)
    register_env(HUMANOID_RLLIB_NAME, _make_humanoid)
    register_env(FOOTBALL_RLLIB_NAME, _make_football)
