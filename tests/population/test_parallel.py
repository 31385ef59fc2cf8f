"""Concurrent sweeps: populations at once, one Ray task each; output, failures, interrupts, resume.

The runner's own tests use standard-library callables (``print``, ``os._exit``, ``time.sleep``), which
every Ray worker can unpickle by reference. How these were seen to fail: with ``run_concurrently``
waiting for each task before submitting the next, the overlap assertion failed (the second population
started after the first had finished); with the queue drained nowhere, no forwarded line reached
stdout; with ``ray.cancel`` instead of SIGINT on interrupt, the interrupted populations were left
``running`` (Tune aborted by the KeyboardInterrupt, nothing recorded) instead of ``interrupted``.
"""

import _thread
import functools
import glob
import json
import operator
import os
import subprocess
import threading
import time
from datetime import datetime

import pytest
from ray import tune

from rllib_sipo.population import manifest as M
from rllib_sipo.population import parallel, sweep
from rllib_sipo.population.signals import DriverStopped
from tests.conftest import LOCAL_RAY
from tests.tiny import TINY

STOP = {"num_env_steps_sampled_lifetime": 200}
KWARGS = dict(archive_episodes=2, checkpoint_frequency=1)
SAMPLES = ["sample_1_delta=-0.1", "sample_2_delta=-0.6"]


def records(sweep_dir, sample):
    with open(os.path.join(sweep_dir, sample, M.MANIFEST_FILE)) as handle:
        return json.load(handle)


def event_time(record, name, last=False):
    times = [e[M.EVENT_TIME] for e in record[M.EVENTS] if e[M.EVENT_NAME] == name]
    return datetime.strptime(times[-1 if last else 0], "%Y-%m-%dT%H:%M:%S%z")


def test_runner_forwards_output_returns_values_and_reports_lost_tasks(ray_session, capsys):
    jobs = [
        functools.partial(print, "hello from a task"),
        functools.partial(os._exit, 3),
        functools.partial(operator.add, 2, 3),
    ]
    started, finished = [], {}
    results = parallel.run_concurrently(
        jobs, 2, on_start=started.append, on_result=lambda index, value: finished.update({index: value})
    )
    assert results[0] is None and results[2] == 5
    assert isinstance(results[1], parallel.JobLost) and "Worker" in results[1].message
    assert started == [0, 1, 2] and finished == dict(enumerate(results))
    assert "hello from a task" in capsys.readouterr().out


@pytest.fixture
def fresh_ray(ray_session):
    """The session's Ray started anew: in the whole suite, worker processes left by earlier tests filled
    Ray's worker pool, so the second job's task waited for the first one's worker (both ran one after
    the other, 121 s), although 0-CPU tasks need no free CPU."""
    import ray

    ray.shutdown()
    ray.init(**LOCAL_RAY)
    yield


def test_runner_stops_the_running_jobs_when_one_raises(fresh_ray, tmp_path):
    """The failing job raises once the long one is running (it waits for the long one's marker file, so
    there is no race with the long job's report of its process id). The long job gets SIGINT
    (KeyboardInterrupt in its task, which ends its shell) instead of running its 120 s."""
    marker = tmp_path / "long_job_running"
    long_job = functools.partial(subprocess.run, ["sh", "-c", f"touch {marker}; sleep 120"])
    failing = functools.partial(
        subprocess.run, ["sh", "-c", f"for i in $(seq 1200); do [ -f {marker} ] && exit 1; sleep 0.1; done"], check=True
    )
    began = time.monotonic()
    with pytest.raises(subprocess.CalledProcessError):
        parallel.run_concurrently([long_job, failing], 2)
    assert marker.exists()
    assert time.monotonic() - began < 100


@pytest.mark.parametrize("value", [0, True, 2.0])
def test_runner_refuses_bad_max_concurrent(value):
    with pytest.raises(ValueError, match=f"max_concurrent={value!r}"):
        parallel.run_concurrently([], value)


