"""Experiment specs: the classic ``rllib train file`` YAML plus a ``sipo:`` block, and config dicts.

Ray 2.61 removed the ``rllib`` command; ``rllib-sipo train file X.yaml`` reads the same files::

    navigation-sipo-rbf:            # experiment name: the run directory is <storage_path>/<name>
      run: SIPO                     # must be SIPO
      env: Navigation2D             # or config.env
      stop: {num_env_steps_sampled_lifetime: 20000}   # of each policy's training
      num_samples: 1                # Tune's: repeats of the search space (sweeps)
      checkpoint_config: {checkpoint_frequency: 5, num_to_keep: 2}
      config:                       # any SIPOConfig / PPOConfig key, as in classic rllib YAML
        env_config: {num_landmarks: 3}
        diversity_measure: rbf
        delta: {grid_search: [0.5, 1.0]}   # Tune search spaces: one population per sample
      sipo:                         # population settings (SIPOPopulationSettings)
        num_policies: 3
        archive_episodes: 20
        archive_explore: true
        max_concurrent: 2           # sweeps: populations trained at once (default 1)
        restart_infeasible: 3       # restarts per policy whose constraint is infeasible early (default 0)

Config dicts are applied with ``SIPOConfig().update_from_dict(...)`` (RLlib's classic path), except
the SIPO settings, which go through ``SIPOConfig.training(...)`` so derived settings (the episode
lookback needed by ``state_stack``) follow. Unknown keys are errors, not silently ignored attributes.
The old names of renamed settings (``lambda_max: 10``, :mod:`rllib_sipo.setting_names`) are read as
their new ones, with a DeprecationWarning, wherever a config enters: the YAML ``config:`` block,
``--config``, and the config dicts of ``train_population`` and ``train_sweep``.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import json
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional

from rllib_sipo.baselines.methods import METHOD_KEY, MethodError, expand_method
from rllib_sipo.diversity.diagnostics import DEFAULT_INFEASIBLE_STEPS
from rllib_sipo.population.stops import check_stop
from rllib_sipo.setting_names import SIPOSettingsError, renamed_settings

# --- Keys of one experiment in the YAML file. ---------------------------------------------------------
RUN = "run"
ENV = "env"
STOP = "stop"
CONFIG = "config"
SIPO_BLOCK = "sipo"
NUM_SAMPLES = "num_samples"
CHECKPOINT_CONFIG = "checkpoint_config"
STORAGE_PATH = "storage_path"
EXPERIMENT_KEYS = (RUN, ENV, STOP, CONFIG, SIPO_BLOCK, NUM_SAMPLES, CHECKPOINT_CONFIG, STORAGE_PATH)
RUN_NAME = "SIPO"

# --- Keys of ``checkpoint_config`` (Tune's CheckpointConfig names). --------------------------------
CHECKPOINT_FREQUENCY = "checkpoint_frequency"
NUM_TO_KEEP = "num_to_keep"
CHECKPOINT_AT_END = "checkpoint_at_end"
CHECKPOINT_KEYS = (CHECKPOINT_FREQUENCY, NUM_TO_KEEP, CHECKPOINT_AT_END)

# --- SIPOConfig keys the population layer reads or sets. ------------------------------------------
CONFIG_SEED = "seed"  # the base seed: policy i trains with seed + i - 1
#: Config keys naming RLlib callbacks, which may log metrics of their own (accepted as stop keys).
CALLBACK_KEYS = ("callbacks", "callbacks_class")
CONFIG_ARCHIVES = "archives"  # set by the driver: policy i uses archives 1..i-1
#: set by the driver for the action-based measures (diversity_measure="ce"): the checkpoints of policies 1..i-1
CONFIG_ARCHIVE_POLICY_CHECKPOINTS = "archive_policy_checkpoints"
CONFIG_DIVERSITY_MEASURE = "diversity_measure"
CONFIG_DELTA = "delta"
CONFIG_ALPHA = "alpha"
CONFIG_MODEL = "model_config"
#: Config keys the driver sets per policy; a user value would be silently replaced, so it is an error.
DRIVER_OWNED_KEYS = (CONFIG_ARCHIVES, CONFIG_ARCHIVE_POLICY_CHECKPOINTS)
GRID_SEARCH = "grid_search"

# --- Keys of the ``sipo:`` block (SIPOPopulationSettings fields) and their defaults. -----------------
NUM_POLICIES = "num_policies"
ARCHIVE_EPISODES = "archive_episodes"
ARCHIVE_EXPLORE = "archive_explore"
ARCHIVE_KEEP_OBSERVATIONS = "archive_keep_observations"
MAX_CONCURRENT = "max_concurrent"
RESTART_INFEASIBLE = "restart_infeasible"
RESTART_PATIENCE = "restart_patience"
SIPO_BLOCK_KEYS = (
    NUM_POLICIES,
    ARCHIVE_EPISODES,
    ARCHIVE_EXPLORE,
    ARCHIVE_KEEP_OBSERVATIONS,
    MAX_CONCURRENT,
    RESTART_INFEASIBLE,
    RESTART_PATIENCE,
)
DEFAULT_ARCHIVE_EPISODES = 20
DEFAULT_ARCHIVE_EXPLORE = True
DEFAULT_ARCHIVE_KEEP_OBSERVATIONS = True
DEFAULT_CHECKPOINT_FREQUENCY = 5
DEFAULT_CHECKPOINT_NUM_TO_KEEP = 2
DEFAULT_NUM_SAMPLES = 1
DEFAULT_MAX_CONCURRENT = 1
DEFAULT_RESTART_INFEASIBLE = 0
#: The infeasible diagnosis' run length (rllib_sipo.diversity.diagnostics): the same evidence ends an attempt.
DEFAULT_RESTART_PATIENCE = DEFAULT_INFEASIBLE_STEPS


class ExperimentSpecError(ValueError):
    """A YAML file, CLI option or config dict breaks a rule; the message names value, rule and fix."""


@dataclass
class SIPOPopulationSettings:
    """The ``sipo:`` block of an experiment: how many policies and how each archive is collected."""

    #: M, the number of policies trained one after another (paper Alg. 1). Required.
    num_policies: Optional[int] = None
    #: Episodes rolled out with each final policy to build its archive (Alg. 1 l. 30).
    archive_episodes: int = DEFAULT_ARCHIVE_EPISODES
    #: Sample actions (True, the policy's state distribution) or take the mode (False) when archiving.
    archive_explore: bool = DEFAULT_ARCHIVE_EXPLORE
    #: Also store raw observations and actions in the archive (for evaluation and plots).
    archive_keep_observations: bool = DEFAULT_ARCHIVE_KEEP_OBSERVATIONS
    #: Tune checkpoint every N training iterations (a killed policy's training resumes from the latest one).
    checkpoint_frequency: int = DEFAULT_CHECKPOINT_FREQUENCY
    #: Checkpoints kept per policy (the final one is always kept: it is the last written).
    checkpoint_num_to_keep: Optional[int] = DEFAULT_CHECKPOINT_NUM_TO_KEEP
    #: Sweeps: how many populations (samples) train at once, each in its own Ray task (1: one after another).
    max_concurrent: int = DEFAULT_MAX_CONCURRENT
    #: Restarts per policy at most when a constraint is infeasible early (rllib_sipo.population.restarts):
    #: the attempt is abandoned and the policy trains again from scratch with another seed, within its
    #: own budget. 0: never (the paper's Alg. 1).
    restart_infeasible: int = DEFAULT_RESTART_INFEASIBLE
    #: Iterations in a row with lambda_j at multiplier_max and D_j < delta that abandon an attempt.
    restart_patience: int = DEFAULT_RESTART_PATIENCE

    def validate(self) -> None:
        if self.num_policies is None:
            raise ExperimentSpecError(
                "num_policies is not set: a population needs M >= 1 policies. Fix: set sipo.num_policies in "
                "the YAML file or pass --num-policies M."
            )
        _require_int(NUM_POLICIES, self.num_policies, 1, "e.g. --num-policies 3")
        _require_int(ARCHIVE_EPISODES, self.archive_episodes, 1, f"e.g. sipo.{ARCHIVE_EPISODES}: 20")
        _require_bool(ARCHIVE_EXPLORE, self.archive_explore)
        _require_bool(ARCHIVE_KEEP_OBSERVATIONS, self.archive_keep_observations)
        _require_int(
            CHECKPOINT_FREQUENCY, self.checkpoint_frequency, 1, "e.g. checkpoint_config: {checkpoint_frequency: 5}"
        )
        if self.checkpoint_num_to_keep is not None:
            _require_int(NUM_TO_KEEP, self.checkpoint_num_to_keep, 1, "e.g. checkpoint_config: {num_to_keep: 2}")
        _require_int(MAX_CONCURRENT, self.max_concurrent, 1, f"--max-concurrent 4 or sipo.{MAX_CONCURRENT}: 4")
        _require_int(RESTART_INFEASIBLE, self.restart_infeasible, 0, f"sipo.{RESTART_INFEASIBLE}: 2 (0: off)")
        _require_int(RESTART_PATIENCE, self.restart_patience, 1, f"sipo.{RESTART_PATIENCE}: 5")

    def archive_settings(self) -> Dict[str, Any]:
        """The settings that change what an archive holds (compared on resume)."""
        return {
            ARCHIVE_EPISODES: self.archive_episodes,
            ARCHIVE_EXPLORE: self.archive_explore,
            ARCHIVE_KEEP_OBSERVATIONS: self.archive_keep_observations,
        }


@dataclass
class ExperimentSpec:
    """One experiment: a config dict (may hold Tune search spaces), a stop criterion, population settings."""

    name: str
    config: Dict[str, Any]
    stop: Dict[str, Any]
    settings: SIPOPopulationSettings = field(default_factory=SIPOPopulationSettings)
    num_samples: int = DEFAULT_NUM_SAMPLES
    storage_path: Optional[str] = None
    source: str = "<command line>"


def _require_int(name: str, value: Any, minimum: int, example: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ExperimentSpecError(
            f"{name}={value!r} is invalid: it must be an integer >= {minimum}. Fix: pass {example}."
        )


def _require_bool(name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise ExperimentSpecError(f"{name}={value!r} is invalid: it must be true or false. Fix: write {name}: true.")


def with_new_setting_names(config: Mapping[str, Any], where: str) -> Dict[str, Any]:
    """``config`` with the old names of renamed settings replaced by the new ones, each with a
    DeprecationWarning naming ``where``; an old name beside its new one is an :class:`ExperimentSpecError`."""
    try:
        return renamed_settings(config, where=where)
    except SIPOSettingsError as error:
        raise ExperimentSpecError(str(error)) from None


def _unknown_key_error(where: str, key: str, allowed, fix: str, list_allowed: bool = True) -> ExperimentSpecError:
    close = difflib.get_close_matches(str(key), [str(a) for a in allowed], n=3)
    hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
    listing = f" Allowed: {sorted(allowed)}." if list_allowed else ""
    return ExperimentSpecError(f"{where}: unknown key {key!r}.{hint}{listing} Fix: {fix}.")


def validate_stop(stop: Any, where: str = "stop", *, custom_metrics: bool = False) -> Dict[str, Any]:
    """A stop criterion is a non-empty dict ``{result key: threshold}`` (Tune stops at ``>=``) whose keys
    some result reports and whose budgets are > 0 (:func:`rllib_sipo.population.stops.check_stop`;
    ``custom_metrics``: the config names callbacks, whose own metrics are accepted as keys)."""
    ok = (
        isinstance(stop, Mapping)
        and stop
        and all(isinstance(k, str) and isinstance(v, (int, float)) and not isinstance(v, bool) for k, v in stop.items())
    )
    if not ok:
        raise ExperimentSpecError(
            f"{where}={stop!r} is invalid: it must be a non-empty mapping from a result key to a number "
            "(each policy's training stops when any key reaches its value). Fix: e.g. "
            "--stop '{\"num_env_steps_sampled_lifetime\": 20000}'."
        )
    try:
        check_stop(stop, where, custom_metrics=custom_metrics)
    except ValueError as error:
        raise ExperimentSpecError(str(error)) from None
    return dict(stop)


#: A valid value of each JSON option, for error messages (a stop criterion is not a config).
JSON_OPTION_EXAMPLES = {
    "--stop": '{"num_env_steps_sampled_lifetime": 20000}',
    "--config": '{"lr": 0.0003, "delta": 1.5}',
}


def parse_json_option(option: str, text: Optional[str]) -> Optional[Any]:
    """Parses a CLI JSON option (``--config``, ``--stop``) with an error that shows the text."""
    if text is None:
        return None
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise ExperimentSpecError(
            f"{option} {text!r} is not valid JSON ({error.msg} at column {error.colno}). Fix: quote it for the "
            f"shell and use double quotes inside, e.g. {option} '{JSON_OPTION_EXAMPLES.get(option, '{}')}'."
        ) from None


def deep_merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> Dict[str, Any]:
    """``base`` with ``overrides`` on top: nested dicts merge key by key, other values replace.

    A search-space dict (``{"grid_search": [...]}``) is a value, not a nested config: it replaces.
    """
    merged = copy.deepcopy(dict(base))
    for key, value in overrides.items():
        current = merged.get(key)
        if (
            isinstance(value, Mapping)
            and isinstance(current, Mapping)
            and GRID_SEARCH not in value
            and GRID_SEARCH not in current
        ):
            merged[key] = deep_merge(current, value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def load_experiment_file(path: str) -> ExperimentSpec:
    """Reads a classic ``rllib train file`` YAML (one experiment) with a ``sipo:`` block."""
    import yaml

    try:
        with open(path, encoding="utf-8") as handle:
            raw = yaml.safe_load(handle)
    except FileNotFoundError:
        raise ExperimentSpecError(
            f"Experiment file {path!r} does not exist. Fix: pass an existing YAML file, e.g. tuned_examples/navigation_quick.yaml."
        ) from None
    except yaml.YAMLError as error:
        raise ExperimentSpecError(f"Experiment file {path!r} is not valid YAML: {error}") from None
    if not isinstance(raw, Mapping) or len(raw) != 1:
        names = list(raw) if isinstance(raw, Mapping) else type(raw).__name__
        raise ExperimentSpecError(
            f"Experiment file {path!r} must hold exactly one experiment (a top-level name mapping to run/env/"
            f"stop/config/sipo), found {names!r}. Fix: one experiment per file, e.g. 'my-run: {{run: SIPO, ...}}'."
        )
    ((name, body),) = raw.items()
    if not isinstance(body, Mapping):
        raise ExperimentSpecError(
            f"{path}: experiment {name!r} must be a mapping with run/env/stop/config/sipo, got {body!r}."
        )
    return experiment_from_dict(str(name), body, source=path)


def experiment_from_dict(name: str, body: Mapping[str, Any], source: str = "<dict>") -> ExperimentSpec:
    """Validates one experiment's mapping (the value under the experiment name in the YAML)."""
    where = f"{source}: experiment {name!r}"
    for key in body:
        if key not in EXPERIMENT_KEYS:
            raise _unknown_key_error(where, key, EXPERIMENT_KEYS, "remove it or move it under config: / sipo:")
    run = body.get(RUN, RUN_NAME)
    if run != RUN_NAME:
        raise ExperimentSpecError(
            f"{where}: run={run!r} is not supported: rllib-sipo trains SIPO populations. Fix: set run: SIPO "
            "(a population with num_policies: 1 is plain PPO, since policy 1 has no archives)."
        )
    config = body.get(CONFIG) or {}
    if not isinstance(config, Mapping):
        raise ExperimentSpecError(
            f"{where}: config={config!r} must be a mapping of SIPOConfig keys. Fix: config: {{lr: 0.0003, ...}}."
        )
    config = with_new_setting_names(copy.deepcopy(dict(config)), f"{where}, config")
    if body.get(ENV) is not None:
        if config.get(ENV) not in (None, body[ENV]):
            raise ExperimentSpecError(
                f"{where}: env={body[ENV]!r} and config.env={config[ENV]!r} disagree. Fix: set the env in one place."
            )
        config[ENV] = body[ENV]
    settings = SIPOPopulationSettings()
    block = body.get(SIPO_BLOCK) or {}
    if not isinstance(block, Mapping):
        raise ExperimentSpecError(f"{where}: sipo={block!r} must be a mapping, e.g. sipo: {{num_policies: 3}}.")
    for key, value in block.items():
        if key not in SIPO_BLOCK_KEYS:
            raise _unknown_key_error(
                f"{where}, sipo block",
                key,
                SIPO_BLOCK_KEYS,
                "SIPO hyperparameters (delta, alpha, ...) belong under config:",
            )
        setattr(settings, key, value)
    checkpoint = body.get(CHECKPOINT_CONFIG) or {}
    if not isinstance(checkpoint, Mapping):
        raise ExperimentSpecError(
            f"{where}: checkpoint_config={checkpoint!r} must be a mapping, e.g. {{checkpoint_frequency: 5}}."
        )
    for key, value in checkpoint.items():
        if key not in CHECKPOINT_KEYS:
            raise _unknown_key_error(f"{where}, checkpoint_config", key, CHECKPOINT_KEYS, "remove it")
        if key == CHECKPOINT_AT_END and value is not True:
            raise ExperimentSpecError(
                f"{where}: checkpoint_config.checkpoint_at_end={value!r} is invalid: the driver always checkpoints "
                "at the end (the archive is collected from that checkpoint). Fix: remove the key."
            )
    settings.checkpoint_frequency = checkpoint.get(CHECKPOINT_FREQUENCY, settings.checkpoint_frequency)
    settings.checkpoint_num_to_keep = checkpoint.get(NUM_TO_KEEP, settings.checkpoint_num_to_keep)
    stop = body.get(STOP)
    num_samples = body.get(NUM_SAMPLES, DEFAULT_NUM_SAMPLES)
    _require_int(NUM_SAMPLES, num_samples, 1, "num_samples: 1")
    return ExperimentSpec(
        name=name,
        config=config,
        stop=dict(stop) if isinstance(stop, Mapping) else stop,
        settings=settings,
        num_samples=num_samples,
        storage_path=body.get(STORAGE_PATH),
        source=source,
    )


