"""Bad input gets the usual message and exit 2 before Ray starts, not a raw traceback (issue 27, item 8).

Every case runs the command in this process on a crafted input (no training). Seen failing before:
a run directory that is a file raised pyarrow's ``FileExistsError`` out of ``train`` (and ``summary``
said only "holds neither"); an invalid-JSON ``population.json`` raised ``ValueError`` out of ``summary``
and out of ``train`` after Ray had started; an env whose constructor fails with an empty
``AssertionError`` said "cannot be built: AssertionError: ." and nothing more, and one whose reset fails
escaped as a traceback; ``diversity_features: "fn:NAME"`` for an unregistered NAME passed every check
(policy 1 would train, then fail at its archive).
"""

import inspect
import json
import os

import gymnasium as gym
import numpy as np
import pytest
import yaml

from rllib_sipo import cli
from rllib_sipo.diversity.features import _FEATURE_FNS, register_feature_fn
from rllib_sipo.population import manifest as M
from rllib_sipo.population import preflight
from tests.test_cli import write_experiment


def run(capsys, *args):
    """``rllib-sipo ARGS`` in this process: (exit code, stderr); the call must not have started Ray (in the
    full suite an earlier test's session-wide Ray may already run in this process)."""
    import ray

    before = ray.is_initialized()
    code = cli.main(list(args))
    err = capsys.readouterr().err
    assert ray.is_initialized() == before, err
    assert "Traceback" not in err
    return code, err


def train(capsys, tmp_path, storage_path, *options, **experiment):
    path = write_experiment(tmp_path, **experiment)
    return run(capsys, "train", "file", path, "--storage-path", str(storage_path), *options)


# --- a file where a run directory should be -------------------------------------------------------
def test_a_file_as_run_directory_or_storage_path_is_refused_by_every_command(tmp_path, capsys):
    storage_path = tmp_path / "out"
    storage_path.mkdir()
    (storage_path / "tiny").write_text("not a directory")
    code, err = train(capsys, tmp_path, storage_path)
    assert code == cli.EXIT_BAD_INPUT
    assert f"The run directory {storage_path / 'tiny'} cannot be made: {storage_path / 'tiny'} is a file" in err
    assert "Fix: pass another --storage-path or --name" in err
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    code, err = train(capsys, tmp_path, a_file)
    assert code == cli.EXIT_BAD_INPUT and f"{a_file} is a file, not a directory" in err
    for command in ("summary", "evaluate", "calibrate"):
        code, err = run(capsys, command, str(a_file))
        assert code == cli.EXIT_BAD_INPUT, command
        assert f"RUN_DIR {a_file} is not a run directory: {a_file} is a file. Fix:" in err, command
    assert a_file.read_text() == "x" and (storage_path / "tiny").read_text() == "not a directory"


# --- a manifest that is not JSON --------------------------------------------------------------------
def test_an_invalid_json_manifest_is_refused_by_train_and_summary(tmp_path, capsys):
    run_dir = tmp_path / "out" / "tiny"
    run_dir.mkdir(parents=True)
    (run_dir / M.MANIFEST_FILE).write_text('{"kind": "sipo_population", "policies": [')
    before = (run_dir / M.MANIFEST_FILE).read_bytes()
    code, err = train(capsys, tmp_path, tmp_path / "out")
    assert code == cli.EXIT_BAD_INPUT and f"{run_dir / M.MANIFEST_FILE}' is not valid JSON" in err
    assert "restore it or use a new run directory" in err and sorted(os.listdir(run_dir)) == [M.MANIFEST_FILE]
    code, err = run(capsys, "summary", str(run_dir))
    assert code == cli.EXIT_BAD_INPUT and "is not valid JSON" in err
    assert (run_dir / M.MANIFEST_FILE).read_bytes() == before
    sweep_dir = tmp_path / "sweep"
    sweep_dir.mkdir()
    (sweep_dir / "sweep.json").write_text("{oops")
    code, err = run(capsys, "summary", str(sweep_dir))
    assert code == cli.EXIT_BAD_INPUT and f"The sweep manifest {str(sweep_dir / 'sweep.json')!r} is not valid" in err


