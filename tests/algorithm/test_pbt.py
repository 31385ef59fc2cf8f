"""PBT (``pbt_members``, paper Eq. 1): M members in one run, each constrained against the others.

* The mechanism: on real sampled episodes, each member's intrinsic rewards (and so ``D_j``) are the
  RBF novelty of its final states against exactly the other members' final states of the same batch,
  in :func:`peer_members` order (brute-force numpy reference).
* Training: every member's weights change and every member takes its own dual step against each of
  the others; episodes are dealt to all members.
* The pieces: the round-robin mapping, the env wrapper (single- and multi-agent), the settings' rules.
* The driver: one joint trial, one archive per member (each collected from its own member), the budget
  M x the per-policy stop, resume skips, and a num_policies that disagrees with pbt_members is refused.

How these tests were seen to fail: with the mapping instance rebuilt per read (RLlib reads
``policy_mapping_fn`` per episode), every episode went to member 1 and the others had no samples;
scoring a member against its own states instead of the peers' breaks the reference sums.
"""

from __future__ import annotations

import pickle
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.joint_population import (
    SINGLE_AGENT_ID,
    EpisodeMember,
    JointPopulationEnv,
    member_id,
    peer_members,
)
from rllib_sipo.algorithm.settings import SIPOSettingsError, check_settings
from rllib_sipo.archives.format import read_archive
from rllib_sipo.diversity.diagnostics import CONSTRAINT_STATES
from rllib_sipo.population import manifest as M
from rllib_sipo.population.constraints import CONSTRAINT_KEY, EVENT_CONSTRAINT
from rllib_sipo.population.driver import train_population
from rllib_sipo.population.experiment import ExperimentSpecError
from tests.tiny import NAV_ENV_CONFIG, TINY, tiny_config

SIGMA2 = 0.05
PBT = {
    "pbt_members": 3,
    "intrinsic_reward_at": "episode_end",
    "state_stack": 1,
    "feature_normalization": "none",
    "rbf_reward_form": "paper",
    "rbf_sigma2": SIGMA2,
}


def pbt_config(**overrides):
    return tiny_config(**{**PBT, "delta": -1e-6, "multiplier_lr": 1.0, **overrides})


def test_episodes_are_dealt_to_the_members_in_turn():
    mapping = EpisodeMember(3)
    episodes = [SimpleNamespace(id_=f"e{i}") for i in range(7)]
    dealt = [mapping("agent", e) for e in episodes]
    assert dealt == [member_id(k) for k in (1, 2, 3, 1, 2, 3, 1)]
    # Every agent of an episode (and every later chunk, same id) goes to the episode's member.
    assert mapping("other_agent", episodes[1]) == member_id(2)
    assert EpisodeMember(3, only=2)("agent", episodes[0]) == member_id(2)
    assert mapping("agent", None) == member_id(1)  # RLlib's space inference: every member has the env's spaces
    assert pickle.loads(pickle.dumps(mapping)) == mapping
    assert peer_members(2, 4) == [1, 3, 4]


def test_joint_env_wraps_a_single_agent_env_and_passes_a_multi_agent_one_through():
    env = JointPopulationEnv({"_sipo_pbt_env": "Navigation2D", **NAV_ENV_CONFIG})
    observations, infos = env.reset(seed=1)
    assert list(observations) == [SINGLE_AGENT_ID] and observations[SINGLE_AGENT_ID].shape == (2 + 2 * 3,)
    observations, rewards, terminated, truncated, infos = env.step({SINGLE_AGENT_ID: np.zeros(2, np.float32)})
    assert set(terminated) == {SINGLE_AGENT_ID, "__all__"} and set(rewards) == {SINGLE_AGENT_ID}
    multi = JointPopulationEnv({"_sipo_pbt_env": "CooperativeLandmarks", "num_landmarks": 3})
    observations, infos = multi.reset(seed=1)
    assert not multi.single_agent and set(observations) == set(multi.possible_agents) and len(observations) == 2
    with pytest.raises(ValueError, match="_sipo_pbt_env"):
        JointPopulationEnv({})


@pytest.mark.parametrize(
    "values, words",
    [
        ({"pbt_members": 1}, "0 (iterative learning"),
        ({"pbt_members": 3, "archives": ["a.parquet"]}, "each other's archives"),
        ({"pbt_members": 3, "diversity_measure": "ce"}, "state measures"),
        ({"pbt_members": 3, "constraint_mode": "filter", "delta": 1.0, "feature_normalization": "none"}, "GDA"),
        ({"pbt_members": 3, "delta": 1.0}, "feature_bounds"),
        ({"pbt_members": 3, "feature_normalization": "none"}, "delta=None"),
        ({"pbt_members": 3, "feature_normalization": "none", "delta": "auto"}, "'auto'"),
        ({"pbt_members": 3, "feature_normalization": "none", "delta": 1.0, "alpha": "auto"}, "alpha='auto'"),
        ({"pbt_members": 3, "feature_normalization": "none", "delta": 1.0, "shared_policy": "s"}, "every member"),
    ],
)
def test_settings_that_pbt_cannot_honour_are_refused(values, words):
    with pytest.raises(SIPOSettingsError, match="pbt_members") as error:
        check_settings(values)
    assert words in str(error.value) and "Fix:" in str(error.value)


def _final_positions_by_member(episodes):
    by_member = {}
    for episode in episodes:
        (agent,) = episode.agent_episodes
        module = episode.module_for(agent)
        final = np.asarray(episode.agent_episodes[agent].get_observations(-1), dtype=np.float64)[:2]
        by_member.setdefault(module, []).append(final)
    return {k: np.array(v) for k, v in by_member.items()}


