"""The population driver for PBT (``pbt_members = M``): one joint run trains all M policies (paper Eq. 1).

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

from __future__ import annotations

import copy
import json
import time
from typing import Any, Dict, Mapping, Optional, Sequence

from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_MODULE_RETURN_MEAN

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.joint_population import member_id
from rllib_sipo.archives import storage
from rllib_sipo.population import calibration as CAL
from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress
from rllib_sipo.population.driver import _Population, config_to_dict, policy_config
from rllib_sipo.population.experiment import ExperimentSpecError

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


class JointPopulation(_Population):
    """:class:`~rllib_sipo.population.driver._Population` with one joint trial for all M policies."""

    def __init__(self, config, num_policies, storage_path, stop, settings, *args, **kwargs):
        members = config_to_dict(config).get(PBT_MEMBERS)
        if members != num_policies:
            raise ExperimentSpecError(
                f"pbt_members={members!r} trains {members} policies jointly, but num_policies={num_policies}. "
                f"Fix: set num_policies to {members} (sipo.num_policies in YAML), or pbt_members to {num_policies}."
            )
        super().__init__(config, num_policies, storage_path, stop, settings, *args, **kwargs)
        self.policy_stop = copy.deepcopy(self.stop)
        self.stop = joint_stop(self.stop, members)

    def _policy_config(self, base: Mapping[str, Any], run_dir: str, index: int, checkpoints: Sequence[str]):
        """Every member trains in policy 1's run: its config (seed, no archives) for every index."""
        config = policy_config(base, run_dir, 1, self.base_seed, ())
        config[X.CONFIG_ARCHIVES] = []
        return config

    def _archive_member(self, index: int) -> Optional[int]:
        return index

    def _run_policy(self, index: int) -> None:
        if index == 1:
            super()._run_policy(1)
            record = self.manifest.policy(1)
            record[M.JOINT_ENV_STEPS] = record.get(M.JOINT_ENV_STEPS) or record.get(M.ENV_STEPS)
            record.update(self._member_results(record, 1))
            self.manifest.save()
            return
        joint = self.manifest.policy(1)
        started = time.time()
        record = self.manifest.ensure_policy(index)
        record.update({key: copy.deepcopy(joint.get(key)) for key in SHARED_TRAINING_KEYS})
        record[M.JOINT_ENV_STEPS] = joint.get(M.JOINT_ENV_STEPS)
        record.update(self._member_results(joint, index))
        record.update({M.STATUS: M.STATUS_TRAINED, M.ERROR: None})
        record[M.ATTEMPTS] = record.get(M.ATTEMPTS, 0) + 1
        self.manifest.add_event(index, M.EVENT_TRAINED, f"jointly with policy 1 ({member_id(index)} of its trial)")
        try:
            self.signals.where = f"while collecting archive {index}"
            self._collect(index, record)
            self.signals.where = ""
        finally:
            record[M.WALL_TIME_S] = float(record.get(M.WALL_TIME_S) or 0.0) + (time.time() - started)
            self.manifest.save()
        record[M.STATUS] = M.STATUS_FINISHED
        self.manifest.add_event(index, M.EVENT_FINISHED, f"archive {record[M.ARCHIVE_PATH]}")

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
        returns = (json.loads(lines[-1]).get(ENV_RUNNER_RESULTS) or {}).get(EPISODE_MODULE_RETURN_MEAN) or {}
        return progress.as_float(returns.get(member_id(index))) if lines else None
