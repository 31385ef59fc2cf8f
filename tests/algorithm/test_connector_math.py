"""The connector pieces' plain functions on hand-built numpy inputs, against hand-computed values.

Row bookkeeping of ``IntrinsicRewards`` (which rows are scored, padding, the sums behind D_j),
unpad / multi-head GAE / pad of ``MultiHeadGAE``, and the ``ArchiveStates`` owner both the
connector and the WD loss use.
"""

import gymnasium as gym
import numpy as np
import pytest
import torch

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.archive_states import ArchiveStates
from rllib_sipo.algorithm.connectors.intrinsic_rewards import (
    diversity_sums,
    episode_key,
    pad_chunks,
    scored_rows,
    successful_steps,
    whole_episode_diversity,
)
from rllib_sipo.algorithm.connectors.multi_head_gae import multi_head_gae, pad, unpad
from rllib_sipo.algorithm.rl_module import SIPOTorchRLModule

# Three chunks with T = 2, 0, 3 real steps: feature rows 0-2 (chunk 0: s_0..s_2), 3 (chunk 1: s_0),
# 4-7 (chunk 2: s_0..s_3).
LENGTHS = [2, 0, 3]


def test_every_step_scores_the_state_it_reaches():
    """Step t of a chunk reaches feature row start + t + 1 (an off-by-one, e.g. scoring s_t, fails)."""
    rows = scored_rows(LENGTHS, [True, False, False], episode_end_only=False)
    np.testing.assert_array_equal(rows.reached, [1, 2, 5, 6, 7])
    np.testing.assert_array_equal(rows.scored, [True] * 5)
    np.testing.assert_array_equal(rows.lengths, LENGTHS)


def test_episode_end_scores_only_the_last_step_of_ended_chunks():
    """Only chunks that end their episode score their last step; a zero-step chunk scores nothing,
    even when it ends (without the T > 0 guard its 'last step' would be chunk 0's last step)."""
    rows = scored_rows(LENGTHS, [True, False, True], episode_end_only=True)
    np.testing.assert_array_equal(rows.scored, [False, True, False, False, True])
    rows = scored_rows(LENGTHS, [False, True, False], episode_end_only=True)
    np.testing.assert_array_equal(rows.scored, [False] * 5)
    np.testing.assert_array_equal(rows.reached, [1, 2, 5, 6, 7])  # the layout does not change


def test_pad_chunks_appends_a_zero_row_per_chunk():
    values = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0], [5.0, 50.0]], np.float32)
    chunks = pad_chunks(values, LENGTHS)
    expected = [[[1, 10], [2, 20], [0, 0]], [[0, 0]], [[3, 30], [4, 40], [5, 50], [0, 0]]]
    assert [c.dtype for c in chunks] == [np.float32] * 3
    for chunk, want in zip(chunks, expected):
        np.testing.assert_array_equal(chunk, want)
    mask = pad_chunks(np.array([True, False, True, True, False]), LENGTHS)
    np.testing.assert_array_equal(np.concatenate(mask), [True, False, False, False, True, True, False, False])


def test_diversity_sums_count_complete_episodes_only():
    """D_j's numerator sums the intrinsic return of complete chunks only (chunk 2 is a tail of an
    episode); counting every chunk gives [15, 150] instead of [3, 30]."""
    rewards = np.array([[1.0, 10.0], [2.0, 20.0], [3.0, 30.0], [4.0, 40.0], [5.0, 50.0]], np.float32)
    rows = scored_rows(LENGTHS, [True, True, True], episode_end_only=True)
    sums = diversity_sums(rewards, rows, is_complete=[True, True, False])
    assert sums.num_complete_episodes == 2
    np.testing.assert_array_equal(sums.episode_diversity_sum, [3.0, 30.0])  # chunk 0: 1 + 2; chunk 1: nothing
    assert sums.num_scored_states == 2  # the last steps of chunks 0 and 2
    np.testing.assert_array_equal(sums.intrinsic_reward_sum, [2.0 + 5.0, 20.0 + 50.0])
    assert sums.episode_diversity_sum.dtype == np.float64


# Two chunks with their artificial last row (RLlib's AddOneTsToEpisodesAndTruncate): chunk A has 2
# real steps and terminates (rows 0-2), chunk B has 1 real step and is cut (rows 3-4).
TERMINATEDS = np.array([0, 1, 0, 0, 0], np.float32)
TRUNCATEDS = np.array([0, 0, 0, 1, 0], np.float32)
VALUES = np.array([[1, 0], [2, 1], [3, 0], [4, 2], [5, 1]], np.float32)  # env head, archive head
REWARDS = np.array([[1, 0.5], [1, 1], [0, 0], [2, 1], [0, 0]], np.float32)  # r_env, r_int_1
# gamma = lambda = 0.5 (gamma * lambda = 0.25), by hand, row by row from the end:
#   delta_t = r_t + gamma (1 - term_t) V_{t+1} - V_t;  A_t = delta_t + 0.25 (1 - term_t)(1 - trunc_t) A_{t+1}
# env head:     A = [0.75, -1, -0.875, 0.5, -5]    (row 3 bootstraps from V(s_T) = 5 of the artificial row)
# archive head: A = [1, 0, 0.875, -0.5, -1]
ENV_ADVANTAGES = np.array([0.75, -1.0, -0.875, 0.5, -5.0])
ARCHIVE_ADVANTAGES = np.array([1.0, 0.0, 0.875, -0.5, -1.0])


