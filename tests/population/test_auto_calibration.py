"""delta='auto' / alpha='auto' through the population driver: chosen once after policy 1, recorded,
shown, fixed on resume; constraint diagnostics in the manifest and the summary table.

Seen failing: with _base_for ignoring the calibration, policy 2's recorded delta is 'auto' and the
config build fails; with the calibration recomputed on every call (no manifest check), the resume
test sees a second 'calibrated' event.
"""

import json
import os

import pytest

from rllib_sipo.diversity.diagnostics import CONSTRAINT_STATES
from rllib_sipo.population import driver, progress
from rllib_sipo.population import manifest as M
from rllib_sipo.population.calibration import (
    AUTO_DEFAULTS,
    AUTO_MEASURE_DEFAULTS,
    CALIBRATION,
    EVENT_CALIBRATED,
    auto_calibration,
    trial_returns,
    with_auto_defaults,
)
from rllib_sipo.population.constraints import CONSTRAINT_KEY, EVENT_CONSTRAINT
from rllib_sipo.population.experiment import build_sipo_config
from tests.tiny import TINY

STOP = {"num_env_steps_sampled_lifetime": 400}
KWARGS = dict(archive_episodes=6, checkpoint_frequency=1, progress_output=False)


def manifest_of(run_dir):
    with open(os.path.join(run_dir, M.MANIFEST_FILE)) as handle:
        return json.load(handle)


@pytest.fixture(scope="module")
def auto_run(ray_session, tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("auto") / "run")
    config = dict(TINY, delta="auto", alpha="auto")
    driver.train_population(config, 2, run_dir, STOP, **KWARGS)
    return run_dir, config


def test_chosen_once_after_policy_1_and_used_by_policy_2(auto_run):
    run_dir, _ = auto_run
    manifest = manifest_of(run_dir)
    calibration = manifest[CALIBRATION]
    first, second = manifest[M.POLICIES]
    assert first[M.CONFIG]["delta"] == "auto"  # policy 1 trains without a constraint
    assert second[M.CONFIG]["delta"] == calibration["delta"] < 0  # paper RBF form: D <= 0
    assert second[M.CONFIG]["alpha"] == calibration["alpha"] > 0
    # The recorded values are the rule applied to archive 1 and policy 1's returns, recomputed here.
    archive = os.path.join(run_dir, first[M.ARCHIVE_PATH])
    probe = build_sipo_config({**with_auto_defaults(TINY), "delta": 1.0, "alpha": 1.0, "archives": [archive]})
    again = auto_calibration(probe, archive, policy_returns=trial_returns(os.path.join(run_dir, first[M.TRIAL_PATH])))
    assert again.delta == pytest.approx(calibration["delta"]) and again.alpha == pytest.approx(calibration["alpha"])
    # What delta: auto chose for the settings TINY leaves out (a test below: a value the user writes wins).
    # (TINY scores episode ends: one state per episode, so the aggregate is left to the default.)
    for name in ("multiplier_lr", "multiplier_lr_scale"):
        assert first[M.CONFIG][name] == second[M.CONFIG][name] == AUTO_DEFAULTS[name]
    assert "diversity_aggregate" not in second[M.CONFIG]
    events = [e for e in first[M.EVENTS] if e[M.EVENT_NAME] == EVENT_CALIBRATED]
    assert len(events) == 1 and "delta=" in events[0][M.EVENT_DETAIL] and "rule" in events[0][M.EVENT_DETAIL].lower()


def test_constraint_diagnosis_in_manifest_events_and_summary(auto_run):
    run_dir, _ = auto_run
    manifest = manifest_of(run_dir)
    second = manifest[M.POLICIES][1]
    assert set(second[CONSTRAINT_KEY]) == {"1"} and second[CONSTRAINT_KEY]["1"] in CONSTRAINT_STATES
    assert any(e[M.EVENT_NAME] == EVENT_CONSTRAINT and "constraint 1" in e[M.EVENT_DETAIL] for e in second[M.EVENTS])
    table = progress.population_table(manifest)
    assert "constraint" in table and second[CONSTRAINT_KEY]["1"] in table
    assert "calibrated after policy 1: delta=" in table and "rule:" in table


def test_resume_keeps_the_calibration(auto_run):
    run_dir, config = auto_run
    before = manifest_of(run_dir)[CALIBRATION]
    driver.train_population(config, 2, run_dir, STOP, **KWARGS)
    manifest = manifest_of(run_dir)
    assert manifest[CALIBRATION] == before
    first = manifest[M.POLICIES][0]
    assert sum(e[M.EVENT_NAME] == EVENT_CALIBRATED for e in first[M.EVENTS]) == 1


def test_auto_in_a_config_with_archives_is_refused(auto_run):
    run_dir, _ = auto_run
    archive = os.path.join(run_dir, "archives", "archive_1.parquet")
    with pytest.raises(ValueError, match="delta='auto' is invalid: 'auto' is chosen by the population driver"):
        build_sipo_config({**TINY, "delta": "auto", "archives": [archive]}).validate()


