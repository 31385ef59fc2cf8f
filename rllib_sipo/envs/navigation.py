"""2-D navigation with one agent and ``N_L`` landmarks (paper Sec. 4.1, App. C.1).

The paper uses this environment to compare population-based training with iterative learning
(Table 1, Fig. 2): every landmark is one strategy, and a method is scored by how many distinct
landmarks its ``N_L`` policies reach. App. C.1 gives the structure; the paper gives no numbers for the
sizes, so the defaults below are ours (each constant says where its value comes from).

Geometry
    Arena ``[-1, 1]^2``. The agent is a circle of radius ``a = agent_size``, the landmarks are circles
    of radius ``b = landmark_size``. The agent's centre is clipped to ``[-1 + a, 1 - a]^2`` so the
    agent circle stays inside the arena; landmark centres are drawn in ``[-1 + b, 1 - b]^2``.

Layout (App. C.1)
    Landmark centres are drawn uniformly, one after another, each by rejection sampling inside the
    region left free by the earlier ones: pairwise centre distances must exceed ``c + 2(a + b)``
    (``c = final_state_threshold``), so the agent's final states at two different landmarks are more
    than ``c`` apart. We add one rule the paper leaves implicit: every centre is more than
    ``a + b + c`` from the start, so the start is not a final state and the agent travels at least
    ``c`` before it touches anything. If a layout cannot be placed, the constructor raises
    ``ValueError`` naming the numbers. By default the layout is fixed by ``layout_seed``, so every
    episode and every env copy (RLlib creates one per env runner) sees the same landmarks and the
    landmarks are distinct, repeatable strategies; ``randomize_layout_each_episode=True`` redraws it
    on every ``reset`` from the env's ``np_random`` (seeded by ``reset(seed=...)``), as the paper does.

Spaces
    Action: ``Box(-1, 1, (2,), float32)``, the agent's velocity; actions outside the box are clipped.
    Observation: ``Box(-1, 1, (2 + 2 N_L,), float32)``: agent position, then every landmark centre
    (App. C.1: "the positions of the agent and all landmarks", 10 numbers for 4 landmarks).

Dynamics
    ``x_{t+1} = clip(x_t + dt * v_t)`` with ``dt = 0.1`` (App. C.1). The agent starts at
    ``start_position`` (arena centre by default) every episode.

Reward and episode end
    Reward ``1.0`` on the step the agent touches a landmark (centre distance ``< a + b``), and the
    episode terminates; ``0.0`` on every other step (Sec. 4.1: "+1 if the agent successfully navigates
    to landmarks and 0 otherwise"; App. C.1 has a typo, "0 if ... and 0 otherwise"). The spacing rule
    makes touching two landmarks at once impossible. The episode is truncated after
    ``max_episode_steps`` steps (1000, App. C.1); ``truncated`` is only set when it has not terminated.
    Calling ``step`` before ``reset`` or after the episode ended raises ``RuntimeError``.

Info keys (present after ``reset`` and after every ``step``)
    ``"landmark"``: index of the landmark touched at this step, ``-1`` otherwise.
    ``"agent_position"``: float32 copy of the agent's centre after the step.
"""

from __future__ import annotations

from numbers import Integral, Real
from typing import Any, Sequence

import gymnasium as gym
import numpy as np

ARENA_LOW = -1.0
ARENA_HIGH = 1.0
MAX_SPEED = 1.0
"""Bound of each velocity component: the action box is ``[-MAX_SPEED, MAX_SPEED]^2``."""

DEFAULT_NUM_LANDMARKS = 4
"""App. C.1 and Table 1 (the table also runs 5)."""
DEFAULT_MAX_EPISODE_STEPS = 1000
"""App. C.1: an episode ends after 1000 timesteps."""
DEFAULT_DT = 0.1
"""App. C.1: ``x_{t+1} = x_t + dt * v`` with ``dt = 0.1``."""
DEFAULT_AGENT_SIZE = 0.05
"""Ours (the paper gives no value): 5% of the half-width, a small dot next to the landmarks."""
DEFAULT_LANDMARK_SIZE = 0.1
"""Ours: twice the agent radius, so landmarks are easy to hit but leave room for 5 of them."""
DEFAULT_FINAL_STATE_THRESHOLD = 0.3
"""Ours: final states at different landmarks at least 0.3 apart (pairwise centre distance > 0.6),
which still places 5 landmarks in ``[-0.9, 0.9]^2`` outside the start exclusion disc (radius 0.45)
on every seed we tested (``tests/envs/test_navigation.py``)."""
DEFAULT_START_POSITION = (0.0, 0.0)
"""Arena centre, equally far from every side, so no landmark is favoured by the start."""
DEFAULT_LAYOUT_SEED = 0

TOUCH_REWARD = 1.0
NO_LANDMARK = -1
INFO_LANDMARK = "landmark"
INFO_AGENT_POSITION = "agent_position"

LAYOUT_CANDIDATES_PER_DRAW = 256
"""Uniform candidates drawn at once for one landmark; the first admissible one is kept."""
LAYOUT_MAX_RESTARTS = 100
"""Whole layouts restarted (when one landmark finds no admissible candidate) before giving up."""


