"""The driver's side of infeasible restarts: when they may be used, how an attempt is stopped, and what an
abandoned attempt leaves behind.

The rule (when an attempt is a bad draw, what budget the next one gets, its seed) is in
:mod:`rllib_sipo.population.restarts`, a pure function of the trial's results. This module applies it
to one policy of a population: it refuses restart settings that could not work (before Ray starts),
gives each attempt's Tune trial its stop (a dict, or the stopper that may abandon it), replays a
finished trial's results to tell an abandoned attempt from an interrupted one (the same answer after a
resume), and moves an abandoned attempt's Tune directory aside with a manifest record.
"""

from __future__ import annotations

import json
from typing import Any, Dict, List, Mapping, Optional

from rllib_sipo.archives import storage
from rllib_sipo.archives.storage import jsonable
from rllib_sipo.population import calibration as CAL
from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress
from rllib_sipo.population import restarts as R
from rllib_sipo.population.experiment import ExperimentSpecError, SIPOPopulationSettings, build_sipo_config
from rllib_sipo.population.run_layout import RunLayout


def check_restart_settings(
    settings: SIPOPopulationSettings,
    base_config: Mapping[str, Any],
    stop: Mapping[str, Any],
    *,
    thresholded: bool,
    joint: bool,
) -> None:
    """Restarts need a multiplier to read (a threshold and dual steps) and a budget they can share out."""
    if not settings.restart_infeasible:
        return
    where = f"sipo.{X.RESTART_INFEASIBLE}={settings.restart_infeasible}"
    if joint:
        raise ExperimentSpecError(
            f"{where}: PBT (pbt_members) and SMERL (smerl_latents) train all the population's policies in one "
            f"trial, so one of them cannot be restarted. Fix: set sipo.{X.RESTART_INFEASIBLE}: 0 for PBT and SMERL."
        )
    if not thresholded or base_config.get("constraint_mode") == "filter":
        raise ExperimentSpecError(
            f"{where}: a restart is decided by lambda_j at multiplier_max with D_j < delta, but this run has no "
            "multiplier (diversity_measure 'mmd' has no threshold; constraint_mode 'filter' takes no dual step). "
            f"Fix: set sipo.{X.RESTART_INFEASIBLE}: 0, or use constraint_mode: lagrangian."
        )
    if not R.counted_keys(stop):
        raise ExperimentSpecError(
            f"{where}: a restart trains with what the abandoned attempt left of the budget, but stop={stop} "
            f"counts none of {list(R.COUNTED_STOP_KEYS)}. Fix: stop on one of them, e.g. "
            "{num_env_steps_sampled_lifetime: 160000}."
        )


class RestartAttempts:
    """Infeasible restarts of the policies of one population (``settings.restart_infeasible`` per policy)."""

    def __init__(self, settings: SIPOPopulationSettings, budget: Mapping[str, Any]):
        self.settings = settings
        #: The policy's whole stop dict: every attempt shares it out.
        self.budget = budget

    def trial_stop(self, config, stop: Mapping[str, Any], record: Dict[str, Any]):
        """Tune's stop of this attempt: the dict, or (constrained policies, restarts on) the stopper that may
        abandon it. Policy 1 has no constraint (and, with ``delta: auto``, no ``delta`` yet)."""
        if not self.settings.restart_infeasible or not config.archives:
            return dict(stop)
        return self._stopper(config, stop, record)

    def _stopper(self, config, stop: Mapping[str, Any], record: Dict[str, Any]) -> R.InfeasibleRestartStopper:
        abandoned = record.get(M.RESTARTS) or []
        return R.InfeasibleRestartStopper(
            stop,
            self.budget,
            R.spent_by(abandoned),
            delta=config.delta,
            lambda_max=config.multiplier_max,
            patience=self.settings.restart_patience,
            restarts_left=self.settings.restart_infeasible - len(abandoned),
        )

    def ended_early(
        self, wanted: Dict[str, Any], stop, record: Dict[str, Any], trial_path: str
    ) -> Optional[Dict[str, Any]]:
        """The abandonment of a trial that ended before ``stop``, replayed from its results (None: not abandoned)."""
        path = storage.join(trial_path, CAL.RESULT_FILE)
        if not self.settings.restart_infeasible or not wanted.get(X.CONFIG_ARCHIVES) or not storage.exists(path):
            return None
        config = build_sipo_config({k: v for k, v in wanted.items() if k not in X.DRIVER_OWNED_KEYS})
        stopper = self._stopper(config, stop, record)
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

    def abandon(
        self,
        manifest: M.Manifest,
        layout: RunLayout,
        index: int,
        record: Dict[str, Any],
        ended: Dict[str, Any],
        show_progress: bool,
        label: str,
    ) -> List[Dict[str, Any]]:
        """Moves the abandoned attempt's Tune directory aside, records it, and returns every abandoned attempt."""
        abandoned = list(record.get(M.RESTARTS) or [])
        experiment_path = layout.path(record[M.TUNE_EXPERIMENT_PATH])
        aside = storage.free_name(f"{experiment_path}.abandoned-{len(abandoned) + 1}")
        storage.move(experiment_path, aside)
        _, inner_aside = storage.filesystem_and_path(aside)
        entry = {
            **ended,
            M.ATTEMPT_SEED: record[M.SEED],
            M.ATTEMPT_EXPERIMENT: layout.relative(inner_aside),
        }
        abandoned.append(jsonable(entry))
        record[M.RESTARTS] = abandoned
        message = (
            f"attempt {len(abandoned)} (seed {record[M.SEED]}) ended at iteration {ended[M.ATTEMPT_ITERATION]}: "
            f"lambda_{ended[M.ATTEMPT_ARCHIVE]} at multiplier_max with D_{ended[M.ATTEMPT_ARCHIVE]} < delta for "
            f"{self.settings.restart_patience} iterations in a row (infeasible); its Tune directory moved to "
            f"{entry[M.ATTEMPT_EXPERIMENT]}; the next attempt (seed "
            f"{R.restart_seed(abandoned[0][M.ATTEMPT_SEED], len(abandoned))}) trains from scratch with what is left "
            f"of the budget: {R.remaining_stop(self.budget, abandoned)}"
        )
        manifest.add_event(index, M.EVENT_ABANDONED, message)
        if show_progress:
            print(f"{label}[policy {index}/{self.settings.num_policies}] {message}", flush=True)
        return abandoned
