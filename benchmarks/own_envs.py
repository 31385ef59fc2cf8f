"""SIPO on tasks nobody tuned (issue 15): PyPI environments with several good strategies.

Each task is an env from PyPI that this package does not ship, wrapped only as a user would wrap it
(a compact observation, the actions that matter), plus a rule in code that names the *strategy* of
an episode, so "distinct strategies per population" can be counted without looking at pictures:

``minigrid-empty8`` (``minigrid``, ``MiniGrid-Empty-8x8-v0``)
    An 8 x 8 room (6 x 6 free cells), start at the top-left cell ``(1, 1)`` facing east, goal at the
    bottom-right ``(6, 6)``; reward ``1 - 0.9 * steps / 256`` on reaching it, episodes end after 256
    steps. Every route is a monotone walk right/down, so routes differ by which side of the diagonal
    they keep to. The strategy of an episode that reaches the goal is the mean signed offset
    ``m = mean(x - y)`` over its visited cells: ``"upper"`` (``m > 1.5``: along the top edge, then
    down the right edge), ``"lower"`` (``m < -1.5``: down the left edge first) or ``"diagonal"``
    (staircases in between). The upper L takes 11 actions, the lower L 12 (one extra turn), so
    PPO has a slight, consistent preference; the others are as good up to a step or two.

``minigrid-distshift`` (``minigrid``, ``MiniGrid-DistShift1-v0``)
    A 9 x 7 room, start ``(1, 1)`` facing east, goal ``(7, 1)`` on the same row, with lava on rows 1-2
    of columns 3-5 between them (stepping on lava ends the episode with reward 0). Every route goes
    below the lava; the strategy is the row on which the episode crosses the middle column ``x = 4``
    (``"row3"`` hugs the lava and is shortest, ``"row4"`` / ``"row5"`` take 2 / 4 more steps), the most
    common row if it crosses several times.

``cartpole-hold`` (``gymnasium``, ``CartPole-v1``, unwrapped)
    Gymnasium's classic-control CartPole: reward 1 per step while the pole stays up and the cart within
    2.4 m of the centre, at most 500 steps. Every balancing policy earns the same return wherever it keeps
    the cart, so the strategy of an episode that balanced to the end (return at least 475, the env's
    ``reward_threshold``) is where it held the cart: the median cart position over its second half,
    ``"left"`` below ``-0.6`` m, ``"right"`` above ``0.6`` m, else ``"centre"``. The diversity feature is
    the cart position (observation index 0; the observation space bounds it to +-4.8 m).

``mpe2-spread`` (``mpe2``, ``simple_spread_v4``, a PettingZoo ``ParallelEnv``)
    Three agents, three landmarks, discrete actions, 50 steps, one shared policy; the team is rewarded
    for covering every landmark (minus the distance from each landmark to its nearest agent, every step)
    and penalised for collisions. The layout is the one ``reset(seed=3)`` draws, every episode (the
    user's wrapper fixes it, so that "which agent covers which landmark" is a strategy at all): covering
    the landmarks in the order ``012`` (agent ``i`` on landmark ``i``) has the shortest total distance,
    2.37, the other assignments 2.72-3.32. An episode succeeded if every landmark has an agent within
    0.2 at its last step (agent radius 0.15); its strategy is then the assignment, each agent's nearest
    landmark, agents in order (``"012"``, ``"210"``, ...). The diversity features are the three agents'
    positions (``info:agent_positions``, which the wrapper adds; an agent's own observation holds only
    its own position absolutely).

A policy's strategy is the most common strategy of its archive episodes that reached the goal
("none" if none did); a population's score is the number of distinct strategies among its policies.

    python benchmarks/own_envs.py --task minigrid-empty8 --methods ppo --seeds 0 1 2 3
    python benchmarks/own_envs.py --task minigrid-empty8 --methods rbf --set delta=0.5 --seeds 0

``--set KEY=VALUE`` overrides any SIPO/PPO setting (YAML-typed), so the research runs of issue 15
are this script with other settings. Every seed is reported, with the per-iteration multiplier and
diversity history of each policy (from the Tune trial's ``result.json``).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional

import gymnasium as gym
import numpy as np
import yaml

if __package__ in (None, ""):  # run as a script: make the repository's `tests` package importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from tests import two_route_grid as TWO_ROUTE_GRID  # noqa: E402 (after the path fix above)

#: Result keys read from each Tune trial's result.json (driver-side SIPO results, see docs/metrics.md).
SIPO_RESULTS = "sipo"
RETURN_KEY = ("env_runners", "episode_return_mean")
LENGTH_KEY = ("env_runners", "episode_len_mean")

UPPER, LOWER, DIAGONAL, NONE = "upper", "lower", "diagonal", "none"
#: |mean(x - y)| above which a route counts as keeping to one side of the diagonal (cells).
SIDE_OFFSET = 1.5


class MiniGridPosition(gym.ObservationWrapper):
    """MiniGrid with the agent's state as observation and only the moving actions.

    Observation ``[x / (W - 1), y / (H - 1), one-hot direction (4)]`` (float32): in an empty room this
    is the full state. Actions ``0 = turn left, 1 = turn right, 2 = forward`` (MiniGrid's first three;
    pickup/drop/toggle/done do nothing here). The diversity features are observation indices ``[0, 1]``.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.action_space = gym.spaces.Discrete(3)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (6,), np.float32)

    def observation(self, observation):
        base = self.env.unwrapped
        x, y = base.agent_pos
        obs = np.zeros(6, np.float32)
        obs[0] = x / (base.width - 1)
        obs[1] = y / (base.height - 1)
        obs[2 + int(base.agent_dir)] = 1.0
        return obs


