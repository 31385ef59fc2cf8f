"""Constraint diagnostics on constructed dual-ascent histories, with their messages.

Seen failing: with the infeasible rule counting steps at lambda_max regardless of D_j < delta, the
"met at the bound" case is called infeasible; with the vacuous rule ignoring lambda, the active case
with a late dip is called vacuous.
"""

import math

import pytest

from rllib_sipo.diversity.diagnostics import (
    ACTIVE,
    INFEASIBLE,
    UNMEASURED,
    VACUOUS,
    diagnose_constraint,
)


def test_vacuous_when_d_far_above_delta_and_lambda_zero():
    d = diagnose_constraint([0.0] * 6, [3100, 2800, 900, 600, 420, 400], delta=300.0, lambda_max=1.0, archive=1)
    assert d.state == VACUOUS
    assert "VACUOUS" in d.message and "plain PPO" in d.message and "1.33 x delta" in d.message
    assert d.min_margin == pytest.approx(100.0)


def test_infeasible_when_lambda_sits_at_max_with_d_below_delta():
    lambdas = [0.0, 0.4, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    diversities = [320, 290, 250, 240, 251, 204, 230, 240]
    d = diagnose_constraint(lambdas, diversities, delta=300.0, lambda_max=1.0, archive=2)
    assert d.state == INFEASIBLE and d.steps_at_max_violated == 6
    assert "constraint 2" in d.message and "INFEASIBLE" in d.message and "6 dual steps" in d.message
    assert "lower delta" in d.message


def test_infeasible_for_a_while_then_met_is_active_and_says_so():
    """A PBT member (or any policy) that sat at the bound early and met delta by the end is not infeasible."""
    lambdas = [1.0] * 6 + [0.5, 0.0]
    diversities = [250.0] * 6 + [320.0, 330.0]
    d = diagnose_constraint(lambdas, diversities, delta=300.0, lambda_max=1.0)
    assert d.state == ACTIVE and d.steps_at_max_violated == 6
    assert "(met)" in d.message and "for 6 dual steps in a row" in d.message


def test_at_the_bound_but_met_is_active_not_infeasible():
    d = diagnose_constraint([1.0] * 8, [310.0] * 8, delta=300.0, lambda_max=1.0)
    assert d.state == ACTIVE and "(met)" in d.message


def test_active_with_a_late_dip_and_short_runs_at_max():
    lambdas = [0.0, 0.0, 0.0, 0.3, 1.0, 1.0, 0.6, 0.2]
    diversities = [900, 700, 500, 250, 200, 260, 340, 350]
    d = diagnose_constraint(lambdas, diversities, delta=300.0, lambda_max=1.0, infeasible_steps=5)
    assert d.state == ACTIVE and "moved" in d.message and "(met)" in d.message


def test_nan_steps_are_skipped_and_no_data_is_unmeasured():
    d = diagnose_constraint([0.0, 0.0], [math.nan, math.nan], delta=1.0, lambda_max=1.0)
    assert d.state == UNMEASURED and "no dual step" in d.message
    d = diagnose_constraint([0.0, 0.0, 0.0], [math.nan, 5.0, 6.0], delta=1.0, lambda_max=1.0)
    assert d.state == VACUOUS and d.steps == 2
