"""Tests of the optional GRF adapter ``rllib_sipo.envs.football`` (paper App. C.2).

The tests that need gfootball take the ``gfootball`` fixture, which skips them when the package is
absent (``pytest.importorskip``); the missing-package error and the argument checks run always.
"""

import math
import os
import sys

import numpy as np
import pytest

from rllib_sipo.envs.football import INSTALL_HINT, SCENARIOS, Football

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
THREE_V_ONE = "academy_3_vs_1_with_keeper"
RIGHT, SHOT = 5, 12  # gfootball's default action set


@pytest.fixture
def gfootball():
    return pytest.importorskip("gfootball")


def run_episode(env, seed, policy):
    """Steps ``env`` from ``reset(seed)`` to the episode's end; returns the per-step records."""
    observations, infos = env.reset(seed=seed)
    records = [(observations, None, None, None, infos)]
    step = 0
    while env.agents:
        actions = {agent: policy(step, agent) for agent in env.agents}
        records.append(env.step(actions))
        step += 1
    return records


# --- Always: the missing-package error and argument checks. -----------------------------------------


def test_missing_gfootball_raises_import_error_with_the_install_command(monkeypatch):
    # ``None`` in sys.modules makes Python's import machinery refuse the import, as if it were absent.
    for name in ("gfootball", "gfootball.env", "gfootball.env.wrappers"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(ImportError) as raised:
        Football()
    message = str(raised.value)
    assert "'gfootball'" in message and INSTALL_HINT in message
    assert 'pip install --no-build-isolation gfootball==2.10.2 "gym==0.25.2" six' in message
    assert "docs/football.md" in message

    from rllib_sipo.envs.registration import _make_football

    with pytest.raises(ImportError, match="gfootball"):
        _make_football({"scenario": THREE_V_ONE})


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"scenario": "11_vs_11_stochastic"}, "scenario='11_vs_11_stochastic' is invalid: it must be one of"),
        ({"rewards": "checkpoints"}, "rewards='checkpoints' is invalid: it must be one of"),
        ({"num_agents": 5}, "num_agents=5 is invalid for scenario 'academy_3_vs_1_with_keeper': its left team has 4"),
        ({"num_agents": 0}, "num_agents=0 is invalid: it must be an integer >= 1"),
    ],
)
def test_invalid_arguments_raise_clear_errors_before_importing_gfootball(kwargs, message, monkeypatch):
    monkeypatch.setitem(sys.modules, "gfootball", None)  # the check must not need the package
    with pytest.raises(ValueError, match=message):
        Football(**kwargs)


def test_scenarios_use_mappo_player_counts():
    counts = {level: s.num_agents for level, s in SCENARIOS.items()}
    assert counts == {THREE_V_ONE: 3, "academy_counterattack_easy": 4, "academy_corner": 10}


# --- With gfootball: the env itself. -------------------------------------------------------------------


def random_policy(seed):
    rng = np.random.default_rng(seed)
    return lambda step, agent: int(rng.integers(19))


def expected_simple115v2(raw, agent_index, num_agents):
    """simple115v2 plus the agent id, written out block by block from gfootball's raw observation."""

    def padded(name):  # 11 (x, y) pairs per team; absent players are -1
        values = [float(v) for player in raw[name] for v in player]
        return values + [-1.0] * (22 - len(values))

    owner = [0.0] * 3
    owner[raw["ball_owned_team"] + 1] = 1.0  # none, left, right
    active = [0.0] * 11
    active[raw["active"]] = 1.0
    mode = [0.0] * 7
    mode[raw["game_mode"]] = 1.0
    agent_id = [0.0] * num_agents
    agent_id[agent_index] = 1.0
    return np.array(
        padded("left_team")
        + padded("left_team_direction")
        + padded("right_team")
        + padded("right_team_direction")
        + list(raw["ball"])
        + list(raw["ball_direction"])
        + owner
        + active
        + mode
        + agent_id,
        dtype=np.float32,
    )


