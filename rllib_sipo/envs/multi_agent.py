"""Cooperative landmark covering: a small PettingZoo ``ParallelEnv`` with a global state (paper Sec. 5.2).

SIPO's multi-agent runs (SMAC, GRF) share one agent-ID-conditioned policy across agents and feed the
*global state* (all agents' state) to the intrinsic reward (Sec. 5.2, "Implementation"). This env is a
small stand-in with the same interface and several equally good joint strategies, so those code paths
can be tested in seconds.

Geometry and dynamics
    As ``Navigation2D`` (App. C.1): arena ``[-1, 1]^2``, agents are circles of radius ``agent_size``,
    landmarks circles of radius ``landmark_size``, velocity actions ``Box(-1, 1, (2,), float32)``
    (clipped), ``x_{t+1} = clip(x_t + dt * v_t)``. Agents do not collide with each other. Agent ``k``
    starts at ``START_RADIUS * (cos(2 pi k / n), sin(2 pi k / n))``. The landmark layout is fixed by
    ``layout_seed`` (same spacing rule as ``Navigation2D``, with every start kept clear), so every
    episode and every env copy sees the same landmarks.

Occupation rule, reward and episode end
    An agent whose centre comes closer than ``agent_size + landmark_size`` to a free landmark
    *occupies* it: it stops there and its later actions are ignored. A landmark holds at most one
    agent; an agent passing an occupied landmark is unaffected (if two agents reach the same free
    landmark on the same step, the one with the lower index occupies it). When every agent occupies a
    landmark (necessarily distinct ones) every agent gets the team reward ``1.0`` and every agent
    terminates; every other step gives ``0.0``. With ``n`` agents and ``L >= n`` landmarks there are
    ``L! / (L - n)!`` optimal assignments (6 with the defaults), the distinct strategies SIPO should
    find. After ``max_episode_steps`` steps (200) every agent is truncated. Once the episode ends
    ``agents`` is empty and ``step`` raises ``RuntimeError`` until ``reset``.

Spaces (``observation_space(agent)``/``action_space(agent)`` return the same object on every call)
    Observation of agent ``k`` (float32, ``2 n + 2 L + n`` numbers): own position, the other agents'
    positions in agent order, every landmark centre, one-hot agent id (so one shared policy can serve
    all agents, Sec. 5.2). Bounds ``[-1, 1]`` for positions, ``[0, 1]`` for the one-hot part.
    Global state ``state()`` / ``state_space``: float32 ``Box(-1, 1, (2 n,))``, all agents' positions
    in agent order.

Info keys (every agent, after ``reset`` and after every ``step``)
    ``"global_state"``: a float32 copy of ``state()``; SIPO's multi-agent diversity features.
    ``"occupied_landmark"``: index of the landmark this agent occupies, ``-1`` if none.
    ``"agent_position"``: float32 copy of this agent's centre.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from rllib_sipo.envs.navigation import (
    ARENA_HIGH,
    ARENA_LOW,
    DEFAULT_AGENT_SIZE,
    DEFAULT_DT,
    DEFAULT_FINAL_STATE_THRESHOLD,
    DEFAULT_LANDMARK_SIZE,
    DEFAULT_LAYOUT_SEED,
    MAX_SPEED,
    NO_LANDMARK,
    min_landmark_spacing,
    min_start_clearance,
    require_float,
    require_int,
    sample_landmark_layout,
    step_positions,
    touched_landmark,
)

DEFAULT_NUM_AGENTS = 2
DEFAULT_NUM_LANDMARKS = 3
"""One more landmark than agents: 3 * 2 = 6 optimal assignments, yet quick to solve."""
DEFAULT_MAX_EPISODE_STEPS = 200
"""The farthest landmark is at most ~1.4 away (14 steps at full speed); 200 leaves room to explore."""
START_RADIUS = 0.2
"""Agents start evenly spaced on this circle around the arena centre (0.4 apart for two agents)."""
START_DECIMALS = 12
TEAM_REWARD = 1.0

AGENT_ID_PREFIX = "agent_"
INFO_GLOBAL_STATE = "global_state"
INFO_OCCUPIED_LANDMARK = "occupied_landmark"
INFO_AGENT_POSITION = "agent_position"


def start_positions(num_agents: int) -> np.ndarray:
    """Fixed starts, float64 ``(num_agents, 2)``: evenly spaced on the circle of radius ``START_RADIUS``.

    Rounded to ``START_DECIMALS`` places so that, e.g., ``sin(pi)`` is exactly 0 rather than 1e-16.
    """
    angles = 2.0 * np.pi * np.arange(num_agents) / num_agents
    return np.round(START_RADIUS * np.stack([np.cos(angles), np.sin(angles)], axis=-1), START_DECIMALS)


class CooperativeLandmarks(ParallelEnv):
    """``num_agents`` agents must cover distinct landmarks together; see the module docstring.

    Keyword-only arguments (RLlib passes ``env_config`` as keyword arguments). The team size is stored as
    ``team_size``: PettingZoo's ``num_agents`` property counts the *live* agents (0 after the episode).
    """

    metadata = {"name": "cooperative_landmarks_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        *,
        num_agents: int = DEFAULT_NUM_AGENTS,
        num_landmarks: int = DEFAULT_NUM_LANDMARKS,
        layout_seed: int = DEFAULT_LAYOUT_SEED,
        max_episode_steps: int = DEFAULT_MAX_EPISODE_STEPS,
        agent_size: float = DEFAULT_AGENT_SIZE,
        landmark_size: float = DEFAULT_LANDMARK_SIZE,
        final_state_threshold: float = DEFAULT_FINAL_STATE_THRESHOLD,
        dt: float = DEFAULT_DT,
    ):
        # ``ParallelEnv.num_agents`` is a property (live agents), so the team size has its own name.
        self.team_size = require_int("num_agents", num_agents, 1)
        self.num_landmarks = require_int("num_landmarks", num_landmarks, 1)
        if self.num_landmarks < self.team_size:
            raise ValueError(
                f"num_landmarks={num_landmarks} is invalid with num_agents={num_agents}: every "
                f"agent needs its own landmark, so num_landmarks must be >= num_agents. Fix: "
                f"pass num_landmarks={num_agents} or more."
            )
        self.layout_seed = require_int("layout_seed", layout_seed, 0)
        self.max_episode_steps = require_int("max_episode_steps", max_episode_steps, 1)
        half_width = (ARENA_HIGH - ARENA_LOW) / 2.0
        self.agent_size = require_float(
            "agent_size", agent_size, low=0.0, high=half_width - START_RADIUS, low_inclusive=False
        )
        self.landmark_size = require_float(
            "landmark_size", landmark_size, low=0.0, high=half_width, low_inclusive=False
        )
        self.final_state_threshold = require_float(
            "final_state_threshold", final_state_threshold, low=0.0, high=np.inf, low_inclusive=True
        )
        self.dt = require_float("dt", dt, low=0.0, high=np.inf, low_inclusive=False)
        self.touch_distance = self.agent_size + self.landmark_size

        self.possible_agents = [f"{AGENT_ID_PREFIX}{k}" for k in range(self.team_size)]
        self.agents: list[str] = []
        self.render_mode = None
        self._starts = start_positions(self.team_size)
        self._landmarks = sample_landmark_layout(
            np.random.default_rng(self.layout_seed),
            self.num_landmarks,
            landmark_size=self.landmark_size,
            min_spacing=min_landmark_spacing(self.agent_size, self.landmark_size, self.final_state_threshold),
            starts=self._starts,
            min_clearance=min_start_clearance(self.agent_size, self.landmark_size, self.final_state_threshold),
        )

        positions_dim = 2 * self.team_size + 2 * self.num_landmarks
        obs_low = np.concatenate([np.full(positions_dim, ARENA_LOW), np.zeros(self.team_size)])
        obs_high = np.concatenate([np.full(positions_dim, ARENA_HIGH), np.ones(self.team_size)])
        self.observation_spaces = {
            agent: gym.spaces.Box(obs_low.astype(np.float32), obs_high.astype(np.float32), dtype=np.float32)
            for agent in self.possible_agents
        }
        self.action_spaces = {
            agent: gym.spaces.Box(-MAX_SPEED, MAX_SPEED, shape=(2,), dtype=np.float32) for agent in self.possible_agents
        }
        self.state_space = gym.spaces.Box(ARENA_LOW, ARENA_HIGH, shape=(2 * self.team_size,), dtype=np.float32)

        self._positions = self._starts.copy()
        self._occupied = np.full(self.team_size, NO_LANDMARK, dtype=np.int64)
        self._steps = 0

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Box:
        return self.action_spaces[agent]

    @property
    def landmark_positions(self) -> np.ndarray:
        """Landmark centres, float64 ``(num_landmarks, 2)`` (a copy)."""
        return self._landmarks.copy()

    @property
    def occupied_landmarks(self) -> np.ndarray:
        """Per agent (in agent order) the index of the landmark it occupies, ``-1`` if none (a copy)."""
        return self._occupied.copy()

    def state(self) -> np.ndarray:
        """Global state: all agents' positions in agent order, float32 ``(2 * num_agents,)``."""
        return self._positions.reshape(-1).astype(np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Puts every agent at its start; layout and starts are fixed, so ``seed`` changes nothing."""
        self.agents = list(self.possible_agents)
        self._positions = self._starts.copy()
        self._occupied[:] = NO_LANDMARK
        self._steps = 0
        return self._observations(), self._infos()

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError(
                "CooperativeLandmarks.step() was called before reset() or after the episode "
                "ended. Fix: call reset() first."
            )
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(
                f"actions has no entry for live agent(s) {missing}: every live agent must act "
                f"each step. Fix: pass a (2,) velocity for each of {self.agents}."
            )
        velocities = np.zeros((self.team_size, 2))  # occupying agents keep velocity 0: they stay put
        for k, agent in enumerate(self.possible_agents):
            if self._occupied[k] == NO_LANDMARK:
                velocities[k] = np.asarray(actions[agent], dtype=np.float64).reshape(2)
        self._positions = step_positions(self._positions, velocities, self.dt, self.agent_size)
        self._occupy_touched_landmarks()
        self._steps += 1

        solved = bool(np.all(self._occupied != NO_LANDMARK))
        out_of_time = not solved and self._steps >= self.max_episode_steps
        reward = TEAM_REWARD if solved else 0.0
        observations, infos = self._observations(), self._infos()
        rewards = {agent: reward for agent in self.agents}
        terminations = {agent: solved for agent in self.agents}
        truncations = {agent: out_of_time for agent in self.agents}
        if solved or out_of_time:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def _occupy_touched_landmarks(self) -> None:
        """Lower agent index first, so a tie on one free landmark goes to the lower index."""
        for k in range(self.team_size):
            if self._occupied[k] != NO_LANDMARK:
                continue
            landmark = touched_landmark(self._positions[k], self._landmarks, self.touch_distance)
            if landmark != NO_LANDMARK and landmark not in self._occupied:
                self._occupied[k] = landmark

    def _observations(self) -> dict:
        landmarks = self._landmarks.reshape(-1)
        observations = {}
        for k, agent in enumerate(self.possible_agents):
            others = np.delete(self._positions, k, axis=0).reshape(-1)
            one_hot = np.eye(self.team_size)[k]
            parts = [self._positions[k], others, landmarks, one_hot]
            observations[agent] = np.concatenate(parts).astype(np.float32)
        return observations

    def _infos(self) -> dict:
        global_state = self.state()
        return {
            agent: {
                INFO_GLOBAL_STATE: global_state.copy(),
                INFO_OCCUPIED_LANDMARK: int(self._occupied[k]),
                INFO_AGENT_POSITION: self._positions[k].astype(np.float32),
            }
            for k, agent in enumerate(self.possible_agents)
        }
