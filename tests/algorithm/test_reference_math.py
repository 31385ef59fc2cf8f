"""SIPO's math with K = 1..3 archives, through the real learner pipeline, against references that do
not share its code: RLlib's own PPO learner (per-head GAE), a numpy GAE loop, numpy value
normalization, a numpy value loss and a brute-force RBF reward.

One run per case (MLP with K = 1, 2, 3 archives; LSTM with K = 2) samples 2 x 100 steps of
Navigation2D (40-step episodes): chunks that terminate on a landmark, chunks the env truncates at
40 steps, chunks cut by the sampler and a chunk that continues an episode. The multipliers and
the archive heads' value statistics are set to known, distinct values first.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Dict, List

import numpy as np
import pytest
import torch
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.algorithms.ppo.torch.ppo_torch_learner import PPOTorchLearner
from ray.rllib.core import DEFAULT_MODULE_ID
from ray.rllib.core.columns import Columns
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

from rllib_sipo.algorithm import constants as C
from rllib_sipo.archives.format import read_archive
from rllib_sipo.diversity.features import FeatureSpec, episode_state_features, minmax_bounds, minmax_normalize
from tests.tiny import NAV_ENV_CONFIG, tiny_config

GAMMA, LAMBDA_GAE, ALPHA = 0.9, 0.8, 0.7
LAMBDAS = [0.3, 0.6, 0.9]
# EMA buffers of the archive heads' value statistics and their debias weight: debiased mean
# [1.2, -3, 6] and mean square [4, 8, 40], so std [1.6, 0.1 (variance -1 floored at 1e-2), 2].
EMA_MEAN, EMA_MEAN_SQ, DEBIAS = [0.6, -1.5, 3.0], [2.0, 4.0, 20.0], 0.5
LSTM = {"use_lstm": True, "lstm_cell_size": 16, "max_seq_len": 10}
CASES = [("mlp", 1), ("mlp", 2), ("mlp", 3), ("lstm", 2)]


def value_statistics(ema_mean, ema_mean_sq, debias):
    """MAPPO's ValueNorm, by hand: debiased mean and std (variance floored at 1e-2)."""
    debias = max(float(debias), 1e-5)
    mean, mean_sq = np.asarray(ema_mean, np.float64) / debias, np.asarray(ema_mean_sq, np.float64) / debias
    return mean, np.sqrt(np.maximum(mean_sq - mean**2, 1e-2))


@dataclass
class PipelineRun:
    kind: str
    archives: List[str]
    algo: Any
    learner: Any
    module: Any
    episodes: List[Any]  # as sampled (the pipeline ran on copies)
    batch: Dict[str, Any]  # the module's train batch
    stats_before: tuple  # (mean, std) of the archive heads before the pipeline ran
    buffers_after: Dict[str, np.ndarray]
    metrics: MetricsLogger

    @property
    def num_archives(self) -> int:
        return len(self.archives)

    @property
    def lens(self) -> List[int]:
        return [len(e) + 1 for e in self.episodes]  # + the artificial step

    def flat(self, x) -> np.ndarray:
        """Batch column as flat rows, episode after episode (undoing the recurrent zero-padding)."""
        x = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
        if self.kind != "lstm":
            return x
        seq_len, rows, sequence = LSTM["max_seq_len"], [], 0
        for length in self.lens:
            count = math.ceil(length / seq_len)
            rows.append(x[sequence : sequence + count].reshape((count * seq_len,) + x.shape[2:])[:length])
            sequence += count
        assert sequence == len(x)
        return np.concatenate(rows)

    def per_episode(self, flat: np.ndarray) -> List[np.ndarray]:
        return np.split(flat, np.cumsum(self.lens)[:-1])


@pytest.fixture(scope="module", params=CASES, ids=[f"{kind}-K{k}" for kind, k in CASES])
def run(request, three_archives):
    kind, k = request.param
    config = tiny_config(
        archives=three_archives[:k], delta=1.0, gamma=GAMMA, lambda_=LAMBDA_GAE, alpha=ALPHA, archive_max_states=None
    )
    if kind == "lstm":
        config = config.rl_module(model_config=dict(LSTM))
    algo = config.build_algo()
    try:
        learner = algo.learner_group._learner
        module = learner.module[DEFAULT_MODULE_ID].unwrapped()
        module.set_lambdas(LAMBDAS[:k])
        getattr(module, C.MODULE_VALUE_MEAN).copy_(torch.tensor(EMA_MEAN[:k]))
        getattr(module, C.MODULE_VALUE_MEAN_SQ).copy_(torch.tensor(EMA_MEAN_SQ[:k]))
        getattr(module, C.MODULE_VALUE_DEBIAS).fill_(DEBIAS)
        episodes = algo.env_runner.sample(num_timesteps=100, explore=True)
        episodes += algo.env_runner.sample(num_timesteps=100, explore=True)
        metrics = MetricsLogger()
        batch = learner._learner_connector(
            rl_module=learner.module, batch={}, episodes=copy.deepcopy(episodes), shared_data={}, metrics=metrics
        )[DEFAULT_MODULE_ID]
        buffers_after = {
            name: getattr(module, name).detach().cpu().numpy().copy()
            for name in (C.MODULE_VALUE_MEAN, C.MODULE_VALUE_MEAN_SQ, C.MODULE_VALUE_DEBIAS)
        }
        yield PipelineRun(
            kind,
            three_archives[:k],
            algo,
            learner,
            module,
            episodes,
            batch,
            value_statistics(EMA_MEAN[:k], EMA_MEAN_SQ[:k], DEBIAS),
            buffers_after,
            metrics,
        )
    finally:
        algo.stop()