def apply_overrides(
    spec: ExperimentSpec,
    *,
    env: Optional[str] = None,
    num_policies: Optional[int] = None,
    stop: Optional[Any] = None,
    config: Optional[Any] = None,
    num_samples: Optional[int] = None,
    storage_path: Optional[str] = None,
    name: Optional[str] = None,
    max_concurrent: Optional[int] = None,
) -> ExperimentSpec:
    """CLI options on top of a spec: ``config`` deep-merges, every other option replaces."""
    spec = dataclasses.replace(spec, config=copy.deepcopy(spec.config), settings=dataclasses.replace(spec.settings))
    if config is not None:
        if not isinstance(config, Mapping):
            raise ExperimentSpecError(
                f"--config {config!r} must be a JSON object of SIPOConfig keys, e.g. '{{\"lr\": 0.0003}}'."
            )
        spec.config = deep_merge(spec.config, with_new_setting_names(config, "--config"))
    if env is not None:
        spec.config[ENV] = env
    if num_policies is not None:
        spec.settings.num_policies = num_policies
    if stop is not None:
        spec.stop = stop
    if num_samples is not None:
        spec.num_samples = num_samples
    if storage_path is not None:
        spec.storage_path = storage_path
    if name is not None:
        spec.name = name
    if max_concurrent is not None:
        spec.settings.max_concurrent = max_concurrent
    return spec


