"""Signals from supervisors and at start-up (issue 27, item 5), through the real CLI.

``timeout``, ``kill -TERM -PGID``, systemd and batch schedulers signal the driver's whole process group;
a user may press Ctrl-C while the command is still loading its modules. Each must end the command as a
signal to the driver alone does: exit 130 / 143, one "rerun to resume" line, and (during training) an
``interrupted`` event from which a rerun resumes.
"""

import glob
import os
import signal
import subprocess
import sys
import textwrap
import time

import psutil
import pytest

from rllib_sipo.population import manifest as M
from tests.test_cli import REPO, TIMEOUT_S, cli_command, load_manifest, write_experiment


def start_in_own_group(command, log_path):
    log = open(log_path, "w")
    return subprocess.Popen(command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True), log


def wait_for(condition, process, timeout=TIMEOUT_S, poll_s=0.1):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return
        assert process.poll() is None, f"the command ended (exit {process.returncode}) before the condition"
        time.sleep(poll_s)
    raise AssertionError("timed out")


@pytest.mark.slow
def test_sigterm_to_the_process_group_stops_within_seconds_and_the_rerun_resumes(tmp_path):
    """Seen failing before: the group SIGTERM killed Ray's GCS, the driver waited 60 s for it and exited 1,
    with no resume line and no ``interrupted`` event."""
    path = write_experiment(tmp_path, name="group", stop=3000, num_policies=1, checkpoint_frequency=1)
    run_dir = str(tmp_path / "out" / "group")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    first, log = start_in_own_group(command, tmp_path / "first.log")
    try:
        wait_for(lambda: glob.glob(os.path.join(run_dir, "policy_1", "SIPO_*", "checkpoint_000001")), first)
        ray_processes = psutil.Process(first.pid).children(recursive=True)
        assert any("gcs_server" in p.name() for p in ray_processes), [p.name() for p in ray_processes]
        signalled = time.time()
        os.killpg(first.pid, signal.SIGTERM)  # what `timeout` and `kill -TERM -PGID` do
        assert first.wait(timeout=TIMEOUT_S) == 143
        assert time.time() - signalled < 30  # seen: 61 s ("Failed to connect to GCS within 60 seconds")
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
            first.wait()
        log.close()
    output = (tmp_path / "first.log").read_text()
    assert "rllib-sipo: interrupted: stopped by SIGTERM while training policy 1. Rerun the same command" in output
    record = load_manifest(run_dir)[M.POLICIES][0]
    assert record[M.STATUS] == M.STATUS_INTERRUPTED
    assert record[M.EVENTS][-1][M.EVENT_NAME] == M.EVENT_INTERRUPTED
    assert record[M.EVENTS][-1][M.EVENT_DETAIL] == "SIGTERM while training policy 1"
    _, alive = psutil.wait_procs(ray_processes, timeout=20)  # Ray's processes went with the driver
    assert not alive, [p.pid for p in alive]

    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    record = load_manifest(run_dir)[M.POLICIES][0]
    events = [e[M.EVENT_NAME] for e in record[M.EVENTS]]
    assert events[:3] == [M.EVENT_STARTED, M.EVENT_INTERRUPTED, M.EVENT_RESUMED] and events[-1] == M.EVENT_FINISHED
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.ENV_STEPS] >= 3000


def _loading_heavy_modules(pid):
    """Whether the process has begun loading Ray or torch (their shared libraries are mapped) and started
    no process yet: the command's import phase, its first seconds."""
    try:
        with open(f"/proc/{pid}/maps") as handle:
            maps = handle.read()
        return ("_raylet.so" in maps or "libtorch" in maps) and not psutil.Process(pid).children()
    except (OSError, psutil.Error):
        return False


@pytest.mark.parametrize("number, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_the_command_loads_gives_one_line_and_its_exit_code(tmp_path, number, code):
    """Seen failing before: SIGINT printed a KeyboardInterrupt traceback, SIGTERM ended the command silently."""
    path = write_experiment(tmp_path, name="early")
    storage = tmp_path / "out"
    command = cli_command("train", "file", path, "--storage-path", str(storage), "--num-cpus", "2")
    process, log = start_in_own_group(command, tmp_path / "early.log")
    try:
        wait_for(lambda: _loading_heavy_modules(process.pid), process, timeout=120, poll_s=0.01)
        os.killpg(process.pid, number)
        assert process.wait(timeout=60) == code
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        log.close()
    output = (tmp_path / "early.log").read_text()
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output[-3000:]
    lines = [line for line in output.splitlines() if line.startswith("rllib-sipo: interrupted:")]
    assert lines and lines[0].startswith(f"rllib-sipo: interrupted: stopped by {signal.Signals(number).name}")
    assert "Rerun the same command" in lines[0] and len(lines) == 1
    assert "Started a local Ray instance" not in output


@pytest.mark.parametrize("number, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_after_the_command_returned_gives_one_line_and_its_exit_code(number, code):
    """While Ray's and Tune's exit handlers run, after the command's own handlers were restored.

    Seen failing before (``benchmarks/chaos.py``, a SIGTERM 38.5 s into a 39.9 s run): exit -15, no line.
    Here an exit handler of the process sends the signal, where Ray's shutdown handlers would be."""
    script = textwrap.dedent(f"""
        import atexit, os, time
        from rllib_sipo.population.signals import StopSignals, exit_at_once_on_a_late_signal
        exit_at_once_on_a_late_signal()
        with StopSignals():
            pass  # a command ran, and its handlers were restored when it returned
        atexit.register(lambda: (os.kill(os.getpid(), {int(number)}), time.sleep(30)))
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert result.returncode == code, (result.returncode, result.stderr[-2000:])
    name = signal.Signals(number).name
    assert result.stderr.strip() == (
        f"rllib-sipo: interrupted: stopped by {name} while exiting. Rerun the same command to resume: "
        "finished policies are kept, the interrupted one continues."
    )


def test_a_sigterm_while_ray_starts_is_the_drivers_stop():
    """``ray.init`` installs ``sys.exit(15)`` as its SIGTERM handler while it starts Ray's processes.

    Seen failing before (``benchmarks/chaos.py``, a SIGTERM 5.4 s into a run): exit 15 and no message."""
    script = textwrap.dedent("""
        import os, signal, threading
        import ray
        from rllib_sipo.population.signals import DriverStopped, init_ray
        threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()  # Ray takes seconds to start
        try:
            init_ray(address="local", num_cpus=1, include_dashboard=False)
        except DriverStopped as stop:
            print(stop.exit_code, stop.message)
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.startswith("143 stopped by SIGTERM while Ray was starting. Rerun the same command"), (
        result.stdout
    )


def test_a_sigterm_while_ray_shuts_down_reaches_the_drivers_handler():
    """Ray's shutdown (1-2 s) puts SIGTERM back to its default action part-way, at the C level.

    Seen failing before (``benchmarks/chaos.py``, SIGTERM 31.5 s into a 32.6 s run, and by hand 0.3-0.8 s
    after the last line of ``rllib-sipo train``): exit -15, no message. Here the signal comes 0.6 s into
    the shutdown (here Ray reset the action after 0.3 s of 1.4 s)."""
    script = textwrap.dedent("""
        import os, signal, threading
        import ray
        from rllib_sipo.population.signals import shutdown_ray
        ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
        signal.signal(signal.SIGTERM, lambda number, frame: os._exit(43))
        threading.Timer(0.6, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
        shutdown_ray()
        threading.Event().wait(30)  # the timer's signal ends the process before this does
    """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 43, (result.returncode, result.stderr[-3000:])