def test_multi_head_gae_matches_hand_computed_targets_and_combined_advantage():
    """Per-head targets = A_h + V_h, and standardize(A_env + alpha * lambda_1 * A_1). Breaking the
    truncation boundary (GAE across chunks) changes row 2; swapping heads or dropping alpha or
    lambda from the weights changes the advantage."""
    targets, advantages = multi_head_gae(
        VALUES, REWARDS, TERMINATEDS, TRUNCATEDS, np.array([0.25]), gamma=0.5, lambda_=0.5, alpha=2.0
    )
    np.testing.assert_allclose(targets[:, 0], ENV_ADVANTAGES + VALUES[:, 0], rtol=1e-6)
    np.testing.assert_allclose(targets[:, 1], ARCHIVE_ADVANTAGES + VALUES[:, 1], rtol=1e-6)
    raw = ENV_ADVANTAGES + 2.0 * 0.25 * ARCHIVE_ADVANTAGES  # [1.25, -1, -0.4375, 0.25, -5.5]
    np.testing.assert_allclose(advantages, (raw - raw.mean()) / raw.std(), rtol=1e-5)
    assert advantages.dtype == np.float32


def test_multi_head_gae_with_zero_multipliers_is_the_env_heads_gae():
    _, advantages = multi_head_gae(
        VALUES, REWARDS, TERMINATEDS, TRUNCATEDS, np.array([0.0]), gamma=0.5, lambda_=0.5, alpha=2.0
    )
    np.testing.assert_allclose(advantages, (ENV_ADVANTAGES - ENV_ADVANTAGES.mean()) / ENV_ADVANTAGES.std(), rtol=1e-5)


def test_unpad_and_pad_are_inverse_on_a_recurrent_batch():
    """Chunks of 3 and 2 rows at max_seq_len=2 sit in 3 padded sequences: [a0 a1] [a2 0] [b0 b1]."""
    lens = [3, 2]
    flat_2d = np.array([1.0, 2.0, 3.0, 4.0, 5.0], np.float32)
    padded_2d = np.array([[1.0, 2.0], [3.0, 0.0], [4.0, 5.0]], np.float32)
    np.testing.assert_array_equal(unpad(lens, padded_2d, stateful=True), flat_2d)
    np.testing.assert_array_equal(pad(lens, flat_2d, max_seq_len=2), padded_2d)
    flat_3d = np.stack([flat_2d, 10 * flat_2d], axis=-1)  # two heads
    padded_3d = np.stack([padded_2d, 10 * padded_2d], axis=-1)
    np.testing.assert_array_equal(unpad(lens, padded_3d, stateful=True), flat_3d)
    np.testing.assert_array_equal(pad(lens, flat_3d, max_seq_len=2), padded_3d)
    assert unpad(lens, padded_2d, stateful=False) is padded_2d  # MLP batches are flat already


# --- ArchiveStates: the one owner of the archives on a learner. ------------------------------------


def _module(num_archives=2, feature_dim=2):
    return SIPOTorchRLModule(
        observation_space=gym.spaces.Box(-1, 1, (3,)),
        action_space=gym.spaces.Box(-1, 1, (2,)),
        model_config={
            "fcnet_hiddens": [8],
            C.MODEL_NUM_ARCHIVES: num_archives,
            C.MODEL_FEATURE_DIM: feature_dim,
        },
    )


def test_archive_states_normalize_with_the_modules_bounds_and_recompute_when_they_change():
    """The normalized archives follow the module's (checkpointed) bounds: a restore that changes the
    bounds must renormalize (a cache keyed by module id alone would keep [-1, 1] below)."""
    archives = ArchiveStates(
        [torch.tensor([[0.0, 2.0], [4.0, 2.0]]), torch.tensor([[2.0, 6.0]])],
        low=np.array([0.0, 2.0]),
        high=np.array([4.0, 6.0]),
        normalize=True,
    )
    module = _module()
    archives.install(module)
    np.testing.assert_array_equal(module.feature_bounds[0].numpy(), [0.0, 2.0])
    first = archives.normalized("m", module)
    torch.testing.assert_close(first[0], torch.tensor([[-1.0, -1.0], [1.0, -1.0]]))
    torch.testing.assert_close(first[1], torch.tensor([[0.0, 1.0]]))
    assert archives.normalized("m", module)[0] is first[0]  # cached, not recomputed per step
    module.set_feature_bounds([0.0, 2.0], [8.0, 6.0])  # e.g. restored from a checkpoint
    torch.testing.assert_close(archives.normalized("m", module)[0], torch.tensor([[-1.0, -1.0], [0.0, -1.0]]))
    torch.testing.assert_close(archives.normalize(torch.tensor([[8.0, 4.0]]), module), torch.tensor([[1.0, 0.0]]))

    samples = archives.sample("m", module, 5)
    assert samples.shape == (2, 5, 2)
    assert torch.all(samples[1] == torch.tensor([-0.5, 1.0]))  # archive 2 has one state: [2, 6], normalized


