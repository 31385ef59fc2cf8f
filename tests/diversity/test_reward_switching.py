"""Reward switching's per-trajectory decision (rllib_sipo.diversity.reward_switching) on hand-built batches:
the filter ablation and RSPO share it.

How these tests were seen to fail: with ``all`` instead of ``any`` over archives (a trajectory loses its
task reward only when below delta against every archive) chunk 2 below keeps its task reward; with
``>`` for "novel" the chunk exactly at delta is filtered; with the mean taken over all steps instead of
the scored ones the every-step "mean" case is off; with "every" scaled like "rejected" the novel
chunk's intrinsic factor is 0.
"""

import numpy as np
import pytest

from rllib_sipo.diversity.reward_switching import reward_switch, trajectory_novelty


def test_episode_end_scoring_switches_exactly_the_chunks_below_delta_for_some_archive():
    # Four chunks of 3, 2, 4 and 2 steps, two archives; only each chunk's last step is scored (episode_end),
    # except chunk 4, which is still running (nothing scored: not judged).
    lengths = [3, 2, 4, 2]
    scored = np.zeros(11, dtype=bool)
    scored[[2, 4, 8]] = True
    rewards = np.zeros((11, 2))
    rewards[2] = [2.0, 3.0]  # novel against both
    rewards[4] = [2.0, 0.5]  # below delta against archive 2
    rewards[8] = [1.5, 1.5]  # exactly delta: satisfies D_j >= delta
    novelty = trajectory_novelty(rewards, lengths, scored, "sum")
    np.testing.assert_array_equal(novelty[:3], [[2.0, 3.0], [2.0, 0.5], [1.5, 1.5]])
    assert np.isnan(novelty[3]).all()
    masks = reward_switch(novelty, 1.5)
    np.testing.assert_array_equal(masks.judged, [True, True, True, False])
    np.testing.assert_array_equal(masks.novel, [[True, True], [True, False], [True, True], [False, False]])
    np.testing.assert_array_equal(masks.task, [1, 0, 1, 1])  # the unjudged chunk keeps its task reward
    np.testing.assert_array_equal(np.repeat(masks.task, lengths), [1, 1, 1, 0, 0, 1, 1, 1, 1, 1, 1])


def test_intrinsic_factors_of_each_filter_intrinsic():
    novelty = np.array([[2.0, 3.0], [2.0, 0.5], [np.nan, np.nan]])
    rejected = reward_switch(novelty, 1.5, intrinsic="rejected").intrinsic
    np.testing.assert_array_equal(rejected, [[0, 0], [0, 1], [1, 1]])  # only against the archive that rejects
    rate = reward_switch(novelty, 1.5, intrinsic="rejection_rate").intrinsic
    np.testing.assert_allclose(rate, [[0, 0.5]] * 3)  # archive 2 rejects 1 of the 2 judged chunks
    every = reward_switch(novelty, 1.5, intrinsic="every").intrinsic
    np.testing.assert_array_equal(every, np.ones((3, 2)))


@pytest.mark.parametrize("aggregate, expected", [("sum", [6.0, 1.0]), ("mean", [2.0, 0.5])])
def test_every_step_scoring_aggregates_the_scored_steps(aggregate, expected):
    lengths = [3, 2]
    scored = np.array([True, True, True, True, True])
    rewards = np.array([[1.0], [2.0], [3.0], [0.25], [0.75]])
    np.testing.assert_allclose(trajectory_novelty(rewards, lengths, scored, aggregate)[:, 0], expected)
    # An unscored step does not count towards the mean (or the sum).
    scored_off = scored.copy()
    scored_off[2] = False
    rewards_off = rewards.copy()
    rewards_off[2] = 100.0
    first = trajectory_novelty(rewards_off, lengths, scored_off, aggregate)[0, 0]
    assert first == pytest.approx(1.5 if aggregate == "mean" else 3.0)


def test_bad_input_is_refused_with_the_fix():
    with pytest.raises(ValueError, match="filter_intrinsic"):
        reward_switch(np.zeros((2, 1)), 1.0, intrinsic="some")
    with pytest.raises(ValueError, match="trajectories, archives"):
        reward_switch(np.zeros(3), 1.0)
