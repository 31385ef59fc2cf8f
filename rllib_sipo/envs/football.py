"""Google Research Football (GRF) academy scenarios as a PettingZoo ``ParallelEnv`` (paper Sec. 5.3, App. C.2).

Optional: needs the ``gfootball`` package, which is imported only when a :class:`Football` env is built.
Without it the constructor raises an ``ImportError`` naming the package and the install command
(:data:`INSTALL_HINT`; ``docs/football.md`` has the details).

Scenarios and agents
    ``academy_3_vs_1_with_keeper`` (3v1), ``academy_counterattack_easy`` (CA) and ``academy_corner``
    (corner), the three GRF scenarios of the paper (Sec. 5.3, Table 4). Each agent controls one
    left-team player; the number of agents is MAPPO's (Yu et al., 2021, "The Surprising Effectiveness
    of PPO in Cooperative Multi-Agent Games", whose GRF scripts (``--num_agents``) the paper's
    implementation follows, Sec. 5.2 / App. D.2): 3 in 3v1, 4 in CA, 10 in corner (:data:`SCENARIOS`).
    The built-in AI plays every other player. Which player an agent moves is chosen by the GRF engine
    and switches during an episode, as a human player's control does (in 3v1 the goalkeeper is
    sometimes one of the three); ``info["active_player"]`` says which one. The global state below is
    therefore indexed by the players' fixed left-team positions, never by agent.

Observation of agent ``k`` (float32, ``115 + n`` numbers)
    GRF's "simple115v2" vector of that agent (App. C.2), computed by gfootball's own
    ``Simple115StateWrapper.convert_observation`` from the raw observation: left team positions (22)
    and directions (22), right team positions (22) and directions (22), absent players -1; ball
    position (3) and direction (3); ball owner one-hot (none, left, right); the active player one-hot
    (11); the game mode one-hot (7). Then a one-hot agent id of length ``n`` (the number of agents),
    so that one shared policy is agent-ID-conditioned (Sec. 5.2 "Implementation").
    Bounds: ``(-inf, inf)`` for the 115 numbers (as gfootball declares them), ``[0, 1]`` for the id.

Action of each agent
    ``Discrete(19)``: GRF's default action set (idle, 8 moves, passes, shot, sprint, dribble, ...).

Reward (App. C.2: "scoring" and "checkpoint" rewards, "shared across all agents")
    gfootball gives each agent its own reward: +1 for a goal scored (-1 conceded), and with
    ``rewards="scoring,checkpoints"`` 0.1 for each of 10 distance-to-goal zones the ball carrier's
    agent reaches for the first time (all its remaining zones on a goal). Every agent receives the team
    reward, the SUM of those per-agent rewards, as MAPPO's GRF wrapper does with its default
    ``share_reward``. ``info["player_reward"]`` keeps each agent's own gfootball reward.

Episode end
    The academy scenarios end on a goal, when the ball goes out of play, on a change of possession
    (except corner) or when time runs out (``game_duration = 400``: the 401st step reaches
    ``steps_left == 0``). The first three are terminations, the time limit is a truncation (also when a
    goal falls on that very step). Every agent ends together; ``agents`` is then empty and
    ``step`` raises ``RuntimeError`` until ``reset``.

Global state: SIPO's diversity features (App. C.2: "the position and velocity of all attackers and the ball")
    ``state()`` / ``state_space`` / ``info["global_state"]`` (float32, ``4 m + 6`` numbers for ``m``
    attackers): the (x, y) positions of the attackers in left-team order, then their (x, y) velocities
    (gfootball's per-step ``left_team_direction``), then the ball's (x, y, z) position and its (x, y, z)
    velocity (``ball_direction``). The attackers are the left (attacking) team's outfield players,
    everyone but the goalkeeper: 3 in 3v1 (18 numbers, 72 when 4 states are stacked), 10 in CA and
    corner (46 numbers). :attr:`Football.attacker_indices` lists their left-team indices. Use it with
    ``diversity_features: "info:global_state"``, exactly like ``CooperativeLandmarks``.

Seeding
    ``reset(seed=s)`` seeds the env's generator, which draws the GRF engine seed of this and every later
    episode (``reset()`` without a seed continues the sequence), so equal seeds and equal actions replay
    equal episodes. :attr:`Football.engine_seed` is the current episode's engine seed.

Info keys (every agent, after ``reset`` and after every ``step``)
    ``"global_state"`` (float32 copy of ``state()``), ``"active_player"`` (left-team index of the player
    this agent controls), ``"player_reward"`` (this agent's own gfootball reward this step, 0 after
    ``reset``), ``"score_reward"`` (the goal part of it: +1 scored, -1 conceded, 0 otherwise).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from rllib_sipo.envs.navigation import require_int

GFOOTBALL_PACKAGE = "gfootball"
INSTALL_HINT = (
    "apt-get install -y libsdl2-dev libsdl2-image-dev libsdl2-ttf-dev libsdl2-gfx-dev libboost-thread-dev "
    "libboost-system-dev libboost-filesystem-dev libboost-python-dev libgl1-mesa-dev libegl-dev && "
    "pip install psutil setuptools wheel && "
    'pip install --no-build-isolation gfootball==2.10.2 "gym==0.25.2" six'
)
"""The install command that works here (gfootball builds its C++ engine from source: 5-30 minutes)."""


@dataclass(frozen=True)
class FootballScenario:
    """One GRF academy scenario: its gfootball level name and how many left players the agents control."""

    level: str
    short_name: str
    num_agents: int
    """Controlled left-team players, as in MAPPO's GRF scripts (Yu et al., 2021)."""
    left_players: int
    """Left-team size, goalkeeper included: the most players the agents can control."""