def validate_spec(spec: ExperimentSpec) -> None:
    """Checks everything that can be checked before Ray starts."""
    if not spec.config.get(ENV):
        raise ExperimentSpecError(
            f"{spec.source}: no environment: set env: in the experiment (or config.env), or pass --env NAME "
            "(e.g. Navigation2D, GridWorld, CooperativeLandmarks, or any registered RLlib/gymnasium env)."
        )
    callbacks = any(spec.config.get(key) for key in CALLBACK_KEYS)
    spec.stop = validate_stop(spec.stop, where=f"{spec.source}: stop", custom_metrics=callbacks)
    spec.settings.validate()
    _require_int(NUM_SAMPLES, spec.num_samples, 1, "--num-samples 1")
    check_config_keys(spec.config, where=f"{spec.source}: config")


#: Config keys that are read-only properties of AlgorithmConfig, applied through their method instead.
METHOD_KEYS = (CONFIG_MODEL,)


def known_config_keys() -> set:
    """Every key ``build_sipo_config`` accepts: attributes, settable properties, method-applied keys."""
    import inspect

    from rllib_sipo.algorithm.sipo import SIPOConfig

    default = SIPOConfig()
    settable = {n for n, a in inspect.getmembers(SIPOConfig) if isinstance(a, property) and a.fset is not None}
    return set(default.to_dict()) | set(vars(default)) | settable | set(METHOD_KEYS) | {METHOD_KEY}


