"""SIPO's settings: one rule per setting (``check_settings``, no Ray), the same refusals from
``SIPOConfig.validate()``, and every setting surviving ``get_state``/``from_state`` and a checkpoint.

Seen failing: without ``SIPOConfig.get_state`` (RLlib's alone), the round-trip property test finds
``delta=-1`` coming back as ``None`` and the checkpoint test fails the same way; dropping a rule
from ``SETTING_RULES`` fails ``test_every_setting_has_a_rule``; each parametrized case was checked
against the rule it names by breaking that rule (e.g. ``strict=False`` for multiplier_max).
"""

import dataclasses
import inspect
import math
import pickle
import re

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rllib_sipo import SIPO, SIPOConfig
from rllib_sipo.algorithm.settings import (
    SETTING_RULES,
    SIPO_SETTING_NAMES,
    SIPOSettings,
    SIPOSettingsError,
    check_settings,
)
from tests.tiny import tiny_config

BAD_SETTINGS = [
    # (settings, the value as the message shows it, the rule, the fix)
    (
        {"diversity_measure": "kl"},
        "diversity_measure='kl'",
        r"one of \['rbf', 'wd', 'ce', 'mmd', 'dvd', 'smerl'\]",
        "set diversity_measure",
    ),
    (
        {"diversity_measure": "mmd", "rbf_estimator": "coreset"},
        "diversity_measure='mmd'",
        "only rbf_estimator='exact' computes",
        "set rbf_estimator='exact'",
    ),
    ({"constraint_mode": "gda"}, "constraint_mode='gda'", r"one of \['lagrangian', 'filter'\]", "set constraint_mode"),
    (
        {"constraint_mode": "filter", "diversity_measure": "mmd"},
        "constraint_mode='filter'",
        "has no threshold",
        "use constraint_mode='lagrangian'",
    ),
    (
        {"constraint_mode": "filter", "archives": ["a.parquet"], "delta": 1.0, "multiplier_init": 0.0},
        "constraint_mode='filter'",
        "intrinsic objective weighs nothing",
        "set multiplier_init > 0",
    ),
    (
        {"filter_intrinsic": "every"},
        "filter_intrinsic='every'",
        "only acts with constraint_mode='filter'",
        "set constraint_mode='filter', or drop filter_intrinsic",
    ),
    (
        {"action_novelty_form": "rspo"},
        "action_novelty_form='rspo'",
        "only acts with diversity_measure='ce'",
        "set diversity_measure='ce', or drop action_novelty_form",
    ),
    ({"rbf_reward_form": "exp"}, "rbf_reward_form='exp'", "one of", "set rbf_reward_form"),
    ({"alpha": -0.5}, "alpha=-0.5", "finite number >= 0", "alpha=0 trains unconstrained"),
    ({"alpha": True}, "alpha=True", "finite number >= 0", "pass a number"),
    ({"multiplier_max": -1.0}, "multiplier_max=-1.0", "finite number > 0", "set alpha=0"),
    ({"multiplier_max": 0}, "multiplier_max=0", "finite number > 0", "for unconstrained policies set alpha=0"),
    ({"multiplier_lr": -0.1}, "multiplier_lr=-0.1", "finite number > 0", "hold_multipliers=True"),
    ({"multiplier_lr": 0.0}, "multiplier_lr=0.0", "finite number > 0", "to keep the multipliers at multiplier_init"),
    (
        {"multiplier_init": 2.0, "multiplier_max": 1.0},
        "multiplier_init=2.0",
        r"lie in \[0, multiplier_max=1.0\]",
        "raise multiplier_max",
    ),
    ({"multiplier_init": -0.1}, "multiplier_init=-0.1", r"lie in \[0, multiplier_max", "lower multiplier_init"),
    ({"hold_multipliers": "yes"}, "hold_multipliers='yes'", "True or False", "hold_multipliers=True"),
    ({"hold_multipliers": 1}, "hold_multipliers=1", "True or False", "hold_multipliers=True"),
    ({"multiplier_warmup_iters": 2.0}, "multiplier_warmup_iters=2.0", "an int >= 0", "pass an int"),
    ({"multiplier_warmup_iters": -1}, "multiplier_warmup_iters=-1", "an int >= 0", "pass an int"),
    ({"state_stack": 0}, "state_stack=0", "an int >= 1", "paper Sec. 5.2"),
    ({"state_stack": 4.0}, "state_stack=4.0", "an int >= 1", "pass an int such as 4"),
    ({"rbf_chunk_size": 512.5}, "rbf_chunk_size=512.5", "an int >= 1", "1024"),
    ({"rbf_chunk_size": 0}, "rbf_chunk_size=0", "an int >= 1", "1024"),
    ({"rbf_estimator": "rff"}, "rbf_estimator='rff'", r"one of \['exact', 'coreset'\]", "set rbf_estimator"),
    ({"rbf_coreset_size": 0}, "rbf_coreset_size=0", "an int >= 1", "4096"),
    ({"rbf_sigma2": 0.0}, "rbf_sigma2=0.0", "> 0 or None", "pass a number > 0"),
    ({"rbf_variance_per_dim": float("nan")}, "rbf_variance_per_dim=nan", "finite number > 0", "Table 9"),
    ({"wd_clip": 0.0}, "wd_clip=0.0", "finite number > 0", "Sec. 5.2"),
    (
        {"diversity_measure": "wd", "wd_estimator": "lp"},
        "wd_estimator='lp'",
        r"one of \['critic', 'exact'\]",
        "set wd_estimator",
    ),
    (
        {"wd_estimator": "exact"},
        "wd_estimator='exact'",
        "only acts with diversity_measure='wd'",
        "set diversity_measure='wd', or drop wd_estimator",
    ),
    ({"wd_critic_lr": float("inf")}, "wd_critic_lr=inf", "finite number > 0", "Table 12"),
    ({"wd_critic_hidden": [64, 0]}, "wd_critic_hidden=[64, 0]", "list of positive ints", "[64, 64]"),
    ({"wd_critic_hidden": 64}, "wd_critic_hidden=64", "list of positive ints", "[64, 64]"),
    ({"intrinsic_reward_horizon": 0}, "intrinsic_reward_horizon=0", "finite number > 0", "1 = no scaling"),
    (  # the authors' log form (the default) has no 1/H
        {"intrinsic_reward_horizon": 40.0},
        "intrinsic_reward_horizon=40.0",
        r"only the paper forms .*\(rbf_reward_form='log'.* would be ignored",
        "set rbf_reward_form='paper'",
    ),
    (
        {"diversity_measure": "wd", "wd_reward_form": "td", "intrinsic_reward_horizon": 10.0},
        "intrinsic_reward_horizon=10.0",
        r"diversity_measure='wd' .*wd_reward_form='td'\) it would be ignored",
        "wd_reward_form='paper'",
    ),
    ({"value_norm_decay": 1.0}, "value_norm_decay=1.0", "finite number >= 0 and < 1", "0.99"),
    ({"diversity_features": "obs"}, "diversity_features='obs'", "is not a feature spec", "info:KEY"),
    ({"diversity_features": [-5]}, "diversity_features=[-5]", "index -5 is negative", "use indices >= 0"),
    ({"feature_bounds": [[0, 0], [1]]}, "feature_bounds=", "two lists of equal length", "one finite bound"),
    ({"feature_bounds": [[2.0], [1.0]]}, "feature_bounds=", "low bound must be <= its high", "low <= high"),
    ({"archives": "a.parquet"}, "archives='a.parquet'", "list of archive paths", "or [] for the first"),
    ({"archives": ["a.parquet"]}, "delta=None", r"with 1 archive\(s\) .* needs a number", "App. B.6"),
    ({"archive_max_states": 0}, "archive_max_states=0", "an int >= 1 or None", "20000"),
    ({"diversity_quantile": 1.0}, "diversity_quantile=1.0", "> 0 and < 1 or None", "median episode"),
    ({"intrinsic_reward_cap": 0.5}, "intrinsic_reward_cap=0.5", "a number >= 1", "not paid"),
    (
        {"intrinsic_reward_cap": 2, "rbf_reward_form": "paper", "delta": -0.1},
        "intrinsic_reward_cap=2",
        "grows from 0",
        "rbf_reward_form 'log'",
    ),
    ({"intrinsic_min_return": "high"}, "intrinsic_min_return='high'", "a finite number", "half way"),
    ({"multiplier_decrease_scale": 0}, "multiplier_decrease_scale=0", r"in \(0, 1\]", "Eq. 6's symmetric step"),
    ({"multiplier_decrease_scale": 1.5}, "multiplier_decrease_scale=1.5", r"in \(0, 1\]", "10x slower"),
    ({"shared_policy": ""}, "shared_policy=''", "None or a non-empty module id", "shared_policy='shared'"),
    ({"shared_policy": 3}, "shared_policy=3", "None or a non-empty module id", "or None"),
    ({"delta": "1.5"}, "delta='1.5'", "finite number", "pass e.g. 1.5"),
    ({"delta": -1}, "delta=-1", "rbf_reward_form='log' .* never acts", "pass delta > 0"),
    ({"delta": 0.0}, "delta=0.0", "rbf_reward_form='log'", "rbf_reward_form='paper' for a negative"),
    ({"delta": 0, "rbf_reward_form": "paper"}, "delta=0", "'paper' .* is never met", "pass delta < 0"),
    ({"delta": 0.5, "rbf_reward_form": "paper"}, "delta=0.5", "sits at multiplier_max", "rbf_reward_form='log'"),
    (
        {"wd_clip": 0.05},
        "wd_clip=0.05",
        "only acts with diversity_measure='wd', wd_estimator='critic'",
        "or drop wd_clip",
    ),
    (
        {"wd_critic_lr": 1e-3, "diversity_measure": "wd", "wd_estimator": "exact"},
        "wd_critic_lr=0.001",
        "and wd_estimator='exact', so it would be ignored",
        "wd_estimator='critic'",
    ),
    ({"rbf_coreset_size": 512}, "rbf_coreset_size=512", "only acts with rbf_estimator='coreset'", "or drop"),
    (
        {"diversity_aggregate": "excess", "constraint_mode": "filter", "multiplier_init": 1.0},
        "diversity_aggregate='excess'",
        "under the Lagrangian, and constraint_mode='filter'",
        "diversity_aggregate='mean'",
    ),
]


