"""``rllib-sipo evaluate``: rollouts of every policy of a run, the report's numbers, and its plots.

One tiny 2-policy Navigation2D population is trained once per module (in-process, like
``tests/test_driver.py``); the command runs on it as a subprocess (what a user types). The measure
helpers are checked on hand-made rollouts with hand-computed values.
"""

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from rllib_sipo import cli
from rllib_sipo.evaluation import plots
from rllib_sipo.evaluation import report as R
from rllib_sipo.evaluation import rollouts as E
from rllib_sipo.population import driver
from rllib_sipo.population import manifest as M
from tests.tiny import TINY
from tests.tiny import TINY_MAX_EPISODE_STEPS as MAX_STEPS

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
STOP = {"num_env_steps_sampled_lifetime": 400}


def tree_digest(path, skip=()):
    digest = hashlib.sha256()
    for root, dirs, names in os.walk(path):
        dirs[:] = sorted(d for d in dirs if os.path.join(root, d) not in skip)
        for name in sorted(names):
            full = os.path.join(root, name)
            digest.update(os.path.relpath(full, path).encode())
            with open(full, "rb") as handle:
                digest.update(handle.read())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def population(ray_session, tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("evaluate") / "run")
    driver.train_population(
        dict(TINY), 2, run_dir, STOP, archive_episodes=4, checkpoint_frequency=1, progress_output=False
    )
    return run_dir


