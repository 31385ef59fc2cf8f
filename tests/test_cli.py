"""The ``rllib-sipo`` command: help, YAML errors, a 2-policy population, and resume after a real kill.

The training tests run the CLI as a subprocess (``python -m rllib_sipo``) with tiny budgets, so
they exercise exactly what a user types; the kill tests SIGKILL the whole process group (driver,
Ray, Tune trial), with no flag or hook in the code under test.
"""

import glob
import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from rllib_sipo import cli
from rllib_sipo.archives.format import read_archive, read_archive_metadata
from rllib_sipo.population import experiment as X
from rllib_sipo.population import manifest as M
from rllib_sipo.population.constraints import EVENT_CONSTRAINT
from tests.tiny import TINY_CONFIG

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMEOUT_S = 300

#: Tiny SIPO settings on Navigation2D: ~200-step training iterations, short episodes, small networks.


def write_experiment(tmp_path, name="tiny", stop=600, num_policies=2, checkpoint_frequency=5, **extra):
    body = {
        "run": "SIPO",
        "env": "Navigation2D",
        "stop": {"num_env_steps_sampled_lifetime": stop},
        "checkpoint_config": {"checkpoint_frequency": checkpoint_frequency, "num_to_keep": 2},
        "config": dict(TINY_CONFIG),
        "sipo": {"num_policies": num_policies, "archive_episodes": 5},
    }
    body.update(extra)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({name: body}))
    return str(path)


def cli_command(*args):
    return [sys.executable, "-m", "rllib_sipo", *args]


def run_cli(*args, timeout=TIMEOUT_S):
    return subprocess.run(cli_command(*args), cwd=REPO, capture_output=True, text=True, timeout=timeout)


def load_manifest(run_dir):
    with open(os.path.join(run_dir, M.MANIFEST_FILE)) as handle:
        return json.load(handle)


def tree_digest(path):
    """SHA-256 over every file's relative path and bytes under ``path`` (or of one file)."""
    digest = hashlib.sha256()
    files = (
        [path]
        if os.path.isfile(path)
        else sorted(os.path.join(root, name) for root, _, names in os.walk(path) for name in names)
    )
    assert files, f"nothing to hash under {path}"
    for name in files:
        digest.update(os.path.relpath(name, path).encode())
        with open(name, "rb") as handle:
            digest.update(handle.read())
    return digest.hexdigest()


def last_result(trial_dir):
    with open(os.path.join(trial_dir, "result.json")) as handle:
        return json.loads(handle.read().strip().splitlines()[-1])


def kill_when(command, condition, timeout=TIMEOUT_S, log_path=None):
    """Starts ``command`` in its own process group, SIGKILLs the group once ``condition()`` holds.

    Returns True if the process was still running when killed (the condition came first).
    """
    log = open(log_path or os.devnull, "w")
    process = subprocess.Popen(command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    deadline = time.time() + timeout
    try:
        while process.poll() is None and time.time() < deadline:
            if condition():
                break
            time.sleep(0.2)
        running = process.poll() is None
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
        process.wait()
        log.close()
    return running


def manifest_condition(run_dir, predicate):
    def check():
        try:
            return predicate(load_manifest(run_dir))
        except (OSError, ValueError, KeyError, IndexError):
            return False

    return check


# --- help -----------------------------------------------------------------------------------------
def test_help_of_every_subcommand_explains_every_option():
    parser = cli.build_parser()
    subcommands = {"train": None, "summary": None}
    for action in parser._subparsers._group_actions:
        for name, sub in action.choices.items():
            subcommands[name] = sub
    train_file = [a for a in subcommands["train"]._subparsers._group_actions][0].choices["file"]
    for name, sub in [*subcommands.items(), ("train file", train_file)]:
        text = sub.format_help()
        options = [a for a in sub._actions if a.option_strings and a.dest != "help"]
        if name not in ("summary", "calibrate"):
            assert len(options) >= 10, name
        for action in options:
            assert action.help and len(action.help) > 20, f"{name} {action.option_strings} has no explanation"
            assert action.option_strings[0] in text
    for args in (["train"], ["train", "file"]):
        result = run_cli(*args, "--help", timeout=60)
        assert result.returncode == 0, result.stderr
        assert f"usage: rllib-sipo {' '.join(args)}" in result.stdout and "--num-policies M" in result.stdout
    for args in ([], ["summary"]):
        with pytest.raises(SystemExit) as exit_:
            cli.main([*args, "--help"])
        assert exit_.value.code == 0


# --- YAML and option errors -----------------------------------------------------------------------
@pytest.mark.parametrize(
    "body, expected",
    [
        ({"run": "PPO", "env": "Navigation2D"}, ["run='PPO'", "Fix: set run: SIPO"]),
        ({"run": "SIPO", "stopp": {"x": 1}}, ["unknown key 'stopp'", "Did you mean 'stop'"]),
        ({"run": "SIPO", "sipo": {"num_policy": 2}}, ["unknown key 'num_policy'", "'num_policies'"]),
        ({"run": "SIPO", "checkpoint_config": {"checkpoint_at_end": False}}, ["checkpoint_at_end=False"]),
        ({"run": "SIPO", "num_samples": 0}, ["num_samples=0", "integer >= 1"]),
    ],
)
def test_yaml_errors_name_the_value_rule_and_fix(tmp_path, body, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"bad": body}))
    with pytest.raises(X.ExperimentSpecError) as error:
        X.load_experiment_file(str(path))
    for text in expected:
        assert text in str(error.value)