SCENARIOS = {
    s.level: s
    for s in (
        FootballScenario("academy_3_vs_1_with_keeper", "3v1", 3, 4),
        FootballScenario("academy_counterattack_easy", "CA", 4, 11),
        FootballScenario("academy_corner", "corner", 10, 11),
    )
}
DEFAULT_SCENARIO = "academy_3_vs_1_with_keeper"
SIMPLE115_DIM = 115  # GRF's "simple115v2" observation (App. C.2)
REWARD_CHOICES = ("scoring", "scoring,checkpoints")
DEFAULT_REWARDS = "scoring,checkpoints"  # App. C.2
NUM_ACTIONS = 19  # gfootball's default action set
GOALKEEPER_ROLE = 0  # e_PlayerRole_GK in gfootball's raw "left_team_roles"
ENGINE_SEED_HIGH = 2_000_000_000  # gfootball draws its own engine seeds from [0, 2e9]

AGENT_ID_PREFIX = "agent_"
INFO_GLOBAL_STATE = "global_state"
INFO_ACTIVE_PLAYER = "active_player"
INFO_PLAYER_REWARD = "player_reward"
INFO_SCORE_REWARD = "score_reward"


def import_gfootball():
    """Imports gfootball's env module, or raises ``ImportError`` saying what to install and how."""
    try:
        import gfootball.env as football_env
        from gfootball.env import wrappers
    except ImportError as error:
        raise ImportError(
            f"The Football env needs the optional package '{GFOOTBALL_PACKAGE}' (Google Research Football), "
            f"which could not be imported ({error}). Fix: install it with\n    {INSTALL_HINT}\n"
            "or, in a checkout of rllib-sipo, with the same first two steps and then "
            '`pip install --no-build-isolation -e ".[football]"` (see docs/football.md).'
        ) from error
    return football_env, wrappers