def expected_global_state(raw):
    """Outfield left players' (x, y), then their (dx, dy), then the ball's (x, y, z) and (dx, dy, dz)."""
    attackers = [i for i, role in enumerate(raw["left_team_roles"]) if role != 0]  # 0 = goalkeeper
    positions = [float(v) for i in attackers for v in raw["left_team"][i]]
    velocities = [float(v) for i in attackers for v in raw["left_team_direction"][i]]
    return np.array(positions + velocities + list(raw["ball"]) + list(raw["ball_direction"]), dtype=np.float32)


def test_passes_pettingzoo_parallel_api_test(gfootball):
    from pettingzoo.test import parallel_api_test

    parallel_api_test(Football(), num_cycles=500)  # random play ends every 3v1 episode well before 500
    parallel_api_test(Football(scenario="academy_corner"), num_cycles=60)


@pytest.mark.parametrize(
    "scenario, agents, attackers",
    [
        (THREE_V_ONE, 3, (1, 2, 3)),
        ("academy_counterattack_easy", 4, tuple(range(1, 11))),
        ("academy_corner", 10, tuple(range(1, 11))),
    ],
)
def test_spaces_agents_and_attackers_per_scenario(gfootball, scenario, agents, attackers):
    env = Football(scenario=scenario)
    assert env.possible_agents == [f"agent_{k}" for k in range(agents)]
    assert env.attacker_indices == attackers
    observations, infos = env.reset(seed=0)
    assert sorted(observations) == sorted(infos) == env.possible_agents
    for agent in env.possible_agents:
        space = env.observation_space(agent)
        assert space is env.observation_space(agent) and env.action_space(agent) is env.action_space(agent)
        assert space.shape == (115 + agents,) and space.dtype == np.float32
        assert env.action_space(agent).n == 19
        assert space.contains(observations[agent])
    assert env.state_space.shape == (4 * len(attackers) + 6,)
    assert env.state_space.contains(env.state())


def test_observation_and_global_state_layout_match_the_raw_observation(gfootball):
    for scenario in (THREE_V_ONE, "academy_counterattack_easy"):
        env = Football(scenario=scenario)
        records = run_episode(env, seed=3, policy=random_policy(3))
        assert len(records) > 5
        env.reset(seed=3)  # replay the same episode, checking every step against the raw observation
        policy = random_policy(3)
        for step in range(len(records) - 1):
            raw = env.raw_observation
            observations = records[step][0]
            infos = records[step][4]
            for k, agent in enumerate(env.possible_agents):
                np.testing.assert_allclose(
                    observations[agent], expected_simple115v2(raw[k], k, env.team_size), atol=1e-6
                )
                np.testing.assert_allclose(infos[agent]["global_state"], expected_global_state(raw[k]), atol=1e-6)
                assert infos[agent]["global_state"].dtype == np.float32
                assert infos[agent]["active_player"] == raw[k]["active"]
            np.testing.assert_array_equal(env.state(), infos["agent_0"]["global_state"])
            env.step({agent: policy(step, agent) for agent in env.agents})


def test_info_global_states_are_separate_copies(gfootball):
    env = Football()
    _, infos = env.reset(seed=0)
    expected = env.state()
    infos["agent_0"]["global_state"][:] = 9.0
    np.testing.assert_array_equal(infos["agent_1"]["global_state"], expected)
    np.testing.assert_array_equal(env.state(), expected)


