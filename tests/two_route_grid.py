"""A 5 x 5 grid with three corridors from start to goal: the small task of the slow "other route" test.

The task nobody tuned SIPO for, shrunk to what trains in a minute: start ``(0, 2)`` and goal ``(4, 2)``
on the middle row, joined by the straight corridor (row 2, 4 steps) and two detours through the top
(row 4) and bottom (row 0) rows (8 steps each). Walls fill rows 1 and 3 between columns 1 and 3, so a
route is decided by the row on which an episode crosses the middle column (:func:`route`). Strategies
differ along the path, not at its ends: every route shares its start and its goal, as on the PointMaze
of ``benchmarks/own_envs.py``.

Observation: the agent's cell ``(x, y)`` as ``Box(0, 4, (2,), float32)`` (bounded, so the population's
feature scale comes from the space). Actions: ``Discrete(4)``, right, up, left, down; a move into a wall
or off the grid keeps the agent in place. Reward 1 on reaching the goal, which ends the episode; the
episode is truncated after :data:`MAX_EPISODE_STEPS` steps. Plain PPO takes the straight corridor.
"""

from __future__ import annotations

from typing import Optional

import gymnasium as gym
import numpy as np

SIZE = 5
START, GOAL = (0, 2), (4, 2)
WALLS = frozenset((x, y) for x in (1, 2, 3) for y in (1, 3))
MOVES = ((1, 0), (0, 1), (-1, 0), (0, -1))  # right, up, left, down
MAX_EPISODE_STEPS = 40
STRAIGHT, TOP, BOTTOM, NONE = "straight", "top", "bottom", "none"
MIDDLE_COLUMN = 2
ROUTE_OF_ROW = {2: STRAIGHT, 4: TOP, 0: BOTTOM}
#: Plain PPO settings for this grid (what a user would pick for a small discrete task, no SIPO tuning), the
#: budget and the population size of the slow learning test and of ``own_envs.py --task two-route-grid``.
PPO_SETTINGS = {
    "num_env_runners": 0,
    "num_envs_per_env_runner": 4,
    "train_batch_size_per_learner": 1000,
    "minibatch_size": 250,
    "num_epochs": 10,
    "model_config": {"fcnet_hiddens": [64, 64]},
    "lr": 3e-4,
    "entropy_coeff": 0.01,
    "diversity_features": [0, 1],
}
STEPS_PER_POLICY = 20000
NUM_POLICIES = 2


class TwoRouteGrid(gym.Env):
    """The grid described in the module docstring (``env_config`` is accepted and ignored)."""

    def __init__(self, env_config: Optional[dict] = None):
        self.observation_space = gym.spaces.Box(0.0, float(SIZE - 1), (2,), np.float32)
        self.action_space = gym.spaces.Discrete(len(MOVES))
        self._cell = START
        self._steps = 0

    def _observation(self) -> np.ndarray:
        return np.asarray(self._cell, np.float32)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        self._cell, self._steps = START, 0
        return self._observation(), {}

    def step(self, action):
        dx, dy = MOVES[int(action)]
        x, y = self._cell[0] + dx, self._cell[1] + dy
        if 0 <= x < SIZE and 0 <= y < SIZE and (x, y) not in WALLS:
            self._cell = (x, y)
        self._steps += 1
        terminated = self._cell == GOAL
        truncated = not terminated and self._steps >= MAX_EPISODE_STEPS
        return self._observation(), float(terminated), terminated, truncated, {}


def route(cells: np.ndarray) -> str:
    """The route of one episode from its visited cells ``(n, 2)``: the row on which it crossed the middle
    column (``straight`` / ``top`` / ``bottom``), ``none`` if it never reached the middle column."""
    rows = [int(round(y)) for x, y in np.asarray(cells) if int(round(x)) == MIDDLE_COLUMN]
    return ROUTE_OF_ROW.get(rows[0], NONE) if rows else NONE
