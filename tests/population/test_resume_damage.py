"""What a rerun of `rllib-sipo train` does with a finished policy whose files were deleted (issue 27, 9).

Seen failing before: a finished policy whose final checkpoint directory was deleted was skipped without
a word (only `evaluate` noticed, later), and a missing archive exited 1, which the README defines as
"rerun resumes", though no rerun can bring it back.
"""

import json
import os
import shutil

import pytest

from rllib_sipo import cli
from rllib_sipo.population import manifest as M
from tests.test_cli import load_manifest, run_cli, write_experiment


@pytest.mark.slow
def test_a_deleted_checkpoint_is_reported_and_a_deleted_archive_exits_2(tmp_path):
    path = write_experiment(tmp_path, name="damage", stop=400, num_policies=1, checkpoint_frequency=1)
    run_dir = str(tmp_path / "out" / "damage")
    args = ("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    first = run_cli(*args)
    assert first.returncode == 0, first.stdout[-3000:] + first.stderr[-3000:]
    record = load_manifest(run_dir)[M.POLICIES][0]
    checkpoint = os.path.join(run_dir, record[M.CHECKPOINT_PATH])

    # The final checkpoint's metadata gone: reported with the path, what is missing and the fix.
    os.remove(os.path.join(checkpoint, "rllib_checkpoint.json"))
    rerun = run_cli(*args)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert f"policy 1 is finished in {run_dir}" in rerun.stderr
    assert f"{checkpoint} has no rllib_checkpoint.json" in rerun.stderr, rerun.stderr[-3000:]

    # The whole checkpoint directory gone: the same report, the archive still intact, nothing retrained.
    shutil.rmtree(checkpoint)
    rerun = run_cli(*args)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert f"its final checkpoint {checkpoint} does not exist" in rerun.stderr, rerun.stderr[-3000:]
    assert "Its archive is intact, so the policies after it still train against it" in rerun.stderr
    assert "Fix: restore the checkpoint directory" in rerun.stderr and "in a new run directory" in rerun.stderr
    after = load_manifest(run_dir)[M.POLICIES][0]
    assert {k: after[k] for k in (M.STATUS, M.ARCHIVE_CHECKSUM, M.EVENTS)} == {
        k: record[k] for k in (M.STATUS, M.ARCHIVE_CHECKSUM, M.EVENTS)
    }

    # The archive gone: no rerun can bring it back, so exit 2 (bad input), not 1 ("rerun resumes").
    os.remove(os.path.join(run_dir, record[M.ARCHIVE_PATH]))
    before = json.dumps(load_manifest(run_dir)[M.POLICIES])
    rerun = run_cli(*args)
    assert rerun.returncode == cli.EXIT_BAD_INPUT, rerun.stderr[-3000:]
    assert "rllib-sipo: error: Policy 1 is finished" in rerun.stderr and "is missing" in rerun.stderr
    assert json.dumps(load_manifest(run_dir)[M.POLICIES]) == before


def test_help_says_which_exit_code_a_rerun_cannot_fix():
    result = run_cli("train", "file", "--help")
    assert result.returncode == 0
    text = " ".join(result.stdout.split())
    assert "2 bad input (refused before Ray starts, nothing written) or a damaged run directory that no rerun" in text
    assert "1 training failed (rerun resumes)" in text