def test_the_sample_has_every_kind_of_chunk(run):
    kinds = {
        "terminated": any(e.is_terminated for e in run.episodes),
        "env-truncated": any(e.is_truncated for e in run.episodes),
        "cut by the sampler": any(not e.is_done for e in run.episodes),
        "continued": any(e.t_started > 0 for e in run.episodes),
    }
    assert all(kinds.values()), kinds
    mask = run.flat(run.batch[Columns.LOSS_MASK]).astype(bool)
    np.testing.assert_array_equal(mask, np.concatenate([[True] * len(e) + [False] for e in run.episodes]))


def _values(run) -> np.ndarray:
    """``(N, 1 + K)`` values the pipeline used: raw head outputs, archive heads de-normalized by hand
    with the statistics from before the pipeline ran."""
    with torch.no_grad():
        raw = run.flat(run.module.value_head_outputs(run.batch)).astype(np.float64)
    mean, std = run.stats_before
    raw[:, 1:] = raw[:, 1:] * std + mean
    return raw


def _numpy_gae(values: np.ndarray, rewards: np.ndarray, terminated: bool) -> np.ndarray:
    """Value targets ``(T, H)`` of one chunk: ``values`` ``(T + 1, H)`` incl. V(s_T), ``rewards`` ``(T, H)``.

    delta_t = r_t + gamma V(s_{t+1}) - V(s_t), with V(s_T) = 0 when the chunk terminates (a cut or
    env-truncated chunk bootstraps from V(s_T)); A_t = delta_t + gamma lambda A_{t+1}; target = A + V.
    """
    steps = len(rewards)
    advantages = np.zeros_like(rewards, dtype=np.float64)
    running = np.zeros(rewards.shape[1])
    for t in reversed(range(steps)):
        last = t == steps - 1
        bootstrap = np.zeros(rewards.shape[1]) if (last and terminated) else values[t + 1]
        delta = rewards[t] + GAMMA * bootstrap - values[t]
        running = delta + (0.0 if last else GAMMA * LAMBDA_GAE * running)
        advantages[t] = running
    return advantages + values[:steps]


def test_per_head_value_targets_match_a_numpy_gae_of_each_reward_stream(run):
    """Head 0 on the env reward, head j on r_int_j, bootstrapped at cut and truncated chunks and
    not at terminated ones. Fails if the heads' values are not de-normalized (or with the wrong
    statistics), if an intrinsic stream goes to the wrong head, or if the bootstrap is wrong."""
    values = _values(run)
    intrinsic = run.flat(run.batch[C.INTRINSIC_REWARDS])
    targets = run.flat(run.batch[C.MULTI_HEAD_VALUE_TARGETS])
    assert targets.shape[1] == 1 + run.num_archives
    for episode, v, r_int, target in zip(
        run.episodes, run.per_episode(values), run.per_episode(intrinsic), run.per_episode(targets)
    ):
        assert np.all(r_int[-1] == 0.0)  # the artificial step earns nothing
        rewards = np.concatenate([np.asarray(episode.get_rewards(), np.float64)[:, None], r_int[:-1]], axis=1)
        expected = _numpy_gae(v, rewards, terminated=bool(episode.is_terminated))
        np.testing.assert_allclose(target[:-1], expected, rtol=2e-4, atol=2e-4)
    np.testing.assert_array_equal(run.flat(run.batch[Postprocessing.VALUE_TARGETS]), targets[:, 0])


