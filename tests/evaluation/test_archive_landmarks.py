"""Landmark counts read from an archive (the Table 1 count of the landmark benchmark and slow tests)."""

import numpy as np
import pytest

from rllib_sipo.envs import Navigation2D
from rllib_sipo.evaluation.archive_landmarks import archive_landmark_counts, archive_main_landmark
from tests.position_archives import write_position_archive


def write(path, final_positions, *, with_observations=True):
    """One 2-state episode per final position; the first state is the env's start."""
    return write_position_archive(path, final_positions, with_observations=with_observations)


def test_counts_each_episode_by_the_landmark_its_last_state_touches(tmp_path):
    env = Navigation2D(num_landmarks=3, layout_seed=0)
    landmarks = env.landmark_positions
    # Just inside the touch distance (float32 rounding of the stored observation must not lose it),
    # on landmark 2 twice, on landmark 0 once, and one episode that ends far from every landmark.
    edge = landmarks[0] + np.array([env.touch_distance * (1 - 1e-9), 0.0])  # float32: 8e-9 beyond it
    far = np.array([10.0, 10.0])
    path = write(tmp_path / "a.parquet", [landmarks[2], landmarks[2], edge, far])
    np.testing.assert_array_equal(archive_landmark_counts(path, env), [1, 0, 2, 1])
    assert archive_main_landmark(path, env) == 2


def test_no_landmark_reached_gives_minus_one(tmp_path):
    env = Navigation2D(num_landmarks=2, layout_seed=1)
    outside = env.landmark_positions[0] + np.array([2 * env.touch_distance, 0.0])
    path = write(tmp_path / "b.parquet", [outside])
    np.testing.assert_array_equal(archive_landmark_counts(path, env), [0, 0, 1])
    assert archive_main_landmark(path, env) == -1


def test_an_archive_without_observations_is_refused_with_the_fix(tmp_path):
    env = Navigation2D(num_landmarks=2)
    path = write(tmp_path / "c.parquet", [env.landmark_positions[0]], with_observations=False)
    with pytest.raises(ValueError, match=r"no 'observation' column.*collect the archive"):
        archive_landmark_counts(path, env)
