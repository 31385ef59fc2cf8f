"""The action-based measure (diversity_measure="ce": the CE ablation, RSPO) and reward switching
(constraint_mode="filter") in the learner pipeline, against brute-force recomputations.

How these tests were seen to fail: scoring a_{t+1} instead of a_t (the CE rewards shift by one row),
the current module instead of the archived one (rewards = -log pi_i), the Gaussian log-density
without the log-std term, the switch with ``>`` for ``>=`` or ``any`` for ``all`` (the constructed
case), and MultiHeadGAE ignoring the task-reward mask (the env value targets then equal the unmasked
ones).
"""

import copy
import math

import numpy as np
import pytest
import torch
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.utils.postprocessing.value_predictions import compute_value_targets

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.settings import SIPOSettingsError, check_settings
from rllib_sipo.diversity.reward_switching import reward_switch, trajectory_novelty
from tests.tiny import tiny_config

GRID = {"env": "GridWorld", "env_config": {"size": 4}}


def _archived_policies(directory, **env):
    """Two checkpoints (after 1 and 2 tiny iterations), their archives, and frozen copies of their modules."""
    from rllib_sipo.algorithm.collect import collect_archive

    algo = tiny_config(**env).build_algo()
    try:
        checkpoints, archives, modules = [], [], []
        for i in (1, 2):
            algo.train()
            checkpoints.append(algo.save_to_path(str(directory / f"checkpoint_{i}")))
            archives.append(str(directory / f"archive_{i}.parquet"))
            collect_archive(algo, archives[-1], num_episodes=2, policy_index=i, explore=True)
            modules.append(copy.deepcopy(algo.get_module()).eval())
        return checkpoints, archives, modules
    finally:
        algo.stop()


@pytest.fixture(scope="module")
def nav_policies(tmp_path_factory, ray_session):
    return _archived_policies(tmp_path_factory.mktemp("nav_policies"))


@pytest.fixture(scope="module")
def grid_policies(tmp_path_factory, ray_session):
    return _archived_policies(tmp_path_factory.mktemp("grid_policies"), **GRID)


def _pipeline(algo, episodes):
    learner = algo.learner_group._learner
    batch = learner._learner_connector(
        rl_module=learner.module, batch={}, episodes=copy.deepcopy(episodes), shared_data={}, metrics=learner.metrics
    )[DEFAULT_MODULE_ID]
    return batch, learner.module[DEFAULT_MODULE_ID].unwrapped()


def _brute_force_novelty(module, obs, actions, form="nll"):
    """-log pi(a|s) by hand: log-softmax for discrete actions, the diagonal Gaussian density for Box
    actions (logits = [mean, log_std]); form "rspo": ||a - mean||^2 / 2 for Box actions."""
    with torch.no_grad():
        logits = module.forward_inference({Columns.OBS: torch.as_tensor(obs)})[Columns.ACTION_DIST_INPUTS]
    logits = logits.numpy().astype(np.float64)
    if actions.dtype.kind in "iu":
        shifted = logits - logits.max(axis=1, keepdims=True)
        log_softmax = shifted - np.log(np.exp(shifted).sum(axis=1, keepdims=True))
        return -log_softmax[np.arange(len(actions)), actions]
    mean, log_std = np.split(logits, 2, axis=1)
    if form == "rspo":
        return 0.5 * ((actions - mean) ** 2).sum(axis=1)
    z = (actions - mean) / np.exp(log_std)
    return (0.5 * z**2 + log_std + 0.5 * np.log(2 * np.pi)).sum(axis=1)


def _expected_rows(episodes, modules, form="nll"):
    rows = []
    for episode in episodes:
        obs = np.asarray(episode.get_observations(slice(0, len(episode))))
        actions = np.asarray(episode.get_actions())
        rows.append(np.stack([_brute_force_novelty(m, obs, actions, form) for m in modules], axis=1))
    return rows


