"""Tests of ``Navigation2D`` (paper Sec. 4.1, App. C.1): spaces, layout, dynamics, reward, episode end."""

import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rllib_sipo.envs.navigation import Navigation2D, sample_landmark_layout
from rllib_sipo.envs.registration import NAVIGATION_2D_GYM_ID

DT = 0.1
TOUCH_DISTANCE = 0.05 + 0.1  # default agent_size + landmark_size
MIN_SPACING = 0.3 + 2 * (0.05 + 0.1)  # c + 2(a + b) with the defaults
MIN_CLEARANCE = 0.05 + 0.1 + 0.3  # a + b + c with the defaults


def predicted_touch_step(distance: float, speed: float = 1.0) -> int:
    """First step k at which ``distance - k * dt * speed < a + b`` when heading straight at a landmark."""
    return math.floor((distance - TOUCH_DISTANCE) / (DT * speed)) + 1


def test_spaces_and_dtypes():
    env = Navigation2D(num_landmarks=5)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
    assert env.observation_space.shape == (12,)
    assert env.observation_space.dtype == np.float32
    obs, info = env.reset(seed=3)
    assert obs.shape == (12,) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs[:2], [0.0, 0.0])
    np.testing.assert_array_equal(obs[2:], env.landmark_positions.reshape(-1).astype(np.float32))
    assert env.landmark_positions.shape == (5, 2)
    assert Navigation2D().observation_space.shape == (10,)  # App. C.1: 10 numbers for 4 landmarks


def test_passes_gymnasium_env_checker_and_gym_make():
    check_env(Navigation2D(), skip_render_check=True)
    check_env(Navigation2D(randomize_layout_each_episode=True), skip_render_check=True)
    env = gym.make(NAVIGATION_2D_GYM_ID, num_landmarks=5)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (12,)


def test_same_layout_seed_gives_same_landmarks_every_episode_and_copy():
    first, second = Navigation2D(layout_seed=7), Navigation2D(layout_seed=7)
    np.testing.assert_array_equal(first.landmark_positions, second.landmark_positions)
    layout = first.landmark_positions
    for seed in (None, 0, 123):
        first.reset(seed=seed)
        np.testing.assert_array_equal(first.landmark_positions, layout)


def test_different_layout_seeds_give_different_landmarks():
    layouts = [Navigation2D(layout_seed=seed).landmark_positions for seed in range(5)]
    for a, b in itertools.combinations(layouts, 2):
        assert np.abs(a - b).max() > 1e-3


def test_seed_zero_layout_is_pinned():
    # numpy's PCG64 stream is stable; a change here means the layout algorithm changed.
    expected = [
        [0.24653104, -0.41438392],
        [0.59889213, 0.27422814],
        [-0.65644336, -0.69620421],
        [-0.35313511, 0.74637927],
    ]
    np.testing.assert_allclose(Navigation2D().landmark_positions, expected, atol=1e-7)


def test_randomize_layout_each_episode_redraws_from_reset_seed():
    env = Navigation2D(randomize_layout_each_episode=True)
    initial = env.landmark_positions
    np.testing.assert_array_equal(initial, Navigation2D().landmark_positions)
    env.reset(seed=11)
    after_seed_11 = env.landmark_positions
    env.reset()
    after_next_reset = env.landmark_positions
    assert np.abs(after_seed_11 - initial).max() > 1e-3
    assert np.abs(after_next_reset - after_seed_11).max() > 1e-3
    env.reset(seed=11)
    np.testing.assert_array_equal(env.landmark_positions, after_seed_11)
    obs, _ = env.step(np.zeros(2))[:2]
    np.testing.assert_array_equal(obs[2:], after_seed_11.reshape(-1).astype(np.float32))


@pytest.mark.parametrize("num_landmarks", [4, 5])
def test_landmark_spacing_holds_for_many_seeds(num_landmarks):
    for seed in range(300):
        landmarks = Navigation2D(num_landmarks=num_landmarks, layout_seed=seed).landmark_positions
        gaps = np.linalg.norm(landmarks[:, None] - landmarks[None], axis=-1)[np.triu_indices(num_landmarks, 1)]
        assert gaps.min() > MIN_SPACING, (seed, gaps.min())
        assert np.linalg.norm(landmarks, axis=-1).min() > MIN_CLEARANCE, seed
        assert np.abs(landmarks).max() <= 0.9, seed  # landmark circles inside the arena


def test_layout_sampler_respects_several_starts():
    starts = np.array([[0.5, 0.5], [-0.5, -0.5]])
    rng = np.random.default_rng(0)
    for _ in range(50):
        landmarks = sample_landmark_layout(
            rng, 3, landmark_size=0.1, min_spacing=0.6, starts=starts, min_clearance=0.45
        )
        assert np.linalg.norm(landmarks[:, None] - starts[None], axis=-1).min() > 0.45


