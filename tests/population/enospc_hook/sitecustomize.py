"""A full disk for one write of ``population.json`` (or another file), in a child process of the disk-full tests.

Python imports ``sitecustomize`` at start-up when this directory is on ``PYTHONPATH``. With
``SIPO_TEST_MANIFEST_ENOSPC_AT=N`` set, the N-th temp file the package opens for an atomic write of the
manifest (:func:`rllib_sipo.archives.storage.write_bytes_atomic`) takes half of the bytes and then fails
with ``OSError(ENOSPC)``, as a write does on a disk that fills up part-way. ``SIPO_TEST_ENOSPC_FILE``
names another file than ``population.json`` (e.g. a sweep's ``sweep.json``). Everything else, the
atomic-write code included, runs unchanged; without the variable this file does nothing.
"""

import builtins
import errno
import os

_AT = int(os.environ.get("SIPO_TEST_MANIFEST_ENOSPC_AT") or 0)
_MANIFEST_TEMP = (os.environ.get("SIPO_TEST_ENOSPC_FILE") or "population.json") + ".tmp-"


class _DiskFills:
    """A binary file whose first write stores half of its bytes and then fails as a full disk does."""

    def __init__(self, handle):
        self._handle = handle

    def write(self, data):
        self._handle.write(data[: len(data) // 2])
        self._handle.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __getattr__(self, name):
        return getattr(self._handle, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._handle.close()


def _install() -> None:
    from rllib_sipo.archives import storage

    opened = {"count": 0}

    def open_filling_up(file, mode="r", *args, **kwargs):
        handle = builtins.open(file, mode, *args, **kwargs)
        if "w" in mode and os.path.basename(str(file)).startswith(_MANIFEST_TEMP):
            opened["count"] += 1
            if opened["count"] == _AT:
                return _DiskFills(handle)
        return handle

    storage.open = open_filling_up  # the module's `open` only: the name its atomic writes look up


if _AT:
    _install()
