"""After a policy trains: the state of each of its constraints, read from its trial's results into the manifest.

A policy's record says, per archive ``j``, whether ``D_j >= delta`` held and how (satisfied, reached
late, infeasible at ``multiplier_max``, ...; :class:`rllib_sipo.population.constraints.ConstraintTracker`),
and the manifest's events give the messages, so ``rllib-sipo summary`` can say why a policy is not
diverse without anyone reading TensorBoard. The classification replays Tune's ``result.json`` of the
trial, so it is the same on a resumed run as on a fresh one.
"""

from __future__ import annotations

import json
from typing import Any, Dict, Mapping, Optional

from rllib_sipo.archives import storage
from rllib_sipo.population import calibration as CAL
from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population.constraints import CONSTRAINT_KEY, EVENT_CONSTRAINT, ConstraintTracker
from rllib_sipo.population.experiment import build_sipo_config
from rllib_sipo.population.run_layout import RunLayout


def record_diagnosis(
    manifest: "M.Manifest",
    layout: RunLayout,
    index: int,
    record: Dict[str, Any],
    wanted: Mapping[str, Any],
    trial: str,
    module_id: Optional[str] = None,
) -> None:
    """Reads ``trial``'s results (of ``module_id``, if given) into policy ``index``'s constraint states and events."""
    path = storage.join(layout.path(trial), CAL.RESULT_FILE)
    if not storage.exists(path):
        return
    config = build_sipo_config({k: v for k, v in wanted.items() if k not in X.DRIVER_OWNED_KEYS})
    if config.delta is None or config.constraint_mode == "filter":
        # DIPG ("mmd") has no threshold; the filter takes no dual step: no multiplier to read a state from.
        return
    tracker = ConstraintTracker(config.delta, config.multiplier_max, module_id=module_id)
    for line in storage.read_text(path).splitlines():
        if line.strip():
            tracker.add(json.loads(line))
    record[CONSTRAINT_KEY] = tracker.states()
    for diagnosis in tracker.diagnoses():
        manifest.add_event(index, EVENT_CONSTRAINT, diagnosis.message)
