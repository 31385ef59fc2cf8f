"""``Navigation2DVector``: N copies of :class:`~rllib_sipo.envs.navigation.Navigation2D` stepped as arrays.

Why: a trained navigation policy reaches a landmark in ~6 steps, so RLlib's env runner spends a large
part of every batch in Python per-step and per-env work; gymnasium's ``SyncVectorEnv`` steps its N
sub-envs one by one (each through its checker and order-enforcing wrappers). This class computes the
same App. C.1 dynamics (:func:`~rllib_sipo.envs.navigation.step_positions`, the touch test) for all N
copies at once with numpy, and returns exactly what ``SyncVectorEnv`` of N ``Navigation2D`` returns:
the same observations, rewards, terminations, truncations and infos (``"landmark"``,
``"agent_position"`` with their ``"_key"`` masks), with gymnasium's default next-step autoreset (a
copy that ended is reset, and its action ignored, on the following ``step``). Resets (and with
``randomize_layout_each_episode`` the new layouts) are done by one ``Navigation2D`` per copy, so the
seeding and layouts are that class's. ``tests/envs/test_navigation_vector.py`` checks the equality,
step by step, through autoresets, and through an RLlib env runner.

RLlib builds it when ``gym_env_vectorize_mode: vector_entry_point`` (RLlib then passes ``num_envs`` in the
env config, and the registered creator builds this class); the tuned navigation examples
set it (speed only).
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from rllib_sipo.envs.navigation import (
    INFO_AGENT_POSITION,
    INFO_LANDMARK,
    NO_LANDMARK,
    TOUCH_REWARD,
    Navigation2D,
    step_positions,
)


class Navigation2DVector(VectorEnv):
    """``num_envs`` Navigation2D copies (same keyword arguments as ``Navigation2D``), stepped as arrays."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, **env_config: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs={num_envs!r} is invalid: it must be an int >= 1. Fix: pass e.g. 32.")
        self.envs: List[Navigation2D] = [Navigation2D(**env_config) for _ in range(num_envs)]
        first = self.envs[0]
        self.num_envs = num_envs
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, num_envs)
        self.action_space = batch_space(first.action_space, num_envs)
        self.dt, self.agent_size, self.touch_distance = first.dt, first.agent_size, first.touch_distance
        self.max_episode_steps = first.max_episode_steps
        self._positions = np.zeros((num_envs, 2))
        self._landmarks = np.stack([env.landmark_positions for env in self.envs])
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._started = False

    def reset(self, *, seed: Optional[Union[int, Sequence[Optional[int]]]] = None, options: Optional[dict] = None):
        """Resets every copy; ``seed``: an int (copy i gets ``seed + i``, as ``SyncVectorEnv``) or one per copy."""
        if seed is None or isinstance(seed, int):
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(f"reset(seed=...) got {len(seeds)} seeds for {self.num_envs} envs; pass one per env.")
        for i, env_seed in enumerate(seeds):
            self._reset_copy(i, seed=env_seed, options=options)
        self._autoreset[:] = False
        self._started = True
        landmarks = np.full(self.num_envs, NO_LANDMARK, dtype=int)
        return self._observations(), self._infos(landmarks)

    def step(self, actions):
        if not self._started:
            raise RuntimeError("Navigation2DVector.step() was called before reset(). Fix: call reset() first.")
        actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, 2)
        resetting = self._autoreset.copy()
        moving = ~resetting
        for i in np.flatnonzero(resetting):  # next-step autoreset: this step only resets the copy
            self._reset_copy(i)
        self._positions[moving] = step_positions(self._positions[moving], actions[moving], self.dt, self.agent_size)
        self._steps[moving] += 1
        distances = np.linalg.norm(self._landmarks - self._positions[:, None, :], axis=-1)
        nearest = np.argmin(distances, axis=1)
        touched = distances[np.arange(self.num_envs), nearest] < self.touch_distance
        landmarks = np.where(moving & touched, nearest, NO_LANDMARK)
        terminated = landmarks != NO_LANDMARK
        truncated = moving & ~terminated & (self._steps >= self.max_episode_steps)
        rewards = np.where(terminated, TOUCH_REWARD, 0.0)
        self._autoreset = terminated | truncated
        return self._observations(), rewards, terminated, truncated, self._infos(landmarks)

    def _reset_copy(self, i: int, seed: Optional[int] = None, options: Optional[dict] = None) -> None:
        env = self.envs[i]
        env.reset(seed=seed, options=options)
        self._positions[i] = env.agent_position
        self._landmarks[i] = env.landmark_positions
        self._steps[i] = 0

    def _observations(self) -> np.ndarray:
        return np.concatenate([self._positions, self._landmarks.reshape(self.num_envs, -1)], axis=1).astype(np.float32)

    def _infos(self, landmarks: np.ndarray) -> Dict[str, np.ndarray]:
        """The infos ``SyncVectorEnv`` builds from every copy's info dict (values and ``_key`` masks)."""
        present = np.ones(self.num_envs, dtype=bool)
        return {
            INFO_LANDMARK: landmarks.astype(int),
            f"_{INFO_LANDMARK}": present,
            INFO_AGENT_POSITION: self._positions.astype(np.float32),
            f"_{INFO_AGENT_POSITION}": present.copy(),
        }

    def close_extras(self, **kwargs) -> None:
        for env in getattr(self, "envs", ()):  # also when __init__ refused its arguments
            env.close()
