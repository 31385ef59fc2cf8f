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


def _row(name, value):
    """One result["sipo"] with lambda_1 and the diversity under ``name`` ("diversity", or "D" before 0.1.0)."""
    return {C.NUM_ARCHIVES: 1.0, C.per_archive_key(C.LAMBDA, 1): 1.0, C.per_archive_key(name, 1): value}


def test_every_reader_of_results_takes_the_old_diversity_key_of_a_result_written_before_the_rename():
    """A run directory from before 0.1.0 has ``D_j`` only in its result.json; a new one has both, and
    ``diversity_j`` wins where they differ (they never do in one result; the test tells which is read)."""
    from rllib_sipo.population import progress, restarts

    old, new = _row(C.RENAMED_RESULT_NAMES[C.DIVERSITY], 0.25), _row(C.DIVERSITY, 0.5)
    both = {**old, **new}
    assert C.per_archive_value(old, C.DIVERSITY, 1) == 0.25 and C.per_archive_value(both, C.DIVERSITY, 1) == 0.5
    assert C.per_archive_value({}, C.DIVERSITY, 1, default="none") == "none"
    assert progress.per_archive(old, C.DIVERSITY) == {"1": 0.25} and progress.per_archive(both, C.DIVERSITY) == {
        "1": 0.5
    }
    assert progress.per_archive(progress.flatten_sipo({"member_1": old}), C.DIVERSITY) == {"member_1/1": 0.25}
    # Infeasible (lambda at its bound 1, D below delta) read from either key.
    for row in (old, new, both):
        assert restarts.violated_at_max({C.RESULTS_KEY: row}, delta=1.0, lambda_max=1.0) == [1]
        tracker = ConstraintTracker(delta=1.0, lambda_max=1.0, infeasible_steps=2)
        for _ in range(3):
            tracker.add({C.RESULTS_KEY: row})
        assert tracker.states() == {"1": INFEASIBLE}, row
    line = progress.PopulationProgress(2, 2, {"training_iteration": 9}).line({C.RESULTS_KEY: old})
    assert "lambda_1 1 D_1 0.25" in line
