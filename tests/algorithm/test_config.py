import dataclasses
import inspect
import pickle
import re

import pytest

from rllib_sipo import SIPOConfig
from rllib_sipo.algorithm.settings import SIPO_SETTING_NAMES, SIPOSettings
from tests.algorithm.helpers import tiny_config


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"diversity_measure": "kl"}, r"diversity_measure='kl' is invalid: it must be one of \['rbf', 'wd'\]"),
        ({"rbf_reward_form": "exp"}, "rbf_reward_form='exp' is invalid"),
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
    assert "Table 12" in entries["lambda_lr"] and "Eq. 7" in entries["diversity_measure"]


def test_training_sets_sipo_settings_and_forwards_ppo_ones():
    config = SIPOConfig().training(delta=0.3, archives=("a.parquet",), lr=1e-3, lambda_=0.9)
    assert (config.delta, config.archives, config.lr, config.lambda_) == (0.3, ["a.parquet"], 1e-3, 0.9)
    assert config.alpha == SIPOSettings().alpha  # not provided = unchanged
    with pytest.raises(TypeError, match="deltaa"):
        SIPOConfig().training(deltaa=0.3)


# --- Settings that follow from SIPO's: the lookback for stacking, the shared policy. ------------------


def test_lookback_follows_state_stack_and_keeps_the_users_value():
    """The env runners' lookback is max(user's value, state_stack - 1), read, never written: breaking
    the derivation (e.g. returning the user's value) fails the first assert; writing the derived
    value back fails the round trip (state_stack=1 would keep 7)."""
    config = SIPOConfig()
    assert config.episode_lookback_horizon == 3  # the default state_stack=4 works with no user action
    config.training(state_stack=8)
    assert config.episode_lookback_horizon == 7
    assert config.to_dict()["episode_lookback_horizon"] == 1 == config.get_state()["episode_lookback_horizon"]
    config.training(state_stack=1)
    assert config.episode_lookback_horizon == 1
    config.env_runners(episode_lookback_horizon=5)
    assert config.episode_lookback_horizon == 5
    config.training(state_stack=10)
    for copy_ in (
        SIPOConfig.from_state(config.get_state()),
        SIPOConfig().update_from_dict(config.to_dict()),  # Tune trials and YAML config blocks
        pickle.loads(pickle.dumps(config)),
        config.copy(),
    ):
        assert copy_.episode_lookback_horizon == 9 and copy_.__dict__["episode_lookback_horizon"] == 5


def test_shared_policy_maps_every_agent_to_one_module_without_touching_multi_agent():
    """Fails if shared_policy stopped deriving policies/mapping (e.g. drop the descriptors) or if
    the derived values leaked into the stored multi_agent() section."""
    from ray.rllib.core import DEFAULT_POLICY_ID

    config = SIPOConfig().training(shared_policy="shared")
    assert set(config.policies) == {"shared"} and config.is_multi_agent
    assert config.policy_mapping_fn("agent_0", None) == config.policy_mapping_fn("agent_7", None) == "shared"
    assert set(config.get_state()["policies"]) == {DEFAULT_POLICY_ID}  # the user's (default) value
    for copy_ in (
        SIPOConfig.from_state(config.get_state()),
        SIPOConfig().update_from_dict(config.to_dict()),
        pickle.loads(pickle.dumps(config)),
    ):
        assert set(copy_.policies) == {"shared"} and copy_.policy_mapping_fn("a", None) == "shared"
    config.training(shared_policy=None)
    assert set(config.policies) == {DEFAULT_POLICY_ID} and not config.is_multi_agent

    with pytest.raises(ValueError, match=r"shared_policy='s' maps every agent to one module, but .*\['a', 'b'\]"):
        SIPOConfig().multi_agent(policies={"a", "b"}).training(shared_policy="s").validate()
    SIPOConfig().multi_agent(policies={"s"}).training(shared_policy="s").validate()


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
