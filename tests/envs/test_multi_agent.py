"""Tests of ``CooperativeLandmarks``: PettingZoo API, occupation rule, team reward, global state, RLlib wrapper."""

import itertools
import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from rllib_sipo.envs.multi_agent import CooperativeLandmarks

AGENTS = ["agent_0", "agent_1"]
STARTS = np.array([[0.2, 0.0], [-0.2, 0.0]])  # START_RADIUS = 0.2 on the circle, agent order
DT = 0.1
TOUCH_DISTANCE = 0.05 + 0.1


def toward(env, targets):
    """Scripted joint action: every agent heads at full speed straight at its target landmark."""
    landmarks = env.landmark_positions
    actions = {}
    for k, agent in enumerate(AGENTS):
        offset = landmarks[targets[k]] - env.state().reshape(-1, 2)[k]
        actions[agent] = offset / np.linalg.norm(offset)
    return actions


def predicted_touch_step(start, landmark):
    return math.floor((np.linalg.norm(landmark - start) - TOUCH_DISTANCE) / DT) + 1


def test_passes_pettingzoo_parallel_api_test():
    parallel_api_test(CooperativeLandmarks(), num_cycles=250)  # runs past the 200-step truncation
    parallel_api_test(CooperativeLandmarks(num_agents=3, num_landmarks=4, max_episode_steps=20), num_cycles=30)


def test_spaces_are_stable_objects_with_documented_shapes():
    env = CooperativeLandmarks()
    assert env.possible_agents == AGENTS
    for agent in AGENTS:
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent) is env.action_space(agent)
        assert env.observation_space(agent).shape == (2 * 2 + 2 * 3 + 2,)
        assert env.observation_space(agent).dtype == np.float32
        assert env.action_space(agent).shape == (2,)
        assert (env.action_space(agent).low == -1).all() and (env.action_space(agent).high == 1).all()
    assert env.state_space.shape == (4,) and env.state_space.dtype == np.float32


def test_observation_is_own_then_others_then_landmarks_then_one_hot():
    env = CooperativeLandmarks()
    observations, _ = env.reset(seed=0)
    landmarks = env.landmark_positions.reshape(-1)
    np.testing.assert_allclose(
        observations["agent_0"], np.concatenate([[0.2, 0.0, -0.2, 0.0], landmarks, [1, 0]]), atol=1e-7
    )
    np.testing.assert_allclose(
        observations["agent_1"], np.concatenate([[-0.2, 0.0, 0.2, 0.0], landmarks, [0, 1]]), atol=1e-7
    )
    for agent in AGENTS:
        assert observations[agent].dtype == np.float32
        assert env.observation_space(agent).contains(observations[agent])


def test_layout_is_fixed_by_layout_seed_and_keeps_starts_clear():
    np.testing.assert_array_equal(
        CooperativeLandmarks(layout_seed=4).landmark_positions, CooperativeLandmarks(layout_seed=4).landmark_positions
    )
    assert (
        np.abs(
            CooperativeLandmarks(layout_seed=4).landmark_positions
            - CooperativeLandmarks(layout_seed=5).landmark_positions
        ).max()
        > 1e-3
    )
    for seed in range(100):
        landmarks = CooperativeLandmarks(layout_seed=seed).landmark_positions
        assert np.linalg.norm(landmarks[:, None] - STARTS[None], axis=-1).min() > 0.45
        gaps = np.linalg.norm(landmarks[:, None] - landmarks[None], axis=-1)[np.triu_indices(3, 1)]
        assert gaps.min() > 0.6


def test_global_state_is_all_positions_in_agent_order():
    env = CooperativeLandmarks()
    _, infos = env.reset()
    for agent in AGENTS:
        np.testing.assert_array_equal(infos[agent]["global_state"], np.float32([0.2, 0.0, -0.2, 0.0]))
        assert infos[agent]["global_state"].dtype == np.float32
        assert infos[agent]["occupied_landmark"] == -1
    _, _, _, _, infos = env.step({"agent_0": np.array([1.0, 0.5]), "agent_1": np.array([0.0, -2.0])})
    expected = [0.3, 0.05, -0.2, -0.1]
    for agent in AGENTS:
        np.testing.assert_allclose(infos[agent]["global_state"], expected, atol=1e-7)
    np.testing.assert_allclose(env.state(), expected, atol=1e-7)
    np.testing.assert_allclose(infos["agent_1"]["agent_position"], [-0.2, -0.1], atol=1e-7)
    infos["agent_0"]["global_state"][:] = 9.0
    np.testing.assert_allclose(infos["agent_1"]["global_state"], expected, atol=1e-7)  # separate copies


