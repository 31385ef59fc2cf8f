"""GlobalStateInfo on PettingZoo envs this package does not ship (mpe2 simple_spread, pettingzoo's pistonball).

Seen failing: with the wrapper writing the state it read before ``step`` (a stale state), the
per-step comparison with ``state()`` fails; with infos replaced instead of extended, the kept-entry
check fails.
"""

import numpy as np
import pytest

from rllib_sipo.envs.global_state import GLOBAL_STATE_KEY, GlobalStateInfo

mpe2 = pytest.importorskip("mpe2")


def _spread():
    from mpe2 import simple_spread_v4

    return simple_spread_v4.parallel_env(N=3, max_cycles=10, continuous_actions=False)


def test_every_agent_gets_the_current_state_after_reset_and_each_step():
    env = GlobalStateInfo(_spread())
    observations, infos = env.reset(seed=3)
    assert set(infos) == set(observations) == set(env.agents)
    for info in infos.values():
        np.testing.assert_array_equal(info[GLOBAL_STATE_KEY], env.state())
        assert info[GLOBAL_STATE_KEY].dtype == np.float32
    rng = np.random.default_rng(0)
    before = infos[env.agents[0]][GLOBAL_STATE_KEY].copy()
    steps = 0
    while env.agents:
        actions = {a: int(rng.integers(env.action_space(a).n)) for a in env.agents}
        observations, _, _, _, infos = env.step(actions)
        steps += 1
        if observations:
            state = env.state()
            for agent in observations:
                np.testing.assert_array_equal(infos[agent][GLOBAL_STATE_KEY], state)
    assert steps == 10
    assert not np.array_equal(before, state)  # agents moved: the state in infos follows the env


def test_env_info_entries_are_kept_and_a_clash_is_refused():
    class Tagged(GlobalStateInfo):
        pass

    inner = _spread()
    original_reset = inner.reset

    def reset(seed=None, options=None):
        obs, infos = original_reset(seed=seed, options=options)
        return obs, {a: {"tag": a} for a in obs}

    inner.reset = reset
    _, infos = GlobalStateInfo(inner).reset(seed=0)
    assert all(info["tag"] == agent and GLOBAL_STATE_KEY in info for agent, info in infos.items())
    with pytest.raises(ValueError, match="already has 'tag'"):
        Tagged(inner, key="tag").reset(seed=0)


def test_sipo_env_runner_episodes_carry_the_global_state(ray_session):
    """Through RLlib's ParallelPettingZooEnv and a SIPO env runner: every agent's recorded infos hold
    ``state()``, which the ``"info:global_state"`` feature spec turns into per-step features."""
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
    from ray.tune.registry import register_env

    from rllib_sipo import SIPOConfig
    from rllib_sipo.diversity.features import FeatureSpec

    register_env("test-mpe2-spread", lambda cfg: ParallelPettingZooEnv(GlobalStateInfo(_spread())))
    config = (
        SIPOConfig()
        .environment("test-mpe2-spread")
        .env_runners(num_env_runners=0)
        .training(
            diversity_features="info:global_state",
            shared_policy="shared",
            train_batch_size_per_learner=60,
            minibatch_size=60,
        )
    )
    algo = config.build_algo()
    try:
        episodes = algo.env_runner.sample(num_timesteps=30, explore=True)
        width = 3 * _spread().observation_space("agent_0").shape[0]  # simple_spread's state(): all observations
        spec = FeatureSpec("info:global_state")
        for episode in episodes:
            per_agent = [
                spec.extract(np.asarray(a.get_observations()), list(a.get_infos()))
                for a in episode.agent_episodes.values()
            ]
            assert all(f.shape == (len(per_agent[0]), width) for f in per_agent)
            for features in per_agent[1:]:
                np.testing.assert_array_equal(features, per_agent[0])  # one global state, every agent
    finally:
        algo.stop()
