"""Rolling out a trained SIPO algorithm: the writer of archives (Alg. 1 line 30, "collect many trajectories").

:func:`collect_archive` samples whole episodes of the trained policy with a fresh env runner
(:func:`sampling_env_runner`, also used by :mod:`rllib_sipo.evaluation.rollouts`) and writes them in the
archive format of :mod:`rllib_sipo.archives.format`, with the same feature function the learner uses.
"""

from __future__ import annotations

from typing import Any, Dict, List, Optional

import numpy as np
from ray.rllib.core import COMPONENT_ENV_RUNNER, COMPONENT_LEARNER, COMPONENT_RL_MODULE

from rllib_sipo.algorithm.env_runner import env_runner_class
from rllib_sipo.algorithm.joint_population import play_as_member, user_env
from rllib_sipo.archives.format import ArchiveMetadata, write_archive
from rllib_sipo.archives.storage import jsonable
from rllib_sipo.diversity.features import FeatureSpec, episode_state_features


def episodes_to_archive_columns(episodes, feature_spec: FeatureSpec, state_stack: int) -> Dict[str, Any]:
    """Flattens RLlib episodes (single- or multi-agent) into the archive's columns.

    Uses :func:`rllib_sipo.diversity.features.episode_state_features`, the same function the learner uses, so
    archive features and training features can never disagree.
    """
    out: Dict[str, List[Any]] = {
        k: []
        for k in (
            "features",
            "episode_ids",
            "agent_ids",
            "timesteps",
            "rewards",
            "episode_returns",
            "is_last",
            "terminated",
            "observations",
            "actions",
        )
    }
    for episode_index, episode in enumerate(episodes):
        agent_episodes = list(episode.agent_episodes.items()) if hasattr(episode, "agent_episodes") else [("", episode)]
        for agent_id, sa_episode in agent_episodes:
            length = len(sa_episode)
            if length == 0:
                continue
            rewards = np.asarray(sa_episode.get_rewards(), dtype=np.float32)
            out["features"].append(episode_state_features(sa_episode, feature_spec, state_stack)[1:])
            out["episode_ids"].append(np.full(length, episode_index))
            out["agent_ids"].extend([str(agent_id)] * length)
            out["timesteps"].append(np.arange(1, length + 1))
            out["rewards"].append(rewards)
            out["episode_returns"].append(np.full(length, rewards.sum(), dtype=np.float32))
            last = np.zeros(length, dtype=bool)
            last[-1] = True
            out["is_last"].append(last)
            out["terminated"].append(last & bool(sa_episode.is_terminated))
            observations = np.asarray(sa_episode.get_observations(slice(1, length + 1)), dtype=np.float32)
            out["observations"].extend(observations.reshape(length, -1))
            out["actions"].extend(np.asarray(sa_episode.get_actions(), dtype=np.float32).reshape(length, -1))
    if not out["features"]:
        raise ValueError("No states to archive: every episode was empty.")
    return {k: (np.concatenate(v) if k not in ("agent_ids", "observations", "actions") else v) for k, v in out.items()}


def sampling_env_runner(config):
    """A fresh local env runner of ``config`` (an AlgorithmConfig) that samples whole episodes.

    Used by :func:`collect_archive` and by :mod:`rllib_sipo.evaluation.rollouts`: rollouts outside training
    must not disturb the training env runners, so they get their own, with one env. The config is
    copied; the caller loads the policy state into the runner and calls ``runner.stop()``.
    """
    config = config.copy(copy_frozen=False)
    # num_env_runners=0: an env runner with worker_index 0 only builds its env when the config has no
    # remote env runners (RLlib's local-runner rule), and this one must sample.
    config.env_runners(num_env_runners=0, num_envs_per_env_runner=1)
    # As RLlib's Algorithm does before it builds its runners: validate() also settles the settings
    # that follow from SIPO's (SIPOConfig's DERIVED_RLLIB_SETTINGS, e.g. PBT's member to play).
    config.validate()
    return env_runner_class(config)(config=config, worker_index=0, num_workers=0)


def collect_archive(
    algo,
    path: str,
    *,
    num_episodes: int,
    explore: bool = True,
    policy_index: int,
    overwrite: bool = False,
    keep_observations: bool = True,
    member: Optional[int] = None,
) -> ArchiveMetadata:
    """Rolls out ``num_episodes`` whole episodes of a trained SIPO (or PPO) algorithm and archives them.

    Uses a fresh env runner built from the algorithm's config and loaded with its current
    env-runner state (module weights and connector state), so training env runners are not
    disturbed. ``explore=True`` samples actions from the policy (stochastic, what the state
    distribution of Alg. 1 line 30 means); ``False`` takes the deterministic action. ``member``
    (PBT, ``pbt_members``): every episode is played by that member (1-based), whose archive this is.
    """
    if not isinstance(num_episodes, int) or num_episodes < 1:
        raise ValueError(f"collect_archive: num_episodes={num_episodes!r} must be an int >= 1; pass e.g. 20.")
    config = algo.config.copy(copy_frozen=False)
    if member is not None:
        play_as_member(config, member)
    runner = sampling_env_runner(config)
    try:
        state = algo.get_state(components=[COMPONENT_ENV_RUNNER])[COMPONENT_ENV_RUNNER]
        # Algorithm.get_state leaves the RLModule out of the env-runner component (the learners own
        # it), so the trained weights come from the learner group, as in RLlib's own weight sync.
        state[COMPONENT_RL_MODULE] = algo.learner_group.get_state(
            components=COMPONENT_LEARNER + "/" + COMPONENT_RL_MODULE, inference_only=True
        )[COMPONENT_LEARNER][COMPONENT_RL_MODULE]
        runner.set_state(state)
        episodes = runner.sample(num_episodes=num_episodes, explore=explore)
    finally:
        runner.stop()
    spec = FeatureSpec(getattr(config, "diversity_features", None))
    stack = int(getattr(config, "state_stack", 1))
    columns = episodes_to_archive_columns(episodes, spec, stack)
    env, env_config = user_env(config)
    env_id = env if isinstance(env, str) else getattr(env, "__name__", str(env))
    metadata = ArchiveMetadata(
        feature_spec=spec.to_dict(),
        feature_dim=columns["features"].shape[1] // stack,
        state_stack=stack,
        env_id=env_id,
        policy_index=policy_index,
        seed=config.seed,
        explore=explore,
        extra={"env_config": jsonable(env_config)},
    )
    return write_archive(
        path,
        features=columns["features"],
        episode_ids=columns["episode_ids"],
        timesteps=columns["timesteps"],
        rewards=columns["rewards"],
        episode_returns=columns["episode_returns"],
        is_last=columns["is_last"],
        terminated=columns["terminated"],
        agent_ids=columns["agent_ids"],
        observations=columns["observations"] if keep_observations else None,
        actions=columns["actions"] if keep_observations else None,
        metadata=metadata,
        overwrite=overwrite,
    )
