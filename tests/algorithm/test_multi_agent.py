"""Multi-agent SIPO (paper Sec. 5.2): one shared, agent-ID-conditioned policy for all agents,
diversity features = the global state of all agents, read from the env's infos."""

import math

from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
from ray.rllib.core.rl_module.rl_module import RLModuleSpec

from rllib_sipo import SIPOConfig
from rllib_sipo.algorithm.collect import collect_archive
from rllib_sipo.archives.format import read_archive
from tests.tiny import tiny_config

SHARED = "shared_policy"


def _config(**training):
    return (
        tiny_config(
            env="CooperativeLandmarks",
            env_config={"max_episode_steps": 30},
            seed=11,
            diversity_features="info:global_state",
            state_stack=2,
            **training,
        )
        .multi_agent(policies={SHARED}, policy_mapping_fn=lambda agent_id, episode, **kw: SHARED)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={SHARED: RLModuleSpec()}))
    )


def test_shared_policy_trains_against_two_global_state_archives(ray_session, tmp_path):
    first = _config().build_algo()
    try:
        first.train()
        paths = [str(tmp_path / f"archive_{i}.parquet") for i in (1, 2)]
        for i, path in enumerate(paths, start=1):
            collect_archive(first, path, num_episodes=3, policy_index=i)
    finally:
        first.stop()
    archive = read_archive(paths[0])
    assert archive.metadata.feature_dim == 4  # (x, y) of both agents
    assert set(archive.table.column("agent_id").to_pylist()) == {"agent_0", "agent_1"}

    algo = _config(delta=1e6, archives=paths, multiplier_lr=1e-7, multiplier_init=0.1).build_algo()
    try:
        results = [algo.train() for _ in range(2)]
        sipo = results[-1]["sipo"]
        assert sipo["num_archives"] == 2
        for j in (1, 2):
            assert math.isfinite(sipo[f"diversity_{j}"]) and sipo[f"diversity_{j}"] > 0
            assert sipo[f"lambda_{j}"] > results[0]["sipo"][f"lambda_{j}"] > 0.1  # violated -> up
        assert SHARED in results[-1]["learners"]
    finally:
        algo.stop()


def test_shared_policy_setting_alone_maps_every_agent_and_keeps_stacking_lookback(ray_session):
    """``shared_policy`` with no multi_agent()/rl_module() call: the env runner maps both agents to
    that module, the learner holds only it, and later episode chunks carry state_stack - 1 = 3
    lookback states (the default state_stack=4, with no user action). Fails if either derived
    setting is not read by RLlib (e.g. agents land on "default_policy", or lookback 1)."""
    config = (
        SIPOConfig()
        .environment("CooperativeLandmarks", env_config={"max_episode_steps": 30})
        .env_runners(num_env_runners=0, rollout_fragment_length=25)
        .training(train_batch_size_per_learner=50, minibatch_size=50, num_epochs=1, shared_policy="shared")
    )
    algo = config.build_algo()
    try:
        assert set(algo.learner_group._learner.module.keys()) == {"shared"}
        algo.env_runner.sample(num_timesteps=25, explore=True)  # ends mid-episode (30 steps)
        episodes = algo.env_runner.sample(num_timesteps=25, explore=True)
        continued = [e for e in episodes if e.env_t_started > 0]
        assert continued, "expected the second sample to continue an episode"
        for episode in continued:
            assert set(episode.module_for(aid) for aid in episode.agent_ids) == {"shared"}
            for agent_episode in episode.agent_episodes.values():
                assert agent_episode.observations.lookback == 3
    finally:
        algo.stop()
