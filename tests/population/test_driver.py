"""The population driver in-process: resume rules, refusals that protect finished work, sweeps, tables.

One tiny 1-policy population is trained once per module and copied for the tests that need a
finished run directory (manifests hold paths relative to the run directory, so copies work).
"""

import copy
import hashlib
import json
import os
import shutil
import warnings

import numpy as np
import pytest
from ray import tune

from rllib_sipo.archives.format import read_archive, read_archive_metadata, write_archive
from rllib_sipo.population import driver, progress, status, sweep
from rllib_sipo.population import manifest as M
from rllib_sipo.population.constraints import CONSTRAINT_KEY
from rllib_sipo.population.experiment import ExperimentSpecError
from tests.population.test_manifest import format_1
from tests.tiny import TINY

STOP = {"num_env_steps_sampled_lifetime": 400}
KWARGS = dict(archive_episodes=4, checkpoint_frequency=1)


def manifest_of(run_dir):
    with open(os.path.join(run_dir, M.MANIFEST_FILE)) as handle:
        return json.load(handle)


@pytest.fixture(scope="module")
def finished_run(ray_session, tmp_path_factory):
    """A finished 1-policy population whose run directory held a stale, unrestorable policy_1/."""
    run_dir = str(tmp_path_factory.mktemp("population") / "run")
    os.makedirs(os.path.join(run_dir, M.policy_dir(1)))
    with open(os.path.join(run_dir, M.policy_dir(1), "stale.txt"), "w") as handle:
        handle.write("left by a process killed before Tune wrote its state")
    result = driver.train_population(dict(TINY), 1, run_dir, STOP, **KWARGS)
    return run_dir, result


def copy_run(finished_run, tmp_path):
    run_dir, _ = finished_run
    target = str(tmp_path / "copy")
    shutil.copytree(run_dir, target)
    return target


def tree_digest(path):
    digest = hashlib.sha256()
    for root, dirs, names in os.walk(path):
        dirs.sort()
        for name in sorted(names):
            full = os.path.join(root, name)
            digest.update(os.path.relpath(full, path).encode())
            with open(full, "rb") as handle:
                digest.update(handle.read())
    return digest.hexdigest()


#: The TensorBoard tag Tune's TBX logger gives the training return.
RETURN_TAG = "ray/tune/" + "/".join(progress.RETURN_KEY)


def tensorboard_runs(logdir, tag=RETURN_TAG):
    """What ``tensorboard --logdir logdir`` shows: ``{run name: [(step, value of tag), ...]}``."""
    from tensorboard.backend.event_processing.event_multiplexer import EventMultiplexer

    multiplexer = EventMultiplexer().AddRunsFromDirectory(logdir)
    multiplexer.Reload()
    return {
        run.replace(os.sep, "/"): [(event.step, event.value) for event in multiplexer.Scalars(run, tag)]
        for run in multiplexer.Runs()
    }


def to_format_1(run_dir):
    """Rewrites a finished run directory as rllib-sipo wrote it before the rename (manifest format 1):
    ``policy_<i>/`` becomes ``iteration_<i>/``, the manifest's list ``iterations`` and its index ``iteration``."""
    data = manifest_of(run_dir)
    for record in data[M.POLICIES]:
        new, old = M.policy_dir(record[M.POLICY]), f"iteration_{record[M.POLICY]}"
        os.rename(os.path.join(run_dir, new), os.path.join(run_dir, old))
        for key in (M.TUNE_EXPERIMENT_PATH, M.TRIAL_PATH, M.CHECKPOINT_PATH):
            record[key] = old + record[key][len(new) :]
    data[M.FORMAT_VERSION_KEY] = 1
    data[M.LEGACY_POLICIES] = [
        {(M.LEGACY_POLICY if k == M.POLICY else k): v for k, v in r.items()} for r in data.pop(M.POLICIES)
    ]
    # The same layout as a manifest that the old code wrote.
    real = format_1()
    assert set(data) == set(real) and [list(r) for r in data[M.LEGACY_POLICIES]] == [list(real[M.LEGACY_POLICIES][0])]
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "w") as handle:
        json.dump(data, handle, indent=2)
    return data


