"""The trust boundary of a run directory: :func:`storage.inside` and the manifest paths it guards.

Seen failing before ``storage.inside`` existed: ``storage.join(run_dir, p)`` was a plain join, so
``Manifest.load`` accepted a ``checkpoint_path`` of ``/etc`` and an ``archive_path`` of ``../x``.
"""

import json
import os

import pytest

from rllib_sipo.archives import storage
from rllib_sipo.population import manifest as M


@pytest.fixture
def run_dir(tmp_path):
    path = tmp_path / "run"
    (path / "policy_1").mkdir(parents=True)
    (tmp_path / "outside").mkdir()
    return str(path)


def test_paths_inside_are_joined_and_paths_leading_out_are_refused(run_dir):
    assert storage.inside(run_dir, "policy_1/ckpt") == os.path.join(run_dir, "policy_1/ckpt")
    assert storage.inside(run_dir, "policy_1/../archives/a.parquet").startswith(run_dir)
    assert storage.inside(run_dir, os.path.join(run_dir, "policy_1")) == os.path.join(run_dir, "policy_1")
    assert storage.inside("file://" + run_dir, "policy_1") == "file://" + os.path.join(run_dir, "policy_1")
    os.symlink(os.path.join(run_dir, "policy_1"), os.path.join(run_dir, "link_inside"))
    assert storage.inside(run_dir, "link_inside/x") == os.path.join(run_dir, "link_inside/x")
    os.symlink(os.path.join(os.path.dirname(run_dir), "outside"), os.path.join(run_dir, "policy_1", "link_out"))
    for bad in (
        "../outside/stolen.parquet",
        "/etc/hostname",
        "policy_1/../../outside",
        "policy_1/link_out/class_and_ctor_args.pkl",
        "s3://elsewhere/x",
    ):
        with pytest.raises(storage.OutsideRunDirectory) as error:
            storage.inside(run_dir, bad, what="policy 1's checkpoint_path")
        text = str(error.value)
        assert f"policy 1's checkpoint_path={bad!r}" in text and f"outside the run directory {run_dir}" in text
        assert "must lie inside that run directory" in text and "Fix:" in text
    for bad in ("", None, 3):
        with pytest.raises(storage.OutsideRunDirectory, match="must be a non-empty path relative to the run"):
            storage.inside(run_dir, bad)


def test_remote_run_directories_are_checked_as_strings():
    assert storage.inside("s3://bucket/runs/nav", "policy_1/ckpt") == "s3://bucket/runs/nav/policy_1/ckpt"
    assert storage.inside("gs://bucket/runs/nav/", "a/../b") == "gs://bucket/runs/nav/a/../b"
    for bad in ("../nav2/x", "/etc/hostname", "a/../../x", "s3://other/x"):
        with pytest.raises(storage.OutsideRunDirectory, match="outside the run directory s3://bucket/runs/nav"):
            storage.inside("s3://bucket/runs/nav", bad)


def test_symlinks_leaving_lists_only_the_links_that_lead_out(run_dir):
    checkpoint = os.path.join(run_dir, "policy_1", "checkpoint_000001")
    os.makedirs(os.path.join(checkpoint, "learner_group"))
    os.symlink(os.path.join(run_dir, "policy_1"), os.path.join(checkpoint, "inside"))
    out = os.path.join(checkpoint, "learner_group", "module_state.pt")
    os.symlink(os.path.join(os.path.dirname(run_dir), "outside"), out)
    assert storage.symlinks_leaving(run_dir, checkpoint) == [out]


def _manifest(run_dir, **record):
    data = {
        M.FORMAT_VERSION_KEY: M.FORMAT_VERSION,
        M.KIND_KEY: M.KIND,
        M.POLICIES: [{M.POLICY: 1, M.STATUS: M.STATUS_FINISHED, **record}],
    }
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "w") as handle:
        json.dump(data, handle)


@pytest.mark.parametrize(
    "record, named",
    [
        ({M.CHECKPOINT_PATH: "/etc"}, "checkpoint_path='/etc'"),
        ({M.ARCHIVE_PATH: "../outside/stolen.parquet"}, "archive_path='../outside/stolen.parquet'"),
        ({M.ARCHIVE_PATH: "/etc/hostname"}, "archive_path='/etc/hostname'"),
        ({M.TRIAL_PATH: "../../.."}, "trial_path='../../..'"),
        ({M.TUNE_EXPERIMENT_PATH: "/tmp"}, "tune_experiment_path='/tmp'"),
        ({M.ARCHIVES_USED: ["archives/archive_1.parquet", "/etc/passwd"]}, "archives_used[1]='/etc/passwd'"),
        ({M.RESTARTS: [{M.ATTEMPT_EXPERIMENT: "../x"}]}, "restarts[0].tune_experiment_path='../x'"),
        ({M.CONFIG: {"archive_policy_checkpoints": ["/root"]}}, "config.archive_policy_checkpoints[0]='/root'"),
    ],
)
def test_manifest_load_refuses_every_path_outside_the_run_directory(run_dir, record, named):
    _manifest(run_dir, **record)
    with pytest.raises(storage.OutsideRunDirectory) as error:
        M.Manifest.load(run_dir)
    assert f"policy 1's {named} (in {os.path.join(run_dir, M.MANIFEST_FILE)}) resolves to" in str(error.value)


def test_manifest_load_keeps_relative_paths_and_refuses_malformed_ones(run_dir):
    _manifest(
        run_dir,
        **{
            M.CHECKPOINT_PATH: "policy_1/SIPO_0/checkpoint_000001",
            M.ARCHIVE_PATH: "archives/archive_1.parquet",
            M.ARCHIVES_USED: [],
            M.CONFIG: {"archives": []},
        },
    )
    assert M.Manifest.load(run_dir).policy(1)[M.ARCHIVE_PATH] == "archives/archive_1.parquet"
    _manifest(run_dir, **{M.ARCHIVES_USED: "archives/archive_1.parquet"})
    with pytest.raises(M.ManifestError, match="must be a list of paths relative to the run directory"):
        M.Manifest.load(run_dir)
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "w") as handle:
        handle.write("[1, 2]")
    with pytest.raises(M.ManifestError, match="holds a JSON list, not an object"):
        M.Manifest.load(run_dir)