def check_config_keys(config: Mapping[str, Any], where: str = "config") -> None:
    """Raises for keys that are not SIPOConfig settings (update_from_dict would set them silently)."""
    from rllib_sipo.algorithm.sipo import SIPOConfig

    known = known_config_keys()
    for key in config:
        translated = SIPOConfig._translate_special_keys(key, warn_deprecated=False)
        if key not in known and translated not in known:
            raise _unknown_key_error(
                where,
                key,
                sorted(k for k in known if not k.startswith("_")),
                "use a SIPOConfig / PPOConfig setting name (SIPO's are listed in rllib_sipo/algorithm/settings.py::SIPOSettings)",
                list_allowed=False,
            )
    for key in DRIVER_OWNED_KEYS:
        if config.get(key):
            raise ExperimentSpecError(
                f"{where}: {key}={config[key]!r} is set by the population driver (policy i uses the archives "
                "of policies 1..i-1). Fix: remove it; to train against existing archives, use SIPOConfig directly."
            )


def has_search_space(value: Any) -> bool:
    """Whether a config holds Tune search spaces (``{"grid_search": ...}`` or ``tune.choice`` & co.)."""
    from ray.tune.search.sample import Domain

    if isinstance(value, Domain):
        return True
    if isinstance(value, Mapping):
        if GRID_SEARCH in value and len(value) == 1:
            return True
        return any(has_search_space(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return any(has_search_space(v) for v in value)
    return False


def config_to_dict(config) -> Dict[str, Any]:
    """A config dict from a SIPOConfig (its non-default settings) or a dict (copied, the old names of
    renamed settings read as the new ones: :func:`with_new_setting_names`).

    The non-default part is what the user chose; it is what the manifest records and compares
    on resume, and what every policy's SIPOConfig is rebuilt from.
    """
    from rllib_sipo.algorithm.sipo import SIPOConfig

    if isinstance(config, Mapping):
        return with_new_setting_names(copy.deepcopy(dict(config)), "config")
    if not isinstance(config, SIPOConfig):
        raise ExperimentSpecError(
            f"config={type(config).__name__} is invalid: pass a SIPOConfig or a dict of its settings. "
            "Fix: rllib_sipo.SIPOConfig().environment(...).training(...)."
        )
    defaults = SIPOConfig().to_dict()
    result = {}
    for key, value in config.to_dict().items():
        try:
            same = bool(value == defaults.get(key, object()))
        except Exception:  # noqa: BLE001  (arrays, search spaces: compare as "changed")
            same = False
        if not same:
            result[key] = value
    return result


def build_sipo_config(config: Mapping[str, Any]):
    """A SIPOConfig from a config dict without search spaces (see the module docstring)."""
    from rllib_sipo.algorithm.settings import SIPO_SETTING_NAMES
    from rllib_sipo.algorithm.sipo import SIPOConfig

    try:  # a "method" key becomes its settings (rllib_sipo.baselines)
        rest = copy.deepcopy(expand_method(with_new_setting_names(config, "config")))
    except MethodError as error:
        raise ExperimentSpecError(str(error)) from None
    sipo = {name: rest.pop(name) for name in SIPO_SETTING_NAMES if name in rest}
    model_config = rest.pop(CONFIG_MODEL, None)
    built = SIPOConfig().update_from_dict(rest)
    if model_config is not None:
        built.rl_module(model_config=model_config)
    return built.training(**sipo)
