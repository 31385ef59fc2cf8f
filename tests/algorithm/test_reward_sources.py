"""The reward sources (rllib_sipo.algorithm.reward_sources): the factory picks one per measure, and each
source's numbers and flags are the measure's.

The pipeline tests (test_intrinsic_rewards, test_action_measures, test_baselines, test_pbt) check the
sources through the learner; these check the factory and each source on hand-built inputs.

How these tests were seen to fail: a registry missing a measure of ``DIVERSITY_MEASURES`` (or naming
one the settings refuse); DIPG's source keeping ``takes_dual_step`` (the driver would move its one-hot
weights); the empty-archive rule dropped (PBT's member without states scores its own states, not 0);
the closest archive chosen by ``argmax``; the switch's fractions divided by the accepted count.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.reward_sources import (
    REWARD_SOURCES,
    ActionNoveltySource,
    DIPGSource,
    RBFSource,
    RewardSwitch,
    SourceInput,
    WDSource,
    build_reward_source,
    build_reward_switch,
    reward_source_class,
    reward_switch_class,
    takes_dual_step,
)
from rllib_sipo.algorithm.settings import ACTION_MEASURES, CONSTRAINED_MEASURES, DIVERSITY_MEASURES
from rllib_sipo.diversity import rbf_intrinsic_reward, rbf_sigma2


class FakeArchives:
    """The two methods of ArchiveStates a source calls: fixed normalized archives, feature_dim."""

    def __init__(self, archives):
        self.archives = [torch.as_tensor(a, dtype=torch.float32) for a in archives]
        self.feature_dim = self.archives[0].shape[1]

    def normalized(self, module_id, module):
        return self.archives


def settings(**overrides):
    """The SIPOConfig attributes the sources read, at SIPO's defaults."""
    values = dict(
        diversity_measure="rbf",
        rbf_sigma2=None,
        rbf_variance_per_dim=0.02,
        rbf_reward_form="log",
        rbf_chunk_size=1024,
        rbf_estimator="exact",
        rbf_coreset_size=4096,
        wd_reward_form="paper",
        wd_estimator="critic",
        intrinsic_reward_horizon=1.0,
        constraint_mode="lagrangian",
        delta=0.5,
        filter_intrinsic="rejected",
        diversity_aggregate="sum",
    )
    values.update(overrides)
    return SimpleNamespace(**values)


def test_the_registry_has_one_source_per_measure_the_settings_accept():
    assert sorted(REWARD_SOURCES) == sorted(DIVERSITY_MEASURES)
    for measure, source in REWARD_SOURCES.items():
        assert source.measure == measure and reward_source_class(measure) is source
    # The settings' groups of measures are the sources' flags.
    assert {m for m, s in REWARD_SOURCES.items() if not s.scores_states} == set(ACTION_MEASURES)
    assert {m for m, s in REWARD_SOURCES.items() if s.takes_dual_step} == set(CONSTRAINED_MEASURES)


@pytest.mark.parametrize("measure", ["smerl-ish", "RBF", None, 3])
def test_an_unknown_measure_is_refused_with_the_choices(measure):
    with pytest.raises(
        ValueError, match=r"has no intrinsic reward source: choose one of \['ce', 'dvd', 'mmd', 'rbf', 'smerl', 'wd'\]"
    ):
        reward_source_class(measure)


@pytest.mark.parametrize(
    "overrides, kind, trains_critics",
    [
        ({}, RBFSource, False),
        ({"rbf_estimator": "coreset", "rbf_coreset_size": 8}, RBFSource, False),
        ({"diversity_measure": "wd"}, WDSource, True),
        ({"diversity_measure": "wd", "wd_estimator": "exact"}, WDSource, False),
        ({"diversity_measure": "mmd"}, DIPGSource, False),
    ],
)
def test_the_factory_builds_the_configs_source(overrides, kind, trains_critics):
    archives = FakeArchives([np.zeros((3, 4))])
    source = build_reward_source(settings(**overrides), archives=archives, device="cpu")
    assert type(source) is kind and source.trains_critics is trains_critics
    assert source.uses_critics(settings(**overrides)) is trains_critics
    if kind is not WDSource:  # the authors' kernel width where rbf_sigma2 is unset: 0.02 * feature_dim
        assert source.sigma2 == pytest.approx(rbf_sigma2(4, gamma=0.02)) == pytest.approx(0.08)
    if overrides.get("rbf_estimator") == "coreset":
        assert (source.estimator, source.coreset_size) == ("coreset", 8)