def test_archive_states_without_normalization_use_raw_states():
    raw = [torch.tensor([[3.0, 5.0]])]
    archives = ArchiveStates(raw, low=np.zeros(2), high=np.ones(2), normalize=False)
    module = _module(num_archives=1)
    assert archives.normalized("m", module) is archives.states
    torch.testing.assert_close(archives.normalize(torch.tensor([[7.0, 7.0]]), module), torch.tensor([[7.0, 7.0]]))
    with pytest.raises(ValueError, match="at least one archive"):
        ArchiveStates([], low=np.zeros(2), high=np.ones(2), normalize=True)


def test_whole_episode_diversity_carries_an_episode_across_batches():
    """Batch 1: a (from t = 0, goes on, rewards 1, 2), b (whole: 3), c (a tail of an episode begun before: 4),
    d (goes on: 7). Batch 2: a ends (5), e (whole: 6); d sends nothing (another learner's now) and is dropped.
    By hand: batch 1 completes b = 3; batch 2 completes a = 1 + 2 + 5 = 8 (mean 8 / 3) and e = 6."""
    running = {}
    rows = scored_rows([2, 1, 1, 1], [False, True, True, False], episode_end_only=False)
    rewards = np.array([[1.0], [2.0], [3.0], [4.0], [7.0]])
    totals, complete = whole_episode_diversity(
        ["a", "b", "c", "d"], [0, 0, 5, 0], [False, True, True, False], rewards, rows, running, "sum"
    )
    np.testing.assert_array_equal(complete, [False, True, False, False])
    assert totals[1, 0] == 3.0 and np.isnan(totals[[0, 2, 3], 0]).all()
    assert set(running) == {"a", "d"}
    for aggregate, want_a in (("sum", 8.0), ("mean", 8.0 / 3)):
        carried = {key: (value[0].copy(), value[1]) for key, value in running.items()}
        rows2 = scored_rows([1, 1], [True, True], episode_end_only=False)
        totals2, complete2 = whole_episode_diversity(
            ["a", "e"], [2, 0], [True, True], np.array([[5.0], [6.0]]), rows2, carried, aggregate
        )
        np.testing.assert_array_equal(complete2, [True, True])
        np.testing.assert_allclose(totals2[:, 0], [want_a, 6.0])
        assert carried == {}  # a ended, d sent no chunk
    sums = diversity_sums(rewards, rows, complete, episode_totals=totals)
    assert sums.num_complete_episodes == 1 and sums.episode_diversity_sum[0] == 3.0


def test_episode_key_drops_the_learner_pipelines_index_suffix():
    """RLlib's AddObservationsFromEpisodesToBatch renames a learner batch's episode `<uuid>` to `<uuid>_<i>`."""
    assert episode_key("381faf77cbd549c783abe4030f2d4ef2_3") == "381faf77cbd549c783abe4030f2d4ef2"
    assert episode_key("381faf77cbd549c783abe4030f2d4ef2") == "381faf77cbd549c783abe4030f2d4ef2"


def test_diversity_quantile_is_over_complete_episodes_only():
    """Three complete chunks with intrinsic returns [1, 5, 9] (archive 1) and a cut one (100): the median is 5,
    the 0.25-quantile 3 (numpy's linear interpolation); without a complete chunk it is NaN."""
    rewards = np.array([[1.0], [2.0], [3.0], [4.0], [5.0], [100.0]], np.float32)
    rows = scored_rows([1, 2, 2, 1], [True, True, True, True], episode_end_only=False)
    median = diversity_sums(rewards, rows, [True, True, True, False], quantile=0.5)
    np.testing.assert_allclose(median.episode_diversity_quantile, [5.0])
    quarter = diversity_sums(rewards, rows, [True, True, True, False], quantile=0.25)
    np.testing.assert_allclose(quarter.episode_diversity_quantile, [3.0])
    none = diversity_sums(rewards, rows, [False, False, False, False], quantile=0.5)
    assert np.isnan(none.episode_diversity_quantile).all()
    assert diversity_sums(rewards, rows, [True] * 4).episode_diversity_quantile is None


def test_successful_steps_pay_only_episodes_that_end_with_the_task_solved():
    """SMERL's gate by hand: episode a (return 0.2 + 0.4 over two batches) reaches 0.5 only in its second
    chunk, which is paid; b (1.0) is paid; c (0.1) is not; a running chunk is never paid and is remembered."""
    running = {}
    first = successful_steps(["a", "b", "c"], [0.2, 1.0, 0.1], [False, True, True], [2, 3, 1], running, 0.5)
    np.testing.assert_array_equal(first, [False, False, True, True, True, False])
    assert running == {"a": 0.2}
    second = successful_steps(["a", "d"], [0.4, 0.45], [True, True], [2, 1], running, 0.5)
    np.testing.assert_array_equal(second, [True, True, False])  # a: 0.2 + 0.4 >= 0.5; d: 0.45 < 0.5
    assert running == {}