def min_landmark_spacing(agent_size: float, landmark_size: float, final_state_threshold: float) -> float:
    """Pairwise landmark centre distance that must be exceeded: ``c + 2(a + b)`` (App. C.1)."""
    return final_state_threshold + 2.0 * (agent_size + landmark_size)


def min_start_clearance(agent_size: float, landmark_size: float, final_state_threshold: float) -> float:
    """Start-to-landmark centre distance that must be exceeded: ``a + b + c`` (our rule, see module doc)."""
    return agent_size + landmark_size + final_state_threshold


def sample_landmark_layout(
    rng: np.random.Generator,
    num_landmarks: int,
    *,
    landmark_size: float,
    min_spacing: float,
    starts: np.ndarray,
    min_clearance: float,
) -> np.ndarray:
    """Draws ``num_landmarks`` centres in ``[-1 + b, 1 - b]^2`` by sequential rejection sampling.

    Each centre is uniform over the part of the square more than ``min_spacing`` from the earlier
    centres and more than ``min_clearance`` from every row of ``starts`` (shape ``(S, 2)``). When one
    centre finds no admissible candidate, the whole layout restarts; after ``LAYOUT_MAX_RESTARTS``
    restarts a ``ValueError`` says which numbers to relax. Returns float64 ``(num_landmarks, 2)``.
    """
    low, high = ARENA_LOW + landmark_size, ARENA_HIGH - landmark_size
    starts = np.asarray(starts, dtype=np.float64).reshape(-1, 2)
    for _ in range(LAYOUT_MAX_RESTARTS):
        centres: list[np.ndarray] = []
        for _ in range(num_landmarks):
            candidates = rng.uniform(low, high, size=(LAYOUT_CANDIDATES_PER_DRAW, 2))
            blockers = [(starts, min_clearance)]
            if centres:
                blockers.append((np.stack(centres), min_spacing))
            admissible = np.ones(LAYOUT_CANDIDATES_PER_DRAW, dtype=bool)
            for points, distance in blockers:
                gaps = np.linalg.norm(candidates[:, None, :] - points[None, :, :], axis=-1)
                admissible &= (gaps > distance).all(axis=1)
            if not admissible.any():
                break
            centres.append(candidates[np.argmax(admissible)])
        if len(centres) == num_landmarks:
            return np.stack(centres)
    raise ValueError(
        f"Could not place num_landmarks={num_landmarks} landmarks with centres in [{low}, {high}]^2, "
        f"pairwise centre distance > {min_spacing:.3f} (= final_state_threshold + 2*(agent_size + "
        f"landmark_size)) and distance > {min_clearance:.3f} from the start(s) {starts.tolist()} "
        f"after {LAYOUT_MAX_RESTARTS} attempts. Fix: lower num_landmarks, agent_size, landmark_size or "
        f"final_state_threshold."
    )


def require_int(name: str, value: Any, minimum: int) -> int:
    """Returns ``value`` as ``int`` or raises ``ValueError`` naming the value, the rule and the fix."""
    if isinstance(value, bool) or not isinstance(value, Integral) or value < minimum:
        raise ValueError(
            f"{name}={value!r} is invalid: it must be an integer >= {minimum}. Fix: pass an "
            f"integer such as {name}={max(minimum, 1)}."
        )
    return int(value)


def require_float(name: str, value: Any, *, low: float, high: float, low_inclusive: bool) -> float:
    """Returns ``value`` as ``float`` if it lies in the stated interval, else raises ``ValueError``."""
    in_range = isinstance(value, Real) and not isinstance(value, bool) and np.isfinite(value)
    if in_range:
        above_low = value >= low if low_inclusive else value > low
        in_range = above_low and value < high
    if not in_range:
        bracket = "[" if low_inclusive else "("
        raise ValueError(
            f"{name}={value!r} is invalid: it must be a number in {bracket}{low}, {high}). "
            f"Fix: pass a value inside that interval."
        )
    return float(value)


def require_position(name: str, value: Any, bound: float) -> np.ndarray:
    """Returns a float64 ``(2,)`` position with both coordinates in ``[-bound, bound]``, else raises."""
    position = np.asarray(value, dtype=np.float64)
    if position.shape != (2,) or not np.all(np.abs(position) <= bound):
        raise ValueError(
            f"{name}={value!r} is invalid: it must be two numbers in [{-bound}, {bound}] "
            f"(the arena shrunk by agent_size, so the agent circle fits). Fix: pass e.g. "
            f"{name}={DEFAULT_START_POSITION}."
        )
    return position


def step_positions(positions: np.ndarray, actions: np.ndarray, dt: float, agent_size: float) -> np.ndarray:
    """App. C.1 dynamics: ``clip(x + dt * clip(v, -1, 1))``, agent circles kept inside the arena."""
    velocities = np.clip(actions, -MAX_SPEED, MAX_SPEED)
    return np.clip(positions + dt * velocities, ARENA_LOW + agent_size, ARENA_HIGH - agent_size)


