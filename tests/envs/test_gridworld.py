"""GridWorld (paper Sec. 4.2), its reference policies (Fig. 3, Fig. 9) and the Table 2 reproduction."""

import math
import subprocess
import sys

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
from rllib_sipo.evaluation import gridworld_measures as G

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

#: The 7 intermediate cells of each trajectory as the authors' grid-world script lists them: 1-based
#: (column, row from the top), start (1, 1), goal (5, 5).
AUTHORS_TRAJECTORIES = {
    "pi_1": [(2, 1), (2, 2), (2, 3), (3, 3), (4, 3), (4, 4), (4, 5)],
    "pi_2": [(1, 2), (2, 2), (3, 2), (3, 3), (3, 4), (4, 4), (5, 4)],
    "pi_3": [(1, 2), (1, 3), (1, 4), (1, 5), (2, 5), (3, 5), (4, 5)],
}


def test_reference_trajectories_are_the_authors():
    policies = reference_policies(5)
    for name, cells in AUTHORS_TRAJECTORIES.items():
        ours = [(a - 1, 5 - b) for a, b in cells]  # to (x, y): x from the left, y from the bottom
        np.testing.assert_array_equal(policies[name].trajectory(), [[0, 4], *ours, [4, 0]], err_msg=name)


def test_reference_trajectories_for_the_paper_grid():
    policies = reference_policies(5)
    expected_actions = {
        "pi_1": [RIGHT, DOWN, DOWN, RIGHT, RIGHT, DOWN, DOWN, RIGHT],
        "pi_2": [DOWN, RIGHT, RIGHT, DOWN, DOWN, RIGHT, RIGHT, DOWN],
        "pi_3": [DOWN] * 4 + [RIGHT] * 4,
    }
    for name, actions in expected_actions.items():
        result = rollout(policies[name])
        np.testing.assert_array_equal(result.actions, actions)
    np.testing.assert_array_equal(
        policies["pi_1"].trajectory(), [[0, 4], [1, 4], [1, 3], [1, 2], [2, 2], [3, 2], [3, 1], [3, 0], [4, 0]]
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
def test_every_table_is_optimal_from_every_cell(size):
    """From any cell, following the table reaches the goal in the fewest moves, never bumping a wall."""
    for policy in reference_policies(size).values():
        for start in grid_cells(size):
            cell, moves = start.copy(), 0
            while tuple(cell) != (size - 1, 0) and moves <= 2 * size:
                cell = cell + ACTION_EMBEDDINGS[policy(cell)]
                assert np.all((0 <= cell) & (cell <= size - 1)), (policy.name, start)
                moves += 1
            assert moves == (size - 1 - start[0]) + start[1], (policy.name, start)


def test_the_zigzags_meet_on_every_second_diagonal_cell():
    policies = reference_policies(5)
    pi_1, pi_2 = policies["pi_1"].trajectory(), policies["pi_2"].trajectory()
    np.testing.assert_array_equal(pi_1[::2], pi_2[::2])  # (0, 4), (1, 3), (2, 2), (3, 1), (4, 0)
    assert np.all(pi_1[::2].sum(axis=1) == 4) and not np.any(np.all(pi_1[1::2] == pi_2[1::2], axis=1))


@pytest.mark.parametrize("size", [3, 5, 8])
def test_reference_policies_disagree_where_app_b5_says(size):
    policies = reference_policies(size)
    cells = grid_cells(size)
    pi_1, pi_2, pi_3 = (policies[name].actions(cells) for name in ("pi_1", "pi_2", "pi_3"))
    np.testing.assert_array_equal(cells[pi_1 != pi_3], [[0, size - 1]])  # only the initial state (App. B.5)
    # pi_1 and pi_2: the N_G - 1 diagonal cells both visit (start included), and the cell below the
    # start, where pi_2 turns right and pi_1 goes down like pi_3.
    differing = {tuple(c) for c in cells[pi_1 != pi_2].astype(int)}
    assert differing == {(m, size - 1 - m) for m in range(size - 1)} | {(0, size - 2)}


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


def test_table_2_rows():
    measures = G.gridworld_measures(5)
    near, far = measures[("pi_1", "pi_2")], measures[("pi_1", "pi_3")]
    # D(pi_1, pi_3): the whole row of Table 2 (action L2 in the paper's unit of 1 per differing cell:
    # ours is ||[1, 0] - [0, -1]|| = sqrt(2) per cell; state L2 is unreadable in the paper, 2 sqrt(6) is
    # what the authors' script prints for these trajectories).
    assert far["KL"] == math.inf
    assert far["JSD_1"] == pytest.approx(math.log(2.0), rel=1e-14)
    assert far["JSD_0"] == pytest.approx(1 / 8, rel=1e-14) and far["EMD"] == pytest.approx(1 / 8, rel=1e-14)
    assert far["action L2"] / SQRT2 == pytest.approx(1.0, rel=1e-14)
    assert far["state L2"] == pytest.approx(2 * math.sqrt(6.0), rel=1e-14)
    assert far["state EMD"] == pytest.approx(8 * SQRT2, rel=1e-12) and round(far["state EMD"], 2) == 11.31
    # D(pi_1, pi_2): KL, JSD_1 and both state measures as in Table 2 ...
    assert near["KL"] == math.inf
    assert near["JSD_1"] == pytest.approx(math.log(2.0), rel=1e-14)
    assert near["state L2"] == pytest.approx(2 * SQRT2, rel=1e-14)
    assert near["state EMD"] == pytest.approx(4 * SQRT2, rel=1e-12) and round(near["state EMD"], 2) == 5.66
    # ... JSD_0/EMD and action L2 differ (the paper's 1/2 and sqrt(7); G.NOTES_N_G_5 says why).
    assert near["JSD_0"] == pytest.approx(9 / 16, rel=1e-14) and near["EMD"] == pytest.approx(9 / 16, rel=1e-14)
    assert near["action L2"] / SQRT2 == pytest.approx(math.sqrt(5.0), rel=1e-14)
    for pair in G.PAIRS:  # the module's closed forms and reproduced cells say the same
        assert measures[pair] == pytest.approx(G.EXACT_N_G_5[pair], rel=1e-12)
    assert set(G.REPRODUCED[G.FAR]) == set(G.COLUMNS)
    assert set(G.COLUMNS) - set(G.REPRODUCED[G.NEAR]) == {"JSD_0", "EMD", "action L2"}


# N_G = 3 is too small for the point: both pairs are 2 sqrt(2) apart in EMD and 2 apart in L2.
@pytest.mark.parametrize("size", [4, 5, 8])
def test_state_measures_agree_with_intuition_and_action_measures_do_not(size):
    measures = G.gridworld_measures(size)
    near, far = measures[G.NEAR], measures[G.FAR]
    for column in G.STATE_BASED:
        assert far[column] > near[column], column
    for column in G.ACTION_BASED:
        assert near[column] >= far[column], column
    assert all(G.verdicts(measures).values())


def test_the_table_2_module_loads_no_ray():
    code = "import sys, rllib_sipo.evaluation.gridworld_measures; print('ray' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "False"


def test_markdown_table_has_our_rows_then_the_papers():
    table = G.markdown_table(G.gridworld_measures(5), 5)
    lines = table.splitlines()
    assert lines[2] == "| D(pi_1, pi_2) | ours, N_G=5 | +inf | 0.6931 | 0.5625 | 0.5625 | 3.1623 | 2.8284 | 5.6569 |"
    assert lines[3] == "| D(pi_1, pi_3) | ours, N_G=5 | +inf | 0.6931 | 0.1250 | 0.1250 | 1.4142 | 4.8990 | 11.3137 |"
    assert lines[4].startswith("| D(pi_1, pi_2) | paper Table 2 |") and len(lines) == 6
    assert len(G.markdown_table(G.gridworld_measures(4), 4).splitlines()) == 4  # no paper rows off N_G = 5