def test_combined_advantage_is_standardized_env_plus_alpha_lambda_weighted_archive_advantages(run):
    """ADVANTAGES = standardize(A_env + alpha * sum_j lambda_j A_j) over all rows, A_h = target_h - V_h.
    Fails with a wrong weight (alpha or lambda_j dropped, or lambda_j on the wrong head)."""
    head_advantages = run.flat(run.batch[C.MULTI_HEAD_VALUE_TARGETS]) - _values(run)
    raw = head_advantages[:, 0] + ALPHA * head_advantages[:, 1:] @ np.asarray(LAMBDAS[: run.num_archives])
    expected = (raw - raw.mean()) / max(1e-4, raw.std())
    np.testing.assert_allclose(run.flat(run.batch[Postprocessing.ADVANTAGES]), expected, rtol=1e-3, atol=1e-3)


def test_value_statistics_take_one_ema_step_with_this_batchs_archive_targets(run):
    """EMA_new = decay EMA + (1 - decay) batch mean, over every row (the artificial ones included, as
    RLlib's GAE standardization does); debias weight likewise. Fails if the update skips a head or
    is applied twice."""
    decay = run.algo.config.value_norm_decay
    targets = run.flat(run.batch[C.MULTI_HEAD_VALUE_TARGETS])[:, 1:].astype(np.float64)
    after = run.buffers_after
    np.testing.assert_allclose(
        after[C.MODULE_VALUE_MEAN], decay * np.array(EMA_MEAN[: run.num_archives]) + (1 - decay) * targets.mean(0), 1e-5
    )
    np.testing.assert_allclose(
        after[C.MODULE_VALUE_MEAN_SQ],
        decay * np.array(EMA_MEAN_SQ[: run.num_archives]) + (1 - decay) * (targets**2).mean(0),
        1e-5,
    )
    assert after[C.MODULE_VALUE_DEBIAS] == pytest.approx(decay * DEBIAS + 1 - decay)


def test_archive_head_value_loss_is_the_clipped_mse_in_the_normalized_space(run):
    """SIPO's loss - PPO's loss = vf_loss_coeff * sum_j masked_mean(min((out_j - (G_j - mu_j) / s_j)^2,
    vf_clip)), with the statistics after this batch's update; vf_clip at the median error, so half
    the terms are clipped. Fails if the targets are not normalized, the clip or the mask is
    dropped, or a head is left out."""
    module, batch = run.module, run.batch
    mean, std = value_statistics(
        run.buffers_after[C.MODULE_VALUE_MEAN],
        run.buffers_after[C.MODULE_VALUE_MEAN_SQ],
        run.buffers_after[C.MODULE_VALUE_DEBIAS],
    )
    mask = run.flat(batch[Columns.LOSS_MASK]).astype(bool)
    with torch.no_grad():
        outputs = run.flat(module.value_head_outputs(batch))[:, 1:].astype(np.float64)
    targets = (run.flat(batch[C.MULTI_HEAD_VALUE_TARGETS])[:, 1:] - mean) / std
    squared = (outputs - targets)[mask] ** 2
    clip = float(np.median(squared))
    expected_heads = np.minimum(squared, clip).mean(axis=0)

    config = run.algo.config.copy(copy_frozen=False).training(vf_clip_param=clip)
    with torch.no_grad():
        fwd_out = run.learner.module[DEFAULT_MODULE_ID].forward_train(batch)
        total = run.learner.compute_loss_for_module(
            module_id=DEFAULT_MODULE_ID, config=config, batch=batch, fwd_out=fwd_out
        )
        ppo = PPOTorchLearner.compute_loss_for_module(
            run.learner, module_id=DEFAULT_MODULE_ID, config=config, batch=batch, fwd_out=fwd_out
        )
    assert (total - ppo).item() == pytest.approx(config.vf_loss_coeff * expected_heads.sum(), rel=1e-4)
    for j in range(1, run.num_archives + 1):
        logged = run.learner.metrics.peek((DEFAULT_MODULE_ID, C.per_archive_key(C.VALUE_LOSS_PER_HEAD, j)))
        assert float(logged) == pytest.approx(expected_heads[j - 1], rel=1e-4)


def _log_rbf(states: np.ndarray, archive: np.ndarray, sigma2: float, eps: float = 1e-8) -> np.ndarray:
    """The authors' reward, brute force: -log(mean_x exp(-||s - x||^2 / (2 sigma^2)) + eps) per state."""
    squared = ((states[:, None, :] - archive[None, :, :]) ** 2).sum(-1)
    return -np.log(np.exp(-squared / (2 * sigma2)).mean(axis=1) + eps)