def make_minigrid_empty8(env_config: Optional[Mapping[str, Any]] = None) -> gym.Env:
    import minigrid  # noqa: F401  (registers the MiniGrid ids)

    return MiniGridPosition(gym.make("MiniGrid-Empty-8x8-v0"))


def cells_from_observations(observations: np.ndarray, width: int = 8, height: int = 8) -> np.ndarray:
    """Integer cells ``(x, y)`` from :class:`MiniGridPosition` observations (rows ``[x/(W-1), y/(H-1), ...]``)."""
    observations = np.asarray(observations, dtype=np.float64)
    return np.rint(observations[:, :2] * [width - 1, height - 1]).astype(np.int64)


def empty8_route(cells: np.ndarray) -> str:
    """The route of one goal-reaching episode from its visited cells ``(n, 2)``: upper / lower / diagonal."""
    offset = float(np.mean(cells[:, 0] - cells[:, 1]))
    if offset > SIDE_OFFSET:
        return UPPER
    if offset < -SIDE_OFFSET:
        return LOWER
    return DIAGONAL


def make_minigrid_distshift(env_config: Optional[Mapping[str, Any]] = None) -> gym.Env:
    import minigrid  # noqa: F401  (registers the MiniGrid ids)

    return MiniGridPosition(gym.make("MiniGrid-DistShift1-v0"))


#: DistShift1's middle lava column, where the crossing row is read.
DISTSHIFT_MIDDLE_COLUMN = 4


def distshift_row(cells: np.ndarray) -> str:
    """The crossing row of one goal-reaching DistShift1 episode from its visited cells ``(n, 2)``."""
    rows = cells[cells[:, 0] == DISTSHIFT_MIDDLE_COLUMN, 1]
    if len(rows) == 0:
        return NONE
    values, counts = np.unique(rows, return_counts=True)
    return f"row{int(values[np.argmax(counts)])}"


#: A 7 x 5 PointMaze map of our own (gymnasium-robotics, 1 m cells): start "r" and goal "g" on the middle row,
#: joined by a straight corridor (2 m) and by two detours of 6 m, one through the top row, one through the bottom.
THREE_ROUTE_MAZE = [
    [1, 1, 1, 1, 1],
    [1, 0, 0, 0, 1],
    [1, 0, 1, 0, 1],
    [1, "r", 0, "g", 1],
    [1, 0, 1, 0, 1],
    [1, 0, 0, 0, 1],
    [1, 1, 1, 1, 1],
]
#: PointMaze's y of the middle row is 0 and of the top / bottom rows +2 / -2 (the walls between the corridors
#: stand between |y| = 0.5 and 1.5), and the x of the middle column 0: a route is named by the y at which it
#: passes the middle column (|x| < half a cell), where the three corridors are 2 m apart.
MAZE_DETOUR_Y = 1.0
MAZE_MIDDLE_HALF_WIDTH = 0.5
STRAIGHT, TOP, BOTTOM = "straight", "top", "bottom"
#: The time limit: a scripted waypoint controller needs 180-220 steps for a detour (and 50-70 for the
#: straight corridor), so at 200 steps a detour that reaches the goal took near-perfect control.
MAZE_EPISODE_STEPS = 400
#: Reward per metre of progress towards the goal (potential-based shaping, so no route is favoured by it).
MAZE_PROGRESS_REWARD = 0.1


