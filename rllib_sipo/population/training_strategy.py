"""Iterative learning (paper Alg. 1): which config each policy trains with and what the loop records around it.

The population loop (:mod:`rllib_sipo.population.driver`) is the same for iterative learning and for
PBT; what differs is who trains policy ``i`` and with which config. :class:`IterativeLearning` is
the paper's scheme and the default: policy ``i`` trains in its own Tune trial with archives
``1..i-1`` and seed ``base_seed + i - 1``. PBT (:mod:`rllib_sipo.population.joint_training`) is a
subclass the loop calls through the same hooks, so the loop's bookkeeping (manifest, resume,
restarts, signals) is written once.
"""

from __future__ import annotations

import copy
from typing import Any, Dict, List, Mapping, Optional, Sequence

from rllib_sipo.algorithm.settings import ACTION_MEASURES
from rllib_sipo.archives import storage
from rllib_sipo.archives.storage import jsonable
from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population import restarts as R
from rllib_sipo.population.diagnosis import record_diagnosis
from rllib_sipo.population.errors import PopulationError
from rllib_sipo.population.run_layout import RunLayout, archive_path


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


class IterativeLearning:
    """Policy ``i`` trains in its own Tune trial, against archives ``1..i-1`` (paper Alg. 1)."""

    def __init__(self, base_seed: int, layout: RunLayout, num_policies: int):
        self.base_seed = base_seed
        self.layout = layout
        self.num_policies = num_policies

    def policy_config(self, base: Mapping[str, Any], run_dir: str, index: int, checkpoints: Sequence[str]):
        """The config policy ``index`` trains with (:func:`policy_config`)."""
        return policy_config(base, run_dir, index, self.base_seed, checkpoints)

    def attempt_config(self, base, run_dir: str, index: int, checkpoints: Sequence[str], restarts: int):
        """The config of policy ``index``'s attempt after ``restarts`` abandoned ones (another seed each)."""
        config = self.policy_config(base, run_dir, index, checkpoints)
        if restarts:
            config[X.CONFIG_SEED] = R.restart_seed(config[X.CONFIG_SEED], restarts)
        return config

    def attempt_configs(self, base, index: int, checkpoints: Sequence[str], restarts: int):
        """The attempt's config to train (paths in this run directory) and to record (run-dir relative)."""
        wanted = self.attempt_config(base, self.layout.run_dir, index, checkpoints, restarts)
        return wanted, jsonable(self.attempt_config(base, "", index, checkpoints, restarts))

    def archive_member(self, index: int) -> Optional[int]:
        """The PBT member whose rollouts make archive ``index`` (None: the run's only policy)."""
        return None

    def before_training(self, manifest: "M.Manifest", index: int) -> None:
        """Before policy ``index``'s record is read: each policy trains in its own trial, nothing to fill in."""

    def after_training(self, manifest: "M.Manifest", index: int, record: Dict[str, Any], wanted: Mapping[str, Any]):
        """Policy ``index`` trained in this call: classify each of its constraints over its training results."""
        if index < 2 or not record.get(M.TRIAL_PATH):
            return
        record_diagnosis(manifest, self.layout, index, record, wanted, record[M.TRIAL_PATH])

    def before_collecting(self, manifest: "M.Manifest", index: int, record: Dict[str, Any]) -> None:
        """Before archive ``index`` is collected: the record already holds the policy's own trial."""