@pytest.mark.parametrize("settings_, value, rule, fix", BAD_SETTINGS, ids=[str(c[0]) for c in BAD_SETTINGS])
def test_bad_settings_name_value_rule_and_fix(settings_, value, rule, fix):
    with pytest.raises(SIPOSettingsError) as error:
        check_settings(settings_)
    message = str(error.value)
    assert message.startswith("SIPOConfig: ") and value in message, message
    assert re.search(rule, message), message
    assert "Fix:" in message and fix in message.split("Fix:", 1)[1], message


@pytest.mark.parametrize("settings_", [BAD_SETTINGS[2][0], BAD_SETTINGS[5][0], BAD_SETTINGS[27][0]])
def test_the_config_refuses_what_check_settings_refuses(settings_):
    with pytest.raises(SIPOSettingsError) as via_config:
        tiny_config(**settings_).validate()
    with pytest.raises(SIPOSettingsError) as direct:
        check_settings(settings_)
    assert str(via_config.value) == str(direct.value)


def test_zeros_and_edges_that_mean_something_are_accepted():
    check_settings({})  # the defaults
    check_settings({"alpha": 0})  # repeated PPO: the benchmarks' baseline
    check_settings({"alpha": 0.0, "multiplier_init": 0, "multiplier_warmup_iters": 0, "value_norm_decay": 0.0})
    check_settings({"delta": 0.0, "diversity_measure": "wd"})  # WD forms take either sign
    check_settings({"delta": -1, "diversity_measure": "wd", "wd_reward_form": "td"})
    check_settings({"delta": -1, "rbf_reward_form": "paper", "archives": ["a.parquet"]})
    check_settings({"hold_multipliers": True, "multiplier_init": 0.2, "multiplier_max": 1e9, "shared_policy": "shared"})
    check_settings({"diversity_features": [0, 5], "feature_bounds": [[0.0, 1.0], [0.0, 2.0]], "state_stack": 1})
    check_settings(
        {"wd_critic_hidden": (32,), "diversity_measure": "wd", "archive_max_states": None, "rbf_sigma2": None}
    )
    check_settings({"wd_critic_hidden": [64, 64]})  # the default, as YAML writes it: not refused for SIPO-RBF


