"""PBT (paper Eq. 1): M policies trained jointly in one RLlib run, each constrained against the others.

The paper compares iterative learning (IL, Eq. 2: policy i against the archives of policies 1..i-1)
with population-based training (PBT, Eq. 1: all M policies at once, every pair constrained,
``D(pi_i, pi_j) >= delta`` for all ``i != j``; Sec. 4.1, Table 1, and the PBT ablation of Table 5).
With ``pbt_members = M`` a SIPO run is PBT:

* **M modules in one run.** The env is wrapped by :class:`JointPopulationEnv` (a single-agent env
  becomes a one-agent multi-agent env; a multi-agent env keeps its agents) and every episode is
  played by one member: :class:`EpisodeMember` maps all agents of an episode to member ``k``,
  members taking turns episode by episode. So each member samples ``1/M`` of the env steps and the
  run, given M times a policy's IL budget, spends the same total env steps as IL.
* **Archives are the others' current states.** Member ``k``'s ``M - 1`` constraints are against the
  other members; its archive ``j`` (1-based) is member ``j`` for ``j < k`` and member ``j + 1``
  otherwise (:func:`peer_members`). Instead of archive files, :class:`PeerStates` holds, for every
  learner batch, each member's scored states of that batch; the intrinsic rewards (Eq. 7 / 8), the
  SIPO-WD critics and ``D_j`` are then SIPO's, against those states. Each member keeps its own
  multipliers, value heads and (SIPO-WD) critics, and takes its own dual step: everything SIPO does
  per module. So each *ordered* pair has a multiplier: SIPO's ``D`` of member i against member j is
  not symmetric. (The authors' navigation script, ``scripts/pbt_vs_iter.py --paradigm pbt``, keeps one
  multiplier per unordered pair on the symmetric mean L2 distance of final positions.)

Members are module ids ``member_1 .. member_M`` (:func:`member_id`), the policy indices of the
population they form.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any, Dict, List, Optional, Tuple

import numpy as np
import torch
from ray.rllib.env.multi_agent_env import MultiAgentEnv

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.archive_states import FeatureSpace
from rllib_sipo.algorithm.latent_policy import unwrap_latent_env
from rllib_sipo.diversity.features import FeatureSpec

#: The env_config key under which :class:`JointPopulationEnv` receives the user's env descriptor.
INNER_ENV_KEY = "_sipo_pbt_env"
#: The agent id of a single-agent env inside :class:`JointPopulationEnv`.
SINGLE_AGENT_ID = "agent"
#: Episodes whose member :class:`EpisodeMember` remembers (the ones still running on an env runner).
_REMEMBERED_EPISODES = 4096


def member_id(k: int) -> str:
    """Module id of member ``k`` (1-based, the member's policy index)."""
    return f"member_{k}"


def member_ids(num_members: int) -> List[str]:
    return [member_id(k) for k in range(1, num_members + 1)]


def peer_members(k: int, num_members: int) -> List[int]:
    """The members that member ``k``'s archives 1..M-1 stand for, in order (every member but ``k``)."""
    return [j for j in range(1, num_members + 1) if j != k]


def member_index(module_id: str) -> int:
    """``k`` of ``member_<k>``."""
    prefix = member_id(0)[:-1]
    if not (isinstance(module_id, str) and module_id.startswith(prefix) and module_id[len(prefix) :].isdigit()):
        raise ValueError(f"{module_id!r} is not a PBT member id (member_<k>).")
    return int(module_id[len(prefix) :])


class EpisodeMember:
    """A picklable ``policy_mapping_fn``: every agent of an episode maps to one member, members in turn.

    Each new episode (a new ``episode.id_``) goes to the next member, round robin, so the members
    sample equal shares of episodes. ``only``: every episode to that member (rollouts of one member,
    e.g. its archive). Without an episode (RLlib's space inference) it answers member 1: every
    member has the env's spaces.
    """

    def __init__(self, num_members: int, only: Optional[int] = None):
        self.num_members = int(num_members)
        self.only = only
        self._next = 0
        self._assigned: "OrderedDict[str, str]" = OrderedDict()

    def __call__(self, agent_id, episode=None, **kwargs) -> str:
        if self.only is not None:
            return member_id(self.only)
        if episode is None:
            return member_id(1)
        key = episode.id_
        module = self._assigned.get(key)
        if module is None:
            module = member_id(self._next % self.num_members + 1)
            self._next += 1
            self._assigned[key] = module
            if len(self._assigned) > _REMEMBERED_EPISODES:
                self._assigned.popitem(last=False)
        return module

    def __eq__(self, other) -> bool:
        return isinstance(other, EpisodeMember) and (other.num_members, other.only) == (self.num_members, self.only)

    def __getstate__(self):
        return {"num_members": self.num_members, "only": self.only}

    def __setstate__(self, state):
        self.__init__(state["num_members"], state.get("only"))


def make_inner_env(descriptor: Any, env_config: Dict[str, Any]):
    """The user's env, created as RLlib's env runners create it: a Tune-registered name, a class or a Gymnasium id."""
    from rllib_sipo.ray_compat import make_env_like_env_runners

    return make_env_like_env_runners(descriptor, env_config)


class JointPopulationEnv(MultiAgentEnv):
    """The user's env as a multi-agent env, so that M member modules can share one run.

    ``env_config[INNER_ENV_KEY]`` is the user's env descriptor (a Tune-registered name, an env class or
    a Gymnasium id) and the rest of ``env_config`` is the user's. A single-agent env becomes one agent,
    :data:`SINGLE_AGENT_ID`; a multi-agent env passes its agents, spaces and infos through unchanged.
    """

    def __init__(self, env_config: Optional[Dict[str, Any]] = None):
        super().__init__()
        env_config = dict(env_config or {})
        descriptor = env_config.pop(INNER_ENV_KEY, None)
        if descriptor is None:
            raise ValueError(
                f"JointPopulationEnv needs env_config[{INNER_ENV_KEY!r}] (the env to wrap); SIPOConfig sets it "
                "from config.env when pbt_members >= 2."
            )
        inner = make_inner_env(descriptor, env_config)
        self.inner = inner
        self.single_agent = not isinstance(getattr(inner, "unwrapped", inner), MultiAgentEnv) and not isinstance(
            inner, MultiAgentEnv
        )
        if self.single_agent:
            self.possible_agents = [SINGLE_AGENT_ID]
            self.agents = [SINGLE_AGENT_ID]
            self.observation_spaces = {SINGLE_AGENT_ID: inner.observation_space}
            self.action_spaces = {SINGLE_AGENT_ID: inner.action_space}
        else:
            self.possible_agents = list(inner.possible_agents)
            self.agents = list(inner.possible_agents)
            self.observation_spaces = {a: inner.get_observation_space(a) for a in self.possible_agents}
            self.action_spaces = {a: inner.get_action_space(a) for a in self.possible_agents}

    def reset(self, *, seed=None, options=None):
        if not self.single_agent:
            observations, infos = self.inner.reset(seed=seed, options=options)
            self.agents = list(self.inner.agents) if getattr(self.inner, "agents", None) else list(observations)
            return observations, infos
        observation, info = self.inner.reset(seed=seed, options=options)
        self.agents = [SINGLE_AGENT_ID]
        return {SINGLE_AGENT_ID: observation}, {SINGLE_AGENT_ID: info}

    def step(self, action_dict):
        if not self.single_agent:
            result = self.inner.step(action_dict)
            self.agents = list(getattr(self.inner, "agents", None) or self.agents)
            return result
        observation, reward, terminated, truncated, info = self.inner.step(action_dict[SINGLE_AGENT_ID])
        ended = {"__all__": bool(terminated)}
        return (
            {SINGLE_AGENT_ID: observation},
            {SINGLE_AGENT_ID: reward},
            {SINGLE_AGENT_ID: bool(terminated), **ended},
            {SINGLE_AGENT_ID: bool(truncated), "__all__": bool(truncated)},
            {SINGLE_AGENT_ID: info},
        )

    def close(self):
        self.inner.close()


def user_env(config) -> Tuple[Any, Dict[str, Any]]:
    """The env and env_config the user set: a PBT config reads back ``JointPopulationEnv`` as its env, whose
    env_config carries the user's env under :data:`INNER_ENV_KEY`; any other config is returned as it is."""
    env, env_config = config.env, dict(config.env_config or {})
    if env is JointPopulationEnv:
        env = env_config.pop(INNER_ENV_KEY)
    return unwrap_latent_env(env, env_config)  # SMERL's LatentEnv (smerl_latents)


def play_as_member(config, member: int) -> None:
    """Every episode of env runners built from this (copied) PBT config is played by ``member`` (1-based):
    the rollouts of one member, for its archive or its evaluation (read by SIPOConfig's mapping)."""
    config.__dict__[C.ROLLOUT_MEMBER] = member


def probe_feature_dim(env: Any, env_config: Dict[str, Any], feature_spec: FeatureSpec, state_stack: int) -> int:
    """Dimension of one stacked feature vector of the env, from one reset (PBT has no archive to read it from)."""
    inner = make_inner_env(env, dict(env_config or {}))
    try:
        observation, info = inner.reset(seed=0)
        if isinstance(observation, dict) and isinstance(inner, MultiAgentEnv):
            agent = next(iter(observation))
            observation, info = observation[agent], info.get(agent, {})
        features = feature_spec.extract(np.asarray(observation, dtype=np.float32)[None], [info])
    finally:
        inner.close()
    return int(np.asarray(features).reshape(1, -1).shape[1]) * int(state_stack)


class PeerStates(FeatureSpace):
    """The archives of PBT members: each member's scored states of the current learner batch.

    The same interface as :class:`~rllib_sipo.algorithm.archive_states.ArchiveStates` (what the
    ``IntrinsicRewards`` piece and the WD critic loss call), with states that change every batch:
    :meth:`set_batch` stores every member's normalized scored states (subsampled to ``max_states``),
    and member ``k``'s archives are the others' (:func:`peer_members`). A member without a scored
    state in this batch is an empty archive: it scores 0 and its critic is trained on nothing.
    """

    def __init__(self, num_members: int, low, high, *, normalize: bool, max_states: Optional[int]):
        """``low``/``high``: ``feature_bounds`` (or placeholders without normalization, :func:`empty_bounds`)."""
        super().__init__(low, high, normalize=normalize)
        self.num_members = int(num_members)
        self.max_states = max_states
        self._batch: Dict[int, torch.Tensor] = {}

    @property
    def num_archives(self) -> int:
        return self.num_members - 1

    def set_batch(self, states_by_member: Dict[int, torch.Tensor]) -> None:
        """This batch's normalized scored states of every member (a member absent: no state)."""
        batch = {}
        for k, states in states_by_member.items():
            if self.max_states is not None and len(states) > self.max_states:
                keep = torch.randperm(len(states), device=states.device)[: self.max_states]
                states = states[keep.sort().values]
            batch[k] = states
        self._batch = batch

    def normalized(self, module_id, module) -> List[torch.Tensor]:
        """Member ``module_id``'s archives: the other members' states of this batch."""
        k = member_index(module_id)
        dim = self.feature_dim
        device = module.lambdas.device
        empty = torch.zeros((0, dim), device=device)
        return [self._batch.get(j, empty) for j in peer_members(k, self.num_members)]

    def sample(self, module_id, module, count: int, fallback: torch.Tensor) -> torch.Tensor:
        """``(M - 1, count, D)`` peer states drawn with replacement; an empty peer gives ``fallback``
        (the member's own states), so its critic's objective and gradient are 0."""
        rows = []
        for peer in self.normalized(module_id, module):
            if len(peer) == 0:
                rows.append(fallback[:count])
            else:
                rows.append(peer[torch.randint(len(peer), (count,), device=peer.device)])
        return torch.stack(rows)


def empty_bounds(dim: int):
    """Placeholder (low, high) of a run without min-max normalization (never read)."""
    return np.zeros(dim, np.float32), np.ones(dim, np.float32)


__all__ = [
    "EpisodeMember",
    "INNER_ENV_KEY",
    "JointPopulationEnv",
    "PeerStates",
    "SINGLE_AGENT_ID",
    "empty_bounds",
    "member_id",
    "member_ids",
    "member_index",
    "play_as_member",
    "peer_members",
    "probe_feature_dim",
    "user_env",
]
