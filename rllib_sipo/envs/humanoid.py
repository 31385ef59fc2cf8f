"""MuJoCo Humanoid for SIPO (paper Sec. 6, Fig. 8 right; App. C.2), an optional adapter.

The paper runs SIPO-WD on Humanoid for 3 iterations and finds different gaits. Its intrinsic reward
sees "the first 45 dimensions of the observation" (App. C.2): with gymnasium's default
``exclude_current_positions_from_observation=True`` these are the joint positions without the
torso's x/y (``qpos[2:]``, 22 values: torso height, torso orientation quaternion, 17 joint angles)
followed by all joint velocities (``qvel``, 23 values). The rest of the observation (body inertias,
velocities of the centres of mass, actuator and external forces) is left out as "irrelevant or
unchangeable". :data:`HUMANOID_FEATURES` holds those indices for ``diversity_features``.

The env itself is gymnasium's, unchanged: ``make_humanoid`` only checks that MuJoCo is installed (an
extra: ``pip install "rllib-sipo[mujoco]"``) and picks the version. The paper used ``Humanoid-v4``
(gym 0.21's v3 in Fig. 8); the default here is gymnasium's maintained ``Humanoid-v5``, whose first 45
observation dimensions mean the same. Registered with RLlib as ``SIPOHumanoid``::

    config.environment("SIPOHumanoid", env_config={"version": "v5"})
    config.training(diversity_features=list(HUMANOID_FEATURES), ...)
"""

from __future__ import annotations

from typing import Any, Dict, Optional

import gymnasium as gym

#: ``qpos[2:]`` (22) then ``qvel`` (23): the first 45 observation dimensions (App. C.2).
HUMANOID_NUM_POSITION_FEATURES = 22
HUMANOID_NUM_VELOCITY_FEATURES = 23
HUMANOID_FEATURES = tuple(range(HUMANOID_NUM_POSITION_FEATURES + HUMANOID_NUM_VELOCITY_FEATURES))

HUMANOID_VERSIONS = ("v4", "v5")
MUJOCO_INSTALL_HINT = 'pip install "rllib-sipo[mujoco]"  (or: pip install "gymnasium[mujoco]")'


def require_mujoco() -> None:
    """Raises an ImportError that says how to install MuJoCo when it is missing."""
    try:
        import gymnasium.envs.mujoco  # noqa: F401  (also needs imageio)
        import mujoco  # noqa: F401
    except (ImportError, gym.error.DependencyNotInstalled) as error:
        raise ImportError(
            f"The Humanoid env needs MuJoCo and gymnasium's MuJoCo extras, which are not installed ({error}). "
            f"Install them with: {MUJOCO_INSTALL_HINT}"
        ) from error


def make_humanoid(env_config: Optional[Dict[str, Any]] = None) -> gym.Env:
    """gymnasium's ``Humanoid-<version>``; other ``env_config`` keys go to ``gymnasium.make``."""
    config = dict(env_config or {})
    version = config.pop("version", "v5")
    if version not in HUMANOID_VERSIONS:
        raise ValueError(
            f"env_config version={version!r} is not a supported Humanoid version; use one of {HUMANOID_VERSIONS} "
            "(v4: the paper's, App. C.2; v5: gymnasium's maintained one, the default)."
        )
    if config.get("exclude_current_positions_from_observation") is False:
        raise ValueError(
            "env_config exclude_current_positions_from_observation=False shifts the observation by the torso's x/y, "
            "so HUMANOID_FEATURES (the paper's first 45 dims) would no longer be qpos[2:] + qvel; leave it at True."
        )
    require_mujoco()
    return gym.make(f"Humanoid-{version}", **config)