def test_unknown_names_are_refused_with_the_closest_ones():
    with pytest.raises(SIPOSettingsError, match=r"unknown SIPO setting 'dleta'. Did you mean 'delta'"):
        check_settings({"dleta": 1.0})


def test_every_setting_has_a_rule():
    assert set(SETTING_RULES) == set(SIPO_SETTING_NAMES)


def test_archives_need_matching_features(two_archives):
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
    config.validate()
    assert config.episode_lookback_horizon >= 5


# --- training(): RLlib's keyword style, one documented parameter per setting. -------------------------


def _args_block_entries(docstring: str) -> dict:
    """``{name: text}`` of the Google-style ``Args:`` block (entries are indented one level)."""
    lines = inspect.cleandoc(docstring).splitlines()
    start = lines.index("Args:") + 1
    entries, name = {}, None
    for line in lines[start:]:
        if line and not line.startswith(" "):
            break  # the next section (Returns:)
        match = re.match(r"^ {4}(\*\*\w+|\w+): (.*)$", line)
        if match:
            name = match.group(1)
            entries[name] = match.group(2)
        elif name and line.startswith(" " * 8):
            entries[name] += " " + line.strip()
    return entries


def test_training_signature_and_args_block_list_every_setting():
    """Fails when a SIPOSettings field has no training() keyword, no Args entry, another type, or a
    default other than NotProvided (e.g. delete ``alpha`` from the signature or from the docstring)."""
    from ray.rllib.algorithms.algorithm_config import NotProvided

    parameters = inspect.signature(SIPOConfig.training).parameters
    sipo = [p for p in parameters.values() if p.name in SIPO_SETTING_NAMES]
    assert [p.name for p in sipo] == list(SIPO_SETTING_NAMES)
    fields = {f.name: f for f in dataclasses.fields(SIPOSettings)}
    for parameter in sipo:
        assert parameter.kind is inspect.Parameter.KEYWORD_ONLY, parameter.name
        assert parameter.default is NotProvided, parameter.name
        assert parameter.annotation == fields[parameter.name].type, parameter.name
    assert [p.name for p in parameters.values()][-1] == "kwargs"  # the rest goes to PPOConfig.training

    entries = _args_block_entries(SIPOConfig.training.__doc__)
    assert set(entries) == set(SIPO_SETTING_NAMES) | {"**kwargs"}
    assert all(len(text) > 20 for text in entries.values()), entries
    assert "Table 12" in entries["multiplier_lr"] and "Eq. 7" in entries["diversity_measure"]


