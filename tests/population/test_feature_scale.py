"""The population's feature scale: chosen once after policy 1, recorded, given to policies 2..M, reused on resume.

Two tiny 2-policy populations: Navigation2D (its observation space is bounded: the scale is the arena)
and the same env declared unbounded, as many PyPI envs are (the scale is then the range policy 1's
learner logged while it trained, widened to hold archive 1).
"""

import json
import os

import gymnasium as gym
import numpy as np
import pytest

from rllib_sipo.archives.format import read_archive
from rllib_sipo.diversity.feature_scale import FEATURE_SCALE, SOURCE_OBSERVATION_SPACE, SOURCE_POLICY_1_TRAINING
from rllib_sipo.population import driver
from rllib_sipo.population import feature_scale as FS
from rllib_sipo.population import manifest as M
from rllib_sipo.population.calibration_report import run_directory_report
from tests.tiny import TINY

STOP = {"num_env_steps_sampled_lifetime": 400}
UNBOUNDED = "test-unbounded-navigation"
MINMAX = {**TINY, "feature_normalization": "minmax"}


def make_unbounded_navigation(env_config):
    """Navigation2D whose observation space says nothing about its extent (``Box(-inf, inf)``)."""
    from rllib_sipo.envs.navigation import Navigation2D

    env = Navigation2D(**{k: v for k, v in dict(env_config).items()})
    env.observation_space = gym.spaces.Box(-np.inf, np.inf, env.observation_space.shape, np.float32)
    return env


@pytest.fixture(scope="module")
def unbounded_env(ray_session):
    from ray.tune.registry import register_env

    register_env(UNBOUNDED, make_unbounded_navigation)
    return UNBOUNDED


def _results(run_dir, record):
    path = os.path.join(run_dir, record[M.TRIAL_PATH], "result.json")
    with open(path) as handle:
        return [json.loads(line)["sipo"] for line in handle if line.strip()]


def test_a_bounded_observation_space_is_the_scale(ray_session, tmp_path):
    run_dir = str(tmp_path / "run")
    result = driver.train_population(dict(MINMAX), 2, run_dir, STOP, archive_episodes=4, progress_output=False)
    scale = result.manifest[FEATURE_SCALE]
    assert scale == {"low": [-1.0, -1.0], "high": [1.0, 1.0], "source": SOURCE_OBSERVATION_SPACE}
    policy_1, policy_2 = result.manifest[M.POLICIES]
    assert "feature_bounds" not in policy_1[M.CONFIG]
    assert policy_2[M.CONFIG]["feature_bounds"] == [[-1.0, -1.0], [1.0, 1.0]]
    assert any(e[M.EVENT_NAME] == FS.EVENT_FEATURE_SCALE for e in policy_1[M.EVENTS])


@pytest.mark.slow
def test_an_unbounded_space_takes_policy_1s_training_range_and_a_resume_reuses_it(unbounded_env, tmp_path, monkeypatch):
    run_dir = str(tmp_path / "run")
    config = {**MINMAX, "env": unbounded_env}
    result = driver.train_population(dict(config), 2, run_dir, STOP, archive_episodes=4, progress_output=False)
    scale = result.manifest[FEATURE_SCALE]
    assert scale["source"] == SOURCE_POLICY_1_TRAINING
    policy_1, policy_2 = result.manifest[M.POLICIES]
    # The union of every iteration's logged range and archive 1's states.
    iterations = _results(run_dir, policy_1)
    assert len(iterations) == 2 and all("feature_low_0" in r for r in iterations)
    archive = read_archive(os.path.join(run_dir, policy_1[M.ARCHIVE_PATH])).features
    for d in range(2):
        want_low = min(min(r[f"feature_low_{d}"] for r in iterations), float(archive[:, d].min()))
        want_high = max(max(r[f"feature_high_{d}"] for r in iterations), float(archive[:, d].max()))
        assert scale["low"][d] == pytest.approx(want_low)
        assert scale["high"][d] == pytest.approx(want_high)
        assert scale["high"][d] - scale["low"][d] > 0
    assert policy_2[M.CONFIG]["feature_bounds"] == [scale["low"], scale["high"]]
    # Policy 2 itself normalized with the scale (its learner has archives, so it logs no range of its own).
    assert not any("feature_low_0" in r for r in _results(run_dir, policy_2))

    # A resume that adds a policy reuses the recorded scale: choosing it again would fail here.
    def chosen_again(*args, **kwargs):
        raise AssertionError("the feature scale was chosen again on resume")

    monkeypatch.setattr(FS, "population_feature_scale", chosen_again)
    resumed = driver.train_population(dict(config), 3, run_dir, STOP, archive_episodes=4, progress_output=False)
    assert resumed.manifest[FEATURE_SCALE] == scale
    assert resumed.manifest[M.POLICIES][2][M.CONFIG]["feature_bounds"] == [scale["low"], scale["high"]]
    # `rllib-sipo calibrate` measures in the same units: its D matrix is what the scaled config gives.
    report = run_directory_report(run_dir)
    assert "3 archive(s)" in report


def test_explicit_bounds_none_normalization_and_pbt_leave_the_scale_to_the_user():
    assert FS.needs_feature_scale({"feature_normalization": "minmax"})
    assert FS.needs_feature_scale({})
    assert not FS.needs_feature_scale({"feature_normalization": "none"})
    assert not FS.needs_feature_scale({"feature_bounds": [[0.0], [1.0]]})
    assert not FS.needs_feature_scale({"diversity_measure": "ce"})
    assert not FS.needs_feature_scale({"pbt_members": 3})
    data = {FEATURE_SCALE: {"low": [0.0], "high": [2.0], "source": SOURCE_POLICY_1_TRAINING}}
    assert FS.scaled({"delta": 1.0}, data) == {"delta": 1.0, "feature_bounds": [[0.0], [2.0]]}
    assert FS.scaled({"delta": 1.0}, {}) == {"delta": 1.0}
