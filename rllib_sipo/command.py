"""The ``rllib-sipo`` console script and ``python -m rllib_sipo``: the hash seed first, then the CLI.

:func:`rllib_sipo.population.hash_seed.restart_with_fixed_hash_seed` replaces the process when the shell set
no ``PYTHONHASHSEED``; doing it here, before :mod:`rllib_sipo.cli` imports RLlib and pandas (about 3 s),
keeps that restart from doubling every command's start-up.

SIGINT and SIGTERM are the driver's from right after that restart on (an ``exec`` resets handlers): a
signal while the CLI's modules load, the command's first seconds, prints the same one line as later and
returns 130 / 143, instead of a ``KeyboardInterrupt`` traceback (SIGINT) or a silent death (SIGTERM); and
after the command returned, while Ray's and Tune's exit handlers run, the same line and exit status at once.
"""

import atexit
import os
import sys
from typing import Optional

from rllib_sipo.population.hash_seed import restart_with_fixed_hash_seed
from rllib_sipo.population.signals import DriverStopped, StopSignals, exit_at_once_on_a_late_signal

#: The command's exit status once it has returned (None while it runs, or if it raised).
_exit_status: Optional[int] = None


def _exit_without_finalizing() -> None:
    """The last exit handler (registered before any other): ends the process with the command's status.

    After the exit handlers, Python's finalization puts every signal back to its default action for the
    rest of the teardown (and ``ray.shutdown`` does so for SIGTERM), so a SIGTERM then killed the process
    silently (-15) although everything was written. Nothing is left to do by then but Python's own cleanup."""
    if _exit_status is None:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_exit_status)


def main() -> int:
    """Runs the command line of this process (see :func:`rllib_sipo.cli.main`); returns its exit code."""
    global _exit_status
    restart_with_fixed_hash_seed()  # archives are collected in this process: the same agent order every run
    atexit.register(_exit_without_finalizing)  # first registered, last run
    exit_at_once_on_a_late_signal()  # what every StopSignals below restores
    with StopSignals() as signals:
        signals.where = "while starting"
        try:
            from rllib_sipo.cli import main as cli_main
        except DriverStopped as stop:
            print(f"rllib-sipo: interrupted: {stop.message}", file=sys.stderr)
            return stop.exit_code
        code = cli_main()
    # Leaving the block put the late-signal handlers back (signal.signal), also where ray.shutdown had reset them.
    _exit_status = code
    return code