def test_training_sets_sipo_settings_and_forwards_ppo_ones():
    config = SIPOConfig().training(delta=0.3, archives=("a.parquet",), lr=1e-3, lambda_=0.9)
    assert (config.delta, config.archives, config.lr, config.lambda_) == (0.3, ["a.parquet"], 1e-3, 0.9)
    assert config.alpha == SIPOSettings().alpha  # not provided = unchanged
    with pytest.raises(TypeError, match="deltaa"):
        SIPOConfig().training(deltaa=0.3)


# --- Settings that follow from SIPO's: the lookback for stacking, the shared policy. ------------------


def test_lookback_follows_state_stack_and_keeps_the_users_value():
    """validate() sets the env runners' lookback to max(user's value, state_stack - 1) and keeps the
    user's value for to_dict/get_state: breaking the derivation (e.g. keeping the user's value) fails
    the first assert; reporting the derived value fails the round trip (state_stack=1 would keep 7)."""
    config = SIPOConfig()
    assert config.episode_lookback_horizon == 1  # RLlib's default until validate() derives
    config.validate()
    assert config.episode_lookback_horizon == 3  # the default state_stack=4 works with no user action
    config.training(state_stack=8).validate()
    assert config.episode_lookback_horizon == 7 and config.user_setting("episode_lookback_horizon") == 1
    assert config.to_dict()["episode_lookback_horizon"] == 1 == config.get_state()["episode_lookback_horizon"]
    assert config.episode_lookback_horizon == 7  # to_dict/get_state put the derived value back
    config.training(state_stack=1).validate()
    assert config.episode_lookback_horizon == 1
    config.env_runners(episode_lookback_horizon=5)
    config.validate()
    assert config.episode_lookback_horizon == 5
    config.training(state_stack=10).validate()
    for copy_ in (
        SIPOConfig.from_state(config.get_state()),
        SIPOConfig().update_from_dict(config.to_dict()),  # Tune trials and YAML config blocks
        pickle.loads(pickle.dumps(config)),
        config.copy(),
    ):
        assert copy_.user_setting("episode_lookback_horizon") == 5
        copy_.validate()
        assert copy_.episode_lookback_horizon == 9
        copy_.training(state_stack=3).validate()  # a copy derives from its own current settings
        assert copy_.episode_lookback_horizon == 5


