"""Run-directory file operations that work on local paths and on any pyarrow filesystem URI.

The population driver keeps its manifest, archives and Tune experiments under one run directory.
On a cluster that directory is shared storage (``s3://``, ``gs://``, NFS), so every file operation
here goes through :mod:`pyarrow.fs`; local paths (what tests use) take the same code path.

Every file a run directory holds is written with :func:`write_bytes_atomic` (manifests, archives,
reports, plots, tables): readers see the old content or the new one, never half a file, whatever
moment the writer is killed at. Local disks (and ``file://`` URIs) get a temp file in the same
directory, ``fsync``, then an atomic rename (``os.replace``, or ``os.link`` when an existing file must
not be replaced) and an ``fsync`` of the directory, so the rename survives a power cut too. Object
stores (S3, GCS, Azure) publish an object only when its upload completes, so one upload is atomic by
itself; other pyarrow filesystems get a temp name and a ``move``.
"""

from __future__ import annotations

import errno
import os
import posixpath
import re
import sys
import uuid
from collections.abc import Mapping
from typing import Any, Tuple

import numpy as np
import pyarrow.fs as pafs


def is_uri(path: str) -> bool:
    """Whether ``path`` names a remote filesystem (``scheme://...``) rather than a local path."""
    return "://" in str(path)


def normalize(path: str) -> str:
    """Absolute local path (Tune needs one) or the URI unchanged."""
    path = str(path)
    return path if is_uri(path) else os.path.abspath(os.path.expanduser(path))


def join(base: str, *parts: str) -> str:
    """``base/part/...`` for local paths and URIs alike."""
    return os.path.join(base, *parts) if not is_uri(base) else posixpath.join(base, *parts)


class OutsideRunDirectory(ValueError):
    """A path named by a run directory's files (a manifest's ``checkpoint_path``, ``archive_path``, ...)
    that does not lie inside that run directory (see :func:`inside`)."""


#: The rule :func:`inside` enforces, quoted in its messages and in docs/reliability.md.
INSIDE_RULE = (
    "every path a run directory's manifest names must lie inside that run directory once resolved "
    "(symlinks followed), because rllib-sipo opens its archives and unpickles its checkpoints, and an "
    "RLlib checkpoint is a pickle: loading one runs the code it holds"
)


def inside(run_dir: str, relative: str, *, what: str = "path", source: str = "") -> str:
    """``run_dir/relative``, refused with :class:`OutsideRunDirectory` unless it lies inside ``run_dir``.

    The trust boundary of a run directory: a manifest someone sends you must not be able to aim a read
    (an archive) or an unpickle (a checkpoint) anywhere else on disk. Local paths (and ``file://`` URIs)
    are resolved with ``os.path.realpath`` on both sides, so ``..`` components, absolute paths and symlinks
    that lead out are all refused; an absolute path that resolves inside is accepted. Remote stores
    (``s3://``, ``gs://``, ...) have no symlinks: ``relative`` must be a relative path whose ``..``
    components stay inside. ``what`` names the path in the message (e.g. "policy 2's checkpoint_path"),
    ``source`` the file that named it.
    """
    named = f"{what}={relative!r}" + (f" (in {source})" if source else "")
    if not isinstance(relative, str) or not relative:
        raise OutsideRunDirectory(
            f"{named} is invalid: it must be a non-empty path relative to the run directory "
            f"{run_dir}. Fix: restore the manifest the driver wrote, or use a new run directory."
        )
    local_root = _local_path(run_dir)
    if is_uri(relative):
        resolved, ok = relative, False
    elif local_root is not None:
        root = os.path.realpath(local_root)
        resolved = os.path.realpath(os.path.join(root, relative))
        ok = os.path.commonpath([root, resolved]) == root
    else:  # a remote store: compared as strings, so no filesystem (and no network) is needed
        root = str(run_dir).rstrip("/")
        resolved = posixpath.normpath(posixpath.join(root.split("://", 1)[1], relative))
        resolved = f"{root.split('://', 1)[0]}://{resolved}"
        ok = not posixpath.isabs(relative) and (resolved == root or resolved.startswith(root + "/"))
    if not ok:
        raise OutsideRunDirectory(
            f"{named} resolves to {resolved}, outside the run directory {run_dir}: {INSIDE_RULE}. "
            "Nothing was opened. Fix: if you trust whoever wrote this run directory, copy that file or directory "
            "into it and record its path relative to the run directory; otherwise do not use this run directory."
        )
    return join(run_dir, relative)


