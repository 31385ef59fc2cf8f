"""The run-directory lock, with real processes: a second driver is refused naming the holder; a lock
left by a SIGKILLed holder is taken over; on a pyarrow filesystem without flock (a SubTreeFileSystem
here, the code path of s3:// and gs://) the lease does the same.

Seen failing: with ``holder_is_alive`` always True the lease takeovers are refused; with the pid
start time ignored the reused-pid case counts as alive.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import pyarrow.fs as pafs
import pytest

from rllib_sipo.archives import lock as L

HOLDER = """
import sys, time
import pyarrow.fs as pafs
from rllib_sipo.archives.lock import RunDirectoryLock
directory, mode = sys.argv[1], sys.argv[2]
if mode == "lease":
    root, inner = directory.rsplit("/", 1)
    lock = RunDirectoryLock(inner, filesystem=pafs.SubTreeFileSystem(root, pafs.LocalFileSystem()),
                            heartbeat_s=0.2, settle_s=0.1, purpose="test holder")
else:
    lock = RunDirectoryLock(directory, purpose="test holder")
lock.acquire()
print("held", flush=True)
time.sleep(600)
"""


REFUSED = """
import sys
from rllib_sipo.archives.lock import RunDirectoryLock, RunDirectoryLocked, PID
try:
    RunDirectoryLock(sys.argv[1]).acquire()
    print("acquired")
except RunDirectoryLocked as error:
    print("refused by", error.holder[PID])
"""


def _env():
    return dict(os.environ, PYTHONPATH=os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")]))


def start_holder(directory, mode):
    env = _env()
    process = subprocess.Popen(
        [sys.executable, "-c", HOLDER, str(directory), mode], stdout=subprocess.PIPE, text=True, env=env
    )
    assert process.stdout.readline().strip() == "held"
    return process


def lease_lock(root, **kwargs):
    kwargs = {"heartbeat_s": 0.2, "settle_s": 0.1, **kwargs}
    return L.RunDirectoryLock("run", filesystem=pafs.SubTreeFileSystem(str(root), pafs.LocalFileSystem()), **kwargs)


@pytest.mark.parametrize("mode", ["flock", "lease"])
def test_second_driver_is_refused_then_takes_over_a_killed_holders_lock(tmp_path, mode):
    directory = tmp_path / "run"
    holder = start_holder(directory, mode)
    try:
        second = L.RunDirectoryLock(str(directory)) if mode == "flock" else lease_lock(tmp_path)
        with pytest.raises(L.RunDirectoryLocked) as error:
            second.acquire()
        message = str(error.value)
        assert f"pid {holder.pid} on host {socket.gethostname()}" in message and "test holder" in message
        assert "Fix: wait for that run to finish" in message and f"kill -INT {holder.pid}" in message
        assert error.value.holder[L.PID] == holder.pid
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    with second:
        assert second.took_over[L.PID] == holder.pid
        owner = json.loads((directory / L.OWNER_FILE).read_text())
        assert owner[L.PID] == os.getpid()
    assert not (directory / L.OWNER_FILE).exists()  # released: nobody holds it


def test_a_file_uri_takes_the_flock_path_and_one_process_may_nest(tmp_path):
    uri = f"file://{tmp_path}/run"
    with L.RunDirectoryLock(uri):
        assert (tmp_path / "run" / L.LOCK_FILE).exists()
        with L.RunDirectoryLock(str(tmp_path / "run")):  # the driver inside the CLI that holds it
            pass
        assert (tmp_path / "run" / L.OWNER_FILE).exists()  # the outer lock still holds the directory
        other = subprocess.run(
            [sys.executable, "-c", REFUSED, str(tmp_path / "run")], capture_output=True, text=True, env=_env()
        )
        assert other.stdout.strip() == f"refused by {os.getpid()}", other.stderr
    assert not (tmp_path / "run" / L.OWNER_FILE).exists()


def _write_record(root, **record):
    (root / "run").mkdir(exist_ok=True)
    (root / "run" / L.OWNER_FILE).write_text(json.dumps(record))


def test_lease_of_another_host_is_stale_only_after_its_lease(tmp_path):
    _write_record(tmp_path, host="elsewhere", pid=1, heartbeat=time.time(), token="x", started="then")
    with pytest.raises(L.RunDirectoryLocked, match="pid 1 on host elsewhere"):
        lease_lock(tmp_path, lease_s=60).acquire()
    _write_record(tmp_path, host="elsewhere", pid=1, heartbeat=time.time() - 61, token="x")
    with lease_lock(tmp_path, lease_s=60) as taken:
        assert taken.took_over[L.HOST] == "elsewhere"


def test_a_reused_pid_does_not_keep_a_lease_alive(tmp_path):
    # Our own pid is alive, but the record's process started at another time: another program.
    record = dict(host=socket.gethostname(), pid=os.getpid(), pid_start=1.0, heartbeat=time.time(), token="x")
    assert not L.holder_is_alive(record)
    assert L.holder_is_alive(dict(record, pid_start=L._process_start_time(os.getpid())))


def test_the_holder_refreshes_its_lease_and_notices_a_replaced_one(tmp_path):
    lock = lease_lock(tmp_path, heartbeat_s=0.1).acquire()
    try:
        first = json.loads((tmp_path / "run" / L.OWNER_FILE).read_text())[L.HEARTBEAT]
        time.sleep(0.5)
        assert json.loads((tmp_path / "run" / L.OWNER_FILE).read_text())[L.HEARTBEAT] > first
        _write_record(tmp_path, host="elsewhere", pid=2, heartbeat=time.time(), token="other")
        time.sleep(0.4)
        assert lock.lost
    finally:
        lock.release()
    assert json.loads((tmp_path / "run" / L.OWNER_FILE).read_text())[L.TOKEN] == "other"  # not deleted


def _listing(root):
    return sorted(os.path.relpath(os.path.join(d, n), root) for d, dirs, names in os.walk(root) for n in dirs + names)


@pytest.mark.parametrize("mode", ["flock", "lease"])
def test_refuse_if_held_names_a_live_holder_and_creates_nothing(tmp_path, mode):
    """The CLI's early question (before Ray, RLlib and torch load): read-only, and only a live holder refuses."""
    directory = tmp_path / "run"

    def probe():
        if mode == "flock":
            return L.refuse_if_held(str(directory))
        return L.refuse_if_held("run", filesystem=pafs.SubTreeFileSystem(str(tmp_path), pafs.LocalFileSystem()))

    probe()  # no run directory yet: nobody holds it, and none is made
    assert _listing(tmp_path) == []
    holder = start_holder(directory, mode)
    try:
        before = _listing(tmp_path)
        with pytest.raises(L.RunDirectoryLocked) as error:
            probe()
        assert error.value.holder[L.PID] == holder.pid and "test holder" in str(error.value)
        assert _listing(tmp_path) == before
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    before = _listing(tmp_path)
    probe()  # a killed holder's lock file (or lease) is left: not held
    assert _listing(tmp_path) == before
    with lease_lock(tmp_path) if mode == "lease" else L.RunDirectoryLock(str(directory)):
        probe()  # this process holds it (the CLI around its driver)