def touched_landmark(position: np.ndarray, landmarks: np.ndarray, touch_distance: float) -> int:
    """Index of the landmark whose centre is closer than ``touch_distance`` to ``position``, else -1.

    With the App. C.1 spacing at most one landmark can qualify; the nearest one is returned.
    """
    distances = np.linalg.norm(landmarks - position, axis=-1)
    nearest = int(np.argmin(distances))
    return nearest if distances[nearest] < touch_distance else NO_LANDMARK


class Navigation2D(gym.Env):
    """One agent, ``num_landmarks`` landmarks; reaching any landmark gives +1 and ends the episode.

    See the module docstring for spaces, dynamics, reward and info keys. All arguments are keyword-only
    (RLlib passes its ``env_config`` dict as keyword arguments).
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        *,
        num_landmarks: int = DEFAULT_NUM_LANDMARKS,
        layout_seed: int = DEFAULT_LAYOUT_SEED,
        randomize_layout_each_episode: bool = False,
        max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS,
        agent_size: float = DEFAULT_AGENT_SIZE,
        landmark_size: float = DEFAULT_LANDMARK_SIZE,
        final_state_threshold: float = DEFAULT_FINAL_STATE_THRESHOLD,
        dt: float = DEFAULT_DT,
        start_position: Sequence[float] = DEFAULT_START_POSITION,
    ):
        self.num_landmarks = require_int("num_landmarks", num_landmarks, 1)
        self.layout_seed = require_int("layout_seed", layout_seed, 0)
        if not isinstance(randomize_layout_each_episode, (bool, np.bool_)):
            raise ValueError(
                f"randomize_layout_each_episode={randomize_layout_each_episode!r} is invalid: "
                f"it must be True or False. Fix: pass a bool."
            )
        self.randomize_layout_each_episode = bool(randomize_layout_each_episode)
        self.max_episode_steps = require_int("max_episode_steps", max_episode_steps, 1)
        half_width = (ARENA_HIGH - ARENA_LOW) / 2.0
        self.agent_size = require_float("agent_size", agent_size, low=0.0, high=half_width, low_inclusive=False)
        self.landmark_size = require_float(
            "landmark_size", landmark_size, low=0.0, high=half_width, low_inclusive=False
        )
        self.final_state_threshold = require_float(
            "final_state_threshold", final_state_threshold, low=0.0, high=np.inf, low_inclusive=True
        )
        self.dt = require_float("dt", dt, low=0.0, high=np.inf, low_inclusive=False)
        self.start_position = require_position("start_position", start_position, ARENA_HIGH - self.agent_size)

        self.touch_distance = self.agent_size + self.landmark_size
        self.min_spacing = min_landmark_spacing(self.agent_size, self.landmark_size, self.final_state_threshold)
        self.min_clearance = min_start_clearance(self.agent_size, self.landmark_size, self.final_state_threshold)

        self.action_space = gym.spaces.Box(-MAX_SPEED, MAX_SPEED, shape=(2,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(
            ARENA_LOW, ARENA_HIGH, shape=(2 + 2 * self.num_landmarks,), dtype=np.float32
        )

        self._landmarks = self._draw_layout(np.random.default_rng(self.layout_seed))
        self._position = self.start_position.copy()
        self._steps = 0
        self._episode_active = False

    @property
    def landmark_positions(self) -> np.ndarray:
        """Landmark centres of the current layout, float64 ``(num_landmarks, 2)`` (a copy)."""
        return self._landmarks.copy()

    @property
    def agent_position(self) -> np.ndarray:
        """The agent's centre, float64 ``(2,)`` (a copy)."""
        return self._position.copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.randomize_layout_each_episode:
            self._landmarks = self._draw_layout(self.np_random)
        self._position = self.start_position.copy()
        self._steps = 0
        self._episode_active = True
        return self._observation(), self._info(NO_LANDMARK)

    def step(self, action):
        if not self._episode_active:
            raise RuntimeError(
                "Navigation2D.step() was called before reset() or after the episode ended "
                "(terminated or truncated). Fix: call reset() first."
            )
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"action has shape {action.shape}: it must be a velocity of shape (2,).")
        self._position = step_positions(self._position, action, self.dt, self.agent_size)
        self._steps += 1
        landmark = touched_landmark(self._position, self._landmarks, self.touch_distance)
        terminated = landmark != NO_LANDMARK
        truncated = not terminated and self._steps >= self.max_episode_steps
        self._episode_active = not (terminated or truncated)
        reward = TOUCH_REWARD if terminated else 0.0
        return self._observation(), reward, terminated, truncated, self._info(landmark)

    def _draw_layout(self, rng: np.random.Generator) -> np.ndarray:
        return sample_landmark_layout(
            rng,
            self.num_landmarks,
            landmark_size=self.landmark_size,
            min_spacing=self.min_spacing,
            starts=self.start_position[None, :],
            min_clearance=self.min_clearance,
        )

    def _observation(self) -> np.ndarray:
        return np.concatenate([self._position, self._landmarks.reshape(-1)]).astype(np.float32)

    def _info(self, landmark: int) -> dict:
        return {INFO_LANDMARK: landmark, INFO_AGENT_POSITION: self._position.astype(np.float32)}