def test_shared_policy_maps_every_agent_to_one_module_without_touching_multi_agent():
    """Fails if validate() stopped deriving policies/mapping from shared_policy or if the derived
    values leaked into what to_dict/get_state report as the user's multi_agent() section."""
    from ray.rllib.core import DEFAULT_POLICY_ID

    config = SIPOConfig().training(shared_policy="shared")
    config.validate()
    assert set(config.policies) == {"shared"} and config.is_multi_agent
    assert config.policy_mapping_fn("agent_0", None) == config.policy_mapping_fn("agent_7", None) == "shared"
    assert set(config.get_state()["policies"]) == {DEFAULT_POLICY_ID}  # the user's (default) value
    for copy_ in (
        SIPOConfig.from_state(config.get_state()),
        SIPOConfig().update_from_dict(config.to_dict()),
        pickle.loads(pickle.dumps(config)),
    ):
        copy_.validate()
        assert set(copy_.policies) == {"shared"} and copy_.policy_mapping_fn("a", None) == "shared"
    config.training(shared_policy=None).validate()
    assert set(config.policies) == {DEFAULT_POLICY_ID} and not config.is_multi_agent

    with pytest.raises(ValueError, match=r"shared_policy='s' maps every agent to one module, but .*\['a', 'b'\]"):
        SIPOConfig().multi_agent(policies={"a", "b"}).training(shared_policy="s").validate()
    SIPOConfig().multi_agent(policies={"s"}).training(shared_policy="s").validate()


def test_a_setting_changed_after_validate_is_the_users_again():
    """multi_agent(policies=...) after validate() replaces the derived value: it is what the next
    validate() derives from (here: the user's modules, shared_policy off)."""
    config = SIPOConfig().training(shared_policy="shared")
    config.validate()
    config.training(shared_policy=None).multi_agent(
        policies={"a", "b"}, policy_mapping_fn=lambda agent_id, episode, **kw: "a"
    )
    assert set(config.user_setting("policies")) == {"a", "b"}
    config.validate()
    assert set(config.policies) == {"a", "b"} and config.policy_mapping_fn("x", None) == "a"


def test_sipo_config_declares_no_descriptor_over_rllib_attributes():
    """RLlib's own attributes stay plain instance attributes: a data descriptor over one (as SIPO's
    derived settings once were) breaks when RLlib changes how it stores it; the derivation is
    explicit, in validate(). (Properties RLlib itself declares, overridden, are fine.)"""
    from ray.rllib.algorithms.ppo import PPOConfig

    rllib_names = set(vars(PPOConfig())) | {n for c in PPOConfig.__mro__ for n in vars(c)}
    shadowing = {
        name
        for name, value in vars(SIPOConfig).items()
        if name in rllib_names and hasattr(value, "__set__") and not isinstance(value, property)
    }
    assert not shadowing, shadowing


# --- Archive metadata: read once per list of paths. -------------------------------------------------


def test_validate_reads_each_archive_footer_once(two_archives, monkeypatch):
    """validate() and the model config reuse the metadata read for the same paths; new paths are
    read again; the cache stays out of get_state/to_dict. Without the cache the count is 3 x 2."""
    from rllib_sipo.algorithm import sipo

    reads = []
    real = sipo.read_archive_metadata
    monkeypatch.setattr(sipo, "read_archive_metadata", lambda path: reads.append(path) or real(path))
    config = tiny_config(archives=two_archives, delta=1.0)
    for _ in range(3):
        config.validate()
    assert config.model_config["sipo_feature_dim"] == 8
    assert reads == list(two_archives)
    config.training(archives=two_archives[:1])
    config.validate()
    assert reads == list(two_archives) + list(two_archives[:1])
    assert "_sipo_archive_metadata_cache" in vars(config)
    assert "_sipo_archive_metadata_cache" not in config.get_state()
    assert "_sipo_archive_metadata_cache" not in config.to_dict()
    SIPOConfig.from_state(config.get_state()).validate()  # a restored config reads the files again
    assert len(reads) == 4


