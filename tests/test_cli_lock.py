"""A second ``rllib-sipo train`` on a run directory in use exits 3 at once (issue 27, 9b).

Seen before: the lock was checked only after the CLI imported Ray, RLlib and torch (about 6 s, 33 s
under load) and ran the population checks; now the run directory's lock is asked about as soon as the
experiment file names it, before those imports.
"""

import os
import subprocess
import sys
import time

from rllib_sipo.archives.lock import RunDirectoryLock
from tests.test_cli import REPO, write_experiment


def imported_packages(stderr):
    """The top-level packages ``python -X importtime`` reports as imported."""
    return {
        line.split("|")[-1].strip().split(".")[0] for line in stderr.splitlines() if line.startswith("import time:")
    }


def test_a_second_driver_on_a_held_run_directory_exits_3_before_importing_ray_or_torch(tmp_path):
    path = write_experiment(tmp_path, name="held")
    run_dir = tmp_path / "out" / "held"
    command = [sys.executable, "-X", "importtime", "-m", "rllib_sipo", "train", "file", path]
    with RunDirectoryLock(str(run_dir), purpose="a test's own holder"):
        before = sorted(os.listdir(run_dir))
        started = time.time()
        result = subprocess.run(
            [*command, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=120,
        )
        elapsed = time.time() - started
        assert sorted(os.listdir(run_dir)) == before  # the refused driver wrote nothing
    messages = [line for line in result.stderr.splitlines() if not line.startswith("import time:")]
    assert result.returncode == 3, messages
    assert "is in use by a test's own holder started" in result.stderr
    assert f"by pid {os.getpid()} on host" in result.stderr and "Fix: wait for that run to finish" in result.stderr
    assert elapsed < 15, elapsed
    imported = imported_packages(result.stderr)
    assert "rllib_sipo" in imported and not imported & {"ray", "torch"}, sorted(imported & {"ray", "torch"})
    assert "Started a local Ray instance" not in result.stderr
