import pytest

from rllib_sipo import SIPOConfig
from rllib_sipo.algorithm.settings import SIPOSettings
from tests.algorithm.helpers import tiny_config


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"diversity_measure": "kl"}, r"diversity_measure='kl' is invalid: it must be one of \['rbf', 'wd'\]"),
        ({"rbf_reward_form": "exp"}, "rbf_reward_form='exp' is invalid"),
        ({"rbf_estimator": "rff"}, r"rbf_estimator='rff' is invalid: it must be one of \['exact', 'coreset'\]"),
        ({"rbf_coreset_size": 0}, r"rbf_coreset_size=0 is invalid: it must be an int >= 1"),
        ({"lambda_max": -1.0}, "lambda_max=-1.0 is invalid: it must be a number >= 0"),
        ({"lambda_init": 2.0, "lambda_max": 1.0}, r"lambda_init=2.0 is invalid: it must lie in \[0, lambda_max=1.0\]"),
        ({"wd_clip": 0.0}, "wd_clip=0.0 is invalid: it must be a number > 0"),
        ({"state_stack": 0}, r"state_stack=0 is invalid: it must be an int >= 1"),
        ({"diversity_features": "obs"}, "is not a feature spec"),
        ({"archive_max_states": 0}, "archive_max_states=0 is invalid"),
        ({"value_norm_decay": 1.0}, r"value_norm_decay=1.0 is invalid: it must lie in \[0, 1\)"),
    ],
)
def test_bad_settings_name_value_rule_and_fix(settings, message):
    with pytest.raises(ValueError, match=message):
        tiny_config(**settings).validate()


def test_archives_need_delta_and_matching_features(two_archives):
    with pytest.raises(ValueError, match=r"delta=None is invalid: .*2 archive\(s\).*App. B.6"):
        tiny_config(archives=two_archives).validate()
    with pytest.raises(ValueError, match="state_stack 4 != the config's 2"):
        tiny_config(archives=two_archives, delta=1.0, state_stack=2).validate()
    with pytest.raises(FileNotFoundError, match="does not exist"):
        tiny_config(archives=["/nonexistent/archive.parquet"], delta=1.0).validate()
    tiny_config(archives=two_archives, delta=1.0).validate()


def test_settings_are_plain_config_attributes_for_yaml_and_tune():
    config = SIPOConfig().update_from_dict({"delta": 0.3, "alpha": 0.5, "diversity_measure": "wd", "state_stack": 6})
    assert (config.delta, config.alpha, config.diversity_measure) == (0.3, 0.5, "wd")
    assert config.sipo_settings() == SIPOSettings(delta=0.3, alpha=0.5, diversity_measure="wd", state_stack=6)
    assert config.episode_lookback_horizon >= 5
    assert SIPOConfig().training(state_stack=8).episode_lookback_horizon == 7
