"""The population manifest ``population.json``: what the training of every policy of a population did.

A population run (:func:`rllib_sipo.population.driver.train_population`) keeps one JSON manifest in its run
directory. It is the single source of truth for resuming: a policy whose status is ``"finished"``
(and whose archive still has the recorded checksum) is never retrained or overwritten. "Policy ``i``"
is Alg. 1's index ``i`` (1-based); "iteration" always means one RLlib training iteration
(``training_iterations``). Every key the manifest uses is a constant below; the layout is::

    {
      "format_version": 2,
      "kind": "sipo_population",
      "run_dir": "...", "created": "...", "updated": "...",
      "num_policies": M, "base_seed": 0,
      "stop": {...}, "archive_settings": {...}, "config": {...},     (of the latest call)
      "sessions": [{"time": "...", "num_policies": M, "finished_before": [1]}, ...],
      "policies": [
        {"policy": 1, "status": "finished", "seed": 0,
         "config": {...}, "stop": {...}, "archives_used": [],
         "tune_experiment_path": "policy_1", "trial_path": "policy_1/SIPO_...",
         "checkpoint_path": "policy_1/SIPO_.../checkpoint_000003",
         "archive_path": "archives/archive_1.parquet", "archive_checksum": "...",
         "archive_num_episodes": 20, "archive_num_states": 812, "archive_return_mean": 1.0,
         "final_state_features_mean": [x, y],
         "env_steps": 20000, "training_iterations": 20, "train_time_s": 31.2, "wall_time_s": 44.0,
         "final_return": 0.98, "lambda": {"1": 0.4}, "D": {"1": 3.1},
         "constraint_satisfied": {"1": 1.0}, "sipo_final": {...},
         "attempts": 1,
         "events": [{"time": "...", "event": "started", "detail": "..."}, ...]},
        ...
      ]
    }

Paths are relative to the run directory (the one holding the manifest), so a run directory can be
moved or synced to other storage. Per-archive dicts are keyed by ``j`` (1-based, as in the paper); multi-agent runs with several
SIPO modules key them ``"<module_id>/<j>"``.

Format version 1 (rllib-sipo 0.1.0 before the rename) called the list ``"iterations"``, each
record's index ``"iteration"`` and the Tune experiments ``iteration_<i>/``. :meth:`Manifest.load`
migrates such a manifest in memory (:func:`migrate`); its Tune directories stay where they are
(``tune_experiment_path``, ``trial_path`` and ``checkpoint_path`` keep naming them), and the driver
writes version 2 the next time it saves, with ``migrated_from_format_version: 1``.

A manifest written before the settings were renamed (``lambda_max`` -> ``multiplier_max`` ...,
:mod:`rllib_sipo.setting_names`) records them under the old names, in its configs and its calibration;
:meth:`Manifest.load` reads them under the new names (:func:`with_current_setting_names`, silently: the
package wrote them), so such a run directory resumes, is summarized and evaluated as before.
"""

from __future__ import annotations

import json
import time
from typing import Any, Dict, List, Mapping, Optional

from rllib_sipo.archives import storage
from rllib_sipo.setting_names import SIPOSettingsError, renamed_settings

MANIFEST_FILE = "population.json"
FORMAT_VERSION = 2
KIND = "sipo_population"
#: The Tune experiment directory of policy ``i`` is ``<run_dir>/policy_<i>/`` (one TensorBoard run each).
POLICY_DIR_PREFIX = "policy_"

# --- Top-level keys. ------------------------------------------------------------------------------
FORMAT_VERSION_KEY = "format_version"
KIND_KEY = "kind"
RUN_DIR = "run_dir"
CREATED = "created"
UPDATED = "updated"
NUM_POLICIES = "num_policies"
BASE_SEED = "base_seed"
STOP = "stop"
ARCHIVE_SETTINGS = "archive_settings"
CONFIG = "config"
POLICIES = "policies"
SESSIONS = "sessions"  # one entry per driver call: when, M, which policies were finished (so skipped)
SESSION_FINISHED_BEFORE = "finished_before"
SESSION_STALE_LOCK = "stale_lock_taken_over"  # the lock record of a killed driver this call replaced, or null
MIGRATED_FROM = "migrated_from_format_version"
#: What ``delta``/``alpha: auto`` chose after policy 1 (written once, read on every resume;
#: :mod:`rllib_sipo.population.calibration`).
CALIBRATION = "calibration"

