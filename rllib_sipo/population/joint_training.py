"""PBT (``pbt_members = M``): one joint trial trains all M policies (paper Eq. 1), in the population loop.

Iterative learning trains policy ``i`` after policies ``1..i-1``, each run its own Tune trial. PBT
(:mod:`rllib_sipo.algorithm.joint_population`) trains the M members together in one trial, so the
population loop runs that trial once (as policy 1) and then collects one archive per member. The run
directory looks like an iterative one (``population.json`` with M policy records,
``archives/archive_<k>.parquet``), so summaries, reports and the benchmarks read it unchanged:

* policy 1's record holds the joint trial (its Tune experiment, checkpoint and training numbers,
  for all members); policy ``k``'s record (``k >= 2``) points to the same trial and checkpoint;
* every record's ``member`` (``member_<k>``) names the module whose rollouts make archive ``k``;
* budget: each env-step stop criterion is M x the per-policy value given (a member samples ``1/M`` of
  the joint run's steps, so the population spends IL's total); ``training_iteration`` stays as given.
  Together with ``train_batch_size_per_learner`` scaled by M (SIPOConfig), each member sees IL's
  per-policy batch per iteration and IL's per-policy iterations.

SMERL (``smerl_latents = M``, :mod:`rllib_sipo.algorithm.latent_policy`) takes the same path: its one
latent-conditioned policy trains in policy 1's trial (M x the per-policy env steps, its batch M x the user's),
and policy ``k`` is latent ``k - 1``: its record's ``member`` (``member_<k>``) makes its archive and its
evaluation roll out the one module with ``z = k - 1`` fixed.

Resume: as for IL; an interrupted joint trial resumes from its latest checkpoint, and members whose
archive is recorded are skipped. :class:`JointTraining` is the strategy the loop calls for it.
"""

from __future__ import annotations

import copy
import json
from typing import Any, Dict, Mapping, Optional, Sequence

from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_MODULE_RETURN_MEAN

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.joint_population import member_id
from rllib_sipo.archives import storage
from rllib_sipo.population import calibration as CAL
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress
from rllib_sipo.population.constraints import CONSTRAINT_KEY
from rllib_sipo.population.diagnosis import record_diagnosis
from rllib_sipo.population.experiment import ExperimentSpecError, config_to_dict
from rllib_sipo.population.training_strategy import IterativeLearning, policy_config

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
SMERL_LATENTS = "smerl_latents"


def joint_key(config) -> str:
    """The setting that makes ``config`` a joint run: ``smerl_latents`` where it is set, else ``pbt_members``."""
    return SMERL_LATENTS if config_to_dict(config).get(SMERL_LATENTS) else PBT_MEMBERS


def is_joint(config) -> bool:
    """Whether ``config`` (a SIPOConfig or a dict) trains its policies in one trial: PBT (``pbt_members >= 2``)
    or SMERL (``smerl_latents >= 2``)."""
    members = config_to_dict(config).get(joint_key(config)) or 0
    return isinstance(members, int) and not isinstance(members, bool) and members >= 2


def joint_stop(stop: Mapping[str, Any], members: int) -> Dict[str, Any]:
    """The joint trial's stop: every env-step criterion x ``members`` (the others as given)."""
    return {key: value * members if "env_steps" in key else value for key, value in stop.items()}


def check_members(config, num_policies: int) -> int:
    """PBT's members (SMERL's latents) are the population's policies: ``pbt_members`` (``smerl_latents``) must
    equal ``num_policies``."""
    key = joint_key(config)
    members = config_to_dict(config).get(key)
    if members != num_policies:
        raise ExperimentSpecError(
            f"{key}={members!r} trains {members} policies jointly, but num_policies={num_policies}. "
            f"Fix: set num_policies to {members} (sipo.num_policies in YAML), or {key} to {num_policies}."
        )
    return members


class JointTraining(IterativeLearning):
    """Every member trains in policy 1's trial; member ``k``'s record and archive are made from it."""

    def policy_config(self, base: Mapping[str, Any], run_dir: str, index: int, checkpoints: Sequence[str]):
        """Every member trains in policy 1's run: its config (seed, no archives) for every index."""
        return policy_config(base, run_dir, 1, self.base_seed, ())

    def archive_member(self, index: int) -> Optional[int]:
        return index

    def before_training(self, manifest: "M.Manifest", index: int) -> None:
        """Policy 1 trains the joint trial; policy ``k >= 2`` starts as trained (policy 1's trial and
        checkpoint), so the loop's bookkeeping only collects its archive."""
        if index < 2:
            return
        record = manifest.ensure_policy(index)
        if record.get(M.STATUS) != M.STATUS_TRAINED:
            joint = manifest.policy(1)
            record.update({key: copy.deepcopy(joint.get(key)) for key in SHARED_TRAINING_KEYS})
            record[M.STATUS] = M.STATUS_TRAINED
            manifest.add_event(index, M.EVENT_TRAINED, f"jointly with policy 1 ({member_id(index)} of its trial)")

    def after_training(self, manifest: "M.Manifest", index: int, record: Dict[str, Any], wanted: Mapping[str, Any]):
        """The joint trial's env steps are all members'; ``env_steps`` becomes policy 1's share when collected.
        (PBT refuses restarts, so the trial is never abandoned.) The constraints are diagnosed per member,
        in :meth:`before_collecting` (the joint trial's results hold every member's constraints)."""
        record[M.JOINT_ENV_STEPS] = record.get(M.ENV_STEPS)

    def before_collecting(self, manifest: "M.Manifest", index: int, record: Dict[str, Any]) -> None:
        """Member ``index``'s view of the joint trial goes into its record, then its archive is collected."""
        joint = manifest.policy(1)
        if joint.get(M.JOINT_ENV_STEPS) is None:  # a kill right after training, before it was recorded
            joint[M.JOINT_ENV_STEPS] = joint.get(M.ENV_STEPS)
        record[M.JOINT_ENV_STEPS] = joint[M.JOINT_ENV_STEPS]
        record.update(self._member_results(joint, index))
        if CONSTRAINT_KEY not in record and joint.get(M.TRIAL_PATH):
            # Every member (policy 1 too) has constraints against the others: its module's multipliers and D.
            record_diagnosis(
                manifest, self.layout, index, record, joint[M.CONFIG], joint[M.TRIAL_PATH], module_id=member_id(index)
            )

    def _member_results(self, joint: Dict[str, Any], index: int) -> Dict[str, Any]:
        """Member ``index``'s view of the joint trial: its module id, its share of the env steps, and its
        multipliers, D and constraint flags (keyed by archive ``j``, as an IL record) out of the per-module ones."""
        prefix = f"{member_id(index)}/"
        total = joint.get(M.JOINT_ENV_STEPS)
        out: Dict[str, Any] = {
            M.MEMBER: member_id(index),
            M.ENV_STEPS: total / self.num_policies if total is not None else None,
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
        path = self.layout.path(joint.get(M.TRIAL_PATH))
        result_file = storage.join(path, CAL.RESULT_FILE) if path else None
        if not result_file or not storage.exists(result_file):
            return None
        lines = [line for line in storage.read_text(result_file).splitlines() if line.strip()]
        if not lines:
            return None
        returns = (json.loads(lines[-1]).get(ENV_RUNNER_RESULTS) or {}).get(EPISODE_MODULE_RETURN_MEAN) or {}
        return progress.as_float(returns.get(member_id(index)))
