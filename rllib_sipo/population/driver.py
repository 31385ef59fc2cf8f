"""The population driver: train M policies one after another, each against the archives of the earlier ones.

Policy ``i`` (paper Alg. 1, "iterative learning": the ``i``-th policy, 1-based) is trained by one
Tune trial of the ``"SIPO"`` trainable, so Tune's loggers, checkpoints, reporters and fault
tolerance work unchanged ("iteration" in this package always means one RLlib training iteration of
such a trial). Policy 1 has no archives (plain PPO: "IL runs unconstrained RL at first"); policy
``i`` uses archives ``1..i-1`` and seed ``base_seed + i - 1``. When the trial reaches the stop
criterion the driver records its final checkpoint, restores the policy from it
(``SIPO.from_checkpoint``) and rolls it out to write archive ``i``; then policy ``i + 1`` starts.

Run directory (a local path or any pyarrow filesystem URI)::

    <run_dir>/population.json               manifest (rllib_sipo.population.manifest), rewritten atomically
    <run_dir>/policy_<i>/SIPO_.../...         Tune experiment of policy i (checkpoints, result.json,
                                              TensorBoard events: one TensorBoard run per policy)
    <run_dir>/archives/archive_<i>.parquet    archive i (immutable once written)
    <run_dir>/summary.md                      the summary table

``tensorboard --logdir <run_dir>`` shows the population in one view, each policy its own run
(``policy_<i>/SIPO_...``) with its own training-iteration step axis. Run directories written
before the rename (manifest format 1) keep their ``iteration_<i>/`` experiments; the manifest
records where each one is.

Resume: rerunning the same call on the same directory skips finished policies (after checking
that their archives still have the recorded checksum and that the config has not changed),
resumes an interrupted trial from its latest checkpoint with ``Tuner.restore``, or, if the kill
came before the trial's first checkpoint, sets the partial directory aside (never deletes it)
and trains the policy again. The manifest's per-policy ``events`` say which happened; each call's
``sessions`` entry lists the policies that were finished before it (and so skipped).

Reliability: the driver holds a lock on the run directory (:mod:`rllib_sipo.archives.lock`; a
second driver is refused at once with who holds it), SIGINT and SIGTERM stop it at any moment with
the manifest consistent (:mod:`rllib_sipo.population.signals`), and every setting, the env and the
features are checked before Ray starts (:mod:`rllib_sipo.population.preflight`).

Sweeps of whole populations are in :mod:`rllib_sipo.population.sweep`.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import os
import re
import sys
import time
import uuid
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence

import numpy as np
from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_MODULE_RETURN_MEAN

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.joint_population import member_id
from rllib_sipo.algorithm.settings import ACTION_MEASURES
from rllib_sipo.archives import storage
from rllib_sipo.archives.format import ArchiveError
from rllib_sipo.archives.lock import RunDirectoryLock, RunDirectoryLocked
from rllib_sipo.archives.storage import jsonable
from rllib_sipo.diversity.calibration import AUTO
from rllib_sipo.population import calibration as CAL
from rllib_sipo.population import experiment as X
from rllib_sipo.population import feature_scale as FS
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress, resources, tune_state
from rllib_sipo.population import restarts as R
from rllib_sipo.population.constraints import CONSTRAINT_KEY, EVENT_CONSTRAINT, ConstraintTracker
from rllib_sipo.population.disk_full import disk_full_cause, disk_full_message
from rllib_sipo.population.experiment import (
    ExperimentSpecError,
    SIPOPopulationSettings,
    build_sipo_config,
    check_config_keys,
    config_to_dict,
    has_search_space,
    validate_stop,
)
from rllib_sipo.population.hash_seed import with_fixed_hash_seed
from rllib_sipo.population.preflight import check_population_config
from rllib_sipo.population.signals import DriverStopped, StopSignals, ray_in_its_own_group
from rllib_sipo.registration import register_with_ray

ARCHIVE_DIR = "archives"
SUMMARY_FILE = "summary.md"
TRAINABLE = "SIPO"
DEFAULT_BASE_SEED = 0
_POLICY_INDEX = "policy_index"  # key of _archive_summary: the policy the archive says it holds
#: The settings that accept "auto" (chosen after policy 1, paper App. B.6).
AUTO_DELTA, AUTO_ALPHA = "delta", "alpha"


class PopulationError(RuntimeError):
    """Training cannot go on; the message says why and how to continue without losing work."""


class PopulationInterrupted(PopulationError):
    """The Tune run of a policy ended before its stop criterion (e.g. Ctrl-C). Rerun to resume."""


class PopulationConfigMismatch(ExperimentSpecError):
    """The run directory holds finished policies made with another config or stop criterion."""


class RunDirectoryDamaged(PopulationError):
    """A finished policy's archive is missing or changed: no rerun can fix it (the CLI exits 2)."""


class CalibrationFailed(PopulationError):
    """``delta`` / ``alpha: auto`` found nothing to calibrate from after policy 1 (e.g. a return that never
    rose): a rerun of the same config cannot fix it (the CLI exits 2); policy 1 is kept."""


class RunDirectoryInUse(PopulationError):
    """Another driver holds the run directory (:mod:`rllib_sipo.archives.lock`); nothing was changed."""


class DiskFull(PopulationError):
    """A write of the run hit a full disk (ENOSPC); nothing computed is lost and, with space freed, a rerun
    resumes (the CLI exits 1). The message (:func:`rllib_sipo.population.disk_full.disk_full_message`)
    names the path, the free space on its filesystem and roughly how much is needed."""


def hold_run_directory(directory: str, purpose: str) -> RunDirectoryLock:
    """Takes the run-directory lock (see :mod:`rllib_sipo.archives.lock`) or raises :class:`RunDirectoryInUse`."""
    try:
        return RunDirectoryLock(directory, purpose=purpose).acquire()
    except RunDirectoryLocked as error:
        raise RunDirectoryInUse(str(error)) from None


@dataclass
class PopulationResult:
    """What :func:`train_population` returns: the run directory and its final manifest."""

    run_dir: str
    manifest: Dict[str, Any]

    @property
    def policies(self) -> List[Dict[str, Any]]:
        return self.manifest[M.POLICIES]

    def path(self, relative: str) -> str:
        """A manifest path (relative to the run directory) as a full path or URI."""
        return storage.join(self.run_dir, relative)

    def archive_paths(self) -> List[str]:
        return [self.path(r[M.ARCHIVE_PATH]) for r in self.policies if r.get(M.STATUS) == M.STATUS_FINISHED]

    def checkpoint_paths(self) -> List[str]:
        return [self.path(r[M.CHECKPOINT_PATH]) for r in self.policies if r.get(M.CHECKPOINT_PATH)]

    def summary(self) -> str:
        return progress.population_table(self.manifest)


def archive_path(run_dir: str, index: int) -> str:
    """Where archive ``index`` (1-based) of a run directory lives (``run_dir=""``: the relative path)."""
    return (
        storage.join(run_dir, ARCHIVE_DIR, f"archive_{index}.parquet")
        if run_dir
        else f"{ARCHIVE_DIR}/archive_{index}.parquet"
    )


def policy_config(
    base: Mapping[str, Any], run_dir: str, index: int, base_seed: int, checkpoints: Sequence[str] = ()
) -> Dict[str, Any]:
    """The config dict of policy ``index``: the base config, seed ``base_seed + index - 1``,
    archives ``1..index-1`` (under ``run_dir``; ``""`` gives the relative paths the manifest records).

    With an action-based measure (``diversity_measure="ce"``: the CE ablation, RSPO) the learner also
    needs the archived policies: ``checkpoints`` are the run-directory-relative final checkpoints of
    policies ``1..index-1`` (the manifest's ``checkpoint_path``), set as ``archive_policy_checkpoints``.
    """
    config = copy.deepcopy(dict(base))
    config[X.CONFIG_SEED] = base_seed + index - 1
    config[X.CONFIG_ARCHIVES] = [archive_path(run_dir, j) for j in range(1, index)]
    if config.get(X.CONFIG_DIVERSITY_MEASURE) in ACTION_MEASURES:
        if len(checkpoints) != index - 1:
            raise PopulationError(
                f"policy {index} scores actions with the policies before it, but {len(checkpoints)} of their "
                f"{index - 1} final checkpoints are known."
            )
        config[X.CONFIG_ARCHIVE_POLICY_CHECKPOINTS] = [storage.join(run_dir, c) if run_dir else c for c in checkpoints]
    return config


