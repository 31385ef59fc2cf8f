"""The filter ablation and DIPG in real SIPO runs: each one's mechanism acts, and each trains a population.

* filter (Sec. 6.3, Table 5): on a constructed batch (real sampled episodes whose final positions are
  set on or far from the archive's), exactly the episodes below delta lose their task reward in the
  env head's GAE and the others keep it; training takes no dual step.
* DIPG (App. D.3): the multipliers become the one-hot choice of the archive with the smallest MMD, with
  two archives at different distances from the batch, in either order; ``mmd2_j`` is reported.
* Both train a 2-policy population through ``train_population``.

How these tests were seen to fail: with MultiHeadGAE ignoring ``TASK_REWARD_MASK`` the filtered
episodes' env-head targets equal the unmasked ones; with the dual step still taken under the filter
``lambda_1`` moves off ``multiplier_init``; with ``argmax`` instead of ``argmin`` of the MMD the far
archive is chosen; with the witness reward's sign flipped the reward against the far archive is no longer the larger.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.utils.postprocessing.value_predictions import compute_value_targets

from rllib_sipo.algorithm import constants as C
from rllib_sipo.population import manifest as M
from rllib_sipo.population.driver import train_population
from tests.position_archives import write_position_archive
from tests.tiny import POSITION_FEATURES, TINY, tiny_config

#: Final-state scoring of the agent's raw position (the navigation tuned examples' setup).
FINAL_POSITION = {
    "intrinsic_reward_at": "episode_end",
    "state_stack": 1,
    "feature_normalization": "none",
    "diversity_features": list(POSITION_FEATURES),
}
NEAR, FAR = np.array([0.5, 0.5]), np.array([-0.5, -0.5])


def position_archive(path, final_positions, policy_index=1) -> str:
    """An archive of 2-state episodes (start at the origin) ending at ``final_positions``."""
    return write_position_archive(path, final_positions, policy_index=policy_index)


def episodes_ending_at(algo, finals, reward=1.0):
    """Complete episodes sampled by the algorithm's local env runner, each ending at ``finals[i]`` with
    ``reward`` on every step (so every step carries a task reward the filter may remove)."""
    episodes = []
    while len(episodes) < len(finals):
        episodes += [e for e in algo.env_runner.sample(num_episodes=1, explore=True) if e.is_done]
    episodes = episodes[: len(finals)]
    for episode, final in zip(episodes, finals):
        observation = np.array(episode.get_observations(-1), dtype=np.float32)
        observation[:2] = final
        episode.set_observations(new_data=observation, at_indices=-1)
        episode.set_rewards(new_data=np.full(len(episode), reward, dtype=np.float32))
    return episodes


def run_learner_connector(algo, episodes):
    learner = algo.learner_group._learner
    batch = learner._learner_connector(
        rl_module=learner.module, batch={}, episodes=episodes, shared_data={}, metrics=learner.metrics
    )
    return learner, batch[DEFAULT_MODULE_ID]


def test_filter_removes_the_task_reward_of_exactly_the_episodes_below_delta(tmp_path):
    archive = position_archive(tmp_path / "archive_1.parquet", [NEAR] * 4)
    # Paper-form RBF (Eq. 7): D = -mean K(s_T, archive) = -1 on the archive, ~0 far from it; delta between.
    config = tiny_config(
        archives=[archive],
        delta=-0.5,
        rbf_reward_form="paper",
        rbf_sigma2=0.05,
        constraint_mode="filter",
        filter_intrinsic="every",
        multiplier_init=1.0,
        **FINAL_POSITION,
    )
    algo = config.build_algo()
    try:
        finals = [NEAR, FAR, NEAR + 0.01, FAR]
        expected_novel = [False, True, False, True]
        episodes = episodes_ending_at(algo, finals)
        lengths = [len(e) + 1 for e in episodes]  # + the artificial step (the pipeline adds it in place)
        learner, batch = run_learner_connector(algo, episodes)
        mask = batch[C.TASK_REWARD_MASK].cpu().numpy()
        starts = np.cumsum([0, *lengths[:-1]])
        for start, length, novel in zip(starts, lengths, expected_novel):
            np.testing.assert_array_equal(mask[start : start + length - 1], float(novel))
            assert mask[start + length - 1] == 0.0  # the artificial step
        # The env head's GAE ran on the masked reward: its targets are those of rewards * mask (the
        # filtered episodes' targets are pure bootstrapped values), while the batch keeps the raw rewards.
        rewards = batch[Columns.REWARDS].cpu().numpy()
        assert rewards[mask == 1].min() == 1.0 and (rewards[[s for s in starts]] == 1.0).all()
        module = learner.module[DEFAULT_MODULE_ID].unwrapped()
        with torch.no_grad():
            values = module.compute_multi_head_values(batch).cpu().numpy()
        terminateds = batch[Columns.TERMINATEDS].cpu().numpy().astype(np.float32)
        truncateds = batch[Columns.TRUNCATEDS].cpu().numpy().astype(np.float32)

        def env_targets(task_rewards):
            return compute_value_targets(
                values[:, 0], task_rewards, terminateds, truncateds, gamma=config.gamma, lambda_=config.lambda_
            )

        targets = batch[C.MULTI_HEAD_VALUE_TARGETS][:, 0].cpu().numpy()
        np.testing.assert_allclose(targets, env_targets(rewards * mask), rtol=1e-5, atol=1e-5)
        filtered_rows = np.concatenate(
            [np.arange(s, s + n - 1) for s, n, v in zip(starts, lengths, expected_novel) if not v]
        )
        assert np.abs(targets[filtered_rows] - env_targets(rewards)[filtered_rows]).max() > 0.1
        # The counts behind accepted_fraction and novel_fraction_1: 4 judged, 2 accepted (novel against archive 1).
        peek = learner.metrics.peek
        assert peek((DEFAULT_MODULE_ID, C.NUM_JUDGED_TRAJECTORIES)) == 4
        assert peek((DEFAULT_MODULE_ID, C.NUM_ACCEPTED_TRAJECTORIES)) == 2
        assert peek((DEFAULT_MODULE_ID, C.per_archive_key(C.NUM_NOVEL_TRAJECTORIES, 1))) == 2
    finally:
        algo.stop()


def test_filter_takes_no_dual_step_and_reports_the_accepted_fraction(tmp_path):
    """delta far above any D: under GDA lambda_1 would climb by multiplier_lr * (delta - D) every iteration."""
    archive = position_archive(tmp_path / "archive_1.parquet", [NEAR] * 4)
    algo = tiny_config(
        archives=[archive],
        delta=100.0,
        constraint_mode="filter",
        multiplier_init=0.3,
        multiplier_lr=1.0,
        multiplier_max=10.0,
        **FINAL_POSITION,
    ).build_algo()
    try:
        for _ in range(2):
            sipo = algo.train()["sipo"]
            assert sipo["lambda_1"] == pytest.approx(0.3) and sipo["dual_update_skipped"] == 1.0
            # Every ended episode is below delta = 100: no judged episode keeps its task reward.
            assert sipo["accepted_fraction"] == 0.0 and sipo["novel_fraction_1"] == 0.0
    finally:
        algo.stop()


@pytest.mark.parametrize("near_first", [True, False])
def test_dipg_acts_against_the_closest_archive(tmp_path, near_first):
    near = position_archive(tmp_path / "near.parquet", [NEAR] * 4, policy_index=1)
    far = position_archive(tmp_path / "far.parquet", [FAR] * 4, policy_index=2)
    archives = [near, far] if near_first else [far, near]
    config = tiny_config(archives=archives, diversity_measure="mmd", alpha=0.1, rbf_sigma2=0.05, **FINAL_POSITION)
    algo = config.build_algo()
    try:
        # The batch ends next to the near archive: its MMD is the smaller one.
        episodes = episodes_ending_at(algo, [NEAR + 0.05, NEAR - 0.05, NEAR + [0.05, -0.05]])
        learner, batch = run_learner_connector(algo, episodes)
        module = learner.module[DEFAULT_MODULE_ID].unwrapped()
        expected = [1.0, 0.0] if near_first else [0.0, 1.0]
        np.testing.assert_array_equal(module.lambdas.cpu().numpy(), expected)
        # The witness reward at the final states: 2 (mu_P - mu_Q) is larger against the far archive.
        rewards = batch[C.INTRINSIC_REWARDS].cpu().numpy()
        scored = rewards[np.abs(rewards).sum(1) > 0]
        near_column = 0 if near_first else 1
        assert len(scored) == 3 and (scored[:, 1 - near_column] > scored[:, near_column]).all()
        result = algo.train()["sipo"]
        assert result["dual_update_skipped"] == 1.0 and np.isnan(result["constraint_satisfied_1"])
        assert result["mmd2_1"] >= 0 and result["mmd2_2"] >= 0
        assert result["closest_fraction_1"] + result["closest_fraction_2"] == pytest.approx(1.0)
        assert sorted([result["lambda_1"], result["lambda_2"]]) == [0.0, 1.0]
    finally:
        algo.stop()


@pytest.mark.slow
@pytest.mark.parametrize(
    "option",
    [
        {"constraint_mode": "filter", "filter_intrinsic": "every", "multiplier_init": 1.0},
        {"diversity_measure": "mmd", "alpha": 0.1, "delta": None},
    ],
    ids=["filter", "dipg"],
)
def test_each_option_trains_a_two_policy_population(ray_session, tmp_path, option):
    result = train_population(
        {**TINY, **option},
        2,
        str(tmp_path / "run"),
        {"num_env_steps_sampled_lifetime": 400},
        archive_episodes=4,
        progress_output=False,
    )
    first, second = result.policies
    assert first[M.STATUS] == second[M.STATUS] == M.STATUS_FINISHED
    sipo = second[M.SIPO_FINAL]
    assert sipo["num_archives"] == 1 and sipo["dual_update_skipped"] == 1.0
    if option.get("constraint_mode") == "filter":
        assert sipo["lambda_1"] == pytest.approx(1.0) and 0.0 <= sipo["novel_fraction_1"] <= 1.0
    else:
        assert sipo["lambda_1"] == 1.0 and sipo["mmd2_1"] >= 0.0 and sipo["closest_fraction_1"] == 1.0
