"""SIPO with remote env runners and several learners (CPU), and with a GPU learner where CUDA exists.

With ``num_learners=2`` each learner's connector sees only its shard of the batch; ``D_j`` must come
from the sums of *all* shards, and every learner must hold the same multipliers after every dual
step (``result["sipo"]["lambda_spread_j"]`` reports their disagreement).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import ray
import torch
from ray.rllib.core import DEFAULT_MODULE_ID

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.sipo import register_with_ray
from tests.position_archives import write_position_archive
from tests.tiny import tiny_config

#: Several Ray restarts with 6 CPUs and remote actors: about a minute on 2 cores (``pytest -m slow``).
pytestmark = pytest.mark.slow

BATCH_PER_LEARNER = 100
NUM_LEARNERS = 2
ITERATIONS = 3
#: Env-runner metrics of the test's callback: chunks sampled that are whole episodes, and that end one.
COMPLETE_CHUNKS = "test_complete_chunks"
ENDING_CHUNKS = "test_ending_chunks"


@pytest.fixture(scope="module")
def ray_with_six_cpus(ray_session):
    """A Ray instance with room for the driver, 2 env runners and 2 learners (1 CPU each); the
    session's 2-CPU instance is restored afterwards for the tests that follow. Tune's registry
    lives in the Ray instance, so the package's names are registered again after each start."""
    ray.shutdown()
    ray.init(address="local", num_cpus=6, include_dashboard=False, log_to_driver=False, configure_logging=False)
    register_with_ray()
    yield
    ray.shutdown()
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    register_with_ray()


def _complete_chunk_counter():
    """An ``on_sample_end`` callback counting, on each env runner, the sampled chunks that are whole
    episodes and those that end one (defined here, so cloudpickle ships it by value to the env-runner
    processes)."""

    def on_sample_end(*, metrics_logger=None, samples=None, **kwargs):
        complete = sum(1 for e in samples if e.t_started == 0 and e.is_done)
        metrics_logger.log_value(COMPLETE_CHUNKS, complete, reduce="sum", clear_on_reduce=True)
        metrics_logger.log_value(
            ENDING_CHUNKS, sum(1 for e in samples if e.is_done), reduce="sum", clear_on_reduce=True
        )

    return on_sample_end


@pytest.fixture(scope="module")
def many_learner_run(three_archives, ray_with_six_cpus):
    """3 iterations of SIPO-RBF against 2 archives with 2 env runners and 2 learners: the results
    and, after each iteration, every learner's multipliers."""
    config = (
        tiny_config(
            delta=150.0,  # near the measured D_j (~160), so the multipliers move without clipping
            archives=three_archives[:2],
            multiplier_init=0.5,
            multiplier_lr=1e-3,
        )
        .env_runners(num_env_runners=2)
        .learners(num_learners=NUM_LEARNERS)
        .training(train_batch_size_per_learner=BATCH_PER_LEARNER, minibatch_size=50)
        .callbacks(on_sample_end=_complete_chunk_counter())
    )
    algo = config.build_algo()
    try:
        assert algo.env_runner_group.num_remote_env_runners() == 2 and not algo.learner_group.is_local
        results, per_learner = [], []
        for _ in range(ITERATIONS):
            results.append(algo.train())
            answers = algo.learner_group.foreach_learner(lambda learner: learner.get_lambdas())
            per_learner.append([answer.get()[DEFAULT_MODULE_ID] for answer in answers])
        # Then one learner's multipliers diverge between two steps (torch DDP re-broadcasts module
        # buffers from the first learner at every forward pass, so this lasts until the next update)
        # and the algorithm takes its dual step.
        second = algo.learner_group._worker_manager.actor_ids()[1]
        algo.learner_group.foreach_learner(
            lambda learner: learner.module[DEFAULT_MODULE_ID].unwrapped().set_lambdas([0.9, 0.1]),
            remote_actor_ids=[second],
        )
        algo._sipo_dual_step()
        spread = [algo.metrics.peek((C.RESULTS_KEY, C.per_archive_key(C.LAMBDA_SPREAD, j))) for j in (1, 2)]
        return results, per_learner, spread
    finally:
        algo.stop()


def test_diversity_is_aggregated_over_every_learners_shard(many_learner_run):
    """The learners' sums cover the whole batch (both shards: 2 x 100 scored states, not 100), D_j is
    their ratio, and the complete-episode count is at least the whole episodes the env runners sampled
    (less at most one that RLlib's sharding split between the two learners) and at most the episodes
    that ended (an episode begun in an earlier batch counts where its learner saw every chunk)."""
    results, _, _ = many_learner_run
    for result in results:
        learner = result["learners"][DEFAULT_MODULE_ID]
        assert learner["sipo_num_scored_states"] == NUM_LEARNERS * BATCH_PER_LEARNER
        sampled_complete, sampled_ending = (result["env_runners"][key] for key in (COMPLETE_CHUNKS, ENDING_CHUNKS))
        assert sampled_complete - (NUM_LEARNERS - 1) <= learner["sipo_num_complete_episodes"] <= sampled_ending
        assert learner["sipo_num_complete_episodes"] > 0
        for j in (1, 2):
            d = result["sipo"][f"diversity_{j}"]
            assert math.isfinite(d)
            assert d == pytest.approx(
                learner[f"sipo_episode_diversity_sum_{j}"] / learner["sipo_num_complete_episodes"], rel=1e-12
            )