class PointMazePosition(gym.Wrapper):
    """PointMaze with the flat observation ``[x, y, vx, vy]`` (the goal never moves), a goal reward and shaping.

    What a user would write to train PPO on a Dict-observation goal env: the ``observation`` entry only
    (``Box(-inf, inf)``, as gymnasium-robotics declares it); reward 1 on reaching the goal (which ends the
    episode: ``continuing_task=False``) plus :data:`MAZE_PROGRESS_REWARD` per metre the straight-line
    distance to the goal shrank (without it PPO never reached the goal of a 4 m maze in 100k steps). The
    shaping is potential-based: its sum over an episode depends only on where it started and ended, so
    the straight corridor is better only by being shorter. The diversity features are indices ``[0, 1]``.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self._distance = 0.0

    def _goal_distance(self, observation) -> float:
        return float(np.linalg.norm(observation["desired_goal"] - observation["achieved_goal"]))

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        self._distance = self._goal_distance(observation)
        return np.asarray(observation["observation"], np.float32), info

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        distance = self._goal_distance(observation)
        reward = float(reward) + MAZE_PROGRESS_REWARD * (self._distance - distance)
        self._distance = distance
        return np.asarray(observation["observation"], np.float32), reward, terminated, truncated, info


def make_pointmaze_three_routes(env_config: Optional[Mapping[str, Any]] = None) -> gym.Env:
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    return PointMazePosition(
        gym.make(
            "PointMaze_UMaze-v3",
            maze_map=THREE_ROUTE_MAZE,
            continuing_task=False,
            reward_type="sparse",
            max_episode_steps=MAZE_EPISODE_STEPS,
        )
    )


def maze_route(positions: np.ndarray) -> str:
    """The route of one goal-reaching episode from its visited ``(x, y)`` ``(n, 2)``: straight / top / bottom.

    The median ``y`` of its states in the middle column (``|x| <`` :data:`MAZE_MIDDLE_HALF_WIDTH`): above
    :data:`MAZE_DETOUR_Y` the top corridor, below ``-MAZE_DETOUR_Y`` the bottom one, else the straight one. A
    peek into a detour's first leg that turns back does not pass the middle column up there, so it stays
    straight. ``"none"`` for an episode that never passed the middle column.
    """
    middle = positions[np.abs(positions[:, 0]) < MAZE_MIDDLE_HALF_WIDTH, 1]
    if len(middle) == 0:
        return NONE
    y = float(np.median(middle))
    if y > MAZE_DETOUR_Y:
        return TOP
    if y < -MAZE_DETOUR_Y:
        return BOTTOM
    return STRAIGHT


#: CartPole: how far from the centre (m) the cart must be held, over an episode's second half, to count as
#: held to one side (the env ends an episode at 2.4 m; the cart starts within 0.05 m of the centre).
CARTPOLE_SIDE_X = 0.6
#: CartPole-v1's ``reward_threshold``: an episode with at least this return balanced (nearly) to the end.
CARTPOLE_SOLVED_RETURN = 475.0
LEFT, CENTRE, RIGHT = "left", "centre", "right"


def make_cartpole(env_config: Optional[Mapping[str, Any]] = None) -> gym.Env:
    return gym.make("CartPole-v1")


def cartpole_side(cart_x: np.ndarray) -> str:
    """Where one balancing episode held the cart, from its cart positions ``(n,)``: left / centre / right."""
    held = float(np.median(cart_x[len(cart_x) // 2 :]))
    if held < -CARTPOLE_SIDE_X:
        return LEFT
    if held > CARTPOLE_SIDE_X:
        return RIGHT
    return CENTRE


SPREAD_AGENTS = 3
#: ``reset(seed=SPREAD_LAYOUT_SEED)``: one clear best assignment (``012``, total distance 2.37; next 2.72).
SPREAD_LAYOUT_SEED = 3
SPREAD_EPISODE_STEPS = 50
#: A landmark is covered when an agent's centre is within this of it (agent radius 0.15, landmark 0.05).
SPREAD_COVER_RADIUS = 0.2
SPREAD_POSITIONS_KEY = "agent_positions"


def make_spread(env_config: Optional[Mapping[str, Any]] = None):
    """``simple_spread_v4`` with one fixed layout and every agent's position in each agent's info."""
    from mpe2 import simple_spread_v4
    from pettingzoo.utils import BaseParallelWrapper
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    class FixedLayoutPositions(BaseParallelWrapper):
        """Every episode starts from the layout of ``reset(seed=SPREAD_LAYOUT_SEED)`` (the env runner's own
        seeds are ignored); ``info["agent_positions"]`` holds all agents' ``(x, y)``, agents in order."""

        def _positions(self, infos):
            world = self.env.unwrapped.world
            positions = np.concatenate([a.state.p_pos for a in world.agents]).astype(np.float32)
            return {agent: {**(infos.get(agent) or {}), SPREAD_POSITIONS_KEY: positions} for agent in infos}

        def reset(self, seed=None, options=None):
            observations, infos = self.env.reset(seed=SPREAD_LAYOUT_SEED, options=options)
            return observations, self._positions({a: infos.get(a, {}) for a in observations})

        def step(self, actions):
            observations, rewards, terminations, truncations, infos = self.env.step(actions)
            return observations, rewards, terminations, truncations, self._positions(infos)

    env = simple_spread_v4.parallel_env(N=SPREAD_AGENTS, max_cycles=SPREAD_EPISODE_STEPS, continuous_actions=False)
    return ParallelPettingZooEnv(FixedLayoutPositions(env))