# --- Every setting survives get_state / from_state and a checkpoint. -----------------------------------------
#: Values to try per setting: negative, zero, large and None wherever the setting allows them, with
#: the settings a value needs beside it (e.g. a negative delta needs the "paper" RBF form).
EDGE = st.sampled_from([-1, -1.0, 0, 0.0, 1, 1.0, 1e12, -1e12])
PAPER = {"rbf_reward_form": "paper"}
WD_CRITIC = {"diversity_measure": "wd"}  # the WD critic's settings act only with it (wd_estimator: critic, the default)
#: DvD's settings act only with it, and DvD needs a population and episode-end rewards.
DVD = {
    "diversity_measure": "dvd",
    "pbt_members": 2,
    "intrinsic_reward_at": "episode_end",
    "feature_normalization": "none",
}
#: What SMERL needs beside its own settings (tests/algorithm/test_smerl.py tests its refusals).
SMERL_COMPANIONS = {
    "diversity_measure": "smerl",
    "smerl_latents": 3,
    "smerl_return_threshold": 0.9,
    "diversity_features": [0, 1],
    "feature_normalization": "none",
}
VALUES = {
    "diversity_measure": st.sampled_from(["rbf", "wd", "ce", "mmd"]).map(lambda v: ({"diversity_measure": v}, {})),
    "constraint_mode": st.sampled_from(["lagrangian", "filter"]).map(lambda v: ({"constraint_mode": v}, {})),
    "filter_intrinsic": st.sampled_from(["rejected", "rejection_rate", "every"]).map(
        lambda v: ({"filter_intrinsic": v}, {"constraint_mode": "filter"})
    ),
    "action_novelty_form": st.sampled_from(["nll", "rspo"]).map(
        lambda v: ({"action_novelty_form": v}, {"diversity_measure": "ce"})
    ),
    "archive_policy_checkpoints": st.lists(st.text(min_size=1, max_size=20), min_size=1, max_size=3).map(
        lambda v: (
            {"archive_policy_checkpoints": v},
            {"diversity_measure": "ce", "delta": 3.8, "archives": [f"a{i}.parquet" for i in range(len(v))]},
        )
    ),
    "delta": st.one_of(st.none(), EDGE, st.floats(allow_nan=False, allow_infinity=False), st.just("auto")).map(
        lambda v: ({"delta": v}, {"diversity_measure": "wd"})
    ),
    "alpha": st.one_of(EDGE.filter(lambda v: v >= 0), st.floats(0, 1e12), st.just("auto")).map(
        lambda v: ({"alpha": v}, {})
    ),
    "multiplier_max": st.one_of(EDGE.filter(lambda v: v > 0), st.floats(1e-9, 1e12)).map(
        lambda v: ({"multiplier_max": v}, {})
    ),
    "multiplier_lr": st.one_of(EDGE.filter(lambda v: v > 0), st.floats(1e-9, 1e12)).map(
        lambda v: ({"multiplier_lr": v}, {})
    ),
    "multiplier_init": st.one_of(EDGE.filter(lambda v: v >= 0), st.floats(0, 1e12)).map(
        lambda v: ({"multiplier_init": v}, {"multiplier_max": 1e12})
    ),
    "hold_multipliers": st.booleans().map(lambda v: ({"hold_multipliers": v}, {})),
    "multiplier_lr_scale": st.sampled_from(["absolute", "delta"]).map(lambda v: ({"multiplier_lr_scale": v}, {})),
    "multiplier_decrease_scale": st.one_of(st.just(1), st.just(1.0), st.floats(1e-9, 1.0)).map(
        lambda v: ({"multiplier_decrease_scale": v}, {})
    ),
    "diversity_aggregate": st.sampled_from(["sum", "mean", "excess"]).map(lambda v: ({"diversity_aggregate": v}, {})),
    "intrinsic_reward_cap": st.one_of(st.none(), st.just(1), st.floats(1.0, 1e12)).map(
        lambda v: ({"intrinsic_reward_cap": v}, {})
    ),
    "intrinsic_min_return": st.one_of(st.none(), st.floats(-1e12, 1e12)).map(
        lambda v: ({"intrinsic_min_return": v}, {})
    ),
    "diversity_quantile": st.one_of(st.none(), st.floats(1e-9, 0.999999)).map(
        lambda v: ({"diversity_quantile": v}, {})
    ),
    "archive_start_fraction": st.one_of(st.just(0), st.just(0.0), st.floats(0, 0.999999)).map(
        lambda v: ({"archive_start_fraction": v}, {})
    ),
    "multiplier_warmup_iters": st.integers(0, 2**40).map(lambda v: ({"multiplier_warmup_iters": v}, {})),
    "rbf_sigma2": st.one_of(st.none(), st.floats(1e-12, 1e12)).map(lambda v: ({"rbf_sigma2": v}, {})),
    "rbf_variance_per_dim": st.floats(1e-12, 1e12).map(lambda v: ({"rbf_variance_per_dim": v}, {})),
    "rbf_reward_form": st.sampled_from(["paper", "log"]).map(lambda v: ({"rbf_reward_form": v}, {})),
    "rbf_chunk_size": st.integers(1, 2**40).map(lambda v: ({"rbf_chunk_size": v}, {})),
    "rbf_estimator": st.sampled_from(["exact", "coreset"]).map(lambda v: ({"rbf_estimator": v}, {})),
    "rbf_coreset_size": st.integers(1, 2**40).map(lambda v: ({"rbf_coreset_size": v}, {"rbf_estimator": "coreset"})),
    "wd_critic_lr": st.floats(1e-12, 1e12).map(lambda v: ({"wd_critic_lr": v}, WD_CRITIC)),
    "wd_clip": st.floats(1e-12, 1e12).map(lambda v: ({"wd_clip": v}, WD_CRITIC)),
    "wd_critic_hidden": st.lists(st.integers(1, 4096), max_size=4).map(lambda v: ({"wd_critic_hidden": v}, WD_CRITIC)),
    "wd_reward_form": st.sampled_from(["paper", "td"]).map(lambda v: ({"wd_reward_form": v}, {})),
    "wd_estimator": st.sampled_from(["critic", "exact"]).map(
        lambda v: ({"wd_estimator": v}, {"diversity_measure": "wd"})
    ),
    "intrinsic_reward_horizon": st.floats(1e-12, 1e12).map(lambda v: ({"intrinsic_reward_horizon": v}, PAPER)),
    "value_norm_decay": st.one_of(st.just(0), st.just(0.0), st.floats(0, 0.999999)).map(
        lambda v: ({"value_norm_decay": v}, {})
    ),
    "intrinsic_reward_at": st.sampled_from(["every_step", "episode_end"]).map(
        lambda v: ({"intrinsic_reward_at": v}, {})
    ),
    "diversity_features": st.one_of(
        st.none(), st.lists(st.integers(0, 2**31), min_size=1, max_size=5), st.just("info:global_state")
    ).map(lambda v: ({"diversity_features": v}, {})),
    "feature_normalization": st.sampled_from(["minmax", "none"]).map(lambda v: ({"feature_normalization": v}, {})),
    "feature_bounds": st.one_of(
        st.none(), st.lists(st.floats(-1e12, 0), min_size=1, max_size=4).map(lambda lo: [lo, [-x for x in lo]])
    ).map(lambda v: ({"feature_bounds": v}, {})),
    "state_stack": st.integers(1, 64).map(lambda v: ({"state_stack": v}, {})),
    "archives": st.lists(st.text(min_size=1, max_size=20), max_size=3).map(
        lambda v: ({"archives": v}, {"delta": -1, **PAPER})
    ),
    "archive_max_states": st.one_of(st.none(), st.integers(1, 2**40)).map(lambda v: ({"archive_max_states": v}, {})),
    "shared_policy": st.one_of(st.none(), st.text(min_size=1, max_size=10)).map(lambda v: ({"shared_policy": v}, {})),
    "pbt_members": st.one_of(st.just(0), st.integers(2, 64)).map(
        lambda v: ({"pbt_members": v}, {"delta": 1.0, "feature_normalization": "none"})
    ),
    "dvd_embedding": st.sampled_from(["actions", "states"]).map(lambda v: ({"dvd_embedding": v}, DVD)),
    "dvd_horizon": st.one_of(st.none(), st.integers(1, 2**40)).map(lambda v: ({"dvd_horizon": v}, DVD)),
    "dvd_sigma2": st.one_of(st.none(), st.floats(1e-12, 1e12)).map(lambda v: ({"dvd_sigma2": v}, DVD)),
    "dvd_arms": st.lists(st.floats(0, 1e6), min_size=1, max_size=4).map(lambda v: ({"dvd_arms": v}, DVD)),
    "smerl_latents": st.integers(2, 64).map(lambda v: ({"smerl_latents": v}, SMERL_COMPANIONS)),
    "smerl_return_threshold": st.floats(-1e12, 1e12).map(
        lambda v: ({"smerl_return_threshold": v}, {**SMERL_COMPANIONS, "smerl_return_threshold": None})
    ),
    "recurrent_layer": st.sampled_from([None, "gru", "lstm"]).map(lambda v: ({"recurrent_layer": v}, {})),
}


