"""Restarting a policy whose diversity constraint is infeasible, within its own budget (issue 15).

The held-out navigation misses of SIPO-WD are one failure, seen in every one of them: the new policy
settles on an archived landmark in its first iterations, that archive's ``lambda_j`` sits at
``lambda_max`` with ``D_j < delta`` (Eq. 2 violated at the full intrinsic weight) for the rest of the
run, and the policy never leaves: the near landmarks catch a random walk from the start first and the
entropy is gone before the unvisited landmark is found. Which landmark a fresh policy settles on
depends on its draw (weights and rollouts): retraining the same policy against the same archives with
other seeds (``benchmarks/landmark_probe.py --set seed=...``) found the missing landmark in some draws
and not in others. Feasible policies meet their constraints from the second iteration on, so a
constraint violated at ``lambda_max`` for ``restart_patience`` iterations in a row is an early, cheap
sign of a bad draw.

So the population driver may abandon such a draw and train the policy again from scratch with another
seed (``restart_infeasible`` restarts at most per policy, a ``sipo:`` setting, default 0 = off). The
budget is the policy's, not extra: the new attempt's stop is what the abandoned attempts left of each
cumulative stop counter (env steps, iterations, seconds), and an attempt is only abandoned while at
least :data:`MIN_BUDGET_FRACTION_LEFT` of the budget would remain for the next one. The last attempt
always runs to the end. Abandoned attempts stay on disk (their Tune directory moved aside) and in the
manifest (``restarts``), with the iteration and constraint that ended them.

The rule is a pure function of the trial's results (:func:`restart_due`), so the Tune stopper that ends
an attempt and the driver that reads the finished trial agree, also after a resume.
"""

from __future__ import annotations

import math
from typing import Any, Dict, List, Mapping, Optional, Sequence

from ray.tune.stopper import Stopper

from rllib_sipo.algorithm import constants as C
from rllib_sipo.diversity.diagnostics import BOUND_TOLERANCE
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress

#: Seed of restart ``r`` of a policy whose seed is ``s``: ``s + r x`` this (a prime far above any M, so
#: no restart reuses another policy's seed ``base + i - 1``).
RESTART_SEED_STRIDE = 100_003
#: Stop keys that count what an attempt spends: a restart gets what the abandoned attempts left of them.
COUNTED_STOP_KEYS = (progress.ENV_STEPS_KEY, progress.TRAINING_ITERATION_KEY, progress.TIME_TOTAL_KEY)
#: An attempt is abandoned only while at least this fraction of the policy's budget would be left.
MIN_BUDGET_FRACTION_LEFT = 0.5


def restart_seed(seed: int, restarts: int) -> int:
    """The seed of the attempt after ``restarts`` abandoned ones (``seed`` itself for the first)."""
    return seed + restarts * RESTART_SEED_STRIDE


def spent(result: Mapping[str, Any]) -> Dict[str, float]:
    """What one attempt spent of each counted stop key, read from its last result."""
    out = {}
    for key in COUNTED_STOP_KEYS:
        value = progress.as_float(progress.lookup(result, key))
        out[key] = float(value) if value is not None else 0.0
    return out


def spent_by(abandoned: Sequence[Mapping[str, Any]]) -> Dict[str, float]:
    """What the ``abandoned`` attempts spent together, per counted stop key."""
    return {
        key: sum(float((attempt.get(M.ATTEMPT_SPENT) or {}).get(key, 0.0)) for attempt in abandoned)
        for key in COUNTED_STOP_KEYS
    }


def remaining_stop(stop: Mapping[str, Any], abandoned: Sequence[Mapping[str, Any]]) -> Dict[str, Any]:
    """The stop of the next attempt: each counted key less what ``abandoned`` attempts spent, others as given."""
    out, used = dict(stop), spent_by(abandoned)
    for key in stop:
        if key in COUNTED_STOP_KEYS:
            left = stop[key] - used[key]
            out[key] = int(round(left)) if isinstance(stop[key], int) else left
    return out


def counted_keys(stop: Mapping[str, Any]) -> List[str]:
    """The keys of ``stop`` a restart can share out (a restart needs at least one)."""
    return [key for key in stop if key in COUNTED_STOP_KEYS]


