"""Atomic writes: a reader sees the old or the new file, never half of one, whenever the writer dies.

Seen failing: writing ``path`` directly in ``_write_local_atomic`` (``open(path, "wb")``) makes the
SIGKILL test find truncated files; ``os.replace`` instead of ``os.link`` for ``overwrite=False``
makes the no-overwrite test replace the file.
"""

import os
import signal
import subprocess
import sys
import time

import pyarrow.fs as pafs
import pytest

from rllib_sipo.archives import storage

PAYLOAD = 4 * 1024 * 1024

WRITER = """
import sys
from rllib_sipo.archives import storage
path, size = sys.argv[1], int(sys.argv[2])
print("ready", flush=True)
for i in range(10**9):
    storage.write_bytes_atomic(path, bytes([i % 251]) * size)
"""


def test_killed_writers_leave_whole_files(tmp_path):
    path = str(tmp_path / "run" / "population.json")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.getcwd(), os.environ.get("PYTHONPATH", "")]))
    for kill in range(5):
        process = subprocess.Popen(
            [sys.executable, "-c", WRITER, path, str(PAYLOAD)], stdout=subprocess.PIPE, env=env, text=True
        )
        assert process.stdout.readline().strip() == "ready"
        time.sleep(0.3 + 0.17 * kill)
        process.send_signal(signal.SIGKILL)
        process.wait()
        with open(path, "rb") as handle:
            data = handle.read()
        assert len(data) == PAYLOAD and data == data[:1] * PAYLOAD, f"kill {kill}: a half-written file"


def test_temp_names_are_recognised():
    name = os.path.basename(storage.temp_name("/run/population.json"))
    assert storage.is_temp_name(name) and name.startswith("population.json.tmp-")
    assert not storage.is_temp_name("population.json") and not storage.is_temp_name("notes.tmp-draft")


def test_overwrite_false_never_replaces(tmp_path):
    for path in (str(tmp_path / "a.bin"), f"file://{tmp_path}/b.bin"):
        storage.write_bytes_atomic(path, b"first", overwrite=False)
        with pytest.raises(FileExistsError, match="already exists"):
            storage.write_bytes_atomic(path, b"second", overwrite=False)
        storage.write_bytes_atomic(path, b"third")
        assert storage.read_text(path) == "third"
    assert sorted(os.listdir(tmp_path)) == ["a.bin", "b.bin"]  # no temp file left behind


def test_other_pyarrow_filesystems_write_a_temp_name_then_move(tmp_path):
    filesystem = pafs.SubTreeFileSystem(str(tmp_path), pafs.LocalFileSystem())
    storage.write_bytes_atomic_on(filesystem, "deep/dir/report.md", b"# report\n")
    storage.write_bytes_atomic_on(filesystem, "deep/dir/report.md", b"# report 2\n")
    with pytest.raises(FileExistsError):
        storage.write_bytes_atomic_on(filesystem, "deep/dir/report.md", b"x", overwrite=False)
    assert (tmp_path / "deep" / "dir" / "report.md").read_bytes() == b"# report 2\n"
    assert os.listdir(tmp_path / "deep" / "dir") == ["report.md"]
