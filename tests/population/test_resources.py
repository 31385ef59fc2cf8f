"""The placement check: a trial the cluster can never hold fails at once, with the numbers and the fix.

How these were seen to fail: with the check's call removed from ``train_population``, the CLI test
below timed out (Tune waited for 3 CPUs on the 2-CPU Ray, as it did before the check); with the
per-bundle rule removed, ``test_a_bundle_larger_than_every_node_is_refused`` passed a GPU learner on
CPU nodes; with ``_largest_totals`` summing one trial instead of ``concurrent``, the max_concurrent
tests passed 3 trials on 2 CPUs.
"""

import contextlib
import os
import signal
import subprocess
import sys
import time

import pytest
from ray import tune

from rllib_sipo.population import driver, resources, sweep
from rllib_sipo.population import manifest as M
from rllib_sipo.population.resources import (
    ROLE_ENV_RUNNER,
    ROLE_EVAL_RUNNER,
    ROLE_LEARNER,
    ROLE_MAIN,
    Bundle,
    InsufficientResources,
    TrialDemand,
    placement_problems,
    trial_demand,
)
from tests.tiny import TINY

STOP = {"num_env_steps_sampled_lifetime": 200}
CHECK_S = 90  # the check takes a second; without it these calls would wait for resources forever


@contextlib.contextmanager
def fails_after(seconds):
    """Turns a hang (Tune waiting for resources) into a test failure."""

    def expire(signum, frame):
        raise TimeoutError(f"still running after {seconds} s: Tune is waiting for resources, the check did not run")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def demand(*bundles, strategy="PACK", runners=None):
    roles = [role for role, _ in bundles]
    return TrialDemand(
        [Bundle(role, dict(res)) for role, res in bundles],
        strategy,
        roles.count(ROLE_ENV_RUNNER) if runners is None else runners,
    )


MAIN = (ROLE_MAIN, {"CPU": 1.0})
RUNNER = (ROLE_ENV_RUNNER, {"CPU": 1.0})


def test_trial_demand_is_rllib_s_placement_group_with_a_role_per_bundle():
    plain = trial_demand(dict(TINY))  # num_env_runners=0: the learner and the sampling are in the main process
    assert [(b.role, b.resources) for b in plain.bundles] == [(ROLE_MAIN, {"CPU": 1.0})]
    assert plain.total() == {"CPU": 1.0}
    big = trial_demand(
        dict(
            TINY,
            num_env_runners=3,
            num_cpus_per_env_runner=2,
            evaluation_interval=1,
            evaluation_num_env_runners=1,
            num_learners=2,
            num_gpus_per_learner=1,
        )
    )
    assert [b.role for b in big.bundles] == [ROLE_MAIN] + [ROLE_ENV_RUNNER] * 3 + [ROLE_EVAL_RUNNER] + [
        ROLE_LEARNER
    ] * 2
    assert big.total() == {"CPU": 1 + 3 * 2 + 2, "GPU": 2}  # GPU learners take no CPU ("auto")
    assert big.describe() == (
        "9 CPU, 2 GPU: main process {CPU: 1} + 3 env runners x {CPU: 2} + evaluation env runner {CPU: 2} "
        "+ 2 learners x {GPU: 1}"
    )


def test_trials_that_fit_have_no_problems():
    two_nodes = [{"CPU": 2.0}, {"CPU": 2.0}]
    # 3 CPUs over two 2-CPU nodes: PACK may split the group, so it fits.
    assert placement_problems([demand(MAIN, RUNNER, RUNNER)], two_nodes) == []
    assert placement_problems([demand(MAIN), demand(MAIN)], [{"CPU": 2.0}], concurrent=2) == []


def test_too_many_cpus_are_refused_with_the_numbers():
    problems = placement_problems([demand(MAIN, RUNNER, RUNNER)], [{"CPU": 2.0}])
    assert problems == ["one trial needs 3 CPU, the cluster has 2"]


def test_a_bundle_larger_than_every_node_is_refused():
    gpu_learner = (ROLE_LEARNER, {"CPU": 0.0, "GPU": 1.0})
    problems = placement_problems([demand(MAIN, gpu_learner)], [{"CPU": 8.0}, {"CPU": 8.0}])
    assert problems == [
        "one learner asks for {GPU: 1}, but no node has that much (the most any node has: 0 GPU)",
        "one trial needs 1 GPU, the cluster has 0",
    ]
    wide_runner = (ROLE_ENV_RUNNER, {"CPU": 3.0})
    # 4 CPUs in all are enough in total, but no single node has 3.
    problems = placement_problems([demand(MAIN, wide_runner)], [{"CPU": 2.0}, {"CPU": 2.0}])
    assert problems == ["one env runner asks for {CPU: 3}, but no node has that much (the most any node has: 2 CPU)"]


