"""Everything about a population's config that can be checked before Ray starts.

A typo must not cost a trained policy: :func:`check_population_config` runs before Ray starts and
before anything is written to the run directory (the CLI exits 2 with ``rllib-sipo: error: ...``):

1. every SIPO setting's rule (:func:`rllib_sipo.algorithm.settings.check_settings`);
2. RLlib's own validation of the SIPOConfig the first policy trains with (PPO's batch sizes, ...);
3. the env, built once with the creator the env runners use (Tune's env registry, else
   ``gymnasium.make``) and reset once: the env name must exist, and the ``diversity_features``
   must fit what the env returns (indices and slices within the flattened observation of every
   agent, an ``info:KEY`` present in the reset infos), where policy 1 would only fail after
   training, when its archive is collected.

Every refusal is an :class:`~rllib_sipo.population.experiment.ExperimentSpecError` naming the value,
the rule and the fix.
"""

from __future__ import annotations

import difflib
import json
import traceback
from typing import Any, Dict, Mapping, Tuple

import numpy as np

from rllib_sipo.algorithm.settings import SIPO_SETTING_NAMES, SIPOSettingsError, check_settings
from rllib_sipo.diversity.features import FeatureSpec, registered_feature_fns
from rllib_sipo.population import experiment as X


def check_population_config(config: Mapping[str, Any], first_policy_config: Mapping[str, Any]) -> None:
    """Raises ``ExperimentSpecError`` for the first problem (see the module docstring).

    ``config`` is the population's base config (no archives), ``first_policy_config`` the config
    policy 1 trains with (the base config plus its seed).
    """
    try:
        check_settings({name: config[name] for name in SIPO_SETTING_NAMES if name in config})
    except SIPOSettingsError as error:
        raise X.ExperimentSpecError(str(error)) from None
    try:
        X.build_sipo_config(first_policy_config).validate()
    except SIPOSettingsError as error:
        raise X.ExperimentSpecError(str(error)) from None
    except (ValueError, TypeError) as error:
        raise X.ExperimentSpecError(
            f"RLlib refuses the config policy 1 would train with: {_first_line(error)} Fix: change the setting "
            "it names in config: (or --config)."
        ) from None
    check_env_and_features(
        config.get(X.ENV),
        config.get("env_config") or {},
        config.get("diversity_features"),
        own_env_to_module=any(
            config.get(k) is not None for k in ("env_to_module_connector", "_env_to_module_connector")
        ),
    )


def _first_line(error: Exception) -> str:
    """RLlib appends how to switch validation off to every message; the rule and fix come first."""
    text = str(error)
    return text.split("\nTo suppress all validation errors", 1)[0]


_ENV_CACHE: Dict[Tuple[str, str], Tuple[Dict[Any, np.ndarray], Dict[Any, dict], Dict[Any, Any]]] = {}


def check_env_and_features(
    env: Any, env_config: Mapping[str, Any], diversity_features: Any, *, own_env_to_module: bool = False
) -> None:
    """Builds the env once (cached per env and env config), checks its observation spaces (unless
    ``own_env_to_module``: the user's env-to-module connector decides what the model sees) and the
    feature spec against it.

    The env comes first: a module it imports (gymnasium's ``module:EnvId``) may register the feature
    function that ``fn:NAME`` names."""
    if env is None:
        if FeatureSpec(diversity_features).kind == "function":
            check_feature_fn_registered(FeatureSpec(diversity_features).arg)
        return
    key = (repr(env), json.dumps(env_config, sort_keys=True, default=repr))
    if key not in _ENV_CACHE:
        _ENV_CACHE[key] = _reset_once(env, env_config)
    observations, infos, spaces = _ENV_CACHE[key]
    if not own_env_to_module:
        check_observation_spaces(env, spaces)
    spec = FeatureSpec(diversity_features)
    if spec.kind == "function":
        check_feature_fn_registered(spec.arg)
    for agent, observation in observations.items():
        who = f" (agent {agent!r})" if agent is not None else ""
        if spec.kind in ("indices", "slice"):
            try:
                spec.check_fits(observation.size)
            except IndexError as error:
                raise X.ExperimentSpecError(
                    f"{error} The env {env!r}{who} returns observations of {observation.size} dims "
                    f"(env_config {dict(env_config)})."
                ) from None
        if spec.kind == "info_key" and spec.arg not in infos.get(agent, {}):
            raise X.ExperimentSpecError(
                f"diversity_features='info:{spec.arg}' is invalid: the info dict that {env!r}{who} returns from "
                f"reset() has no key {spec.arg!r} (keys: {sorted(infos.get(agent, {}))}). Fix: use one of those "
                "keys, or make the env put it into every info dict, including reset()'s."
            )


