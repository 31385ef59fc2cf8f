"""A tiny CE population (the paper's CE ablation) through the driver: policy 2's intrinsic rewards come
from policy 1's log-probabilities, read from the checkpoint the manifest records.

Seen to fail when the driver did not fill ``archive_policy_checkpoints`` (policy 2's config is refused:
"needs one checkpoint per archive") and when the learner scored with policy 2's own module (the rewards
then differ from policy 1's negative log-likelihoods).
"""

import copy
import math

import numpy as np
import pytest
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.archive_policies import archived_module_path
from rllib_sipo.population import driver
from rllib_sipo.population import manifest as M
from tests.algorithm.test_action_measures import _expected_rows
from tests.tiny import TINY

STOP = {"num_env_steps_sampled_lifetime": 400}
#: App. D.4's CE numbers (delta 3.8; alpha 1/1000 of a WD alpha of 1), every step scored, per-step mean D_j.
CE = {"diversity_measure": "ce", "intrinsic_reward_at": "every_step", "diversity_aggregate": "mean"}


@pytest.mark.slow
def test_ce_population_scores_policy_2_with_policy_1(ray_session, tmp_path):
    from ray.rllib.core.rl_module.rl_module import RLModule

    from rllib_sipo.algorithm.sipo import SIPO

    run_dir = str(tmp_path / "ce_run")
    config = {**TINY, **CE, "delta": 3.8, "alpha": 0.001}
    result = driver.train_population(config, 2, run_dir, STOP, archive_episodes=4, progress_output=False)
    first, second = result.policies
    assert first[M.STATUS] == second[M.STATUS] == M.STATUS_FINISHED
    assert "archive_policy_checkpoints" not in first[M.CONFIG] or first[M.CONFIG]["archive_policy_checkpoints"] == []
    assert second[M.CONFIG]["archive_policy_checkpoints"] == [first[M.CHECKPOINT_PATH]]
    assert math.isfinite(second[M.DIVERSITY]["1"])

    algo = SIPO.from_checkpoint(result.path(second[M.CHECKPOINT_PATH]))
    try:
        episodes = algo.env_runner.sample(num_timesteps=90, explore=True)
        learner = algo.learner_group._learner
        batch = learner._learner_connector(
            rl_module=learner.module, batch={}, episodes=copy.deepcopy(episodes), shared_data={}, metrics=None
        )[DEFAULT_MODULE_ID]
        policy_1 = RLModule.from_checkpoint(
            archived_module_path(result.path(first[M.CHECKPOINT_PATH]), DEFAULT_MODULE_ID)
        )
        own = learner.module[DEFAULT_MODULE_ID].unwrapped()
        mask = batch[Columns.LOSS_MASK].cpu().numpy().astype(bool)
        lengths = np.array([len(e) for e in episodes], dtype=np.float64)
        per_step = np.concatenate(_expected_rows(episodes, [policy_1]))
        # diversity_aggregate="mean": each step's reward is divided by its episode's length so far.
        divisors = np.repeat([e.t_started + len(e) for e in episodes], lengths.astype(int))[:, None]
        rewards = batch[C.INTRINSIC_REWARDS].cpu().numpy()[mask]
        np.testing.assert_allclose(rewards, per_step / divisors, rtol=1e-4, atol=1e-6)
        assert not np.allclose(rewards, np.concatenate(_expected_rows(episodes, [own])) / divisors, rtol=1e-3)
    finally:
        algo.stop()