def global_state_from_raw(raw: dict, attacker_indices) -> np.ndarray:
    """The diversity features of one raw gfootball observation (any controlled player's: they share
    the pitch), float32 ``(4 m + 6,)``: attacker positions, attacker velocities, ball position, ball
    velocity (see the module docstring)."""
    players = np.asarray(attacker_indices, dtype=np.int64)
    parts = [
        np.asarray(raw["left_team"])[players].reshape(-1),
        np.asarray(raw["left_team_direction"])[players].reshape(-1),
        np.asarray(raw["ball"]).reshape(3),
        np.asarray(raw["ball_direction"]).reshape(3),
    ]
    return np.concatenate(parts).astype(np.float32)


class Football(ParallelEnv):
    """A GRF academy scenario, one agent per controlled left-team player; see the module docstring.

    Keyword-only arguments (RLlib passes ``env_config`` as keyword arguments):

    * ``scenario``: one of :data:`SCENARIOS` (default 3v1);
    * ``num_agents``: controlled left-team players; default the MAPPO count of the scenario;
    * ``rewards``: ``"scoring,checkpoints"`` (App. C.2, default) or ``"scoring"``.

    The team size is stored as ``team_size``: PettingZoo's ``num_agents`` counts the *live* agents.
    """

    metadata = {"name": "football_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self, *, scenario: str = DEFAULT_SCENARIO, num_agents: Optional[int] = None, rewards: str = DEFAULT_REWARDS
    ):
        if scenario not in SCENARIOS:
            raise ValueError(
                f"scenario={scenario!r} is invalid: it must be one of {sorted(SCENARIOS)} (the "
                f"paper's GRF scenarios). Fix: pass e.g. scenario={DEFAULT_SCENARIO!r}."
            )
        if rewards not in REWARD_CHOICES:
            raise ValueError(
                f"rewards={rewards!r} is invalid: it must be one of {list(REWARD_CHOICES)}. Fix: "
                f"pass rewards={DEFAULT_REWARDS!r} (paper App. C.2)."
            )
        self.scenario = SCENARIOS[scenario]
        self.team_size = require_int("num_agents", self.scenario.num_agents if num_agents is None else num_agents, 1)
        if self.team_size > self.scenario.left_players:
            raise ValueError(
                f"num_agents={num_agents!r} is invalid for scenario {scenario!r}: its left team has "
                f"{self.scenario.left_players} players, so at most {self.scenario.left_players} can be "
                f"controlled. Fix: pass num_agents <= {self.scenario.left_players}, or leave it unset "
                f"for MAPPO's {self.scenario.num_agents}."
            )
        self.rewards = rewards
        football_env, wrappers = import_gfootball()
        self._to_simple115 = wrappers.Simple115StateWrapper.convert_observation
        self._env = football_env.create_environment(
            env_name=scenario,
            representation="raw",
            rewards=rewards,
            render=False,
            write_goal_dumps=False,
            write_full_episode_dumps=False,
            write_video=False,
            number_of_left_players_agent_controls=self.team_size,
            number_of_right_players_agent_controls=0,
            other_config_options={"game_engine_random_seed": 0},
        )
        # The construction already reset the engine once (gfootball does so in its constructor).
        raw = self._env.unwrapped.observation()
        assert len(raw) == self.team_size, f"gfootball gave {len(raw)} observations for {self.team_size} agents"
        assert len(raw[0]["left_team"]) == self.scenario.left_players, "SCENARIOS disagrees with gfootball"
        roles = np.asarray(raw[0]["left_team_roles"])
        self.attacker_indices = tuple(int(i) for i in np.flatnonzero(roles != GOALKEEPER_ROLE))

        self.possible_agents = [f"{AGENT_ID_PREFIX}{k}" for k in range(self.team_size)]
        self.agents: list[str] = []
        self.render_mode = None
        obs_low = np.concatenate([np.full(SIMPLE115_DIM, -np.inf), np.zeros(self.team_size)]).astype(np.float32)
        obs_high = np.concatenate([np.full(SIMPLE115_DIM, np.inf), np.ones(self.team_size)]).astype(np.float32)
        self.observation_spaces = {
            agent: gym.spaces.Box(obs_low, obs_high, dtype=np.float32) for agent in self.possible_agents
        }
        self.action_spaces = {agent: gym.spaces.Discrete(NUM_ACTIONS) for agent in self.possible_agents}
        state_dim = 4 * len(self.attacker_indices) + 6
        self.state_space = gym.spaces.Box(-np.inf, np.inf, shape=(state_dim,), dtype=np.float32)
        self._rng = np.random.default_rng()
        self.engine_seed: Optional[int] = None  # set by reset()
        self._raw = raw

    def observation_space(self, agent: str) -> gym.spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Discrete:
        return self.action_spaces[agent]

    @property
    def raw_observation(self) -> list:
        """gfootball's raw observation of the current step, one dict per controlled player (not a copy)."""
        return self._raw

    def state(self) -> np.ndarray:
        """Global state (the diversity features): see the module docstring."""
        return global_state_from_raw(self._raw[0], self.attacker_indices)

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode whose GRF engine seed is drawn from the env's generator (seeded by ``seed``)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.engine_seed = int(self._rng.integers(0, ENGINE_SEED_HIGH))
        config = self._env.unwrapped._config  # gfootball 2.10.2 reads the episode's seed from its config
        config["game_engine_random_seed"] = self.engine_seed
        # gfootball fixes this once per env from its first seed's parity; per episode is reproducible.
        config["reverse_team_processing"] = bool(self.engine_seed % 2)
        self._raw = self._env.reset()
        self.agents = list(self.possible_agents)
        zeros = np.zeros(self.team_size, dtype=np.float32)
        return self._observations(), self._infos(zeros, zeros)

    def step(self, actions: dict):
        if not self.agents:
            raise RuntimeError(
                "Football.step() was called before reset() or after the episode ended. Fix: call reset() first."
            )
        missing = [agent for agent in self.agents if agent not in actions]
        if missing:
            raise ValueError(
                f"actions has no entry for live agent(s) {missing}: every live agent must act each "
                f"step. Fix: pass an action in [0, {NUM_ACTIONS - 1}] for each of {self.agents}."
            )
        joint = [int(actions[agent]) for agent in self.possible_agents]
        self._raw, player_rewards, done, info = self._env.step(joint if self.team_size > 1 else joint[0])
        player_rewards = np.atleast_1d(np.asarray(player_rewards, dtype=np.float32))
        score = np.full(self.team_size, float(info["score_reward"]), dtype=np.float32)
        team_reward = float(player_rewards.sum())  # MAPPO's share_reward: every agent gets the team sum
        truncated = bool(done) and int(self._raw[0]["steps_left"]) <= 0
        terminated = bool(done) and not truncated
        observations, infos = self._observations(), self._infos(player_rewards, score)
        rewards = {agent: team_reward for agent in self.agents}
        terminations = {agent: terminated for agent in self.agents}
        truncations = {agent: truncated for agent in self.agents}
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def close(self) -> None:
        self._env.close()

    def _observations(self) -> dict:
        simple115 = np.asarray(self._to_simple115(self._raw, True), dtype=np.float32).reshape(self.team_size, -1)
        ids = np.eye(self.team_size, dtype=np.float32)
        return {agent: np.concatenate([simple115[k], ids[k]]) for k, agent in enumerate(self.possible_agents)}

    def _infos(self, player_rewards: np.ndarray, score_rewards: np.ndarray) -> dict:
        global_state = self.state()
        return {
            agent: {
                INFO_GLOBAL_STATE: global_state.copy(),
                INFO_ACTIVE_PLAYER: int(self._raw[k]["active"]),
                INFO_PLAYER_REWARD: float(player_rewards[k]),
                INFO_SCORE_REWARD: float(score_rewards[k]),
            }
            for k, agent in enumerate(self.possible_agents)
        }
