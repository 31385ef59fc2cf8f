"""One policy's training as a Tune trial of the ``"SIPO"`` trainable: started, restored or restarted, then recorded.

Training through Tune keeps Tune's loggers, checkpoints, reporters and fault tolerance unchanged. What
the population adds is the choice of how the trial starts, made from what the run directory holds:
a new experiment; ``Tuner.restore`` of an interrupted one from its latest checkpoint; an experiment
whose state is damaged set aside (``Tuner.restore`` on it would wait forever,
:mod:`rllib_sipo.population.tune_state`) and a new trial from its newest intact checkpoint; one
killed before its first checkpoint set aside and started again. Nothing is ever deleted. When the
trial ends, :meth:`PolicyTrials.train` records its results in the policy's manifest record, or says
why it ended early (failed, interrupted, stopped by a signal, abandoned as infeasible).
"""

from __future__ import annotations

import os
import sys
from typing import Any, Dict, Mapping, Optional, Sequence

from rllib_sipo.algorithm import constants as C
from rllib_sipo.archives import storage
from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress, tune_state
from rllib_sipo.population.errors import PopulationError, PopulationInterrupted
from rllib_sipo.population.experiment import SIPOPopulationSettings, build_sipo_config
from rllib_sipo.population.restart_attempts import RestartAttempts
from rllib_sipo.population.run_layout import RunLayout
from rllib_sipo.population.signals import DriverStopped, StopSignals
from rllib_sipo.ray_compat import tuner_restoring_checkpoint

TRAINABLE = "SIPO"


class PolicyTrials:
    """The Tune trials of one population's policies, all in its run directory."""

    def __init__(
        self,
        manifest: M.Manifest,
        layout: RunLayout,
        settings: SIPOPopulationSettings,
        restarts: RestartAttempts,
        signals: StopSignals,
        *,
        callbacks: Sequence[Any],
        show_progress: bool,
        tune_verbose: int,
        label: str,
    ):
        self.manifest = manifest
        self.layout = layout
        self.settings = settings
        self.restarts = restarts
        self.signals = signals
        self.callbacks = list(callbacks)
        self.show_progress = show_progress
        self.tune_verbose = tune_verbose
        self.label = label

    def train(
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
        trial_relative = self.layout.relative(result.path)
        ended = (
            None
            if self.signals.received
            else self.restarts.ended_early(wanted, stop, record, self.layout.path(trial_relative))
        )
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
        relative = self.layout.relative(result.checkpoint.path)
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
        return None

    def _tuner(
        self,
        index: int,
        record: Dict[str, Any],
        wanted: Dict[str, Any],
        config_changed: bool,
        stop: Mapping[str, Any],
    ):
        from ray import tune

        experiment_path = self.layout.path(record[M.TUNE_EXPERIMENT_PATH])
        restore_from = None
        if storage.exists(experiment_path):
            # Read without running code before Tune sees it: a damaged state makes Tuner.restore wait forever.
            problem = None if config_changed else tune_state.experiment_state_problem(experiment_path)
            checkpoint = None if config_changed else next(iter(tune_state.checkpoints(experiment_path)), None)
            restored = tune_state.restored_checkpoint(experiment_path) if problem is None and checkpoint else None
            if restored and restored.path:
                # An intact state resumes from its latest registered checkpoint: one cut short fails every rerun.
                problem = tune_state.checkpoint_problem(restored.path, self.layout.run_dir)
            elif restored:
                problem = (
                    f"its state would restore {restored.name}, which no longer exists (the run stopped after "
                    "num_to_keep removed it and before Tune saved its state again)"
                )
            elif problem is None and checkpoint:
                # Tune would restore the trial without a checkpoint and retrain it from scratch.
                problem = (
                    f"its state registers no checkpoint although {os.path.basename(checkpoint)} was written (the run "
                    "stopped before Tune saved its state again)"
                )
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
                    lambda_max=config.multiplier_max,
                    joint_members=config.pbt_members,
                    latents=config.smerl_latents,
                ),
            )
        run_config = tune.RunConfig(
            name=os.path.basename(record[M.TUNE_EXPERIMENT_PATH]),
            storage_path=self.layout.run_dir,
            stop=self.restarts.trial_stop(config, stop, record),
            verbose=self.tune_verbose,
            callbacks=callbacks,
            checkpoint_config=tune.CheckpointConfig(
                checkpoint_frequency=self.settings.checkpoint_frequency,
                checkpoint_at_end=True,
                num_to_keep=self.settings.checkpoint_num_to_keep,
            ),
        )
        # The new trial starts from that checkpoint (RLlib's state holds the iteration and the step counters).
        return tuner_restoring_checkpoint(TRAINABLE, config, run_config, restore_from)

    def _set_damaged_aside(self, index: int, experiment_path: str, problem: str) -> Optional[str]:
        """Moves a Tune experiment that cannot be restored aside (``policy_<i>.damaged``, never deleted),
        records and prints why, and returns the checkpoint its policy restarts from (None: from scratch).

        ``Tuner.restore`` on a damaged experiment state waits forever (:mod:`rllib_sipo.population.tune_state`),
        so the policy's training starts a new Tune experiment, from the newest checkpoint under the old one
        that is whole. Only local run directories restart from a checkpoint (Tune restores from a local path).
        """
        run_dir = self.layout.run_dir
        aside = storage.free_name(f"{experiment_path}.damaged")
        storage.move(experiment_path, aside)
        found = tune_state.latest_intact_checkpoint(aside, run_dir)
        passed = "".join(f" (passed over {path}: {why})" for path, why in found.skipped[:3])
        restore_from = found.path if found.path and not storage.is_uri(run_dir) else None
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
