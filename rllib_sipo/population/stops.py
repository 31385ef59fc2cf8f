"""The result keys a stop criterion may name, and the check that refuses the others before Ray starts.

Tune stops a trial when any stop key's value in a training result reaches (``>=``) its threshold. A key
that no result reports never reaches it (``stop: {no_such_metric: 10}`` trains forever), and a budget of
zero or less is reached at once (``num_env_steps_sampled_lifetime: -5`` trains one iteration): both are
refused (exit 2 from the CLI) by :func:`check_stop`, which ``experiment.validate_stop`` calls.

:data:`KNOWN_STOP_KEYS` lists what a SIPO training result holds on RLlib 2.61's new API stack (Tune's
own keys, RLlib's, and SIPO's, see ``docs/metrics.md``), nested keys written with ``/`` as Tune reads
them. Placeholders stand for ids: ``<j>`` an archive index (1, 2, ...), ``<module>`` a module id
(``default_policy``, ``member_2``, a multi-agent policy), ``<agent>`` an agent id. Each key is a budget
(``COUNT``: it only grows, so its threshold must be > 0) or a measurement (``METRIC``: any finite
threshold, e.g. a negative return).
"""

from __future__ import annotations

import difflib
import math
import re
from typing import Any, Dict, Mapping, Optional

from rllib_sipo.algorithm import constants as C
from rllib_sipo.diversity.feature_scale import FEATURE_HIGH, FEATURE_LOW

COUNT = "count"
METRIC = "metric"

_ENV_RUNNER_KEYS = {
    "num_env_steps_sampled_lifetime": COUNT,
    "num_episodes_lifetime": COUNT,
    "num_agent_steps_sampled_lifetime/<agent>": COUNT,
    "num_module_steps_sampled_lifetime/<module>": COUNT,
    "num_env_steps_sampled": METRIC,
    "num_episodes": METRIC,
    "num_agent_steps_sampled/<agent>": METRIC,
    "num_module_steps_sampled/<module>": METRIC,
    "episode_return_mean": METRIC,
    "episode_return_max": METRIC,
    "episode_return_min": METRIC,
    "episode_len_mean": METRIC,
    "episode_len_max": METRIC,
    "episode_len_min": METRIC,
    "episode_duration_sec_mean": METRIC,
    "agent_episode_return_mean/<agent>": METRIC,
    "module_episode_return_mean/<module>": METRIC,
}
_LEARNER_KEYS = (
    "policy_loss",
    "vf_loss",
    "vf_loss_unclipped",
    "total_loss",
    "entropy",
    "mean_kl_loss",
    "curr_kl_coeff",
    "curr_entropy_coeff",
    "vf_explained_var",
    "default_optimizer_learning_rate",
    "module_train_batch_size_mean",
    "num_module_steps_trained",
    f"{C.DIVERSITY_SUM}_<j>",
    f"{C.DIVERSITY_QUANTILE}_<j>",
    f"{C.FEATURE_RANGE_LOW}_<j>",
    f"{C.FEATURE_RANGE_HIGH}_<j>",
    C.NUM_COMPLETE_EPISODES,
    f"{C.INTRINSIC_REWARD_SUM}_<j>",
    C.NUM_SCORED_STATES,
    C.NUM_JUDGED_TRAJECTORIES,
    C.NUM_ACCEPTED_TRAJECTORIES,
    f"{C.NUM_NOVEL_TRAJECTORIES}_<j>",
    f"{C.MMD2_BATCH}_<j>",
    f"{C.CLOSEST_ARCHIVE_COUNT}_<j>",
    f"{C.VALUE_LOSS_PER_HEAD}_<j>",
    f"{C.WD_CRITIC_LOSS}_<j>",
    f"{C.WD_OPTIMIZER_NAME}_learning_rate",
    C.DVD_LOG_DET_SUM,
    C.DVD_BATCH_COUNT,
    C.SMERL_DISCRIMINATOR_LOSS,
    C.SMERL_DISCRIMINATOR_ACCURACY,
    C.SMERL_NUM_CORRECT,
    C.SMERL_NUM_JUDGED,
    f"{C.SMERL_OPTIMIZER_NAME}_learning_rate",
)
_SIPO_KEYS = (
    C.NUM_ARCHIVES,
    f"{C.LAMBDA}_<j>",
    f"{C.LAMBDA_SPREAD}_<j>",
    f"{C.DIVERSITY}_<j>",
    *(f"{old}_<j>" for old in C.RENAMED_RESULT_NAMES.values()),  # still logged for one release
    f"{C.CONSTRAINT_SATISFIED}_<j>",
    f"{C.INTRINSIC_REWARD}_<j>",
    C.ACCEPTED_FRACTION,
    f"{C.NOVEL_FRACTION}_<j>",
    C.DUAL_UPDATE_SKIPPED,
    f"{C.MMD2}_<j>",
    f"{C.CLOSEST_FRACTION}_<j>",
    f"{FEATURE_LOW}_<j>",
    f"{FEATURE_HIGH}_<j>",
    C.DVD_WEIGHT,
    C.DVD_ARM,
    C.DVD_FEEDBACK,
    C.DVD_LOG_DET,
    f"{C.DISCRIMINATOR_ACCURACY}_<j>",
)

