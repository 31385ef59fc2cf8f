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


def test_an_unknown_record_name_is_refused_before_anything_runs(tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit):
        compare.main(["--tasks", "navigation", "--methods", "ppo", "--record", "compare_nav", "--out", str(tmp_path)])
    assert "--record 'compare_nav'" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_a_smoke_run_records_its_rows_for_the_results_page(tmp_path, ray_session, monkeypatch):
    """--record keeps every seed's row and the provenance, and renders them as the page includes them."""
    from benchmarks import results_record as R

    monkeypatch.setattr(R, "DATA_DIR", tmp_path / "data")
    monkeypatch.setattr(R, "PAGES_DIR", tmp_path / "pages")
    (tmp_path / "pages").mkdir()
    argv = ["--tasks", "navigation", "--methods", "ppo", "--seeds", "0", "--policies", "2", "--steps", "400"]
    argv += ["--batch", "200", "--out", str(tmp_path / "runs"), "--record", "compare_navigation"]
    compare.main(argv)
    rows, record = R.read_record("compare_navigation")
    assert [(r["method"], r["seed"], r["policies"]) for r in rows] == [("repeated PPO (alpha = 0)", 0, 2)]
    assert record["command"] == "python benchmarks/compare.py " + " ".join(argv)
    assert record["populations_trained_by_earlier_calls"] == 0
    page = R.generated_path("compare_navigation").read_text()
    assert page == R.generated_text("compare_navigation") and "| navigation | repeated PPO (alpha = 0) | 1 |" in page
    compare.main(argv)  # the same command again: the finished population is scored, not trained
    rows_again, record = R.read_record("compare_navigation")
    assert record["populations_trained_by_earlier_calls"] == 1 and rows_again[0]["policies_trained_here"] == 0
    assert rows_again[0]["strategies"] == rows[0]["strategies"]