def test_population_result_and_manifest(finished_run):
    run_dir, result = finished_run
    assert result.run_dir == run_dir and len(result.policies) == 1
    record = manifest_of(run_dir)[M.POLICIES][0]
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.ENV_STEPS] == 400
    assert result.archive_paths() == [os.path.join(run_dir, "archives", "archive_1.parquet")]
    assert read_archive_metadata(result.archive_paths()[0]).checksum == record[M.ARCHIVE_CHECKSUM]
    assert os.path.isdir(result.checkpoint_paths()[0])
    archive = read_archive(result.archive_paths()[0])
    last = archive.final_state_mask()
    assert record[M.ARCHIVE_NUM_EPISODES] == 4 == int(last.sum())
    np.testing.assert_allclose(record[M.FINAL_STATE_FEATURES_MEAN], archive.features[last].mean(axis=0), rtol=1e-5)
    assert "archives/archive_1.parquet" in result.summary()


def test_unrestorable_partial_directory_is_set_aside_not_deleted(finished_run):
    run_dir, _ = finished_run
    record = manifest_of(run_dir)[M.POLICIES][0]
    assert record[M.EVENTS][0][M.EVENT_NAME] == M.EVENT_RESTARTED
    assert os.path.isfile(os.path.join(run_dir, f"{M.policy_dir(1)}.incomplete", "stale.txt"))
    assert [e[M.EVENT_NAME] for e in record[M.EVENTS][1:]] == [
        M.EVENT_TRAINED,
        M.EVENT_ARCHIVE_COLLECTED,
        M.EVENT_FINISHED,
    ]


def test_rerun_skips_finished_policies_in_a_moved_directory(finished_run, tmp_path):
    run_dir = copy_run(finished_run, tmp_path)
    before = manifest_of(run_dir)
    listing = sorted(os.listdir(run_dir))
    result = driver.train_population(dict(TINY), 1, run_dir, STOP, **KWARGS)
    after = manifest_of(run_dir)
    assert after[M.POLICIES] == before[M.POLICIES]
    assert sorted(os.listdir(run_dir)) == listing
    assert result.archive_paths() == [os.path.join(run_dir, "archives", "archive_1.parquet")]


def test_format_1_run_directory_summary_evaluate_and_resume(finished_run, tmp_path):
    """A run directory of rllib-sipo before the rename: read as it is, extended without moving its Tune directory."""
    from rllib_sipo.evaluation import report as R

    run_dir = copy_run(finished_run, tmp_path)
    old = to_format_1(run_dir)
    old_dir = os.path.join(run_dir, "iteration_1")
    old_digest = tree_digest(old_dir)
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "rb") as handle:
        old_bytes = handle.read()
    # rllib-sipo summary
    text = status.population_status(run_dir)
    assert "(1/1 policies)" in text and "archives/archive_1.parquet" in text.splitlines()[3]
    # rllib-sipo evaluate (restores the checkpoint under iteration_1/, reads its result.json)
    evaluation = R.write_report(run_dir, episodes=2, plots=False)
    assert [e[R.POLICY] for e in evaluation.report[R.POLICIES]] == [1]
    assert evaluation.report[R.POLICIES][0][R.CHECKPOINT_PATH].startswith("iteration_1/SIPO_")
    assert len(evaluation.report[R.LEARNING_CURVES]["1"][R.ENV_STEPS]) == 2
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "rb") as handle:
        assert handle.read() == old_bytes  # reading never rewrites the manifest
    # Resume with M = 2: policy 1 is skipped where it is, policy 2 trains in policy_2/.
    result = driver.train_population(dict(TINY), 2, run_dir, STOP, **KWARGS)
    on_disk = manifest_of(run_dir)
    assert on_disk[M.FORMAT_VERSION_KEY] == M.FORMAT_VERSION and on_disk[M.MIGRATED_FROM] == 1
    assert M.LEGACY_POLICIES not in on_disk and on_disk[M.POLICIES] == result.policies
    first, second = on_disk[M.POLICIES]
    assert first == {(M.POLICY if k == M.LEGACY_POLICY else k): v for k, v in old[M.LEGACY_POLICIES][0].items()}
    assert tree_digest(old_dir) == old_digest and not os.path.exists(os.path.join(run_dir, M.policy_dir(1)))
    assert second[M.STATUS] == M.STATUS_FINISHED and second[M.TUNE_EXPERIMENT_PATH] == M.policy_dir(2)
    assert second[M.CHECKPOINT_PATH].startswith(f"{M.policy_dir(2)}/SIPO_")
    assert second[M.ARCHIVES_USED] == ["archives/archive_1.parquet"]
    assert [s[M.SESSION_FINISHED_BEFORE] for s in on_disk[M.SESSIONS]][-1] == [1]


