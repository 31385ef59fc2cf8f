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
import time
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Sequence

from rllib_sipo.algorithm.sipo import register_with_ray
from rllib_sipo.archives import storage
from rllib_sipo.archives.lock import RunDirectoryLock
from rllib_sipo.archives.storage import jsonable
from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress, resources
from rllib_sipo.population import restarts as R
from rllib_sipo.population.archive_collection import collect_policy_archive
from rllib_sipo.population.auto_calibration import choose_after_first_policy, policy_base_config
from rllib_sipo.population.disk_full import disk_full_cause, disk_full_message
from rllib_sipo.population.errors import (
    CalibrationFailed,
    DiskFull,
    PopulationConfigMismatch,
    PopulationError,
    PopulationInterrupted,
    RunDirectoryDamaged,
    RunDirectoryInUse,
)
from rllib_sipo.population.experiment import MAX_CONCURRENT, NUM_POLICIES, SIPOPopulationSettings
from rllib_sipo.population.hash_seed import with_fixed_hash_seed
from rllib_sipo.population.joint_training import JointTraining, check_members, is_joint, joint_stop
from rllib_sipo.population.population_plan import (
    AUTO_ALPHA,
    AUTO_DELTA,
    DEFAULT_BASE_SEED,
    PopulationPlan,
    plan_population,
)
from rllib_sipo.population.restart_attempts import RestartAttempts
from rllib_sipo.population.resume import check_compatible, config_differences, verify_finished
from rllib_sipo.population.run_layout import ARCHIVE_DIR, SUMMARY_FILE, RunLayout, archive_path, hold_run_directory
from rllib_sipo.population.signals import DriverStopped, StopSignals, init_ray
from rllib_sipo.population.training_strategy import IterativeLearning, earlier_checkpoints, policy_config
from rllib_sipo.population.tune_trial import TRAINABLE, PolicyTrials

__all__ = [
    # the population
    "train_population",
    "check_population",
    "PopulationResult",
    "ensure_ray",
    "hold_run_directory",
    # why it stops (rllib_sipo.population.errors)
    "PopulationError",
    "PopulationInterrupted",
    "PopulationConfigMismatch",
    "RunDirectoryDamaged",
    "CalibrationFailed",
    "RunDirectoryInUse",
    "DiskFull",
    # the run directory and the policies' configs, where they were defined before the split
    "ARCHIVE_DIR",
    "SUMMARY_FILE",
    "TRAINABLE",
    "DEFAULT_BASE_SEED",
    "AUTO_DELTA",
    "AUTO_ALPHA",
    "archive_path",
    "policy_config",
    "earlier_checkpoints",
    "config_differences",
    "is_joint",
    "joint_stop",
]

#: The keywords of :func:`train_population` that set a field of :class:`SIPOPopulationSettings`, declared
#: there once: ``num_policies`` is an argument of its own, ``max_concurrent`` belongs to sweeps.
POPULATION_SETTING_KEYWORDS = tuple(
    f.name for f in dataclasses.fields(SIPOPopulationSettings) if f.name not in (NUM_POLICIES, MAX_CONCURRENT)
)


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