def spread_assignment(agent_positions: np.ndarray, landmarks: np.ndarray) -> str:
    """The strategy of one episode from its last step: each agent's nearest landmark, agents in order
    (``"012"``), or ``"none"`` where a landmark has no agent within :data:`SPREAD_COVER_RADIUS`."""
    distances = np.linalg.norm(agent_positions[:, None, :] - landmarks[None, :, :], axis=-1)  # (agent, landmark)
    if np.any(distances.min(axis=0) > SPREAD_COVER_RADIUS):
        return NONE
    return "".join(str(int(j)) for j in distances.argmin(axis=1))


class Task:
    """One benchmark task: env creator, base config, and the strategy of an archive episode."""

    def __init__(
        self,
        name: str,
        env_creator: Callable,
        config: Dict[str, Any],
        episode_strategy: Callable[[Any], str],
        steps_per_policy: int,
        num_policies: int,
    ):
        self.name = name
        self.env_creator = env_creator
        self.config = config
        self.episode_strategy = episode_strategy
        self.steps_per_policy = steps_per_policy
        self.num_policies = num_policies

    @property
    def env_name(self) -> str:
        return f"own-{self.name}"


def _empty8_episode_strategy(episode) -> str:
    """Strategy of one archive episode (a pandas frame of its rows) of ``minigrid-empty8``."""
    if not bool(episode["terminated"].any()) or float(episode["episode_return"].iloc[0]) <= 0.0:
        return NONE
    return empty8_route(cells_from_observations(np.stack(episode["observation"].to_numpy())))


def _distshift_episode_strategy(episode) -> str:
    if not bool(episode["terminated"].any()) or float(episode["episode_return"].iloc[0]) <= 0.0:
        return NONE
    return distshift_row(cells_from_observations(np.stack(episode["observation"].to_numpy()), width=9, height=7))


def _maze_episode_strategy(episode) -> str:
    if not bool(episode["terminated"].any()):  # terminated = reached the goal (the shaping can be > 0 without)
        return NONE
    return maze_route(np.stack(episode["observation"].to_numpy())[:, :2])


