"""Slow learning tests: real populations must find different strategies. Run with `pytest -m slow`."""

import os

import pytest

from rllib_sipo.envs import Navigation2D
from rllib_sipo.evaluation.archive_landmarks import archive_main_landmark
from rllib_sipo.population import manifest as M
from rllib_sipo.population.driver import train_population
from rllib_sipo.population.experiment import load_experiment_file

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _landmarks(run_dir, record, env):
    return archive_main_landmark(os.path.join(run_dir, record[M.ARCHIVE_PATH]), env)


@pytest.mark.slow
def test_quick_navigation_population_reaches_three_landmarks(ray_session, tmp_path):
    """The README's main job: 3 SIPO-RBF policies end on 3 different landmarks (seed 0)."""
    spec = load_experiment_file(os.path.join(REPO, "tuned_examples", "navigation_quick.yaml"))
    run_dir = str(tmp_path / "quick")
    result = train_population(spec.config, spec.settings.num_policies, run_dir, spec.stop, progress_output=False)
    env = Navigation2D(**spec.config["env_config"])
    found = [_landmarks(run_dir, record, env) for record in result.manifest[M.POLICIES]]
    assert len(set(found)) == 3, found


@pytest.mark.slow
def test_sipo_beats_repeated_ppo_on_four_landmarks(ray_session, tmp_path):
    """SIPO-RBF (tuned example, half budget) finds more landmarks than the same driver with alpha = 0."""
    spec = load_experiment_file(os.path.join(REPO, "tuned_examples", "navigation_4_rbf.yaml"))
    stop = {"num_env_steps_sampled_lifetime": 80000}
    found = {}
    for alpha in (spec.config["alpha"], 0.0):
        run_dir = str(tmp_path / f"alpha_{alpha}")
        config = {**spec.config, "alpha": alpha}
        result = train_population(config, 4, run_dir, stop, progress_output=False)
        env = Navigation2D(**spec.config["env_config"])
        found[alpha] = len({_landmarks(run_dir, r, env) for r in result.manifest[M.POLICIES]} - {-1})
    assert found[spec.config["alpha"]] >= 3
    assert found[spec.config["alpha"]] >= found[0.0]
