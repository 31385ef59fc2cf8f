"""docs/cluster.md's commands run as written: a Ray cluster started with ``ray start``, a population
and a concurrent sweep trained on it with ``--ray-address``, ``ray stop``.

``ray stop`` stops every Ray process it can see, other users' test sessions included, so the whole
page runs inside a private PID namespace (``unshare --pid --fork --mount-proc``, root only): there
it sees only this cluster, and the kernel ends whatever is left when the namespace's first process
exits. Training commands get the smaller budget of ``tests/test_readme.py``'s smoke runs (its
``--stop`` and batch sizes); the run directory moves from ``/tmp/sipo-cluster`` to a scratch
directory; before ``ray status``, the test waits until every started node has registered (the page
says to). Marked slow: a few minutes on 2 cores.

How it was seen to fail: with ``--max-concurrent 4`` dropped from the sweep command, the overlap
assertion failed (the populations trained one after another); with the worker node started
without ``env_runner_node``, the population command exited 2 (the placement check).
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from datetime import datetime
from pathlib import Path

import pytest

from rllib_sipo.population import manifest as M
from rllib_sipo.population import sweep
from tests.test_readme import smoke_version

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "cluster.md"
DOCS_RUN_DIR = "/tmp/sipo-cluster"
MARKER = "=== command "
TIMEOUT_S = 1500
#: What each command must print, by what it starts with.
EXPECTED = {
    "ray start --head": "Ray runtime started",
    "ray start --address": "Ray runtime started",
    "ray status": "env_runner_node",
    "rllib-sipo train file tuned_examples/navigation_quick.yaml": "SIPO population:",
    "rllib-sipo summary /tmp/sipo-cluster/navigation-quick": "SIPO population:",
    "rllib-sipo train file tuned_examples/navigation_sweep.yaml": "SIPO sweep:",
    "rllib-sipo summary /tmp/sipo-cluster/navigation-sweep": "SIPO sweep:",
    "ray stop": "Stopped",
}


def page_commands() -> list[str]:
    """The page's bash lines, as written (redirections and quotes intact), in order."""
    lines = []
    for block in re.finditer(r"```bash\n(.*?)```", PAGE.read_text(), re.S):
        lines += [line.strip() for line in block.group(1).replace("\\\n", " ").splitlines() if line.strip()]
    return lines


def script_line(command: str, run_dir: Path) -> str:
    """The shell line to run: ``rllib-sipo train`` at the smoke budget, the run directory moved."""
    if command.startswith("rllib-sipo train"):
        command = shlex.join(smoke_version(command))
    return command.replace(DOCS_RUN_DIR, str(run_dir))


def wait_for_nodes(count: int, address: str) -> str:
    return (
        f"for i in $(seq 60); do [ \"$(ray status --address {address} 2>/dev/null | grep -c ' node_')\" -ge {count} ] "
        "&& break; sleep 2; done"
    )


def can_unshare() -> bool:
    if not shutil.which("unshare"):
        return False
    return subprocess.run(["unshare", "--pid", "--fork", "--mount-proc", "true"], capture_output=True).returncode == 0


def test_expectations_name_every_command_of_the_page():
    commands = page_commands()
    assert commands and all(any(c.startswith(k) for k in EXPECTED) or "auth-token" in c for c in commands), commands


@pytest.mark.slow
@pytest.mark.skipif(not can_unshare(), reason="needs unshare --pid (root) so that `ray stop` sees only this cluster")
def test_cluster_page_runs_as_written(tmp_path):
    home, run_dir = tmp_path / "home", tmp_path / "runs"
    home.mkdir()
    (home / "tuned_examples").symlink_to(REPO / "tuned_examples")
    commands = page_commands()
    nodes = sum(c.startswith("ray start") for c in commands)
    address = re.search(r"--address (\S+)", next(c for c in commands if c.startswith("ray status"))).group(1)
    script = ["set -e"]
    for index, command in enumerate(commands):
        if command.startswith("ray status"):
            script.append(wait_for_nodes(nodes, address))
        script += [f"echo '{MARKER}{index}'", script_line(command, run_dir)]
    env = {
        **os.environ,
        "HOME": str(home),
        "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]),
        "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")])),
        "OMP_NUM_THREADS": "1",
    }
    result = subprocess.run(
        ["unshare", "--pid", "--fork", "--mount-proc", "bash", "-c", "\n".join(script)],
        cwd=home,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,  # each command's log lines stay under its marker
        text=True,
        timeout=TIMEOUT_S,
    )
    assert result.returncode == 0, result.stdout[-6000:]
    sections = re.split(rf"{MARKER}(\d+)\n", result.stdout)
    printed = {int(sections[i]): sections[i + 1] for i in range(1, len(sections), 2)}
    assert sorted(printed) == list(range(len(commands)))
    for index, command in enumerate(commands):
        expected = next((text for start, text in EXPECTED.items() if command.startswith(start)), None)
        if expected:
            assert expected in printed[index], (command, printed[index][-3000:])
    # The sweep's four populations trained at once: each first policy started before any had finished.
    sweep_dir = run_dir / "navigation-sweep"
    starts, ends = [], []
    for sample in json.loads((sweep_dir / sweep.SWEEP_MANIFEST_FILE).read_text())[sweep.SAMPLES]:
        record = json.loads((sweep_dir / sample[sweep.SAMPLE_DIR] / M.MANIFEST_FILE).read_text())[M.POLICIES][0]
        times = {e[M.EVENT_NAME]: datetime.strptime(e[M.EVENT_TIME], "%Y-%m-%dT%H:%M:%S%z") for e in record[M.EVENTS]}
        starts.append(times[M.EVENT_STARTED])
        ends.append(times[M.EVENT_FINISHED])
    assert len(starts) == 4 and max(starts) < min(ends), (starts, ends)
