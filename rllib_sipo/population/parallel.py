"""Independent populations at once: one Ray task per population, each driving its own Tune runs.

The samples of a sweep share nothing (each population has its own run directory, seeds and
archives), so :func:`run_concurrently` trains up to ``max_concurrent`` of them at the same time,
while inside each population the policies stay sequential (policy ``i`` needs archives
``1..i-1``). With enough nodes, a 16-sample sweep then takes the time of its longest population.

Each job (a picklable zero-argument callable, e.g. a ``functools.partial`` of a module-level
function that calls :func:`rllib_sipo.population.driver.train_population`) runs in its own Ray task:

- ``num_cpus=0``: the task only drives Tune; its trial reserves its own placement group (checked up
  front by :mod:`rllib_sipo.population.resources`), so the driver takes nothing from the trials;
- pinned to the caller's node (``NodeAffinitySchedulingStrategy``, not soft): a local run directory
  is on this node's disk, and Tune's driver state lands where a sequential run would put it;
- one worker process per task, so each Tune run has the process to itself, as Tune expects: its
  SIGINT handler (installed only in a process's main thread, which is where Ray runs a task), its
  experiment state, RLlib's gymnasium registrations. Threads would share all of these;
- ``max_retries=0``: a population whose driver dies is reported, not silently started again;
- its printed lines (progress, tables) are sent through a :class:`ray.util.queue.Queue` and printed
  by the caller, so they show even when Ray does not forward workers' logs (``log_to_driver=False``).

Tune nested in a task works as at top level (the trial actors are the task's children); two things
differ, and both matter on interrupt. ``ray.cancel`` cancels a task's children too unless
``recursive=False``: the trial actors' calls would be cancelled, so the trial would end as *errored*.
And a cancelled task gets a ``KeyboardInterrupt`` raised straight into it, which aborts Tune without
saving its state. So on Ctrl-C or SIGTERM (the caller's :class:`~rllib_sipo.population.signals.StopSignals`
raise ``DriverStopped`` in its wait loop), or any other exception there, the caller sends SIGINT
to each running task's process (Ray workers block SIGINT; the task unblocks it while its job runs),
which is what Ctrl-C does to a sequential run: Tune's handler stops the trial, saves the experiment
and the population records the interruption. The caller waits up to
:data:`INTERRUPT_GRACE_S` (printing their output), then force-kills what is left; a second Ctrl-C kills
at once. Rerunning the sweep resumes every population on its own.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Sequence, TextIO

#: Seconds between polls of the running tasks and their output.
POLL_S = 0.2
#: Seconds interrupted populations get to stop their Tune run and save its state before they are killed.
INTERRUPT_GRACE_S = 120.0
# Kinds of the messages a task sends through the queue.
_PID = "pid"
_TEXT = "text"


@dataclass
class JobLost:
    """A job whose task died without returning (its worker or node crashed, or it was killed)."""

    message: str


class _LineForwarder(io.TextIOBase):
    """A stdout that sends whole lines to the caller through the queue."""

    def __init__(self, queue, index: int):
        self._queue = queue
        self._index = index
        self._buffer = ""

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        self._buffer += text
        if "\n" in self._buffer:
            lines, self._buffer = self._buffer.rsplit("\n", 1)
            self._queue.put((self._index, _TEXT, lines))
        return len(text)

    def flush(self) -> None:
        if self._buffer:
            self._queue.put((self._index, _TEXT, self._buffer))
            self._buffer = ""


def _run_job(job: Callable[[], Any], queue, index: int) -> Any:
    """The body of each task: report this process's id, run the job with its stdout forwarded.

    Ray workers block SIGINT; the job unblocks it (in this, the main thread, where Python runs signal
    handlers), so the caller's SIGINT reaches Tune's handler as Ctrl-C reaches a sequential run's.
    """
    queue.put((index, _PID, os.getpid()))
    forwarder = _LineForwarder(queue, index)
    # Ray reuses worker processes: a Tune run of an earlier job left its own SIGINT handler (which only
    # asks Tune to stop) in this process. Each job starts with Python's default (KeyboardInterrupt) and
    # the worker gets back what it had.
    handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, [signal.SIGINT])
    try:
        with contextlib.redirect_stdout(forwarder):
            return job()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        signal.signal(signal.SIGINT, handler)
        forwarder.flush()


class _Runner:
    def __init__(self, jobs, max_concurrent, on_start, on_result, out):
        self.jobs = list(jobs)
        self.max_concurrent = max_concurrent
        self.on_start = on_start
        self.on_result = on_result
        self.out = out
        self.results: List[Any] = [None] * len(self.jobs)
        self.running: Dict[Any, int] = {}  # ObjectRef -> job index
        self.pids: Dict[int, int] = {}  # job index -> process id of its task
        self.queue = None

    def run(self) -> List[Any]:
        import ray
        from ray.util.queue import Queue
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        here = NodeAffinitySchedulingStrategy(ray.get_runtime_context().get_node_id(), soft=False)
        self.queue = Queue(actor_options={"num_cpus": 0, "scheduling_strategy": here})
        task = ray.remote(_run_job).options(num_cpus=0, max_retries=0, scheduling_strategy=here)
        submitted = 0
        try:
            while submitted < len(self.jobs) or self.running:
                while submitted < len(self.jobs) and len(self.running) < self.max_concurrent:
                    if self.on_start:
                        self.on_start(submitted)
                    self.running[task.remote(self.jobs[submitted], self.queue, submitted)] = submitted
                    submitted += 1
                self._poll()
        except BaseException:
            self._stop_running()
            raise
        finally:
            self._forward()
            with contextlib.suppress(Exception):  # Ray may be gone (a dead node): keep the original error
                ray.kill(self.queue.actor)
        return self.results

    def _poll(self) -> None:
        import ray

        ready, _ = ray.wait(list(self.running), num_returns=len(self.running), timeout=POLL_S)
        self._forward()
        for ref in ready:
            self._finish(ref)

    def _finish(self, ref) -> None:
        import ray
        from ray.exceptions import RayTaskError, TaskCancelledError

        index = self.running.pop(ref)
        self.pids.pop(index, None)
        try:
            value = ray.get(ref)
        except (RayTaskError, TaskCancelledError):
            raise  # the job raised (an interruption, or a bug): the caller stops the others and re-raises
        except ray.exceptions.RayError as error:  # its worker or node died: the job's work is on disk
            value = JobLost(f"{type(error).__name__}: {str(error).strip().splitlines()[0] if str(error) else ''}")
        self.results[index] = value
        if self.on_result:
            self.on_result(index, value)

    def _forward(self) -> None:
        if self.queue is None:
            return
        try:
            size = self.queue.qsize()
            messages = self.queue.get_nowait_batch(size) if size else []
        except Exception:  # noqa: BLE001  (the queue actor is gone: nothing more to print)
            return
        for index, kind, payload in messages:
            if kind == _PID:
                self.pids[index] = payload
            else:
                print(payload, file=self.out or sys.stdout, flush=True)

    def _stop_running(self) -> None:
        """SIGINT to each running job's process (a graceful Tune stop), then wait; kill on timeout or a 2nd Ctrl-C.

        A job whose process id has not arrived yet is cancelled (if it has not started, nothing is lost);
        if its id arrives while we wait (it had started after all: a cancel may miss a task that is just
        starting), it gets its SIGINT then, so no job runs on until the grace period ends.
        """
        import ray

        self._forward()
        signalled = set()

        def interrupt_started_jobs():
            for index in self.running.values():
                pid = self.pids.get(index)
                if pid is not None and index not in signalled:
                    signalled.add(index)
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGINT)

        for ref, index in self.running.items():
            if self.pids.get(index) is None:
                ray.cancel(ref, recursive=False)  # not started yet: nothing to save
        interrupt_started_jobs()
        deadline = time.monotonic() + INTERRUPT_GRACE_S
        try:
            while self.running and time.monotonic() < deadline:
                ready, _ = ray.wait(list(self.running), num_returns=len(self.running), timeout=POLL_S)
                self._forward()
                for ref in ready:
                    self.running.pop(ref)
                interrupt_started_jobs()
        except KeyboardInterrupt:
            pass
        for ref in self.running:
            ray.cancel(ref, force=True, recursive=True)
        self.running.clear()


def run_concurrently(
    jobs: Sequence[Callable[[], Any]],
    max_concurrent: int,
    *,
    on_start: Optional[Callable[[int], None]] = None,
    on_result: Optional[Callable[[int, Any], None]] = None,
    out: Optional[TextIO] = None,
) -> List[Any]:
    """Runs each job in its own Ray task, at most ``max_concurrent`` at once, in order of submission.

    Returns each job's return value (or a :class:`JobLost` where its task died). ``on_start(i)`` is
    called when job ``i`` is submitted, ``on_result(i, value)`` when it returns; the jobs' printed lines
    go to ``out`` (default: ``sys.stdout`` at the time of printing). An exception raised
    by a job (e.g. ``PopulationInterrupted``) or in the caller (Ctrl-C) stops the running jobs
    gracefully (see the module docstring) and is re-raised.
    """
    if isinstance(max_concurrent, bool) or not isinstance(max_concurrent, int) or max_concurrent < 1:
        raise ValueError(f"max_concurrent={max_concurrent!r} must be an int >= 1.")
    return _Runner(jobs, max_concurrent, on_start, on_result, out).run()
