"""Slow learning tests: real populations must find different strategies. Run with `pytest -m slow`."""

import os

import pytest

from rllib_sipo.envs import Navigation2D
from rllib_sipo.evaluation.archive_landmarks import archive_main_landmark
from rllib_sipo.population import manifest as M
from rllib_sipo.population.driver import train_population
from rllib_sipo.population.experiment import load_experiment_file
from tests import two_route_grid as TWO_ROUTE_GRID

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


GRID_STOP = {"num_env_steps_sampled_lifetime": TWO_ROUTE_GRID.STEPS_PER_POLICY}


def _grid_routes(run_dir, manifest):
    """Each policy's most common route among its archive episodes that reached the goal (own_envs' rule)."""
    from benchmarks.own_envs import TASKS, policy_strategies, policy_strategy

    task = TASKS["two-route-grid"]
    return [
        policy_strategy(policy_strategies(task, os.path.join(run_dir, record[M.ARCHIVE_PATH])))
        for record in manifest[M.POLICIES]
    ]


@pytest.mark.slow
def test_defaults_take_another_route_where_repeated_ppo_repeats(ray_session, tmp_path):
    """On a grid whose three routes share start and goal, SIPO-RBF with only ``diversity_features`` and
    ``delta: auto`` sends policy 2 along another route than policy 1; with ``alpha = 0`` it repeats it."""
    from ray.tune.registry import register_env

    from tests.two_route_grid import TwoRouteGrid

    register_env("TwoRouteGrid", TwoRouteGrid)
    routes = {}
    for name, settings in (("sipo", {"delta": "auto"}), ("ppo", {"delta": 1.0, "alpha": 0.0})):
        run_dir = str(tmp_path / name)
        config = {"env": "TwoRouteGrid", **TWO_ROUTE_GRID.PPO_SETTINGS, **settings, "seed": 0}
        result = train_population(
            config, TWO_ROUTE_GRID.NUM_POLICIES, run_dir, GRID_STOP, archive_episodes=20, progress_output=False
        )
        routes[name] = _grid_routes(run_dir, result.manifest)
    assert routes["ppo"][0] == routes["ppo"][1] != "none", routes
    assert routes["sipo"][0] != routes["sipo"][1] and "none" not in routes["sipo"], routes
