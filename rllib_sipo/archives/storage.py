"""Run-directory file operations that work on local paths and on any pyarrow filesystem URI.

The population driver keeps its manifest, archives and Tune experiments under one run directory.
On a cluster that directory is shared storage (``s3://``, ``gs://``, NFS), so every file operation
here goes through :mod:`pyarrow.fs`; local paths (what tests use) take the same code path, with
one addition: manifests are replaced atomically (temp file + ``os.replace``), so a killed process
never leaves a half-written manifest. Object stores make single ``PUT``s atomic by themselves.
"""

from __future__ import annotations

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


def write_text_atomic(path: str, text: str) -> None:
    """Writes ``text`` so that readers see either the old or the new content, never a mix."""
    if not is_uri(path):
        path = os.path.abspath(path)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        tmp = f"{path}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        with open(tmp, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        return
    filesystem, inner = filesystem_and_path(path)
    with filesystem.open_output_stream(inner) as stream:
        stream.write(text.encode("utf-8"))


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
