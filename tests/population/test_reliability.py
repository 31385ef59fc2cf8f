"""What the driver refuses before Ray starts, and what it does with archives it cannot read.

Seen failing: without ``check_population_config`` in ``population_plan.plan_population`` the bad-input
cases start Ray (``ray.is_initialized()`` True) and ``diversity_features: [0, 99]`` passes; with
``resume.verify_finished`` catching only ``ArchiveMismatchError`` the damaged-column cases escape as raw
``ArchiveError``; without the set-aside in ``archive_collection.collect_policy_archive`` the unreadable
unrecorded archive stops the rerun.
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from rllib_sipo.archives.format import read_archive
from rllib_sipo.population import driver
from rllib_sipo.population import manifest as M
from tests.tiny import TINY

STOP = {"num_env_steps_sampled_lifetime": 400}
KWARGS = dict(archive_episodes=4, checkpoint_frequency=1)

#: (config overrides, what the message must say); each is refused by train_population before Ray starts.
BAD_INPUTS = [
    ({"alpha": -1.0}, "alpha=-1.0 is invalid: it must be a finite number >= 0"),
    ({"multiplier_max": -1.0}, "multiplier_max=-1.0 is invalid"),
    ({"multiplier_lr": -0.5}, "multiplier_lr=-0.5 is invalid"),
    ({"multiplier_max": 0}, "for unconstrained policies set alpha=0"),
    (
        {"diversity_measure": "kl"},
        "diversity_measure='kl' is invalid: it must be one of ['rbf', 'wd', 'ce', 'mmd', 'dvd', 'smerl']",
    ),
    ({"state_stack": 0}, "state_stack=0 is invalid: it must be an int >= 1"),
    ({"state_stack": 2.0}, "state_stack=2.0 is invalid: it must be an int >= 1"),
    ({"multiplier_warmup_iters": 1.5}, "multiplier_warmup_iters=1.5 is invalid"),
    ({"hold_multipliers": "no"}, "hold_multipliers='no' is invalid: it must be True or False"),
    ({"shared_policy": ""}, "shared_policy='' is invalid"),
    ({"delta": 0.5}, "rbf_reward_form='paper'"),  # TINY uses the paper form: delta must be < 0
    ({"diversity_features": [0, 99]}, "index 99 is out of range for observations of 8 dims"),
    ({"diversity_features": [-5]}, "index -5 is negative"),
    ({"diversity_features": {"slice": [4, 12]}}, "stop 12 exceeds the observation's 8 dims"),
    ({"diversity_features": "info:global_state"}, "has no key 'global_state'"),
    ({"env": "NoSuchEnv-v0"}, "env='NoSuchEnv-v0' does not exist"),
    ({"env": "Navigation2d"}, "Did you mean 'Navigation2D'"),
    ({"env_config": {"num_landmarks": 3, "no_such_option": 1}}, "cannot be built: TypeError"),
    (
        {"minibatch_size": 1000},
        "minibatch_size=1000 is invalid: PPO cuts each train batch (train_batch_size_per_learner=200)",
    ),
    ({"lr": -1.0}, "lr=-1.0 is invalid: it must be a finite number > 0"),
]

CHECK_ALL = """
import json, sys
from rllib_sipo.population import driver
from rllib_sipo.population.experiment import ExperimentSpecError
cases, base, stop, run_dir = json.loads(sys.argv[1])
out = []
for overrides, _ in cases:
    try:
        driver.train_population(dict(base, **overrides), 2, run_dir, stop, progress_output=False)
        out.append("trained")
    except ExperimentSpecError as error:
        out.append(str(error))
import ray
print(json.dumps({"messages": out, "ray_started": ray.is_initialized()}))
"""


def test_every_bad_input_is_refused_before_ray_starts_and_nothing_is_written(tmp_path):
    run_dir = str(tmp_path / "never")
    arguments = json.dumps([BAD_INPUTS, TINY, STOP, run_dir])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")]))
    result = subprocess.run(
        [sys.executable, "-c", CHECK_ALL, arguments], capture_output=True, text=True, env=env, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    for (overrides, expected), message in zip(BAD_INPUTS, report["messages"]):
        assert expected in message, (overrides, message)
        assert "Fix" in message or "Did you mean" in message, (overrides, message)
    assert report["ray_started"] is False
    assert not os.path.exists(run_dir)


@pytest.fixture(scope="module")
def finished_run(ray_session, tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("reliability") / "run")
    driver.train_population(dict(TINY), 1, run_dir, STOP, progress_output=False, **KWARGS)
    return run_dir


def _content_changing_flip(path, column):
    """Bytes of ``path`` with one byte of ``column``'s chunk flipped so that its content changes."""
    data = open(path, "rb").read()
    original = pq.read_table(path)
    chunk = pq.ParquetFile(path).metadata.row_group(0)
    for i in range(chunk.num_columns):
        meta = chunk.column(i)
        if meta.path_in_schema.split(".")[0] == column:
            start = meta.dictionary_page_offset if meta.has_dictionary_page else meta.data_page_offset
            end = start + meta.total_compressed_size
    for position in range(end - 1, start, -1):
        flipped = bytearray(data)
        flipped[position] ^= 0x01
        probe = path + ".probe"
        with open(probe, "wb") as handle:
            handle.write(flipped)
        try:
            changed = not pq.read_table(probe).equals(original)
        except Exception:  # noqa: BLE001  (unreadable counts as changed)
            changed = True
        os.remove(probe)
        if changed:
            return bytes(flipped)
    raise AssertionError(f"no byte of {column} changes the table")


