"""PPO/RLlib settings outside their range are refused by ``SIPOConfig.validate()`` (issue 27, item 7).

Seen failing before (RLlib 2.61 alone): ``lr=-1`` trained with a negative learning rate,
``train_batch_size_per_learner=0`` sampled one env step per iteration, ``gamma=1.5`` and
``num_epochs=0`` were accepted, ``alpha=1e308`` overflowed ``alpha * lambda`` once the constraint bound
(the policy loss was 0 from then on); a minibatch larger than the batch and a negative entropy
coefficient were refused only in RLlib's words, without the fix. The CLI refusals (exit 2 before Ray)
are in ``tests/test_cli_input_errors.py``.
"""

import re

import pytest
from ray.rllib.algorithms.ppo import PPOConfig

from rllib_sipo.algorithm.ppo_settings import PPO_SETTING_RULES, check_ppo_settings
from rllib_sipo.algorithm.settings import SIPOSettingsError
from tests.tiny import tiny_config

BAD = [
    # (settings as a YAML config sets them, the value as the message shows it, the rule, the fix)
    ({"lr": -1.0}, "lr=-1.0", "a finite number > 0", "a learning rate > 0"),
    ({"lr": 0}, "lr=0", "a finite number > 0", "a learning rate > 0"),
    ({"lr": float("nan")}, "lr=nan", "a finite number > 0", "a learning rate > 0"),
    ({"lr": [[100, 1e-3], [200, 1e-4]]}, "lr=[[100", "the first at timestep 0", "a schedule such as"),
    ({"lr": [[0, 1e-3], [200, -1e-4]]}, "lr=[[0", "values finite numbers >= 0", "a schedule such as"),
    ({"lr": [[0, 1e-3]]}, "lr=[[0, 0.001]]", "2 or more", "a schedule such as"),
    ({"train_batch_size_per_learner": 0}, "train_batch_size_per_learner=0", "an int >= 1", "e.g. 4000"),
    ({"train_batch_size_per_learner": 200.0}, "train_batch_size_per_learner=200.0", "an int >= 1", "e.g. 4000"),
    (
        {"train_batch_size_per_learner": None, "train_batch_size": -5},
        "train_batch_size=-5",
        "an int >= 1",
        "env steps per iteration",
    ),
    ({"minibatch_size": 0}, "minibatch_size=0", "an int >= 1", "e.g. 128"),
    ({"minibatch_size": 201}, "minibatch_size=201", "(train_batch_size_per_learner=200)", "at most 200"),
    (
        {"train_batch_size_per_learner": None, "train_batch_size": 64, "minibatch_size": 100},
        "minibatch_size=100",
        "(train_batch_size=64)",
        "raise train_batch_size",
    ),
    ({"num_epochs": 0}, "num_epochs=0", "an int >= 1", "e.g. 10"),
    ({"gamma": 1.5}, "gamma=1.5", ">= 0 and <= 1", "a discount in [0, 1]"),
    ({"gamma": -0.1}, "gamma=-0.1", ">= 0 and <= 1", "a discount in [0, 1]"),
    ({"lambda_": 2}, "lambda_=2", ">= 0 and <= 1", "a GAE lambda in [0, 1]"),
    ({"clip_param": 0}, "clip_param=0", "a finite number > 0", "epsilon > 0"),
    ({"vf_clip_param": -1.0}, "vf_clip_param=-1.0", "a finite number > 0", "value-loss clip > 0"),
    ({"entropy_coeff": -0.01}, "entropy_coeff=-0.01", "a finite number >= 0", "entropy bonus weight >= 0"),
    ({"entropy_coeff": "0.01"}, "entropy_coeff='0.01'", "a finite number >= 0", "entropy bonus weight >= 0"),
    ({"entropy_coeff": [[0, 0.01], [10, -0.01]]}, "entropy_coeff=[[0", "values finite numbers >= 0", "[[0, 0.01]"),
    ({"num_envs_per_env_runner": 0}, "num_envs_per_env_runner=0", "an int >= 1", "vectorized envs"),
    ({"num_env_runners": -1}, "num_env_runners=-1", "an int >= 0", "remote env runners"),
    ({"alpha": 1e308}, "alpha=1e+308", "alpha x multiplier_max = 1e+308", "an alpha of the scale"),
    ({"alpha": 1e38, "multiplier_max": 10.0}, "alpha=1e+38", "alpha x multiplier_max = 1e+39", "an alpha of the scale"),
]


def _config(settings):
    """The tiny config with ``settings`` applied as a YAML ``config:`` block applies them."""
    return tiny_config().update_from_dict(dict(settings))


@pytest.mark.parametrize("settings, shown, rule, fix", BAD, ids=[repr(case[0]) for case in BAD])
def test_a_setting_outside_its_range_is_refused_with_the_value_the_rule_and_the_fix(settings, shown, rule, fix):
    with pytest.raises(SIPOSettingsError) as caught:
        _config(settings).validate()
    message = str(caught.value)
    assert message.startswith(f"SIPOConfig: {shown}"), message
    assert rule in message and re.search(r"Fix: .*" + re.escape(fix), message), message


@pytest.mark.parametrize(
    "settings",
    [
        {"lr": [[0, 1e-3], [1000, 0.0]]},
        {"entropy_coeff": [[0, 0.01], [1000, 0.0]]},
        {"entropy_coeff": 0},
        {"gamma": 1, "lambda_": 0.0},
        {"minibatch_size": 200},
        {"minibatch_size": None},
        {"num_env_runners": 0, "num_envs_per_env_runner": 3},
        {"train_batch_size_per_learner": None, "train_batch_size": 200},
        {"alpha": 1e30},
        {"alpha": 0.0, "multiplier_max": 1e300},
        {"grad_clip": None},
    ],
)
def test_settings_at_the_edges_of_their_ranges_and_schedules_are_accepted(settings):
    _config(settings).validate()


def test_every_rule_names_a_ppo_config_attribute():
    """A typo in the table would check a name no config holds: nothing."""
    config = PPOConfig()
    for name in PPO_SETTING_RULES:
        assert hasattr(config, name), name
    check_ppo_settings({})


def test_rllib_s_switch_for_validation_errors_turns_these_off_too():
    config = _config({"lr": -1.0}).experimental(_validate_config=False)
    config.validate()
