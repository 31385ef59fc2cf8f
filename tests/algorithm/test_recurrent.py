"""The paper's GRU actor-critic (App. D.2: hidden size 64) trains with SIPO's multi-head critic."""

import math

import pytest

from rllib_sipo.algorithm import constants as C
from tests.tiny import tiny_config


@pytest.mark.parametrize("layer", ["gru", "lstm"])
def test_recurrent_module_trains_against_archives(two_archives, layer):
    config = tiny_config(delta=1e6, archives=two_archives, lambda_lr=1e-7, lambda_init=0.1).rl_module(
        model_config={"use_lstm": True, "lstm_cell_size": 16, "max_seq_len": 10, C.MODEL_RECURRENT_LAYER: layer}
    )
    algo = config.build_algo()
    try:
        module = algo.learner_group._learner.module["default_policy"].unwrapped()
        encoder_type = type(module.encoder.actor_encoder).__name__
        assert layer.upper() in encoder_type.upper()
        sipo = algo.train()["sipo"]
        assert math.isfinite(sipo["D_1"]) and sipo["lambda_1"] > 0.1
    finally:
        algo.stop()
