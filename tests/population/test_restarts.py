"""Restarting a policy whose constraint is infeasible early (rllib_sipo.population.restarts, issue 15).

The rule on constructed result histories, its refusals, and one real population in which policy 2's
constraint cannot be met: its first attempt is abandoned after ``restart_patience`` iterations, the
second trains with another seed and what was left of the budget, and a rerun retrains nothing; the
same population through the CLI, SIGKILLed while the second attempt trains, resumes that attempt.
"""

import glob
import json
import os
import subprocess

import pytest

from rllib_sipo.algorithm import constants as C
from rllib_sipo.population import driver, progress
from rllib_sipo.population import manifest as M
from rllib_sipo.population import restarts as R
from rllib_sipo.population.experiment import ExperimentSpecError, SIPOPopulationSettings
from tests.tiny import TINY

STEPS = "num_env_steps_sampled_lifetime"


def _result(iteration, lambdas, diversities, env_steps=None):
    sipo = {C.NUM_ARCHIVES: float(len(lambdas))}
    for j, (lam, d) in enumerate(zip(lambdas, diversities), 1):
        sipo[C.per_archive_key(C.LAMBDA, j)] = lam
        sipo[C.per_archive_key(C.DIVERSITY, j)] = d
    result = {C.RESULTS_KEY: sipo, "training_iteration": iteration}
    if env_steps is not None:
        result[STEPS] = env_steps
    return result


def test_violated_at_max_needs_the_bound_and_the_violation():
    result = _result(1, [1.0, 1.0, 0.4, 1.0], [0.1, 0.9, 0.1, float("nan")])
    # archive 1: at max, violated; 2: at max, met; 3: violated below max; 4: no D measured.
    assert R.violated_at_max(result, delta=0.5, lambda_max=1.0) == [1]
    assert R.violated_at_max({}, delta=0.5, lambda_max=1.0) == []


def test_restart_due_needs_one_archive_violated_in_every_iteration_of_the_window():
    history = {1: [1], 2: [1, 2], 3: [2], 4: [2], 5: [2]}
    assert R.restart_due(history, 2, patience=3) is None  # too early
    assert R.restart_due(history, 3, patience=3) is None  # 1, 1, 2: no archive in all three
    assert R.restart_due(history, 4, patience=3) == 2  # 2 in iterations 2, 3, 4
    gap = {1: [1], 3: [1], 4: [1]}
    assert R.restart_due(gap, 4, patience=3) is None  # iteration 2 missing breaks the run


def test_remaining_stop_and_budget_left():
    stop = {STEPS: 1000, "env_runners/episode_return_mean": 0.9}
    abandoned = [{M.ATTEMPT_SPENT: {STEPS: 200.0}}, {M.ATTEMPT_SPENT: {STEPS: 150.0}}]
    assert R.remaining_stop(stop, abandoned) == {STEPS: 650, "env_runners/episode_return_mean": 0.9}
    assert R.remaining_stop(stop, []) == stop
    assert R.budget_fraction_left(stop, {STEPS: 250.0}) == pytest.approx(0.75)
    assert R.counted_keys(stop) == [STEPS]
    record = {M.ENV_STEPS: 650.0, M.RESTARTS: abandoned}
    assert M.policy_env_steps(record) == 1000.0
    assert R.restart_seed(5, 0) == 5 and R.restart_seed(5, 2) == 5 + 2 * R.RESTART_SEED_STRIDE


def _stopper(restarts_left=1, spent_before=None):
    return R.InfeasibleRestartStopper(
        {STEPS: 1000},
        {STEPS: 1000},
        spent_before or {},
        delta=0.5,
        lambda_max=1.0,
        patience=2,
        restarts_left=restarts_left,
    )


def test_the_stopper_abandons_an_infeasible_attempt_only_while_half_the_budget_is_left():
    stopper = _stopper()
    assert not stopper("t", _result(1, [1.0], [0.1], env_steps=100))
    assert stopper.abandon(_result(2, [1.0], [0.1], env_steps=200)) == 1
    assert stopper("t", _result(2, [1.0], [0.1], env_steps=200))
    # The same evidence later: the next attempt would get less than half the budget.
    late = _stopper()
    late.abandon(_result(5, [1.0], [0.1], env_steps=500))
    assert late.abandon(_result(6, [1.0], [0.1], env_steps=600)) is None
    # Budget spent by abandoned attempts counts too.
    spent = _stopper(spent_before={STEPS: 400.0})
    spent.abandon(_result(1, [1.0], [0.1], env_steps=100))
    assert spent.abandon(_result(2, [1.0], [0.1], env_steps=200)) is None