# --- Per-policy keys. -----------------------------------------------------------------------------
POLICY = "policy"
STATUS = "status"
SEED = "seed"
ARCHIVES_USED = "archives_used"
TUNE_EXPERIMENT_PATH = "tune_experiment_path"
TRIAL_PATH = "trial_path"
CHECKPOINT_PATH = "checkpoint_path"
ARCHIVE_PATH = "archive_path"
ARCHIVE_CHECKSUM = "archive_checksum"
ARCHIVE_NUM_EPISODES = "archive_num_episodes"
ARCHIVE_NUM_STATES = "archive_num_states"
ARCHIVE_RETURN_MEAN = "archive_return_mean"
FINAL_STATE_FEATURES_MEAN = "final_state_features_mean"
ENV_STEPS = "env_steps"
TRAINING_ITERATIONS = "training_iterations"  # RLlib training iterations of the policy's Tune trial
TRAIN_TIME_S = "train_time_s"
WALL_TIME_S = "wall_time_s"
FINAL_RETURN = "final_return"
LAMBDA = "lambda"
DIVERSITY = "D"
CONSTRAINT_SATISFIED = "constraint_satisfied"
SIPO_FINAL = "sipo_final"
ATTEMPTS = "attempts"
EVENTS = "events"
ERROR = "error"
#: PBT (pbt_members) only: the member module (member_<k>) of the joint trial whose rollouts are this
#: policy, and the joint trial's env steps (all members; env_steps is this member's share).
MEMBER = "member"
JOINT_ENV_STEPS = "joint_env_steps"
#: The policy's abandoned attempts (sipo.restart_infeasible, rllib_sipo.population.restarts), in order:
#: each with the archive whose infeasible constraint ended it, its last iteration, what it spent of each
#: counted stop key, its seed, and where its Tune directory was moved (run-dir relative).
RESTARTS = "restarts"
ATTEMPT_ARCHIVE, ATTEMPT_ITERATION, ATTEMPT_SPENT = "archive", "iteration", "spent"
ATTEMPT_SEED, ATTEMPT_EXPERIMENT = "seed", "tune_experiment_path"

#: The order of the keys in a policy record (events last: they grow).
RECORD_KEYS = (
    POLICY,
    STATUS,
    SEED,
    ENV_STEPS,
    TRAINING_ITERATIONS,
    TRAIN_TIME_S,
    WALL_TIME_S,
    FINAL_RETURN,
    LAMBDA,
    DIVERSITY,
    CONSTRAINT_SATISFIED,
    ARCHIVE_PATH,
    ARCHIVE_CHECKSUM,
    ARCHIVE_NUM_EPISODES,
    ARCHIVE_NUM_STATES,
    ARCHIVE_RETURN_MEAN,
    FINAL_STATE_FEATURES_MEAN,
    CHECKPOINT_PATH,
    TRIAL_PATH,
    TUNE_EXPERIMENT_PATH,
    ARCHIVES_USED,
    STOP,
    CONFIG,
    SIPO_FINAL,
    ATTEMPTS,
    ERROR,
    EVENTS,
)


def policy_env_steps(record: Mapping[str, Any]) -> Optional[float]:
    """Env steps a policy record spent in all: its final attempt's and every abandoned attempt's."""
    final = record.get(ENV_STEPS)
    if final is None:
        return None
    steps_key = "num_env_steps_sampled_lifetime"  # the counted stop key of env steps (RLlib's name)
    return float(final) + sum(
        float((a.get(ATTEMPT_SPENT) or {}).get(steps_key, 0.0)) for a in record.get(RESTARTS) or []
    )


# --- Event keys and names. ------------------------------------------------------------------------
EVENT_TIME = "time"
EVENT_NAME = "event"
EVENT_DETAIL = "detail"
EVENT_STARTED = "started"
EVENT_RESUMED = "resumed"  # Tune restored the interrupted trial from its latest checkpoint
EVENT_RESTARTED = "restarted"  # no checkpoint, config changed (from scratch) or Tune state damaged (set aside)
EVENT_TRAINED = "trained"
EVENT_ARCHIVE_COLLECTED = "archive_collected"
EVENT_ARCHIVE_ADOPTED = "archive_adopted"  # archive written, then killed before the manifest said so
EVENT_FINISHED = "finished"
EVENT_INTERRUPTED = "interrupted"
EVENT_FAILED = "failed"
EVENT_ABANDONED = "abandoned"  # an attempt ended early for an infeasible constraint; the next one follows

# --- Status values. -------------------------------------------------------------------------------
STATUS_RUNNING = "running"  # Tune run started (or resumed); not known to have ended
STATUS_TRAINED = "trained"  # Tune run reached the stop criterion; final checkpoint recorded
STATUS_FINISHED = "finished"  # archive collected and recorded: this policy's record is immutable now
STATUS_FAILED = "failed"  # the trial errored; rerunning resumes it from its latest checkpoint
STATUS_INTERRUPTED = "interrupted"  # Tune ended before the stop criterion (Ctrl-C); rerunning resumes it

