"""The learner pipeline's intrinsic rewards equal a brute-force recomputation on the reached states."""

import copy

import numpy as np
import pytest
from ray.rllib.core import DEFAULT_MODULE_ID

from rllib_sipo.algorithm import constants as C
from rllib_sipo.archives.format import read_archive
from rllib_sipo.diversity.features import FeatureSpec, episode_state_features, minmax_bounds, minmax_normalize
from tests.tiny import tiny_config


def _brute_force_rbf(states, archive, sigma2, form, horizon, eps=1e-8):
    """Eq. 7 ("paper": -(1/H) mean_x k(s, x)) or the authors' "log" form, one state at a time."""
    out = np.empty(len(states))
    for i, s in enumerate(states):
        k = [np.exp(-np.sum((s - x) ** 2) / (2 * sigma2)) for x in archive]
        out[i] = -np.log(np.mean(k) + eps) if form == "log" else -np.mean(k) / horizon
    return out


def _through_learner_pipeline(algo):
    """Samples 120 env steps and runs them through the learner connector: (episodes, batch, module)."""
    episodes = algo.env_runner.sample(num_timesteps=120, explore=True)
    learner = algo.learner_group._learner
    batch = learner._learner_connector(
        rl_module=learner.module, batch={}, episodes=copy.deepcopy(episodes), shared_data={}, metrics=learner.metrics
    )[DEFAULT_MODULE_ID]
    return episodes, batch, learner.module[DEFAULT_MODULE_ID].unwrapped()


@pytest.mark.parametrize(
    "reward_at, form, horizon, cap",
    [
        ("every_step", "log", 1.0, None),
        ("episode_end", "log", 1.0, None),
        ("every_step", "paper", 40.0, None),
        ("every_step", "log", 1.0, 1.5),
    ],
)
def test_rewards_score_the_reached_state_against_each_archive(two_archives, reward_at, form, horizon, cap):
    """Both RBF forms (the paper form with H = 40: dropping 1/H fails it) against a brute force; with
    ``intrinsic_reward_cap`` 1.5 and delta 0.8 no state is paid more than 1.2."""
    delta = (0.8 if cap else 1.0) if form == "log" else -0.01
    config = tiny_config(
        diversity_measure="rbf",
        delta=delta,
        intrinsic_reward_cap=cap,
        archives=two_archives,
        intrinsic_reward_at=reward_at,
        archive_max_states=None,
        rbf_reward_form=form,
        intrinsic_reward_horizon=horizon,
    )
    algo = config.build_algo()
    try:
        episodes, batch, _ = _through_learner_pipeline(algo)
        rewards = batch[C.INTRINSIC_REWARDS].cpu().numpy()
        mask = batch["loss_mask"].cpu().numpy().astype(bool)
        loaded = [read_archive(p) for p in two_archives]
        archives = [a.features.astype(np.float64) for a in loaded]
        low, high = minmax_bounds(archives)
        sigma2 = 0.02 * archives[0].shape[1]
        expected_rows = []
        for episode in episodes:
            states = episode_state_features(episode, FeatureSpec([0, 1]), 4)[1:].astype(np.float64)  # s_1..s_T
            per_archive = []
            for archive, archive_file in zip(archives, loaded):
                scored = archive if reward_at == "every_step" else archive[archive_file.final_state_mask()]
                r = _brute_force_rbf(
                    minmax_normalize(states, low, high), minmax_normalize(scored, low, high), sigma2, form, horizon
                )
                if reward_at == "episode_end":
                    r[:-1] = 0.0
                    if not episode.is_done:
                        r[-1] = 0.0
                per_archive.append(r)
            expected_rows.append(np.stack(per_archive, axis=1))
        expected = np.concatenate(expected_rows)
        if cap is not None:
            assert (expected > cap * delta).any(), "the cap must bind somewhere for this case to test it"
            expected = np.minimum(expected, cap * delta)
        assert rewards.shape == (mask.size, 2)
        np.testing.assert_allclose(rewards[mask], expected, rtol=1e-4, atol=1e-4)
        assert np.all(rewards[~mask] == 0.0)  # the artificial extra timestep gets nothing
        if reward_at == "episode_end":
            assert (rewards[mask] != 0).sum() == 2 * sum(e.is_done for e in episodes)
    finally:
        algo.stop()