@pytest.mark.parametrize(
    "env_name, form",
    [("navigation", "nll"), ("navigation", "rspo"), ("grid", "nll")],
    ids=["box", "box-rspo", "discrete"],
)
def test_ce_reward_is_the_archived_policies_nll_of_the_taken_action(request, env_name, form):
    """r_int_j of step t = -log pi_j(a_t | s_t) under archived policy j (Box and Discrete actions), computed
    here by hand from copies of the archived modules taken before their checkpoints were written."""
    checkpoints, archives, modules = request.getfixturevalue(
        f"{'nav' if env_name == 'navigation' else 'grid'}_policies"
    )
    env = GRID if env_name == "grid" else {}
    algo = tiny_config(
        **env,
        seed=11,
        diversity_measure="ce",
        action_novelty_form=form,
        delta=3.8,
        archives=archives,
        archive_policy_checkpoints=checkpoints,
    ).build_algo()
    try:
        episodes = algo.env_runner.sample(num_timesteps=120, explore=True)
        batch, module = _pipeline(algo, episodes)
        rewards = batch[C.INTRINSIC_REWARDS].cpu().numpy()
        mask = batch[Columns.LOSS_MASK].cpu().numpy().astype(bool)
        expected = np.concatenate(_expected_rows(episodes, modules, form))
        np.testing.assert_allclose(rewards[mask], expected, rtol=1e-4, atol=1e-4)
        assert np.all(rewards[~mask] == 0.0)
        assert not np.allclose(expected[:, 0], expected[:, 1])  # two different archived policies
        # Not the current (untrained, other-seed) policy's own NLL.
        own = np.concatenate([r[:, 0] for r in _expected_rows(episodes, [module], form)])
        assert not np.allclose(own, expected[:, 0], rtol=1e-3)
    finally:
        algo.stop()


def test_reward_switch_constructed_case():
    """Three trajectories, two archives, delta 1: novel against both keeps the task reward; below delta
    against one (or exactly at it: >= counts as novel) follows the rule; an unjudged one keeps it."""
    novelty = np.array([[2.0, 3.0], [2.0, 0.5], [1.0, 1.0], [np.nan, np.nan]])
    masks = reward_switch(novelty, 1.0, intrinsic="rejected")
    np.testing.assert_array_equal(masks.task, [1.0, 0.0, 1.0, 1.0])
    np.testing.assert_array_equal(masks.intrinsic, [[0, 0], [0, 1], [0, 0], [1, 1]])
    np.testing.assert_array_equal(masks.judged, [True, True, True, False])
    rate = reward_switch(novelty, 1.5, intrinsic="rejection_rate")
    np.testing.assert_array_equal(rate.task, [1.0, 0.0, 0.0, 1.0])
    # Archive 1 rejects 1 of 3 judged trajectories, archive 2 rejects 2 of 3: every row gets that rate.
    np.testing.assert_allclose(rate.intrinsic, np.tile([1 / 3, 2 / 3], (4, 1)))
    # A trajectory's D_j(tau): its scored steps' mean or sum; none scored -> NaN.
    per_step = np.array([[1.0], [3.0], [5.0], [7.0]])
    scored = np.array([True, True, False, True])
    np.testing.assert_allclose(trajectory_novelty(per_step, [2, 1, 1], scored, "mean")[:, 0], [2.0, np.nan, 7.0])
    np.testing.assert_allclose(trajectory_novelty(per_step, [2, 1, 1], scored, "sum")[:, 0], [4.0, np.nan, 7.0])