def check_observation_spaces(env: Any, spaces: Mapping[Any, Any]) -> None:
    """Every agent's observation space must be one RLlib's default encoders build a model for, which
    SIPO's multi-head critic shares: a 1-D Box (an MLP) or a 3-D Box (a CNN). Any other (a ``Tuple``
    such as Blackjack's, a ``Dict``, ``Discrete``, a 2-D Box) would be refused by RLlib's catalog only
    after Ray starts, in its env runners."""
    import gymnasium as gym

    for agent, space in spaces.items():
        if isinstance(space, gym.spaces.Box) and len(space.shape) in (1, 3):
            continue
        who = f" (agent {agent!r})" if agent is not None else ""
        raise X.ExperimentSpecError(
            f"env={env!r}{who} has the observation space {space}, which SIPO's model cannot take: RLlib's default "
            "encoders, which SIPO's policy and multi-head critic are built from, take a 1-D Box (an MLP) or a 3-D "
            "Box (a CNN) only, and RLlib would refuse this space after Ray starts. Fix: flatten the observations, "
            "e.g. register the env wrapped in gymnasium.wrappers.FlattenObservation in a module of yours "
            "(gymnasium.register(id='Flat-v0', entry_point=lambda **kw: FlattenObservation(gymnasium.make("
            f"{env!r}, **kw)))) and name it with env: 'my_module:Flat-v0' (a Discrete part becomes one-hot dims); "
            "then name diversity_features by the dims of the flattened Box (e.g. [0, 1]) or with a feature "
            "function (fn:NAME)."
        )


def check_feature_fn_registered(name: str) -> None:
    """``diversity_features="fn:NAME"`` needs NAME registered (``register_feature_fn``) in this process,
    where the archives are collected; without it policy 1 would train and then fail at its archive."""
    registered = registered_feature_fns()
    if name in registered:
        return
    close = difflib.get_close_matches(name, registered, n=3, cutoff=0.5)
    hint = f" Did you mean {' or '.join(repr(f'fn:{c}') for c in close)}?" if close else ""
    raise X.ExperimentSpecError(
        f"diversity_features='fn:{name}' is invalid: no feature function is registered under {name!r} "
        f"(registered: {registered}).{hint} Fix: call rllib_sipo.diversity.features.register_feature_fn({name!r}, fn) "
        "before training, in every process (e.g. when the module defining your env is imported, named with "
        "env: 'my_module:MyEnv-v0'), or use another diversity_features spec such as [0, 1]."
    )


def describe_exception(error: BaseException) -> str:
    """``Type: message (raised at file:line in function)``: the type, the message if there is one, and the
    last frame of its traceback, so that an empty ``AssertionError`` still says where to look. For an
    exception raised while handling another (gymnasium re-raises the constructor's ``TypeError``), the
    frame is the original's: where the env itself failed."""
    message = str(error).strip()
    text = f"{type(error).__name__}: {message}" if message else type(error).__name__
    original, seen = error, {id(error)}
    while (original.__cause__ or original.__context__) is not None and len(seen) < 20:
        original = original.__cause__ or original.__context__
        if id(original) in seen:
            break
        seen.add(id(original))
    frames = traceback.extract_tb(original.__traceback__)
    if frames:
        last = frames[-1]
        text += f" (raised at {last.filename}:{last.lineno} in {last.name})"
    return text