def earlier_checkpoints(manifest: "M.Manifest", index: int) -> List[str]:
    """The recorded final checkpoints (run-directory relative) of the finished policies before ``index``."""
    records = [manifest.policy(j) for j in range(1, index)]
    return [r[M.CHECKPOINT_PATH] for r in records if r is not None and r.get(M.CHECKPOINT_PATH)]


def config_differences(recorded: Any, wanted: Any, prefix: str = "") -> List[str]:
    """Dotted paths where two JSON values differ."""
    if isinstance(recorded, dict) and isinstance(wanted, dict):
        out = []
        for key in sorted(set(recorded) | set(wanted)):
            path = f"{prefix}.{key}" if prefix else key
            if key not in recorded or key not in wanted:
                out.append(path)
            else:
                out.extend(config_differences(recorded[key], wanted[key], path))
        return out
    return [] if recorded == wanted else [prefix or "<value>"]


def _describe(values: Mapping[str, Any], paths: Sequence[str]) -> str:
    def get(path):
        value: Any = values
        for part in path.split("."):
            if not isinstance(value, dict) or part not in value:
                return "<unset>"
            value = value[part]
        return value

    return ", ".join(f"{p}={get(p)!r}" for p in paths)


def _archive_summary(path: str) -> Dict[str, Any]:
    """Checksum, size, mean episode return and mean final-state features of an archive."""
    from rllib_sipo.archives.format import read_archive

    archive = read_archive(path)
    last = archive.final_state_mask()
    returns = archive.table.column("episode_return").to_numpy(zero_copy_only=False)[last]
    features = archive.features[last][:, -archive.metadata.feature_dim :]
    return {
        M.ARCHIVE_CHECKSUM: archive.metadata.checksum,
        M.ARCHIVE_NUM_EPISODES: archive.metadata.num_episodes,
        M.ARCHIVE_NUM_STATES: archive.metadata.num_states,
        M.ARCHIVE_RETURN_MEAN: float(np.mean(returns)) if len(returns) else None,
        M.FINAL_STATE_FEATURES_MEAN: [float(x) for x in features.mean(axis=0)] if len(features) else None,
        _POLICY_INDEX: archive.metadata.policy_index,
    }