def test_spec_errors_after_overrides(tmp_path):
    spec = X.load_experiment_file(write_experiment(tmp_path))
    for overrides, expected in [
        ({"config": {"dleta": 1.0}}, "Did you mean 'delta'"),
        ({"config": {"archives": ["a.parquet"]}}, "set by the population driver"),
        ({"stop": {"num_env_steps_sampled_lifetime": "many"}}, "--stop"),
        ({"num_policies": 0}, "num_policies=0"),
    ]:
        with pytest.raises(X.ExperimentSpecError, match=expected):
            X.validate_spec(X.apply_overrides(spec, **overrides))
    two = tmp_path / "two.yaml"
    two.write_text(yaml.safe_dump({"a": {"run": "SIPO"}, "b": {"run": "SIPO"}}))
    with pytest.raises(X.ExperimentSpecError, match="exactly one experiment"):
        X.load_experiment_file(str(two))


def test_overrides_merge_config_and_replace_stop(tmp_path):
    spec = X.load_experiment_file(write_experiment(tmp_path))
    spec = X.apply_overrides(
        spec,
        num_policies=4,
        stop={"training_iteration": 3},
        config={"env_config": {"num_landmarks": 4}, "alpha": 0.5},
    )
    assert spec.settings.num_policies == 4
    assert spec.stop == {"training_iteration": 3}
    assert spec.config["env_config"] == {"num_landmarks": 4, "max_episode_steps": 30}
    assert spec.config["alpha"] == 0.5 and spec.config["delta"] == -0.1 and spec.config["env"] == "Navigation2D"
    config = X.build_sipo_config(spec.config)
    assert (config.env, config.env_config["num_landmarks"], config.alpha, config.delta) == (
        "Navigation2D",
        4,
        0.5,
        -0.1,
    )
    assert config.diversity_features == [0, 1] and config.model_config["fcnet_hiddens"] == [16, 16]


def test_bad_cli_input_exits_2_and_creates_nothing(tmp_path):
    path = write_experiment(tmp_path)
    storage = tmp_path / "out"
    result = run_cli("train", "file", path, "--storage-path", str(storage), "--config", "{delta: 1}", timeout=60)
    assert result.returncode == cli.EXIT_BAD_INPUT
    assert "--config" in result.stderr and "not valid JSON" in result.stderr
    result = run_cli("train", "--num-policies", "2", "--storage-path", str(storage), timeout=60)
    assert result.returncode == cli.EXIT_BAD_INPUT and "--env" in result.stderr
    assert not storage.exists()


def test_tuned_examples_parse_and_build():
    quick = X.load_experiment_file(os.path.join(REPO, "tuned_examples", "navigation_quick.yaml"))
    X.validate_spec(quick)
    assert quick.settings.num_policies == 3 and not X.has_search_space(quick.config)
    config = X.build_sipo_config(quick.config)
    assert config.env_config["num_landmarks"] == 3 and config.diversity_features == [0, 1]
    sweep = X.load_experiment_file(os.path.join(REPO, "tuned_examples", "navigation_sweep.yaml"))
    X.validate_spec(sweep)
    from rllib_sipo.population.sweep import resolve_samples

    samples = resolve_samples(sweep.config)
    assert sorted((s.config["delta"], s.config["alpha"]) for s in samples) == [
        (-0.3, 0.5),
        (-0.3, 1.0),
        (-0.1, 0.5),
        (-0.1, 1.0),
    ]
    assert len({s.name for s in samples}) == 4


