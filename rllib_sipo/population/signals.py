"""SIGINT and SIGTERM stop the driver at any moment, the same way: exit 130 / 143 and "rerun to resume".

Tune's ``fit`` puts its own SIGINT handler in place (a graceful stop of the trial) and leaves it there
after ``fit`` returns, until a SIGINT comes; a Ctrl-C after a trial ended (while its archive was
collected) only set Tune's flag of a finished run and was lost: the driver trained the next policy.
:class:`StopSignals` owns both signals while a driver runs:

* outside a Tune run, a signal raises :class:`DriverStopped` at once. Every file of a run directory
  is written atomically and the manifest records each step before the next, so any moment is a
  consistent one to stop at (the same property that makes SIGKILL safe), and the next run resumes;
* during a Tune run (:meth:`StopSignals.tune_run`), SIGINT reaches Tune's graceful stop and SIGTERM
  is handed to it as well; when ``fit`` returns, :attr:`StopSignals.received` says which signal
  came, the driver records what the trial reached and then raises :class:`DriverStopped`.

``DriverStopped`` is a ``KeyboardInterrupt``, so no ``except Exception`` on the way swallows it.

A signal sent to the driver's whole process group (``timeout``, ``kill -TERM -PGID``, systemd, batch
schedulers) reaches every process in it. Ray starts its own processes (GCS, raylet, and through the
raylet every worker) in the driver's group and blocks only SIGINT in them, so a group SIGTERM killed
the GCS under the driver, which then waited 60 s for it and failed. :func:`ray_in_its_own_group` starts
a local Ray's processes in a session of their own, as Ray itself does on Windows when the kernel ties
their lives to the driver's: they still die with the driver (``PR_SET_PDEATHSIG``, also after a
SIGKILL), but a signal to the driver's group reaches the driver only, which stops as for a signal of
its own and shuts Ray down.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import contextmanager
from typing import Iterator, Optional

from rllib_sipo.ray_compat import local_ray_in_new_session

#: Exit status of a driver stopped by each signal (128 + the signal number, as shells report it).
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
RESUME_HINT = "Rerun the same command to resume: finished policies are kept, the interrupted one continues."


class DriverStopped(KeyboardInterrupt):
    """The driver was stopped by SIGINT or SIGTERM; the run directory is consistent, a rerun resumes."""

    def __init__(self, signal_number: int, where: str = ""):
        self.signal_number = signal_number
        self.where = where
        super().__init__(self.message)

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signal_number).name

    @property
    def exit_code(self) -> int:
        return EXIT_CODES.get(self.signal_number, 128 + self.signal_number)

    @property
    def message(self) -> str:
        where = f" {self.where}" if self.where else ""
        return f"stopped by {self.signal_name}{where}. {RESUME_HINT}"


class StopSignals:
    """Installs the driver's SIGINT/SIGTERM handlers (main thread only); a context manager that
    restores the previous handlers. Nested uses (a sweep around its populations) are fine."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.received: Optional[int] = None
        self.where = ""  # what the driver is doing, for the message (e.g. "while collecting archive 2")
        self._previous = {}
        self._in_tune = False
        self._pending: Optional[int] = None
        self._installed = False

    def _handle(self, signum, frame) -> None:
        if self._in_tune:
            tune_handler = signal.getsignal(signal.SIGINT)
            if signum == signal.SIGTERM and callable(tune_handler) and tune_handler != self._handle:
                # Tune's graceful stop of the trial, as for Ctrl-C (it puts our SIGINT handler back).
                self._pending = signum
                tune_handler(signal.SIGINT, frame)
                return
        raise DriverStopped(signum, self.where)

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for number in self.SIGNALS:
                self._previous[number] = signal.getsignal(number)
                signal.signal(number, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc) -> None:
        if self._installed:
            for number, handler in self._previous.items():
                signal.signal(number, handler)
            self._installed = False

    @contextmanager
    def tune_run(self):
        """Around ``Tuner.fit``: afterwards :attr:`received` is the signal that stopped it, or None."""
        self._in_tune, self._pending, self.received = True, None, None
        tune_catches_sigint = not int(os.getenv("TUNE_DISABLE_SIGINT_HANDLER", "0"))
        try:
            yield self
        finally:
            self._in_tune = False
            if self._installed:
                # Tune puts the previous SIGINT handler (ours) back only when a SIGINT reached it.
                sigint_came = tune_catches_sigint and signal.getsignal(signal.SIGINT) == self._handle
                signal.signal(signal.SIGINT, self._handle)
                self.received = self._pending or (signal.SIGINT if sigint_came else None)


def exit_at_once_on_a_late_signal() -> None:
    """Installs the process's last SIGINT/SIGTERM handlers: one line on stderr and exit 130 / 143 at once.

    A command's :class:`StopSignals` restores the handlers it found when it ends, and after it the process
    still runs Ray's and Tune's exit handlers (a second or more); a SIGTERM there killed it silently (exit
    -15) although the run directory was complete. Installed first, these are what every ``StopSignals``
    restores, so no moment of the process is without a handler. ``os._exit``: the run directory holds
    everything, and the exit handlers left only clean up after Ray.
    """

    def handle(signum, frame) -> None:
        name = signal.Signals(signum).name
        sys.stderr.write(f"rllib-sipo: interrupted: stopped by {name} while exiting. {RESUME_HINT}\n")
        sys.stderr.flush()
        os._exit(EXIT_CODES.get(signum, 128 + signum))

    if threading.current_thread() is threading.main_thread():
        for number in StopSignals.SIGNALS:
            signal.signal(number, handle)


@contextmanager
def ray_in_its_own_group() -> Iterator[None]:
    """Around ``ray.init``: the processes of a Ray it starts here lead a session of their own (see the
    module docstring); joining a running cluster starts none, so nothing changes then."""
    with local_ray_in_new_session():
        yield


#: How often :func:`shutdown_ray` puts the SIGTERM handler back while Ray shuts down.
_HANDLER_REFRESH_S = 0.01


def shutdown_ray() -> None:
    """``ray.shutdown()``, with this process's SIGTERM handler kept in place while it runs.

    Part-way through its 1-2 s, Ray's shutdown puts SIGTERM back to its default action at the C level
    (Python's handler still shows in ``signal.getsignal``), so a SIGTERM then killed the driver silently
    (exit -15; ``benchmarks/chaos.py`` found it). Ray shuts down in a helper thread while the main thread puts
    the handler back every 10 ms, so a signal in that time is the driver's stop as at any other moment.
    """
    import ray

    if threading.current_thread() is not threading.main_thread():
        ray.shutdown()
        return
    handler = signal.getsignal(signal.SIGTERM)
    worker = threading.Thread(target=ray.shutdown, name="ray-shutdown")
    worker.start()
    try:
        while worker.is_alive():
            if handler is not None:
                signal.signal(signal.SIGTERM, handler)
            worker.join(_HANDLER_REFRESH_S)
    finally:
        if handler is not None:
            signal.signal(signal.SIGTERM, handler)


def init_ray(**kwargs) -> None:
    """``ray.init(**kwargs)`` in its own process group (:func:`ray_in_its_own_group`), stopped by SIGTERM as the
    driver is: ``ray.init`` installs a SIGTERM handler of its own first (``sys.exit(15)``) and keeps it while it
    starts Ray's processes (seconds), so a SIGTERM then ended the command with exit 15 and no message."""
    import ray

    with ray_in_its_own_group():
        try:
            ray.init(**kwargs)
        except SystemExit as stop:
            if stop.code == signal.SIGTERM:
                raise DriverStopped(signal.SIGTERM, "while Ray was starting") from None
            raise