class _Population:
    """One call of :func:`train_population` (state shared by its steps)."""

    def __init__(
        self,
        config,
        num_policies,
        storage_path,
        stop,
        settings: SIPOPopulationSettings,
        show_progress: bool,
        tune_verbose: int,
        label: str,
        callbacks,
    ):
        # What the user wrote, plus what `delta: auto` chooses for the settings they left out.
        self.base_config = CAL.with_auto_defaults(config_to_dict(config))
        if has_search_space(self.base_config):
            raise ExperimentSpecError(
                "train_population: the config holds Tune search spaces (grid_search / tune.choice ...). "
                "Fix: call rllib_sipo.population.sweep.train_sweep (one population per sample), or resolve them first."
            )
        check_config_keys(self.base_config)
        self.base_seed = self.base_config.pop(X.CONFIG_SEED, None)
        self.base_seed = DEFAULT_BASE_SEED if self.base_seed is None else self.base_seed
        if isinstance(self.base_seed, bool) or not isinstance(self.base_seed, int):
            raise ExperimentSpecError(
                f"seed={self.base_seed!r} is invalid: it must be an int (policy i uses seed + i - 1). Fix: seed: 0."
            )
        settings = dataclasses.replace(settings, num_policies=num_policies)
        settings.validate()
        self.settings = settings
        self.stop = validate_stop(stop, custom_metrics=any(self.base_config.get(k) for k in X.CALLBACK_KEYS))
        # DIPG ("mmd", App. D.3) maximizes the MMD to the closest archive: it has no threshold.
        thresholded = self.base_config.get("diversity_measure") != "mmd"
        if num_policies >= 2 and thresholded and self.base_config.get(X.CONFIG_DELTA) is None:
            raise ExperimentSpecError(
                f"delta is not set, but num_policies={num_policies} means policies 2..{num_policies} train under "
                "the constraint D_j >= delta. Fix: set delta (config.delta / .training(delta=...)), e.g. 1.2-1.4 x "
                "the diversity between two unconstrained policies (paper App. B.6)."
            )
        self._check_restarts(settings, thresholded)
        # Before Ray starts and before anything is written (the CLI exits 2 on these).
        check_population_config(self.base_config, policy_config(self.base_config, "", 1, self.base_seed))
        #: The settings whose value is "auto": chosen once after policy 1 (rllib_sipo.population.calibration).
        self.auto = [name for name in (AUTO_DELTA, AUTO_ALPHA) if self.base_config.get(name) == AUTO]
        self.run_dir = storage.normalize(storage_path)
        self.show_progress = show_progress
        self.tune_verbose = tune_verbose
        self.label = label
        self.callbacks = list(callbacks or [])
        self.manifest: Optional[M.Manifest] = None
        self.signals = StopSignals()

    def _check_restarts(self, settings: SIPOPopulationSettings, thresholded: bool) -> None:
        """Restarts need a multiplier to read (a threshold and dual steps) and a budget they can share out."""
        if not settings.restart_infeasible:
            return
        where = f"sipo.{X.RESTART_INFEASIBLE}={settings.restart_infeasible}"
        if is_joint(self.base_config):
            raise ExperimentSpecError(
                f"{where}: PBT (pbt_members) trains all members in one trial, so one member cannot be restarted. "
                f"Fix: set sipo.{X.RESTART_INFEASIBLE}: 0 for PBT."
            )
        if not thresholded or self.base_config.get("constraint_mode") == "filter":
            raise ExperimentSpecError(
                f"{where}: a restart is decided by lambda_j at lambda_max with D_j < delta, but this run has no "
                "multiplier (diversity_measure 'mmd' has no threshold; constraint_mode 'filter' takes no dual step). "
                f"Fix: set sipo.{X.RESTART_INFEASIBLE}: 0, or use constraint_mode: lagrangian."
            )
        if not R.counted_keys(self.stop):
            raise ExperimentSpecError(
                f"{where}: a restart trains with what the abandoned attempt left of the budget, but stop={self.stop} "
                f"counts none of {list(R.COUNTED_STOP_KEYS)}. Fix: stop on one of them, e.g. "
                "{num_env_steps_sampled_lifetime: 160000}."
            )

    def _base_for(self, index: int, manifest: Optional[M.Manifest] = None) -> Dict[str, Any]:
        """The base config of policy ``index``: from policy 2 on, with the population's feature scale
        (chosen after policy 1) as ``feature_bounds`` and "auto" values replaced by the calibration."""
        if index < 2:
            return self.base_config
        manifest = manifest or self.manifest
        base = FS.scaled(self.base_config, manifest.data if manifest is not None else {})
        if not self.auto:
            return base
        calibration = manifest.data.get(CAL.CALIBRATION) if manifest is not None else None
        if not calibration:
            raise PopulationError(
                f"policy {index} needs the calibrated {self.auto} (chosen after policy 1), but the manifest has none."
            )
        return {**base, **{name: calibration[name] for name in self.auto}}

    def _ensure_feature_scale(self) -> None:
        """After policy 1: choose the population's feature scale once and record it (fixed for resumes).

        Only where min-max normalization has no ``feature_bounds``, and not for a run directory whose
        policy 2 started before feature scales were recorded (it keeps the archives' bounds it had).
        """
        data = self.manifest.data
        if self.settings.num_policies < 2 or data.get(FS.FEATURE_SCALE) or not FS.needs_feature_scale(self.base_config):
            return
        if any(r.get(M.CONFIG) is not None for r in data.get(M.POLICIES, []) if r[M.POLICY] >= 2):
            return
        record = self.manifest.policy(1)
        scale = FS.population_feature_scale(
            self.base_config, self._path(record.get(M.TRIAL_PATH)), self._path(record[M.ARCHIVE_PATH])
        )
        if scale is None:
            return
        data[FS.FEATURE_SCALE] = scale.to_dict()
        self.manifest.add_event(1, FS.EVENT_FEATURE_SCALE, scale.describe())
        if self.show_progress:
            print(f"{self.label}[feature scale] {scale.describe()}", flush=True)

    def _ensure_calibration(self) -> None:
        """After policy 1: choose every "auto" setting once, record it in the manifest (fixed for resumes)."""
        if not self.auto or self.settings.num_policies < 2 or self.manifest.data.get(CAL.CALIBRATION):
            return
        record = self.manifest.policy(1)
        archive = self._path(record[M.ARCHIVE_PATH])
        scaled = FS.scaled(self.base_config, self.manifest.data)
        probe = build_sipo_config(
            {**scaled, AUTO_DELTA: 1.0, AUTO_ALPHA: 1.0, "seed": self.base_seed, "archives": [archive]}
        )
        returns = CAL.trial_returns(self._path(record[M.TRIAL_PATH])) if AUTO_ALPHA in self.auto else None
        fixed_delta = None if AUTO_DELTA in self.auto else self.base_config[AUTO_DELTA]
        try:
            calibration = CAL.auto_calibration(probe, archive, policy_returns=returns, delta=fixed_delta)
        except ValueError as error:
            raise CalibrationFailed(
                f"{', '.join(self.auto)} 'auto' cannot be chosen from policy 1 of {self.run_dir}: {error} Policy 1 "
                "is kept; the later policies were not started. Fix: set the value(s) by hand and run the population "
                "in another run directory (--storage-path or experiment name): policy 1's recorded config says "
                "'auto', so this directory resumes only with 'auto'."
            ) from None
        chosen = calibration.to_dict()
        chosen.update({CAL.CALIBRATION_AUTO: list(self.auto), CAL.CALIBRATION_ARCHIVE: record[M.ARCHIVE_PATH]})
        self.manifest.data[CAL.CALIBRATION] = jsonable(chosen)
        text = f"{', '.join(self.auto)} auto: {calibration.describe()}. Rule: {calibration.rule}"
        self.manifest.add_event(1, CAL.EVENT_CALIBRATED, text)
        if self.show_progress:
            print(f"{self.label}[calibration] {text}", flush=True)

    def _diagnose(self, index: int, record: Dict[str, Any], wanted: Mapping[str, Any]) -> None:
        """Classifies each constraint of policy ``index`` over its training results (manifest + events)."""
        if index < 2 or not record.get(M.TRIAL_PATH):
            return
        self._record_diagnosis(index, record, wanted, record[M.TRIAL_PATH])

    def _record_diagnosis(
        self, index: int, record: Dict[str, Any], wanted: Mapping[str, Any], trial: str, module_id: Optional[str] = None
    ) -> None:
        """Reads ``trial``'s results (of ``module_id``, if given) into policy ``index``'s constraint states and events."""
        path = storage.join(self._path(trial), CAL.RESULT_FILE)
        if not storage.exists(path):
            return
        config = build_sipo_config({k: v for k, v in wanted.items() if k not in X.DRIVER_OWNED_KEYS})
        if config.delta is None or config.constraint_mode == "filter":
            # DIPG ("mmd") has no threshold; the filter takes no dual step: no multiplier to read a state from.
            return
        tracker = ConstraintTracker(config.delta, config.lambda_max, module_id=module_id)
        for line in storage.read_text(path).splitlines():
            if line.strip():
                tracker.add(json.loads(line))
        record[CONSTRAINT_KEY] = tracker.states()
        for diagnosis in tracker.diagnoses():
            self.manifest.add_event(index, EVENT_CONSTRAINT, diagnosis.message)

    def _policy_config(self, base: Mapping[str, Any], run_dir: str, index: int, checkpoints: Sequence[str]):
        """The config policy ``index`` trains with (:func:`policy_config`; PBT's driver overrides it)."""
        return policy_config(base, run_dir, index, self.base_seed, checkpoints)

    def _attempt_config(self, base, run_dir: str, index: int, checkpoints: Sequence[str], restarts: int):
        """The config of policy ``index``'s attempt after ``restarts`` abandoned ones (another seed each)."""
        config = self._policy_config(base, run_dir, index, checkpoints)
        if restarts:
            config[X.CONFIG_SEED] = R.restart_seed(config[X.CONFIG_SEED], restarts)
        return config

    def _attempt_configs(self, base, index: int, checkpoints: Sequence[str], restarts: int):
        """The attempt's config to train (paths in this run directory) and to record (run-dir relative)."""
        wanted = self._attempt_config(base, self.run_dir, index, checkpoints, restarts)
        return wanted, jsonable(self._attempt_config(base, "", index, checkpoints, restarts))

    def _path(self, relative: Optional[str]) -> Optional[str]:
        """Manifest paths are relative to the run directory, so a run directory can be moved or synced."""
        return storage.join(self.run_dir, relative) if relative else None

    # --- manifest --------------------------------------------------------------------------------
    def _header(self) -> Dict[str, Any]:
        return {
            M.NUM_POLICIES: self.settings.num_policies,
            M.BASE_SEED: self.base_seed,
            M.STOP: jsonable(self.stop),
            M.ARCHIVE_SETTINGS: self.settings.archive_settings(),
            M.CONFIG: jsonable(self.base_config),
        }

    def open_manifest(self) -> M.Manifest:
        storage.makedirs(self.run_dir)
        manifest = M.Manifest.load(self.run_dir)
        if manifest is None:
            return M.Manifest.create(self.run_dir, self._header())
        self._check_compatible(manifest)
        # The header describes the latest call (finished policies keep their own records).
        manifest.data.update(self._header())
        manifest.data[M.RUN_DIR] = self.run_dir
        manifest.save()
        return manifest

    def _check_compatible(self, manifest: M.Manifest) -> None:
        """Finished policies are immutable: refuse a rerun whose settings would have made them differently."""
        finished = manifest.finished_policies()
        if not finished:
            return
        problems = []
        for record in finished:
            index = record[M.POLICY]
            try:
                base = self._base_for(index, manifest)
            except PopulationError:
                problems.append(
                    f"policy {index} was trained with {self.auto} = "
                    f"{[record.get(M.CONFIG, {}).get(name) for name in self.auto]}, not 'auto'"
                )
                continue
            abandoned = record.get(M.RESTARTS) or []
            wanted = jsonable(
                self._attempt_config(base, "", index, earlier_checkpoints(manifest, index), len(abandoned))
            )
            paths = config_differences(record.get(M.CONFIG), wanted)
            if paths:
                problems.append(
                    f"policy {index} config differs at {paths} (recorded: {_describe(record.get(M.CONFIG), paths)}; "
                    f"now: {_describe(wanted, paths)})"
                )
            attempt_stop = jsonable(R.remaining_stop(self.stop, abandoned))
            if record.get(M.STOP) != attempt_stop:
                problems.append(f"policy {index} stop was {record.get(M.STOP)}, now {attempt_stop}")
        recorded_archive = manifest.data.get(M.ARCHIVE_SETTINGS)
        if recorded_archive != self.settings.archive_settings():
            paths = config_differences(recorded_archive, self.settings.archive_settings())
            problems.append(f"archive settings differ at {paths} (recorded: {recorded_archive})")
        if problems:
            raise PopulationConfigMismatch(
                f"The run directory {self.run_dir} holds {len(finished)} finished policies made with other "
                "settings: " + "; ".join(problems) + ". Finished policies are never retrained or overwritten. "
                "Fix: rerun with the recorded settings (see population.json) to continue this population, or "
                "pass another --storage-path / experiment name for the new settings."
            )

    # --- one policy ------------------------------------------------------------------------------
    def _verify_finished(self, record: Dict[str, Any]) -> None:
        index = record[M.POLICY]
        path = self._path(record.get(M.ARCHIVE_PATH))
        if not path or not storage.exists(path):
            raise RunDirectoryDamaged(
                f"Policy {index} is finished in {self.manifest.path}, but its archive {path!r} is missing. "
                "Later policies depend on it, so it is not re-collected silently. Fix: restore the file, or start "
                "the population in a new run directory."
            )
        try:
            summary = _archive_summary(path)
        except ArchiveError as error:
            raise RunDirectoryDamaged(
                f"Policy {index} is finished in {self.manifest.path}, but its archive cannot be used, and the "
                f"policies after it train against it, so it is never re-collected silently. {error}"
            ) from None
        if summary[M.ARCHIVE_CHECKSUM] != record.get(M.ARCHIVE_CHECKSUM):
            raise RunDirectoryDamaged(
                f"Policy {index}'s archive {path} has checksum {summary[M.ARCHIVE_CHECKSUM][:12]}..., but the "
                f"manifest recorded {str(record.get(M.ARCHIVE_CHECKSUM))[:12]}...: it was replaced after policy "
                f"{index} finished. Fix: restore the original file, or start a new run directory."
            )
        problem = _checkpoint_problem(self._path(record.get(M.CHECKPOINT_PATH)))
        if problem:
            later = index < self.settings.num_policies
            if later and self.base_config.get(X.CONFIG_DIVERSITY_MEASURE) in ACTION_MEASURES:
                raise RunDirectoryDamaged(
                    f"Policy {index} is finished in {self.manifest.path}, but its final checkpoint {problem}, and "
                    f"the policies after it score actions with it (diversity_measure="
                    f"{self.base_config.get(X.CONFIG_DIVERSITY_MEASURE)!r}). Fix: restore the checkpoint directory, "
                    "or start the population in a new run directory."
                )
            print(
                f"rllib-sipo: warning: policy {index} is finished in {self.manifest.path}, but its final checkpoint "
                f"{problem}. Its archive is intact, so the policies after it still train against it; only "
                f"`rllib-sipo evaluate` needs the checkpoint. Fix: restore the checkpoint directory, evaluate the "
                f"other policies with --policies, or retrain policy {index} in a new run directory.",
                file=sys.stderr,
                flush=True,
            )

    def run(self) -> PopulationResult:
        """Trains the missing policies, holding the run-directory lock and the stop signals throughout."""
        lock = hold_run_directory(
            self.run_dir, f"a population driver{f' ({self.label.strip()})' if self.label else ''}"
        )
        try:
            with self.signals:
                return self._run(lock)
        except Exception as error:
            cause = disk_full_cause(error)
            if cause is None:
                raise
            raise DiskFull(disk_full_message(cause, self.run_dir)) from error
        finally:
            lock.release()

    def _run(self, lock: RunDirectoryLock) -> PopulationResult:
        self.manifest = self.open_manifest()
        finished = [r[M.POLICY] for r in self.manifest.finished_policies()]
        self.manifest.data.setdefault(M.SESSIONS, []).append(
            {
                M.EVENT_TIME: M.now(),
                M.NUM_POLICIES: self.settings.num_policies,
                M.SESSION_FINISHED_BEFORE: finished,
                M.SESSION_STALE_LOCK: lock.took_over,
            }
        )
        self.manifest.save()
        self._remove_dead_writers_temp_files()
        for index in range(1, self.settings.num_policies + 1):
            record = self.manifest.policy(index)
            if record is not None and record.get(M.STATUS) == M.STATUS_FINISHED:
                self._verify_finished(record)
                if self.show_progress:
                    print(
                        f"{self.label}[policy {index}/{self.settings.num_policies}] finished earlier: skipped "
                        f"(archive {self._path(record[M.ARCHIVE_PATH])})",
                        flush=True,
                    )
                if index == 1:
                    self._ensure_feature_scale()
                    self._ensure_calibration()
                continue
            self._run_policy(index)
            if index == 1:
                self._ensure_feature_scale()
                self._ensure_calibration()
        summary = progress.population_table(self.manifest.data)
        self._write_summary()
        if self.show_progress:
            print(summary, flush=True)
        return PopulationResult(self.run_dir, copy.deepcopy(self.manifest.data))

    def _remove_dead_writers_temp_files(self) -> None:
        """Temp files of atomic writes (``<file>.tmp-<pid>-<hex>``) left by a killed driver; with the lock
        held, no live writer owns one. The files they were meant to replace are intact."""
        import pyarrow.fs as pafs

        for directory in (self.run_dir, storage.join(self.run_dir, ARCHIVE_DIR)):
            filesystem, inner = storage.filesystem_and_path(directory)
            if filesystem.get_file_info(inner).type != pafs.FileType.Directory:
                continue
            for info in filesystem.get_file_info(pafs.FileSelector(inner)):
                if info.type == pafs.FileType.File and storage.is_temp_name(info.base_name):
                    filesystem.delete_file(info.path)

    def _write_summary(self) -> None:
        storage.write_text_atomic(
            storage.join(self.run_dir, SUMMARY_FILE), progress.population_markdown(self.manifest.data)
        )

    def _run_policy(self, index: int) -> None:
        started = time.time()
        record = self.manifest.ensure_policy(index)
        base = self._base_for(index)
        checkpoints = earlier_checkpoints(self.manifest, index)
        abandoned = record.get(M.RESTARTS) or []
        wanted, recorded = self._attempt_configs(base, index, checkpoints, len(abandoned))
        config_changed = record.get(M.CONFIG) is not None and (
            record.get(M.CONFIG) != recorded or record.get(M.STOP) != jsonable(R.remaining_stop(self.stop, abandoned))
        )
        if config_changed and abandoned:
            # The abandoned attempts were made with the old settings: the policy starts again from its first seed.
            self.manifest.add_event(
                index, M.EVENT_RESTARTED, f"the config changed; {len(abandoned)} abandoned attempt(s) no longer count"
            )
            record[M.RESTARTS] = abandoned = []
            wanted, recorded = self._attempt_configs(base, index, checkpoints, 0)
        self._record_attempt(index, record, wanted, recorded, abandoned)
        record[M.ATTEMPTS] = record.get(M.ATTEMPTS, 0) + 1
        record[M.ERROR] = None
        self.manifest.save()
        stale_archive = archive_path(self.run_dir, index)
        if config_changed and storage.exists(stale_archive):
            aside = storage.free_name(f"{stale_archive}.superseded")
            storage.move(stale_archive, aside)
            self.manifest.add_event(
                index, M.EVENT_RESTARTED, f"the config changed; the unrecorded archive was moved to {aside}"
            )
        try:
            if not (
                record.get(M.STATUS) == M.STATUS_TRAINED
                and not config_changed
                and record.get(M.CHECKPOINT_PATH)
                and storage.exists(self._path(record[M.CHECKPOINT_PATH]))
            ):
                self.signals.where = f"while training policy {index}"
                while True:
                    ended = self._train(index, record, wanted, config_changed, R.remaining_stop(self.stop, abandoned))
                    if ended is None:
                        break
                    abandoned = self._abandon_attempt(index, record, ended)
                    wanted, recorded = self._attempt_configs(base, index, checkpoints, len(abandoned))
                    self._record_attempt(index, record, wanted, recorded, abandoned)
                    config_changed = False
                    self.manifest.save()
                # Trained and recorded (_train moved `where` on): the constraint diagnosis below is bookkeeping
                # of the collection step.
                self._diagnose(index, record, wanted)
            self.signals.where = f"while collecting archive {index}"
            self._collect(index, record)
            self.signals.where = ""
        except DriverStopped as stop:
            self.manifest.add_event(index, M.EVENT_INTERRUPTED, f"{stop.signal_name} {stop.where}".strip())
            raise
        finally:
            record[M.WALL_TIME_S] = float(record.get(M.WALL_TIME_S) or 0.0) + (time.time() - started)
            self.manifest.save()
        record[M.STATUS] = M.STATUS_FINISHED
        self.manifest.add_event(index, M.EVENT_FINISHED, f"archive {record[M.ARCHIVE_PATH]}")

    def _record_attempt(self, index, record, wanted, recorded, abandoned) -> None:
        """Policy ``index``'s record describes the attempt about to train (its seed, config and stop)."""
        record.update(
            {
                M.SEED: wanted[X.CONFIG_SEED],
                M.CONFIG: recorded,
                M.STOP: jsonable(R.remaining_stop(self.stop, abandoned)),
                M.ARCHIVES_USED: list(recorded[X.CONFIG_ARCHIVES]),
                # A record keeps the experiment it already has (format-1 runs: iteration_<i>/, never moved).
                M.TUNE_EXPERIMENT_PATH: record.get(M.TUNE_EXPERIMENT_PATH) or M.policy_dir(index),
            }
        )

    def _abandon_attempt(self, index: int, record: Dict[str, Any], ended: Dict[str, Any]) -> List[Dict[str, Any]]:
        """Moves the abandoned attempt's Tune directory aside, records it, and returns every abandoned attempt."""
        abandoned = list(record.get(M.RESTARTS) or [])
        experiment_path = self._path(record[M.TUNE_EXPERIMENT_PATH])
        aside = storage.free_name(f"{experiment_path}.abandoned-{len(abandoned) + 1}")
        storage.move(experiment_path, aside)
        _, inner_run_dir = storage.filesystem_and_path(self.run_dir)
        _, inner_aside = storage.filesystem_and_path(aside)
        entry = {
            **ended,
            M.ATTEMPT_SEED: record[M.SEED],
            M.ATTEMPT_EXPERIMENT: os.path.relpath(inner_aside, inner_run_dir),
        }
        abandoned.append(jsonable(entry))
        record[M.RESTARTS] = abandoned
        message = (
            f"attempt {len(abandoned)} (seed {record[M.SEED]}) ended at iteration {ended[M.ATTEMPT_ITERATION]}: "
            f"lambda_{ended[M.ATTEMPT_ARCHIVE]} at lambda_max with D_{ended[M.ATTEMPT_ARCHIVE]} < delta for "
            f"{self.settings.restart_patience} iterations in a row (infeasible); its Tune directory moved to "
            f"{entry[M.ATTEMPT_EXPERIMENT]}; the next attempt (seed "
            f"{R.restart_seed(abandoned[0][M.ATTEMPT_SEED], len(abandoned))}) trains from scratch with what is left "
            f"of the budget: {R.remaining_stop(self.stop, abandoned)}"
        )
        self.manifest.add_event(index, M.EVENT_ABANDONED, message)
        if self.show_progress:
            print(f"{self.label}[policy {index}/{self.settings.num_policies}] {message}", flush=True)
        return abandoned

    def _tuner(
        self,
        index: int,
        record: Dict[str, Any],
        wanted: Dict[str, Any],
        config_changed: bool,
        stop: Mapping[str, Any],
    ):
        from ray import tune

        experiment_path = self._path(record[M.TUNE_EXPERIMENT_PATH])
        restore_from = None
        if storage.exists(experiment_path):
            # Read without running code before Tune sees it: a damaged state makes Tuner.restore wait forever.
            problem = None if config_changed else tune_state.experiment_state_problem(experiment_path)
            checkpoint = None if config_changed else self._latest_checkpoint(experiment_path)
            if config_changed:
                aside = storage.free_name(f"{experiment_path}.superseded")
                storage.move(experiment_path, aside)
                self.manifest.add_event(
                    index,
                    M.EVENT_RESTARTED,
                    f"the config or stop criterion changed since the interrupted run; its Tune "
                    f"directory was moved to {aside}",
                )
            elif problem is None and checkpoint:
                self.manifest.add_event(
                    index,
                    M.EVENT_RESUMED,
                    f"Tuner.restore({experiment_path}); the trial continues from its latest checkpoint {checkpoint}",
                )
                return tune.Tuner.restore(
                    experiment_path, trainable=TRAINABLE, resume_unfinished=True, resume_errored=True
                )
            elif problem is not None and (checkpoint or tune_state.newest_experiment_state(experiment_path)):
                restore_from = self._set_damaged_aside(index, experiment_path, problem)
            else:
                # Without a checkpoint there is nothing to resume; Tune would also restore a trial that
                # never started with its default resources (Ray 2.61), so start again from scratch.
                aside = storage.free_name(f"{experiment_path}.incomplete")
                storage.move(experiment_path, aside)
                self.manifest.add_event(
                    index,
                    M.EVENT_RESTARTED,
                    f"interrupted before its first checkpoint; partial directory moved to {aside}",
                )
        else:
            self.manifest.add_event(
                index, M.EVENT_STARTED, f"seed {wanted[X.CONFIG_SEED]}, {len(wanted[X.CONFIG_ARCHIVES])} archive(s)"
            )
        config = build_sipo_config(wanted)
        config.validate()
        callbacks = list(self.callbacks)
        if self.show_progress:
            callbacks.insert(
                0,
                progress.PopulationProgress(
                    index,
                    self.settings.num_policies,
                    stop,
                    self.label,
                    delta=config.delta,
                    lambda_max=config.lambda_max,
                    joint_members=config.pbt_members,
                ),
            )
        run_config = tune.RunConfig(
            name=os.path.basename(record[M.TUNE_EXPERIMENT_PATH]),
            storage_path=self.run_dir,
            stop=self._stopper(config, stop, record),
            verbose=self.tune_verbose,
            callbacks=callbacks,
            checkpoint_config=tune.CheckpointConfig(
                checkpoint_frequency=self.settings.checkpoint_frequency,
                checkpoint_at_end=True,
                num_to_keep=self.settings.checkpoint_num_to_keep,
            ),
        )
        # Tune's `tune.run(restore=...)`, reached through the Tuner's pass-through: the new trial starts from
        # that checkpoint (RLlib's state holds the iteration and the lifetime step counters).
        tuner_kwargs = {"restore": restore_from} if restore_from else None
        return tune.Tuner(TRAINABLE, param_space=config, run_config=run_config, _tuner_kwargs=tuner_kwargs)

    def _set_damaged_aside(self, index: int, experiment_path: str, problem: str) -> Optional[str]:
        """Moves a Tune experiment that cannot be restored aside (``policy_<i>.damaged``, never deleted),
        records and prints why, and returns the checkpoint its policy restarts from (None: from scratch).

        ``Tuner.restore`` on a damaged experiment state waits forever (:mod:`rllib_sipo.population.tune_state`),
        so the policy's training starts a new Tune experiment, from the newest checkpoint under the old one
        that is whole. Only local run directories restart from a checkpoint (Tune restores from a local path).
        """
        aside = storage.free_name(f"{experiment_path}.damaged")
        storage.move(experiment_path, aside)
        found = tune_state.latest_intact_checkpoint(aside, self.run_dir)
        passed = "".join(f" (passed over {path}: {why})" for path, why in found.skipped[:3])
        restore_from = found.path if found.path and not storage.is_uri(self.run_dir) else None
        if restore_from:
            then = f"training restarts from its latest intact checkpoint {restore_from}{passed}"
        elif found.path:
            then = "training restarts from scratch (a checkpoint on remote storage is not restored into a new trial)"
        else:
            then = f"it holds no intact checkpoint{passed}, so training restarts from scratch"
        message = (
            f"Tune's experiment state of policy {index} cannot be restored: {problem}. Its Tune directory was "
            f"moved to {aside} (kept, not deleted); {then}."
        )
        self.manifest.add_event(index, M.EVENT_RESTARTED, message[:1500])
        print(f"{self.label}rllib-sipo: warning: {message}", file=sys.stderr, flush=True)
        return restore_from

    def _stopper(self, config, stop: Mapping[str, Any], record: Dict[str, Any]):
        """Tune's stop of this attempt: the dict, or (constrained policies, restarts on) the stopper that may
        abandon it. Policy 1 has no constraint (and, with ``delta: auto``, no ``delta`` yet)."""
        if not self.settings.restart_infeasible or not config.archives:
            return dict(stop)
        return self._restart_stopper(config, stop, record)

    def _restart_stopper(self, config, stop: Mapping[str, Any], record: Dict[str, Any]) -> R.InfeasibleRestartStopper:
        abandoned = record.get(M.RESTARTS) or []
        return R.InfeasibleRestartStopper(
            stop,
            self.stop,
            R.spent_by(abandoned),
            delta=config.delta,
            lambda_max=config.lambda_max,
            patience=self.settings.restart_patience,
            restarts_left=self.settings.restart_infeasible - len(abandoned),
        )

    def _ended_early(
        self, wanted: Dict[str, Any], stop, record: Dict[str, Any], trial_path: str
    ) -> Optional[Dict[str, Any]]:
        """The abandonment of a trial that ended before ``stop``, replayed from its results (None: not abandoned)."""
        path = storage.join(trial_path, CAL.RESULT_FILE)
        if not self.settings.restart_infeasible or not wanted.get(X.CONFIG_ARCHIVES) or not storage.exists(path):
            return None
        config = build_sipo_config({k: v for k, v in wanted.items() if k not in X.DRIVER_OWNED_KEYS})
        stopper = self._restart_stopper(config, stop, record)
        archive, last = None, None
        for line in storage.read_text(path).splitlines():
            if line.strip():
                last = json.loads(line)
                archive = stopper.abandon(last)
        if archive is None or last is None or stopper.reached_stop(last):
            return None
        return {
            M.ATTEMPT_ARCHIVE: archive,
            M.ATTEMPT_ITERATION: last.get(progress.TRAINING_ITERATION_KEY),
            M.ATTEMPT_SPENT: R.spent(last),
        }

    @staticmethod
    def _latest_checkpoint(experiment_path: str) -> Optional[str]:
        filesystem, inner = storage.filesystem_and_path(experiment_path)
        import pyarrow.fs as pafs

        found = [
            info.path
            for info in filesystem.get_file_info(pafs.FileSelector(inner, recursive=True))
            if info.type == pafs.FileType.Directory and re.fullmatch(r"checkpoint_\d+", info.base_name)
        ]
        return max(found, key=lambda p: os.path.basename(p)) if found else None

    def _train(
        self, index: int, record: Dict[str, Any], wanted: Dict[str, Any], config_changed: bool, stop: Mapping[str, Any]
    ) -> Optional[Dict[str, Any]]:
        """Trains policy ``index``'s attempt to ``stop`` and records it; returns how it ended if it was abandoned
        (:mod:`rllib_sipo.population.restarts`), else None."""
        tuner = self._tuner(index, record, wanted, config_changed, stop)
        record[M.STATUS] = M.STATUS_RUNNING
        self.manifest.save()
        with self.signals.tune_run():
            results = tuner.fit()
        result = results[0]
        if result.error is not None:
            record[M.STATUS] = M.STATUS_FAILED
            record[M.ERROR] = f"{type(result.error).__name__}: {result.error}"[:2000]
            self.manifest.add_event(index, M.EVENT_FAILED, record[M.ERROR][:300])
            raise PopulationError(
                f"Policy {index} failed in its Tune trial ({result.path}): {record[M.ERROR][:1500]}\n"
                "Its checkpoints are kept. Fix the cause and rerun the same command: its training resumes from its "
                "latest checkpoint; finished policies stay as they are."
            )
        metrics = result.metrics or {}
        _, inner_run_dir = storage.filesystem_and_path(self.run_dir)
        trial_relative = os.path.relpath(result.path, inner_run_dir)
        ended = None if self.signals.received else self._ended_early(wanted, stop, record, self._path(trial_relative))
        if ended is not None:
            return ended
        if not progress.stop_reached(metrics, stop) or result.checkpoint is None:
            record[M.STATUS] = M.STATUS_INTERRUPTED
            if self.signals.received:  # Tune stopped the trial for a SIGINT / SIGTERM; the event follows
                self.manifest.save()
                raise DriverStopped(self.signals.received, self.signals.where)
            self.manifest.add_event(
                index,
                M.EVENT_INTERRUPTED,
                f"Tune ended at training_iteration {metrics.get(progress.TRAINING_ITERATION_KEY)} before {stop}",
            )
            raise PopulationInterrupted(
                f"Policy {index}'s training ended before its stop criterion {stop} (interrupted). Rerun the same command "
                "to resume it from its latest checkpoint."
            )
        relative = os.path.relpath(result.checkpoint.path, inner_run_dir)
        sipo = progress.flatten_sipo(metrics.get(C.RESULTS_KEY) or {})
        record.update(
            {
                M.TRIAL_PATH: trial_relative,
                M.CHECKPOINT_PATH: relative,
                M.ENV_STEPS: progress.as_float(progress.lookup(metrics, progress.ENV_STEPS_KEY)),
                M.TRAINING_ITERATIONS: metrics.get(progress.TRAINING_ITERATION_KEY),
                M.TRAIN_TIME_S: progress.as_float(metrics.get(progress.TIME_TOTAL_KEY)),
                M.FINAL_RETURN: progress.as_float(progress.lookup(metrics, progress.RETURN_KEY)),
                M.LAMBDA: progress.per_archive(sipo, C.LAMBDA),
                M.DIVERSITY: progress.per_archive(sipo, C.DIVERSITY),
                M.CONSTRAINT_SATISFIED: progress.per_archive(sipo, C.CONSTRAINT_SATISFIED),
                M.SIPO_FINAL: sipo,
                M.STATUS: M.STATUS_TRAINED,
            }
        )
        if not self.signals.received:
            # Before the save that says "trained": from then on a stop leaves the archive to collect on the
            # rerun, and its message must say so (a Ctrl-C just after the save was seen reported as training).
            self.signals.where = f"while collecting archive {index}"
        self.manifest.add_event(index, M.EVENT_TRAINED, f"final checkpoint {record[M.CHECKPOINT_PATH]}")
        if self.signals.received:  # it came as the trial reached its stop: trained, archive not yet collected
            raise DriverStopped(self.signals.received, self.signals.where)

    def _archive_member(self, index: int) -> Optional[int]:
        """The PBT member whose rollouts make archive ``index`` (None: the run's only policy)."""
        return None

    @staticmethod
    def _remove_partial_archives(archive_dir: str, index: int) -> None:
        """Deletes half-written archives of ``index`` left by a killed collection (never a final archive)."""
        import pyarrow.fs as pafs

        filesystem, inner = storage.filesystem_and_path(archive_dir)
        for info in filesystem.get_file_info(pafs.FileSelector(inner)):
            if info.base_name.startswith(_partial_prefix(index)):
                filesystem.delete_file(info.path)

    def _collect(self, index: int, record: Dict[str, Any]) -> None:
        """Writes archive ``index`` from the final checkpoint (to a temp name first, then renamed)."""
        from rllib_sipo.algorithm.collect import collect_archive
        from rllib_sipo.algorithm.sipo import SIPO

        final = archive_path(self.run_dir, index)
        summary = None
        if storage.exists(final):
            # Written by an earlier attempt that was killed before the manifest said so.
            try:
                summary = _archive_summary(final)
            except ArchiveError as error:
                # Never recorded, so nothing depends on it: set it aside (not deleted) and collect again.
                aside = storage.free_name(f"{final}.damaged")
                storage.move(final, aside)
                self.manifest.add_event(
                    index, M.EVENT_RESTARTED, f"an unrecorded, unreadable archive was moved to {aside}: {error}"[:600]
                )
        if summary is not None:
            if summary[_POLICY_INDEX] != index:
                raise PopulationError(
                    f"{final} holds the archive of policy {summary[_POLICY_INDEX]}, not {index}; it is not overwritten. "
                    "Fix: move it away and rerun."
                )
            event, detail = M.EVENT_ARCHIVE_ADOPTED, f"{final} was complete (checksum verified)"
        else:
            archive_dir = storage.join(self.run_dir, ARCHIVE_DIR)
            storage.makedirs(archive_dir)
            self._remove_partial_archives(archive_dir, index)
            partial = storage.join(archive_dir, f"{_partial_prefix(index)}{uuid.uuid4().hex[:8]}.parquet")
            algo = SIPO.from_checkpoint(self._path(record[M.CHECKPOINT_PATH]))
            try:
                collect_archive(
                    algo,
                    partial,
                    num_episodes=self.settings.archive_episodes,
                    explore=self.settings.archive_explore,
                    policy_index=index,
                    keep_observations=self.settings.archive_keep_observations,
                    member=self._archive_member(index),
                )
            finally:
                algo.stop()
            storage.move(partial, final)
            summary = _archive_summary(final)
            event, detail = (
                M.EVENT_ARCHIVE_COLLECTED,
                (
                    f"{summary[M.ARCHIVE_NUM_EPISODES]} episodes, {summary[M.ARCHIVE_NUM_STATES]} states, "
                    f"explore={self.settings.archive_explore}"
                ),
            )
        summary.pop(_POLICY_INDEX)
        record[M.ARCHIVE_PATH] = archive_path("", index)
        record.update(summary)
        self.manifest.add_event(index, event, detail)