def test_heading_straight_at_nearest_landmark_terminates_at_predicted_step():
    for layout_seed in range(10):
        env = Navigation2D(layout_seed=layout_seed)
        obs, info = env.reset()
        assert info["landmark"] == -1
        distances = np.linalg.norm(env.landmark_positions, axis=-1)
        target = int(np.argmin(distances))
        direction = env.landmark_positions[target] / distances[target]
        expected_steps = predicted_touch_step(distances[target])
        for step in range(1, expected_steps + 1):
            obs, reward, terminated, truncated, info = env.step(direction)
            if step < expected_steps:
                assert (reward, terminated, truncated, info["landmark"]) == (0.0, False, False, -1)
        assert (reward, terminated, truncated, info["landmark"]) == (1.0, True, False, target), layout_seed
        np.testing.assert_allclose(info["agent_position"], expected_steps * DT * direction, atol=1e-6)
        np.testing.assert_allclose(obs[:2], info["agent_position"])


def test_seed_zero_nearest_landmark_is_reached_on_step_4():
    # Landmark 0 of layout 0 is 0.4822 from the centre: (0.4822 - 0.15) / 0.1 = 3.32 -> touched on step 4.
    env = Navigation2D()
    env.reset()
    direction = env.landmark_positions[0] / np.linalg.norm(env.landmark_positions[0])
    results = [env.step(direction)[1:4] for _ in range(4)]
    assert results == [(0.0, False, False)] * 3 + [(1.0, True, False)]


def test_dynamics_are_euler_steps_with_clipped_velocity():
    env = Navigation2D()
    env.reset()
    obs, *_ = env.step(np.array([1.0, -0.5]))
    np.testing.assert_allclose(obs[:2], [0.1, -0.05], atol=1e-7)
    obs, *_ = env.step(np.array([5.0, -3.0]))  # clipped to (1, -1)
    np.testing.assert_allclose(obs[:2], [0.2, -0.15], atol=1e-7)
    obs, *_ = env.step(np.zeros(2))
    np.testing.assert_allclose(obs[:2], [0.2, -0.15], atol=1e-7)


def test_agent_is_kept_inside_arena():
    env = Navigation2D(start_position=(0.9, 0.0))  # every landmark is > 0.45 from this start
    env.reset()
    for _ in range(5):
        obs, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
    np.testing.assert_allclose(info["agent_position"], [0.95, 0.0], atol=1e-7)  # 1 - agent_size
    assert (reward, terminated) == (0.0, False)


def test_truncates_at_max_episode_steps_then_refuses_to_step():
    env = Navigation2D(max_episode_steps=7)
    env.reset()
    flags = [env.step(np.zeros(2))[2:4] for _ in range(7)]
    assert flags == [(False, False)] * 6 + [(False, True)]
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(np.zeros(2))


def test_default_truncation_is_1000_steps():
    env = Navigation2D()
    env.reset()
    truncations = [env.step(np.zeros(2))[3] for _ in range(1000)]
    assert truncations.index(True) == 999


def test_step_before_reset_and_bad_action_shape_raise():
    env = Navigation2D()
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(2))
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(3))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"num_landmarks": 0}, "num_landmarks=0 is invalid: it must be an integer >= 1"),
        ({"num_landmarks": 2.5}, "num_landmarks=2.5 is invalid"),
        ({"num_landmarks": True}, "num_landmarks=True is invalid"),
        ({"layout_seed": -1}, "layout_seed=-1 is invalid: it must be an integer >= 0"),
        ({"max_episode_steps": 0}, "max_episode_steps=0 is invalid"),
        ({"agent_size": -0.1}, r"agent_size=-0.1 is invalid: it must be a number in \(0.0, 1.0\)"),
        ({"landmark_size": 0.0}, "landmark_size=0.0 is invalid"),
        ({"final_state_threshold": -0.5}, r"final_state_threshold=-0.5 is invalid: it must be a number in \[0.0"),
        ({"dt": 0}, "dt=0 is invalid"),
        ({"start_position": (1.0, 0.0)}, r"start_position=\(1.0, 0.0\) is invalid"),
        ({"randomize_layout_each_episode": "yes"}, "randomize_layout_each_episode='yes' is invalid"),
        ({"num_landmarks": 40}, "Could not place num_landmarks=40 landmarks .* Fix: lower num_landmarks"),
    ],
)
def test_invalid_arguments_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Navigation2D(**kwargs)


def test_constructor_is_keyword_only():
    with pytest.raises(TypeError):
        Navigation2D(4)
