"""The ``N_G x N_G`` grid world of paper Sec. 4.2 (Fig. 3, Fig. 9, App. B.5) and its reference policies.

The paper uses it to show that action-based diversity measures can contradict intuition: two
policies that zigzag along the diagonal look alike, a policy along the boundary looks different, yet
action-based measures rate the two zigzags at least as far apart (Table 2). The measures are
computed in :mod:`rllib_sipo.evaluation.gridworld_measures`.

Coordinates
    A cell is ``(x, y)`` with integer ``x, y`` in ``[0, N_G - 1]``: ``x`` is the column, counted from the
    left edge, and ``y`` the row height, counted from the bottom edge. The agent starts at the top-left
    cell ``(0, N_G - 1)``; the goal is the bottom-right cell ``(N_G - 1, 0)``. With this convention an
    action's displacement is the embedding of App. B.5.2: "right" ``[1, 0]`` (+x), "down" ``[0, -1]`` (-y).

Spaces
    Action: ``Discrete(2)``, ``0 = RIGHT``, ``1 = DOWN``. Observation: ``Box(0, N_G - 1, (2,), float32)``,
    the agent's cell ``(x, y)``.

Dynamics, reward, episode end
    Deterministic. A move off the grid (right on the right edge, down on the bottom edge) keeps the
    agent in place. Reward ``1.0`` on the step that reaches the goal, which terminates the episode;
    ``0.0`` otherwise. Every optimal policy takes ``2(N_G - 1)`` steps. The episode is truncated after
    ``max_episode_steps`` steps (default ``4(N_G - 1)``, twice the shortest path; it must be at least
    ``2(N_G - 1)`` so the goal stays reachable). ``step`` before ``reset`` or after the episode ended
    raises ``RuntimeError``.

Reference policies (Fig. 3, Fig. 9; :func:`reference_policies`)
    The three optimal policies of Fig. 3, rebuilt from their trajectories as the authors' released
    grid-world script lists them (its 7 intermediate cells per policy, 1-based, mapped to ``(x, y)``
    here; the figure itself is not in the paper's text):

    - ``pi_1`` (purple), zigzag along the diagonal, right first: right, down, down, right, right,
      down, down, right (for ``N_G = 5``; in general ``right`` then pairs ``down down``, ``right right``
      ... until the goal). It is back on the diagonal ``x + y = N_G - 1`` after every second step.
    - ``pi_2`` (blue), its mirror image, down first: down, right, right, down, down, right, right, down.
      ``pi_1`` and ``pi_2`` meet on every second diagonal cell and take opposite actions there.
    - ``pi_3`` (red), boundary: ``N_G - 1`` times down along the left edge, then ``N_G - 1`` times
      right along the bottom edge.

    Each policy is a full table of actions, one per cell (the action-based measures need actions on
    states a policy never visits). App. B.5 lets actions off the drawn paths be arbitrary and
    "considered the same", so every table takes the actions of the other reference paths where they
    pass a cell (``pi_1``'s path over ``pi_3``'s over ``pi_2``'s where two of them cross), its own path
    over all of them, and elsewhere "down", or "right" on the bottom row (so every table is optimal
    from every cell). ``pi_1`` and ``pi_3`` then act differently only at the initial state, as
    App. B.5.1 and B.5.2 state. ``pi_1`` and ``pi_2`` act differently on ``N_G`` cells: the
    ``N_G - 1`` diagonal cells both visit (the start included) and the cell below the start, where
    ``pi_2`` turns right and ``pi_3`` (so also ``pi_1``) goes down. App. B.5.1 counts 4 + 4
    disagreements on the two trajectories (JSD_0 = 1/2) and App. B.5.2 7 cells (action L2 = sqrt(7));
    the first needs ``pi_1`` to turn right below the start, which contradicts ``pi_1`` agreeing with
    ``pi_3`` off the start (needed for JSD_0(pi_1, pi_3) = 1/8), and no table gives both 7 differing
    cells and the other counts. These tables keep the statements about ``pi_3``; the resulting values
    are in :mod:`rllib_sipo.evaluation.gridworld_measures`.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral
from typing import Any, Callable, NamedTuple

import gymnasium as gym
import numpy as np

RIGHT = 0
DOWN = 1
ACTION_EMBEDDINGS = np.array([[1.0, 0.0], [0.0, -1.0]])
"""Row ``a`` is action ``a``'s displacement in ``(x, y)`` and its embedding in App. B.5.2."""
_MOVES = ACTION_EMBEDDINGS.astype(np.int64)

DEFAULT_SIZE = 5
"""Fig. 3, Fig. 9 and Table 2 use ``N_G = 5``."""
GOAL_REWARD = 1.0


def start_cell(size: int) -> tuple[int, int]:
    """The top-left cell ``(0, size - 1)``, where every episode starts."""
    return 0, size - 1


def goal_cell(size: int) -> tuple[int, int]:
    """The bottom-right cell ``(size - 1, 0)``, whose arrival ends the episode with reward 1."""
    return size - 1, 0


