"""Per-episode aggregation of intrinsic rewards (mean vs sum) and the start-of-episode archive mask.

Seen failing: with aggregate_episodes dividing by the number of episodes instead of each episode's
length, the mean case fails; with the start mask keeping timesteps <= the cut, the mask case fails.
"""

import numpy as np
import pytest

from rllib_sipo.diversity.episode_diversity import aggregate_episode, aggregate_episodes, episode_start_mask


def test_mean_is_length_independent_and_sum_is_not():
    short, long = np.full(10, 2.0), np.full(40, 2.0)
    assert aggregate_episode(short, "mean") == aggregate_episode(long, "mean") == 2.0
    assert aggregate_episode(long, "sum") == 4 * aggregate_episode(short, "sum") == 80.0


def test_aggregate_episodes_per_column():
    rewards = np.array([[1.0, 0.0], [3.0, 2.0], [5.0, 4.0]])
    index = np.array([0, 0, 2])
    np.testing.assert_allclose(aggregate_episodes(rewards, index, 3, "mean"), [[2.0, 1.0], [np.nan] * 2, [5.0, 4.0]])
    np.testing.assert_allclose(aggregate_episodes(rewards, index, 3, "sum"), [[4.0, 2.0], [np.nan] * 2, [5.0, 4.0]])
    np.testing.assert_allclose(aggregate_episodes(rewards[:, 0], index, 3, "mean"), [2.0, np.nan, 5.0])


def test_start_mask_drops_the_first_fraction_of_an_average_episode():
    # Two episodes of 10 and 30 states: mean length 20, 10% -> the cut is 2.0: timesteps 1, 2 go.
    ids = np.r_[np.zeros(10), np.ones(30)]
    steps = np.r_[np.arange(1, 11), np.arange(1, 31)]
    mask = episode_start_mask(ids, steps, 0.1)
    assert mask.sum() == 40 - 4
    assert not mask[[0, 1, 10, 11]].any() and mask[[2, 12]].all()
    assert episode_start_mask(ids, steps, 0.0).all()
    with pytest.raises(ValueError, match="archive_start_fraction=1.5"):
        episode_start_mask(ids, steps, 1.5)


def test_excess_measures_d_as_the_mean_and_pays_each_scored_step_its_excess():
    from rllib_sipo.algorithm.connectors.intrinsic_rewards import excess_rewards

    rewards = np.array([-0.9, -0.6, -0.1])
    assert (
        aggregate_episode(rewards, "excess")
        == pytest.approx(aggregate_episode(rewards, "mean"))
        == pytest.approx(-1.6 / 3)
    )
    paid = excess_rewards(np.array([[-0.9], [-0.6], [-0.1], [0.0]], np.float32), np.array([1, 1, 1, 0], bool), -0.5)
    np.testing.assert_allclose(paid[:, 0], [-0.4, -0.1, 0.4, 0.0], atol=1e-6)  # an unscored step is paid nothing
    # The constraint is the same: D >= delta exactly when the summed excess is >= 0.
    assert (aggregate_episode(rewards, "excess") >= -0.5) == (paid[:3, 0].sum() >= 0)