def test_the_last_attempt_is_never_abandoned_and_the_dict_stop_still_stops():
    last = _stopper(restarts_left=0)
    assert not last("t", _result(1, [1.0], [0.1], env_steps=100))
    assert not last("t", _result(2, [1.0], [0.1], env_steps=200))
    assert last("t", _result(10, [1.0], [0.1], env_steps=1000))
    met = _stopper()
    assert not met("t", _result(1, [1.0], [0.9], env_steps=100))
    assert not met("t", _result(2, [1.0], [0.9], env_steps=200))


def test_settings_refuse_a_negative_number_of_restarts():
    with pytest.raises(ExperimentSpecError, match="restart_infeasible=-1 is invalid"):
        SIPOPopulationSettings(num_policies=2, restart_infeasible=-1).validate()
    with pytest.raises(ExperimentSpecError, match="restart_patience=0 is invalid"):
        SIPOPopulationSettings(num_policies=2, restart_patience=0).validate()


@pytest.mark.parametrize(
    "overrides, stop, message",
    [
        ({"pbt_members": 2}, {STEPS: 400}, "PBT"),
        ({"diversity_measure": "mmd"}, {STEPS: 400}, "no multiplier"),
        ({"constraint_mode": "filter"}, {STEPS: 400}, "no multiplier"),
        ({}, {"env_runners/episode_return_mean": 0.9}, "counts none of"),
    ],
)
def test_restarts_are_refused_where_they_cannot_work(tmp_path, overrides, stop, message):
    config = {**TINY, **overrides}
    with pytest.raises(ExperimentSpecError, match=message):
        driver.check_population(config, 2, stop, restart_infeasible=1)


#: Paper-form RBF novelty is <= 0 and a final position is never farther than a few widths from policy
#: 1's: D_2 < delta = -1e-6 in every iteration, so with multiplier_init = multiplier_max the constraint is
#: infeasible from iteration 1.
INFEASIBLE = {**TINY, "delta": -1e-6, "multiplier_init": 1.0, "multiplier_max": 1.0, "seed": 3}
BUDGET = {STEPS: 1600}  # 8 iterations of 200 steps


@pytest.mark.slow
def test_an_infeasible_attempt_is_abandoned_and_the_policy_retrains_within_its_budget(ray_session, tmp_path):
    run_dir = str(tmp_path / "run")
    kwargs = dict(archive_episodes=4, restart_infeasible=1, restart_patience=2, progress_output=False)
    driver.train_population(dict(INFEASIBLE), 2, run_dir, BUDGET, **kwargs)
    with open(os.path.join(run_dir, M.MANIFEST_FILE)) as handle:
        manifest = json.load(handle)
    first, second = manifest[M.POLICIES]
    assert not first.get(M.RESTARTS)  # no archives, no constraint: never abandoned
    (abandoned,) = second[M.RESTARTS]
    assert abandoned[M.ATTEMPT_ARCHIVE] == 1 and abandoned[M.ATTEMPT_ITERATION] == 2
    assert abandoned[M.ATTEMPT_SEED] == 3 + 1
    spent = abandoned[M.ATTEMPT_SPENT][STEPS]
    assert 400 <= spent < 600
    # Its Tune directory is kept aside, with the two iterations it trained.
    aside = os.path.join(run_dir, abandoned[M.ATTEMPT_EXPERIMENT])
    (trial,) = [d for d in os.listdir(aside) if os.path.isdir(os.path.join(aside, d))]
    with open(os.path.join(aside, trial, "result.json")) as handle:
        assert len([line for line in handle if line.strip()]) == 2
    # The final attempt: another seed, what was left of the budget, trained to its end (the last
    # attempt is never abandoned, although its constraint stays infeasible).
    assert second[M.SEED] == second[M.CONFIG]["seed"] == 3 + 1 + R.RESTART_SEED_STRIDE
    assert second[M.STOP] == {STEPS: BUDGET[STEPS] - int(round(spent))}
    assert second[M.STATUS] == M.STATUS_FINISHED and second[M.CONSTRAINT_SATISFIED] == {"1": 0.0}
    assert BUDGET[STEPS] <= M.policy_env_steps(second) < BUDGET[STEPS] + 400
    table = progress.population_markdown(manifest).splitlines()
    header = next(line for line in table if "restarts" in line and "policy" in line)
    row = next(line for line in table if line.split("|")[1].strip() == "2")
    cells = dict(zip([c.strip() for c in header.split("|")], [c.strip() for c in row.split("|")]))
    assert cells["restarts"] == "1" and float(cells["env steps"]) >= BUDGET[STEPS]
    events = [e for e in second[M.EVENTS] if e["event"] == M.EVENT_ABANDONED]
    assert len(events) == 1 and "infeasible" in events[0]["detail"] and "iteration 2" in events[0]["detail"]
    # A rerun of the same call finds the population finished: nothing is retrained or moved.
    before = sorted(os.listdir(run_dir))
    again = driver.train_population(dict(INFEASIBLE), 2, run_dir, BUDGET, **kwargs)
    assert sorted(os.listdir(run_dir)) == before
    assert [e["event"] for e in again.manifest[M.POLICIES][1][M.EVENTS]].count(M.EVENT_STARTED) == 2


