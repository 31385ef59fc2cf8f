"""Making ``"SIPO"`` and the package's env names known to Ray Tune, explicitly.

``import rllib_sipo`` stays cheap and changes nothing in Ray or in the import system (the math needs no
Ray). The names are registered when they can first be needed:

- when :mod:`rllib_sipo.algorithm.sipo` is loaded (``from rllib_sipo import SIPOConfig``, ``SIPO``, or
  RLlib unpickling a SIPO checkpoint): ``"SIPO"`` with Tune and in RLlib's table of algorithms, and the
  env names (``"Navigation2D"``, ``"GridWorld"``, ...);
- when a ``SIPO`` algorithm is built: the env names again, because Tune keeps them in the Ray cluster's
  key-value store and a ``ray.init`` after a ``ray.shutdown()`` starts without them;
- by the population driver and the CLI's pre-flight check, before they start anything
  (:func:`rllib_sipo.algorithm.sipo.register_with_ray`).

So ``from rllib_sipo import SIPOConfig`` and then ``tune.Tuner("SIPO", param_space=SIPOConfig()...)`` works
in whichever order Ray and this package were imported.
"""

from __future__ import annotations

#: The Tune trainable name of :class:`rllib_sipo.algorithm.sipo.SIPO`.
SIPO_TRAINABLE = "SIPO"


def register_algorithm(algorithm_class) -> None:
    """Registers ``algorithm_class`` as ``"SIPO"`` and every env name with Tune now (idempotent)."""
    from ray.tune.registry import register_trainable

    from rllib_sipo.envs.registration import register_envs
    from rllib_sipo.ray_compat import add_to_rllib_algorithms

    def class_and_config():  # RLlib's table entry format
        return algorithm_class, algorithm_class.get_default_config()

    add_to_rllib_algorithms(SIPO_TRAINABLE, class_and_config)
    register_trainable(SIPO_TRAINABLE, algorithm_class)
    register_envs()
