"""Choosing a population's feature scale after policy 1 (see :mod:`rllib_sipo.diversity.feature_scale`).

:func:`needs_feature_scale` says whether a population's config leaves the scale to the driver;
:func:`population_feature_scale` picks it: the observation space's bounds at the feature dims where
they are finite, else the range of the states policy 1 visited while it trained (its trial's
``result.json``), widened to hold archive 1. The driver records the result in the manifest and gives it
to policies 2..M as ``feature_bounds``; ``rllib-sipo calibrate`` reads it from there.
"""

from __future__ import annotations

import json
from typing import Any, Mapping, Optional

import numpy as np

from rllib_sipo.algorithm import constants as C
from rllib_sipo.archives import storage
from rllib_sipo.archives.format import read_archive
from rllib_sipo.diversity.feature_scale import (
    FEATURE_SCALE,
    FeatureScale,
    choose_feature_scale,
    space_bounds,
    training_range,
    union_bounds,
)
from rllib_sipo.diversity.features import FeatureSpec

__all__ = [
    "EVENT_FEATURE_SCALE",
    "FEATURE_SCALE",
    "needs_feature_scale",
    "observation_bounds",
    "population_feature_scale",
    "scaled",
]

#: The manifest event (of policy 1) that says which scale was chosen.
EVENT_FEATURE_SCALE = "feature_scale"
#: Tune's per-trial result log.
RESULT_FILE = "result.json"
#: Measures whose features are scaled ("ce" scores actions, not states).
STATE_MEASURES = ("rbf", "wd", "mmd")


def needs_feature_scale(config: Mapping[str, Any]) -> bool:
    """Min-max normalization without ``feature_bounds``, on a state measure, outside PBT: the driver picks the scale."""
    return (
        config.get("feature_normalization", "minmax") == "minmax"
        and config.get("feature_bounds") is None
        and config.get("diversity_measure", "rbf") in STATE_MEASURES
        and not config.get("pbt_members")
    )


def scaled(config: Mapping[str, Any], manifest_data: Mapping[str, Any]) -> dict:
    """``config`` with the manifest's recorded feature scale as its ``feature_bounds`` (unchanged without one)."""
    recorded = manifest_data.get(FEATURE_SCALE)
    if not recorded:
        return dict(config)
    return {**config, "feature_bounds": FeatureScale.from_dict(recorded).bounds}


def observation_bounds(env: Any, env_config: Mapping[str, Any], spec: FeatureSpec, state_stack: int):
    """:func:`~rllib_sipo.diversity.feature_scale.space_bounds` of the env's observation space (every
    agent's, for a multi-agent env); None where any space gives none or the env cannot be built here."""
    from ray.rllib.env.multi_agent_env import MultiAgentEnv

    from rllib_sipo.algorithm.joint_population import make_inner_env

    try:
        inner = make_inner_env(env, dict(env_config or {}))
    except Exception:  # noqa: BLE001 - the scale then comes from training; the run itself reports build errors
        return None
    try:
        if isinstance(inner, MultiAgentEnv):
            spaces = getattr(inner, "observation_spaces", None) or {}
            return union_bounds([space_bounds(s, spec, state_stack) for s in spaces.values()])
        return space_bounds(getattr(inner, "observation_space", None), spec, state_stack)
    finally:
        inner.close()


def _trial_ranges(trial_path: str):
    path = storage.join(trial_path, RESULT_FILE)
    if not storage.exists(path):
        return []
    return [json.loads(line).get(C.RESULTS_KEY) or {} for line in storage.read_text(path).splitlines() if line.strip()]


def _same_for_every_stacked_copy(bounds, state_stack: int):
    """A stacked feature's ``k`` copies share one range (the union of theirs), like :func:`space_bounds`'s."""
    if bounds is None or state_stack <= 1:
        return bounds
    low, high = (np.asarray(b, dtype=np.float64).reshape(state_stack, -1) for b in bounds)
    return np.tile(low.min(axis=0), state_stack), np.tile(high.max(axis=0), state_stack)


def population_feature_scale(
    config: Mapping[str, Any], trial_path: Optional[str], archive_path: str
) -> Optional[FeatureScale]:
    """The population's feature scale, chosen after policy 1 (None: no source had bounds).

    ``config``: the population's base config (a dict); ``trial_path``: policy 1's Tune trial
    directory (its ``result.json`` holds the visited range per iteration); ``archive_path``: archive 1,
    whose states the training range is widened to hold (they are states policy 1 visited too).
    """
    spec = FeatureSpec(config.get("diversity_features"))
    state_stack = int(config.get("state_stack", 4))
    observed = observation_bounds(config.get("env"), config.get("env_config") or {}, spec, state_stack)
    trained = None
    if observed is None:
        trained = training_range(_trial_ranges(trial_path)) if trial_path else None
        archive = read_archive(archive_path).features.astype(np.float64)
        if trained is not None and len(trained[0]) == archive.shape[1]:
            trained = (np.minimum(trained[0], archive.min(axis=0)), np.maximum(trained[1], archive.max(axis=0)))
        trained = _same_for_every_stacked_copy(trained, state_stack)
    return choose_feature_scale(observation_bounds=observed, training_bounds=trained)
