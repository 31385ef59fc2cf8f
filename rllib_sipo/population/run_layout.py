"""Where a population's files live in its run directory, who may write there, and what a killed driver left.

One place for the layout (see :mod:`rllib_sipo.population.driver` for the picture): the manifest
records every path relative to the run directory, so a run directory can be moved or synced, and
the driver, the resume checks and the archive collection all turn those into full paths here. The
lock (:mod:`rllib_sipo.archives.lock`) and the cleanup of a killed driver's leftovers (temp files of
atomic writes, half-written archives) belong with it: both are about who owns which file.
"""

from __future__ import annotations

import os
from typing import Optional

from rllib_sipo.archives import storage
from rllib_sipo.archives.lock import RunDirectoryLock, RunDirectoryLocked
from rllib_sipo.population import progress
from rllib_sipo.population.errors import RunDirectoryInUse

ARCHIVE_DIR = "archives"
SUMMARY_FILE = "summary.md"


def hold_run_directory(directory: str, purpose: str) -> RunDirectoryLock:
    """Takes the run-directory lock (see :mod:`rllib_sipo.archives.lock`) or raises :class:`RunDirectoryInUse`."""
    try:
        return RunDirectoryLock(directory, purpose=purpose).acquire()
    except RunDirectoryLocked as error:
        raise RunDirectoryInUse(str(error)) from None


def archive_path(run_dir: str, index: int) -> str:
    """Where archive ``index`` (1-based) of a run directory lives (``run_dir=""``: the relative path)."""
    return (
        storage.join(run_dir, ARCHIVE_DIR, f"archive_{index}.parquet")
        if run_dir
        else f"{ARCHIVE_DIR}/archive_{index}.parquet"
    )


def partial_archive_prefix(index: int) -> str:
    """The name prefix of archive ``index`` while it is written (renamed to its final name when whole)."""
    return f".archive_{index}.partial-"


class RunLayout:
    """The files of one run directory (a local path or any pyarrow filesystem URI)."""

    def __init__(self, run_dir: str):
        self.run_dir = run_dir

    def path(self, relative: Optional[str]) -> Optional[str]:
        """Manifest paths are relative to the run directory, so a run directory can be moved or synced."""
        return storage.join(self.run_dir, relative) if relative else None

    def relative(self, inner_path: str) -> str:
        """A path Tune reports (on the run directory's filesystem) as the manifest records it."""
        _, inner_run_dir = storage.filesystem_and_path(self.run_dir)
        return os.path.relpath(inner_path, inner_run_dir)

    def archive(self, index: int) -> str:
        """The full path of archive ``index``."""
        return archive_path(self.run_dir, index)

    @property
    def archive_dir(self) -> str:
        return storage.join(self.run_dir, ARCHIVE_DIR)

    def write_summary(self, manifest_data) -> None:
        """The summary table as Markdown (``summary.md``), rewritten atomically."""
        storage.write_text_atomic(storage.join(self.run_dir, SUMMARY_FILE), progress.population_markdown(manifest_data))

    def remove_dead_writers_temp_files(self) -> None:
        """Temp files of atomic writes (``<file>.tmp-<pid>-<hex>``) left by a killed driver; with the lock
        held, no live writer owns one. The files they were meant to replace are intact."""
        import pyarrow.fs as pafs

        for directory in (self.run_dir, self.archive_dir):
            filesystem, inner = storage.filesystem_and_path(directory)
            if filesystem.get_file_info(inner).type != pafs.FileType.Directory:
                continue
            for info in filesystem.get_file_info(pafs.FileSelector(inner)):
                if info.type == pafs.FileType.File and storage.is_temp_name(info.base_name):
                    filesystem.delete_file(info.path)

    def remove_partial_archives(self, index: int) -> None:
        """Deletes half-written archives of ``index`` left by a killed collection (never a final archive)."""
        import pyarrow.fs as pafs

        filesystem, inner = storage.filesystem_and_path(self.archive_dir)
        for info in filesystem.get_file_info(pafs.FileSelector(inner)):
            if info.base_name.startswith(partial_archive_prefix(index)):
                filesystem.delete_file(info.path)