def test_unfinished_format_1_policy_resumes_in_its_own_tune_directory(finished_run, tmp_path):
    run_dir = copy_run(finished_run, tmp_path)
    old = to_format_1(run_dir)
    # As a kill after training, before the archive was collected, would have left it.
    record = old[M.LEGACY_POLICIES][0]
    record[M.STATUS] = M.STATUS_RUNNING
    for key in (M.ARCHIVE_PATH, M.ARCHIVE_CHECKSUM, M.CHECKPOINT_PATH):
        record[key] = None
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "w") as handle:
        json.dump(old, handle)
    os.remove(os.path.join(run_dir, "archives", "archive_1.parquet"))
    result = driver.train_population(dict(TINY), 1, run_dir, STOP, **KWARGS)
    record = result.policies[0]
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.TUNE_EXPERIMENT_PATH] == "iteration_1"
    resumed = [e for e in record[M.EVENTS] if e[M.EVENT_NAME] == M.EVENT_RESUMED]
    assert len(resumed) == 1 and "iteration_1" in resumed[0][M.EVENT_DETAIL]
    assert record[M.CHECKPOINT_PATH].startswith("iteration_1/SIPO_")
    assert not os.path.exists(os.path.join(run_dir, M.policy_dir(1)))


def test_changed_config_is_refused_naming_the_keys(finished_run, tmp_path):
    run_dir = copy_run(finished_run, tmp_path)
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "rb") as handle:
        before = handle.read()
    changed = dict(TINY, delta=-0.5, lr=0.01)
    with pytest.raises(driver.PopulationConfigMismatch) as error:
        driver.train_population(changed, 2, run_dir, STOP, **KWARGS)
    message = str(error.value)
    assert "delta" in message and "lr" in message and "never retrained or overwritten" in message
    assert "another --storage-path" in message
    with pytest.raises(driver.PopulationConfigMismatch, match="stop"):
        driver.train_population(dict(TINY), 1, run_dir, {"num_env_steps_sampled_lifetime": 800}, **KWARGS)
    with pytest.raises(driver.PopulationConfigMismatch, match="archive_episodes"):
        driver.train_population(dict(TINY), 1, run_dir, STOP, **dict(KWARGS, archive_episodes=9))
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "rb") as handle:
        assert handle.read() == before


def _renamed_setting_warnings(caught):
    return [w for w in caught if "is deprecated and is removed in the next release" in str(w.message)]


def test_a_run_directory_recorded_with_the_old_setting_names_resumes_under_the_new_ones(finished_run, tmp_path):
    """Issue 28: a population.json written before the rename records ``lambda_max``. Asked for with
    ``multiplier_max`` (or still ``lambda_max``), it is the same population: the finished policy is skipped,
    nothing is retrained, no warning is given for the recorded names; another value is refused by the new name.

    Seen failing: without the manifest read under the new names, the first call raises a mismatch at
    ``['lambda_max', 'multiplier_max']``."""
    run_dir = copy_run(finished_run, tmp_path)
    data = manifest_of(run_dir)
    data[M.CONFIG]["lambda_max"] = 3.0
    data[M.POLICIES][0][M.CONFIG]["lambda_max"] = 3.0
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "w") as handle:
        json.dump(data, handle, indent=2)
    trial_dir = os.path.join(run_dir, M.policy_dir(1))
    digest = tree_digest(trial_dir)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = driver.train_population(dict(TINY, multiplier_max=3.0), 1, run_dir, STOP, **KWARGS)
    assert not _renamed_setting_warnings(caught)
    (record,) = result.policies
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.EVENTS] == data[M.POLICIES][0][M.EVENTS]
    assert tree_digest(trial_dir) == digest  # not retrained
    on_disk = manifest_of(run_dir)  # saved again, under the new names
    assert on_disk[M.POLICIES][0][M.CONFIG]["multiplier_max"] == 3.0 and "lambda_max" not in on_disk[M.CONFIG]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        driver.train_population(dict(TINY, lambda_max=3.0), 1, run_dir, STOP, **KWARGS)
    assert len({str(w.message) for w in _renamed_setting_warnings(caught)}) == 1  # the user's own old name
    with pytest.raises(driver.PopulationConfigMismatch, match=r"multiplier_max.*recorded: multiplier_max=3\.0"):
        driver.train_population(dict(TINY, multiplier_max=4.0), 1, run_dir, STOP, **KWARGS)
    assert tree_digest(trial_dir) == digest


