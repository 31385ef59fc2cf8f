"""The paper's GRU actor-critic (App. D.2: hidden size 64) trains with SIPO's multi-head critic.

``recurrent_layer`` is a SIPO setting; the old ``model_config`` key still works for one release and warns.
Seen failing: with the setting not passed into the module's ``model_config``, the encoder stays an MLP.
"""

import math
import warnings

import pytest

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.settings import SIPOSettingsError, check_settings
from tests.tiny import tiny_config

SMALL_RECURRENT = {"lstm_cell_size": 16, "max_seq_len": 10}


def _encoder_type_after_one_iteration(config) -> str:
    algo = config.build_algo()
    try:
        module = algo.learner_group._learner.module["default_policy"].unwrapped()
        sipo = algo.train()["sipo"]
        assert math.isfinite(sipo["diversity_1"]) and sipo["lambda_1"] > 0.1
        return type(module.encoder.actor_encoder).__name__
    finally:
        algo.stop()


@pytest.mark.parametrize("layer", ["gru", "lstm"])
def test_recurrent_module_trains_against_archives(two_archives, layer):
    config = tiny_config(
        delta=1e6, archives=two_archives, multiplier_lr=1e-7, multiplier_init=0.1, recurrent_layer=layer
    ).rl_module(model_config=SMALL_RECURRENT)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the setting itself does not warn
        config.validate()
    assert layer.upper() in _encoder_type_after_one_iteration(config).upper()


def test_the_old_model_config_key_still_works_and_names_the_setting(two_archives):
    config = tiny_config(delta=1e6, archives=two_archives, multiplier_lr=1e-7, multiplier_init=0.1).rl_module(
        model_config={"use_lstm": True, C.MODEL_RECURRENT_LAYER: "gru", **SMALL_RECURRENT}
    )
    with pytest.warns(DeprecationWarning, match=r"recurrent_layer='gru'"):
        config.validate()
    assert "GRU" in _encoder_type_after_one_iteration(config).upper()


def test_an_unknown_recurrent_layer_is_refused_with_the_choices():
    with pytest.raises(
        SIPOSettingsError, match=r"recurrent_layer='rnn' is invalid: it must be one of \['gru', 'lstm'\]"
    ):
        check_settings({"recurrent_layer": "rnn"})
    check_settings({"recurrent_layer": None})
