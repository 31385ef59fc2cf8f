"""The filter ablation's per-episode decision (rllib_sipo.diversity.filtering) on hand-built batches.

How these tests were seen to fail: with ``all`` instead of ``any`` over archives (an episode filtered
only when below delta against every archive) chunk 2 below keeps its task reward; with ``<=`` for
"below" the chunk exactly at delta is filtered; with the mean taken over all steps instead of the
scored ones the every-step "mean" case is off.
"""

import numpy as np
import pytest

from rllib_sipo.diversity.filtering import below_threshold, chunk_diversities, novel_episodes, task_reward_mask


def test_episode_end_scoring_filters_exactly_the_chunks_below_delta_for_some_archive():
    # Four chunks of 3, 2, 4 and 2 steps, two archives; only each chunk's last step is scored (episode_end),
    # except chunk 3, which is still running (nothing scored: not judged).
    lengths = [3, 2, 4, 2]
    scored = np.zeros(11, dtype=bool)
    scored[[2, 4, 8]] = True
    rewards = np.zeros((11, 2))
    rewards[2] = [2.0, 3.0]  # novel against both
    rewards[4] = [2.0, 0.5]  # below delta against archive 2
    rewards[8] = [1.5, 1.5]  # exactly delta: satisfies D_j >= delta
    d = chunk_diversities(rewards, lengths, scored, "sum")
    np.testing.assert_array_equal(d[:3], [[2.0, 3.0], [2.0, 0.5], [1.5, 1.5]])
    assert np.isnan(d[3]).all()
    np.testing.assert_array_equal(
        below_threshold(d, 1.5), [[False, False], [False, True], [False, False], [False, False]]
    )
    novel = novel_episodes(d, 1.5)
    np.testing.assert_array_equal(novel, [True, False, True, True])
    np.testing.assert_array_equal(task_reward_mask(novel, lengths), [1, 1, 1, 0, 0, 1, 1, 1, 1, 1, 1])


@pytest.mark.parametrize("aggregate, expected", [("sum", [6.0, 1.0]), ("mean", [2.0, 0.5])])
def test_every_step_scoring_aggregates_the_scored_steps(aggregate, expected):
    lengths = [3, 2]
    scored = np.array([True, True, True, True, True])
    scored_off = scored.copy()
    rewards = np.array([[1.0], [2.0], [3.0], [0.25], [0.75]])
    np.testing.assert_allclose(chunk_diversities(rewards, lengths, scored_off, aggregate)[:, 0], expected)
    # An unscored step does not count towards the mean (or the sum).
    scored_off[2] = False
    rewards_off = rewards.copy()
    rewards_off[2] = 100.0
    first = chunk_diversities(rewards_off, lengths, scored_off, aggregate)[0, 0]
    assert first == pytest.approx(1.5 if aggregate == "mean" else 3.0)


def test_mismatched_shapes_are_refused_with_the_fix():
    with pytest.raises(ValueError, match="must describe the same steps"):
        chunk_diversities(np.zeros((4, 1)), [3, 2], np.ones(4, dtype=bool), "sum")