class _Population:
    """One call of :func:`train_population`: the loop over policies ``1..M`` and the manifest it keeps.

    Each concern it calls is a module of its own: what the call trains (:mod:`~rllib_sipo.population.population_plan`),
    who trains each policy with which config (:mod:`~rllib_sipo.population.training_strategy`; PBT:
    :mod:`~rllib_sipo.population.joint_training`), the run directory (:mod:`~rllib_sipo.population.run_layout`),
    resume checks (:mod:`~rllib_sipo.population.resume`), the Tune trial (:mod:`~rllib_sipo.population.tune_trial`),
    restarts (:mod:`~rllib_sipo.population.restart_attempts`), what is chosen after policy 1
    (:mod:`~rllib_sipo.population.auto_calibration`) and the archives (:mod:`~rllib_sipo.population.archive_collection`).
    """

    def __init__(
        self,
        plan: PopulationPlan,
        strategy: IterativeLearning,
        layout: RunLayout,
        show_progress: bool,
        tune_verbose: int,
        label: str,
        callbacks,
    ):
        self.plan = plan
        self.strategy = strategy
        self.layout = layout
        self.run_dir = layout.run_dir
        self.base_config = plan.base_config
        self.settings = plan.settings
        self.stop = plan.stop
        self.restarts = RestartAttempts(plan.settings, plan.stop)
        self.show_progress = show_progress
        self.tune_verbose = tune_verbose
        self.label = label
        self.callbacks = list(callbacks or [])
        self.manifest: Optional[M.Manifest] = None
        self.trials: Optional[PolicyTrials] = None
        self.signals = StopSignals()

    # --- manifest --------------------------------------------------------------------------------
    def _header(self) -> Dict[str, Any]:
        return {
            M.NUM_POLICIES: self.settings.num_policies,
            M.BASE_SEED: self.plan.base_seed,
            M.STOP: jsonable(self.stop),
            M.ARCHIVE_SETTINGS: self.settings.archive_settings(),
            M.CONFIG: jsonable(self.base_config),
        }

    def open_manifest(self) -> M.Manifest:
        storage.makedirs(self.run_dir)
        manifest = M.Manifest.load(self.run_dir)
        if manifest is None:
            return M.Manifest.create(self.run_dir, self._header())
        check_compatible(manifest, self.plan, self.strategy, self.run_dir)
        # The header describes the latest call (finished policies keep their own records).
        manifest.data.update(self._header())
        manifest.data[M.RUN_DIR] = self.run_dir
        manifest.save()
        return manifest

    # --- the loop --------------------------------------------------------------------------------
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
        self.trials = PolicyTrials(
            self.manifest,
            self.layout,
            self.settings,
            self.restarts,
            self.signals,
            callbacks=self.callbacks,
            show_progress=self.show_progress,
            tune_verbose=self.tune_verbose,
            label=self.label,
        )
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
        self.layout.remove_dead_writers_temp_files()
        for index in range(1, self.settings.num_policies + 1):
            record = self.manifest.policy(index)
            if record is not None and record.get(M.STATUS) == M.STATUS_FINISHED:
                verify_finished(self.manifest, self.layout, self.plan, record)
                if self.show_progress:
                    print(
                        f"{self.label}[policy {index}/{self.settings.num_policies}] finished earlier: skipped "
                        f"(archive {self.layout.path(record[M.ARCHIVE_PATH])})",
                        flush=True,
                    )
            else:
                self._run_policy(index)
            if index == 1:
                choose_after_first_policy(self.plan, self.manifest, self.layout, self.show_progress, self.label)
        summary = progress.population_table(self.manifest.data)
        self.layout.write_summary(self.manifest.data)
        if self.show_progress:
            print(summary, flush=True)
        return PopulationResult(self.run_dir, copy.deepcopy(self.manifest.data))

    # --- one policy ------------------------------------------------------------------------------
    def _run_policy(self, index: int) -> None:
        self.strategy.before_training(self.manifest, index)
        started = time.time()
        record = self.manifest.ensure_policy(index)
        base = policy_base_config(self.plan, index, self.manifest)
        checkpoints = earlier_checkpoints(self.manifest, index)
        abandoned = record.get(M.RESTARTS) or []
        wanted, recorded = self.strategy.attempt_configs(base, index, checkpoints, len(abandoned))
        config_changed = record.get(M.CONFIG) is not None and (
            record.get(M.CONFIG) != recorded or record.get(M.STOP) != jsonable(R.remaining_stop(self.stop, abandoned))
        )
        if config_changed and abandoned:
            # The abandoned attempts were made with the old settings: the policy starts again from its first seed.
            self.manifest.add_event(
                index, M.EVENT_RESTARTED, f"the config changed; {len(abandoned)} abandoned attempt(s) no longer count"
            )
            record[M.RESTARTS] = abandoned = []
            wanted, recorded = self.strategy.attempt_configs(base, index, checkpoints, 0)
        self._record_attempt(index, record, wanted, recorded, abandoned)
        record[M.ATTEMPTS] = record.get(M.ATTEMPTS, 0) + 1
        record[M.ERROR] = None
        self.manifest.save()
        stale_archive = self.layout.archive(index)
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
                and storage.exists(self.layout.path(record[M.CHECKPOINT_PATH]))
            ):
                self.signals.where = f"while training policy {index}"
                while True:
                    attempt_stop = R.remaining_stop(self.stop, abandoned)
                    ended = self.trials.train(index, record, wanted, config_changed, attempt_stop)
                    if ended is None:
                        break
                    abandoned = self.restarts.abandon(
                        self.manifest, self.layout, index, record, ended, self.show_progress, self.label
                    )
                    wanted, recorded = self.strategy.attempt_configs(base, index, checkpoints, len(abandoned))
                    self._record_attempt(index, record, wanted, recorded, abandoned)
                    config_changed = False
                    self.manifest.save()
                # Trained and recorded (train moved `where` on): what follows is bookkeeping of the collection step.
                self.strategy.after_training(self.manifest, index, record, wanted)
            self.signals.where = f"while collecting archive {index}"
            self.strategy.before_collecting(self.manifest, index, record)
            collect_policy_archive(
                self.manifest, self.layout, self.settings, index, record, self.strategy.archive_member(index)
            )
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


def population_settings(
    caller: str,
    num_policies: Optional[int],
    settings: Optional[SIPOPopulationSettings],
    overrides: Mapping[str, Any],
) -> SIPOPopulationSettings:
    """The population settings of one call: ``settings`` (default: all defaults) with ``num_policies``
    (unless None) and the keyword ``overrides`` in place; an unknown keyword is a ``TypeError``, as Python's own."""
    for name in overrides:
        if name not in POPULATION_SETTING_KEYWORDS:
            raise TypeError(f"{caller}() got an unexpected keyword argument {name!r}")
    settings = settings if settings is not None else SIPOPopulationSettings()
    if num_policies is not None:
        overrides = {**overrides, NUM_POLICIES: num_policies}
    return dataclasses.replace(settings, **overrides)