@pytest.mark.slow
def test_concurrent_sweep_trains_populations_at_once_then_resumes_them(ray_session, tmp_path, capsys):
    config = dict(TINY, delta=tune.grid_search([-0.1, -0.6]))
    sweep_dir = str(tmp_path / "sweep")
    result = sweep.train_sweep(config, 1, sweep_dir, STOP, max_concurrent=2, **KWARGS)
    assert [s.name for s in result.samples] == SAMPLES and result.errors == [None, None]
    first = [records(sweep_dir, name)[M.POLICIES][0] for name in SAMPLES]
    # Both policies trained at the same time: each started before the other finished.
    starts = [event_time(r, M.EVENT_STARTED) for r in first]
    ends = [event_time(r, M.EVENT_FINISHED) for r in first]
    assert max(starts) < min(ends), (starts, ends)
    out = capsys.readouterr().out  # the tasks' lines, forwarded (the session's Ray forwards no worker logs)
    for name in SAMPLES:
        assert f"[{name}] [policy 1/1] it 1 | num_env_steps_sampled_lifetime 200/200" in out
    assert [row[result.headers.index("status")] for row in result.rows] == ["1/1 finished"] * 2

    # A partly finished sweep (policy 1 of 2 in each population) resumes: policy 1 is kept, policy 2 trains.
    again = sweep.train_sweep(config, 2, sweep_dir, STOP, max_concurrent=2, **KWARGS)
    assert again.errors == [None, None]
    for name, before in zip(SAMPLES, first):
        manifest = records(sweep_dir, name)
        one, two = manifest[M.POLICIES]
        assert one == before  # not retrained, not rewritten
        assert two[M.STATUS] == M.STATUS_FINISHED and set(two[M.DIVERSITY]) == {"1"}
        assert manifest[M.SESSIONS][-1][M.SESSION_FINISHED_BEFORE] == [1]
    seconds = [records(sweep_dir, name)[M.POLICIES][1] for name in SAMPLES]
    starts = [event_time(r, M.EVENT_STARTED) for r in seconds]
    ends = [event_time(r, M.EVENT_FINISHED) for r in seconds]
    assert max(starts) < min(ends), (starts, ends)
    assert [row[again.headers.index("status")] for row in again.rows] == ["2/2 finished"] * 2
    with open(os.path.join(sweep_dir, sweep.SWEEP_TABLE_CSV)) as handle:
        assert len(handle.read().strip().splitlines()) == 3


def _interrupt_when_checkpointed(sweep_dir, names, timeout_s=400):
    """Ctrl-C (the SIGINT handler, called in the main thread) once every population has a checkpoint."""

    def watch():
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if all(glob.glob(os.path.join(sweep_dir, n, "policy_1", "*", "checkpoint_*")) for n in names):
                _thread.interrupt_main()
                return
            time.sleep(0.5)

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    return thread


@pytest.mark.slow
def test_interrupted_concurrent_sweep_saves_every_population_and_resumes(ray_session, tmp_path):
    config = dict(TINY, delta=tune.grid_search([-0.1, -0.6]))
    sweep_dir = str(tmp_path / "sweep")
    stop = {"num_env_steps_sampled_lifetime": 4000}  # 20 iterations: still training when interrupted
    _interrupt_when_checkpointed(sweep_dir, SAMPLES)
    with pytest.raises(DriverStopped):  # what a sequential sweep raises on Ctrl-C
        sweep.train_sweep(config, 1, sweep_dir, stop, max_concurrent=2, **KWARGS)
    for name in SAMPLES:
        record = records(sweep_dir, name)[M.POLICIES][0]
        assert record[M.STATUS] == M.STATUS_INTERRUPTED, record
    result = sweep.train_sweep(config, 1, sweep_dir, stop, max_concurrent=2, **KWARGS)
    assert result.errors == [None, None]
    for name in SAMPLES:
        record = records(sweep_dir, name)[M.POLICIES][0]
        events = [e[M.EVENT_NAME] for e in record[M.EVENTS]]
        assert record[M.STATUS] == M.STATUS_FINISHED and M.EVENT_RESUMED in events, events
        assert record[M.ENV_STEPS] >= stop["num_env_steps_sampled_lifetime"]