# --- an env that fails to build, or to reset ---------------------------------------------------------
class _FailsToBuild(gym.Env):
    def __init__(self, **config):
        raise AssertionError()  # what a bare `assert` raises outside pytest (which rewrites asserts here)


class _FailsToReset(gym.Env):
    observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, **config):
        super().__init__()

    def reset(self, *, seed=None, options=None):
        return {}["observation"], {}


def _line_of(cls, text):
    lines, start = inspect.getsourcelines(cls)
    return start + next(i for i, line in enumerate(lines) if text in line)


@pytest.mark.parametrize(
    "cls, error, function, raising_line",
    [
        (_FailsToBuild, "cannot be built: AssertionError (raised at", "__init__", "raise AssertionError()"),
        (_FailsToReset, "was built but its reset(seed=0) fails: KeyError: 'observation' (raised at", "reset", "{}["),
    ],
)
def test_an_env_that_fails_says_the_exception_type_and_where_it_was_raised(
    tmp_path, capsys, cls, error, function, raising_line
):
    env_id = f"SipoTest{cls.__name__.strip('_')}-v0"
    if env_id not in gym.registry:
        gym.register(id=env_id, entry_point=cls)
    code, err = train(capsys, tmp_path, tmp_path / "out", "--config", json.dumps({"env": env_id, "env_config": {}}))
    assert code == cli.EXIT_BAD_INPUT and error in err, err
    assert f"{__file__}:{_line_of(cls, raising_line)} in {function})" in err, err
    assert not (tmp_path / "out").exists()


def test_describe_exception_keeps_the_message_when_there_is_one():
    try:
        raise TypeError("unexpected keyword 'no_such_option'")
    except TypeError as error:
        text = preflight.describe_exception(error)
    assert text.startswith("TypeError: unexpected keyword 'no_such_option' (raised at ")
    assert text.endswith(f"in {test_describe_exception_keeps_the_message_when_there_is_one.__name__})")