def _local_path(path: str):
    """The local path of a local path or ``file://`` URI; None for remote stores."""
    if not is_uri(path):
        return os.path.abspath(os.path.expanduser(str(path)))
    if str(path).startswith("file://"):
        return filesystem_and_path(path)[1]
    return None


def symlinks_leaving(run_dir: str, directory: str) -> list:
    """The entries under the local ``directory`` (walked without following links) whose symlink
    resolves outside ``run_dir``: what a loader handed ``directory`` could reach beyond it."""
    root, top = _local_path(run_dir), _local_path(directory)
    if root is None or top is None:
        return []
    root = os.path.realpath(root)
    leaving = []
    for parent, names, files in os.walk(top, followlinks=False):
        for name in names + files:
            path = os.path.join(parent, name)
            if os.path.islink(path) and os.path.commonpath([root, os.path.realpath(path)]) != root:
                leaving.append(path)
    return sorted(leaving)


def filesystem_and_path(path: str) -> Tuple[pafs.FileSystem, str]:
    """The pyarrow filesystem of ``path`` and the path inside it."""
    if is_uri(path):
        return pafs.FileSystem.from_uri(path)
    return pafs.LocalFileSystem(), os.path.abspath(path)


def exists(path: str) -> bool:
    filesystem, inner = filesystem_and_path(path)
    return filesystem.get_file_info(inner).type != pafs.FileType.NotFound


def is_dir(path: str) -> bool:
    filesystem, inner = filesystem_and_path(path)
    return filesystem.get_file_info(inner).type == pafs.FileType.Directory


def makedirs(path: str) -> None:
    filesystem, inner = filesystem_and_path(path)
    filesystem.create_dir(inner, recursive=True)


def read_text(path: str) -> str:
    filesystem, inner = filesystem_and_path(path)
    with filesystem.open_input_stream(inner) as stream:
        return stream.read().decode("utf-8")


#: pyarrow filesystems whose uploads appear whole or not at all (``FileSystem.type_name``).
ATOMIC_UPLOAD_FILESYSTEMS = ("s3", "gcs", "abfs")
TEMP_INFIX = ".tmp-"


_TEMP_NAME = re.compile(r".+" + re.escape(TEMP_INFIX) + r"\d+-[0-9a-f]{8}")


def is_temp_name(name: str) -> bool:
    """Whether a file name is one :func:`temp_name` makes (a write that never reached its rename)."""
    return _TEMP_NAME.fullmatch(name) is not None


def temp_name(path: str) -> str:
    """A unique sibling of ``path`` for writing before the atomic rename (``<path>.tmp-<pid>-<hex>``)."""
    return f"{path}{TEMP_INFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}"


