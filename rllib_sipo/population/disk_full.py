"""A full disk (ENOSPC) while a population trains: one paragraph that says where, how much, and what to do.

A disk can fill up at any write of a run: the driver's own saves (``population.json``, ``summary.md``,
the archives, the feature scale and calibration it records), Tune's trial checkpoints and results (in
the trial's actor or Tune's loggers), and Tune's experiment state. Each surfaces in the driver as an
``OSError`` with ``errno.ENOSPC``, or inside another error (a Tune trial's error, a ``TuneError``)
whose text carries "No space left on device". Whatever it was, nothing already computed is lost:
every file the driver writes is replaced only by a complete copy (:mod:`rllib_sipo.archives.storage`),
finished policies are never touched again, and a Tune experiment that the full disk left damaged is
set aside on the rerun (:mod:`rllib_sipo.population.tune_state`). So the run ends with exit 1, "rerun
resumes" (see :mod:`rllib_sipo.cli`), and :func:`disk_full_message` in place of a traceback.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
from typing import Iterator, Optional, Tuple

from rllib_sipo.archives import storage

#: The text of ENOSPC (``os.strerror(errno.ENOSPC)``): how it reads inside a Ray or Tune error's message.
NO_SPACE = os.strerror(errno.ENOSPC)
_NAMED_PATH = re.compile(re.escape(NO_SPACE) + r": '([^']+)'")
_CHECKPOINT_DIR = re.compile(r"checkpoint_\d+")
#: What a rerun writes besides a checkpoint and an archive (Tune's state, results, the manifest), roughly.
MARGIN_BYTES = 16 * 1024 * 1024


def _chain(error: BaseException) -> Iterator[BaseException]:
    """``error`` and every error behind it (``__cause__``, ``__context__``, Ray's ``cause``), once each."""
    seen, stack = set(), [error]
    while stack:
        current = stack.pop()
        if current is None or id(current) in seen:
            continue
        seen.add(id(current))
        yield current
        stack.extend([current.__cause__, current.__context__, getattr(current, "cause", None)])


def disk_full_cause(error: BaseException) -> Optional[BaseException]:
    """The ENOSPC error in ``error``'s chain (an ``OSError`` with ``errno.ENOSPC`` first, else one whose
    text says "No space left on device"), or None when the disk was not full."""
    chain = list(_chain(error))
    for current in chain:
        if isinstance(current, OSError) and current.errno == errno.ENOSPC:
            return current
    for current in chain:
        if NO_SPACE in str(current):
            return current
    return None


def written_path(cause: BaseException, fallback: str) -> str:
    """The file the failed write was for: the ``OSError``'s file name, else the first path the error
    text names after "No space left on device", else ``fallback``."""
    if isinstance(cause, OSError) and cause.filename:
        return os.fsdecode(cause.filename)
    match = _NAMED_PATH.search(str(cause))
    return match.group(1) if match else fallback


def human_size(size: Optional[int]) -> str:
    """``size`` bytes as "12.3 MiB" (binary units, as ``df -h``)."""
    if size is None:
        return "an unknown amount"
    value = float(size)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if value < 1024 or unit == "TiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    raise AssertionError("unreachable")


def _existing_ancestor(path: str) -> Optional[str]:
    current = os.path.abspath(path)
    while not os.path.exists(current):
        parent = os.path.dirname(current)
        if parent == current:
            return None
        current = parent
    return current


def disk_usage(path: str) -> Optional[Tuple[int, int, int]]:
    """``shutil.disk_usage`` (total, used, free) of the filesystem holding ``path`` (its nearest existing
    ancestor), or None for remote storage and paths that cannot be asked."""
    if storage.is_uri(path):
        return None
    ancestor = _existing_ancestor(path)
    try:
        return shutil.disk_usage(ancestor) if ancestor else None
    except OSError:
        return None


def _tree_size(directory: str) -> int:
    total = 0
    for parent, _, names in os.walk(directory):
        for name in names:
            try:
                total += os.lstat(os.path.join(parent, name)).st_size
            except OSError:
                pass
    return total


def space_needed(run_dir: str) -> Tuple[int, str]:
    """Roughly how much free space the rerun needs, and how that was reckoned, from the run directory:
    two of its newest checkpoint (Tune writes the next one before it deletes the oldest it keeps), its
    largest archive (the next policy's archive is about as large) and :data:`MARGIN_BYTES`."""
    checkpoint, archive = 0, 0
    if not storage.is_uri(run_dir) and os.path.isdir(run_dir):
        newest = None
        for parent, names, files in os.walk(run_dir):
            for name in names:
                if _CHECKPOINT_DIR.fullmatch(name):
                    path = os.path.join(parent, name)
                    moment = os.path.getmtime(path)
                    if newest is None or moment > newest[0]:
                        newest = (moment, path)
            for name in files:
                if name.endswith(".parquet"):
                    archive = max(archive, os.path.getsize(os.path.join(parent, name)))
        if newest is not None:
            checkpoint = _tree_size(newest[1])
    needed = 2 * checkpoint + archive + MARGIN_BYTES
    reckoning = (
        f"two checkpoints the size of the newest one, {human_size(checkpoint)} each; an archive the size of the "
        f"largest one, {human_size(archive)}; {human_size(MARGIN_BYTES)} for Tune's state, results and the manifest"
    )
    return needed, reckoning


def disk_full_message(cause: BaseException, run_dir: str) -> str:
    """One paragraph for a run that hit a full disk: the path, the free space on its filesystem, roughly
    how much the rerun needs, why nothing is lost, and the fix (free space, rerun the same command)."""
    path = written_path(cause, run_dir)
    usage = disk_usage(path)
    free = (
        f"the filesystem holding it has {human_size(usage.free)} free of {human_size(usage.total)}"
        if usage is not None
        else "its storage does not say how much space is free"
    )
    needed, reckoning = space_needed(run_dir)
    return (
        f"No space left on device while writing {path} ({type(cause).__name__}: {str(cause).strip()[:300]}); "
        f"{free}. Resuming needs roughly {human_size(needed)} free ({reckoning}). Nothing already computed is "
        f"lost: population.json in {run_dir} is replaced only by complete copies, so the one on disk is the last "
        "complete save; finished policies and their archives are untouched; a Tune experiment the full disk "
        "damaged is moved aside on the rerun and its policy restarts from its latest intact checkpoint. "
        f"Fix: free at least {human_size(needed)} on that filesystem (or move the run directory to one with "
        "space) and rerun the same command: it resumes."
    )