def test_matches_gfootballs_own_simple115v2_env_with_summed_rewards(gfootball):
    import gfootball.env as football_env

    ours = Football()
    reference = football_env.create_environment(
        env_name=THREE_V_ONE,
        representation="simple115v2",
        rewards="scoring,checkpoints",
        number_of_left_players_agent_controls=3,
        number_of_right_players_agent_controls=0,
    )
    rng = np.random.default_rng(0)
    nonzero_rewards = 0
    for seed in range(3):
        observations, _ = ours.reset(seed=seed)
        config = reference.unwrapped._config  # the same engine seed, the way Football passes it
        config["game_engine_random_seed"] = ours.engine_seed
        config["reverse_team_processing"] = bool(ours.engine_seed % 2)
        expected = reference.reset()
        done = False
        while not done:
            np.testing.assert_allclose(
                np.stack([observations[a][:115] for a in ours.possible_agents]), expected, atol=1e-6
            )
            actions = rng.integers(19, size=3)
            observations, rewards, terminations, truncations, infos = ours.step(
                {agent: actions[k] for k, agent in enumerate(ours.possible_agents)}
            )
            expected, player_rewards, done, _ = reference.step(actions.tolist())
            assert list(rewards.values()) == pytest.approx([float(np.sum(player_rewards))] * 3)
            assert [infos[a]["player_reward"] for a in ours.possible_agents] == pytest.approx(player_rewards.tolist())
            assert all(terminations[a] or truncations[a] for a in rewards) == done
            nonzero_rewards += bool(np.any(player_rewards))
    assert nonzero_rewards > 0  # the checkpoint rewards were exercised
    reference.close()


def test_same_seed_replays_the_episode_and_another_seed_does_not(gfootball):
    first, second = Football(), Football()

    def observations(env, seed):
        return np.stack([np.stack(list(r[0].values())) for r in run_episode(env, seed, random_policy(7))])

    a, b, c = observations(first, 5), observations(second, 5), observations(first, 6)
    assert a.shape == b.shape and np.array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)
    # reset() without a seed continues the seeded sequence of engine seeds.
    first.reset(seed=5)
    second.reset(seed=5)
    first.reset()
    second.reset()
    assert first.engine_seed == second.engine_seed


def test_a_goal_pays_every_agent_the_team_sum_of_scoring_and_remaining_checkpoints(gfootball):
    # Scripted attack: everyone runs right for 10 steps, then shoots; replayed over engine seeds until
    # one scores. gfootball pays 1 + 0.1 x (10 - checkpoints this agent collected earlier) per agent.
    env = Football()
    for seed in range(200):
        env.reset(seed=seed)
        collected = dict.fromkeys(env.possible_agents, 0.0)
        step = 0
        while env.agents:
            _, rewards, terminations, _, infos = env.step({a: RIGHT if step < 10 else SHOT for a in env.agents})
            step += 1
            team = sum(infos[a]["player_reward"] for a in env.possible_agents)
            assert list(rewards.values()) == pytest.approx([team] * len(rewards))
            if infos["agent_0"]["score_reward"] == 1.0:
                for agent in env.possible_agents:
                    remaining = 10 - round(collected[agent] / 0.1)
                    assert infos[agent]["player_reward"] == pytest.approx(1.0 + 0.1 * remaining)
                    assert infos[agent]["score_reward"] == 1.0
                assert all(terminations.values()) and env.agents == []
                return
            for agent in env.possible_agents:
                collected[agent] += infos[agent]["player_reward"]
    pytest.fail("the scripted attack scored in none of 200 engine seeds")


def test_time_limit_truncates_and_other_endings_terminate(gfootball):
    env = Football()
    endings = set()
    for seed in range(6):  # idle play: the defender wins the ball (termination) or time runs out
        records = run_episode(env, seed, lambda step, agent: 0)
        _, _, terminations, truncations, _ = records[-1]
        steps_left = env.raw_observation[0]["steps_left"]
        assert set(terminations.values()) == {steps_left > 0}
        assert set(truncations.values()) == {steps_left == 0}
        endings.add("truncated" if steps_left == 0 else "terminated")
        if steps_left == 0:
            assert len(records) - 1 == 401  # game_duration 400: the engine counts 401 steps
    assert endings == {"truncated", "terminated"}
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({})