def test_rspo_switch_zeros_the_task_reward_of_exactly_the_non_novel_trajectories(nav_policies):
    """RSPO in the pipeline (ce + filter): every env reward is set to 1, delta is the median trajectory
    novelty, so some chunks are novel against both archives and some not. The rejected chunks' env value
    targets are GAE on zero rewards, the accepted ones' on the rewards; their intrinsic rewards are
    switched (kept only where not novel against that archive)."""
    checkpoints, archives, modules = nav_policies
    probe = dict(diversity_measure="ce", archives=archives, archive_policy_checkpoints=checkpoints)
    sampler = tiny_config(seed=5, delta=1.0, **probe).build_algo()
    try:
        episodes = sampler.env_runner.sample(num_timesteps=160, explore=True)
    finally:
        sampler.stop()
    for episode in episodes:
        episode.set_rewards(new_data=np.ones(len(episode), dtype=np.float32), at_indices=slice(0, len(episode)))
    per_step_rows = _expected_rows(episodes, modules)
    novelty = np.stack([rows.mean(axis=0) for rows in per_step_rows])  # diversity_aggregate="mean"
    ordered = np.sort(novelty.min(axis=1))
    half = len(ordered) // 2
    delta = float(ordered[half - 1] + ordered[half]) / 2  # between two trajectories: no float32 tie
    novel = novelty >= delta
    accepted = novel.all(axis=1)
    assert 0 < accepted.sum() < len(episodes), "the constructed case needs both kinds of trajectories"

    config = tiny_config(
        seed=5, delta=delta, constraint_mode="filter", diversity_aggregate="mean", multiplier_init=1.0, **probe
    )
    algo = config.build_algo()
    try:
        batch, module = _pipeline(algo, episodes)
        loss_mask = batch[Columns.LOSS_MASK].cpu().numpy().astype(bool)
        chunk_of_row = np.repeat(np.arange(len(episodes)), [len(e) + 1 for e in episodes])
        task_mask = batch[C.TASK_REWARD_MASK].cpu().numpy()
        np.testing.assert_array_equal(task_mask[loss_mask], accepted[chunk_of_row[loss_mask]].astype(np.float32))
        lengths = np.array([len(e) for e in episodes], dtype=np.float64)
        raw = np.concatenate(per_step_rows) / np.repeat(lengths, lengths.astype(int))[:, None]
        switched = batch[C.INTRINSIC_REWARDS].cpu().numpy()[loss_mask]
        np.testing.assert_allclose(switched, raw * ~novel[chunk_of_row[loss_mask]], rtol=1e-4, atol=1e-6)

        with torch.no_grad():
            values = module.compute_multi_head_values(batch)[:, 0].cpu().numpy()
        columns = {c: batch[c].cpu().numpy().astype(np.float32) for c in (Columns.TERMINATEDS, Columns.TRUNCATEDS)}

        def targets(rewards):
            return compute_value_targets(
                values, rewards, columns[Columns.TERMINATEDS], columns[Columns.TRUNCATEDS], gamma=0.99, lambda_=1.0
            )

        rewards = batch[Columns.REWARDS].cpu().numpy()
        got = batch["value_targets"].cpu().numpy()
        np.testing.assert_allclose(got, targets(rewards * task_mask), rtol=1e-4, atol=1e-4)
        assert not np.allclose(got, targets(rewards), rtol=1e-3, atol=1e-3)
    finally:
        algo.stop()


def test_rspo_trains_without_dual_steps_and_reports_the_acceptance(nav_policies):
    """Two training iterations of RSPO: the multipliers stay at multiplier_init, and the reported fractions
    are the learners' counts (accepted <= novel against each archive)."""
    checkpoints, archives, _ = nav_policies
    algo = tiny_config(
        diversity_measure="ce",
        constraint_mode="filter",
        filter_intrinsic="rejection_rate",
        delta=3.8,
        archives=archives,
        archive_policy_checkpoints=checkpoints,
        multiplier_init=1.0,
    ).build_algo()
    try:
        for _ in range(2):
            result = algo.train()
            sipo, learner = result["sipo"], result["learners"][DEFAULT_MODULE_ID]
            assert sipo["lambda_1"] == 1.0 and sipo["lambda_2"] == 1.0 and sipo["dual_update_skipped"] == 1.0
            judged = learner["sipo_num_judged_trajectories"]
            assert judged > 0
            assert sipo["accepted_fraction"] == pytest.approx(learner["sipo_num_accepted_trajectories"] / judged)
            for j in (1, 2):
                assert sipo["accepted_fraction"] <= sipo[f"novel_fraction_{j}"] <= 1.0
                assert math.isfinite(sipo[f"diversity_{j}"])
    finally:
        algo.stop()


@pytest.mark.parametrize(
    "settings, words",
    [
        (
            {"diversity_measure": "ce", "delta": 3.8, "archives": ["a.parquet"]},
            "needs one checkpoint per archive (1 archive(s), 0 checkpoint(s))",
        ),
        (
            {"diversity_measure": "rbf", "delta": 1.0, "archives": ["a.parquet"], "archive_policy_checkpoints": ["c"]},
            "only the action-based measures ['ce'] read the archived policies",
        ),
        ({"diversity_measure": "ce", "delta": "auto"}, "delta='auto' is calibrated from an archive's state spread"),
        (
            {"constraint_mode": "switch"},
            "constraint_mode='switch' is invalid: it must be one of ['lagrangian', 'filter']",
        ),
        ({"filter_intrinsic": "all"}, "it must be one of ['rejected', 'rejection_rate', 'every']"),
        ({"action_novelty_form": "kl"}, "it must be one of ['nll', 'rspo']"),
        ({"archive_policy_checkpoints": [""]}, "one per archive"),
    ],
)
def test_settings_refuse_with_value_rule_and_fix(settings, words):
    with pytest.raises(SIPOSettingsError) as error:
        check_settings(settings)
    message = str(error.value)
    assert words in message and "Fix:" in message