def budget_fraction_left(stop: Mapping[str, Any], spent_so_far: Mapping[str, float]) -> float:
    """The smallest fraction of any counted stop key not yet spent (1.0: nothing spent)."""
    fractions = [1.0 - spent_so_far.get(key, 0.0) / stop[key] for key in counted_keys(stop) if stop[key] > 0]
    return min(fractions) if fractions else 0.0


def violated_at_max(result: Mapping[str, Any], delta: float, lambda_max: float) -> List[int]:
    """The archives ``j`` whose ``lambda_j`` is at ``lambda_max`` while ``D_j < delta`` in this result."""
    sipo = result.get(C.RESULTS_KEY) or {}
    count = progress.as_float(sipo.get(C.NUM_ARCHIVES))
    out = []
    for j in range(1, int(count) + 1 if count is not None and math.isfinite(count) else 1):
        lam = progress.as_float(sipo.get(C.per_archive_key(C.LAMBDA, j)))
        div = progress.as_float(C.per_archive_value(sipo, C.DIVERSITY, j))
        if lam is None or div is None or not math.isfinite(div):
            continue
        if lambda_max > 0 and lam >= lambda_max * (1.0 - BOUND_TOLERANCE) and div < delta:
            out.append(j)
    return out


def restart_due(
    history: Mapping[int, Sequence[int]],
    iteration: int,
    *,
    patience: int,
) -> Optional[int]:
    """The archive ``j`` that ends the attempt at ``iteration``, or None.

    ``history`` maps a training iteration to the archives violated at ``lambda_max`` in it
    (:func:`violated_at_max`). An attempt ends when one archive was violated at ``lambda_max`` in each of
    the ``patience`` iterations up to and including ``iteration`` (a missing iteration breaks the run).
    """
    if iteration < patience:
        return None
    common = None
    for it in range(iteration - patience + 1, iteration + 1):
        if it not in history:
            return None
        common = set(history[it]) if common is None else common & set(history[it])
        if not common:
            return None
    return min(common)


class InfeasibleRestartStopper(Stopper):
    """Tune stopper of one attempt: the policy's stop dict, and :func:`restart_due` while a restart is left.

    ``spent_before``: what the abandoned attempts spent (their sum per counted key); ``budget``: the
    policy's whole stop dict. The attempt is ended early only while a restart is left and at least
    :data:`MIN_BUDGET_FRACTION_LEFT` of ``budget`` would remain for the next attempt.
    """

    def __init__(
        self,
        attempt_stop: Mapping[str, Any],
        budget: Mapping[str, Any],
        spent_before: Mapping[str, float],
        *,
        delta: float,
        lambda_max: float,
        patience: int,
        restarts_left: int,
    ):
        self.attempt_stop = dict(attempt_stop)
        self.budget = dict(budget)
        self.spent_before = dict(spent_before)
        self.delta = float(delta)
        self.lambda_max = float(lambda_max)
        self.patience = int(patience)
        self.restarts_left = int(restarts_left)
        self.history: Dict[int, List[int]] = {}

    def reached_stop(self, result: Mapping[str, Any]) -> bool:
        """Tune's dict stopper on the attempt's stop."""
        return progress.stop_reached(result, self.attempt_stop)

    def abandon(self, result: Mapping[str, Any]) -> Optional[int]:
        """The archive whose infeasible constraint ends this attempt at ``result``, or None."""
        iteration = int(result.get(progress.TRAINING_ITERATION_KEY) or 0)
        self.history[iteration] = violated_at_max(result, self.delta, self.lambda_max)
        if self.restarts_left <= 0:
            return None
        archive = restart_due(self.history, iteration, patience=self.patience)
        if archive is None:
            return None
        now = spent(result)
        total = {key: self.spent_before.get(key, 0.0) + now.get(key, 0.0) for key in COUNTED_STOP_KEYS}
        return archive if budget_fraction_left(self.budget, total) >= MIN_BUDGET_FRACTION_LEFT else None

    def __call__(self, trial_id: str, result: Dict[str, Any]) -> bool:
        return self.reached_stop(result) or self.abandon(result) is not None

    def stop_all(self) -> bool:
        return False
