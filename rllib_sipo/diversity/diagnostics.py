"""Is the diversity constraint doing anything? Diagnostics over a policy's dual-ascent history (issue 15).

A constraint ``D_j >= delta`` (Eq. 2) can fail silently in two opposite ways:

* **vacuous**: ``D_j`` stays above ``delta`` and ``lambda_j`` stays 0 for the whole iteration. The
  intrinsic reward never enters the objective (Eq. 6 with ``lambda_j = 0``): this policy is plain
  PPO, and whatever it finds, it found by chance. Usually ``delta`` is on the wrong scale (e.g. copied
  from a task with other features or episode lengths).
* **infeasible**: ``lambda_j`` sits at ``lambda_max`` for many dual steps while ``D_j < delta``, and
  ``D_j < delta`` still at the last step (met by then, the constraint was active: it took a while). The
  clipped multiplier (Thm. 5.1) is at its bound, the intrinsic reward has its full weight, and the
  policy still cannot reach ``delta``: the threshold is too high for this task, features and
  budget (or ``alpha * lambda_max`` too small against the task reward).
* **active** otherwise: the multiplier moved and the constraint shaped the policy.

A ``delta`` whose sign the reward form can never reach (paper RBF form: ``D_j <= 0``) or always
reaches (log form: ``D_j >= 0``) is refused before training by the settings' ``delta`` rule
(:mod:`rllib_sipo.algorithm.settings`), the one place that check lives. Pure Python/numpy, no Ray.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

ACTIVE, VACUOUS, INFEASIBLE, UNMEASURED = "active", "vacuous", "infeasible", "unmeasured"
CONSTRAINT_STATES = (ACTIVE, VACUOUS, INFEASIBLE, UNMEASURED)
#: Consecutive dual steps at multiplier_max with D_j < delta that make a constraint infeasible.
DEFAULT_INFEASIBLE_STEPS = 5
#: lambda_j within this fraction of lambda_max counts as "at the bound".
BOUND_TOLERANCE = 1e-6


@dataclass
class ConstraintDiagnosis:
    """The state of one constraint j over one iteration's dual steps, and a message saying what to do."""

    archive: int  # 1-based j
    state: str
    message: str
    steps: int  # dual steps with a measured D_j
    steps_at_max_violated: int  # longest run of steps with lambda_j at multiplier_max and D_j < delta
    min_margin: float  # min over steps of D_j - delta (NaN when unmeasured)
    final_lambda: float
    final_diversity: float


def _longest_run(flags: np.ndarray) -> int:
    best = run = 0
    for flag in flags:
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


def diagnose_constraint(
    lambdas: Sequence[float],
    diversities: Sequence[float],
    *,
    delta: float,
    lambda_max: float,
    archive: int = 1,
    infeasible_steps: int = DEFAULT_INFEASIBLE_STEPS,
) -> ConstraintDiagnosis:
    """Classifies constraint ``archive`` from its per-iteration ``lambda_j`` (after each dual step) and ``D_j``.

    Steps whose ``D_j`` is NaN (no complete episode that iteration) are left out.
    """
    lam = np.asarray(lambdas, dtype=np.float64)
    div = np.asarray(diversities, dtype=np.float64)
    if lam.shape != div.shape:
        raise ValueError(f"lambdas {lam.shape} and diversities {div.shape} must align: one pair per dual step.")
    measured = np.isfinite(div) & np.isfinite(lam)
    lam, div = lam[measured], div[measured]
    name = f"constraint {archive} (D_{archive} >= delta={delta:.4g})"
    if len(div) == 0:
        return ConstraintDiagnosis(
            archive, UNMEASURED, f"{name}: no dual step measured D_{archive} yet (no complete episode).",
            0, 0, math.nan, math.nan, math.nan,
        )  # fmt: skip
    margin = div - delta
    at_max = lam >= lambda_max * (1.0 - BOUND_TOLERANCE) if lambda_max > 0 else np.zeros(len(lam), bool)
    run = _longest_run(at_max & (margin < 0))
    common = dict(
        archive=archive,
        steps=int(len(div)),
        steps_at_max_violated=run,
        min_margin=float(margin.min()),
        final_lambda=float(lam[-1]),
        final_diversity=float(div[-1]),
    )
    if run >= infeasible_steps and margin[-1] < 0:
        message = (
            f"{name} is INFEASIBLE: lambda_{archive} sat at multiplier_max={lambda_max:g} for {run} dual steps in a row "
            f"while D_{archive} < delta (last D_{archive}={div[-1]:.4g}). The full intrinsic weight cannot reach delta: "
            f"lower delta (e.g. delta='auto', or 'rllib-sipo calibrate RUN_DIR'), raise alpha or multiplier_max, or train longer."
        )
        return ConstraintDiagnosis(state=INFEASIBLE, message=message, **common)
    if np.all(lam == 0.0) and np.all(margin > 0):
        message = (
            f"{name} is VACUOUS: D_{archive} stayed above delta (lowest {div.min():.4g}, {div.min() / delta:.3g} x delta) "
            f"and lambda_{archive} stayed 0 for all {len(div)} dual steps, so this policy was trained as plain PPO. "
            f"Raise delta to the scale of D (delta='auto', or 'rllib-sipo calibrate RUN_DIR' for the measured levels)."
            if delta != 0
            else f"{name} is VACUOUS: D_{archive} stayed above delta=0 and lambda_{archive} stayed 0 for all "
            f"{len(div)} dual steps, so this policy was trained as plain PPO. Set delta (e.g. delta='auto')."
        )
        return ConstraintDiagnosis(state=VACUOUS, message=message, **common)
    met = "met" if margin[-1] >= 0 else "not met"
    message = (
        f"{name} is active: lambda_{archive} moved (max {lam.max():.3g}, last {lam[-1]:.3g}); last D_{archive}="
        f"{div[-1]:.4g} ({met})."
    )
    if run >= infeasible_steps:  # infeasible for a while, then met: the constraint did its work
        message += f" Before that, lambda_{archive} sat at multiplier_max with D_{archive} < delta for {run} dual steps in a row."
    return ConstraintDiagnosis(state=ACTIVE, message=message, **common)
