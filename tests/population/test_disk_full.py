"""A full disk and the damaged Tune state it leaves (issue 27, item 4).

Seen failing before: after ENOSPC, Tune's ``experiment_state-*.json`` was left truncated and every rerun
logged "Failed to restore the run state", restored a trial whose config is ``{}`` and waited forever; an
ENOSPC in the driver's manifest save ended with a raw ``OSError`` traceback.
"""

import errno
import glob
import json
import os
import pickle
import shutil
import subprocess

import pytest

from rllib_sipo import cli
from rllib_sipo.population import manifest as M
from rllib_sipo.population import tune_state
from rllib_sipo.population.disk_full import disk_full_cause, disk_full_message, human_size
from tests.test_cli import REPO, TIMEOUT_S, cli_command, kill_when, last_result, load_manifest, write_experiment
from tests.tiny import TINY_CONFIG

HOOK_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "enospc_hook")


class _WritesMarker:
    """Unpickling this would create the marker file: a pickle is code."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _write(path, data: bytes):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb") as handle:
        handle.write(data)


def _checkpoint(directory, state: bytes):
    _write(os.path.join(directory, tune_state.RLLIB_CHECKPOINT_FILE), b'{"type": "Algorithm"}')
    _write(os.path.join(directory, "learner_group", "learner", "state.pkl"), state)


def test_damaged_tune_state_and_checkpoints_are_found_without_running_code(tmp_path):
    marker = str(tmp_path / "marker")
    whole = pickle.dumps(_WritesMarker(marker))
    _write(str(tmp_path / "whole.pkl"), whole)
    assert tune_state.pickle_problem(str(tmp_path / "whole.pkl")) is None
    _write(str(tmp_path / "cut.pkl"), whole[: len(whole) // 2])
    assert "is not a complete pickle" in tune_state.pickle_problem(str(tmp_path / "cut.pkl"))
    assert not os.path.exists(marker), "a pickle was loaded"

    experiment = str(tmp_path / "policy_1")
    trial = os.path.join(experiment, "SIPO_Navigation2D_00000")
    assert "has no experiment_state-*.json" in tune_state.experiment_state_problem(experiment)
    state = {"trial_data": [[json.dumps({"config": {"env": "Navigation2D"}}), "{}"]], "runner_data": {}}
    text = json.dumps(state).encode()
    _write(os.path.join(experiment, "experiment_state-2026-01-01_00-00-00.json"), text)
    _write(os.path.join(experiment, tune_state.TUNER_FILE), pickle.dumps({"tuner": 1}))
    assert tune_state.experiment_state_problem(experiment) is None
    # The newest session's file is the one Tune reads: cut short, or with a trial whose config is {}.
    newest = os.path.join(experiment, "experiment_state-2026-01-02_00-00-00.json")
    _write(newest, text[: len(text) // 2])
    assert "is not valid JSON, it was cut short" in tune_state.experiment_state_problem(experiment)
    _write(newest, json.dumps({"trial_data": [[json.dumps({"config": {}}), "{}"]]}).encode())
    assert "trial 0 has no config" in tune_state.experiment_state_problem(experiment)
    os.remove(newest)
    _write(os.path.join(experiment, tune_state.TUNER_FILE), b"")
    assert tune_state.experiment_state_problem(experiment).endswith("tuner.pkl is empty")

    # The newest checkpoint is cut short: the one before it is the latest intact one.
    _checkpoint(os.path.join(trial, "checkpoint_000009"), whole)
    _checkpoint(os.path.join(trial, "checkpoint_000010"), whole[:7])
    found = tune_state.latest_intact_checkpoint(experiment, str(tmp_path))
    assert found.path == os.path.join(trial, "checkpoint_000009")
    assert [p for p, _ in found.skipped] == [os.path.join(trial, "checkpoint_000010")]
    assert "state.pkl is not a complete pickle" in found.skipped[0][1]
    os.remove(os.path.join(trial, "checkpoint_000009", tune_state.RLLIB_CHECKPOINT_FILE))
    assert tune_state.latest_intact_checkpoint(experiment, str(tmp_path)).path is None
    assert not os.path.exists(marker)


def test_the_disk_full_message_names_the_path_the_free_space_and_what_is_needed(tmp_path):
    run_dir = str(tmp_path / "run")
    _checkpoint(os.path.join(run_dir, "policy_1", "SIPO_x", "checkpoint_000001"), b"x" * 300_000)
    manifest = os.path.join(run_dir, M.MANIFEST_FILE)
    try:
        try:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), manifest)
        except OSError as error:
            raise RuntimeError("while saving") from error
    except RuntimeError as error:
        wrapped = error
    cause = disk_full_cause(wrapped)
    assert isinstance(cause, OSError) and cause.errno == errno.ENOSPC
    # A Tune trial's error carries the text only.
    text = RuntimeError(f"Trial errored: OSError: [Errno 28] No space left on device: '{run_dir}/x/state.pkl'")
    assert disk_full_cause(text) is text and disk_full_cause(RuntimeError("no")) is None
    assert f"while writing {run_dir}/x/state.pkl" in disk_full_message(text, run_dir)

    message = disk_full_message(cause, run_dir)
    free = human_size(os.statvfs(run_dir).f_bavail * os.statvfs(run_dir).f_frsize)
    assert message.startswith(f"No space left on device while writing {manifest}")
    assert "the filesystem holding it has" in message and "free of" in message
    assert free.split()[-1] in message  # the unit of the free space, as shutil.disk_usage reports it
    # Two checkpoints of ~293 KiB, no archive, and the margin: 16.6 MiB.
    assert "Resuming needs roughly 16.6 MiB free (two checkpoints the size of the newest one, 293.0 KiB each" in message
    assert "Fix: free at least 16.6 MiB on that filesystem" in message and "rerun the same command" in message
    assert "\n" not in message


def test_enospc_in_a_manifest_save_exits_1_with_the_message_and_keeps_the_last_manifest(tmp_path):
    path = write_experiment(tmp_path, name="full", stop=400, num_policies=1, checkpoint_frequency=1)
    run_dir = str(tmp_path / "out" / "full")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    # Save 1 creates the manifest; save 2 (this call's session entry) meets a disk that fills up mid-write.
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([HOOK_DIR, REPO]), "SIPO_TEST_MANIFEST_ENOSPC_AT": "2"}
    full = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S, env=env)
    assert full.returncode == cli.EXIT_TRAINING_FAILED, full.stdout[-2000:] + full.stderr[-3000:]
    manifest_path = os.path.join(run_dir, M.MANIFEST_FILE)
    assert f"rllib-sipo: disk full: No space left on device while writing {manifest_path}" in full.stderr
    assert "free of" in full.stderr and "Resuming needs roughly" in full.stderr
    assert "rerun the same command: it resumes" in full.stderr
    assert "Traceback" not in full.stderr, full.stderr[-3000:]
    # The manifest on disk is the last complete save (the one that created it), and no temp file is left.
    kept = load_manifest(run_dir)
    assert kept.get(M.SESSIONS) is None and kept[M.POLICIES] == []
    assert [n for n in os.listdir(run_dir) if ".tmp-" in n] == []

    rerun = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert rerun.returncode == 0, rerun.stdout[-2000:] + rerun.stderr[-3000:]
    record = load_manifest(run_dir)[M.POLICIES][0]
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.ENV_STEPS] == 400


@pytest.mark.slow
def test_enospc_in_a_sweeps_own_manifest_exits_1_with_the_message_and_the_rerun_trains(tmp_path):
    """A full disk outside any population's driver: the sweep's own ``sweep.json`` (the CLI's last branch)."""
    config = {**TINY_CONFIG, "delta": {"grid_search": [-0.1, -0.2]}}
    path = write_experiment(tmp_path, name="sweep", stop=200, num_policies=1, config=config)
    sweep_dir = str(tmp_path / "out" / "sweep")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([HOOK_DIR, REPO]),
        "SIPO_TEST_MANIFEST_ENOSPC_AT": "1",
        "SIPO_TEST_ENOSPC_FILE": "sweep.json",
    }
    full = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S, env=env)
    assert full.returncode == cli.EXIT_TRAINING_FAILED, full.stdout[-2000:] + full.stderr[-3000:]
    sweep_manifest = os.path.join(sweep_dir, "sweep.json")
    assert f"rllib-sipo: disk full: No space left on device while writing {sweep_manifest}" in full.stderr
    assert "Traceback" not in full.stderr, full.stderr[-3000:]
    assert not os.path.exists(sweep_manifest) and [n for n in os.listdir(sweep_dir) if ".tmp-" in n] == []

    rerun = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert rerun.returncode == 0, rerun.stdout[-2000:] + rerun.stderr[-3000:]
    with open(sweep_manifest) as handle:
        assert json.load(handle)