def test_the_action_source_needs_the_archived_policies():
    assert not ActionNoveltySource.scores_states
    with pytest.raises(ValueError, match="needs the archived policies"):
        ActionNoveltySource(None)


@pytest.mark.parametrize(
    "measure, mode, expected",
    [("rbf", "lagrangian", True), ("wd", "lagrangian", True), ("ce", "lagrangian", True)]
    + [("mmd", "lagrangian", False), ("rbf", "filter", False), ("ce", "filter", False), ("mmd", "filter", False)],
)
def test_only_gda_takes_the_dual_step(measure, mode, expected):
    assert takes_dual_step(settings(diversity_measure=measure, constraint_mode=mode)) is expected


def test_the_switch_is_built_for_the_filter_only():
    assert reward_switch_class("lagrangian") is None and build_reward_switch(settings()) is None
    switch = build_reward_switch(settings(constraint_mode="filter", filter_intrinsic="every", delta=0.3))
    assert isinstance(switch, RewardSwitch) and (switch.delta, switch.filter_intrinsic) == (0.3, "every")
    with pytest.raises(ValueError, match="needs delta"):
        build_reward_switch(settings(constraint_mode="filter", delta=None))
    with pytest.raises(ValueError, match=r"constraint_mode='gda' is not one of \('lagrangian', 'filter'\)"):
        reward_switch_class("gda")


def test_rbf_source_scores_each_reached_state_and_an_empty_archive_scores_zero():
    rng = np.random.default_rng(0)
    archive = rng.normal(size=(5, 2))
    states = torch.as_tensor(rng.normal(size=(6, 2)), dtype=torch.float32)  # rows of two chunks: s_0..s_2 each
    chosen = torch.tensor([1, 2, 4, 5])  # the reached states of the 4 steps
    source = RBFSource(
        FakeArchives([archive, np.zeros((0, 2))]),
        sigma2=0.5,
        form="log",
        horizon=1.0,
        chunk_size=1024,
        estimator="exact",
        coreset_size=8,
    )
    rewards = source.scored_rewards(SourceInput("m", None, [], np.ones(4, bool), states=states, chosen=chosen))
    # Eq. 7, log form, by hand: -log(mean_x exp(-||s - x||^2 / (2 sigma^2)) + eps).
    d2 = ((states[chosen].numpy()[:, None, :] - archive[None]) ** 2).sum(-1)
    expected = -np.log(np.exp(-d2 / (2 * 0.5)).mean(1) + 1e-8)
    np.testing.assert_allclose(rewards[:, 0].numpy(), expected, rtol=1e-5)
    expected_torch = rbf_intrinsic_reward(states[chosen], source.archives.archives[0], sigma2=0.5, form="log")
    assert torch.equal(rewards[:, 0], expected_torch)
    assert torch.equal(rewards[:, 1], torch.zeros(4))  # PBT: a member without states this batch
    nothing = SourceInput("m", None, [], np.zeros(4, bool), states=states, chosen=chosen[:0])
    assert source.scored_rewards(nothing) is None


class FakeModule:
    def __init__(self, k):
        self.lambdas = torch.zeros(k)

    def set_lambdas(self, values):
        self.lambdas = torch.as_tensor(values, dtype=torch.float32)

    def unwrapped(self):
        return self


class FakeMetrics:
    def __init__(self):
        self.logged = {}

    def log_value(self, key, value, reduce=None):
        self.logged[key] = self.logged.get(key, 0.0) + float(value)