def train_population(
    config,
    num_policies: Optional[int],
    storage_path: str,
    stop: Mapping[str, Any],
    *,
    settings: Optional[SIPOPopulationSettings] = None,
    progress_output: bool = True,
    tune_verbose: int = 0,
    callbacks: Optional[Sequence[Any]] = None,
    label: str = "",
    **population_settings_keywords: Any,
) -> PopulationResult:
    """Trains (or resumes) a population of ``num_policies`` SIPO policies in the run directory ``storage_path``.

    Args:
        config: a ``SIPOConfig`` or a dict of its settings (env, env_config, delta, alpha, ...), without
            ``archives`` (the driver sets them) and without Tune search spaces (see :func:`rllib_sipo.population.sweep.train_sweep`).
            ``seed`` is the base seed (default 0): policy ``i`` uses ``seed + i - 1``.
        num_policies: M >= 1. Rerunning with a larger M extends a finished population. None: ``settings.num_policies``.
        storage_path: the run directory (local path or pyarrow URI); holds the manifest, Tune runs, archives.
        stop: Tune stop dict of each policy's training, e.g. ``{"num_env_steps_sampled_lifetime": 20000}``.
        settings: the population settings (:class:`~rllib_sipo.population.experiment.SIPOPopulationSettings`,
            the YAML ``sipo:`` block); default: their defaults. ``max_concurrent`` is a sweep's and unused here.
        progress_output: print a line per result and the summary table.
        tune_verbose: Tune's own verbosity (0 = quiet, 1, 2).
        callbacks: extra Tune callbacks for every policy's Tune run.
        label: prefix of the progress lines (the sweep passes the sample name).
        **population_settings_keywords: any field of ``SIPOPopulationSettings`` but ``num_policies`` and
            ``max_concurrent``, in place of its value in ``settings``:

            * ``archive_episodes``, ``archive_explore``, ``archive_keep_observations``: how each archive is
              collected;
            * ``checkpoint_frequency``, ``checkpoint_num_to_keep``: Tune checkpointing within a policy's training;
            * ``restart_infeasible``, ``restart_patience``: abandon an attempt whose constraint is infeasible
              for ``restart_patience`` iterations and train the policy again with another seed, within its
              budget, at most ``restart_infeasible`` times (:mod:`rllib_sipo.population.restarts`; 0: off).

    Returns:
        A :class:`PopulationResult` with the run directory and the manifest.
    """
    population = _make_population(
        config,
        storage_path,
        stop,
        population_settings("train_population", num_policies, settings, population_settings_keywords),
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
    storage_path,
    stop,
    settings: SIPOPopulationSettings,
    *,
    progress_output: bool = True,
    tune_verbose: int = 0,
    callbacks: Optional[Sequence[Any]] = None,
    label: str = "",
) -> _Population:
    """Checks the call (:mod:`rllib_sipo.population.population_plan`) and picks who trains the policies."""
    joint = is_joint(config)
    members = check_members(config, settings.num_policies) if joint else None
    plan = plan_population(config, stop, settings)
    if joint:
        plan = dataclasses.replace(plan, stop=joint_stop(plan.stop, members))
    layout = RunLayout(storage.normalize(storage_path))
    strategy_class = JointTraining if joint else IterativeLearning
    strategy = strategy_class(plan.base_seed, layout, plan.settings.num_policies)
    return _Population(plan, strategy, layout, progress_output, tune_verbose, label, callbacks)


def check_population(
    config,
    num_policies: Optional[int],
    stop: Mapping[str, Any],
    *,
    settings: Optional[SIPOPopulationSettings] = None,
    progress_output: bool = True,
    tune_verbose: int = 0,
    callbacks: Optional[Sequence[Any]] = None,
    label: str = "",
    **population_settings_keywords: Any,
) -> None:
    """Every check :func:`train_population` makes before Ray starts (settings, RLlib's validation, the env
    and its features), training nothing and writing nothing; raises ``ExperimentSpecError``. Takes the
    arguments of :func:`train_population` but the run directory."""
    chosen = population_settings("check_population", num_policies, settings, population_settings_keywords)
    _make_population(
        config,
        "",
        stop,
        chosen,
        progress_output=progress_output,
        tune_verbose=tune_verbose,
        callbacks=callbacks,
        label=label,
    )


def ensure_ray() -> None:
    """Registers the "SIPO" trainable and the package's env names with Tune, then starts Ray if needed.

    A Ray started here gives its workers one string-hash seed, so that a seeded multi-agent run repeats
    (:mod:`rllib_sipo.population.hash_seed`).
    """
    import ray

    register_with_ray()
    if not ray.is_initialized():
        init_ray(runtime_env=with_fixed_hash_seed())  # a group SIGTERM stops the driver, not Ray
