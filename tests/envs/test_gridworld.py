"""GridWorld (paper Sec. 4.2), its reference policies (Fig. 3, Fig. 9) and the Table 2 reproduction."""

import math
import runpy
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from rllib_sipo.envs.gridworld import (
    ACTION_EMBEDDINGS,
    DOWN,
    RIGHT,
    GridWorld,
    ReferencePolicy,
    grid_cells,
    reference_policies,
    rollout,
)

BENCHMARK = Path(__file__).resolve().parents[2] / "benchmarks" / "gridworld_measures.py"
SQRT2 = math.sqrt(2.0)


def run(env, actions):
    out = None
    for action in actions:
        out = env.step(action)
    return out


# --- the environment --------------------------------------------------------------------------------


def test_spaces_and_start():
    env = GridWorld(size=5)
    assert env.action_space == gym.spaces.Discrete(2)
    assert env.observation_space == gym.spaces.Box(0.0, 4.0, shape=(2,), dtype=np.float32)
    observation, info = env.reset(seed=0)
    assert observation.dtype == np.float32
    np.testing.assert_array_equal(observation, [0.0, 4.0])  # top-left
    assert info == {}
    assert env.max_episode_steps == 16


def test_moves_follow_the_action_embeddings():
    env = GridWorld(size=5)
    env.reset()
    observation, reward, terminated, truncated, _ = env.step(RIGHT)
    np.testing.assert_array_equal(observation, [1.0, 4.0])
    assert (reward, terminated, truncated) == (0.0, False, False)
    observation, *_ = env.step(DOWN)
    np.testing.assert_array_equal(observation, [1.0, 3.0])
    np.testing.assert_array_equal(ACTION_EMBEDDINGS, [[1.0, 0.0], [0.0, -1.0]])


def test_walls_keep_the_agent_in_place():
    env = GridWorld(size=3, max_episode_steps=10)
    env.reset()
    observation, *_ = run(env, [RIGHT, RIGHT, RIGHT])  # third move hits the right wall
    np.testing.assert_array_equal(observation, [2.0, 2.0])
    env.reset()
    observation, *_ = run(env, [DOWN, DOWN, DOWN, DOWN])  # last two hit the bottom wall
    np.testing.assert_array_equal(observation, [0.0, 0.0])
    assert env.agent_cell == (0, 0)


def test_reaching_the_goal_pays_one_and_terminates():
    env = GridWorld(size=3)
    env.reset()
    rewards = [env.step(a)[1] for a in (RIGHT, RIGHT, DOWN)]
    observation, reward, terminated, truncated, _ = env.step(DOWN)
    np.testing.assert_array_equal(observation, [2.0, 0.0])
    assert rewards == [0.0, 0.0, 0.0]
    assert (reward, terminated, truncated) == (1.0, True, False)
    with pytest.raises(RuntimeError, match=r"after the episode ended.*reset\(\)"):
        env.step(RIGHT)


def test_truncation_at_the_step_cap():
    env = GridWorld(size=3, max_episode_steps=5)
    env.reset()
    for _ in range(4):
        assert env.step(DOWN)[3] is False
    _, reward, terminated, truncated, _ = env.step(DOWN)  # fifth step, stuck at (0, 0)
    assert (reward, terminated, truncated) == (0.0, False, True)


def test_reaching_the_goal_on_the_last_allowed_step_is_termination_not_truncation():
    env = GridWorld(size=2, max_episode_steps=2)
    env.reset()
    _, reward, terminated, truncated, _ = run(env, [RIGHT, DOWN])
    assert (reward, terminated, truncated) == (1.0, True, False)


def test_step_before_reset_and_invalid_actions():
    env = GridWorld()
    with pytest.raises(RuntimeError, match=r"before reset\(\)"):
        env.step(RIGHT)
    env.reset()
    with pytest.raises(ValueError, match=r"action=2 is invalid"):
        env.step(2)
    observation, *_ = env.step(np.int64(DOWN))  # RLlib passes numpy integers
    np.testing.assert_array_equal(observation, [0.0, 3.0])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"size": 1}, r"size=1 is invalid.*>= 2"),
        ({"size": 2.5}, r"size=2.5 is invalid"),
        ({"size": True}, r"size=True is invalid"),
        ({"size": 5, "max_episode_steps": 7}, r"max_episode_steps=7 is invalid.*>= 2\*\(size - 1\) = 8"),
        ({"render_mode": "human"}, r"render_mode='human' is invalid"),
    ],
)
def test_constructor_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GridWorld(**kwargs)


def test_constructor_is_keyword_only():
    with pytest.raises(TypeError):
        GridWorld(5)


def test_passes_the_gymnasium_env_checker():
    check_env(GridWorld(size=4), skip_render_check=True)


def test_registered_with_gymnasium_and_accepts_env_config_kwargs():
    env = gym.make("SIPO/GridWorld-v0", size=4)
    observation, _ = env.reset(seed=0)
    np.testing.assert_array_equal(observation, [0.0, 3.0])


def test_ansi_render():
    env = GridWorld(size=3, render_mode="ansi")
    env.reset()
    env.step(RIGHT)
    assert env.render() == ". A .\n. . .\n. . G\n"
    assert GridWorld(size=3).render() is None


# --- reference policies (Fig. 3, Fig. 9, App. B.5) --------------------------------------------------


