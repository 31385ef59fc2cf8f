"""benchmarks/own_envs.py: the rules in code that name an episode's strategy, and the maze wrapper."""

import json

import numpy as np
import pytest

from benchmarks import own_envs


def _path(*points, steps=20):
    """Positions along straight segments through ``points``."""
    segments = [np.linspace(a, b, steps) for a, b in zip(points[:-1], points[1:])]
    return np.concatenate(segments)


START, GOAL = (-1.0, 0.0), (1.0, 0.0)


def test_maze_route_names_the_three_corridors():
    straight = _path(START, (0.0, 0.3), GOAL)  # a drift within the 1 m wide middle corridor
    top = _path(START, (-1.0, 2.0), (1.0, 2.0), GOAL)
    bottom = _path(START, (-1.0, -2.0), (1.0, -2.0), GOAL)
    assert own_envs.maze_route(straight) == own_envs.STRAIGHT
    assert own_envs.maze_route(top) == own_envs.TOP
    assert own_envs.maze_route(bottom) == own_envs.BOTTOM
    # Peeking up the top detour's first leg and turning back is still the straight corridor ...
    peek = _path(START, (-1.0, 1.6), START, GOAL)
    assert peek[:, 1].max() > own_envs.MAZE_DETOUR_Y and own_envs.maze_route(peek) == own_envs.STRAIGHT
    # ... and peeking into the bottom one before taking the top one is the top corridor.
    assert own_envs.maze_route(np.concatenate([_path(START, (-1.0, -1.2), START), top])) == own_envs.TOP
    assert own_envs.maze_route(_path(START, (-1.0, 2.0))) == own_envs.NONE  # never passed the middle


def test_maze_wrapper_observation_and_potential_shaping():
    pytest.importorskip("gymnasium_robotics")
    env = own_envs.make_pointmaze_three_routes()
    observation, _ = env.reset(seed=0)
    assert observation.shape == (4,) and env.observation_space.shape == (4,)
    assert not np.isfinite(env.observation_space.high).any()  # as gymnasium-robotics declares it
    start = env.unwrapped.maze.cell_rowcol_to_xy(np.array([3, 1]))
    assert np.linalg.norm(observation[:2] - start) < 0.5
    rng = np.random.default_rng(0)
    distance0 = env._distance
    total, terminated, truncated = 0.0, False, False
    while not (terminated or truncated):
        observation, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2))
        total += reward
    # Potential-based shaping telescopes: the episode's reward is the goal reward plus 0.1 x the distance gained.
    expected = float(terminated) + own_envs.MAZE_PROGRESS_REWARD * (distance0 - env._distance)
    assert total == pytest.approx(expected, abs=1e-6)
    env.close()


def test_cartpole_side_is_where_the_second_half_held_the_cart():
    """The start of an episode (near the centre) does not count; a drift out and back is the centre."""
    start = np.linspace(0.0, -1.0, 250)  # first half: leaving the centre
    assert own_envs.cartpole_side(np.concatenate([start, np.full(250, -1.0)])) == own_envs.LEFT
    assert own_envs.cartpole_side(np.concatenate([-start, np.full(250, 0.9)])) == own_envs.RIGHT
    assert own_envs.cartpole_side(np.concatenate([start, np.linspace(-1.0, 0.0, 250)])) == own_envs.CENTRE
    assert own_envs.cartpole_side(np.full(500, own_envs.CARTPOLE_SIDE_X - 0.01)) == own_envs.CENTRE


def test_spread_assignment_is_each_agents_nearest_landmark_once_all_are_covered():
    landmarks = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert own_envs.spread_assignment(landmarks + 0.05, landmarks) == "012"
    assert own_envs.spread_assignment(landmarks[[2, 0, 1]], landmarks) == "201"
    # Two agents on one landmark leave one uncovered: no strategy, whatever the nearest landmarks are.
    assert own_envs.spread_assignment(np.array([[0.0, 0.0], [0.1, 0.0], [0.0, 1.0]]), landmarks) == own_envs.NONE
    too_far = landmarks + [own_envs.SPREAD_COVER_RADIUS + 0.01, 0.0]
    assert own_envs.spread_assignment(too_far, landmarks) == own_envs.NONE


def test_spread_env_keeps_its_layout_and_reports_every_agents_position():
    pytest.importorskip("mpe2")
    env = own_envs.make_spread()
    first, infos = env.reset(seed=11)
    again, _ = env.reset(seed=12)  # the runner's seeds are ignored: the same layout every episode
    assert all(np.array_equal(first[a], again[a]) for a in first)
    positions = infos["agent_0"][own_envs.SPREAD_POSITIONS_KEY].reshape(own_envs.SPREAD_AGENTS, 2)
    for i, agent in enumerate(sorted(first)):
        np.testing.assert_allclose(positions[i], first[agent][2:4], atol=1e-6)  # an agent's own (x, y)
    _, _, _, _, infos = env.step({agent: 0 for agent in first})
    assert set(infos) == set(first) and all(own_envs.SPREAD_POSITIONS_KEY in i for i in infos.values())


def test_the_results_table_counts_a_rerun_seed_once_and_reports_success(tmp_path):
    from benchmarks import own_envs_table as T

    def write(root, seed, strategies, counts, method="rbf"):
        directory = tmp_path / root / "maze" / method / "default" / f"seed{seed}"
        directory.mkdir(parents=True)
        policies = [{"counts": c, "history": [{"return": 1.0}, {"return": 1.5}]} for c in counts]
        row = {"task": "maze", "method": method, "settings": "default", "seed": seed, "distinct": len(set(strategies))}
        row.update({"policy_strategies": " ".join(strategies), "delta": -1.0, "alpha": 0.5, "constraints": "active"})
        (directory / T.ROW_FILE).write_text(json.dumps({**row, "policies": policies}))

    write("old", 0, ["a", "a", "a"], [{"a": 4}] * 3)
    write("new", 0, ["a", "b", "c"], [{"a": 4}, {"b": 3, "none": 1}, {"c": 2, "none": 2}])
    write("new", 1, ["a", "b", "b"], [{"a": 4}] * 3)
    rows = T.merge([], T.gather([tmp_path / "old", tmp_path / "new"]), exclude=[])
    assert [(r["seed"], r["source"]) for r in rows] == [(0, "new"), (1, "new")]  # the later root replaces seed 0
    assert rows[0]["success"] == [1.0, 0.75, 0.5] and rows[0]["last_return"] == [1.5, 1.5, 1.5]
    page = T.render(rows)
    assert "| SIPO-RBF | 2 | 2.50 (0.50) | 3 (seed 0) 2 (seed 1) | 0.88 |" in page
    assert T.merge(rows, [], exclude=["new"]) == []
    assert (
        T.merge(rows, [], exclude=["new:ppo"]) == rows and T.merge(rows, [], exclude=[f"new:{rows[0]['method']}"]) == []
    )


def test_the_committed_results_table_is_the_rendering_of_the_committed_rows():
    """docs/results/_generated_own_envs_table.md is generated, never edited: it equals render(data file)."""
    from benchmarks import own_envs_table as T

    repo = own_envs.Path(own_envs.__file__).resolve().parents[1]
    rows = json.loads((repo / T.DEFAULT_DATA).read_text())
    assert rows and (repo / T.DEFAULT_OUT).read_text() == T.render(rows) + "\n"