def test_strict_strategies():
    nodes = [{"CPU": 2.0}, {"CPU": 2.0}]
    packed = placement_problems([demand(MAIN, RUNNER, RUNNER, strategy=resources.STRICT_PACK)], nodes)
    assert len(packed) == 1 and "STRICT_PACK puts the whole trial (3 CPU) on one node" in packed[0]
    spread = placement_problems([demand(MAIN, RUNNER, RUNNER, strategy=resources.STRICT_SPREAD)], nodes)
    assert len(spread) == 1 and "each of the trial's 3 bundles on its own node, and the cluster has 2" in spread[0]


def test_concurrent_trials_count_the_largest_ones():
    small, large = demand(MAIN), demand(MAIN, RUNNER, RUNNER)
    nodes = [{"CPU": 4.0}]
    assert placement_problems([small, large, small], nodes, concurrent=2) == []  # 3 + 1
    assert placement_problems([small, large, large], nodes, concurrent=2) == [
        "2 trials at once (max_concurrent) need 6 CPU, the cluster has 4"
    ]


def test_population_that_cannot_be_placed_fails_before_anything_runs(ray_session, tmp_path):
    """The session's Ray has 2 CPUs; 2 env runners + the main process need 3."""
    run_dir = tmp_path / "never"
    started = time.monotonic()
    with fails_after(CHECK_S), pytest.raises(InsufficientResources) as raised:
        driver.train_population(dict(TINY, num_env_runners=2), 1, str(run_dir), STOP)
    message = str(raised.value)
    assert "3 CPU: main process {CPU: 1} + 2 env runners x {CPU: 1}" in message
    assert "one trial needs 3 CPU, the cluster has 2" in message
    assert "num_env_runners=1 fits" in message and "--num-cpus 3" in message and "--ray-address" in message
    # Nothing recorded (only the run-directory lock's files are there), so a fixed rerun starts cleanly.
    assert not (run_dir / M.MANIFEST_FILE).exists() and time.monotonic() - started < CHECK_S
    with (
        fails_after(CHECK_S),
        pytest.raises(InsufficientResources, match=r"no node has that much \(the most any node has: 0 GPU\)"),
    ):
        driver.train_population(dict(TINY, num_learners=1, num_gpus_per_learner=1), 1, str(run_dir), STOP)
    assert not (run_dir / M.MANIFEST_FILE).exists()


def test_sweep_whose_max_concurrent_trials_do_not_fit_fails_before_recording_the_search_space(ray_session, tmp_path):
    config = dict(TINY, delta=tune.grid_search([-0.1, -0.2, -0.3]))
    sweep_dir = tmp_path / "sweep"
    with fails_after(CHECK_S), pytest.raises(InsufficientResources) as raised:
        sweep.train_sweep(config, 1, str(sweep_dir), STOP, max_concurrent=3)
    message = str(raised.value)
    assert "3 trials at once (max_concurrent) need 3 CPU, the cluster has 2" in message
    assert "lower max_concurrent to 2" in message
    # sweep.json is not written, so a rerun with max_concurrent=2 is not refused as "another search space".
    assert not (sweep_dir / sweep.SWEEP_MANIFEST_FILE).exists()


@pytest.mark.parametrize("value", [0, -1, 1.5, True, "2"])
def test_max_concurrent_must_be_a_positive_int(value, tmp_path):
    with pytest.raises(sweep.ExperimentSpecError, match=f"max_concurrent={value!r} is invalid"):
        sweep.train_sweep(
            dict(TINY, delta=tune.grid_search([-0.1])), 1, str(tmp_path / "s"), STOP, max_concurrent=value
        )
    assert not (tmp_path / "s").exists()


def test_cli_no_file_command_with_ppo_defaults_fails_at_once_on_two_cpus(tmp_path):
    """Issue 12's example: PPO's default num_env_runners=2 needs 3 CPUs; it used to wait forever."""
    command = [
        *(sys.executable, "-m", "rllib_sipo", "train", "--env", "CartPole-v1"),
        *("--stop", '{"num_env_steps_sampled_lifetime": 2000}', "--num-policies", "1"),
        *("--num-cpus", "2", "--storage-path", str(tmp_path)),
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", resources.SKIP_CHECK_ENV: "0"}
    result = subprocess.run(command, capture_output=True, text=True, timeout=240, env=env, cwd=tmp_path)
    assert result.returncode == 2, result.stderr[-3000:]
    assert "one trial needs 3 CPU, the cluster has 2" in result.stderr
    assert "--config '{\"num_env_runners\": 1}'" in result.stderr
    assert not (tmp_path / "sipo-CartPole-v1" / M.MANIFEST_FILE).exists()