@pytest.fixture(scope="module")
def evaluated(population, tmp_path_factory):
    """The run directory moved elsewhere (manifest paths are relative), then `rllib-sipo evaluate` on it."""
    moved = str(tmp_path_factory.mktemp("moved") / "run")
    shutil.copytree(population, moved)
    before = tree_digest(moved)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    result = subprocess.run(
        [sys.executable, "-m", "rllib_sipo", "evaluate", moved, "--episodes", "3", "--explore"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    with open(os.path.join(moved, R.REPORT_DIR, R.REPORT_JSON)) as handle:
        report = json.load(handle)
    return moved, report, result, before


def test_report_has_every_policy_with_its_episodes(evaluated):
    run_dir, report, result, _ = evaluated
    assert report[R.KIND_KEY] == R.KIND and report[R.SETTINGS][R.EPISODES] == 3 and report[R.SETTINGS][R.EXPLORE]
    entries = report[R.POLICIES]
    assert [e[R.POLICY] for e in entries] == [1, 2]
    with open(os.path.join(run_dir, M.MANIFEST_FILE)) as handle:
        records = json.load(handle)[M.POLICIES]
    for entry, record in zip(entries, records):
        assert entry[R.EPISODES] == 3 and len(entry[R.RETURNS]) == 3 and len(entry[R.LENGTHS]) == 3
        assert entry[R.CHECKPOINT_PATH] == record[M.CHECKPOINT_PATH]
        counts = entry[R.LANDMARK_COUNTS]
        assert sum(counts.values()) == 3 and set(counts) <= {"0", "1", "2", E.NO_LANDMARK_LABEL}
        reached = 3 - counts.get(E.NO_LANDMARK_LABEL, 0)
        # Navigation2D: reward 1 exactly on the step that touches a landmark, which ends the episode;
        # otherwise the episode runs to the step limit.
        assert entry[R.SUCCESS_RATE] == pytest.approx(reached / 3)
        assert sorted(entry[R.RETURNS]) == sorted([1.0] * reached + [0.0] * (3 - reached))
        for episode_return, length in zip(entry[R.RETURNS], entry[R.LENGTHS]):
            assert 1 <= length <= MAX_STEPS and (episode_return == 1.0 or length == MAX_STEPS)
        assert entry[R.RETURN_MEAN] == pytest.approx(np.mean(entry[R.RETURNS]))
        assert entry[R.LENGTH_MEAN] == pytest.approx(np.mean(entry[R.LENGTHS]))
        assert entry[R.TRAINING][M.LAMBDA] == (record[M.LAMBDA] or {})
    assert set(entries[1][R.TRAINING][M.LAMBDA]) == {"1"} and entries[0][R.TRAINING][M.LAMBDA] == {}
    assert "| 1 |" in result.stdout and "report written to" in result.stdout


def test_diversity_matrices_and_population_diversity(evaluated):
    _, report, _, _ = evaluated
    diversity = report[R.DIVERSITY]
    assert diversity[R.MATRIX_POLICIES] == [1, 2]
    for key in (R.ALL_STATES, R.FINAL_STATES):
        matrix = np.asarray(diversity[key][R.MATRIX])
        assert matrix.shape == (2, 2)
        np.testing.assert_array_equal(np.diag(matrix), 0.0)
        np.testing.assert_array_equal(matrix, matrix.T)
        assert matrix[0, 1] > 0.0
    kernel = np.asarray(report[R.POPULATION_DIVERSITY][R.KERNEL_MATRIX])
    np.testing.assert_allclose(np.diag(kernel), 1.0)
    assert 0.0 < kernel[0, 1] < 1.0
    assert report[R.POPULATION_DIVERSITY][R.DET_K] == pytest.approx(1.0 - kernel[0, 1] ** 2, rel=1e-9)
    assert report[R.POPULATION_DIVERSITY][R.SIGMA_HAT] == E.DEFAULT_SIGMA_HAT
    assert report[R.LANDMARKS][R.NUM_LANDMARKS] == 3


def test_learning_curves_are_the_trial_results(evaluated):
    run_dir, report, _, _ = evaluated
    curves = report[R.LEARNING_CURVES]
    assert set(curves) == {"1", "2"}
    with open(os.path.join(run_dir, M.MANIFEST_FILE)) as handle:
        records = json.load(handle)[M.POLICIES]
    for record in records:
        curve = curves[str(record[M.POLICY])]
        assert len(curve[R.ENV_STEPS]) == record[M.TRAINING_ITERATIONS] == 2
        assert curve[R.ENV_STEPS][-1] == record[M.ENV_STEPS] == 400
        assert curve[R.RETURN][-1] == pytest.approx(record[M.FINAL_RETURN])
        assert curve[R.DELTA] == -0.1
    assert curves["1"][R.LAMBDA] == {} and set(curves["2"][R.LAMBDA]) == {"1"}
    assert curves["2"][R.LAMBDA]["1"][-1] == pytest.approx(records[1][M.LAMBDA]["1"])
    assert curves["2"][R.D]["1"][-1] == pytest.approx(records[1][M.DIVERSITY]["1"])


def test_plots_exist_and_are_real_images_and_nothing_else_changed(evaluated):
    import matplotlib.image

    run_dir, report, _, before = evaluated
    report_dir = os.path.join(run_dir, R.REPORT_DIR)
    assert report[R.PLOTS] == {
        "trajectories": R.TRAJECTORIES_PNG,
        "visitation_heatmaps": R.VISITATION_PNG,
        "diversity_matrix": R.DIVERSITY_PNG,
        "learning_curves": R.LEARNING_CURVES_PNG,
    }
    for name in report[R.PLOTS].values():
        path = os.path.join(report_dir, name)
        assert os.path.getsize(path) > 15_000, name
        image = matplotlib.image.imread(path)
        assert image.shape[0] > 400 and image.shape[1] > 400 and image.shape[2] in (3, 4), (name, image.shape)
        assert image[..., :3].std() > 0.05, f"{name} is blank"
    markdown = open(os.path.join(report_dir, R.REPORT_MD)).read()
    for name in report[R.PLOTS].values():
        assert f"]({name})" in markdown
    assert "| π1 |" in markdown and "| π2 |" in markdown and "det(K) =" in markdown
    # Only the report directory was written.
    assert tree_digest(run_dir, skip=(report_dir,)) == before


def test_greedy_rollouts_use_the_trained_weights(population):
    """The greedy first action equals the mean action of the exactly restored algorithm's module."""
    import torch
    from ray.rllib.algorithms.algorithm import Algorithm
    from ray.rllib.core.columns import Columns

    evaluation = E.evaluate_population(population, episodes=2, explore=False, policies=[2])
    (rollouts,) = evaluation.rollouts
    assert rollouts.policy == 2 and rollouts.num_episodes == 2
    np.testing.assert_array_equal(rollouts.features[0], rollouts.features[1])  # greedy + fixed start
    record = evaluation.manifest[M.POLICIES][1]
    algo = Algorithm.from_checkpoint(os.path.join(population, record[M.CHECKPOINT_PATH]))
    try:
        module = algo.get_module()
        from rllib_sipo.envs import Navigation2D

        env = Navigation2D(**TINY["env_config"])
        obs, _ = env.reset()
        with torch.no_grad():
            out = module.forward_inference({Columns.OBS: torch.as_tensor(obs[None])})
        mean = out[Columns.ACTION_DIST_INPUTS][0, :2].numpy()
    finally:
        algo.stop()
    expected = np.clip(obs[:2] + 0.1 * np.clip(mean, -1, 1), -0.95, 0.95)
    np.testing.assert_allclose(rollouts.positions[0][1, 0], expected, atol=1e-5)


def test_bad_run_directories_name_the_path_the_rule_and_the_fix(population, tmp_path, capsys):
    assert cli.main(["evaluate", str(tmp_path)]) == cli.EXIT_BAD_INPUT
    error = capsys.readouterr().err
    assert os.path.join(str(tmp_path), M.MANIFEST_FILE) in error and "does not exist" in error
    assert "<storage-path>/<experiment name>" in error
    parent = os.path.dirname(population)
    assert cli.main(["evaluate", parent]) == cli.EXIT_BAD_INPUT
    assert f"pass one of them, e.g. {population}" in capsys.readouterr().err
    assert cli.main(["evaluate", population, "--policies", "7"]) == cli.EXIT_BAD_INPUT
    assert "policies [7] are not in this run" in capsys.readouterr().err
    with pytest.raises(E.EvaluationError, match=r"episodes=0 is invalid"):
        E.evaluate_population(population, episodes=0)
    with pytest.raises(E.EvaluationError, match=r"sigma_hat=0.0 is invalid"):
        R.write_report(population, sigma_hat=0.0)


def test_a_copied_run_directory_is_named_as_passed_not_as_recorded(population, evaluated, tmp_path):
    """Seen failing without ``Manifest.load`` replacing the recorded run_dir: the message named ``population``."""
    moved, report, result, _ = evaluated
    assert report[R.RUN_DIR] == moved
    with open(os.path.join(moved, R.REPORT_DIR, R.REPORT_MD)) as handle:
        assert population not in handle.read() + json.dumps(report) + result.stdout
    copy = str(tmp_path / "copy")
    shutil.copytree(population, copy, ignore=shutil.ignore_patterns("report"))
    with open(os.path.join(copy, M.MANIFEST_FILE)) as handle:
        data = json.load(handle)
    for record in data[M.POLICIES]:
        record[M.STATUS] = M.STATUS_RUNNING
    with open(os.path.join(copy, M.MANIFEST_FILE), "w") as handle:
        json.dump(data, handle)
    with pytest.raises(E.EvaluationError, match="No finished policy") as error:
        E.finished_records(E.load_manifest(copy))
    assert copy in str(error.value) and population not in str(error.value)


def test_no_plots_replaces_only_the_report_files(evaluated, tmp_path):
    run_dir, _, _, _ = evaluated
    report_dir = str(tmp_path / "custom")
    os.makedirs(report_dir)
    with open(os.path.join(report_dir, R.DIVERSITY_PNG), "w") as handle:
        handle.write("stale plot of an earlier report")
    with open(os.path.join(report_dir, "notes.txt"), "w") as handle:
        handle.write("mine")
    result = R.write_report(run_dir, episodes=1, report_dir=report_dir, plots=False, policies=[1])
    assert sorted(os.listdir(report_dir)) == ["notes.txt", R.REPORT_JSON, R.REPORT_MD]
    assert [e[R.POLICY] for e in result.report[R.POLICIES]] == [1] and result.report[R.PLOTS] == {}
    assert not any("Greedy" in note for note in result.report[R.NOTES])  # one episode: nothing repeated


# --- measures on hand-made rollouts -----------------------------------------------------------------


def _rollouts(policy, trajectories, landmarks=None):
    trajectories = [np.asarray(t, dtype=float) for t in trajectories]
    return E.PolicyRollouts(
        policy=policy,
        checkpoint_path="",
        returns=np.zeros(len(trajectories)),
        lengths=np.asarray([len(t) - 1 for t in trajectories]),
        terminated=np.zeros(len(trajectories), bool),
        features=trajectories,
        positions=[t[:, None, :] for t in trajectories],
        landmarks=landmarks,
    )


def test_mean_emd_matrix_by_hand():
    a = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    b, c = a + [0.0, 1.0], a + [2.0, 0.0]
    matrix = E.mean_emd_matrix([a, b, c], max_states=None)
    # a -> b: every state moves 1 up (3 / 3). a -> c on one line: sorted matching, 2 + 2 + 2 = 6 (keeping
    # the overlap (2, 0) and moving (0, 0), (1, 0) to (3, 0), (4, 0) also costs 3 + 3): 6 / 3 = 2.
    # b -> c: the sorted matching, 3 x sqrt(2^2 + 1) (any crossing costs more, e.g. 1 + sqrt(5) + sqrt(17)).
    np.testing.assert_allclose(matrix, [[0, 1, 2], [1, 0, math.sqrt(5)], [2, math.sqrt(5), 0]], rtol=1e-12)
    # Unequal sizes are compared whole (and each subsampled to max_states): 50 copies of one point
    # against 7 copies of a point 3 away cost 3 per matched state.
    for max_states in (None, 5, 20):
        matrix = E.mean_emd_matrix([np.zeros((50, 2)), np.full((7, 2), [3.0, 0.0])], max_states=max_states)
        np.testing.assert_allclose(matrix, [[0, 3], [3, 0]], rtol=1e-12)
    # Whole sets of unequal sizes: W1 between {0, 1} (1/2 each) and {0, 0.5, 1} (1/3 each) is 1/6
    # (move 1/6 from each end to the middle, 1/2 away), i.e. state_emd = min(2, 3) / 6.
    line = np.array([[0.0], [1.0]])
    matrix = E.mean_emd_matrix([line, np.array([[0.0], [0.5], [1.0]])], max_states=None)
    np.testing.assert_allclose(matrix, [[0, 1 / 6], [1 / 6, 0]], rtol=1e-9)
    with pytest.raises(E.EvaluationError, match="max_states=0"):
        E.mean_emd_matrix([a, a], max_states=0)


def test_population_kernel_averages_episode_pairs():
    near = _rollouts(1, [[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [1.0, 0.0]]])
    far = _rollouts(2, [[[0.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0], [5.0, 5.0]]])
    kernel = E.population_kernel([near, far], sigma_hat=1.0)
    # Pair 1: identical -> 1. Pair 2: h=0 equal, h=1 at distance 1 (h=2 dropped: no partner) -> (1 + e^-1/2)/2.
    expected = (1.0 + (1.0 + math.exp(-0.5)) / 2.0) / 2.0
    np.testing.assert_allclose(kernel, [[1.0, expected], [expected, 1.0]], rtol=1e-12)


def test_landmark_counts_main_landmark_and_distinct_count():
    first = _rollouts(1, [[[0, 0]]] * 4, landmarks=["2", "none", "2", "0"])
    second = _rollouts(2, [[[0, 0]]] * 2, landmarks=["0", "2"])  # a tie: the lowest label wins
    third = _rollouts(3, [[[0, 0]]], landmarks=["none"])
    assert first.landmark_counts() == {"0": 1, "2": 2, "none": 1}
    assert [E.main_landmark(r) for r in (first, second, third)] == ["2", "0", None]
    assert E.distinct_main_landmarks([first, second, third]) == 2
    assert E.distinct_main_landmarks([first, _rollouts(4, [[[0, 0]]])]) is None
    assert E.landmark_label_text("agent_0=1,agent_1=-") == "agent_0→L1 agent_1→-"


def test_learning_curve_plot_draws_delta_and_one_line_per_archive():
    curves = [
        E.LearningCurve(1, [100.0, 200.0], [0.1, 0.5], {}, {}, 0.3),
        E.LearningCurve(2, [100.0, 200.0], [0.2, 0.6], {"1": [0.0, 0.4]}, {"1": [0.1, 0.35]}, 0.3),
        E.LearningCurve(
            3, [100.0, 200.0], [0.2, 0.7], {"1": [0.1, 0.2], "2": [0.3, 0.0]}, {"1": [0.5, 0.6], "2": [0.2, 0.4]}, 0.3
        ),
    ]
    fig = plots.plot_learning_curves(curves)
    returns, lambdas, diversities = fig.axes
    assert [line.get_label() for line in returns.lines if line.get_label().startswith("policy")] == [
        "policy 1",
        "policy 2",
        "policy 3",
    ]
    lambda_lines = [line for line in lambdas.lines if line.get_label().startswith("$")]
    # lambda_1 of policy 2; lambda_1 and lambda_2 of policy 3.
    assert [line.get_label() for line in lambda_lines] == ["$\\lambda_{1}$", "$\\lambda_{1}$", "$\\lambda_{2}$"]
    # Policy 3's lambda_2 sits on the third segment of the cumulative axis (200 + 200 + x).
    assert any(
        list(line.get_xdata()) == [500.0, 600.0] and list(line.get_ydata()) == [0.3, 0.0] for line in lambda_lines
    )
    horizontal = [
        line for line in diversities.lines if len(set(line.get_ydata())) == 1 and line.get_linestyle() == "--"
    ]
    assert len(horizontal) == 1 and horizontal[0].get_ydata()[0] == 0.3


def test_trajectory_plot_draws_every_landmark_and_episode():
    layout = E.EnvLayout(
        "Navigation2D", E.ENV_NAVIGATION, {}, [[-1, 1], [-1, 1]], [[0.5, 0.5], [-0.5, 0.5], [0.0, -0.6]], 0.1, 0.05
    )
    rollouts = [
        _rollouts(1, [[[0, 0], [0.3, 0.3], [0.4, 0.4]]] * 2, landmarks=["0", "0"]),
        _rollouts(2, [[[0, 0], [-0.3, 0.3]]], landmarks=["1"]),
    ]
    evaluation = E.PopulationEvaluation("run", {}, layout, rollouts, 2, False, 0, {})
    fig = plots.plot_trajectories(evaluation)
    ax = fig.axes[0]
    circles = [p for p in ax.patches if p.get_radius() == pytest.approx(0.1)]
    assert sorted(tuple(np.round(c.center, 6)) for c in circles) == [(-0.5, 0.5), (0.0, -0.6), (0.5, 0.5)]
    paths = [line for line in ax.lines if len(line.get_xdata()) > 1]
    assert len(paths) == 3  # two episodes of policy 1, one of policy 2
    assert {t.get_text() for t in ax.texts} >= {"L0", "L1", "L2"}
    assert "policy 1: L0 2/2" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_grid_world_heatmap_counts_visits_per_cell():
    layout = E.EnvLayout("GridWorld", E.ENV_GRID, {"size": 3}, [[-0.5, 2.5], [-0.5, 2.5]], grid_size=3)
    # One episode down the left edge, then right along the bottom: 5 cells, each visited once.
    path = [[0, 2], [0, 1], [0, 0], [1, 0], [2, 0]]
    evaluation = E.PopulationEvaluation(
        "run", {}, layout, [_rollouts(1, [path]), _rollouts(2, [path[:3]])], 1, False, 0, {}
    )
    fig = plots.plot_visitation_heatmaps(evaluation)
    first = fig.axes[0].collections[0].get_array()  # (y, x) cells, masked where never visited
    assert first.shape == (3, 3)
    np.testing.assert_allclose(first.filled(0.0), [[0.2, 0.2, 0.2], [0.2, 0, 0], [0.2, 0, 0]])
    second = fig.axes[1].collections[0].get_array()
    np.testing.assert_allclose(second.filled(0.0), [[1 / 3, 0, 0], [1 / 3, 0, 0], [1 / 3, 0, 0]])


def test_the_measures_compare_states_in_the_population_feature_scale():
    """A population that trained on min-max features is evaluated in those units: one state's bounds are
    the union of its stacked blocks (x in [-2, 4], 6 m mapped to [-1, 1]: 3 m per unit), so final states
    3 m apart are 1 apart. Without a recorded scale or ``feature_bounds``, or with ``feature_normalization:
    none`` (the tuned examples), the raw features."""
    config = {"state_stack": 2, "delta": -1.0}
    recorded = {"low": [0.0, -1.0, -2.0, -1.0], "high": [4.0, 1.0, 2.0, 1.0], "source": "observation_space"}
    scale = E.evaluation_scale({M.CONFIG: config, "feature_scale": recorded})
    np.testing.assert_allclose(scale.low, [-2.0, -1.0])
    np.testing.assert_allclose(scale.high, [4.0, 1.0])
    rollouts = [_rollouts(1, [[[0.0, 0.0], [1.0, 0.0]]]), _rollouts(2, [[[0.0, 0.0], [4.0, 0.0]]])]
    for manifest, distance in (
        ({M.CONFIG: config, "feature_scale": recorded}, 1.0),
        ({M.CONFIG: {**config, "feature_bounds": [[-2.0, -1.0] * 2, [4.0, 1.0] * 2]}}, 1.0),
        ({M.CONFIG: config}, 3.0),
        ({M.CONFIG: {**config, "feature_normalization": "none"}, "feature_scale": recorded}, 3.0),
    ):
        evaluation = E.PopulationEvaluation(
            "run", manifest, E.EnvLayout("Maze", "other", {}), rollouts, 1, False, 0, {}
        )
        report = R.build_report(evaluation, [], max_states=None)
        assert report[R.DIVERSITY][R.FINAL_STATES][R.MATRIX][0][1] == pytest.approx(distance), manifest
        assert (report[R.SETTINGS][R.FEATURE_SCALE] is None) == (distance == 3.0)
    # Eq. 9's K_12: timestep 0 is shared (1), timestep 1 is 1 (scaled) or 3 (raw) apart; sigma_hat 0.4.
    scaled_k = E.population_kernel(rollouts, sigma_hat=0.4, scale=scale)[0, 1]
    assert scaled_k == pytest.approx((1 + math.exp(-1 / (2 * 0.16))) / 2)
    assert E.population_kernel(rollouts, sigma_hat=0.4)[0, 1] == pytest.approx((1 + math.exp(-9 / (2 * 0.16))) / 2)