def test_a_sweep_recorded_with_an_old_setting_name_resumes_in_its_sample_directories(tmp_path):
    """A sample's directory is named after its swept values (``sample_1_lambda_lr=0.5``): swept under the new
    name, the same sample trains in the directory sweep.json recorded for it, not in a new one."""
    sweep_dir = str(tmp_path / "sweep")
    old_space = {"env": "Navigation2D", "lambda_lr": {"grid_search": [0.5, 2.0]}}
    old_samples = sweep.resolve_samples(old_space)
    sweep._open_sweep_manifest(sweep_dir, old_space, old_samples, 1)  # as rllib-sipo wrote it before the rename
    new_space = {"env": "Navigation2D", "multiplier_lr": {"grid_search": [0.5, 2.0]}}
    new_samples = sweep.resolve_samples(new_space)
    assert [s.name for s in old_samples] == ["sample_1_lambda_lr=0.5", "sample_2_lambda_lr=2"]
    assert [s.name for s in new_samples] == ["sample_1_multiplier_lr=0.5", "sample_2_multiplier_lr=2"]
    sweep._open_sweep_manifest(sweep_dir, new_space, new_samples, 1)
    assert [s.name for s in new_samples] == [s.name for s in old_samples]
    other = {"env": "Navigation2D", "multiplier_lr": {"grid_search": [0.5, 3.0]}}
    with pytest.raises(driver.PopulationConfigMismatch, match="search space"):
        sweep._open_sweep_manifest(sweep_dir, other, sweep.resolve_samples(other), 1)


def test_replaced_archive_of_finished_policy_is_refused(finished_run, tmp_path):
    run_dir = copy_run(finished_run, tmp_path)
    path = os.path.join(run_dir, "archives", "archive_1.parquet")
    archive = read_archive(path)
    n = len(archive)
    write_archive(
        path,
        features=archive.features + 0.5,
        episode_ids=np.zeros(n),
        timesteps=np.arange(1, n + 1),
        rewards=np.zeros(n),
        episode_returns=np.zeros(n),
        is_last=archive.final_state_mask(),
        terminated=np.zeros(n, bool),
        metadata=archive.metadata,
        overwrite=True,
    )
    with pytest.raises(driver.PopulationError, match="checksum"):
        driver.train_population(dict(TINY), 1, run_dir, STOP, **KWARGS)
    os.remove(path)
    with pytest.raises(driver.PopulationError, match="missing"):
        driver.train_population(dict(TINY), 1, run_dir, STOP, **KWARGS)


def test_archive_written_before_a_kill_is_adopted(finished_run, tmp_path):
    run_dir = copy_run(finished_run, tmp_path)
    data = manifest_of(run_dir)
    record = data[M.POLICIES][0]
    checksum = record[M.ARCHIVE_CHECKSUM]
    # The state a kill between "archive renamed into place" and "manifest says finished" leaves.
    record[M.STATUS] = M.STATUS_TRAINED
    for key in (M.ARCHIVE_PATH, M.ARCHIVE_CHECKSUM):
        record[key] = None
    record[M.EVENTS] = record[M.EVENTS][:2]
    with open(os.path.join(run_dir, M.MANIFEST_FILE), "w") as handle:
        json.dump(data, handle)
    open(os.path.join(run_dir, "archives", ".archive_1.partial-dead.parquet"), "w").close()
    result = driver.train_population(dict(TINY), 1, run_dir, STOP, **KWARGS)
    record = result.policies[0]
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.ARCHIVE_CHECKSUM] == checksum
    assert [e[M.EVENT_NAME] for e in record[M.EVENTS][-2:]] == [M.EVENT_ARCHIVE_ADOPTED, M.EVENT_FINISHED]
    assert record[M.ATTEMPTS] == 2


def test_inputs_that_cannot_train_fail_before_ray_work(tmp_path):
    run_dir = str(tmp_path / "never")
    cases = [
        (dict(TINY, delta=None), 2, STOP, "delta is not set"),
        (dict(TINY, delta=tune.grid_search([0.1, 0.2])), 2, STOP, "train_sweep"),
        (dict(TINY, archives=["x.parquet"]), 2, STOP, "set by the population driver"),
        (dict(TINY, seed="one"), 1, STOP, "seed='one'"),
        (dict(TINY), 0, STOP, "num_policies=0"),
        (dict(TINY), 1, {}, "stop={}"),
        ("Navigation2D", 1, STOP, "pass a SIPOConfig or a dict"),
    ]
    for config, num_policies, stop, expected in cases:
        with pytest.raises(ExperimentSpecError, match=expected):
            driver.train_population(config, num_policies, run_dir, stop)
    assert not os.path.exists(run_dir)