def test_calibrate_command_prints_matrix_spreads_suggestion_and_verdicts(auto_run, capsys, tmp_path):
    from rllib_sipo.cli import main

    run_dir, _ = auto_run
    assert main(["calibrate", run_dir]) == 0
    out = capsys.readouterr().out
    calibration = manifest_of(run_dir)[CALIBRATION]
    assert "| archive 1 | - |" in out and "| archive 2 |" in out  # the 2 x 2 D matrix
    assert "self-spread" in out and "policy 2 vs archive 1:" in out and "policy 1 vs archive 2:" in out
    assert f"suggested: delta={progress.fmt(calibration['delta'], 4)} (archive 1)" in out
    assert f"alpha={progress.fmt(calibration['alpha'], 4)}" in out
    assert main(["calibrate", str(tmp_path / "nothing")]) == 2
    assert "has no population.json" in capsys.readouterr().err


def test_auto_defaults_fill_only_what_the_user_left_out():
    user = {"delta": "auto", "multiplier_lr_scale": "delta", "multiplier_lr": 2.0, "diversity_aggregate": "mean"}
    filled = with_auto_defaults(user)
    # The user wrote part of the dual step, so auto leaves the rest of it (multiplier_decrease_scale) alone.
    dual_step_left_alone = {k: v for k, v in AUTO_DEFAULTS.items() if k != "multiplier_decrease_scale"}
    assert filled == {**dual_step_left_alone, **AUTO_MEASURE_DEFAULTS["rbf"], **user}
    assert filled["alpha"] == "auto" and filled["multiplier_lr"] == 2.0 and filled["diversity_aggregate"] == "mean"
    assert filled["rbf_reward_form"] == "paper"
    assert user == {
        "delta": "auto",
        "multiplier_lr_scale": "delta",
        "multiplier_lr": 2.0,
        "diversity_aggregate": "mean",
    }
    # A multiplier_lr written alone keeps its absolute scale (the navigation examples' 0.5 and 2.0 with delta: auto).
    alone = with_auto_defaults({"delta": "auto", "multiplier_lr": 2.0})
    assert (
        "multiplier_lr_scale" not in alone
        and "multiplier_decrease_scale" not in alone
        and alone["multiplier_lr"] == 2.0
    )
    assert (
        with_auto_defaults({"delta": "auto"})["multiplier_decrease_scale"] == AUTO_DEFAULTS["multiplier_decrease_scale"]
    )
    # Per measure: SIPO-RBF the paper form summed over the episode, SIPO-WD the mean reward per step.
    assert alone["rbf_reward_form"] == "paper" and alone["diversity_aggregate"] == "sum"
    wd = with_auto_defaults({"delta": "auto", "diversity_measure": "wd"})
    assert wd["diversity_aggregate"] == "mean" and "rbf_reward_form" not in wd
    # The navigation examples' --auto rows: episode-end scoring and their own multiplier_lr: only alpha is filled.
    navigation = {"delta": "auto", "multiplier_lr": 0.5, "intrinsic_reward_at": "episode_end"}
    assert with_auto_defaults(navigation) == {**navigation, "alpha": "auto"}
    for config in (
        {"delta": 1.0},
        {"delta": "auto", "diversity_measure": "ce"},
        {"delta": "auto", "constraint_mode": "filter"},
    ):
        assert with_auto_defaults(config) == config
    # A hand-set alpha stays; the other defaults still apply.
    assert with_auto_defaults({"delta": "auto", "alpha": 0.3})["alpha"] == 0.3


def _zero_reward_navigation(env_config):
    """Navigation2D whose reward is always 0: a policy 1 whose return never rises, nothing for alpha to balance."""
    import gymnasium as gym

    from rllib_sipo.envs import Navigation2D

    return gym.wrappers.TransformReward(Navigation2D(**env_config), lambda reward: 0.0)


def test_nothing_to_calibrate_from_stops_with_the_fix_and_keeps_policy_1(ray_session, tmp_path):
    from ray.tune.registry import register_env

    register_env("ZeroRewardNavigation", _zero_reward_navigation)
    run_dir = str(tmp_path / "run")
    config = dict(TINY, env="ZeroRewardNavigation", delta="auto", alpha="auto")
    with pytest.raises(driver.CalibrationFailed, match="(?s)never rose.*Policy 1 is kept.*another run directory"):
        driver.train_population(config, 2, run_dir, STOP, **KWARGS)
    first, *later = manifest_of(run_dir)[M.POLICIES]
    assert first[M.STATUS] == M.STATUS_FINISHED and all(r[M.STATUS] != M.STATUS_FINISHED for r in later)
    assert not manifest_of(run_dir).get(CALIBRATION)


@pytest.mark.slow
def test_calibrate_suggests_the_alpha_that_sipo_wd_auto_chose(ray_session, tmp_path, capsys):
    """SIPO-WD's balance runs to the far-corner ``D`` in ``auto`` and in ``rllib-sipo calibrate`` alike (one
    function, ``balance_points``): the command's suggestion is the recorded alpha."""
    from rllib_sipo.cli import main

    run_dir = str(tmp_path / "wd")
    config = dict(TINY, diversity_measure="wd", intrinsic_reward_at="every_step", delta="auto", alpha="auto")
    driver.train_population(config, 2, run_dir, STOP, **KWARGS)
    calibration = manifest_of(run_dir)[CALIBRATION]
    assert calibration["balance_to"] >= calibration["delta"] and calibration["balance_level"] == calibration["level"]
    assert main(["calibrate", run_dir]) == 0
    assert f"alpha={progress.fmt(calibration['alpha'], 4)}" in capsys.readouterr().out