#: Policy records copy these from the joint trial's record (policy 1).
SHARED_TRAINING_KEYS = (
    M.SEED,
    M.TUNE_EXPERIMENT_PATH,
    M.TRIAL_PATH,
    M.CHECKPOINT_PATH,
    M.TRAINING_ITERATIONS,
    M.TRAIN_TIME_S,
    M.STOP,
    M.CONFIG,
    M.ARCHIVES_USED,
)
PBT_MEMBERS = "pbt_members"


def is_joint(config) -> bool:
    """Whether ``config`` (a SIPOConfig or a dict) asks for PBT (``pbt_members >= 2``)."""
    members = config_to_dict(config).get(PBT_MEMBERS) or 0
    return isinstance(members, int) and not isinstance(members, bool) and members >= 2


def joint_stop(stop: Mapping[str, Any], members: int) -> Dict[str, Any]:
    """The joint trial's stop: every env-step criterion x ``members`` (the others as given)."""
    return {key: value * members if "env_steps" in key else value for key, value in stop.items()}


class _JointPopulation(_Population):
    """PBT (``pbt_members = M``): one joint trial trains all M policies (paper Eq. 1).

    Iterative learning trains policy ``i`` after policies ``1..i-1``, each run its own Tune trial. PBT
    (:mod:`rllib_sipo.algorithm.joint_population`) trains the M members together in one trial, so the
    population driver runs that trial once and then collects one archive per member. The run directory
    looks like an iterative one (``population.json`` with M policy records, ``archives/archive_<k>.parquet``),
    so summaries, reports and the benchmarks read it unchanged:

    * policy 1's record holds the joint trial (its Tune experiment, checkpoint and training numbers,
      for all members); policy ``k``'s record (``k >= 2``) points to the same trial and checkpoint;
    * every record's ``member`` (``member_<k>``) names the module whose rollouts make archive ``k``;
    * budget: each env-step stop criterion is M x the per-policy value given (a member samples ``1/M`` of
      the joint run's steps, so the population spends IL's total); ``training_iteration`` stays as given.
      Together with ``train_batch_size_per_learner`` scaled by M (SIPOConfig), each member sees IL's
      per-policy batch per iteration and IL's per-policy iterations.

    Resume: as for IL; an interrupted joint trial resumes from its latest checkpoint, and members whose
    archive is recorded are skipped.
    """

    def __init__(self, config, num_policies, storage_path, stop, settings, *args, **kwargs):
        members = config_to_dict(config).get(PBT_MEMBERS)
        if members != num_policies:
            raise ExperimentSpecError(
                f"pbt_members={members!r} trains {members} policies jointly, but num_policies={num_policies}. "
                f"Fix: set num_policies to {members} (sipo.num_policies in YAML), or pbt_members to {num_policies}."
            )
        super().__init__(config, num_policies, storage_path, stop, settings, *args, **kwargs)
        self.stop = joint_stop(self.stop, members)

    def _policy_config(self, base: Mapping[str, Any], run_dir: str, index: int, checkpoints: Sequence[str]):
        """Every member trains in policy 1's run: its config (seed, no archives) for every index."""
        return policy_config(base, run_dir, 1, self.base_seed, ())

    def _archive_member(self, index: int) -> Optional[int]:
        return index

    def _run_policy(self, index: int) -> None:
        """Policy 1 trains the joint trial; policy ``k >= 2`` starts as trained (policy 1's trial and
        checkpoint), so the shared bookkeeping only collects its archive."""
        if index >= 2:
            record = self.manifest.ensure_policy(index)
            if record.get(M.STATUS) != M.STATUS_TRAINED:
                joint = self.manifest.policy(1)
                record.update({key: copy.deepcopy(joint.get(key)) for key in SHARED_TRAINING_KEYS})
                record[M.STATUS] = M.STATUS_TRAINED
                self.manifest.add_event(
                    index, M.EVENT_TRAINED, f"jointly with policy 1 ({member_id(index)} of its trial)"
                )
        super()._run_policy(index)

    def _train(
        self, index: int, record: Dict[str, Any], wanted: Dict[str, Any], config_changed: bool, stop: Mapping[str, Any]
    ) -> None:
        super()._train(index, record, wanted, config_changed, stop)  # PBT refuses restarts: never abandoned
        record[M.JOINT_ENV_STEPS] = record.get(M.ENV_STEPS)  # all members; env_steps becomes policy 1's share

    def _collect(self, index: int, record: Dict[str, Any]) -> None:
        """Member ``index``'s view of the joint trial goes into its record, then its archive is collected."""
        joint = self.manifest.policy(1)
        if joint.get(M.JOINT_ENV_STEPS) is None:  # a kill right after training, before _train recorded it
            joint[M.JOINT_ENV_STEPS] = joint.get(M.ENV_STEPS)
        record[M.JOINT_ENV_STEPS] = joint[M.JOINT_ENV_STEPS]
        record.update(self._member_results(joint, index))
        if CONSTRAINT_KEY not in record and joint.get(M.TRIAL_PATH):
            # Every member (policy 1 too) has constraints against the others: its module's multipliers and D.
            self._record_diagnosis(index, record, joint[M.CONFIG], joint[M.TRIAL_PATH], module_id=member_id(index))
        super()._collect(index, record)

    def _diagnose(self, index: int, record: Dict[str, Any], wanted: Mapping[str, Any]) -> None:
        """Per member, in :meth:`_collect` (the joint trial's results hold every member's constraints)."""

    def _member_results(self, joint: Dict[str, Any], index: int) -> Dict[str, Any]:
        """Member ``index``'s view of the joint trial: its module id, its share of the env steps, and its
        multipliers, D and constraint flags (keyed by archive ``j``, as an IL record) out of the per-module ones."""
        prefix = f"{member_id(index)}/"
        total = joint.get(M.JOINT_ENV_STEPS)
        out: Dict[str, Any] = {
            M.MEMBER: member_id(index),
            M.ENV_STEPS: total / self.settings.num_policies if total is not None else None,
        }
        # The joint trial's final result["sipo"], flattened: "member_<k>/lambda_<j>", ...
        final = joint.get(M.SIPO_FINAL) or {}
        for key, name in (
            (M.LAMBDA, C.LAMBDA),
            (M.DIVERSITY, C.DIVERSITY),
            (M.CONSTRAINT_SATISFIED, C.CONSTRAINT_SATISFIED),
        ):
            values = progress.per_archive(final, name)
            out[key] = {k[len(prefix) :]: v for k, v in values.items() if k.startswith(prefix)}
        out[M.FINAL_RETURN] = self._member_return(joint, index)
        return out

    def _member_return(self, joint: Dict[str, Any], index: int) -> Optional[float]:
        """Member ``index``'s final training return (RLlib's per-module episode return mean)."""
        path = self._path(joint.get(M.TRIAL_PATH))
        result_file = storage.join(path, CAL.RESULT_FILE) if path else None
        if not result_file or not storage.exists(result_file):
            return None
        lines = [line for line in storage.read_text(result_file).splitlines() if line.strip()]
        if not lines:
            return None
        returns = (json.loads(lines[-1]).get(ENV_RUNNER_RESULTS) or {}).get(EPISODE_MODULE_RETURN_MEAN) or {}
        return progress.as_float(returns.get(member_id(index)))


