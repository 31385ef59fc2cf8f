"""Short real SIPO runs against two real archives: the multipliers move the way the constraint says."""

import math

import pytest
import torch
from ray.rllib.core import DEFAULT_MODULE_ID

from tests.tiny import tiny_config

# With the log-form RBF reward D_j is a positive novelty (tens to hundreds here); the WD paper
# form gives D_j close to 0. A delta far above any reachable D_j violates the constraint,
# one far below satisfies it.
UNREACHABLE = 1e6
TRIVIAL = -1e6


@pytest.mark.parametrize("measure", ["rbf", "wd"])
def test_violated_constraint_raises_and_satisfied_one_lowers_the_multipliers(two_archives, measure):
    for delta, direction in ((UNREACHABLE, +1), (TRIVIAL, -1)):
        config = tiny_config(
            diversity_measure=measure,
            delta=delta,
            archives=two_archives,
            lambda_init=0.5,
            lambda_lr=0.01 if measure == "rbf" else 1e-7,
            lambda_max=1.0,
        )
        algo = config.build_algo()
        try:
            lambdas = []
            for _ in range(3):
                result = algo.train()
                sipo = result["sipo"]
                assert sipo["num_archives"] == 2
                lambdas.append([sipo["lambda_1"], sipo["lambda_2"]])
                for j in (1, 2):
                    assert math.isfinite(sipo[f"D_{j}"]) and math.isfinite(sipo[f"intrinsic_reward_mean_{j}"])
                    assert sipo[f"constraint_satisfied_{j}"] == (0.0 if direction > 0 else 1.0)
            first, last = lambdas[0], lambdas[-1]
            for j in range(2):
                if direction > 0:
                    assert first[j] > 0.5 and last[j] >= first[j] and last[j] <= 1.0
                else:
                    assert first[j] < 0.5 and last[j] <= first[j] and last[j] >= 0.0
            # The pushed multipliers are the ones the learner's module uses for the advantage.
            module_lambdas = algo.learner_group._learner.module[DEFAULT_MODULE_ID].unwrapped().lambdas
            torch.testing.assert_close(module_lambdas, torch.tensor(last, dtype=module_lambdas.dtype))
            assert result["env_runners"]["num_env_steps_sampled_lifetime"] >= 600
        finally:
            algo.stop()


def test_fixed_lambda_and_warmup_keep_multipliers(two_archives):
    for settings in ({"fixed_lambda": True}, {"lambda_warmup_iters": 5}):
        algo = tiny_config(delta=UNREACHABLE, archives=two_archives, lambda_init=0.2, **settings).build_algo()
        try:
            for _ in range(2):
                sipo = algo.train()["sipo"]
                assert sipo["lambda_1"] == pytest.approx(0.2) and sipo["lambda_2"] == pytest.approx(0.2)
                assert sipo["dual_update_skipped"] == 1.0
        finally:
            algo.stop()


def test_discrete_actions_grid_world(ray_session, tmp_path):
    """SIPO on a discrete action space (the grid world of Sec. 4.2), against an archive of its own."""
    from rllib_sipo.algorithm.collect import collect_archive

    def config(**training):
        return tiny_config(env="GridWorld", env_config={"size": 4}, seed=3, **training)

    first = config().build_algo()
    try:
        first.train()
        path = str(tmp_path / "grid_archive.parquet")
        collect_archive(first, path, num_episodes=3, policy_index=1, explore=False)
    finally:
        first.stop()
    algo = config(delta=UNREACHABLE, archives=[path], lambda_init=0.1, lambda_lr=1e-7).build_algo()
    try:
        sipo = algo.train()["sipo"]
        assert math.isfinite(sipo["D_1"]) and sipo["lambda_1"] > 0.1
    finally:
        algo.stop()