def test_sipo_config_input_records_only_its_non_default_settings():
    from rllib_sipo import SIPOConfig
    from rllib_sipo.population.experiment import config_to_dict

    config = SIPOConfig().environment("Navigation2D", env_config={"num_landmarks": 3}).training(delta=0.7, lr=1e-3)
    as_dict = config_to_dict(config)
    assert as_dict == {"env": "Navigation2D", "env_config": {"num_landmarks": 3}, "delta": 0.7, "lr": 1e-3}


@pytest.mark.slow
def test_sweep_trains_one_population_per_sample_and_writes_the_table(ray_session, tmp_path):
    config = dict(TINY, delta=tune.grid_search([-0.1, -0.6]), alpha=tune.choice([0.5]))
    sweep_dir = str(tmp_path / "sweep")
    result = sweep.train_sweep(config, 2, sweep_dir, STOP, **dict(KWARGS, checkpoint_frequency=5))
    assert [s.config["delta"] for s in result.samples] == [-0.1, -0.6]
    assert [s.name for s in result.samples] == ["sample_1_delta=-0.1,alpha=0.5", "sample_2_delta=-0.6,alpha=0.5"]
    assert result.errors == [None, None]
    for sample in result.samples:
        records = manifest_of(os.path.join(sweep_dir, sample.name))[M.POLICIES]
        assert [r[M.STATUS] for r in records] == [M.STATUS_FINISHED] * 2
        assert records[1][M.CONFIG]["delta"] == sample.config["delta"] and records[1][M.CONFIG]["alpha"] == 0.5
        assert set(records[1][M.DIVERSITY]) == {"1"}
    assert result.headers[:7] == [
        "sample",
        "delta",
        "alpha",
        "archive_return_1",
        "train_return_1",
        "archive_return_2",
        "train_return_2",
    ]
    with open(os.path.join(sweep_dir, sweep.SWEEP_TABLE_CSV)) as handle:
        lines = handle.read().strip().splitlines()
    assert len(lines) == 3 and lines[1].startswith("1,-0.1,0.5,") and lines[2].startswith("2,-0.6,0.5,")
    for row, population in zip(result.rows, result.populations):
        for i, record in enumerate(population.policies, start=1):
            assert row[result.headers.index(f"archive_return_{i}")] == progress.fmt(record[M.ARCHIVE_RETURN_MEAN])
            assert row[result.headers.index(f"train_return_{i}")] == progress.fmt(record[M.FINAL_RETURN])
        d_1 = population.policies[1][M.DIVERSITY]["1"]
        assert row[result.headers.index("mean D_j")] == progress.fmt(d_1)
        assert row[result.headers.index("status")] == "2/2 finished"
    assert "SIPO sweep:" in result.table() and os.path.isfile(os.path.join(sweep_dir, sweep.SWEEP_TABLE_MD))
    # `tensorboard --logdir <run dir>` shows each policy as its own run, named policy_<i>/<trial>, its step
    # axis the policy's training iterations; `--logdir <sweep dir>` shows every policy of every sample.
    all_runs = tensorboard_runs(sweep_dir)
    for sample, population in zip(result.samples, result.populations):
        runs = tensorboard_runs(os.path.join(sweep_dir, sample.name))
        trials = [record[M.TRIAL_PATH] for record in population.policies]
        assert sorted(runs) == trials and [t.split("/")[0] for t in trials] == ["policy_1", "policy_2"]
        for trial in trials:
            returns = [
                progress.as_float(progress.lookup(json.loads(line), progress.RETURN_KEY))
                for line in open(os.path.join(sweep_dir, sample.name, trial, "result.json"))
            ]
            assert [step for step, _ in runs[trial]] == [1, 2]
            np.testing.assert_allclose([value for _, value in runs[trial]], returns, rtol=1e-6)
            assert all_runs[f"{sample.name}/{trial}"] == runs[trial]
    assert len(all_runs) == 4
    # A rerun resumes (nothing to do) and a different search space is refused.
    again = sweep.train_sweep(config, 2, sweep_dir, STOP, **dict(KWARGS, checkpoint_frequency=5))
    assert again.rows == result.rows
    with pytest.raises(driver.PopulationConfigMismatch, match="search space"):
        sweep.train_sweep(dict(config, delta=tune.grid_search([-0.2])), 2, sweep_dir, STOP, **KWARGS)
    assert "SIPO sweep:" in status.population_status(sweep_dir)