def test_reference_trajectories_for_the_paper_grid():
    policies = reference_policies(5)
    expected_actions = {
        "pi_1": [RIGHT, DOWN] * 4,
        "pi_2": [DOWN, RIGHT] * 4,
        "pi_3": [DOWN] * 4 + [RIGHT] * 4,
    }
    for name, actions in expected_actions.items():
        result = rollout(policies[name])
        np.testing.assert_array_equal(result.actions, actions)
    np.testing.assert_array_equal(
        policies["pi_1"].trajectory(), [[0, 4], [1, 4], [1, 3], [2, 3], [2, 2], [3, 2], [3, 1], [4, 1], [4, 0]]
    )
    np.testing.assert_array_equal(
        policies["pi_3"].trajectory(), [[0, 4], [0, 3], [0, 2], [0, 1], [0, 0], [1, 0], [2, 0], [3, 0], [4, 0]]
    )


@pytest.mark.parametrize("size", [2, 3, 5, 8])
def test_reference_policies_reach_the_goal_in_the_shortest_time(size):
    for policy in reference_policies(size).values():
        result = rollout(policy)
        assert len(result.actions) == 2 * (size - 1)
        assert result.terminated and result.rewards.sum() == 1.0
        np.testing.assert_array_equal(result.states[-1], [size - 1, 0])


@pytest.mark.parametrize("size", [3, 5, 8])
def test_reference_policies_disagree_where_app_b5_says(size):
    policies = reference_policies(size)
    cells = grid_cells(size)
    pi_1, pi_2, pi_3 = (policies[name].actions(cells) for name in ("pi_1", "pi_2", "pi_3"))
    assert np.sum(pi_1 != pi_2) == 2 * size - 3  # 7 cells for N_G = 5 (App. B.5.2)
    np.testing.assert_array_equal(cells[pi_1 != pi_3], [[0, size - 1]])  # only the initial state


def test_reference_policy_as_a_callable_and_its_distributions():
    pi_1 = reference_policies(5)["pi_1"]
    assert pi_1(np.array([0.0, 4.0], dtype=np.float32)) == RIGHT
    np.testing.assert_array_equal(pi_1.action_probs([[0, 4], [1, 4]]), [[1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match=r"outside the 5 x 5 grid"):
        pi_1.actions([[5, 0]])
    with pytest.raises(ValueError, match=r"square \(size, size\) array"):
        ReferencePolicy("bad", "", np.zeros((2, 3)))
    with pytest.raises(ValueError):
        pi_1.table[0, 0] = DOWN  # read-only


# --- Table 2 (Sec. 4.2, App. B.5) -------------------------------------------------------------------


@pytest.fixture(scope="module")
def measures_script():
    return runpy.run_path(str(BENCHMARK))


def test_table_2_values(measures_script):
    measures = measures_script["gridworld_measures"](5)
    near, far = measures[("pi_1", "pi_2")], measures[("pi_1", "pi_3")]
    # Values the paper's Table 2 gives and this reproduces exactly.
    assert near["KL"] == far["KL"] == math.inf
    assert near["JSD_1"] == pytest.approx(math.log(2.0), rel=1e-14)
    assert far["JSD_1"] == pytest.approx(math.log(2.0), rel=1e-14)
    assert far["JSD_0"] == pytest.approx(1 / 8, rel=1e-14) and far["EMD"] == pytest.approx(1 / 8, rel=1e-14)
    assert near["state L2"] == pytest.approx(2 * SQRT2, rel=1e-14)
    assert near["state EMD"] == pytest.approx(4 * SQRT2, rel=1e-14)
    assert round(near["state EMD"], 1) == 5.7
    # Values that differ from the paper's, for the reasons in the benchmark's NOTES_N_G_5.
    assert near["JSD_0"] == pytest.approx(11 / 16, rel=1e-14) and near["EMD"] == pytest.approx(11 / 16, rel=1e-14)
    assert near["action L2"] == pytest.approx(SQRT2 * math.sqrt(7), rel=1e-14)
    assert far["action L2"] == pytest.approx(SQRT2 * 1.0, rel=1e-14)
    assert far["state L2"] == pytest.approx(4 * SQRT2, rel=1e-14)
    assert far["state EMD"] == pytest.approx(10 * SQRT2, rel=1e-12)


@pytest.mark.parametrize("size", [3, 5, 8])
def test_state_measures_agree_with_intuition_and_action_measures_do_not(measures_script, size):
    measures = measures_script["gridworld_measures"](size)
    near, far = measures[("pi_1", "pi_2")], measures[("pi_1", "pi_3")]
    for column in measures_script["STATE_BASED"]:
        assert far[column] > near[column], column
    for column in measures_script["ACTION_BASED"]:
        assert near[column] >= far[column], column


def test_benchmark_prints_the_markdown_table(measures_script, capsys):
    measures_script["main"]([])
    out = capsys.readouterr().out
    assert "| D(pi_1, pi_2) | this script, N_G=5 | +inf | 0.6931 | 0.6875 | 0.6875 | 3.7417 | 2.8284 | 5.6569 |" in out
    assert "| D(pi_1, pi_3) | this script, N_G=5 | +inf | 0.6931 | 0.1250 | 0.1250 | 1.4142 | 5.6569 | 14.1421 |" in out
    assert "| D(pi_1, pi_2) | paper Table 2 |" in out
    assert "state-based measures rate pi_3 farther from pi_1 than pi_2 is: True" in out
    assert "action-based measures rate pi_2 at least as far from pi_1 as pi_3 is: True" in out
