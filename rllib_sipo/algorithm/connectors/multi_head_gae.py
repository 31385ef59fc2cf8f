"""Learner connector piece 3 of 3: GAE per value head and SIPO's combined advantage.

Position: last in the learner pipeline, in place of RLlib's ``GeneralAdvantageEstimation`` (which
knows one value head and standardizes per module before any combination would be possible).
Reads: tensors ``REWARDS``, ``TERMINATEDS``, ``TRUNCATEDS``, ``INTRINSIC_REWARDS`` (absent = no
archives), ``TASK_REWARD_MASK`` (present with ``constraint_mode="filter"``: the env reward is multiplied
by it, so filtered episodes get no task reward), the module's ``1 + K`` value heads and its multipliers
``lambda_j``.
Writes: ``MULTI_HEAD_VALUE_TARGETS`` ``(B, 1 + K)`` (GAE targets of every head: env reward for head
0, ``r_int_j`` for head j; their statistics update the archive heads' value normalization), ``VALUE_TARGETS`` (head 0, for RLlib's own metrics), and
``ADVANTAGES`` = standardize(``A_env + alpha * sum_j lambda_j A_j``): the Lagrangian of Eq. 6 with
the reward ``r + alpha * sum_j lambda_j r_int_j`` of Alg. 1 line 21, decomposed per head.
With no archives this is exactly RLlib's GAE (same targets, same standardization).

The math is plain numpy, unit-tested on hand-built inputs: :func:`unpad` (a recurrent module's
zero-padded batch to flat rows), :func:`multi_head_gae` (per-head targets and the combined
advantage) and :func:`pad` (back to the padded layout).
"""

from __future__ import annotations

from typing import Any, Dict, List, Tuple

import numpy as np
import torch
from ray.rllib.connectors.common.numpy_to_tensor import NumpyToTensor
from ray.rllib.connectors.connector_v2 import ConnectorV2
from ray.rllib.core.columns import Columns
from ray.rllib.evaluation.postprocessing import Postprocessing
from ray.rllib.utils.annotations import override
from ray.rllib.utils.numpy import convert_to_numpy
from ray.rllib.utils.postprocessing.value_predictions import compute_value_targets
from ray.rllib.utils.postprocessing.zero_padding import split_and_zero_pad_n_episodes, unpad_data_if_necessary

from rllib_sipo.algorithm import constants as C


def combine_advantages(head_advantages: np.ndarray, lambdas: np.ndarray, alpha: float) -> np.ndarray:
    """``A_env + alpha * sum_j lambda_j A_j``, standardized like RLlib's GAE (std floored at 1e-4)."""
    weights = np.concatenate([[1.0], alpha * np.asarray(lambdas, dtype=np.float64)])
    combined = head_advantages.astype(np.float64) @ weights
    return ((combined - combined.mean()) / max(1e-4, combined.std())).astype(np.float32)


def multi_head_value_targets(values, rewards, terminateds, truncateds, *, gamma: float, lambda_: float) -> np.ndarray:
    """RLlib's ``compute_value_targets`` applied to each column of ``values``/``rewards`` ``(N, H)``."""
    return np.stack(
        [
            compute_value_targets(values[:, h], rewards[:, h], terminateds, truncateds, gamma=gamma, lambda_=lambda_)
            for h in range(values.shape[1])
        ],
        axis=1,
    )


def multi_head_gae(
    values: np.ndarray,
    rewards: np.ndarray,
    terminateds: np.ndarray,
    truncateds: np.ndarray,
    lambdas: np.ndarray,
    *,
    gamma: float,
    lambda_: float,
    alpha: float,
) -> Tuple[np.ndarray, np.ndarray]:
    """Per-head GAE targets ``(N, 1 + K)`` and the combined advantage ``(N,)`` of flat (unpadded) rows.

    ``values``/``rewards`` ``(N, 1 + K)``: column 0 the env head and reward, column j the archive-j
    head (de-normalized) and ``r_int_j``. The advantage is
    ``standardize(A_env + alpha * sum_j lambda_j A_j)`` with ``A_h = target_h - value_h``.
    """
    targets = multi_head_value_targets(
        values,
        rewards,
        np.asarray(terminateds, dtype=np.float32),
        np.asarray(truncateds, dtype=np.float32),
        gamma=gamma,
        lambda_=lambda_,
    )
    return targets, combine_advantages(targets - values, lambdas, alpha)


def unpad(episode_lens: List[int], data: np.ndarray, stateful: bool) -> np.ndarray:
    """Flat rows from RLlib's zero-padded ``(B, max_seq_len, ...)`` batch of a stateful module (no-op
    otherwise); ``episode_lens`` counts each chunk's rows, artificial step included."""
    if not stateful:
        return data
    if data.ndim == 3:
        return np.stack([unpad_data_if_necessary(episode_lens, data[..., h]) for h in range(data.shape[-1])], axis=-1)
    return unpad_data_if_necessary(episode_lens, data)


