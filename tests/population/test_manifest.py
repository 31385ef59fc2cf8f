"""The manifest's format: version 2 (``policies``/``policy``), and version 1 read and migrated on load.

``data/population_format_1.json`` is a real manifest written by rllib-sipo before the rename (a tiny
2-policy Navigation2D run of the commit before it, ``iteration_<i>/`` Tune directories).
"""

import copy
import json
import os
import shutil

import pytest

from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress

FORMAT_1_MANIFEST = os.path.join(os.path.dirname(__file__), "data", "population_format_1.json")


def format_1():
    with open(FORMAT_1_MANIFEST) as handle:
        return json.load(handle)


def test_format_1_manifest_is_migrated_in_memory_and_left_as_it_is_on_disk(tmp_path):
    shutil.copy(FORMAT_1_MANIFEST, tmp_path / M.MANIFEST_FILE)
    before = (tmp_path / M.MANIFEST_FILE).read_bytes()
    old = format_1()
    manifest = M.Manifest.load(str(tmp_path))
    data = manifest.data
    assert data[M.FORMAT_VERSION_KEY] == M.FORMAT_VERSION == 2 and data[M.MIGRATED_FROM] == 1
    assert M.LEGACY_POLICIES not in data and [r[M.POLICY] for r in manifest.policies] == [1, 2]
    for record, old_record in zip(manifest.policies, old[M.LEGACY_POLICIES]):
        assert M.LEGACY_POLICY not in record
        # Only the index key is renamed; every value, paths to the iteration_<i>/ directories included, is kept.
        assert {k: v for k, v in record.items() if k != M.POLICY} == {
            k: v for k, v in old_record.items() if k != M.LEGACY_POLICY
        }
        assert record[M.TUNE_EXPERIMENT_PATH] == f"iteration_{record[M.POLICY]}"
        assert record[M.CHECKPOINT_PATH].startswith(f"iteration_{record[M.POLICY]}/SIPO_")
    assert manifest.policy(2)[M.STATUS] == M.STATUS_FINISHED and len(manifest.finished_policies()) == 2
    # run_dir: where the manifest was loaded from (a copied run directory names itself).
    assert data[M.RUN_DIR] == str(tmp_path)
    skip = (M.POLICIES, M.FORMAT_VERSION_KEY, M.MIGRATED_FROM, M.RUN_DIR)
    assert {k: v for k, v in data.items() if k not in skip} == {
        k: v for k, v in old.items() if k not in (M.LEGACY_POLICIES, M.FORMAT_VERSION_KEY, M.RUN_DIR)
    }
    assert (tmp_path / M.MANIFEST_FILE).read_bytes() == before  # loading writes nothing
    table = progress.population_table(data)
    assert "(2/2 policies)" in table and "archives/archive_2.parquet" in table
    # Saving writes the current format.
    manifest.save()
    saved = json.loads((tmp_path / M.MANIFEST_FILE).read_text())
    assert saved[M.FORMAT_VERSION_KEY] == 2 and saved[M.MIGRATED_FROM] == 1 and M.LEGACY_POLICIES not in saved
    assert M.Manifest.load(str(tmp_path)).data[M.POLICIES] == data[M.POLICIES]


def test_migrate_leaves_its_input_and_current_manifests_alone():
    old = format_1()
    kept = copy.deepcopy(old)
    migrated = M.migrate(old)
    assert old == kept and migrated is not old
    assert M.migrate(migrated) is migrated


@pytest.mark.parametrize("version", [0, "1", None, True, M.FORMAT_VERSION + 1])
def test_unreadable_format_versions_are_refused_naming_the_value(tmp_path, version):
    data = format_1()
    data[M.FORMAT_VERSION_KEY] = version
    (tmp_path / M.MANIFEST_FILE).write_text(json.dumps(data))
    with pytest.raises(ValueError, match="format.version") as error:
        M.Manifest.load(str(tmp_path))
    assert repr(version) in str(error.value) or str(version) in str(error.value)


def test_policy_directories_are_named_for_the_policy():
    assert M.policy_dir(3) == "policy_3"


def test_a_manifest_written_before_the_settings_were_renamed_loads_with_the_new_names_silently(tmp_path):
    """Configs (the latest call's and each policy's) and the calibration name the renamed settings by their
    new names once loaded; the values, every other key and the file on disk stay as they were."""
    import warnings

    data = M.migrate(format_1())
    old_config = {"lambda_max": 10.0, "lambda_lr": 2.0, "fixed_lambda": False, "rbf_gamma": 0.05, "delta": -0.1}
    new_config = {"multiplier_max": 10.0, "multiplier_lr": 2.0, "hold_multipliers": False}
    new_config.update({"rbf_variance_per_dim": 0.05, "delta": -0.1})
    data[M.CONFIG] = dict(old_config)
    for record in data[M.POLICIES]:
        record[M.CONFIG] = {**old_config, "archives": record[M.CONFIG].get("archives", [])}
    data[M.CALIBRATION] = {"delta": 1.5, "alpha": 0.2, "c2": 0.9, "lambda_max": 10.0}
    (tmp_path / M.MANIFEST_FILE).write_text(json.dumps(data))
    before = (tmp_path / M.MANIFEST_FILE).read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the package wrote these names: no warning
        loaded = M.Manifest.load(str(tmp_path)).data
    assert loaded[M.CONFIG] == new_config and list(loaded[M.CONFIG]) == list(new_config)
    for record, recorded in zip(loaded[M.POLICIES], data[M.POLICIES]):
        assert record[M.CONFIG] == {**new_config, "archives": recorded[M.CONFIG]["archives"]}
        assert {k: v for k, v in record.items() if k != M.CONFIG} == {
            k: v for k, v in recorded.items() if k != M.CONFIG
        }
    assert loaded[M.CALIBRATION] == {"delta": 1.5, "alpha": 0.2, "c2": 0.9, "multiplier_max": 10.0}
    assert "multiplier_max=10.0" in progress.calibration_text(loaded[M.CALIBRATION])
    assert (tmp_path / M.MANIFEST_FILE).read_bytes() == before
    assert M.with_current_setting_names(loaded) == loaded  # current manifests pass unchanged


def test_a_manifest_naming_a_setting_by_its_old_and_its_new_name_is_refused(tmp_path):
    data = M.migrate(format_1())
    data[M.CONFIG] = {"lambda_max": 10.0, "multiplier_max": 1.0}
    (tmp_path / M.MANIFEST_FILE).write_text(json.dumps(data))
    with pytest.raises(M.ManifestError, match=r"lambda_max=10\.0 is invalid: it is the old name of multiplier_max"):
        M.Manifest.load(str(tmp_path))