def test_step_needs_an_action_for_every_live_agent(gfootball):
    env = Football()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"no entry for live agent\(s\) \['agent_2'\]"):
        env.step({"agent_0": 0, "agent_1": 0})


def test_num_agents_can_include_the_goalkeeper_but_not_exceed_the_team(gfootball):
    env = Football(num_agents=4)  # 3v1's left team: goalkeeper + 3 attackers
    _, infos = env.reset(seed=0)
    assert sorted(info["active_player"] for info in infos.values()) == [0, 1, 2, 3]
    assert env.attacker_indices == (1, 2, 3)  # the features stay the attackers'


def test_registered_rllib_creator_wraps_the_env_with_its_config(gfootball):
    from rllib_sipo.envs.registration import _make_football

    env = _make_football({"scenario": "academy_counterattack_easy"})
    observations, infos = env.reset(seed=0)
    assert set(observations) == {f"agent_{k}" for k in range(4)}
    assert infos["agent_3"]["global_state"].shape == (46,)
    observations, rewards, terminateds, truncateds, infos = env.step({a: 0 for a in observations})
    assert "__all__" in terminateds and set(rewards) == set(observations)


# --- With gfootball: a short SIPO run with the tuned examples' settings. ---------------------------------


def tuned_example_config(name, **training):
    """The tuned example's config (GRU model, shared policy, global-state features), at a tiny budget."""
    from rllib_sipo.population.experiment import build_sipo_config, load_experiment_file

    spec = load_experiment_file(os.path.join(REPO, "tuned_examples", name))
    config = build_sipo_config(spec.config).env_runners(num_env_runners=0).debugging(seed=3)
    return config.training(train_batch_size_per_learner=400, minibatch_size=200, num_epochs=1, **training)


@pytest.mark.parametrize("example", ["football_3v1_wd.yaml", "football_3v1_rbf.yaml"])
def test_sipo_trains_the_shared_policy_against_two_global_state_archives(gfootball, ray_session, tmp_path, example):
    from rllib_sipo.algorithm.collect import collect_archive
    from rllib_sipo.archives.format import read_archive

    first = tuned_example_config(example).build_algo()
    try:
        assert first.train()["env_runners"]["num_env_steps_sampled"] >= 400
        paths = [str(tmp_path / f"archive_{i}.parquet") for i in (1, 2)]
        for i, path in enumerate(paths, start=1):
            collect_archive(first, path, num_episodes=2, policy_index=i)
    finally:
        first.stop()
    archive = read_archive(paths[0])
    assert archive.metadata.feature_dim == 18 and archive.metadata.stacked_dim == 72  # 3 attackers + ball, x4
    assert set(archive.table.column("agent_id").to_pylist()) == {"agent_0", "agent_1", "agent_2"}
    # The newest state of every stacked row is the global state, read back from the stored observation.
    observations = np.stack(archive.table.column("observation").to_pylist())
    from_observation = np.concatenate(
        [observations[:, 2:8], observations[:, 24:30], observations[:, 88:94]], axis=1
    )  # players 1-3, ball
    np.testing.assert_allclose(archive.features[:, -18:], from_observation, atol=1e-6)

    algo = tuned_example_config(
        example, archives=paths, delta=1e6, multiplier_init=0.1, multiplier_lr=1e-7
    ).build_algo()
    try:
        results = [algo.train() for _ in range(2)]
        sipo = results[-1]["sipo"]
        assert sipo["num_archives"] == 2
        for j in (1, 2):
            assert math.isfinite(sipo[f"diversity_{j}"]) and sipo[f"diversity_{j}"] < 1e6
            assert sipo[f"lambda_{j}"] > results[0]["sipo"][f"lambda_{j}"] > 0.1  # violated -> up
        assert "shared" in results[-1]["learners"]
        module = algo.get_module("shared")
        assert "GRU" in type(module.encoder.actor_encoder).__name__.upper()  # App. D.2's GRU of 64
    finally:
        algo.stop()
