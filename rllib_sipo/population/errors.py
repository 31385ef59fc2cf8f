"""Why a population run stops: the exceptions of the population driver, one per way out.

Every concern of the driver (run layout, resume, the Tune trial, calibration, restarts) raises these,
and the CLI maps each to its exit code (:mod:`rllib_sipo.cli`), so they live below all of them. Each
message says why training cannot go on and how to continue without losing work. They are re-exported
by :mod:`rllib_sipo.population.driver`, where users import them.
"""

from __future__ import annotations

from rllib_sipo.population.experiment import ExperimentSpecError


class PopulationError(RuntimeError):
    """Training cannot go on; the message says why and how to continue without losing work."""


class PopulationInterrupted(PopulationError):
    """The Tune run of a policy ended before its stop criterion (e.g. Ctrl-C). Rerun to resume."""


class PopulationConfigMismatch(ExperimentSpecError):
    """The run directory holds finished policies made with another config or stop criterion."""


class RunDirectoryDamaged(PopulationError):
    """A finished policy's archive is missing or changed: no rerun can fix it (the CLI exits 2)."""


class CalibrationFailed(PopulationError):
    """``delta`` / ``alpha: auto`` found nothing to calibrate from after policy 1 (e.g. a return that never
    rose): a rerun of the same config cannot fix it (the CLI exits 2); policy 1 is kept."""


class RunDirectoryInUse(PopulationError):
    """Another driver holds the run directory (:mod:`rllib_sipo.archives.lock`); nothing was changed."""


class DiskFull(PopulationError):
    """A write of the run hit a full disk (ENOSPC); nothing computed is lost and, with space freed, a rerun
    resumes (the CLI exits 1). The message (:func:`rllib_sipo.population.disk_full.disk_full_message`)
    names the path, the free space on its filesystem and roughly how much is needed."""