def _checkpoint_problem(path: Optional[str]) -> Optional[str]:
    """What keeps ``path`` from being a loadable RLlib checkpoint, read without unpickling anything
    (``rllib_checkpoint.json`` and the constructor file it names), or None."""
    if not path:
        return "is not recorded in the manifest (no checkpoint_path)"
    if not storage.exists(path):
        return f"{path} does not exist"
    metadata = storage.join(path, "rllib_checkpoint.json")
    try:
        names = json.loads(storage.read_text(metadata))
    except (FileNotFoundError, OSError):
        return f"{path} has no rllib_checkpoint.json (RLlib's checkpoint metadata)"
    except ValueError:
        return f"{path} has an rllib_checkpoint.json that is not valid JSON"
    ctor = names.get("class_and_ctor_args_file") if isinstance(names, dict) else None
    if not ctor or not storage.exists(storage.join(path, ctor)):
        return f"{path} lacks the file its rllib_checkpoint.json names ({ctor!r})"
    return None


def _partial_prefix(index: int) -> str:
    return f".archive_{index}.partial-"


def train_population(
    config,
    num_policies: int,
    storage_path: str,
    stop: Mapping[str, Any],
    *,
    archive_episodes: int = X.DEFAULT_ARCHIVE_EPISODES,
    archive_explore: bool = X.DEFAULT_ARCHIVE_EXPLORE,
    archive_keep_observations: bool = X.DEFAULT_ARCHIVE_KEEP_OBSERVATIONS,
    checkpoint_frequency: int = X.DEFAULT_CHECKPOINT_FREQUENCY,
    checkpoint_num_to_keep: Optional[int] = X.DEFAULT_CHECKPOINT_NUM_TO_KEEP,
    restart_infeasible: int = X.DEFAULT_RESTART_INFEASIBLE,
    restart_patience: int = X.DEFAULT_RESTART_PATIENCE,
    progress_output: bool = True,
    tune_verbose: int = 0,
    callbacks: Optional[Sequence[Any]] = None,
    label: str = "",
) -> PopulationResult:
    """Trains (or resumes) a population of ``num_policies`` SIPO policies in the run directory ``storage_path``.

    Args:
        config: a ``SIPOConfig`` or a dict of its settings (env, env_config, delta, alpha, ...), without
            ``archives`` (the driver sets them) and without Tune search spaces (see :func:`rllib_sipo.population.sweep.train_sweep`).
            ``seed`` is the base seed (default 0): policy ``i`` uses ``seed + i - 1``.
        num_policies: M >= 1. Rerunning with a larger M extends a finished population.
        storage_path: the run directory (local path or pyarrow URI); holds the manifest, Tune runs, archives.
        stop: Tune stop dict of each policy's training, e.g. ``{"num_env_steps_sampled_lifetime": 20000}``.
        archive_episodes, archive_explore, archive_keep_observations: how each archive is collected.
        checkpoint_frequency, checkpoint_num_to_keep: Tune checkpointing within a policy's training.
        restart_infeasible, restart_patience: abandon an attempt whose constraint is infeasible for
            ``restart_patience`` iterations and train the policy again with another seed, within its
            budget, at most ``restart_infeasible`` times (:mod:`rllib_sipo.population.restarts`; 0: off).
        progress_output: print a line per result and the summary table.
        tune_verbose: Tune's own verbosity (0 = quiet, 1, 2).
        callbacks: extra Tune callbacks for every policy's Tune run.
        label: prefix of the progress lines (the sweep passes the sample name).

    Returns:
        A :class:`PopulationResult` with the run directory and the manifest.
    """
    population = _make_population(
        config,
        num_policies,
        storage_path,
        stop,
        archive_episodes=archive_episodes,
        archive_explore=archive_explore,
        archive_keep_observations=archive_keep_observations,
        checkpoint_frequency=checkpoint_frequency,
        checkpoint_num_to_keep=checkpoint_num_to_keep,
        restart_infeasible=restart_infeasible,
        restart_patience=restart_patience,
        progress_output=progress_output,
        tune_verbose=tune_verbose,
        callbacks=callbacks,
        label=label,
    )
    lock = hold_run_directory(population.run_dir, "a population driver")  # a second driver: refused at once
    try:
        ensure_ray()
        resources.check_placement([population.base_config], what=f"{label}a trial of this population")
        return population.run()
    finally:
        lock.release()


