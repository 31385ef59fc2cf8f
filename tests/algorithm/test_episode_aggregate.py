"""``diversity_aggregate="mean"`` and ``archive_start_fraction`` in the learner pipeline.

Seen failing: with the dual step ignoring multiplier_lr_scale, the third test gets 0.7;
with the connector dividing by the chunk length alone (ignoring ``t_started``), the
continued-episode rows of the first test differ; with the start mask not applied in
``load_archive_states``, the second test keeps every row.
"""

import copy

import numpy as np
from ray.rllib.core import DEFAULT_MODULE_ID

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.archive_states import load_archive_states
from rllib_sipo.archives.format import read_archive
from tests.tiny import tiny_config


def _pipeline(algo, episodes):
    learner = algo.learner_group._learner
    return learner._learner_connector(
        rl_module=learner.module, batch={}, episodes=copy.deepcopy(episodes), shared_data={}, metrics=learner.metrics
    )[DEFAULT_MODULE_ID]


def test_mean_aggregate_divides_each_reward_by_its_episode_length(two_archives):
    """Same episodes through a "sum" and a "mean" pipeline: mean = sum / (t_started + chunk length)."""
    algos = [
        tiny_config(delta=1.0, archives=two_archives, archive_max_states=None, diversity_aggregate=agg).build_algo()
        for agg in ("sum", "mean")
    ]
    try:
        algos[0].env_runner.sample(num_timesteps=90, explore=True)  # later chunks continue running episodes
        episodes = algos[0].env_runner.sample(num_timesteps=120, explore=True)
        summed, mean = (_pipeline(algo, episodes) for algo in algos)
        mask = summed["loss_mask"].cpu().numpy().astype(bool)
        divisors = np.concatenate([np.full(len(e) + 1, e.t_started + len(e), np.float64) for e in episodes])
        assert any(e.t_started > 0 for e in episodes)
        r_sum = summed[C.INTRINSIC_REWARDS].cpu().numpy()[mask]
        r_mean = mean[C.INTRINSIC_REWARDS].cpu().numpy()[mask]
        np.testing.assert_allclose(r_mean, r_sum / divisors[mask][:, None], rtol=1e-5, atol=1e-7)
    finally:
        for algo in algos:
            algo.stop()


def test_excess_aggregate_pays_each_step_its_reward_minus_delta_and_keeps_the_mean_d(two_archives):
    """Same episodes through a "sum" and an "excess" pipeline: excess = sum's per-step reward - delta, undivided
    (a Markov reward; "mean" divides by the episode's length). D_j is the per-step mean under both "mean" and
    "excess", so the two report the same D_j for the same batch."""
    delta = -0.3
    algos = [
        tiny_config(
            delta=delta,
            rbf_reward_form="paper",
            archives=two_archives,
            archive_max_states=None,
            diversity_aggregate=agg,
        ).build_algo()
        for agg in ("sum", "excess", "mean")
    ]
    try:
        algos[0].env_runner.sample(num_timesteps=90, explore=True)
        episodes = algos[0].env_runner.sample(num_timesteps=120, explore=True)
        summed, excess, mean = (_pipeline(algo, episodes) for algo in algos)
        mask = summed["loss_mask"].cpu().numpy().astype(bool)
        r_sum = summed[C.INTRINSIC_REWARDS].cpu().numpy()[mask]
        r_excess = excess[C.INTRINSIC_REWARDS].cpu().numpy()[mask]
        np.testing.assert_allclose(r_excess, r_sum - delta, rtol=1e-5, atol=1e-6)
        # D_j's inputs (the learner's per-archive reward sums over scored states) are the undivided, unshifted ones.
        for j in (1, 2):
            key = (DEFAULT_MODULE_ID, C.per_archive_key(C.INTRINSIC_REWARD_SUM, j))
            reward_sums = [algo.learner_group._learner.metrics.peek(key) for algo in algos]
            assert reward_sums[1] == reward_sums[2] == reward_sums[0] != 0.0
    finally:
        for algo in algos:
            algo.stop()


def test_archive_start_fraction_drops_the_first_states_of_each_episode(two_archives):
    config = tiny_config(delta=1.0, archives=two_archives, archive_max_states=None, archive_start_fraction=0.2)
    kept, _, _ = load_archive_states(config)
    full, _, _ = load_archive_states(tiny_config(delta=1.0, archives=two_archives, archive_max_states=None))
    for path, k, f in zip(two_archives, kept, full):
        table = read_archive(path).table
        steps = table.column("timestep").to_numpy()
        cut = 0.2 * len(steps) / len(np.unique(table.column("episode_id").to_numpy()))
        np.testing.assert_array_equal(k, f[steps > cut])
        assert 0 < len(k) < len(f)


def test_lambda_lr_scale_delta_divides_the_dual_step_by_delta(two_archives):
    """lambda <- clip(lambda + lr * (delta - D) / |delta|): from 0.2 with lr 0.5, delta 4, D (3, 6) -> (0.325, 0)."""
    algo = tiny_config(
        delta=4.0, archives=two_archives, multiplier_init=0.2, multiplier_lr=0.5, multiplier_lr_scale="delta"
    ).build_algo()
    try:
        learner = algo.learner_group._learner
        (module_id,) = learner.get_lambdas()
        new = learner.apply_dual_update({module_id: [3.0, 6.0]})[module_id]
        np.testing.assert_allclose(new, [0.2 + 0.5 * 1.0 / 4.0, 0.0], rtol=1e-6)
    finally:
        algo.stop()
