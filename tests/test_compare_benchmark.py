"""benchmarks/compare.py --finished-only: finished populations are scored, the others listed, nothing trains."""

import json

from benchmarks import compare
from rllib_sipo.population import manifest as M


def _write_manifest(out, method, seed, statuses):
    run_dir = out / "navigation" / method / f"seed{seed}"
    run_dir.mkdir(parents=True)
    policies = [{M.STATUS: status} for status in statuses]
    (run_dir / M.MANIFEST_FILE).write_text(json.dumps({M.POLICIES: policies}))


def test_finished_policies_counts_finished_records_only(tmp_path):
    _write_manifest(tmp_path, "fix-l", 0, [M.STATUS_FINISHED, M.STATUS_FINISHED, M.STATUS_RUNNING])
    assert compare.finished_policies("fix-l", "navigation", 0, tmp_path) == 2
    assert compare.finished_policies("fix-l", "navigation", 1, tmp_path) == 0  # no run directory yet


def test_finished_only_trains_nothing_and_lists_the_unfinished(tmp_path, ray_session, capsys):
    _write_manifest(tmp_path, "fix-l", 0, [M.STATUS_FINISHED, M.STATUS_INTERRUPTED])
    compare.main(
        ["--tasks", "navigation", "--methods", "fix-l", "--seeds", "0", "1", "--finished-only", "--out", str(tmp_path)]
    )
    text = (tmp_path / "compare.md").read_text()
    assert "Not finished" in text
    assert "| navigation | fix-L | 0 | 1 of 4 |" in text and "| navigation | fix-L | 1 | 0 of 4 |" in text
    assert not (tmp_path / "navigation" / "fix-l" / "seed1").exists()  # nothing was started
    assert "distinct strategies" not in text  # no population was scored