def _make_population(
    config,
    num_policies,
    storage_path,
    stop,
    *,
    archive_episodes: int = X.DEFAULT_ARCHIVE_EPISODES,
    archive_explore: bool = X.DEFAULT_ARCHIVE_EXPLORE,
    archive_keep_observations: bool = X.DEFAULT_ARCHIVE_KEEP_OBSERVATIONS,
    checkpoint_frequency: int = X.DEFAULT_CHECKPOINT_FREQUENCY,
    checkpoint_num_to_keep: Optional[int] = X.DEFAULT_CHECKPOINT_NUM_TO_KEEP,
    restart_infeasible: int = X.DEFAULT_RESTART_INFEASIBLE,
    restart_patience: int = X.DEFAULT_RESTART_PATIENCE,
    progress_output: bool = True,
    tune_verbose: int = 0,
    callbacks: Optional[Sequence[Any]] = None,
    label: str = "",
) -> _Population:
    settings = SIPOPopulationSettings(
        num_policies=num_policies,
        archive_episodes=archive_episodes,
        archive_explore=archive_explore,
        archive_keep_observations=archive_keep_observations,
        checkpoint_frequency=checkpoint_frequency,
        checkpoint_num_to_keep=checkpoint_num_to_keep,
        restart_infeasible=restart_infeasible,
        restart_patience=restart_patience,
    )
    population_class = _JointPopulation if is_joint(config) else _Population
    return population_class(
        config, num_policies, storage_path, stop, settings, progress_output, tune_verbose, label, callbacks
    )


def check_population(config, num_policies: int, stop: Mapping[str, Any], **population_kwargs) -> None:
    """Every check :func:`train_population` makes before Ray starts (settings, RLlib's validation, the env
    and its features), training nothing and writing nothing; raises ``ExperimentSpecError``."""
    _make_population(config, num_policies, "", stop, **population_kwargs)


def ensure_ray() -> None:
    """Registers the "SIPO" trainable and the package's env names with Tune, then starts Ray if needed.

    A Ray started here gives its workers one string-hash seed, so that a seeded multi-agent run repeats
    (:mod:`rllib_sipo.population.hash_seed`).
    """
    import ray

    register_with_ray()
    if not ray.is_initialized():
        with ray_in_its_own_group():  # a SIGTERM to the driver's process group stops the driver, not Ray
            ray.init(runtime_env=with_fixed_hash_seed())
