"""One driver per run directory: a second driver is refused at once, told who holds the directory.

Two drivers writing one run directory (the same command started twice) would set each other's live
trials aside and train the same policy twice, so the population driver and the sweep hold a
:class:`RunDirectoryLock` on their directory for as long as they run.

* **Local disks** (and ``file://`` URIs, NFS): :class:`filelock.FileLock` (``fcntl.flock``, the
  well-kept lock that Ray, torch and Hugging Face use) on ``<dir>/.rllib-sipo.lock``. The kernel
  drops a flock when its holder dies (SIGKILL, OOM kill; an NFS server after the client's lease),
  so a lock left by a killed driver never blocks the next one; taking it over is safe because only
  one process can hold the flock.
* **Other pyarrow filesystems** (``s3://``, ``gs://``, ...) have no locks, so the driver holds a
  lease: ``<dir>/.rllib-sipo.lock.json`` with a random token, refreshed every ``heartbeat_s``. A
  lease is stale when its holder is gone: on the same host, its pid no longer runs (or runs another
  program: the process start time is compared); on another host, its heartbeat is older than
  ``lease_s``. A stale lease is taken over, and every new lease is read back after ``settle_s`` to
  make sure no other driver's write replaced it.

Either way ``<dir>/.rllib-sipo.lock.json`` says who holds the directory (host, pid, start time,
command), which is what a refused driver prints. Within one process the lock is reentrant: the CLI
takes it before Ray starts (so a second driver is refused at once) and the driver it calls takes
it again. :func:`refuse_if_held` asks the same question read-only, creating nothing: the CLI asks it
as soon as it knows the run directory, before it imports Ray, RLlib and torch (seconds, more under load).
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import threading
import time
import uuid
from typing import Any, Dict, Optional

import filelock
import pyarrow.fs as pafs

from rllib_sipo.archives import storage

LOCK_FILE = ".rllib-sipo.lock"
OWNER_FILE = ".rllib-sipo.lock.json"
HEARTBEAT_S = 10.0
LEASE_S = 60.0
SETTLE_S = 1.0

# Keys of the owner file.
HOST = "host"
PID = "pid"
PID_START = "pid_start"  # the holder process's start time (epoch s), against pid reuse
STARTED = "started"
COMMAND = "command"
TOKEN = "token"
HEARTBEAT = "heartbeat"  # epoch s of the holder's last refresh (leases)
PURPOSE = "purpose"


#: Locks this process holds, by filesystem and path: nested acquires by the same driver share one.
_HELD: Dict[Any, "RunDirectoryLock"] = {}


class RunDirectoryLocked(RuntimeError):
    """Another driver holds the run directory; the message says who and how to proceed."""

    def __init__(self, message: str, holder: Optional[Dict[str, Any]] = None):
        super().__init__(message)
        self.holder = holder or {}


def _process_start_time(pid: int) -> Optional[float]:
    try:
        import psutil

        return float(psutil.Process(pid).create_time())
    except Exception:  # noqa: BLE001  (no such process, no psutil, no permission)
        return None


def holder_is_alive(holder: Dict[str, Any], *, lease_s: float = LEASE_S, now: Optional[float] = None) -> bool:
    """Whether the driver described by an owner record may still be running (see the module docstring)."""
    now = time.time() if now is None else now
    if holder.get(HOST) == socket.gethostname() and isinstance(holder.get(PID), int):
        started = _process_start_time(holder[PID])
        if started is None:
            return False
        recorded = holder.get(PID_START)
        return recorded is None or abs(started - float(recorded)) < 1.0
    heartbeat = holder.get(HEARTBEAT)
    return isinstance(heartbeat, (int, float)) and now - heartbeat < lease_s


def describe_holder(holder: Dict[str, Any]) -> str:
    if not holder:
        return "a driver that has not yet written who it is"
    return (
        f"{holder.get(PURPOSE, 'a driver')} started {holder.get(STARTED, '?')} by pid {holder.get(PID, '?')} on "
        f"host {holder.get(HOST, '?')} ({holder.get(COMMAND, '?')})"
    )


class RunDirectoryLock:
    """An exclusive, non-blocking lock on a run directory (a context manager; see the module docstring).

    ``took_over`` holds the owner record of a stale lock that this one replaced (else None).
    """

    def __init__(
        self,
        directory: str,
        *,
        purpose: str = "a population driver",
        filesystem: Optional[pafs.FileSystem] = None,
        heartbeat_s: float = HEARTBEAT_S,
        lease_s: float = LEASE_S,
        settle_s: float = SETTLE_S,
    ):
        self.directory = directory
        self.purpose = purpose
        if filesystem is None:
            filesystem, inner = storage.filesystem_and_path(directory)
        else:
            inner = directory
        self._filesystem, self._inner = filesystem, inner
        self._local = isinstance(filesystem, pafs.LocalFileSystem)
        self.heartbeat_s, self.lease_s, self.settle_s = heartbeat_s, lease_s, settle_s
        self.took_over: Optional[Dict[str, Any]] = None
        self.lost = False  # a lease replaced by another driver while held (reported, never expected)
        self._token = uuid.uuid4().hex
        self._filelock: Optional[filelock.BaseFileLock] = None
        self._stop = threading.Event()
        self._thread: Optional[threading.Thread] = None
        self._outer: Optional["RunDirectoryLock"] = None  # the lock this process already holds, if nested
        self.held = False

    @property
    def _key(self):
        return (self._filesystem.type_name, self._inner.rstrip("/"))

    # --- the owner file -------------------------------------------------------------------------------
    @property
    def _owner_path(self) -> str:
        return f"{self._inner.rstrip('/')}/{OWNER_FILE}"

    def _record(self) -> Dict[str, Any]:
        return {
            PURPOSE: self.purpose,
            HOST: socket.gethostname(),
            PID: os.getpid(),
            PID_START: _process_start_time(os.getpid()),
            STARTED: time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            COMMAND: " ".join(sys.argv)[:300],
            TOKEN: self._token,
            HEARTBEAT: time.time(),
        }

    def _read_owner(self) -> Optional[Dict[str, Any]]:
        try:
            with self._filesystem.open_input_stream(self._owner_path) as stream:
                data = json.loads(stream.read().decode("utf-8"))
        except (FileNotFoundError, ValueError, OSError):
            return None
        return data if isinstance(data, dict) else None

    def _write_owner(self, record: Dict[str, Any], *, overwrite: bool = True) -> None:
        data = (json.dumps(record, indent=2) + "\n").encode()
        if self._local:
            storage.write_bytes_atomic(self._owner_path, data, overwrite=overwrite)
        else:
            storage.write_bytes_atomic_on(self._filesystem, self._owner_path, data, overwrite=overwrite)

    def _locked_error(self, holder: Optional[Dict[str, Any]]) -> RunDirectoryLocked:
        pid, host = (holder or {}).get(PID, "PID"), (holder or {}).get(HOST, "its host")
        return RunDirectoryLocked(
            f"The run directory {self.directory} is in use by {describe_holder(holder or {})}. Only one driver "
            "may write a run directory at a time. Fix: wait for that run to finish, or stop it "
            f"(`kill -INT {pid}` on {host}: it stops cleanly) and rerun this command, which then resumes; "
            "or pass another --storage-path / --name to train a separate run.",
            holder,
        )

    # --- acquire / release ----------------------------------------------------------------------------
    def acquire(self) -> "RunDirectoryLock":
        outer = _HELD.get(self._key)
        if outer is not None:  # this process already holds it (the CLI around the driver)
            self._outer, self.held, self.took_over = outer, True, outer.took_over
            return self
        self._filesystem.create_dir(self._inner, recursive=True)
        if self._local:
            self._acquire_flock()
        else:
            self._acquire_lease()
        self.held = True
        _HELD[self._key] = self
        return self

    def _acquire_flock(self) -> None:
        lock = filelock.FileLock(os.path.join(self._inner, LOCK_FILE))
        try:
            lock.acquire(blocking=False)
        except filelock.Timeout:
            raise self._locked_error(self._read_owner()) from None
        self._filelock = lock
        previous = self._read_owner()
        if previous and previous.get(TOKEN) != self._token:
            self.took_over = previous  # left by a killed driver: the kernel already dropped its flock
        self._write_owner(self._record())

    def _acquire_lease(self) -> None:
        previous = self._read_owner()
        if previous is not None and holder_is_alive(previous, lease_s=self.lease_s):
            raise self._locked_error(previous)
        try:
            self._write_owner(self._record(), overwrite=previous is not None)
        except FileExistsError:  # another driver wrote its lease between our read and write
            raise self._locked_error(self._read_owner()) from None
        time.sleep(self.settle_s)
        current = self._read_owner()
        if not current or current.get(TOKEN) != self._token:
            raise self._locked_error(current)
        self.took_over = previous
        self._thread = threading.Thread(target=self._heartbeat, name="rllib-sipo-lease", daemon=True)
        self._thread.start()

    def _heartbeat(self) -> None:
        while not self._stop.wait(self.heartbeat_s):
            current = self._read_owner()
            if not current or current.get(TOKEN) != self._token:
                self.lost = True
                return
            current[HEARTBEAT] = time.time()
            try:
                self._write_owner(current)
            except OSError:
                pass  # a transient storage error: the next beat tries again, within the lease

    def release(self) -> None:
        if not self.held:
            return
        if self._outer is not None:
            self._outer, self.held = None, False
            return
        _HELD.pop(self._key, None)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.heartbeat_s + 5)
        current = self._read_owner()
        if current and current.get(TOKEN) == self._token:
            try:
                self._filesystem.delete_file(self._owner_path)
            except OSError:
                pass
        if self._filelock is not None:
            self._filelock.release()
            self._filelock = None
        self.held = False

    def __enter__(self) -> "RunDirectoryLock":
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def refuse_if_held(directory: str, *, filesystem: Optional[pafs.FileSystem] = None) -> None:
    """Raises :class:`RunDirectoryLocked` (naming the holder) when another driver holds ``directory`` now;
    creates, changes and takes nothing. A cheap early answer only: :meth:`RunDirectoryLock.acquire` still
    decides (a driver may take the lock after this returns), and whatever cannot be read here is left to it.

    Local disks: a non-blocking flock on the existing lock file, dropped at once (no lock file: no holder).
    Other filesystems: a live lease (:func:`holder_is_alive`).
    """
    try:
        probe = RunDirectoryLock(directory, filesystem=filesystem)
    except (OSError, ValueError):  # a storage URI that cannot be resolved here: acquire() reports it
        return
    if probe._key in _HELD:  # this process holds it
        return
    if not probe._local:
        holder = probe._read_owner()
        if holder is not None and holder_is_alive(holder, lease_s=probe.lease_s):
            raise probe._locked_error(holder)
        return
    try:
        descriptor = os.open(os.path.join(probe._inner, LOCK_FILE), os.O_RDWR)  # no O_CREAT: creates nothing
    except OSError:  # no lock file (no driver ever held it), or one we may not open: acquire() decides
        return
    try:
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as error:
            if error.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise probe._locked_error(probe._read_owner()) from None
            return
        fcntl.flock(descriptor, fcntl.LOCK_UN)
    finally:
        os.close(descriptor)
