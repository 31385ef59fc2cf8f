"""Small, fast SIPO configs and real archives for the core tests."""

from __future__ import annotations

from rllib_sipo import SIPOConfig
from rllib_sipo.algorithm.collect import collect_archive

NAV_ENV_CONFIG = {"num_landmarks": 3, "max_episode_steps": 40}


def tiny_config(**training) -> SIPOConfig:
    """Navigation2D with 40-step episodes, 200-step batches, agent position as features."""
    training.setdefault("diversity_features", [0, 1])
    return (
        SIPOConfig()
        .environment("Navigation2D", env_config=dict(NAV_ENV_CONFIG))
        .env_runners(num_env_runners=0)
        .training(train_batch_size_per_learner=200, minibatch_size=100, num_epochs=1, **training)
        .debugging(seed=7)
    )


def make_archives(directory, count: int = 2, num_episodes: int = 4):
    """Trains one short iteration (plain PPO: no archives) and collects ``count`` real archives."""
    algo = tiny_config().build_algo()
    try:
        algo.train()
        paths = []
        for i in range(1, count + 1):
            path = str(directory / f"archive_{i}.parquet")
            collect_archive(algo, path, num_episodes=num_episodes, policy_index=i, explore=True)
            paths.append(path)
        return paths
    finally:
        algo.stop()