def test_dipg_source_weights_the_closest_archive_only_and_reports_its_metrics():
    near, far = np.full((4, 2), 0.1), np.full((4, 2), 3.0)
    for archives, closest in (([far, near], 1), ([near, far], 0)):
        source = DIPGSource(FakeArchives(archives), sigma2=0.5, horizon=1.0, chunk_size=1024)
        assert not source.takes_dual_step
        module, metrics = FakeModule(2), FakeMetrics()
        states = torch.zeros((3, 2))
        source.begin_batch()
        rewards = source.scored_rewards(
            SourceInput("m", module, [], np.ones(2, bool), states=states, chosen=torch.tensor([1, 2]))
        )
        assert rewards.shape == (2, 2)
        assert (rewards[:, 1 - closest] > rewards[:, closest]).all()  # the far archive's witness is larger
        source.end_batch({"m": module}, metrics)
        np.testing.assert_array_equal(module.lambdas.numpy(), np.eye(2)[closest])
        counts = [metrics.logged[("m", C.per_archive_key(C.CLOSEST_ARCHIVE_COUNT, j))] for j in (1, 2)]
        assert counts == list(np.eye(2)[closest])
    # Driver side: 3 batches chose archive 1, 1 chose archive 2; MMD^2 sums 0.6 and 2.0.
    sums = {
        C.per_archive_key(C.CLOSEST_ARCHIVE_COUNT, 1): 3.0,
        C.per_archive_key(C.CLOSEST_ARCHIVE_COUNT, 2): 1.0,
        C.per_archive_key(C.MMD2_BATCH, 1): 0.6,
        C.per_archive_key(C.MMD2_BATCH, 2): 2.0,
    }
    metrics = DIPGSource.option_metrics(lambda key: sums.get(key, 0.0), 2, 2)
    assert metrics == {C.MMD2: pytest.approx(0.5), C.CLOSEST_FRACTION: pytest.approx(0.25)}
    assert math.isnan(DIPGSource.option_metrics(lambda key: 0.0, 1, 2)[C.MMD2])
    assert RBFSource.option_metrics(lambda key: 1.0, 1, 2) == {}


def test_the_switch_reports_its_fractions_of_the_judged_trajectories():
    counts = {
        C.NUM_JUDGED_TRAJECTORIES: 8.0,
        C.NUM_ACCEPTED_TRAJECTORIES: 2.0,
        C.per_archive_key(C.NUM_NOVEL_TRAJECTORIES, 1): 6.0,
        C.per_archive_key(C.NUM_NOVEL_TRAJECTORIES, 2): 3.0,
    }
    fractions = RewardSwitch.result_metrics(lambda key: counts.get(key, 0.0), 2)
    assert fractions == {
        C.ACCEPTED_FRACTION: 0.25,
        C.per_archive_key(C.NOVEL_FRACTION, 1): 0.75,
        C.per_archive_key(C.NOVEL_FRACTION, 2): 0.375,
    }
    assert all(math.isnan(v) for v in RewardSwitch.result_metrics(lambda key: 0.0, 2).values())


def test_the_switch_keeps_the_task_reward_of_the_trajectories_novel_against_every_archive():
    """Two chunks of 2 steps, sum aggregate, delta 1: chunk 1 has D = (2, 3) (novel against both), chunk 2
    D = (2, 0.5) (not novel against archive 2): only chunk 1 keeps its task reward; with "rejected" the
    intrinsic reward stays on the rejected (archive, chunk) pairs only."""
    per_step = np.array([[1.0, 1.5], [1.0, 1.5], [1.0, 0.25], [1.0, 0.25]], np.float32)
    switch = RewardSwitch(delta=1.0, filter_intrinsic="rejected", aggregate="sum")
    metrics = FakeMetrics()
    switched, task = switch.apply(per_step, per_step * 2, [2, 2], np.ones(4, bool), "m", metrics)
    np.testing.assert_array_equal(task, [1, 1, 0, 0])
    np.testing.assert_array_equal(switched, [[0, 0], [0, 0], [0, 0.5], [0, 0.5]])
    assert metrics.logged[("m", C.NUM_JUDGED_TRAJECTORIES)] == 2
    assert metrics.logged[("m", C.NUM_ACCEPTED_TRAJECTORIES)] == 1