def test_restarts_with_delta_auto_train_policy_1_before_delta_is_chosen(ray_session, tmp_path):
    """Seen failing: policy 1's stopper was built with delta='auto' (float('auto')) before calibration."""
    run_dir = str(tmp_path / "auto")
    config = {**TINY, "delta": "auto", "seed": 3}
    result = driver.train_population(
        config, 1, run_dir, {STEPS: 200}, archive_episodes=2, restart_infeasible=1, progress_output=False
    )
    (first,) = result.manifest[M.POLICIES]
    assert first[M.STATUS] == M.STATUS_FINISHED and not first.get(M.RESTARTS)


@pytest.mark.slow
def test_a_kill_during_the_second_attempt_resumes_it_and_keeps_the_abandoned_one(tmp_path):
    """SIGKILL of the CLI's process group once policy 2's second attempt has a checkpoint: the rerun resumes
    that attempt (its seed, its share of the budget, from its checkpoint), neither abandoning it again nor
    forgetting the first, whose Tune directory stays byte for byte as it was."""
    from tests import test_cli as T

    config = {key: value for key, value in INFEASIBLE.items() if key != "env"}
    sipo = {"num_policies": 2, "archive_episodes": 4, "restart_infeasible": 1, "restart_patience": 2}
    path = T.write_experiment(
        tmp_path, name="restarted", stop=BUDGET[STEPS], checkpoint_frequency=1, config=config, sipo=sipo
    )
    run_dir = str(tmp_path / "out" / "restarted")
    command = T.cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    restarted = T.manifest_condition(run_dir, lambda m: len(m[M.POLICIES][1].get(M.RESTARTS) or []) == 1)

    def second_attempt_checkpointed():  # the second checkpoint: by then Tune's experiment state names the first
        return restarted() and bool(glob.glob(os.path.join(run_dir, M.policy_dir(2), "SIPO_*", "checkpoint_000002")))

    assert T.kill_when(command, second_attempt_checkpointed, log_path=str(tmp_path / "first.log")), "ended before"
    before = T.load_manifest(run_dir)[M.POLICIES][1]
    assert before[M.STATUS] == M.STATUS_RUNNING
    (abandoned,) = before[M.RESTARTS]
    aside = os.path.join(run_dir, abandoned[M.ATTEMPT_EXPERIMENT])
    aside_digest = T.tree_digest(aside)

    result = subprocess.run(command, cwd=T.REPO, capture_output=True, text=True, timeout=T.TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    second = T.load_manifest(run_dir)[M.POLICIES][1]
    assert second[M.RESTARTS] == before[M.RESTARTS] and T.tree_digest(aside) == aside_digest
    assert second[M.SEED] == before[M.SEED] == 3 + 1 + R.RESTART_SEED_STRIDE and second[M.STOP] == before[M.STOP]
    events = [e[M.EVENT_NAME] for e in second[M.EVENTS]]
    assert events.count(M.EVENT_ABANDONED) == 1 and M.EVENT_RESUMED in events and events[-1] == M.EVENT_FINISHED
    final = T.last_result(os.path.join(run_dir, second[M.TRIAL_PATH]))
    assert 0 < final["iterations_since_restore"] < final["training_iteration"]  # restored, not trained again
    assert BUDGET[STEPS] <= M.policy_env_steps(second) < BUDGET[STEPS] + 400