def _cartpole_episode_strategy(episode) -> str:
    if float(episode["episode_return"].iloc[0]) < CARTPOLE_SOLVED_RETURN:
        return NONE
    return cartpole_side(np.stack(episode["observation"].to_numpy())[:, 0])


def _spread_episode_strategy(episode) -> str:
    """From the last step's rows (one per agent): its own position (observation 2:4) and the landmarks'
    positions relative to it (observation 4:10, landmarks in order)."""
    last = episode[episode["timestep"] == episode["timestep"].max()].sort_values("agent_id")
    observations = np.stack(last["observation"].to_numpy())
    own = observations[:, 2:4]
    landmarks = own[0] + observations[0, 4 : 4 + 2 * SPREAD_AGENTS].reshape(SPREAD_AGENTS, 2)
    return spread_assignment(own, landmarks)


def _grid_episode_strategy(episode) -> str:
    """Route of one archive episode of ``two-route-grid`` (``tests/two_route_grid.py``: the slow test's task)."""
    if not bool(episode["terminated"].any()):
        return NONE
    return TWO_ROUTE_GRID.route(np.stack(episode["observation"].to_numpy()))


#: PPO settings a user would pick for a small discrete task (not SIPO tuning): the same for every method.
PPO_DEFAULTS = {
    "num_env_runners": 0,
    "num_envs_per_env_runner": 8,
    "model_config": {"fcnet_hiddens": [64, 64]},
    "train_batch_size_per_learner": 2000,
    "minibatch_size": 250,
    "num_epochs": 10,
    "lr": 0.0003,
    "gamma": 0.99,
    "lambda_": 0.95,
    "entropy_coeff": 0.01,
}

TASKS = {
    "minigrid-empty8": Task(
        "minigrid-empty8",
        make_minigrid_empty8,
        {**PPO_DEFAULTS, "diversity_features": [0, 1]},
        _empty8_episode_strategy,
        steps_per_policy=60000,
        num_policies=3,
    ),
    "minigrid-distshift": Task(
        "minigrid-distshift",
        make_minigrid_distshift,
        {**PPO_DEFAULTS, "diversity_features": [0, 1]},
        _distshift_episode_strategy,
        steps_per_policy=60000,
        num_policies=3,
    ),
    "pointmaze-3routes": Task(
        "pointmaze-3routes",
        make_pointmaze_three_routes,
        {**PPO_DEFAULTS, "diversity_features": [0, 1]},
        _maze_episode_strategy,
        steps_per_policy=200000,  # policy 2 crossed a majority of detour episodes after ~100k (own_envs.md)
        num_policies=3,
    ),
    "cartpole-hold": Task(
        "cartpole-hold",
        make_cartpole,
        {**PPO_DEFAULTS, "diversity_features": [0]},
        _cartpole_episode_strategy,
        # At 150k, policy 1 (plain PPO) held the pole to 475 in 10-50% of its archive episodes on seeds 0-3.
        steps_per_policy=300000,
        num_policies=3,
    ),
    "mpe2-spread": Task(
        "mpe2-spread",
        make_spread,
        {**PPO_DEFAULTS, "shared_policy": "shared", "diversity_features": f"info:{SPREAD_POSITIONS_KEY}"},
        _spread_episode_strategy,
        # At 100k plain PPO covered no landmark in any archive episode; at 400k (seed 0) all 20 covered them as
        # "012", the shortest assignment (team return -196 at the start, -69 at 184k, -22.5 at 392k).
        steps_per_policy=400000,
        num_policies=3,
    ),
    # The slow learning test's small task (not from PyPI, so not one nobody tuned): its own PPO settings.
    "two-route-grid": Task(
        "two-route-grid",
        TWO_ROUTE_GRID.TwoRouteGrid,
        dict(TWO_ROUTE_GRID.PPO_SETTINGS),
        _grid_episode_strategy,
        steps_per_policy=TWO_ROUTE_GRID.STEPS_PER_POLICY,
        num_policies=TWO_ROUTE_GRID.NUM_POLICIES,
    ),
}