def test_every_learner_holds_the_reported_multipliers_after_every_step(many_learner_run):
    """After each iteration both learners' modules hold the same lambda_j, the reported one, and
    lambda_spread_j is 0; the multipliers did move (from 0.5) by the dual step."""
    results, per_learner, _ = many_learner_run
    previous = [0.5, 0.5]
    for result, learners in zip(results, per_learner):
        sipo = result["sipo"]
        assert len(learners) == NUM_LEARNERS
        reported = [sipo["lambda_1"], sipo["lambda_2"]]
        for lambdas in learners:
            np.testing.assert_allclose(lambdas, reported, rtol=0, atol=1e-7)
        assert sipo["lambda_spread_1"] == 0.0 and sipo["lambda_spread_2"] == 0.0
        for j in (1, 2):
            expected = min(max(previous[j - 1] + 1e-3 * (150.0 - sipo[f"diversity_{j}"]), 0.0), 1.0)
            assert reported[j - 1] == pytest.approx(expected, abs=1e-6)
        previous = reported
    assert previous != [0.5, 0.5]


def test_lambda_spread_reports_a_learner_whose_multipliers_diverged(many_learner_run):
    """Both learners take the same (unclipped) step, so the spread stays the gap they started with."""
    results, _, spread = many_learner_run
    before = [results[-1]["sipo"]["lambda_1"], results[-1]["sipo"]["lambda_2"]]
    np.testing.assert_allclose(spread, [abs(0.9 - before[0]), abs(0.1 - before[1])], atol=1e-6)


def test_dipg_learners_choose_one_closest_archive_from_the_whole_batch(ray_with_six_cpus, tmp_path):
    """DIPG with 2 learners: each iteration both learners choose the same archive (closest_fraction_j is
    0 or 1, never 1/2), the one of smallest MMD^2 over both shards (mmd2_j: their mean; the shards
    hold the same number of scored states). The two archives end at mirror-image points around the
    start, so the shards' own MMD^2 order is close to a coin flip. Seen failing with every learner
    choosing from its own shard: closest_fraction 0.5 within the 6 iterations."""
    archives = [
        write_position_archive(tmp_path / f"archive_{j}.parquet", [[x, 0.0]] * 4, policy_index=j)
        for j, x in ((1, 0.3), (2, -0.3))
    ]
    config = (
        tiny_config(
            archives=archives,
            diversity_measure="mmd",
            alpha=0.1,
            rbf_sigma2=0.05,
            state_stack=1,
            feature_normalization="none",
        )
        .env_runners(num_env_runners=2)
        .learners(num_learners=NUM_LEARNERS)
        .training(train_batch_size_per_learner=BATCH_PER_LEARNER, minibatch_size=50)
    )
    algo = config.build_algo()
    try:
        for _ in range(6):
            sipo = algo.train()["sipo"]
            fractions = [sipo["closest_fraction_1"], sipo["closest_fraction_2"]]
            assert sorted(fractions) == [0.0, 1.0]
            closest = int(np.argmin([sipo["mmd2_1"], sipo["mmd2_2"]]))
            assert fractions[closest] == 1.0
    finally:
        algo.stop()


def test_lambda_spread_is_max_minus_min_over_learners():
    from rllib_sipo.algorithm.sipo import lambda_spread

    answers = [{"m": [0.5, 0.25]}, {"m": [0.5, 0.75]}, {"m": [0.25, 0.5]}]
    assert lambda_spread(answers) == {"m": [0.25, 0.5]}
    assert lambda_spread([{"m": [0.3]}]) == {"m": [0.0]}


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA (a GPU learner)")
@pytest.mark.parametrize("num_learners", [0, 1])
@pytest.mark.parametrize("measure", ["rbf", "wd"])
def test_gpu_learner_scores_on_the_gpu_and_agrees_with_the_cpu_learner(two_archives, num_learners, measure):
    """``num_gpus_per_learner=1`` (local learner, or one remote learner actor): the archives and the
    multipliers live on the GPU, and iteration 1's D_j (same seed, same sampled episodes, same
    initial weights) equals the CPU learner's."""

    def first_iteration(gpu: bool):
        config = tiny_config(diversity_measure=measure, delta=1.0, archives=two_archives).learners(
            num_learners=num_learners if gpu else 0, num_gpus_per_learner=1 if gpu else 0
        )
        algo = config.build_algo()
        try:
            sipo = algo.train()["sipo"]
            devices = algo.learner_group.foreach_learner(
                lambda learner: (
                    str(learner._device),
                    learner._sipo_archives.states[0].device.type,
                    learner.module[DEFAULT_MODULE_ID].unwrapped().lambdas.device.type,
                )
            )
            return sipo, [d.get() for d in devices]
        finally:
            algo.stop()

    gpu, gpu_devices = first_iteration(gpu=True)
    cpu, _ = first_iteration(gpu=False)
    assert all(device.startswith("cuda") and archive == lam == "cuda" for device, archive, lam in gpu_devices)
    for j in (1, 2):
        assert math.isfinite(gpu[f"diversity_{j}"]) and gpu[f"lambda_spread_{j}"] == 0.0
        assert gpu[f"diversity_{j}"] == pytest.approx(cpu[f"diversity_{j}"], rel=1e-3, abs=1e-5)
