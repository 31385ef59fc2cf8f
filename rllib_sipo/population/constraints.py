"""Constraint diagnostics of a training policy, from its Tune results (issue 15; math in
:mod:`rllib_sipo.diversity.diagnostics`).

:class:`ConstraintTracker` collects ``lambda_j`` and ``D_j`` from each result's ``result["sipo"]`` (the
driver-side keys of :mod:`rllib_sipo.algorithm.constants`) and classifies every constraint as
active / vacuous / infeasible (or unmeasured) over the iterations seen so far: the progress line
shows the states, the manifest's events keep the messages, the summary table has a ``constraint``
column. Plain data, so the Tune callback that owns one pickles.
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional

from rllib_sipo.algorithm import constants as C
from rllib_sipo.diversity.diagnostics import DEFAULT_INFEASIBLE_STEPS, ConstraintDiagnosis, diagnose_constraint

#: Manifest record key of a policy's constraint states ({"1": "active", ...}) and its event name.
CONSTRAINT_KEY = "constraint"
EVENT_CONSTRAINT = "constraint"


def _number(value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        return math.nan
    return out


class ConstraintTracker:
    """Per-archive ``(lambda_j, D_j)`` history of one policy's training and its diagnoses."""

    def __init__(
        self,
        delta: float,
        lambda_max: float,
        infeasible_steps: int = DEFAULT_INFEASIBLE_STEPS,
        module_id: Optional[str] = None,
    ):
        """``module_id``: read that module's keys (``result["sipo"][module_id]``, several SIPO modules, e.g.
        a PBT member) instead of the single module's (``result["sipo"]``)."""
        self.module_id = module_id
        self.delta = float(delta)
        self.lambda_max = float(lambda_max)
        self.infeasible_steps = infeasible_steps
        self.lambdas: Dict[int, List[float]] = {}
        self.diversities: Dict[int, List[float]] = {}

    def add(self, result: Mapping[str, Any]) -> None:
        """Records one Tune result (``result["sipo"]["lambda_j"]``, ``["diversity_j"]`` (``["D_j"]`` in results
        written before the rename), or those of ``module_id``)."""
        sipo = result.get(C.RESULTS_KEY) or {}
        count = _number(sipo.get(C.NUM_ARCHIVES))
        if self.module_id is not None:
            sipo = sipo.get(self.module_id) or {}
        count = int(count) if math.isfinite(count) else 0
        for j in range(1, count + 1):
            lam = sipo.get(C.per_archive_key(C.LAMBDA, j))
            if lam is None:
                continue
            self.lambdas.setdefault(j, []).append(_number(lam))
            self.diversities.setdefault(j, []).append(_number(C.per_archive_value(sipo, C.DIVERSITY, j)))

    def diagnoses(self) -> List[ConstraintDiagnosis]:
        return [
            diagnose_constraint(
                self.lambdas[j],
                self.diversities[j],
                delta=self.delta,
                lambda_max=self.lambda_max,
                archive=j,
                infeasible_steps=self.infeasible_steps,
            )
            for j in sorted(self.lambdas)
        ]

    def states(self) -> Dict[str, str]:
        """``{"1": "active", "2": "vacuous", ...}``."""
        return {str(d.archive): d.state for d in self.diagnoses()}


def constraint_summary(states: Mapping[str, str]) -> str:
    """The summary table's ``constraint`` cell: one state per archive, e.g. ``"active vacuous"``; ``-`` for none."""
    return " ".join(states[k] for k in sorted(states, key=int)) if states else "-"