# --- a feature function nobody registered ------------------------------------------------------------
def test_an_unregistered_feature_function_is_refused_before_ray_starts(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr("rllib_sipo.diversity.features._FEATURE_FNS", dict(_FEATURE_FNS))
    register_feature_fn("agent_xy", lambda observations, infos: np.asarray(observations)[:, :2])
    config = json.dumps({"diversity_features": "fn:agent_yx"})
    code, err = train(capsys, tmp_path, tmp_path / "out", "--config", config)
    assert code == cli.EXIT_BAD_INPUT, err
    assert "diversity_features='fn:agent_yx' is invalid: no feature function is registered under 'agent_yx'" in err
    assert "Did you mean 'fn:agent_xy'?" in err and "register_feature_fn('agent_yx', fn)" in err
    assert not (tmp_path / "out").exists()
    # The registered name passes the same check.
    preflight.check_env_and_features("Navigation2D", {"num_landmarks": 3}, "fn:agent_xy")


# --- stops that can never be met, or are met at once (item 6) ---------------------------------------
@pytest.mark.parametrize(
    "yaml_stop, option, expected",
    [
        ({"no_such_metric": 10}, None, "key 'no_such_metric' is reported by no training result"),
        (None, '{"num_env_steps_sampled_lifetime": -5}', "num_env_steps_sampled_lifetime=-5 is invalid"),
        ({"num_env_steps_sampled_lifetime": 0}, None, "num_env_steps_sampled_lifetime=0 is invalid"),
        (None, '{"training_iterations": 5}', "Did you mean 'training_iteration'"),
    ],
)
def test_bad_stops_exit_2_before_ray_starts(tmp_path, capsys, yaml_stop, option, expected):
    """Seen failing before: each of these started Ray and trained (forever, or one iteration)."""
    path = write_experiment(tmp_path)
    if yaml_stop:
        with open(path) as handle:
            ((name, body),) = yaml.safe_load(handle).items()
        body["stop"] = yaml_stop
        with open(path, "w") as handle:
            yaml.safe_dump({name: body}, handle)
    options = ["--stop", option] if option else []
    code, err = run(capsys, "train", "file", path, "--storage-path", str(tmp_path / "out"), *options)
    assert code == cli.EXIT_BAD_INPUT and expected in err and "Fix:" in err, err
    assert not (tmp_path / "out").exists()


# --- PPO/RLlib settings RLlib would accept and train with (item 7) ---------------------------------
@pytest.mark.parametrize(
    "in_yaml, option, expected",
    [
        ({"lr": -1}, None, "lr=-1 is invalid: it must be a finite number > 0"),
        ({"train_batch_size_per_learner": 0}, None, "train_batch_size_per_learner=0 is invalid: it must be an int"),
        (None, '{"alpha": 1e308}', "alpha=1e+308 is invalid: alpha x multiplier_max = 1e+308"),
        (None, '{"gamma": 1.01}', "gamma=1.01 is invalid: it must be a finite number >= 0 and <= 1"),
    ],
)
def test_ppo_settings_out_of_range_exit_2_before_ray_starts(tmp_path, capsys, in_yaml, option, expected):
    """Seen failing before: lr -1 and alpha 1e308 trained (the first ascending its loss, the second with a
    policy loss of 0 once the constraint bound), a batch of 0 ran one env step per iteration."""
    path = write_experiment(tmp_path)
    if in_yaml:
        with open(path) as handle:
            ((name, body),) = yaml.safe_load(handle).items()
        body["config"].update(in_yaml)
        with open(path, "w") as handle:
            yaml.safe_dump({name: body}, handle)
    options = ["--config", option] if option else []
    code, err = run(capsys, "train", "file", path, "--storage-path", str(tmp_path / "out"), *options)
    assert code == cli.EXIT_BAD_INPUT and expected in err and "Fix:" in err, err
    assert not (tmp_path / "out").exists()


# --- an observation space SIPO's model cannot take (item 8) ------------------------------------------
def test_a_tuple_observation_space_is_refused_before_ray_starts_and_its_flattened_env_passes(tmp_path, capsys):
    """Seen failing before: Blackjack's Tuple observations (which numpy turns into 3 numbers, so the
    feature check passed) were accepted, and RLlib's catalog refused them in the env runners after Ray
    had started."""
    path = write_experiment(tmp_path, env="Blackjack-v1")
    with open(path) as handle:
        ((name, body),) = yaml.safe_load(handle).items()
    body["config"].update(env_config={}, diversity_features=[0, 1])
    with open(path, "w") as handle:
        yaml.safe_dump({name: body}, handle)
    code, err = run(capsys, "train", "file", path, "--storage-path", str(tmp_path / "out"))
    assert code == cli.EXIT_BAD_INPUT, err
    assert "env='Blackjack-v1' has the observation space Tuple(Discrete(32), Discrete(11), Discrete(2))" in err
    assert "a 1-D Box (an MLP) or a 3-D Box (a CNN) only" in err
    assert "Fix: flatten the observations" in err and "FlattenObservation" in err
    assert not (tmp_path / "out").exists()
    # The fix the message gives: the same env, flattened, passes (3 one-hot parts: 32 + 11 + 2 dims).
    if "SipoTestFlatBlackjack-v0" not in gym.registry:
        gym.register(
            id="SipoTestFlatBlackjack-v0",
            entry_point=lambda **kw: gym.wrappers.FlattenObservation(gym.make("Blackjack-v1", **kw)),
        )
    preflight.check_env_and_features("SipoTestFlatBlackjack-v0", {}, [0, 1])
    with pytest.raises(Exception, match="returns observations of 45 dims"):
        preflight.check_env_and_features("SipoTestFlatBlackjack-v0", {}, [45])