def _fsync_directory(directory: str) -> None:
    """Makes a rename in ``directory`` durable (POSIX; a no-op where directories cannot be opened)."""
    try:
        descriptor = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def _write_local_atomic(path: str, data: bytes, overwrite: bool) -> None:
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = temp_name(path)
    try:
        try:
            with open(tmp, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
        except OSError as error:
            if error.errno == errno.ENOSPC:  # a full disk: say which file (a failed write() names none)
                raise OSError(error.errno, error.strerror, path) from error
            raise
        if overwrite:
            os.replace(tmp, path)
        else:
            # link() fails if ``path`` exists: no check-then-write race with another writer.
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise
            except OSError:  # a filesystem without hard links (some network / FUSE mounts)
                if os.path.lexists(path):
                    raise FileExistsError(path) from None
                os.replace(tmp, path)
    finally:
        if os.path.lexists(tmp):
            os.remove(tmp)
    _fsync_directory(os.path.dirname(path))


def write_bytes_atomic(path: str, data: bytes, *, overwrite: bool = True) -> None:
    """Writes ``data`` to ``path`` so that readers see either the old or the new content, never a mix.

    ``overwrite=False`` raises ``FileExistsError`` instead of replacing an existing file (atomically
    on local disks). See the module docstring for how each kind of storage gets there.
    """
    filesystem, inner = filesystem_and_path(path)
    if isinstance(filesystem, pafs.LocalFileSystem):
        try:
            _write_local_atomic(inner, data, overwrite)
        except FileExistsError:
            raise FileExistsError(f"{path!r} already exists and is not replaced.") from None
        return
    write_bytes_atomic_on(filesystem, inner, data, overwrite=overwrite, name=path)


def write_bytes_atomic_on(
    filesystem: pafs.FileSystem, inner: str, data: bytes, *, overwrite: bool = True, name: str = ""
) -> None:
    """:func:`write_bytes_atomic` on a non-local pyarrow filesystem (``inner``: the path inside it)."""
    if not overwrite and filesystem.get_file_info(inner).type != pafs.FileType.NotFound:
        raise FileExistsError(f"{name or inner!r} already exists and is not replaced.")
    parent = posixpath.dirname(inner)
    if parent:
        filesystem.create_dir(parent, recursive=True)
    if filesystem.type_name in ATOMIC_UPLOAD_FILESYSTEMS:
        with filesystem.open_output_stream(inner) as stream:
            stream.write(data)
        return
    tmp = temp_name(inner)
    try:
        with filesystem.open_output_stream(tmp) as stream:
            stream.write(data)
        filesystem.move(tmp, inner)
    finally:
        if filesystem.get_file_info(tmp).type != pafs.FileType.NotFound:
            filesystem.delete_file(tmp)


def write_text_atomic(path: str, text: str) -> None:
    """:func:`write_bytes_atomic` for UTF-8 text (manifests, tables, reports)."""
    write_bytes_atomic(path, text.encode("utf-8"))


def move(source: str, destination: str) -> None:
    """Renames ``source`` to ``destination`` (both on the same filesystem)."""
    filesystem, inner_source = filesystem_and_path(source)
    _, inner_destination = filesystem_and_path(destination)
    filesystem.move(inner_source, inner_destination)


def free_name(path: str) -> str:
    """``path`` if nothing is there, else ``path.1``, ``path.2``, ... (for setting work aside)."""
    candidate, number = path, 0
    while exists(candidate):
        number += 1
        candidate = f"{path}.{number}"
    return candidate


_ADDRESS = re.compile(r" at 0x[0-9a-fA-F]+")


def _is_tune_domain(value: Any) -> bool:
    """A Tune search space (``tune.choice`` & co.)? Checked without importing Ray: when
    ``ray.tune`` is not loaded, nothing can be one."""
    sample = sys.modules.get("ray.tune.search.sample")
    return sample is not None and isinstance(value, sample.Domain)


def jsonable(value: Any) -> Any:
    """A JSON-safe, stable rendering of a config value, for every JSON file this package writes
    (manifests, archive metadata, reports) and for comparing configs across a resume."""
    if _is_tune_domain(value):
        return {"domain": type(value).__name__, **jsonable(vars(value))}
    if value is None or isinstance(value, (bool, str, int, float)):
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, set)):
        return [jsonable(v) for v in value]
    if isinstance(value, type) or callable(value):
        return f"{getattr(value, '__module__', '?')}.{getattr(value, '__qualname__', repr(value))}"
    return _ADDRESS.sub("", repr(value))