def test_each_member_is_scored_against_the_other_members_final_states_of_the_same_batch(ray_session):
    algo = pbt_config().build_algo()
    try:
        episodes = []
        while len(episodes) < 9:
            episodes += [e for e in algo.env_runner.sample(num_episodes=3, explore=True) if e.is_done]
        finals = _final_positions_by_member(episodes)
        assert sorted(finals) == [member_id(k) for k in (1, 2, 3)]  # dealt to every member
        learner = algo.learner_group._learner
        metrics = MetricsLogger()
        batch = learner._learner_connector(
            rl_module=learner.module, batch={}, episodes=episodes, shared_data={}, metrics=metrics
        )
        for k in (1, 2, 3):
            mine = finals[member_id(k)]
            assert batch[member_id(k)][C.INTRINSIC_REWARDS].shape[-1] == 2  # M - 1 constraints
            for j, peer in enumerate(peer_members(k, 3), start=1):
                other = finals[member_id(peer)]
                squared = ((mine[:, None, :] - other[None, :, :]) ** 2).sum(-1)
                expected = -np.exp(-squared / (2 * SIGMA2)).mean(axis=1)  # Eq. 7, paper form, H = 1
                logged = metrics.peek((member_id(k), C.per_archive_key(C.DIVERSITY_SUM, j)))
                assert logged == pytest.approx(expected.sum(), rel=1e-4, abs=1e-6), (k, j)
            assert metrics.peek((member_id(k), C.NUM_COMPLETE_EPISODES)) == len(mine)
    finally:
        algo.stop()


def test_training_updates_every_member_and_steps_each_members_multipliers(ray_session):
    algo = pbt_config(multiplier_init=0.0).build_algo()
    try:
        module_ids = [member_id(k) for k in (1, 2, 3)]
        before = {mid: [p.detach().clone() for p in algo.get_module(mid).parameters()] for mid in module_ids}
        for _ in range(2):
            result = algo.train()
        for mid in module_ids:
            after = list(algo.get_module(mid).parameters())
            assert any(not torch.equal(a, b) for a, b in zip(before[mid], after)), mid
            sipo = result[C.RESULTS_KEY][mid]
            # delta above every reachable paper-form D (< 0): each member's constraint against each other
            # member is violated, so each multiplier rose from multiplier_init 0 by its own dual step.
            for j in (1, 2):
                assert sipo[C.per_archive_key(C.LAMBDA, j)] > 0, (mid, j)
                assert sipo[C.per_archive_key(C.DIVERSITY, j)] < 0, (mid, j)
        steps = result["env_runners"]["num_module_steps_sampled"]
        assert set(module_ids) <= set(steps) and all(steps[mid] > 0 for mid in module_ids)
        assert algo.config.train_batch_size_per_learner == 3 * 200  # each member ~ the user's batch
    finally:
        algo.stop()


def test_population_driver_trains_one_joint_trial_and_archives_each_member(tmp_path, ray_session):
    config = {**TINY, **{k: v for k, v in PBT.items() if k != "rbf_sigma2"}, "pbt_members": 2}
    stop = {"num_env_steps_sampled_lifetime": 200}
    result = train_population(config, 2, str(tmp_path / "run"), stop, archive_episodes=3, progress_output=False)
    records = result.manifest[M.POLICIES]
    assert [r[M.MEMBER] for r in records] == [member_id(1), member_id(2)]
    assert records[0][M.CHECKPOINT_PATH] == records[1][M.CHECKPOINT_PATH]  # one joint trial
    assert records[0][M.STOP] == {"num_env_steps_sampled_lifetime": 400}  # M x the per-policy budget
    assert records[0][M.JOINT_ENV_STEPS] >= 400 and records[0][M.ENV_STEPS] == records[0][M.JOINT_ENV_STEPS] / 2
    archives = [read_archive(str(tmp_path / "run" / r[M.ARCHIVE_PATH])) for r in records]
    assert [a.metadata.policy_index for a in archives] == [1, 2]
    assert all(a.metadata.env_id == "Navigation2D" for a in archives)
    # Each member's own policy dict key 'lambda_j' = its multipliers against the other member only.
    assert all(list(r[M.LAMBDA]) == ["1"] for r in records)
    # Every member's constraint (policy 1's too) is diagnosed from its own module's results.
    assert all(set(r[CONSTRAINT_KEY]) == {"1"} and r[CONSTRAINT_KEY]["1"] in CONSTRAINT_STATES for r in records)
    for index in (1, 2):
        events = [e for e in result.manifest[M.POLICIES][index - 1][M.EVENTS] if e[M.EVENT_NAME] == EVENT_CONSTRAINT]
        assert len(events) == 1 and "constraint 1" in events[0][M.EVENT_DETAIL]
    again = train_population(config, 2, str(tmp_path / "run"), stop, archive_episodes=3, progress_output=False)
    assert [r[M.ARCHIVE_CHECKSUM] for r in again.manifest[M.POLICIES]] == [r[M.ARCHIVE_CHECKSUM] for r in records]
    with pytest.raises(ExperimentSpecError, match="num_policies"):
        train_population(config, 3, str(tmp_path / "other"), stop, progress_output=False)


def test_the_vector_entry_point_is_refused_with_pbt():
    config = pbt_config().env_runners(gym_env_vectorize_mode="vector_entry_point")
    with pytest.raises(ValueError, match="gym_env_vectorize_mode"):
        config.validate()