#: What a user sets for an env nobody tuned (the guide's "Your own environment"): delta: auto, which also
#: chooses alpha, the measure's form and aggregate and the dual step (rllib_sipo.population.calibration:
#: AUTO_DEFAULTS, AUTO_MEASURE_DEFAULTS) and, like every minmax population, the feature scale.
AUTO_SETTINGS = {"delta": "auto"}
METHODS = {
    "rbf": {"diversity_measure": "rbf", **AUTO_SETTINGS},
    "wd": {"diversity_measure": "wd", **AUTO_SETTINGS},
    "ppo": {"alpha": 0.0},
}


def policy_strategies(task: Task, archive_path: str) -> Counter:
    """How many archive episodes of one policy took each strategy."""
    from rllib_sipo.archives.format import read_archive

    table = read_archive(archive_path).table.to_pandas()
    return Counter(task.episode_strategy(episode) for _, episode in table.groupby("episode_id", sort=True))


def policy_strategy(counts: Counter) -> str:
    """The most common goal-reaching strategy of a policy, or ``"none"``."""
    reached = {k: v for k, v in counts.items() if k != NONE}
    return max(sorted(reached), key=reached.get) if reached else NONE


def trial_history(trial_path: str) -> List[Dict[str, Any]]:
    """Per training iteration: env steps, return, length and the SIPO results (lambda_j, D_j)."""
    rows = []
    path = Path(trial_path) / "result.json"
    if not path.exists():
        return rows
    for line in path.read_text().splitlines():
        result = json.loads(line)
        row = {
            "iter": result.get("training_iteration"),
            "steps": result.get("num_env_steps_sampled_lifetime"),
            "return": result.get(RETURN_KEY[0], {}).get(RETURN_KEY[1]),
            "length": result.get(LENGTH_KEY[0], {}).get(LENGTH_KEY[1]),
        }
        row.update({k: v for k, v in (result.get(SIPO_RESULTS) or {}).items() if isinstance(v, (int, float))})
        rows.append(row)
    return rows


def parse_overrides(items: List[str]) -> Dict[str, Any]:
    overrides = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE, e.g. --set delta=0.5")
        overrides[key] = yaml.safe_load(value)
    return overrides


def run_population(
    task: Task, method: str, seed: int, steps: int, out: Path, overrides: Dict[str, Any], num_policies: int
) -> Dict:
    from rllib_sipo.population import manifest as M
    from rllib_sipo.population.calibration import CALIBRATION
    from rllib_sipo.population.constraints import CONSTRAINT_KEY, constraint_summary
    from rllib_sipo.population.driver import PopulationError, train_population

    config = copy.deepcopy(task.config)
    config.update({"env": task.env_name, "seed": 1000 * seed, "delta": 1.0})  # delta: unused with alpha = 0
    config.update(METHODS[method])
    config.update(overrides)
    tag = "-".join(f"{k}={v}" for k, v in sorted(overrides.items())) or "default"
    run_dir = out / task.name / method / tag / f"seed{seed}"
    start = time.time()
    try:
        result = train_population(
            config,
            num_policies,
            str(run_dir),
            {"num_env_steps_sampled_lifetime": steps},
            archive_episodes=20,
            archive_explore=True,
            progress_output=False,
        )
    except (ValueError, PopulationError) as error:
        # A population the driver stopped (e.g. alpha 'auto' after a policy 1 that never reached the goal)
        # is a result of this task too: reported as a seed with no strategy and the reason, not skipped.
        reason = str(error).split(". ")[0]
        return {
            "task": task.name,
            "method": method,
            "settings": tag,
            "seed": seed,
            "distinct": 0,
            "policy_strategies": f"stopped: {reason}",
            "delta": config.get("delta"),
            "alpha": config.get("alpha"),
            "constraints": "-",
            "wall_s": round(time.time() - start, 1),
        }
    strategies, histories = [], []
    for record in result.manifest[M.POLICIES]:
        counts = policy_strategies(task, os.path.join(str(run_dir), record[M.ARCHIVE_PATH]))
        strategies.append(policy_strategy(counts))
        trial = os.path.join(str(run_dir), record[M.TRIAL_PATH]) if record.get(M.TRIAL_PATH) else ""
        histories.append({"counts": dict(counts), "history": trial_history(trial)})
    distinct = len({s for s in strategies if s != NONE})
    # Task success per policy: the share of its archive episodes that succeeded (a strategy other than none).
    success = [1.0 - h["counts"].get(NONE, 0) / max(1, sum(h["counts"].values())) for h in histories]
    calibration = result.manifest.get(CALIBRATION) or {}
    constraints = [constraint_summary(r.get(CONSTRAINT_KEY) or {}) for r in result.manifest[M.POLICIES][1:]]
    row = {
        "task": task.name,
        "method": method,
        "settings": tag,
        "seed": seed,
        "distinct": distinct,
        "policy_strategies": " ".join(strategies),
        "delta": calibration.get("delta", config.get("delta")),
        "alpha": calibration.get("alpha", config.get("alpha")),
        "constraints": " / ".join(constraints) or "-",
        # What delta: auto chose from archive 1 (rllib_sipo.population.calibration.aggregate_for_endings).
        "aggregate": calibration.get("diversity_aggregate", config.get("diversity_aggregate", "-")),
        "success": " ".join(f"{s:.2f}" for s in success),
        "wall_s": round(time.time() - start, 1),
    }
    (run_dir / "own_envs_row.json").write_text(json.dumps({**row, "policies": histories}, indent=1, default=str))
    return row


