"""Tune's experiment state, checked as a file the driver can trust before it resumes a policy's trial.

``Tuner.restore`` resumes a policy's trial from the newest ``experiment_state-<session>.json`` of its
Tune experiment directory (``policy_<i>/``) and from ``tuner.pkl`` beside it. Tune writes that JSON
into its driver's staging directory and copies it to the run directory from a background thread, not
atomically, so a disk that fills up (ENOSPC) or a kill during the copy leaves it cut short. Ray 2.61
then logs "Failed to restore the run state", starts a trial whose config is ``{}`` (PENDING, no actor)
and waits forever: the policy could never be resumed (issue 27, item 4).

So the driver reads these files first, **without running any code**: JSON is parsed, pickles are
scanned opcode by opcode with :mod:`pickletools` (never loaded), and each trial the state lists must
have a config. When something is damaged the driver sets the experiment directory aside (never deletes
it) and restarts the policy from the newest checkpoint under it that passes the same file-by-file check
(:func:`latest_intact_checkpoint`), or from scratch when there is none.
"""

from __future__ import annotations

import fnmatch
import json
import os
import pickletools
import re
from dataclasses import dataclass
from typing import List, Optional, Tuple

import pyarrow.fs as pafs

from rllib_sipo.archives import storage

#: Tune's file names (``TuneController.CKPT_FILE_TMPL``, ``Tuner``'s pickle), fixed in Ray 2.61.
EXPERIMENT_STATE_PATTERN = "experiment_state-*.json"
TUNER_FILE = "tuner.pkl"
RLLIB_CHECKPOINT_FILE = "rllib_checkpoint.json"
_CHECKPOINT_NAME = re.compile(r"checkpoint_(\d+)")


def _read_bytes(path: str) -> bytes:
    filesystem, inner = storage.filesystem_and_path(path)
    with filesystem.open_input_stream(inner) as stream:
        return stream.read()


def pickle_problem(path: str) -> Optional[str]:
    """Why the pickle file ``path`` is not whole (empty, cut short, not a pickle), or None.

    :func:`pickletools.genops` walks the opcodes up to ``STOP`` without building any object, so this
    runs none of the code a pickle may name (a checkpoint is code, see docs/reliability.md).
    """
    try:
        data = _read_bytes(path)
    except OSError as error:
        return f"{path} cannot be read ({error})"
    if not data:
        return f"{path} is empty"
    try:
        for _ in pickletools.genops(data):
            pass
    except Exception as error:  # pickletools raises ValueError, but a garbled file can raise others
        return f"{path} is not a complete pickle ({type(error).__name__}: {error})"
    return None