def _killed_after_the_second_checkpoint(tmp_path, name: str, registered: bool = False):
    """A 1-policy population of 4 iterations killed once its second checkpoint is written (and, with
    ``registered``, once Tune's experiment state names a checkpoint to restore from): its run directory,
    the policy's Tune experiment directory and the command that resumes it."""
    path = write_experiment(tmp_path, name=name, stop=800, num_policies=1, checkpoint_frequency=1)
    run_dir = str(tmp_path / "out" / name)
    experiment = os.path.join(run_dir, M.policy_dir(1))
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")

    def second_checkpoint():
        written = bool(glob.glob(os.path.join(experiment, "SIPO_*", "checkpoint_000001", "rllib_checkpoint.json")))
        return written and (not registered or tune_state.restored_checkpoint(experiment) is not None)

    assert kill_when(command, second_checkpoint, log_path=str(tmp_path / "first.log")), "ended before the kill"
    return run_dir, experiment, command


@pytest.mark.slow
def test_a_truncated_experiment_state_is_set_aside_and_the_policy_restarts_from_its_checkpoint(tmp_path):
    run_dir, experiment, command = _killed_after_the_second_checkpoint(tmp_path, "cut")
    (state,) = glob.glob(os.path.join(experiment, "experiment_state-*.json"))
    with open(state, "rb") as handle:
        whole = handle.read()
    with open(state, "wb") as handle:  # what a full disk leaves of Tune's copy
        handle.write(whole[: len(whole) // 3])

    # Before: Tune logged "Failed to restore the run state" and waited forever (the timeout fails the test).
    rerun = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert rerun.returncode == 0, rerun.stdout[-2000:] + rerun.stderr[-3000:]
    aside = experiment + ".damaged"
    warning = f"rllib-sipo: warning: Tune's experiment state of policy 1 cannot be restored: {experiment}/"
    assert warning in rerun.stderr and "is not valid JSON, it was cut short" in rerun.stderr, rerun.stderr[-3000:]
    # Set aside, not deleted: the truncated file is there as it was.
    with open(os.path.join(aside, os.path.basename(state)), "rb") as handle:
        assert handle.read() == whole[: len(whole) // 3]
    record = load_manifest(run_dir)[M.POLICIES][0]
    events = [e[M.EVENT_NAME] for e in record[M.EVENTS]]
    assert events == [M.EVENT_STARTED, M.EVENT_RESTARTED, M.EVENT_TRAINED, M.EVENT_ARCHIVE_COLLECTED, M.EVENT_FINISHED]
    restarted = record[M.EVENTS][1][M.EVENT_DETAIL]
    assert f"moved to {aside} (kept, not deleted); training restarts from its latest intact checkpoint {aside}/" in (
        restarted
    )
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.ENV_STEPS] == 800
    assert record[M.TRIAL_PATH].startswith(M.policy_dir(1) + "/")  # a new trial in a new policy_1/
    # Restored, not retrained: the new trial began at the checkpoint's iteration (>= 2 of 4).
    final = last_result(os.path.join(run_dir, record[M.TRIAL_PATH]))
    assert final["training_iteration"] == 4 and final["iterations_since_restore"] <= 2


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["cut", "removed"])
def test_an_intact_state_whose_newest_checkpoint_is_cut_short_restarts_from_the_one_before(tmp_path, damage):
    """Tune's state is whole but the checkpoint it would resume from (its latest registered one) is not (a
    full disk during the checkpoint's write): the rerun sets the experiment aside and restarts from a whole
    checkpoint instead of failing in every rerun inside the restored trial."""
    run_dir, experiment, command = _killed_after_the_second_checkpoint(tmp_path, "cutckpt", registered=True)
    assert tune_state.experiment_state_problem(experiment) is None
    registered = tune_state.restored_checkpoint(experiment)  # the one Tuner.restore would load
    assert registered is not None and registered.path is not None
    newest = registered.path
    pickles = sorted(glob.glob(os.path.join(newest, "**", "*.pkl"), recursive=True))
    assert pickles, newest
    with open(pickles[0], "rb") as handle:
        whole = handle.read()
    if damage == "cut":
        with open(pickles[0], "wb") as handle:
            handle.write(whole[: len(whole) // 2])
    else:  # what a kill between num_to_keep's removal and Tune's next state save leaves (Ray 2.61)
        shutil.rmtree(newest)

    rerun = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=240)
    assert rerun.returncode == 0, rerun.stdout[-2000:] + rerun.stderr[-3000:]
    expected = (
        "is not a complete pickle" if damage == "cut" else f"would restore {registered.name}, which no longer exists"
    )
    assert expected in rerun.stderr, rerun.stderr[-3000:]
    aside = experiment + ".damaged"
    if damage == "cut":
        with open(aside + pickles[0][len(experiment) :], "rb") as handle:  # set aside as it was, not deleted
            assert handle.read() == whole[: len(whole) // 2]
    record = load_manifest(run_dir)[M.POLICIES][0]
    restarted = [e[M.EVENT_DETAIL] for e in record[M.EVENTS] if e[M.EVENT_NAME] == M.EVENT_RESTARTED]
    assert len(restarted) == 1 and "training restarts from its latest intact checkpoint" in restarted[0]
    restored_from = restarted[0].split("latest intact checkpoint ")[1].split(" ")[0]
    assert os.path.basename(restored_from) != os.path.basename(newest)  # a whole one, not the cut one
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.ENV_STEPS] == 800