def test_coreset_estimator_through_the_pipeline(two_archives):
    """``rbf_estimator="coreset"`` (issue 14): with a cell per distinct archived state it reproduces the exact
    rewards; a 4-cell coreset gives other rewards, close to the exact ones. Seen to fail with the connector
    ignoring ``rbf_estimator`` (the 4-cell rewards then equal the exact ones)."""
    common = {"diversity_measure": "rbf", "delta": 1.0, "archives": two_archives, "archive_max_states": None}
    variants = {
        "exact": {},
        "one cell per state": {"rbf_estimator": "coreset", "rbf_coreset_size": 4096},
        "4 cells": {"rbf_estimator": "coreset", "rbf_coreset_size": 4},
    }
    algos = {name: tiny_config(**common, **extra).build_algo() for name, extra in variants.items()}
    try:
        episodes = algos["exact"].env_runner.sample(num_timesteps=120, explore=True)
        rewards = {}
        for name, algo in algos.items():
            learner = algo.learner_group._learner
            batch = learner._learner_connector(
                rl_module=learner.module,
                batch={},
                episodes=copy.deepcopy(episodes),
                shared_data={},
                metrics=learner.metrics,
            )[DEFAULT_MODULE_ID]
            rewards[name] = batch[C.INTRINSIC_REWARDS].cpu().numpy()
        np.testing.assert_allclose(rewards["one cell per state"], rewards["exact"], rtol=1e-5, atol=1e-5)
        difference = np.abs(rewards["4 cells"] - rewards["exact"])
        assert 1e-3 < difference.max() < 0.5 * np.abs(rewards["exact"]).max()
    finally:
        for algo in algos.values():
            algo.stop()


def _wd_config(two_archives, form, horizon, **settings):
    """SIPO-WD against both archives, every state scored, with ``form`` and ``H = horizon``."""
    return tiny_config(
        diversity_measure="wd",
        archives=two_archives,
        wd_reward_form=form,
        archive_max_states=None,
        intrinsic_reward_horizon=horizon,
        **settings,
    )


@pytest.mark.parametrize("form, horizon", [("paper", 10.0), ("td", 1.0)])  # td has no 1/H (another H is refused)
def test_wd_rewards_are_each_critics_score_of_the_reached_state(two_archives, form, horizon):
    """SIPO-WD in the pipeline: critic j scores s_{t+1} against archive j, divided by H (Eq. 8), or
    against s_t (TD form, no 1/H; an H other than 1 is refused with it, see test_config). Dropping 1/H
    from the paper form fails."""
    import torch

    algo = _wd_config(two_archives, form, horizon, delta=1.0).build_algo()
    try:
        episodes, batch, module = _through_learner_pipeline(algo)
        rewards = batch[C.INTRINSIC_REWARDS].cpu().numpy()
        mask = batch["loss_mask"].cpu().numpy().astype(bool)
        archives = [read_archive(p).features for p in two_archives]
        low, high = minmax_bounds(archives)
        expected_rows = []
        with torch.no_grad():
            for episode in episodes:
                states = minmax_normalize(episode_state_features(episode, FeatureSpec([0, 1]), 4), low, high)
                states = torch.as_tensor(states, dtype=torch.float32)
                columns = []
                for j, archive in enumerate(archives):
                    score = lambda x, j=j: module.wd_critics.score(j, torch.as_tensor(x, dtype=torch.float32))  # noqa: E731
                    if form == "paper":
                        columns.append(
                            (score(states[1:]) - score(minmax_normalize(archive, low, high)).mean()) / horizon
                        )
                    else:
                        columns.append(score(states[1:]) - score(states[:-1]))
                expected_rows.append(torch.stack(columns, dim=1).numpy())
        np.testing.assert_allclose(rewards[mask], np.concatenate(expected_rows), rtol=1e-4, atol=1e-5)
        assert np.all(rewards[~mask] == 0.0)
    finally:
        algo.stop()


@pytest.mark.parametrize("form, horizon", [("paper", 10.0), ("td", 1.0)])
def test_wd_exact_rewards_are_the_optimal_transport_potential(two_archives, form, horizon):
    """``wd_estimator="exact"``: no critics are built, and each archive's rewards come from the exact
    potential between this batch's scored (normalized) states and that archive: the paper form averages to
    W_1 / H (POT's ``emd2`` recomputed here on the same states), the TD form telescopes within each episode."""
    import ot

    algo = _wd_config(two_archives, form, horizon, delta=0.1, wd_estimator="exact").build_algo()
    try:
        episodes, batch, module = _through_learner_pipeline(algo)
        assert module.wd_critics is None
        rewards = batch[C.INTRINSIC_REWARDS].cpu().numpy().astype(np.float64)
        mask = batch["loss_mask"].cpu().numpy().astype(bool)
        archives = [read_archive(p).features.astype(np.float64) for p in two_archives]
        low, high = minmax_bounds(archives)
        per_episode = [
            minmax_normalize(episode_state_features(episode, FeatureSpec([0, 1]), 4).astype(np.float64), low, high)
            for episode in episodes
        ]
        scored = np.concatenate([states[1:] for states in per_episode])
        for j, archive in enumerate(archives):
            column = rewards[mask][:, j]
            if form == "paper":
                w1 = ot.emd2([], [], ot.dist(scored, minmax_normalize(archive, low, high), metric="euclidean"))
                assert column.mean() == pytest.approx(w1 / horizon, rel=1e-4)
            else:
                sums = np.add.reduceat(column, np.cumsum([0] + [len(s) - 1 for s in per_episode[:-1]]))
                displacement = [np.linalg.norm(s[-1] - s[0]) for s in per_episode]
                assert np.all(np.abs(sums) <= np.asarray(displacement) + 1e-4)  # f(s_T) - f(s_0), f 1-Lipschitz
                assert np.abs(column).sum() > 0
        assert np.all(rewards[~mask] == 0.0)
    finally:
        algo.stop()