def shortest_path_length(size: int) -> int:
    """``2(size - 1)``: the number of steps of every optimal policy."""
    return 2 * (size - 1)


def grid_cells(size: int) -> np.ndarray:
    """Every cell ``(x, y)``, float64 ``(size * size, 2)``, ``x``-major; the state set of App. B.5.2."""
    xs, ys = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    return np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)


def _require_size(size: Any) -> int:
    if isinstance(size, bool) or not isinstance(size, Integral) or size < 2:
        raise ValueError(
            f"size={size!r} is invalid: rule: the grid side N_G is an integer >= 2 (start and "
            f"goal must differ); fix: pass e.g. size={DEFAULT_SIZE}."
        )
    return int(size)


class GridWorld(gym.Env):
    """Navigate from the top-left to the bottom-right cell with "right" and "down" moves (Sec. 4.2).

    See the module docstring for coordinates, spaces, dynamics and reward. All arguments are
    keyword-only (RLlib passes its ``env_config`` dict as keyword arguments).

    Args:
        size: grid side ``N_G``.
        max_episode_steps: truncation step cap; ``None`` means ``4(size - 1)``.
        render_mode: ``None`` or ``"ansi"`` (``render()`` returns the grid as text).
    """

    metadata = {"render_modes": ["ansi"]}

    def __init__(
        self, *, size: int = DEFAULT_SIZE, max_episode_steps: int | None = None, render_mode: str | None = None
    ):
        self.size = _require_size(size)
        shortest = shortest_path_length(self.size)
        if max_episode_steps is None:
            max_episode_steps = 2 * shortest
        if (
            isinstance(max_episode_steps, bool)
            or not isinstance(max_episode_steps, Integral)
            or max_episode_steps < shortest
        ):
            raise ValueError(
                f"max_episode_steps={max_episode_steps!r} is invalid: rule: an integer >= 2*(size - 1) = "
                f"{shortest}, the length of the shortest path, or the goal is unreachable; fix: pass "
                f"max_episode_steps={2 * shortest} or None."
            )
        self.max_episode_steps = int(max_episode_steps)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(
                f"render_mode={render_mode!r} is invalid: rule: one of None, 'ansi'; fix: pass "
                f"render_mode='ansi' or leave it out."
            )
        self.render_mode = render_mode

        self.action_space = gym.spaces.Discrete(2)
        self.observation_space = gym.spaces.Box(0.0, float(self.size - 1), shape=(2,), dtype=np.float32)
        self._goal = np.array(goal_cell(self.size), dtype=np.int64)
        self._cell = np.array(start_cell(self.size), dtype=np.int64)
        self._steps = 0
        self._episode_active = False

    @property
    def agent_cell(self) -> tuple[int, int]:
        """The agent's current cell ``(x, y)``."""
        return int(self._cell[0]), int(self._cell[1])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._cell = np.array(start_cell(self.size), dtype=np.int64)
        self._steps = 0
        self._episode_active = True
        return self._observation(), {}

    def step(self, action):
        if not self._episode_active:
            raise RuntimeError(
                "GridWorld.step() was called before reset() or after the episode ended "
                "(terminated or truncated). Fix: call reset() first."
            )
        if not self.action_space.contains(action):
            raise ValueError(
                f"action={action!r} is invalid: rule: 0 (right) or 1 (down); fix: pass an "
                f"integer from the action space Discrete(2)."
            )
        self._cell = np.clip(self._cell + _MOVES[int(action)], 0, self.size - 1)
        self._steps += 1
        terminated = bool(np.array_equal(self._cell, self._goal))
        truncated = not terminated and self._steps >= self.max_episode_steps
        self._episode_active = not (terminated or truncated)
        reward = GOAL_REWARD if terminated else 0.0
        return self._observation(), reward, terminated, truncated, {}

    def render(self) -> str | None:
        """Text grid, top row first: ``A`` agent, ``G`` goal, ``.`` empty (``render_mode="ansi"``)."""
        if self.render_mode != "ansi":
            return None
        rows = []
        for y in range(self.size - 1, -1, -1):
            row = ["." for _ in range(self.size)]
            if y == self._goal[1]:
                row[self._goal[0]] = "G"
            if y == self._cell[1]:
                row[self._cell[0]] = "A"
            rows.append(" ".join(row))
        return "\n".join(rows) + "\n"

    def _observation(self) -> np.ndarray:
        return self._cell.astype(np.float32)


class Rollout(NamedTuple):
    """One episode: ``states`` float64 ``(T + 1, 2)`` from the start to the last cell (both included),
    ``actions`` int64 ``(T,)``, ``rewards`` float64 ``(T,)``, and whether the goal was reached."""

    states: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: bool


