"""ConstraintTracker over Tune-result-shaped dicts (the keys SIPO.training_step logs under result["sipo"]).

Seen failing: with ``add`` reading ``lambda_j`` for ``D_j`` the vacuous archive is called active.
"""

from rllib_sipo.algorithm import constants as C
from rllib_sipo.diversity.diagnostics import ACTIVE, INFEASIBLE, VACUOUS
from rllib_sipo.population.constraints import ConstraintTracker, constraint_summary


def _result(lambdas, diversities):
    sipo = {C.NUM_ARCHIVES: float(len(lambdas))}
    for j, (lam, d) in enumerate(zip(lambdas, diversities), 1):
        sipo[C.per_archive_key(C.LAMBDA, j)] = lam
        sipo[C.per_archive_key(C.DIVERSITY, j)] = d
    return {C.RESULTS_KEY: sipo}


def test_states_per_archive_over_the_results_seen():
    tracker = ConstraintTracker(delta=3.0, lambda_max=1.0, infeasible_steps=3)
    assert tracker.states() == {} and constraint_summary(tracker.states()) == "-"
    history = [
        ([0.0, 0.0, 0.5], [7.0, 2.0, 4.0]),
        ([0.0, 1.0, 0.0], [6.0, 2.5, 3.5]),
        ([0.0, 1.0, 0.0], [5.0, 2.2, 3.1]),
    ]
    for lambdas, diversities in history:
        tracker.add(_result(lambdas, diversities))
    assert tracker.states() == {"1": VACUOUS, "2": ACTIVE, "3": ACTIVE}
    tracker.add(_result([0.0, 1.0, 0.0], [4.0, 2.1, 3.2]))
    assert tracker.states() == {"1": VACUOUS, "2": INFEASIBLE, "3": ACTIVE}
    assert constraint_summary(tracker.states()) == "vacuous infeasible active"
    messages = [d.message for d in tracker.diagnoses()]
    assert "plain PPO" in messages[0] and "INFEASIBLE" in messages[1]


def test_results_without_archives_are_ignored():
    tracker = ConstraintTracker(delta=1.0, lambda_max=1.0)
    tracker.add({C.RESULTS_KEY: {C.NUM_ARCHIVES: 0.0}})
    tracker.add({})
    assert tracker.states() == {}