def pad(episode_lens: List[int], data: np.ndarray, max_seq_len: int) -> np.ndarray:
    """The inverse of :func:`unpad`: each chunk split into ``max_seq_len`` rows, the last zero-padded."""
    return np.stack(split_and_zero_pad_n_episodes(data, episode_lens=episode_lens, max_seq_len=max_seq_len), 0)


class MultiHeadGAE(ConnectorV2):
    def __init__(
        self,
        input_observation_space=None,
        input_action_space=None,
        *,
        gamma: float,
        lambda_: float,
        alpha: float,
        value_norm_decay: float = 0.99,
        **kwargs,
    ):
        super().__init__(input_observation_space, input_action_space, **kwargs)
        self.value_norm_decay = value_norm_decay
        self.gamma = gamma
        self.lambda_ = lambda_
        self.alpha = alpha
        self._numpy_to_tensor = None

    @override(ConnectorV2)
    def __call__(self, *, rl_module, episodes: List[Any], batch: Dict[str, Any], **kwargs) -> Any:
        sa_episodes = list(self.single_agent_episode_iterator(episodes, agents_that_stepped_only=False))
        outputs, device = {}, None
        for module_id, module_batch in batch.items():
            module = rl_module[module_id].unwrapped()
            if not hasattr(module, "compute_multi_head_values"):
                continue
            with torch.no_grad():
                values = module.compute_multi_head_values(module_batch)
            device = values.device
            episode_lens = [len(e) for e in sa_episodes if e.module_id in (None, module_id)]
            outputs[module_id] = self._module_outputs(module_id, module, module_batch, values, episode_lens)
        if not outputs:
            return batch
        if self._numpy_to_tensor is None:
            self._numpy_to_tensor = NumpyToTensor(as_learner_connector=True, device=device)
        tensors = self._numpy_to_tensor(rl_module=rl_module, batch=outputs, episodes=episodes)
        for module_id, module_tensors in tensors.items():
            batch[module_id].update(module_tensors)
        return batch

    def _module_outputs(self, module_id, module, module_batch, values, episode_lens) -> Dict[str, np.ndarray]:
        """Unpad, :func:`multi_head_gae`, update the archive heads' value statistics, pad."""
        stateful = module.is_stateful()
        columns = [Columns.REWARDS, Columns.TERMINATEDS, Columns.TRUNCATEDS]
        flat = {c: unpad(episode_lens, convert_to_numpy(module_batch[c]), stateful) for c in columns}
        num_rows = len(flat[Columns.REWARDS])
        intrinsic = (
            unpad(episode_lens, convert_to_numpy(module_batch[C.INTRINSIC_REWARDS]), stateful)
            if C.INTRINSIC_REWARDS in module_batch
            else np.zeros((num_rows, 0), np.float32)
        )
        values = unpad(episode_lens, convert_to_numpy(values), stateful)
        task_rewards = flat[Columns.REWARDS]
        if C.TASK_REWARD_MASK in module_batch:  # the filter ablation: no task reward for filtered episodes
            task_rewards = task_rewards * unpad(
                episode_lens, convert_to_numpy(module_batch[C.TASK_REWARD_MASK]), stateful
            )
        rewards = np.concatenate([task_rewards[:, None], intrinsic], axis=1)
        assert rewards.shape == values.shape, (
            f"Module {module_id!r} has {values.shape[1]} value heads but the batch has "
            f"{rewards.shape[1]} reward streams (1 env + {intrinsic.shape[1]} archives)."
        )
        targets, advantages = multi_head_gae(
            values,
            rewards,
            flat[Columns.TERMINATEDS],
            flat[Columns.TRUNCATEDS],
            convert_to_numpy(module.lambdas),
            gamma=self.gamma,
            lambda_=self.lambda_,
            alpha=self.alpha,
        )
        if module.num_archives:
            module.update_value_statistics(
                torch.from_numpy(targets[:, 1:]).to(module.lambdas.device), self.value_norm_decay
            )
        if stateful:
            max_seq_len = module.model_config["max_seq_len"]
            advantages, targets = pad(episode_lens, advantages, max_seq_len), pad(episode_lens, targets, max_seq_len)
        return {
            Postprocessing.ADVANTAGES: advantages,
            Postprocessing.VALUE_TARGETS: np.ascontiguousarray(targets[..., 0]),
            C.MULTI_HEAD_VALUE_TARGETS: targets,
        }