#: Every result key a stop may name (see the module docstring): ``{key pattern: COUNT or METRIC}``.
KNOWN_STOP_KEYS: Dict[str, str] = {
    # Tune's own keys of every result.
    "training_iteration": COUNT,
    "time_total_s": COUNT,
    "time_since_restore": COUNT,
    "iterations_since_restore": COUNT,
    "timestamp": COUNT,
    "time_this_iter_s": METRIC,
    # RLlib's top-level counters and groups.
    "num_env_steps_sampled_lifetime": COUNT,
    "num_training_step_calls_per_iteration": METRIC,
    **{f"env_runners/{key}": kind for key, kind in _ENV_RUNNER_KEYS.items()},
    **{f"evaluation/env_runners/{key}": kind for key, kind in _ENV_RUNNER_KEYS.items()},
    "learners/__all_modules__/num_env_steps_trained_lifetime": COUNT,
    "learners/__all_modules__/num_module_steps_trained_lifetime": COUNT,
    "learners/__all_modules__/num_env_steps_trained": METRIC,
    "learners/__all_modules__/num_module_steps_trained": METRIC,
    "learners/<module>/num_module_steps_trained_lifetime": COUNT,
    **{f"learners/<module>/{key}": METRIC for key in _LEARNER_KEYS},
    "timers/training_iteration": METRIC,
    "timers/training_step": METRIC,
    "timers/env_runner_sampling_timer": METRIC,
    "timers/learner_update_timer": METRIC,
    "timers/synch_weights": METRIC,
    "perf/cpu_util_percent": METRIC,
    "perf/ram_util_percent": METRIC,
    # SIPO's driver-side results, per archive (and per module with several SIPO modules or PBT members).
    **{f"{C.RESULTS_KEY}/{key}": METRIC for key in _SIPO_KEYS},
    **{f"{C.RESULTS_KEY}/<module>/{key}": METRIC for key in _SIPO_KEYS},
}

_PLACEHOLDERS = {"<j>": "[0-9]+", "<module>": "[^/]+", "<agent>": "[^/]+"}


def _pattern(key: str) -> "re.Pattern":
    parts = re.split("(<j>|<module>|<agent>)", key)
    return re.compile("".join(_PLACEHOLDERS.get(part, re.escape(part)) for part in parts))


_COMPILED = [(_pattern(key), key, kind) for key, kind in KNOWN_STOP_KEYS.items()]


def stop_key_kind(key: str) -> Optional[str]:
    """``COUNT`` or ``METRIC`` for a key some result reports (first matching pattern), else None."""
    for pattern, _, kind in _COMPILED:
        if pattern.fullmatch(key):
            return kind
    return None


def check_stop(stop: Mapping[str, Any], where: str = "stop", *, custom_metrics: bool = False) -> None:
    """Raises ``ValueError`` naming the key, the rule and the fix for the first stop entry that can never
    be met or is met at once: a key no result reports (with the closest known names), a threshold that is
    not a finite number, or a budget (``COUNT`` key) threshold <= 0.

    ``custom_metrics``: the config names callbacks, which may log metrics of their own; unknown keys are
    accepted then (their thresholds must still be finite).
    """
    for key, value in stop.items():
        kind = stop_key_kind(key)
        if kind is None and not custom_metrics:
            close = difflib.get_close_matches(key, list(KNOWN_STOP_KEYS), n=3, cutoff=0.6)
            hint = f" Did you mean {' or '.join(map(repr, close))}?" if close else ""
            raise ValueError(
                f"{where}: key {key!r} is reported by no training result, so this stop would never be met and the "
                f"policy would train forever.{hint} Fix: use a key RLlib or SIPO reports, e.g. "
                "num_env_steps_sampled_lifetime, training_iteration, time_total_s or env_runners/episode_return_mean "
                "(the full list: rllib_sipo.population.stops.KNOWN_STOP_KEYS; nested keys with '/'); a metric your "
                "own callbacks log is accepted when the config names them (callbacks)."
            )
        if not math.isfinite(float(value)):
            raise ValueError(
                f"{where}: {key}={value!r} is invalid: a stop threshold must be a finite number. "
                f"Fix: e.g. stop: {{{key}: 20000}}."
            )
        if kind == COUNT and value <= 0:
            raise ValueError(
                f"{where}: {key}={value!r} is invalid: {key} only grows from 0, so a threshold <= 0 is met after "
                f"the first training iteration. It must be > 0. Fix: the budget each policy trains for, e.g. "
                f"stop: {{{key}: 20000}}."
            )