def _known_env_names() -> list:
    import gymnasium as gym

    from rllib_sipo.envs import registration as R

    ours = [R.NAVIGATION_2D_RLLIB_NAME, R.GRID_WORLD_RLLIB_NAME, R.COOPERATIVE_LANDMARKS_RLLIB_NAME]
    return sorted(set(ours + [R.HUMANOID_RLLIB_NAME, R.FOOTBALL_RLLIB_NAME]) | set(gym.registry))


def _make(env: Any, env_config: Mapping[str, Any]):
    """The env as RLlib's env runners will make it, or a spec error that names the env and the fix."""
    import gymnasium as gym
    from ray.rllib.utils.error import EnvError

    from rllib_sipo.algorithm.sipo import register_with_ray
    from rllib_sipo.ray_compat import make_env_like_env_runners

    register_with_ray()
    if not (callable(env) or isinstance(env, str)):
        raise X.ExperimentSpecError(
            f"env={env!r} is invalid: it must be an env name (RLlib or gymnasium) or an env class. "
            "Fix: e.g. env: Navigation2D."
        )
    try:
        return make_env_like_env_runners(env, env_config)
    except EnvError as error:
        if not isinstance(env, str) or not isinstance(error.__context__, gym.error.Error):
            raise
        close = difflib.get_close_matches(env, _known_env_names(), n=3, cutoff=0.5)
        hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
        raise X.ExperimentSpecError(
            f"env={env!r} does not exist: it is neither registered with RLlib (ray.tune.registry.register_env) nor "
            f"a gymnasium id ({error.__context__}).{hint} Fix: use a registered name, e.g. Navigation2D, GridWorld, "
            "CooperativeLandmarks, or a gymnasium id such as CartPole-v1, or register your env first."
        ) from None


def _reset_once(env: Any, env_config: Mapping[str, Any]):
    """``({agent: flat observation}, {agent: info}, {agent: observation space})`` of one reset (agent
    ``None`` for single-agent envs)."""
    from ray.rllib.env.multi_agent_env import MultiAgentEnv

    try:
        instance = _make(env, env_config)
    except X.ExperimentSpecError:
        raise
    except Exception as error:  # noqa: BLE001  (whatever the env's constructor raises: it would fail in training)
        raise X.ExperimentSpecError(
            f"env={env!r} with env_config {dict(env_config)} cannot be built: {describe_exception(error)}. "
            "Fix: check env and env_config (the env runners would fail the same way)."
        ) from None
    try:
        observation, info = instance.reset(seed=0)
    except Exception as error:  # noqa: BLE001  (the env runners would fail the same way at their first reset)
        raise X.ExperimentSpecError(
            f"env={env!r} with env_config {dict(env_config)} was built but its reset(seed=0) fails: "
            f"{describe_exception(error)}. Fix: check env and env_config (the env runners would fail the same way)."
        ) from None
    finally:
        close = getattr(instance, "close", None)
        if callable(close):
            close()
    if isinstance(instance, MultiAgentEnv):
        spaces = {agent: instance.get_observation_space(agent) for agent in observation}
        pairs = [(agent, obs, (info or {}).get(agent)) for agent, obs in observation.items()]
    else:
        spaces = {None: instance.observation_space}
        pairs = [(None, observation, info)]
    observations, infos = {}, {}
    for agent, obs, agent_info in pairs:
        try:
            observations[agent] = np.asarray(obs, dtype=np.float32).reshape(-1)
        except (TypeError, ValueError):
            continue  # a structured (Dict/Tuple) observation: indices are checked when features are extracted
        infos[agent] = dict(agent_info or {})
    return observations, infos, spaces
