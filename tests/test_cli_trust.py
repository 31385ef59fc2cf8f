"""A run directory cannot aim the CLI outside itself (issue 27, items 1 and 2).

Each test crafts a run directory by hand (a manifest, at most an archive or a checkpoint directory: no
training) the way an attacker would send one, and runs the command a user would type on it, in this
process. Seen failing before the trust boundary: ``evaluate`` unpickled the outside
``class_and_ctor_args.pkl`` (the marker file appeared and the command died with a raw ``TypeError``),
``calibrate`` read ``../outside/stolen.parquet`` and exited 0, and ``train`` started Ray before it opened
``/etc/hostname`` as an archive; no warning named another user's run directory.
"""

import json
import os
import pickle
import sys

import pytest

from rllib_sipo import cli
from rllib_sipo.population import manifest as M
from tests.archives.test_archive import _write as write_test_archive
from tests.test_cli import write_experiment
from tests.tiny import TINY

CTOR_FILE = "class_and_ctor_args.pkl"


class _WritesMarker:
    """Unpickling this runs ``open(marker, "w")``: what a hostile checkpoint could do instead."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('pickle code ran')",))


def hostile_checkpoint(directory, marker):
    os.makedirs(directory, exist_ok=True)
    with open(os.path.join(directory, CTOR_FILE), "wb") as handle:
        pickle.dump(_WritesMarker(marker), handle)
    return str(directory)


def crafted_run(run_dir, *records, config=None):
    """A run directory holding only a manifest with ``records`` (finished policies unless they say)."""
    os.makedirs(run_dir, exist_ok=True)
    data = {
        M.FORMAT_VERSION_KEY: M.FORMAT_VERSION,
        M.KIND_KEY: M.KIND,
        M.NUM_POLICIES: len(records),
        M.CONFIG: dict(config or TINY),
        M.POLICIES: [{M.POLICY: i, M.STATUS: M.STATUS_FINISHED, **r} for i, r in enumerate(records, 1)],
    }
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "w") as handle:
        json.dump(data, handle)
    return str(run_dir)


def assert_refused(capsys, code, named, run_dir):
    err = capsys.readouterr().err
    assert code == cli.EXIT_BAD_INPUT, err
    assert named in err and f"outside the run directory {run_dir}" in err, err
    assert "must lie inside that run directory" in err and "Fix:" in err and "Traceback" not in err
    return err


@pytest.mark.parametrize("form", ["absolute", "dotdot"])
def test_evaluate_refuses_an_outside_checkpoint_and_never_unpickles_it(tmp_path, capsys, form):
    marker = tmp_path / "marker"
    outside = hostile_checkpoint(tmp_path / "outside" / "checkpoint_000001", marker)
    run_dir = str(tmp_path / "run")
    relative = outside if form == "absolute" else "../outside/checkpoint_000001"
    crafted_run(run_dir, {M.CHECKPOINT_PATH: relative})
    code = cli.main(["evaluate", run_dir, "--episodes", "1", "--no-plots"])
    assert_refused(capsys, code, f"checkpoint_path={relative!r}", run_dir)
    assert not marker.exists() and not os.path.exists(os.path.join(run_dir, "report"))
    # The payload is live: loading the file is what would have run it.
    with open(os.path.join(outside, CTOR_FILE), "rb") as handle:
        pickle.load(handle)
    assert marker.read_text() == "pickle code ran"


def test_evaluate_refuses_a_checkpoint_whose_pickle_is_a_symlink_leading_out(tmp_path, capsys):
    marker = tmp_path / "marker"
    outside = hostile_checkpoint(tmp_path / "outside", marker)
    run_dir = str(tmp_path / "run")
    checkpoint = os.path.join(run_dir, "policy_1", "checkpoint_000001")
    os.makedirs(checkpoint)
    os.symlink(os.path.join(outside, CTOR_FILE), os.path.join(checkpoint, CTOR_FILE))
    crafted_run(run_dir, {M.CHECKPOINT_PATH: "policy_1/checkpoint_000001"})
    code = cli.main(["evaluate", run_dir, "--episodes", "1", "--no-plots"])
    err = capsys.readouterr().err
    assert code == cli.EXIT_BAD_INPUT, err
    assert "holds symlinks that lead outside the run directory" in err and CTOR_FILE in err, err
    assert not marker.exists()


def test_calibrate_and_summary_refuse_an_archive_outside_the_run_directory(tmp_path, capsys):
    run_dir = str(tmp_path / "run")
    os.makedirs(os.path.join(run_dir, "archives"))
    os.makedirs(tmp_path / "outside")
    write_test_archive(os.path.join(run_dir, "archives", "archive_1.parquet"))
    write_test_archive(tmp_path / "outside" / "stolen.parquet", policy_index=2)
    stolen = "../outside/stolen.parquet"
    crafted_run(run_dir, {M.ARCHIVE_PATH: "archives/archive_1.parquet"}, {M.ARCHIVE_PATH: stolen})
    assert_refused(capsys, cli.main(["calibrate", run_dir]), f"policy 2's archive_path={stolen!r}", run_dir)
    assert_refused(capsys, cli.main(["summary", run_dir]), f"archive_path={stolen!r}", run_dir)


@pytest.mark.parametrize("archive", ["/etc/hostname", "../../outside/stolen.parquet"])
def test_train_refuses_an_outside_archive_before_ray_starts(tmp_path, capsys, archive):
    import ray

    storage_path = tmp_path / "out"
    run_dir = str(storage_path / "tiny")
    crafted_run(run_dir, {M.ARCHIVE_PATH: archive, M.ARCHIVE_CHECKSUM: "0" * 64})
    before, ray_before = sorted(os.listdir(run_dir)), ray.is_initialized()  # an earlier test's Ray may run here
    code = cli.main(["train", "file", write_experiment(tmp_path), "--storage-path", str(storage_path)])
    err = assert_refused(capsys, code, f"policy 1's archive_path={archive!r}", run_dir)
    assert ray.is_initialized() == ray_before and sorted(os.listdir(run_dir)) == before
    if os.path.isfile("/etc/hostname"):
        with open("/etc/hostname") as handle:
            assert handle.read().strip() not in err.replace(run_dir, "")


def test_evaluate_warns_once_when_the_run_directory_belongs_to_another_user(tmp_path, capsys, monkeypatch):
    run_dir = str(tmp_path / "run")
    for index in (1, 2):
        os.makedirs(os.path.join(run_dir, f"policy_{index}", "checkpoint_000001"))
    crafted_run(
        run_dir,
        {M.CHECKPOINT_PATH: "policy_1/checkpoint_000001"},
        {M.CHECKPOINT_PATH: "policy_2/checkpoint_000001"},
    )
    code = cli.main(["evaluate", run_dir, "--episodes", "1", "--no-plots"])
    assert code == cli.EXIT_BAD_INPUT and "another user" not in capsys.readouterr().err
    other = 4242 if os.getuid() != 4242 else 4243
    if os.getuid() == 0:  # root can hand the files to another uid for real
        for parent, names, files in os.walk(run_dir):
            for name in [parent, *(os.path.join(parent, n) for n in names + files)]:
                os.chown(name, other, -1)
    else:  # elsewhere the files stay ours, and this process claims another uid
        mine = os.getuid()
        monkeypatch.setattr(os, "getuid", lambda: mine + 1)
    code = cli.main(["evaluate", run_dir, "--episodes", "1", "--no-plots"])
    err = capsys.readouterr().err
    assert code == cli.EXIT_BAD_INPUT  # the empty checkpoints are refused after the warning
    assert err.count("was written by another user") == 1, err
    assert "population.json" in err and "checkpoints are pickles, i.e. code" in err and "not an RLlib checkpoint" in err


# --- A YAML is code (issue 27, item 3) ------------------------------------------------------------
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_train_help_and_the_reliability_page_say_which_yaml_fields_import_code():
    """Seen failing before: neither the help nor any docs page said a YAML file runs code."""
    parser = cli.build_parser()
    train = parser._subparsers._group_actions[0].choices["train"]
    train_file = train._subparsers._group_actions[0].choices["file"]
    for sub in (train, train_file):
        text = " ".join(sub.format_help().split())
        assert "a YAML file is code; trust it as you would a script" in text
        for field in ("gymnasium's module syntax", "callbacks / callbacks_class", "sample_collector"):
            assert field in text
    with open(os.path.join(REPO, "docs", "reliability.md")) as handle:
        page = handle.read()
    assert page.startswith("# Reliability and trust\n")
    for section in ("## A YAML file is code", "## What a run directory may contain", "## What the package trusts"):
        assert section in page
    from rllib_sipo.archives.lock import LOCK_FILE, OWNER_FILE
    from rllib_sipo.evaluation.report import REPORT_DIR
    from rllib_sipo.population.driver import ARCHIVE_DIR, SUMMARY_FILE
    from rllib_sipo.population.sweep import SWEEP_MANIFEST_FILE, SWEEP_TABLE_CSV, SWEEP_TABLE_MD

    for name in (M.MANIFEST_FILE, SUMMARY_FILE, ARCHIVE_DIR, LOCK_FILE, OWNER_FILE, REPORT_DIR):
        assert f"`{name}" in page, name
    for name in (SWEEP_MANIFEST_FILE, SWEEP_TABLE_CSV, SWEEP_TABLE_MD, "class_and_ctor_args.pkl", "storage.inside"):
        assert name in page, name


def test_the_yaml_fields_the_docs_name_import_their_modules_while_train_checks_the_config(tmp_path, monkeypatch):
    """What the page above says, shown: both modules run before the env is found missing (exit 2)."""
    import uuid

    tag = uuid.uuid4().hex[:8]
    env_module, callbacks_module = f"sipo_env_{tag}", f"sipo_callbacks_{tag}"
    (tmp_path / f"{env_module}.py").write_text(f"open({str(tmp_path / 'env_ran')!r}, 'w').write('ran')\n")
    (tmp_path / f"{callbacks_module}.py").write_text(
        f"open({str(tmp_path / 'callbacks_ran')!r}, 'w').write('ran')\n"
        "from ray.rllib.callbacks.callbacks import RLlibCallback\n\n\nclass Callbacks(RLlibCallback):\n    pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    path = write_experiment(tmp_path, env=f"{env_module}:NoSuchEnv-v0")
    config = json.dumps({"callbacks": f"{callbacks_module}.Callbacks"})
    args = ["train", "file", path, "--storage-path", str(tmp_path / "out"), "--config", config]
    assert cli.main(args) == cli.EXIT_BAD_INPUT
    assert (tmp_path / "env_ran").exists() and (tmp_path / "callbacks_ran").exists()
    for name in (env_module, callbacks_module):
        monkeypatch.delitem(sys.modules, name, raising=False)