# --- training through the CLI ---------------------------------------------------------------------
@pytest.mark.slow
def test_cli_trains_two_policy_population(tmp_path):
    path = write_experiment(tmp_path, name="two")
    result = run_cli("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    run_dir = str(tmp_path / "out" / "two")
    manifest = load_manifest(run_dir)
    assert manifest[M.NUM_POLICIES] == 2 and manifest[M.BASE_SEED] == 0
    records = manifest[M.POLICIES]
    assert [r[M.POLICY] for r in records] == [1, 2]
    for index, record in enumerate(records, start=1):
        assert record[M.STATUS] == M.STATUS_FINISHED
        assert record[M.SEED] == index - 1
        assert record[M.ENV_STEPS] >= 600 and record[M.STOP] == {"num_env_steps_sampled_lifetime": 600}
        assert record[M.WALL_TIME_S] > 0 and record[M.FINAL_RETURN] is not None
        checkpoint = os.path.join(run_dir, record[M.CHECKPOINT_PATH])
        assert os.path.isfile(os.path.join(checkpoint, "rllib_checkpoint.json")), checkpoint
        archive = os.path.join(run_dir, record[M.ARCHIVE_PATH])
        assert record[M.ARCHIVE_PATH] == f"archives/archive_{index}.parquet"
        metadata = read_archive_metadata(archive)
        assert metadata.checksum == record[M.ARCHIVE_CHECKSUM] and metadata.policy_index == index
        assert metadata.num_episodes == 5 and metadata.seed == index - 1
        # From policy 2 on, one constraint diagnosis per archive follows training (population.constraints).
        assert [e[M.EVENT_NAME] for e in record[M.EVENTS]] == [
            M.EVENT_STARTED,
            M.EVENT_TRAINED,
            *[EVENT_CONSTRAINT] * (index - 1),
            M.EVENT_ARCHIVE_COLLECTED,
            M.EVENT_FINISHED,
        ]
    assert len(read_archive(os.path.join(run_dir, "archives/archive_1.parquet"))) == records[0][M.ARCHIVE_NUM_STATES]
    # Policy 1 is plain PPO; policy 2 trained against archive 1 and its results say so.
    assert records[0][M.CONFIG]["archives"] == [] and records[0][M.LAMBDA] == {}
    assert records[1][M.CONFIG]["archives"] == ["archives/archive_1.parquet"]
    with open(os.path.join(run_dir, records[1][M.TRIAL_PATH], "params.json")) as handle:
        assert json.load(handle)["archives"] == [os.path.join(run_dir, "archives", "archive_1.parquet")]
    first, second = (last_result(os.path.join(run_dir, r[M.TRIAL_PATH])) for r in records)
    assert first["sipo"]["num_archives"] == 0 and "lambda_1" not in first["sipo"]
    assert second["sipo"]["num_archives"] == 1
    assert set(records[1][M.LAMBDA]) == {"1"} and set(records[1][M.DIVERSITY]) == {"1"}
    assert second["sipo"]["lambda_1"] == pytest.approx(records[1][M.LAMBDA]["1"])
    assert second["sipo"]["diversity_1"] == pytest.approx(records[1][M.DIVERSITY]["1"])
    # Progress lines and the final summary table.
    assert "[policy 2/2] it 3 | num_env_steps_sampled_lifetime 600/600 (100%)" in result.stdout
    assert "lambda_1" in result.stdout and "SIPO population:" in result.stdout
    assert "archives/archive_2.parquet" in result.stdout.split("SIPO population:")[-1]
    assert f"tensorboard --logdir {run_dir}" in result.stdout
    assert os.path.isfile(os.path.join(run_dir, "summary.md"))
    summary = run_cli("summary", run_dir, timeout=60)
    assert summary.returncode == 0 and "archives/archive_1.parquet" in summary.stdout


@pytest.mark.slow
def test_kill_after_policy_1_then_rerun_finishes_policy_2_untouched_1(tmp_path):
    path = write_experiment(tmp_path, name="killed", stop=1000)
    run_dir = str(tmp_path / "out" / "killed")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    finished_1 = manifest_condition(run_dir, lambda m: m[M.POLICIES][0][M.STATUS] == M.STATUS_FINISHED)
    assert kill_when(command, finished_1, log_path=str(tmp_path / "first.log")), "the run ended before the kill"
    before = load_manifest(run_dir)
    assert before[M.POLICIES][0][M.STATUS] == M.STATUS_FINISHED
    assert all(r[M.STATUS] != M.STATUS_FINISHED for r in before[M.POLICIES][1:])
    assert not os.path.exists(os.path.join(run_dir, "archives", "archive_2.parquet"))
    policy_1 = tree_digest(os.path.join(run_dir, M.policy_dir(1)))
    checkpoint_1 = tree_digest(os.path.join(run_dir, before[M.POLICIES][0][M.CHECKPOINT_PATH]))
    archive_1 = tree_digest(os.path.join(run_dir, "archives", "archive_1.parquet"))

    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    after = load_manifest(run_dir)
    assert after[M.POLICIES][0] == before[M.POLICIES][0]
    assert tree_digest(os.path.join(run_dir, M.policy_dir(1))) == policy_1
    assert tree_digest(os.path.join(run_dir, after[M.POLICIES][0][M.CHECKPOINT_PATH])) == checkpoint_1
    assert tree_digest(os.path.join(run_dir, "archives", "archive_1.parquet")) == archive_1
    assert (
        read_archive_metadata(os.path.join(run_dir, "archives", "archive_1.parquet")).checksum
        == (before[M.POLICIES][0][M.ARCHIVE_CHECKSUM])
    )
    second = after[M.POLICIES][1]
    assert second[M.STATUS] == M.STATUS_FINISHED and second[M.ENV_STEPS] >= 1000
    assert read_archive_metadata(os.path.join(run_dir, second[M.ARCHIVE_PATH])).policy_index == 2
    assert "[policy 1/2] finished earlier: skipped" in result.stdout
    assert [s[M.SESSION_FINISHED_BEFORE] for s in after[M.SESSIONS]] == [[], [1]]
    assert second[M.EVENTS][-1][M.EVENT_NAME] == M.EVENT_FINISHED


@pytest.mark.slow
def test_kill_mid_training_resumes_from_latest_checkpoint(tmp_path):
    path = write_experiment(tmp_path, name="mid", stop=2000, num_policies=1, checkpoint_frequency=1)
    run_dir = str(tmp_path / "out" / "mid")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")

    def has_checkpoints():
        return bool(glob.glob(os.path.join(run_dir, M.policy_dir(1), "SIPO_*", "checkpoint_000002")))

    assert kill_when(command, has_checkpoints, log_path=str(tmp_path / "first.log")), "the run ended before the kill"
    assert load_manifest(run_dir)[M.POLICIES][0][M.STATUS] == M.STATUS_RUNNING

    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    record = load_manifest(run_dir)[M.POLICIES][0]
    events = [e[M.EVENT_NAME] for e in record[M.EVENTS]]
    # A kill between Tune's periodic state saves leaves a state naming a checkpoint num_to_keep has since
    # removed, or none yet: then the policy restarts from the newest intact checkpoint instead of resuming.
    continued, how = events[1], record[M.EVENTS][1][M.EVENT_DETAIL]
    assert continued == M.EVENT_RESUMED or (
        continued == M.EVENT_RESTARTED and "restarts from its latest intact checkpoint" in how
    ), record[M.EVENTS]
    assert events == [M.EVENT_STARTED, continued, M.EVENT_TRAINED, M.EVENT_ARCHIVE_COLLECTED, M.EVENT_FINISHED]
    assert record[M.ATTEMPTS] == 2 and record[M.ENV_STEPS] == 2000 and record[M.TRAINING_ITERATIONS] == 10
    final = last_result(os.path.join(run_dir, record[M.TRIAL_PATH]))
    # Restored, not restarted: the trial ran fewer training iterations since its restore than in total.
    assert final["training_iteration"] == 10 and 0 < final["iterations_since_restore"] < 10


# --- reliability: bad input before Ray, one driver per run directory, signals, random kills ---------------
def test_bad_settings_and_envs_exit_2_before_ray_with_nothing_written(tmp_path):
    """Seen failing before preflight: exit 1 with a Tune traceback after Ray started, policy 1 'running'."""
    storage = tmp_path / "out"
    cases = [
        ('{"diversity_features": [0, 99]}', "index 99 is out of range for observations of 8 dims"),
        ('{"alpha": -1}', "alpha=-1 is invalid"),
        ('{"env": "NoSuchEnv-v0"}', "env='NoSuchEnv-v0' does not exist"),
    ]
    for config, expected in cases:
        path = write_experiment(tmp_path, num_policies=2)
        result = run_cli("train", "file", path, "--storage-path", str(storage), "--config", config, timeout=120)
        assert result.returncode == cli.EXIT_BAD_INPUT, result.stderr[-2000:]
        assert f"rllib-sipo: error: SIPOConfig: {expected}" in result.stderr or expected in result.stderr
        assert "Traceback" not in result.stderr and "Started a local Ray instance" not in result.stderr
        assert not storage.exists()
    result = run_cli("train", "file", path, "--storage-path", str(storage), "--stop", "{oops", timeout=60)
    assert result.returncode == cli.EXIT_BAD_INPUT
    # The sipo: block reaches the driver's checks: restarts without a multiplier to read are refused.
    sipo = {"num_policies": 2, "archive_episodes": 5, "restart_infeasible": 2}
    restarts = write_experiment(tmp_path, name="restarts", sipo=sipo)
    filtered = run_cli(
        *("train", "file", restarts, "--storage-path", str(storage), "--config", '{"constraint_mode": "filter"}'),
        timeout=120,
    )
    assert filtered.returncode == cli.EXIT_BAD_INPUT and "sipo.restart_infeasible=2" in filtered.stderr
    assert "no multiplier" in filtered.stderr and not storage.exists()
    assert "--stop '{\"num_env_steps_sampled_lifetime\": 20000}'" in result.stderr and "lr" not in result.stderr


def start_cli(command, log_path):
    log = open(log_path, "w")
    return subprocess.Popen(command, cwd=REPO, stdout=log, stderr=subprocess.STDOUT, start_new_session=True), log


def wait_for(condition, process, timeout=TIMEOUT_S):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if condition():
            return True
        assert process.poll() is None, f"the driver ended (exit {process.returncode}) before the condition"
        time.sleep(0.1)
    raise AssertionError("timed out")


@pytest.mark.slow
def test_second_driver_is_refused_at_once_and_sigterm_stops_the_first_which_resumes(tmp_path):
    path = write_experiment(tmp_path, name="locked", stop=3000, num_policies=1, checkpoint_frequency=1)
    run_dir = str(tmp_path / "out" / "locked")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    first, log = start_cli(command, tmp_path / "first.log")
    try:
        wait_for(manifest_condition(run_dir, lambda m: m[M.POLICIES][0][M.STATUS] == M.STATUS_RUNNING), first)
        before = load_manifest(run_dir)
        started = time.time()
        second = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
        assert second.returncode == cli.EXIT_RUN_DIR_IN_USE, second.stderr[-2000:]
        assert "is in use by `rllib-sipo train` (population) started" in second.stderr
        assert f"by pid {first.pid} on host" in second.stderr and "Fix: wait for that run to finish" in second.stderr
        assert time.time() - started < 60 and "Started a local Ray instance" not in second.stderr
        assert load_manifest(run_dir)[M.SESSIONS] == before[M.SESSIONS]  # the second driver wrote nothing
        wait_for(lambda: glob.glob(os.path.join(run_dir, "policy_1", "SIPO_*", "checkpoint_000001")), first)
        first.send_signal(signal.SIGTERM)  # `kill PID`
        assert first.wait(timeout=TIMEOUT_S) == 143
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
            first.wait()
        log.close()
    output = (tmp_path / "first.log").read_text()
    assert "rllib-sipo: interrupted: stopped by SIGTERM while training policy 1. Rerun the same command" in output
    record = load_manifest(run_dir)[M.POLICIES][0]
    assert record[M.STATUS] == M.STATUS_INTERRUPTED
    assert record[M.EVENTS][-1][M.EVENT_DETAIL] == "SIGTERM while training policy 1"
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    events = [e[M.EVENT_NAME] for e in load_manifest(run_dir)[M.POLICIES][0][M.EVENTS]]
    assert events[:3] == [M.EVENT_STARTED, M.EVENT_INTERRUPTED, M.EVENT_RESUMED] and events[-1] == M.EVENT_FINISHED


@pytest.mark.slow
def test_ctrl_c_while_an_archive_is_collected_stops_and_the_rerun_collects_it(tmp_path):
    """Seen failing before StopSignals: the SIGINT was swallowed by Tune's handler and the run exited 0."""
    path = write_experiment(tmp_path, name="collect", stop=400, num_policies=1, checkpoint_frequency=5)
    body = yaml.safe_load(open(path))
    body["collect"]["sipo"]["archive_episodes"] = 100  # a collection long enough to be interrupted
    open(path, "w").write(yaml.safe_dump(body))
    run_dir = str(tmp_path / "out" / "collect")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    first, log = start_cli(command, tmp_path / "first.log")
    try:
        wait_for(manifest_condition(run_dir, lambda m: m[M.POLICIES][0][M.STATUS] == M.STATUS_TRAINED), first)
        os.killpg(first.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole foreground process group
        assert first.wait(timeout=TIMEOUT_S) == 130
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
            first.wait()
        log.close()
    output = (tmp_path / "first.log").read_text()
    assert "stopped by SIGINT while collecting archive 1. Rerun the same command to resume" in output
    manifest = load_manifest(run_dir)
    assert [r[M.STATUS] for r in manifest[M.POLICIES]] == [M.STATUS_TRAINED]  # stopped, not collected
    assert manifest[M.POLICIES][0][M.EVENTS][-1][M.EVENT_DETAIL] == "SIGINT while collecting archive 1"
    assert not os.path.exists(os.path.join(run_dir, "archives", "archive_1.parquet"))
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    first_record = load_manifest(run_dir)[M.POLICIES][0]
    events = [e[M.EVENT_NAME] for e in first_record[M.EVENTS]]
    assert events == [
        M.EVENT_STARTED,
        M.EVENT_TRAINED,
        M.EVENT_INTERRUPTED,
        M.EVENT_ARCHIVE_COLLECTED,
        M.EVENT_FINISHED,
    ]
    assert read_archive(os.path.join(run_dir, first_record[M.ARCHIVE_PATH])).metadata.num_episodes == 100


def finished_state(run_dir):
    """Finished records and their archive bytes: what no later run may change. A run directory without a
    manifest (none yet, or a kill before the driver wrote it: only its lock and Tune's folders) has none."""
    state = {}
    if not os.path.exists(os.path.join(run_dir, M.MANIFEST_FILE)):
        return state
    for record in (load_manifest(run_dir) or {}).get(M.POLICIES, []):
        if record[M.STATUS] == M.STATUS_FINISHED:
            state[record[M.POLICY]] = (record, tree_digest(os.path.join(run_dir, record[M.ARCHIVE_PATH])))
    return state


def check_chained_kills(tmp_path, kills, seed):
    """SIGKILLs the driver's process group at random moments, rerunning after each, then runs to the end."""
    import random

    rng = random.Random(seed)
    path = write_experiment(tmp_path, name="chaos", stop=600, num_policies=2, checkpoint_frequency=1)
    run_dir = str(tmp_path / "out" / "chaos")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")
    moments = []
    for kill in range(kills):
        before = finished_state(run_dir)
        at = rng.uniform(3.0, 30.0)
        moments.append(at)
        started = time.time()
        deadline = started + at
        kill_when(
            command, lambda deadline=deadline: time.time() > deadline, log_path=str(tmp_path / f"kill_{kill}.log")
        )
        for index, (record, digest) in before.items():  # a finished policy is never touched again
            assert finished_state(run_dir)[index] == (record, digest), f"kill {kill} at {at:.1f}s changed {index}"
    before = finished_state(run_dir)
    for _ in range(2):  # a trial whose Ray actor died (exit 1, "rerun resumes") is rerun once more
        result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
        if result.returncode != cli.EXIT_TRAINING_FAILED:
            break
    assert result.returncode == 0, f"kills at {moments}: " + result.stdout[-3000:] + result.stderr[-3000:]
    after = finished_state(run_dir)
    assert sorted(after) == [1, 2] and all(after[i] == before[i] for i in before)
    for record, _ in after.values():
        assert (
            read_archive(os.path.join(run_dir, record[M.ARCHIVE_PATH])).metadata.checksum == record[M.ARCHIVE_CHECKSUM]
        )
        assert [e[M.EVENT_NAME] for e in record[M.EVENTS]].count(M.EVENT_TRAINED) == 1, record[M.EVENTS]


@pytest.mark.slow
def test_two_random_sigkills_then_the_rerun_finishes_intact(tmp_path):
    check_chained_kills(tmp_path, kills=2, seed=1)


@pytest.mark.slow
def test_five_random_sigkills_then_the_rerun_finishes_intact(tmp_path):
    check_chained_kills(tmp_path, kills=5, seed=2)