# --- Format version 1 (read, migrated on load, never written). -----------------------------------
LEGACY_FORMAT_VERSION = 1
LEGACY_POLICIES = "iterations"
LEGACY_POLICY = "iteration"


def policy_dir(index: int) -> str:
    """The Tune experiment directory of policy ``index`` (1-based), relative to the run directory."""
    return f"{POLICY_DIR_PREFIX}{index}"


class ManifestError(ValueError):
    """A ``population.json`` that cannot be used as it is (not JSON, another kind or format version,
    a path outside its run directory): a rerun cannot fix it, so the CLI exits 2."""


#: The per-policy keys that hold one path relative to the run directory, and those that hold a list of them.
PATH_KEYS = (ARCHIVE_PATH, CHECKPOINT_PATH, TRIAL_PATH, TUNE_EXPERIMENT_PATH)
PATH_LIST_KEYS = (ARCHIVES_USED,)
#: Keys of a policy record's ``config`` that hold paths (the driver records them run-dir relative).
CONFIG_PATH_LIST_KEYS = ("archives", "archive_policy_checkpoints")


def check_paths(data: Mapping[str, Any], run_dir: str) -> None:
    """Refuses (:class:`~rllib_sipo.archives.storage.OutsideRunDirectory`, a ``ValueError``) a manifest
    naming any path that does not lie inside ``run_dir`` once resolved: every per-policy path
    (:data:`PATH_KEYS`, :data:`PATH_LIST_KEYS`), every abandoned attempt's Tune directory and the
    archive and checkpoint paths of each policy's recorded config. Nothing is opened first."""
    for record in data.get(POLICIES) or []:
        if not isinstance(record, Mapping):
            raise ManifestError(
                f"The manifest of {run_dir} holds a policy record {record!r} that is not a JSON object. It is "
                "written atomically, so it was edited by hand; restore it or use a new run directory."
            )
        who = f"policy {record.get(POLICY)!r}'s"
        named = [(key, record.get(key)) for key in PATH_KEYS if record.get(key) is not None]
        for key in PATH_LIST_KEYS:
            named += [(f"{key}[{n}]", p) for n, p in enumerate(_as_list(record.get(key), key, run_dir))]
        for n, attempt in enumerate(record.get(RESTARTS) or []):
            if isinstance(attempt, Mapping) and attempt.get(ATTEMPT_EXPERIMENT) is not None:
                named.append((f"{RESTARTS}[{n}].{ATTEMPT_EXPERIMENT}", attempt[ATTEMPT_EXPERIMENT]))
        config = record.get(CONFIG)
        if isinstance(config, Mapping):
            for key in CONFIG_PATH_LIST_KEYS:
                named += [(f"config.{key}[{n}]", p) for n, p in enumerate(_as_list(config.get(key), key, run_dir))]
        for key, path in named:
            storage.inside(run_dir, path, what=f"{who} {key}", source=storage.join(run_dir, MANIFEST_FILE))


def _as_list(value: Any, key: str, run_dir: str) -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise ManifestError(
            f"{key}={value!r} in the manifest of {run_dir} is invalid: it must be a list of paths relative to "
            "the run directory. It is written atomically, so it was edited by hand; restore it."
        )
    return value


def migrate(data: Dict[str, Any]) -> Dict[str, Any]:
    """A manifest dict in the current format: version 1's ``iterations``/``iteration`` keys renamed.

    Only keys are renamed; every path stays as recorded, so the Tune directories of a version-1
    run (``iteration_<i>/``) are still found where they are. The input is not changed.
    """
    version = data.get(FORMAT_VERSION_KEY, LEGACY_FORMAT_VERSION)
    if version == FORMAT_VERSION:
        return data
    if version != LEGACY_FORMAT_VERSION:
        raise ManifestError(
            f"population manifest format_version={version!r} is unknown: this rllib-sipo reads versions "
            f"{LEGACY_FORMAT_VERSION} and {FORMAT_VERSION}. Fix: use the rllib-sipo version that wrote it."
        )
    migrated = {}
    for key, value in data.items():
        if key == LEGACY_POLICIES:
            value = [{(POLICY if k == LEGACY_POLICY else k): v for k, v in record.items()} for record in value or []]
            key = POLICIES
        migrated[key] = value
    migrated[FORMAT_VERSION_KEY] = FORMAT_VERSION
    migrated[MIGRATED_FROM] = version
    migrated.setdefault(POLICIES, [])
    return migrated


#: Top-level keys holding setting names (the calibration records the multiplier bound alpha used).
SETTING_KEYS = (CONFIG, CALIBRATION)


