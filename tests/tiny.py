"""The tiny SIPO settings every test that trains shares: one module, so a faster or fixed setting
changes every test at once.

Two flavours of the same small Navigation2D run (3 landmarks, ~200-step iterations, one epoch,
agent position as the diversity features):

- :func:`tiny_config`: a :class:`~rllib_sipo.SIPOConfig` for one training run (the algorithm tests),
  40-step episodes, RLlib's default model and SIPO's default settings otherwise; ``env`` and
  ``env_config`` swap in the grid world or the multi-agent env.
- :data:`TINY` / :data:`TINY_CONFIG`: the flat dict a population takes (the driver, CLI and evaluation
  tests), 30-step episodes, 16-unit layers, the paper-form RBF on the final position: a whole
  2-policy population trains in seconds.

:func:`make_archives` trains one short plain-PPO iteration and collects real archives from it.
"""

from __future__ import annotations

NAVIGATION = "Navigation2D"
NUM_LANDMARKS = 3
POSITION_FEATURES = [0, 1]
"""The agent's ``(x, y)``: observation indices 0 and 1 (App. C.1)."""

TINY_TRAINING = {"train_batch_size_per_learner": 200, "minibatch_size": 100, "num_epochs": 1}
"""One ~200-step iteration with one pass over two minibatches."""

NAV_MAX_EPISODE_STEPS = 40
NAV_ENV_CONFIG = {"num_landmarks": NUM_LANDMARKS, "max_episode_steps": NAV_MAX_EPISODE_STEPS}
"""The env config of :func:`tiny_config`."""
TINY_SEED = 7

TINY_MAX_EPISODE_STEPS = 30

#: SIPOConfig settings (without ``env``) of a tiny population.
TINY_CONFIG = {
    "env_config": {"num_landmarks": NUM_LANDMARKS, "max_episode_steps": TINY_MAX_EPISODE_STEPS},
    "num_env_runners": 0,
    **TINY_TRAINING,
    "model_config": {"fcnet_hiddens": [16, 16]},
    "diversity_features": list(POSITION_FEATURES),
    "state_stack": 1,
    "intrinsic_reward_at": "episode_end",
    "rbf_reward_form": "paper",
    "feature_normalization": "none",
    "delta": -0.1,
}

#: The same with the env, as train_population takes it.
TINY = {"env": NAVIGATION, **TINY_CONFIG}


def tiny_config(*, env: str = NAVIGATION, env_config: dict | None = None, seed: int = TINY_SEED, **training):
    """A SIPOConfig for one tiny run: ``env`` (default Navigation2D with :data:`NAV_ENV_CONFIG`), no
    remote env runners, :data:`TINY_TRAINING`, ``seed``; ``training`` goes to ``.training(...)``
    (``diversity_features`` defaults to the agent position on Navigation2D, the whole observation elsewhere)."""
    from rllib_sipo import SIPOConfig

    if env == NAVIGATION:
        training.setdefault("diversity_features", list(POSITION_FEATURES))
    return (
        SIPOConfig()
        .environment(env, env_config=dict(NAV_ENV_CONFIG if env_config is None else env_config))
        .env_runners(num_env_runners=0)
        .training(**TINY_TRAINING, **training)
        .debugging(seed=seed)
    )


def make_archives(directory, count: int = 2, num_episodes: int = 4):
    """Trains one short iteration (plain PPO: no archives) and collects ``count`` real archives."""
    from rllib_sipo.algorithm.collect import collect_archive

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