def test_diversity_sums_are_the_intrinsic_returns_of_complete_episodes_only(run):
    """The learner's D_j numerator sums the brute-force intrinsic return of the whole episodes (started at
    t = 0 and ended; the two sample calls cut some episodes into a head and a tail, which count as one
    episode with both chunks' rewards); the head of an episode still running and the tail of one begun
    before are left out (counting them changes the sum: they earn rewards too)."""
    archives = [read_archive(p).features.astype(np.float64) for p in run.archives]
    low, high = minmax_bounds(archives)
    sigma2 = 0.02 * archives[0].shape[1]
    normalized = [minmax_normalize(a, low, high) for a in archives]
    episodes = {}  # episode id -> [its chunks' intrinsic returns, started at t = 0, ended]
    for chunk in run.episodes:
        states = minmax_normalize(
            episode_state_features(chunk, FeatureSpec([0, 1]), 4)[1:].astype(np.float64), low, high
        )
        chunk_return = np.array([_log_rbf(states, archive, sigma2).sum() for archive in normalized])
        entry = episodes.setdefault(chunk.id_, [np.zeros(len(normalized)), chunk.t_started == 0, False])
        entry[0] += chunk_return
        entry[2] = chunk.is_terminated or chunk.is_truncated
    returns = np.array([entry[0] for entry in episodes.values()])
    complete = np.array([entry[1] and entry[2] for entry in episodes.values()])
    assert complete.any() and (~complete).any() and np.all(returns[~complete].sum(0) > 0)
    assert len(episodes) < len(run.episodes) and complete.sum() > sum(  # some episode was cut in two
        1 for chunk in run.episodes if chunk.t_started == 0 and chunk.is_done
    )

    def peek(key):
        return float(run.metrics.peek((DEFAULT_MODULE_ID, key)))

    assert peek(C.NUM_COMPLETE_EPISODES) == complete.sum()
    assert peek(C.NUM_SCORED_STATES) == sum(len(e) for e in run.episodes)
    for j in range(1, run.num_archives + 1):
        assert peek(C.per_archive_key(C.DIVERSITY_SUM, j)) == pytest.approx(returns[complete, j - 1].sum(), rel=1e-4)
        assert peek(C.per_archive_key(C.INTRINSIC_REWARD_SUM, j)) == pytest.approx(returns[:, j - 1].sum(), rel=1e-4)


@pytest.fixture(scope="module")
def ppo_learners():
    """RLlib's own PPO learners (one per network kind), built lazily, reloaded per head."""
    built = {}

    def get(kind, module):
        if kind not in built:
            config = PPOConfig().environment("Navigation2D", env_config=dict(NAV_ENV_CONFIG))
            config = config.training(gamma=GAMMA, lambda_=LAMBDA_GAE)
            if kind == "lstm":
                config = config.rl_module(model_config=dict(LSTM))
            built[kind] = config.build_learner(
                spaces={DEFAULT_MODULE_ID: (module.observation_space, module.action_space)}
            )
        return built[kind]

    return get


def test_each_heads_targets_equal_rllib_ppo_learners_on_that_heads_stream(run, ppo_learners):
    """RLlib's PPO learner pipeline (its own GeneralAdvantageEstimation, unpadding and padding), given
    head j's value function (SIPO's weights with head j's row of the value layer, de-normalized:
    scaled by s_j and shifted by mu_j, exactly linear) and episodes whose rewards are r_int_j,
    produces head j's value targets. Fails on any per-head GAE or (un)padding difference."""
    ppo = ppo_learners(run.kind, run.module)
    ppo_module = ppo.module[DEFAULT_MODULE_ID]
    sipo_state = {k: v for k, v in run.module.state_dict().items() if not k.startswith("sipo_")}
    mean, std = run.stats_before
    scale = np.concatenate([[1.0], std])
    shift = np.concatenate([[0.0], mean])
    intrinsic = run.per_episode(run.flat(run.batch[C.INTRINSIC_REWARDS]))
    sipo_targets = run.flat(run.batch[C.MULTI_HEAD_VALUE_TARGETS])
    for head in range(1 + run.num_archives):
        state = dict(sipo_state)
        state["vf.net.mlp.0.weight"] = sipo_state["vf.net.mlp.0.weight"][head : head + 1] * float(scale[head])
        state["vf.net.mlp.0.bias"] = sipo_state["vf.net.mlp.0.bias"][head : head + 1] * float(scale[head]) + float(
            shift[head]
        )
        ppo_module.load_state_dict(state, strict=True)
        episodes = copy.deepcopy(run.episodes)
        if head:
            for episode, rewards in zip(episodes, intrinsic):
                episode.set_rewards(
                    new_data=rewards[:-1, head - 1].astype(np.float32), at_indices=slice(0, len(episode))
                )
        batch = ppo._learner_connector(rl_module=ppo.module, batch={}, episodes=episodes, shared_data={})
        ppo_targets = run.flat(batch[DEFAULT_MODULE_ID][Postprocessing.VALUE_TARGETS])
        np.testing.assert_allclose(sipo_targets[:, head], ppo_targets, rtol=1e-4, atol=1e-4, err_msg=f"head {head}")