def with_current_setting_names(data: Dict[str, Any]) -> Dict[str, Any]:
    """A manifest dict whose configs (the latest call's, every policy's) and calibration name the renamed
    settings by their new names (:data:`rllib_sipo.setting_names.DEPRECATED_SETTING_NAMES`), without a
    warning. The input is not changed."""

    def renamed(value):
        return renamed_settings(value, where="population.json", warn=False) if isinstance(value, dict) else value

    data = {key: renamed(value) if key in SETTING_KEYS else value for key, value in data.items()}
    if isinstance(data.get(POLICIES), list):
        data[POLICIES] = [
            {**record, CONFIG: renamed(record.get(CONFIG))} if isinstance(record, dict) and CONFIG in record else record
            for record in data[POLICIES]
        ]
    return data


def now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


class Manifest:
    """The manifest of one population run directory, saved atomically after every change."""

    def __init__(self, path: str, data: Dict[str, Any]):
        self.path = path
        self.data = data

    @classmethod
    def path_in(cls, run_dir: str) -> str:
        return storage.join(run_dir, MANIFEST_FILE)

    @classmethod
    def load(cls, run_dir: str) -> Optional["Manifest"]:
        """The manifest in ``run_dir``, or None if there is none yet."""
        path = cls.path_in(run_dir)
        if not storage.exists(path):
            return None
        try:
            data = json.loads(storage.read_text(path))
        except (json.JSONDecodeError, UnicodeDecodeError) as error:
            raise ManifestError(
                f"The population manifest {path!r} is not valid JSON ({error}). It is written atomically, "
                "so it was edited by hand; restore it or use a new run directory."
            ) from None
        if not isinstance(data, dict):
            raise ManifestError(
                f"The population manifest {path!r} holds a JSON {type(data).__name__}, not an object. It is written "
                "atomically, so it was edited by hand; restore it or use a new run directory."
            )
        if data.get(KIND_KEY) != KIND:
            raise ManifestError(
                f"{path!r} is not an rllib-sipo population manifest (kind={data.get(KIND_KEY)!r}, "
                f"expected {KIND!r}); pass another run directory."
            )
        version = data.get(FORMAT_VERSION_KEY)
        if not isinstance(version, int) or isinstance(version, bool) or version < LEGACY_FORMAT_VERSION:
            raise ManifestError(
                f"The manifest {path!r} has format_version={version!r}: it must be an integer >= "
                f"{LEGACY_FORMAT_VERSION}. It is written atomically, so it was edited by hand; restore it."
            )
        if version > FORMAT_VERSION:
            raise ManifestError(
                f"The manifest {path!r} has format version {version}, newer than this "
                f"rllib-sipo writes ({FORMAT_VERSION}); upgrade rllib-sipo."
            )
        try:
            data = with_current_setting_names(migrate(data))
        except SIPOSettingsError as error:  # an old name beside its new one: the package never writes both
            raise ManifestError(
                f"The population manifest {path!r}: {error} It was edited by hand; restore it."
            ) from None
        check_paths(data, run_dir)
        # Paths inside are relative to the directory holding the manifest; a copied or synced run
        # directory is where it was loaded from now, whatever it recorded when it was written.
        data[RUN_DIR] = run_dir
        return cls(path, data)

    @classmethod
    def create(cls, run_dir: str, header: Dict[str, Any]) -> "Manifest":
        data = {FORMAT_VERSION_KEY: FORMAT_VERSION, KIND_KEY: KIND, RUN_DIR: run_dir, CREATED: now()}
        data.update(header)
        data[POLICIES] = []
        manifest = cls(cls.path_in(run_dir), data)
        manifest.save()
        return manifest

    def save(self) -> None:
        self.data[UPDATED] = now()
        storage.write_text_atomic(self.path, json.dumps(self.data, indent=2, sort_keys=False, default=str) + "\n")

    @property
    def policies(self) -> List[Dict[str, Any]]:
        return self.data[POLICIES]

    def policy(self, index: int) -> Optional[Dict[str, Any]]:
        """The record of policy ``index`` (1-based), or None."""
        for record in self.policies:
            if record[POLICY] == index:
                return record
        return None

    def ensure_policy(self, index: int) -> Dict[str, Any]:
        record = self.policy(index)
        if record is None:
            record = {key: None for key in RECORD_KEYS}
            record.update({POLICY: index, STATUS: STATUS_RUNNING, ATTEMPTS: 0, WALL_TIME_S: 0.0, EVENTS: []})
            self.policies.append(record)
            self.policies.sort(key=lambda r: r[POLICY])
        return record

    def add_event(self, index: int, event: str, detail: str = "") -> None:
        """Appends an event to policy ``index``'s record and saves."""
        self.ensure_policy(index)[EVENTS].append({EVENT_TIME: now(), EVENT_NAME: event, EVENT_DETAIL: detail})
        self.save()

    def finished_policies(self) -> List[Dict[str, Any]]:
        return [r for r in self.policies if r.get(STATUS) == STATUS_FINISHED]