def register_tasks() -> None:
    from ray.tune.registry import register_env

    for task in TASKS.values():
        register_env(task.env_name, task.env_creator)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=sorted(TASKS), default="minigrid-empty8")
    parser.add_argument("--methods", nargs="+", default=["rbf", "ppo"], choices=sorted(METHODS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--steps", type=int, default=None, help="env steps per policy (default: the task's)")
    parser.add_argument("--policies", type=int, default=None, help="policies per population (default: the task's)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], help="KEY=VALUE setting override")
    parser.add_argument("--out", type=Path, default=Path("runs/own_envs"))
    args = parser.parse_args(argv)
    overrides = parse_overrides(args.overrides)

    import ray

    import rllib_sipo  # noqa: F401
    from rllib_sipo.population.hash_seed import with_fixed_hash_seed

    ray.init(
        address="local",
        num_cpus=os.cpu_count(),
        include_dashboard=False,
        log_to_driver=False,
        configure_logging=False,
        runtime_env=with_fixed_hash_seed(),  # the multi-agent task repeats when rerun
    )
    register_tasks()
    task = TASKS[args.task]
    rows = []
    for method in args.methods:
        for seed in args.seeds:
            steps = args.steps or task.steps_per_policy
            row = run_population(task, method, seed, steps, args.out, overrides, args.policies or task.num_policies)
            rows.append(row)
            print(json.dumps(row), flush=True)
    text = summary_table(rows)
    (args.out / task.name).mkdir(parents=True, exist_ok=True)
    (args.out / task.name / f"own_envs_{'_'.join(args.methods)}.md").write_text(text + "\n")
    print(text)


def summary_table(rows: List[Dict]) -> str:
    """Per method: distinct strategies per population, mean (std) over seeds, every seed listed; then every row."""
    from rllib_sipo.population.progress import markdown_table

    methods = list(dict.fromkeys(r["method"] for r in rows))
    lines = []
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        scores = [r["distinct"] for r in mine]
        lines.append(
            [
                mine[0]["task"],
                method,
                mine[0]["settings"],
                len(mine),
                f"{np.mean(scores):.2f} ({np.std(scores):.2f})",
                " ".join(map(str, scores)),
            ]
        )
    table = markdown_table(["task", "method", "overrides", "seeds", "distinct strategies", "per seed"], lines)
    columns = ["seed", "method", "policy_strategies", "success", "aggregate", "delta", "alpha", "constraints", "wall_s"]
    per_seed = markdown_table(
        columns,
        [[r.get(c, "-") if not isinstance(r.get(c), float) else f"{r[c]:.4g}" for c in columns] for r in rows],
    )
    return f"{table}\n\n{per_seed}"


if __name__ == "__main__":
    from rllib_sipo.population.hash_seed import restart_with_fixed_hash_seed

    restart_with_fixed_hash_seed()  # archives are collected in this process: the same agent order every run
    main()