def test_every_setting_has_round_trip_values():
    assert set(VALUES) == set(SIPO_SETTING_NAMES)


def _set(config, values):
    for name, value in values.items():
        setattr(config, name, value)  # what update_from_dict / training(...) store
    return config


def _same(a, b):
    return (a == b and type(a) is type(b)) or (isinstance(a, float) and math.isnan(a) and math.isnan(b))


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(SIPO_SETTING_NAMES).flatmap(lambda name: VALUES[name]))
def test_every_setting_survives_get_state_and_from_state(case):
    chosen, companions = case
    values = {**companions, **chosen}
    check_settings(values)
    config = _set(SIPOConfig(), values)
    # A checkpoint pickles get_state() (class_and_ctor_args.pkl); from_state rebuilds the config.
    restored = SIPOConfig.from_state(pickle.loads(pickle.dumps(config.get_state())))
    for name, value in values.items():
        assert _same(getattr(restored, name), value), (name, value, getattr(restored, name))


def test_edge_values_survive_a_checkpoint_restore(tmp_path):
    """A real save_to_path / from_checkpoint with negative, zero, large and None settings (delta=-1 included)."""
    values = {
        "delta": -1,
        "rbf_reward_form": "paper",
        "alpha": 0,
        "multiplier_init": 0.0,
        "multiplier_max": 1e12,
        "multiplier_warmup_iters": 0,
        "rbf_sigma2": None,
        "rbf_chunk_size": 2**40,
        "archive_max_states": None,
        "value_norm_decay": 0,
        "hold_multipliers": True,
    }
    algo = tiny_config(**values).build_algo()
    try:
        checkpoint = algo.save_to_path(str(tmp_path / "checkpoint"))
    finally:
        algo.stop()
    restored = SIPO.from_checkpoint(checkpoint)
    try:
        for name, value in values.items():
            assert _same(getattr(restored.config, name), value), (name, getattr(restored.config, name))
    finally:
        restored.stop()


def test_a_damaged_archive_stops_the_learners_build_with_an_archive_error(two_archives, tmp_path):
    """The learner reads every archive whole (read_archive): a changed value is refused, naming the file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from rllib_sipo.archives.format import ArchiveError

    path = str(tmp_path / "archive_1.parquet")
    table = pq.read_table(two_archives[0])
    observations = table.column("observation").to_pylist()
    observations[0] = [value + 1.0 for value in observations[0]]
    changed = table.set_column(
        table.column_names.index("observation"),
        "observation",
        pa.array(observations, type=table.schema.field("observation").type),
    )
    pq.write_table(changed.replace_schema_metadata(table.schema.metadata), path)
    config = tiny_config(archives=[path, two_archives[1]], delta=1.0)
    config.validate()  # the footer (metadata) is intact: only reading the states shows the change
    with pytest.raises(ArchiveError, match=r"\(policy 1\) is damaged: it fails its checksum") as error:
        config.build_algo()
    assert path in str(error.value)