def test_progress_line_shows_training_iteration_steps_return_and_multipliers():
    line = progress.PopulationProgress(2, 3, {"num_env_steps_sampled_lifetime": 1000}).line(
        {
            "training_iteration": 4,
            "num_env_steps_sampled_lifetime": 400,
            "env_runners": {"episode_return_mean": 0.75},
            "sipo": {"num_archives": 1.0, "lambda_1": 0.5, "D_1": 1.25},
            "time_total_s": 12.4,
        }
    )
    assert line == (
        "[policy 2/3] it 4 | num_env_steps_sampled_lifetime 400/1000 (40%) | return 0.75 | lambda_1 0.5 D_1 1.25 | 12s"
    )


def test_population_table_ends_with_how_many_strategies_sipos_measure_found():
    def record(index, satisfied):
        return {
            M.POLICY: index,
            M.STATUS: "finished",
            M.CONFIG: {"delta": -0.1},
            M.CONSTRAINT_SATISFIED: satisfied,
        }

    manifest = {M.RUN_DIR: "/r", M.NUM_POLICIES: 3, M.POLICIES: [record(1, {}), record(2, {"1": 1.0})]}
    assert progress.population_table(manifest).splitlines()[-1] == (
        "verdict: 2 of 2 finished policies are different strategies by SIPO's measure (policy 1, and each later "
        "policy whose final D_j >= delta = -0.1 against every earlier archive). `rllib-sipo evaluate RUN_DIR` "
        "rolls them out and compares their states."
    )
    manifest[M.POLICIES].append(record(3, {"1": 1.0, "2": 0.0}))
    last = progress.population_table(manifest).splitlines()[-1]
    assert (
        last.startswith("verdict: 2 of 3 finished")
        and "not different enough: policy 3 (D_j < delta against archive 2)" in last
    )
    assert progress.population_verdict({M.POLICIES: [record(1, {})]}) is None  # one policy: nothing to compare


def test_population_table_has_one_row_per_policy():
    manifest = {
        M.RUN_DIR: "/r",
        M.NUM_POLICIES: 3,
        M.POLICIES: [
            {
                M.POLICY: 1,
                M.STATUS: "finished",
                M.SEED: 0,
                M.ENV_STEPS: 100.0,
                M.WALL_TIME_S: 3.21,
                M.FINAL_RETURN: 1.0,
                M.ARCHIVE_RETURN_MEAN: 0.9,
                M.LAMBDA: {},
                M.DIVERSITY: {},
                M.FINAL_STATE_FEATURES_MEAN: [0.25, -0.5],
                M.ARCHIVE_PATH: "archives/archive_1.parquet",
            },
            {
                M.POLICY: 2,
                M.STATUS: "running",
                M.SEED: 1,
                M.LAMBDA: {"1": 0.2},
                M.DIVERSITY: {"1": -0.05},
                CONSTRAINT_KEY: {"1": "active"},
            },
        ],
    }
    lines = progress.population_table(copy.deepcopy(manifest)).splitlines()
    assert "(2/3 policies)" in lines[0]
    row_1, row_2 = lines[3].split(), lines[4].split()
    assert row_1 == [
        "1",
        "finished",
        "0",
        "0",  # restarts: none
        "100",
        "3.21",
        "1",
        "0.9",
        "-",
        "-",
        "-",  # constraint: policy 1 has none
        "(0.25,",
        "-0.5)",
        "archives/archive_1.parquet",
    ]
    assert row_2[:2] == ["2", "running"] and "0.2" in row_2 and "-0.05" in row_2 and "active" in row_2


@pytest.mark.slow
def test_population_with_remote_env_runners(ray_session, tmp_path):
    run_dir = str(tmp_path / "remote")
    result = driver.train_population(dict(TINY, num_env_runners=1), 1, run_dir, STOP, **KWARGS)
    record = result.policies[0]
    assert record[M.STATUS] == M.STATUS_FINISHED and record[M.ENV_STEPS] >= 400
    assert record[M.CONFIG]["num_env_runners"] == 1
    assert read_archive_metadata(result.archive_paths()[0]).num_episodes == 4
