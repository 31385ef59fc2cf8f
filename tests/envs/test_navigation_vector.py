"""``Navigation2DVector`` returns exactly what gymnasium's ``SyncVectorEnv`` of ``Navigation2D`` copies returns.

Step by step, through terminations (copies steered onto landmarks), truncations (a short time limit)
and next-step autoresets, including dtypes and infos; and through an RLlib env runner, where the
vector entry point must give the same episodes as RLlib's own synchronous vectorization.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from rllib_sipo.envs.navigation import Navigation2D
from rllib_sipo.envs.navigation_vector import Navigation2DVector

NUM_ENVS = 6
CONFIG = {"num_landmarks": 4, "max_episode_steps": 12}


def _actions(observations, rng):
    """Copies 0-2 head for landmark 0 at full speed (they terminate), the others move at random (they truncate)."""
    towards = observations[:, 2:4] - observations[:, :2]
    noise = rng.uniform(-1.5, 1.5, observations[:, :2].shape)
    steer = np.arange(len(observations))[:, None] < 3
    return np.where(steer, 10 * towards, noise).astype(np.float32)


def test_every_step_equals_sync_vector_env_through_ends_and_autoresets():
    sync = gym.vector.SyncVectorEnv([lambda: Navigation2D(**CONFIG) for _ in range(NUM_ENVS)])
    vector = Navigation2DVector(NUM_ENVS, **CONFIG)
    rng = np.random.default_rng(0)
    (obs_a, info_a), (obs_b, info_b) = sync.reset(seed=5), vector.reset(seed=5)
    assert np.array_equal(obs_a, obs_b) and info_a.keys() == info_b.keys()
    ends = np.zeros(2, dtype=int)  # terminations, truncations seen
    for step in range(120):
        actions = _actions(obs_a, rng)
        expected, got = sync.step(actions), vector.step(actions)
        for name, a, b in zip(("obs", "reward", "terminated", "truncated"), expected[:4], got[:4]):
            assert a.dtype == b.dtype and np.array_equal(a, b), (step, name, a, b)
        assert expected[4].keys() == got[4].keys()
        for key in expected[4]:
            assert expected[4][key].dtype == got[4][key].dtype and np.array_equal(expected[4][key], got[4][key]), key
        ends += [expected[2].sum(), expected[3].sum()]
        obs_a = expected[0]
    assert ends[0] >= 10 and ends[1] >= 10, ends  # both kinds of episode end (and their autoresets) were checked


def test_a_randomized_layout_is_redrawn_per_copy_as_the_single_env_does():
    config = {**CONFIG, "randomize_layout_each_episode": True}
    sync = gym.vector.SyncVectorEnv([lambda: Navigation2D(**config) for _ in range(NUM_ENVS)])
    vector = Navigation2DVector(NUM_ENVS, **config)
    rng = np.random.default_rng(1)
    obs_a, _ = sync.reset(seed=[3, 1, 4, 1, 5, 9])
    obs_b, _ = vector.reset(seed=[3, 1, 4, 1, 5, 9])
    assert np.array_equal(obs_a, obs_b)
    for _ in range(40):
        actions = _actions(obs_a, rng)
        obs_a, obs_b = sync.step(actions)[0], vector.step(actions)[0]
        assert np.array_equal(obs_a, obs_b)


def test_bad_use_is_refused():
    with pytest.raises(ValueError, match="num_envs"):
        Navigation2DVector(0)
    with pytest.raises(RuntimeError, match="reset"):
        Navigation2DVector(2).step(np.zeros((2, 2), np.float32))


def test_rllib_samples_the_same_episodes_with_the_vector_entry_point(ray_session):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    def sample(mode):
        config = (
            PPOConfig()
            .environment("Navigation2D", env_config=CONFIG)
            .env_runners(num_env_runners=0, num_envs_per_env_runner=NUM_ENVS, gym_env_vectorize_mode=mode)
            .debugging(seed=11)
        )
        runner = SingleAgentEnvRunner(config=config)
        try:
            if mode == "vector_entry_point":
                assert isinstance(runner.env.unwrapped, Navigation2DVector)
            episodes = runner.sample(num_timesteps=300, random_actions=False)
            return [(e.get_observations(), e.get_actions(), e.get_rewards(), e.is_terminated) for e in episodes]
        finally:
            runner.stop()

    sync, vector = sample("sync"), sample("vector_entry_point")
    assert len(sync) == len(vector)
    for a, b in zip(sync, vector):
        assert all(np.array_equal(x, y) for x, y in zip(a[:3], b[:3])) and a[3] == b[3]
