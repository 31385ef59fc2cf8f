"""SIPOMultiAgentEnvRunner: RLlib's multi-agent sampling with each episode numpy'ized once, same results."""

import numpy as np
import pytest
from ray.rllib.env.multi_agent_env_runner import MultiAgentEnvRunner
from ray.rllib.env.multi_agent_episode import MultiAgentEpisode
from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

from rllib_sipo.algorithm.env_runner import SIPOMultiAgentEnvRunner, env_runner_class
from tests.algorithm.test_multi_agent import _config as multi_agent_config
from tests.tiny import tiny_config

# Episodes of at most 6 steps: many finish in every sample() call, the case RLlib re-validates.
SHORT_EPISODES = {"max_episode_steps": 6}


def _short_episode_config():
    return multi_agent_config().environment("CooperativeLandmarks", env_config=SHORT_EPISODES)


def _episode_data(episode: MultiAgentEpisode):
    """Everything a learner reads from a multi-agent episode chunk, per agent."""
    data = {"done": (episode.is_terminated, episode.is_truncated), "env_t": (episode.env_t_started, episode.env_t)}
    for agent_id, sa in sorted(episode.agent_episodes.items()):
        data[agent_id] = (
            np.asarray(sa.get_observations()),
            np.asarray(sa.get_actions()),
            np.asarray(sa.get_rewards()),
            [info.get("global_state") for info in sa.get_infos()],
        )
    return data


def _sample(runner_cls, monkeypatch, calls, rounds=3):
    runner = runner_cls(config=_short_episode_config(), worker_index=0, num_workers=0)
    try:
        import torch

        torch.manual_seed(0)
        out = []
        for _ in range(rounds):
            calls.clear()
            episodes = runner.sample(num_timesteps=60, explore=True)
            out.append((episodes, len(calls)))
        return out
    finally:
        runner.stop()


@pytest.fixture
def to_numpy_calls(monkeypatch):
    """Records every MultiAgentEpisode.to_numpy call."""
    calls = []
    original = MultiAgentEpisode.to_numpy

    def counting(self):
        calls.append(self.id_)
        return original(self)

    monkeypatch.setattr(MultiAgentEpisode, "to_numpy", counting)
    return calls


def test_same_episodes_as_rllibs_runner_each_converted_once(ray_session, monkeypatch, to_numpy_calls):
    ours = _sample(SIPOMultiAgentEnvRunner, monkeypatch, to_numpy_calls)
    rllib = _sample(MultiAgentEnvRunner, monkeypatch, to_numpy_calls)
    for (our_episodes, our_calls), (their_episodes, their_calls) in zip(ours, rllib):
        assert len(our_episodes) == len(their_episodes) >= 10  # 60 steps of 6-step episodes: 10 done
        for a, b in zip(our_episodes, their_episodes):
            assert a.is_numpy and b.is_numpy
            data_a, data_b = _episode_data(a), _episode_data(b)
            assert data_a.keys() == data_b.keys()
            for key in data_a:
                for x, y in zip(data_a[key], data_b[key]):
                    np.testing.assert_array_equal(np.asarray(x, dtype=object), np.asarray(y, dtype=object))
        # Ours converts every returned episode once; RLlib's after every step for every finished one.
        assert our_calls == len(our_episodes)
        assert their_calls > 3 * our_calls


def test_sipo_configs_sample_with_it_unless_the_user_chose_a_runner():
    multi = _short_episode_config()
    multi.validate()
    assert multi.env_runner_cls is SIPOMultiAgentEnvRunner
    assert env_runner_class(multi) is SIPOMultiAgentEnvRunner
    single = tiny_config()
    single.validate()
    assert single.env_runner_cls is None and env_runner_class(single) is SingleAgentEnvRunner
    chosen = _short_episode_config().env_runners(env_runner_cls=MultiAgentEnvRunner)
    chosen.validate()
    assert chosen.env_runner_cls is MultiAgentEnvRunner and env_runner_class(chosen) is MultiAgentEnvRunner


def _two_iterations(**env_runners):
    algo = _short_episode_config().env_runners(**env_runners).build_algo()
    try:
        results = [algo.train() for _ in range(2)]
        weights = algo.learner_group._learner.module["shared_policy"].state_dict()
        return results, {k: v.detach().cpu().numpy() for k, v in weights.items()}
    finally:
        algo.stop()


def test_training_is_the_same_with_rllibs_runner(ray_session):
    """Two PPO iterations of the shared-policy config: same returns, losses and module weights, bit for bit."""
    ours, our_weights = _two_iterations()
    theirs, their_weights = _two_iterations(env_runner_cls=MultiAgentEnvRunner)
    for a, b in zip(ours, theirs):
        assert a["env_runners"]["num_episodes"] == b["env_runners"]["num_episodes"] > 10
        assert a["env_runners"]["episode_return_mean"] == b["env_runners"]["episode_return_mean"]
        assert a["learners"]["shared_policy"]["total_loss"] == b["learners"]["shared_policy"]["total_loss"]
    assert our_weights.keys() == their_weights.keys()
    for key in our_weights:
        np.testing.assert_array_equal(our_weights[key], their_weights[key])