COLUMNS = ["episode_id", "agent_id", "timestep", "reward", "episode_return", "is_last", "terminated"]
COLUMNS += ["features", "observation", "action"]


def test_a_flipped_byte_in_any_column_of_a_finished_archive_stops_the_rerun(finished_run, tmp_path):
    for column in COLUMNS:
        run_dir = str(tmp_path / column)
        shutil.copytree(finished_run, run_dir)
        path = os.path.join(run_dir, "archives", "archive_1.parquet")
        flipped = _content_changing_flip(path, column)
        with open(path, "wb") as handle:
            handle.write(flipped)
        before = open(os.path.join(run_dir, M.MANIFEST_FILE)).read()
        with pytest.raises(driver.PopulationError) as error:
            driver.train_population(dict(TINY), 1, run_dir, STOP, progress_output=False, **KWARGS)
        message = str(error.value)
        assert path in message and "policy 1" in message and "Fix: restore the original file" in message, message
        assert "never re-collected silently" in message
        records = json.loads(open(os.path.join(run_dir, M.MANIFEST_FILE)).read())[M.POLICIES]
        assert records == json.loads(before)[M.POLICIES]  # the finished record is untouched


def test_an_unreadable_unrecorded_archive_is_set_aside_and_collected_again(finished_run, tmp_path):
    run_dir = str(tmp_path / "adopt")
    shutil.copytree(finished_run, run_dir)
    data = json.load(open(os.path.join(run_dir, M.MANIFEST_FILE)))
    record = data[M.POLICIES][0]
    # A kill between "archive renamed into place" and "manifest says finished", then a damaged copy.
    record[M.STATUS] = M.STATUS_TRAINED
    for key in (M.ARCHIVE_PATH, M.ARCHIVE_CHECKSUM):
        record[key] = None
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "w") as handle:
        json.dump(data, handle)
    path = os.path.join(run_dir, "archives", "archive_1.parquet")
    with open(path, "r+b") as handle:
        handle.truncate(os.path.getsize(path) // 2)
    left_over = os.path.join(run_dir, "population.json.tmp-4242-0123abcd")  # a killed writer's temp file
    open(left_over, "w").close()
    result = driver.train_population(dict(TINY), 1, run_dir, STOP, progress_output=False, **KWARGS)
    record = result.policies[0]
    assert record[M.STATUS] == M.STATUS_FINISHED
    assert os.path.getsize(path + ".damaged") < os.path.getsize(path)  # kept, not deleted
    assert read_archive(path).metadata.checksum == record[M.ARCHIVE_CHECKSUM]
    details = [e[M.EVENT_DETAIL] for e in record[M.EVENTS] if e[M.EVENT_NAME] == M.EVENT_RESTARTED]
    assert any("unreadable archive was moved to" in d and "(policy 1) is damaged" in d for d in details)
    assert [e[M.EVENT_NAME] for e in record[M.EVENTS]].count(M.EVENT_TRAINED) == 1  # not retrained
    assert np.isfinite(record[M.ARCHIVE_RETURN_MEAN])
    assert not os.path.exists(left_over)


HOLD = """
import sys, time
from rllib_sipo.archives.lock import RunDirectoryLock
RunDirectoryLock(sys.argv[1], purpose="another driver").acquire()
print("held", flush=True)
time.sleep(600)
"""


def test_populations_and_sweeps_refuse_a_directory_another_driver_holds(tmp_path):
    """The Python API refuses as the CLI does (the CLI test runs two real drivers), before writing anything."""
    from ray import tune

    from rllib_sipo.population import sweep

    env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")]))
    for directory, train in [
        (tmp_path / "run", lambda d: driver.train_population(dict(TINY), 1, d, STOP, progress_output=False)),
        (
            tmp_path / "sweep",
            lambda d: sweep.train_sweep(dict(TINY, delta=tune.grid_search([-0.1, -0.2])), 1, d, STOP),
        ),
    ]:
        holder = subprocess.Popen([sys.executable, "-c", HOLD, str(directory)], stdout=subprocess.PIPE, env=env)
        try:
            assert holder.stdout.readline().strip() == b"held"
            with pytest.raises(driver.RunDirectoryInUse, match=f"another driver started .* by pid {holder.pid}"):
                train(str(directory))
        finally:
            holder.kill()
            holder.wait()
        assert sorted(os.listdir(directory)) == [".rllib-sipo.lock", ".rllib-sipo.lock.json"]  # nothing written


def test_once_the_manifest_says_trained_a_stop_is_reported_while_collecting(ray_session, tmp_path, monkeypatch):
    """The Ctrl-C test (tests/test_cli.py) stops the driver as soon as the manifest says "trained"; it was seen
    once reporting "while training policy 1", because `where` moved on only after that save. Here the
    driver's `where` is read at the moment the "trained" event is saved."""
    from rllib_sipo.population.signals import StopSignals

    drivers_signals, where_when_trained = [], []

    class RecordedSignals(StopSignals):
        def __init__(self):
            super().__init__()
            drivers_signals.append(self)

    add_event = M.Manifest.add_event

    def recording_add_event(manifest, index, event, detail=""):
        if event == M.EVENT_TRAINED:
            where_when_trained.append(drivers_signals[-1].where)
        add_event(manifest, index, event, detail)

    monkeypatch.setattr(driver, "StopSignals", RecordedSignals)
    monkeypatch.setattr(M.Manifest, "add_event", recording_add_event)
    driver.train_population(dict(TINY), 2, str(tmp_path / "run"), STOP, progress_output=False, **KWARGS)
    assert where_when_trained == ["while collecting archive 1", "while collecting archive 2"]
