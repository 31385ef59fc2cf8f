"""With zero archives SIPO is exactly PPO (paper: iteration 1 is unconstrained RL): the same
advantages, value targets and loss as RLlib's own PPO learner on the same episodes and weights.

With archives, each head's targets are compared with RLlib's PPO learner on that head's reward
stream in ``test_reference_math.py``.
"""

import copy

import numpy as np
import pytest
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.evaluation.postprocessing import Postprocessing

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.connectors.multi_head_gae import combine_advantages
from tests.tiny import NAV_ENV_CONFIG, tiny_config


def _run_pipeline(algo, episodes):
    learner = algo.learner_group._learner
    batch = learner._learner_connector(
        rl_module=learner.module, batch={}, episodes=copy.deepcopy(episodes), shared_data={}, metrics=learner.metrics
    )
    return learner, batch[DEFAULT_MODULE_ID]


def test_zero_archives_gives_ppo_advantages_targets_and_loss(ray_session):
    sipo = tiny_config().build_algo()
    ppo_config = (
        PPOConfig()
        .environment("Navigation2D", env_config=dict(NAV_ENV_CONFIG))
        .env_runners(num_env_runners=0)
        .training(train_batch_size_per_learner=200, minibatch_size=100, num_epochs=1)
        .debugging(seed=7)
    )
    ppo = ppo_config.build_algo()
    try:
        # Same weights in both (SIPO's extra buffers are empty with zero archives).
        ppo_state = ppo.learner_group._learner.module[DEFAULT_MODULE_ID].state_dict()
        missing, unexpected = sipo.learner_group._learner.module[DEFAULT_MODULE_ID].load_state_dict(
            ppo_state, strict=False
        )
        assert not unexpected and all(k.startswith("sipo_") for k in missing)
        episodes = ppo.env_runner.sample(num_timesteps=200, explore=True)
        ppo_learner, ppo_batch = _run_pipeline(ppo, episodes)
        sipo_learner, sipo_batch = _run_pipeline(sipo, episodes)
        for column in (Postprocessing.ADVANTAGES, Postprocessing.VALUE_TARGETS):
            torch.testing.assert_close(sipo_batch[column], ppo_batch[column], rtol=1e-5, atol=1e-6)
        assert sipo_batch[C.MULTI_HEAD_VALUE_TARGETS].shape[-1] == 1
        losses = []
        for learner, batch, algo in ((ppo_learner, ppo_batch, ppo), (sipo_learner, sipo_batch, sipo)):
            module = learner.module[DEFAULT_MODULE_ID]
            fwd_out = module.forward_train(batch)
            losses.append(
                learner.compute_loss_for_module(
                    module_id=DEFAULT_MODULE_ID, config=algo.config, batch=batch, fwd_out=fwd_out
                ).item()
            )
        assert losses[0] == pytest.approx(losses[1], rel=1e-6)
    finally:
        sipo.stop()
        ppo.stop()


def test_combined_advantage_weights_heads_by_alpha_lambda_then_standardizes():
    adv = np.array([[1.0, 10.0, -4.0], [2.0, 0.0, 4.0], [3.0, 5.0, 0.0]])
    out = combine_advantages(adv, lambdas=[0.5, 0.25], alpha=2.0)
    raw = adv[:, 0] + 2.0 * (0.5 * adv[:, 1] + 0.25 * adv[:, 2])  # [9, 5, 8]
    np.testing.assert_allclose(out, (raw - raw.mean()) / raw.std(), rtol=1e-6)