def rollout(policy: Callable[[np.ndarray], int], *, env: GridWorld | None = None) -> Rollout:
    """Runs ``policy`` (observation -> action) for one episode; ``env`` defaults to
    ``GridWorld(size=policy.size)`` for a :class:`ReferencePolicy`."""
    if env is None:
        env = GridWorld(size=policy.size)
    observation, _ = env.reset()
    states, actions, rewards = [observation], [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action = int(policy(observation))
        observation, reward, terminated, truncated, _ = env.step(action)
        states.append(observation)
        actions.append(action)
        rewards.append(reward)
    return Rollout(
        np.asarray(states, dtype=np.float64),
        np.asarray(actions, dtype=np.int64),
        np.asarray(rewards, dtype=np.float64),
        bool(terminated),
    )


@dataclass(frozen=True, eq=False)
class ReferencePolicy:
    """A deterministic grid-world policy given by its table: ``table[x, y]`` is the action at ``(x, y)``.

    Calling it on an observation returns the action; :meth:`actions` and :meth:`action_probs` evaluate
    it on many states (the inputs of the action-based measures), :meth:`trajectory` rolls it out.
    """

    name: str
    description: str
    table: np.ndarray

    def __post_init__(self):
        table = np.array(self.table, dtype=np.int64)
        if table.ndim != 2 or table.shape[0] != table.shape[1] or not np.isin(table, (RIGHT, DOWN)).all():
            raise ValueError(
                f"ReferencePolicy {self.name!r}: table has shape {table.shape}; rule: a square "
                f"(size, size) array of actions 0 (right) / 1 (down); fix: build it with "
                f"reference_policies(size)."
            )
        table.setflags(write=False)
        object.__setattr__(self, "table", table)

    @property
    def size(self) -> int:
        """The grid side ``N_G`` this table covers."""
        return self.table.shape[0]

    def actions(self, states) -> np.ndarray:
        """Action index per state, int64 ``(n,)``, for cells given as ``(n, 2)`` coordinates."""
        cells = np.rint(np.asarray(states, dtype=np.float64)).astype(np.int64).reshape(-1, 2)
        if np.any(cells < 0) or np.any(cells >= self.size):
            raise ValueError(
                f"ReferencePolicy {self.name!r}: states outside the {self.size} x {self.size} "
                f"grid; rule: 0 <= x, y <= {self.size - 1}; fix: pass cells of this grid."
            )
        return self.table[cells[:, 0], cells[:, 1]]

    def action_probs(self, states) -> np.ndarray:
        """One-hot action distributions, float64 ``(n, 2)`` (the policy is deterministic)."""
        return np.eye(2)[self.actions(states)]

    def trajectory(self) -> np.ndarray:
        """States of its rollout from the start to the goal, float64 ``(2(N_G - 1) + 1, 2)``."""
        return rollout(self).states

    def __call__(self, observation) -> int:
        return int(self.actions(observation)[0])


def zigzag_actions(size: int, first: int) -> list[int]:
    """The diagonal zigzag of ``pi_1`` (``first = RIGHT``) or ``pi_2`` (``first = DOWN``): ``first``, then
    pairs of the other action and ``first`` in turn, ``2(size - 1)`` moves in all."""
    other = DOWN if first == RIGHT else RIGHT
    return [first if ((step + 1) // 2) % 2 == 0 else other for step in range(shortest_path_length(size))]


def boundary_actions(size: int) -> list[int]:
    """``pi_3``'s path: down the left edge, then right along the bottom edge."""
    return [DOWN] * (size - 1) + [RIGHT] * (size - 1)


def path_cells(size: int, actions: list[int]) -> list[tuple[int, int]]:
    """The cells where each of ``actions`` is taken, from the start (the goal is not included)."""
    cells, cell = [], np.array(start_cell(size), dtype=np.int64)
    for action in actions:
        cells.append((int(cell[0]), int(cell[1])))
        cell = cell + _MOVES[action]
    return cells


def _paint(table: np.ndarray, size: int, actions: list[int]) -> np.ndarray:
    table = table.copy()
    for cell, action in zip(path_cells(size, actions), actions):
        table[cell] = action
    return table


def reference_policies(size: int = DEFAULT_SIZE) -> dict[str, ReferencePolicy]:
    """The three policies of Fig. 3 / Fig. 9, keyed ``"pi_1"``, ``"pi_2"``, ``"pi_3"`` (module docstring)."""
    size = _require_size(size)
    paths = {
        "pi_1": zigzag_actions(size, RIGHT),
        "pi_2": zigzag_actions(size, DOWN),
        "pi_3": boundary_actions(size),
    }
    cells = grid_cells(size).astype(np.int64)
    y = cells[:, 1].reshape(size, size)
    shared = np.where(y == 0, RIGHT, DOWN)  # off every path: optimal from every cell
    for name in ("pi_2", "pi_3", "pi_1"):  # later paths win where two cross
        shared = _paint(shared, size, paths[name])
    tables = {name: _paint(shared, size, path) for name, path in paths.items()}
    return {
        "pi_1": ReferencePolicy("pi_1", "zigzag along the diagonal, right first (purple in Fig. 3)", tables["pi_1"]),
        "pi_2": ReferencePolicy("pi_2", "zigzag along the diagonal, down first (blue in Fig. 3)", tables["pi_2"]),
        "pi_3": ReferencePolicy("pi_3", "boundary: down the left edge, then right (red in Fig. 3)", tables["pi_3"]),
    }
