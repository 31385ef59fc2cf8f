"""The package's own environments, registered with gymnasium on import and with RLlib (Tune's env
registry) as soon as Ray Tune is loaded (:mod:`rllib_sipo.registration`).

| class | gymnasium id | RLlib env name | paper |
|---|---|---|---|
| `Navigation2D` | `SIPO/Navigation2D-v0` | `"Navigation2D"` | Sec. 4.1, App. C.1 |
| `GridWorld` | `SIPO/GridWorld-v0` | `"GridWorld"` | Sec. 4.2, Fig. 3 |
| `CooperativeLandmarks` (PettingZoo `ParallelEnv`) | - | `"CooperativeLandmarks"` | Sec. 5.2 (multi-agent, global state) |
| `Football` (PettingZoo `ParallelEnv` over gfootball, extra `football`) | - | `"Football"` | Sec. 5.3, App. C.2 |
| gymnasium's `Humanoid-v5` / `-v4` (`humanoid.make_humanoid`, extra `mujoco`) | - | `"SIPOHumanoid"` | Sec. 6, App. C.2 |

:class:`rllib_sipo.envs.global_state.GlobalStateInfo` wraps any PettingZoo ``ParallelEnv`` so every
agent's info holds ``"global_state"`` (``env.state()``), for ``diversity_features="info:global_state"``.

The RLlib names take the env config dict as keyword arguments, e.g.
``config.environment("Navigation2D", env_config={"num_landmarks": 5})``.
"""

from rllib_sipo.envs.football import Football
from rllib_sipo.envs.gridworld import GridWorld
from rllib_sipo.envs.multi_agent import CooperativeLandmarks
from rllib_sipo.envs.navigation import Navigation2D
from rllib_sipo.envs.registration import register_envs, register_gym_envs

register_gym_envs()

__all__ = ["CooperativeLandmarks", "Football", "GridWorld", "Navigation2D", "register_envs", "register_gym_envs"]
