"""The settings renamed in 0.1.0 (issue 28): every old name still works for one release, at every entry,
with a DeprecationWarning naming the new name; an old name beside its new one is refused; what the package
recorded itself (a checkpoint's config, Tune's trial params) maps silently.

Seen failing: without the mapping in ``SIPOConfig.training`` the old keyword is a ``TypeError`` from
PPO's ``training()``; without ``SIPOConfig.from_state`` a checkpoint's ``lambda_max=10`` came back as a
stray attribute beside the default ``multiplier_max=1``.
"""

import warnings

import pytest
import yaml

from rllib_sipo import SIPOConfig
from rllib_sipo.algorithm.settings import (
    DEPRECATED_SETTING_NAMES,
    SIPO_SETTING_NAMES,
    SIPOSettings,
    SIPOSettingsError,
    check_settings,
)
from rllib_sipo.baselines import method_config, method_settings
from rllib_sipo.population import experiment as X

#: A valid value, other than the default, for each renamed setting (old name -> value).
VALUES = {
    "lambda_init": 0.5,
    "lambda_max": 5.0,
    "lambda_lr": 0.3,
    "lambda_lr_scale": "delta",
    "lambda_decrease_scale": 0.25,
    "lambda_warmup_iters": 3,
    "fixed_lambda": True,
    "rbf_gamma": 0.05,
}
RENAMES = sorted(DEPRECATED_SETTING_NAMES.items())


def test_the_declaration_lists_each_rename_once_and_only_new_names_are_settings():
    assert set(VALUES) == set(DEPRECATED_SETTING_NAMES)
    assert len(set(DEPRECATED_SETTING_NAMES.values())) == len(DEPRECATED_SETTING_NAMES)
    for old, new in RENAMES:
        assert new in SIPO_SETTING_NAMES and old not in SIPO_SETTING_NAMES, (old, new)
        assert VALUES[old] != getattr(SIPOSettings(), new), old  # the test values differ from the defaults


@pytest.mark.parametrize("old, new", RENAMES)
def test_the_old_keyword_sets_the_new_setting_and_warns_naming_it(old, new):
    with pytest.warns(DeprecationWarning, match=rf"'{old}' is deprecated and is removed in the next release.*'{new}'"):
        config = SIPOConfig().training(**{old: VALUES[old]}, lr=1e-3)
    assert getattr(config, new) == getattr(SIPOConfig().training(**{new: VALUES[old]}), new) == VALUES[old]
    assert old not in vars(config) and config.lr == 1e-3  # no stray attribute; PPO's settings still apply
    assert config.sipo_settings() == SIPOConfig().training(**{new: VALUES[old]}).sipo_settings()


@pytest.mark.parametrize("old, new", RENAMES)
def test_the_new_keyword_does_not_warn(old, new):
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        assert getattr(SIPOConfig().training(**{new: VALUES[old]}), new) == VALUES[old]


@pytest.mark.parametrize("old, new", RENAMES)
def test_an_old_name_beside_its_new_one_is_refused_naming_both_and_the_fix(old, new):
    value = VALUES[old]
    message = rf"{old}={value!r} is invalid: it is the old name of {new}, which is given too.*Fix: drop {old}"
    with pytest.raises(SIPOSettingsError, match=message):
        SIPOConfig().training(**{old: value, new: value})
    with pytest.raises(X.ExperimentSpecError, match=message):
        X.build_sipo_config({old: value, new: value})
    with pytest.raises(X.ExperimentSpecError, match=rf"experiment 'e', config: {old}="):
        X.experiment_from_dict("e", {"config": {old: value, new: value}}, source="e.yaml")


@pytest.mark.parametrize("old, new", RENAMES)
def test_yaml_config_blocks_and_config_overrides_read_the_old_name(old, new, tmp_path):
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump({"old": {"env": "Navigation2D", "config": {old: VALUES[old]}}}))
    with pytest.warns(DeprecationWarning, match=rf"old.yaml: experiment 'old', config: the setting '{old}'.*'{new}'"):
        spec = X.load_experiment_file(str(path))
    assert spec.config == {new: VALUES[old], "env": "Navigation2D"}
    with pytest.warns(DeprecationWarning, match=rf"--config: the setting '{old}'"):
        overridden = X.apply_overrides(X.ExperimentSpec("e", {new: "from the file"}, {}), config={old: VALUES[old]})
    assert overridden.config == {new: VALUES[old]}  # the override replaces the file's value, under the new name
    with pytest.warns(DeprecationWarning, match=rf"'{old}'"):
        built = X.build_sipo_config({old: VALUES[old]})
    assert getattr(built, new) == VALUES[old]
    with pytest.warns(DeprecationWarning, match=rf"'{old}'"):
        assert X.config_to_dict({old: VALUES[old], "lr": 0.1}) == {new: VALUES[old], "lr": 0.1}  # train_population


def test_a_methods_defaults_give_way_to_an_old_name_as_to_the_new_one():
    with pytest.warns(DeprecationWarning, match="method='fix-l': the setting 'lambda_init'"):
        settings = method_settings("fix-l", lambda_init=0.5)
    assert (
        settings == method_settings("fix-l", multiplier_init=0.5) == {"multiplier_init": 0.5, "hold_multipliers": True}
    )
    with pytest.warns(DeprecationWarning, match="'fixed_lambda'"):
        with pytest.raises(ValueError, match=r"method='fix-l' is fix-L by hold_multipliers=True.*Fix: drop"):
            method_config("fix-l", {"fixed_lambda": False})


def test_a_checkpoints_and_tunes_recorded_old_names_are_read_silently():
    written = SIPOConfig().training(**{new: VALUES[old] for old, new in RENAMES})
    state, params = written.get_state(), written.to_dict()
    for old, new in RENAMES:  # as a config of the version before the rename recorded them
        state[old], params[old] = state.pop(new), params.pop(new)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        restored = SIPOConfig.from_state(state)  # Algorithm.from_checkpoint's path (ctor args with a class)
        from_params = SIPOConfig().update_from_dict(params)  # Tune's trial params
    for config in (restored, from_params):
        assert config.sipo_settings() == written.sipo_settings()
        assert not set(DEPRECATED_SETTING_NAMES) & set(vars(config))


def test_check_settings_names_the_new_name_of_an_old_one():
    with pytest.raises(
        SIPOSettingsError, match=r"unknown SIPO setting 'rbf_gamma'\. It is the old name of 'rbf_variance_per_dim'"
    ):
        check_settings({"rbf_gamma": 0.02})


def test_the_warning_points_at_the_users_call_however_deep_the_old_name_was_read():
    """Python shows a DeprecationWarning by default only where it points at ``__main__``: at the user's line."""
    with pytest.warns(DeprecationWarning) as caught:
        SIPOConfig().training(lambda_max=2.0)
        X.build_sipo_config({"lambda_lr": 0.5})  # read three calls down, in rllib_sipo.population.experiment
        method_settings("fix-l", lambda_init=0.4)
    assert [w.filename for w in caught] == [__file__] * 3