def json_problem(path: str) -> Optional[str]:
    """Why ``path`` is not a whole JSON file, or None."""
    try:
        json.loads(_read_bytes(path).decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as error:
        return f"{path} is not valid JSON ({type(error).__name__}: {error})"
    return None


def _entries(directory: str, recursive: bool = False) -> List[pafs.FileInfo]:
    filesystem, inner = storage.filesystem_and_path(directory)
    if filesystem.get_file_info(inner).type != pafs.FileType.Directory:
        return []
    return filesystem.get_file_info(pafs.FileSelector(inner, recursive=recursive))


def newest_experiment_state(experiment_path: str) -> Optional[str]:
    """The experiment state file ``Tuner.restore`` would read: the greatest name matching
    ``experiment_state-*.json`` (as Tune's ``_find_newest_experiment_checkpoint``), or None."""
    names = [i.base_name for i in _entries(experiment_path) if i.type == pafs.FileType.File]
    matching = fnmatch.filter(names, EXPERIMENT_STATE_PATTERN)
    return storage.join(experiment_path, max(matching)) if matching else None


def experiment_state_problem(experiment_path: str) -> Optional[str]:
    """What keeps ``Tuner.restore(experiment_path)`` from restoring its trials, read without running code,
    or None when the newest experiment state, its trials and ``tuner.pkl`` are all whole.

    Checked: the newest ``experiment_state-*.json`` parses as JSON; it lists at least one trial; every
    trial's state parses and holds a non-empty ``config`` (the ``{}`` that a damaged state leaves is
    what made Tune wait forever); ``tuner.pkl`` is a complete pickle.
    """
    state_path = newest_experiment_state(experiment_path)
    if state_path is None:
        return f"{experiment_path} has no {EXPERIMENT_STATE_PATTERN} (Tune's record of its trials)"
    try:
        state = json.loads(_read_bytes(state_path).decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as error:
        return f"{state_path} is not valid JSON, it was cut short ({type(error).__name__}: {error})"
    trials = state.get("trial_data") if isinstance(state, dict) else None
    if not isinstance(trials, list) or not trials:
        return f"{state_path} lists no trial (its 'trial_data' is {trials!r})"
    for number, entry in enumerate(trials):
        try:
            trial = json.loads(entry[0])
        except (TypeError, IndexError, KeyError, ValueError) as error:
            return f"{state_path}: trial {number}'s state is not valid JSON ({type(error).__name__}: {error})"
        if not isinstance(trial, dict) or not isinstance(trial.get("config"), dict) or not trial["config"]:
            return f"{state_path}: trial {number} has no config (Tune would wait forever for it)"
    return pickle_problem(storage.join(experiment_path, TUNER_FILE))


@dataclass
class RestoredCheckpoint:
    """The checkpoint ``Tuner.restore`` would load: its ``checkpoint_<n>`` name and where it lies under the
    experiment directory (None: gone, e.g. removed by ``num_to_keep`` before Tune's state was saved again)."""

    name: str
    path: Optional[str]


def restored_checkpoint(experiment_path: str) -> Optional[RestoredCheckpoint]:
    """The checkpoint ``Tuner.restore(experiment_path)`` resumes its trial from, read without running code,
    or None (no whole state, or no checkpoint registered yet).

    Tune keeps each trial's registered checkpoints in its ``checkpoint_manager``, a cloudpickle blob (hex)
    in the newest experiment state; :func:`pickletools.genops` lists the strings it holds without loading
    it, and the registered checkpoint with the greatest ``checkpoint_<n>`` is the latest. A checkpoint
    directory that exists but was never registered (the run was killed while writing it) is not one Tune
    would restore from. The directory is looked up under ``experiment_path`` by its name, so a run
    directory that was moved still finds it.
    """
    state_path = newest_experiment_state(experiment_path)
    if state_path is None:
        return None
    try:
        state = json.loads(_read_bytes(state_path).decode("utf-8"))
        blobs = [json.loads(entry[1])["checkpoint_manager"]["value"] for entry in state["trial_data"]]
        names = set()
        for blob in blobs:
            for _, arg, _ in pickletools.genops(bytes.fromhex(blob)):
                if isinstance(arg, str) and _CHECKPOINT_NAME.fullmatch(os.path.basename(arg.rstrip("/"))):
                    names.add(os.path.basename(arg.rstrip("/")))
    except Exception:  # noqa: BLE001 - a state this cannot read is experiment_state_problem's to report
        return None
    if not names:
        return None
    latest = max(names, key=lambda name: int(_CHECKPOINT_NAME.fullmatch(name).group(1)))
    path = next((path for path in checkpoints(experiment_path) if os.path.basename(path) == latest), None)
    return RestoredCheckpoint(latest, path)


def checkpoint_problem(path: str, run_dir: str) -> Optional[str]:
    """Why the RLlib checkpoint directory ``path`` is not whole, or None, read without running code.

    It must hold ``rllib_checkpoint.json``; every ``.json`` file under it must parse and every ``.pkl``
    file must be a complete pickle (RLlib 2.61 writes the algorithm's, learners' and modules' state and
    constructor arguments as pickles). A write cut short by a full disk leaves one of them truncated.
    No symlink under it may lead out of ``run_dir`` (the trust boundary of docs/reliability.md).
    """
    if not storage.is_dir(path):
        return f"{path} is not a directory"
    leaving = storage.symlinks_leaving(run_dir, path)
    if leaving:
        return f"{path} holds symlinks that lead out of the run directory {run_dir}: {leaving[:3]}"
    if not storage.exists(storage.join(path, RLLIB_CHECKPOINT_FILE)):
        return f"{path} has no {RLLIB_CHECKPOINT_FILE} (RLlib's checkpoint metadata)"
    files = [i for i in _entries(path, recursive=True) if i.type == pafs.FileType.File]
    for info in sorted(files, key=lambda i: i.path):
        full = _outer(path, info.path)
        if info.base_name.endswith(".json"):
            problem = json_problem(full)
        elif info.base_name.endswith(".pkl"):
            problem = pickle_problem(full)
        else:
            problem = None
        if problem:
            return problem
    return None


def _inner(path: str) -> str:
    return storage.filesystem_and_path(path)[1].rstrip("/")


def _outer(root: str, inner: str) -> str:
    """The full path (or URI) of ``inner``, a path inside ``root``'s filesystem."""
    return storage.join(root, os.path.relpath(inner, _inner(root)))


def checkpoints(experiment_path: str) -> List[str]:
    """Every ``checkpoint_<n>`` directory under ``experiment_path``, newest (greatest ``n``) first."""
    found = [
        (int(_CHECKPOINT_NAME.fullmatch(i.base_name).group(1)), i.path)
        for i in _entries(experiment_path, recursive=True)
        if i.type == pafs.FileType.Directory and _CHECKPOINT_NAME.fullmatch(i.base_name)
    ]
    return [_outer(experiment_path, inner) for _, inner in sorted(found, reverse=True)]


@dataclass
class IntactCheckpoint:
    """What :func:`latest_intact_checkpoint` found: the checkpoint (None: none is whole) and the newer
    ones it passed over, each with its problem."""

    path: Optional[str]
    skipped: List[Tuple[str, str]]


def latest_intact_checkpoint(experiment_path: str, run_dir: str) -> IntactCheckpoint:
    """The newest checkpoint under ``experiment_path`` that :func:`checkpoint_problem` finds whole."""
    skipped = []
    for path in checkpoints(experiment_path):
        problem = checkpoint_problem(path, run_dir)
        if problem is None:
            return IntactCheckpoint(path, skipped)
        skipped.append((path, problem))
    return IntactCheckpoint(None, skipped)