@pytest.mark.parametrize("targets", list(itertools.permutations(range(3), 2)))
def test_reaching_distinct_landmarks_gives_team_reward_and_ends(targets):
    # All 6 ordered assignments are reachable by straight lines on layout 0: 6 optimal joint strategies.
    env = CooperativeLandmarks()
    env.reset()
    touch_steps = [predicted_touch_step(STARTS[k], env.landmark_positions[targets[k]]) for k in range(2)]
    for step in range(1, max(touch_steps) + 1):
        _, rewards, terminations, truncations, infos = env.step(toward(env, targets))
        for k, agent in enumerate(AGENTS):
            assert infos[agent]["occupied_landmark"] == (targets[k] if step >= touch_steps[k] else -1)
        if step < max(touch_steps):
            assert rewards == {"agent_0": 0.0, "agent_1": 0.0} and not any(terminations.values())
    assert rewards == {"agent_0": 1.0, "agent_1": 1.0}
    assert terminations == {"agent_0": True, "agent_1": True}
    assert truncations == {"agent_0": False, "agent_1": False}
    assert env.agents == []
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({})


def test_layout_zero_fastest_assignment_ends_on_step_5():
    # agent_0 -> landmark 1 (0.4769 away: step 4), agent_1 -> landmark 2 (0.6387 away: step 5).
    env = CooperativeLandmarks()
    env.reset()
    rewards = [env.step(toward(env, (1, 2)))[1]["agent_0"] for _ in range(5)]
    assert rewards == [0.0, 0.0, 0.0, 0.0, 1.0]


def test_two_agents_on_the_same_landmark_get_nothing():
    env = CooperativeLandmarks()
    env.reset()
    for _ in range(40):
        _, rewards, terminations, truncations, infos = env.step(toward(env, (1, 1)))
        assert rewards == {"agent_0": 0.0, "agent_1": 0.0}
        assert not any(terminations.values()) and not any(truncations.values())
    assert list(env.occupied_landmarks) == [1, -1]  # agent_0 arrives first; agent_1 cannot occupy it
    positions = env.state().reshape(2, 2)
    assert np.linalg.norm(positions[1] - env.landmark_positions[1]) < TOUCH_DISTANCE
    occupied_position = positions[0].copy()
    for _ in range(30):  # agent_1 leaves for landmark 2; agent_0 ignores its actions and stays
        actions = toward(env, (0, 2))
        _, rewards, terminations, _, _ = env.step(actions)
        np.testing.assert_array_equal(env.state().reshape(2, 2)[0], occupied_position)
        if terminations["agent_0"]:
            break
    assert rewards == {"agent_0": 1.0, "agent_1": 1.0}
    assert list(env.occupied_landmarks) == [1, 2]


def test_truncates_every_agent_at_max_episode_steps():
    env = CooperativeLandmarks(max_episode_steps=5)
    env.reset()
    zero = {agent: np.zeros(2) for agent in AGENTS}
    for step in range(1, 6):
        _, rewards, terminations, truncations, _ = env.step(zero)
        assert truncations == dict.fromkeys(AGENTS, step == 5)
        assert terminations == dict.fromkeys(AGENTS, False)
    assert env.agents == []
    env.reset()
    assert env.agents == AGENTS


def test_step_needs_an_action_for_every_live_agent():
    env = CooperativeLandmarks()
    env.reset()
    with pytest.raises(ValueError, match=r"no entry for live agent\(s\) \['agent_1'\]"):
        env.step({"agent_0": np.zeros(2)})


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"num_agents": 0}, "num_agents=0 is invalid: it must be an integer >= 1"),
        ({"num_agents": 3, "num_landmarks": 2}, "num_landmarks=2 is invalid with num_agents=3"),
        ({"max_episode_steps": -3}, "max_episode_steps=-3 is invalid"),
        ({"landmark_size": 2.0}, "landmark_size=2.0 is invalid"),
        ({"num_landmarks": 40}, "Could not place num_landmarks=40"),
    ],
)
def test_invalid_arguments_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        CooperativeLandmarks(**kwargs)


def test_rllib_parallel_wrapper_resets_and_steps_with_global_state():
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    env = ParallelPettingZooEnv(CooperativeLandmarks(max_episode_steps=3))
    observations, infos = env.reset(seed=0)
    assert set(observations) == set(AGENTS) and set(infos) == set(AGENTS)
    assert set(env.observation_space.spaces) == set(AGENTS)
    for step in range(1, 4):
        actions = {agent: env.action_space[agent].sample() for agent in observations}
        observations, rewards, terminateds, truncateds, infos = env.step(actions)
        assert set(observations) == set(AGENTS)
        for agent in AGENTS:
            assert infos[agent]["global_state"].shape == (4,)
            assert observations[agent].shape == (12,)
        assert truncateds["__all__"] is (step == 3)
        assert terminateds["__all__"] is False


def test_registered_rllib_creator_passes_env_config():
    from rllib_sipo.envs.registration import _make_cooperative_landmarks

    env = _make_cooperative_landmarks({"num_agents": 3, "num_landmarks": 4})
    observations, infos = env.reset()
    assert set(observations) == {"agent_0", "agent_1", "agent_2"}
    assert infos["agent_2"]["global_state"].shape == (6,)
