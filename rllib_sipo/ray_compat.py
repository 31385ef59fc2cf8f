"""Every use of Ray's and RLlib's private or undocumented API, in one module.

Where Ray 2.61 has no public API for what the package needs, the use is here and nowhere else, so a Ray
upgrade breaks one module, and ``tests/package/test_ray_compat.py`` says which name moved
(:func:`missing_private_names`) before anything else fails in a less readable way. Each function says
what it stands for and which public API would replace it.

- :func:`add_to_rllib_algorithms`: RLlib's table of algorithms (``ray.rllib.algorithms.registry``), which
  Tune consults for a trainable name it does not know; it makes ``"SIPO"`` resolve like ``"PPO"``, also
  in a Ray started after a ``ray.shutdown()`` (Tune's own registry lives in the cluster and is lost then).
- :func:`make_env_like_env_runners`: the env exactly as RLlib's env runners create it from
  ``config.env`` (a Tune-registered name, an env class or callable, or a Gymnasium id, ``module:EnvId``
  included), used by the pre-flight check, the feature scale and PBT's joint env.
- :func:`tuner_restoring_checkpoint`: a new Tune trial that starts from a checkpoint
  (``tune.run(restore=...)`` through the ``Tuner``'s pass-through ``_tuner_kwargs``).
- :func:`local_ray_in_new_session`: a local Ray's processes started in a session of their own
  (``ray._private.services.ConsolePopen``), so a signal to the driver's process group spares Ray's GCS.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from contextlib import contextmanager
from typing import Any, Callable, Iterator, List, Mapping, Optional

#: ``(module, attribute)`` of every private or undocumented Ray name this module uses.
PRIVATE_NAMES = (
    ("ray.rllib.algorithms.registry", "ALGORITHMS"),
    ("ray.rllib.algorithms.registry", "ALGORITHMS_CLASS_TO_NAME"),
    ("ray.tune.registry", "_global_registry"),
    ("ray.rllib.env.utils", "_gym_env_creator"),
    ("ray._private.services", "ConsolePopen"),
    ("ray._private.utils", "detect_fate_sharing_support"),
)


def missing_private_names() -> List[str]:
    """The private names this module relies on that the installed Ray lacks, each with what it is for
    (empty on the Ray this package supports), plus the ``Tuner`` pass-through argument."""
    missing = []
    for module_name, attribute in PRIVATE_NAMES:
        try:
            module = importlib.import_module(module_name)
        except ImportError:
            missing.append(f"module {module_name}")
            continue
        if not hasattr(module, attribute):
            missing.append(f"{module_name}.{attribute}")
    from ray import tune

    if "_tuner_kwargs" not in inspect.signature(tune.Tuner.__init__).parameters:
        missing.append("ray.tune.Tuner(_tuner_kwargs=...)")
    return missing


def add_to_rllib_algorithms(name: str, class_and_config: Callable[[], tuple]) -> None:
    """Lists an algorithm in RLlib's table next to ``"PPO"`` (idempotent).

    ``class_and_config`` is the table's entry format: ``() -> (algorithm class, default config)``. Tune's
    ``get_trainable_cls`` registers every listed algorithm when it meets a name it does not know, so the name
    resolves in any Ray cluster the process starts. Public replacement: ``ray.tune.register_trainable``
    (also called), which lasts only as long as the cluster it was flushed to.
    """
    from ray.rllib.algorithms import registry

    registry.ALGORITHMS.setdefault(name, class_and_config)
    registry.ALGORITHMS_CLASS_TO_NAME.setdefault(name, name)


def registered_env_creator(name: Any) -> Optional[Callable]:
    """The creator registered with ``ray.tune.register_env`` under ``name`` (None if there is none)."""
    from ray.tune.registry import ENV_CREATOR, _global_registry

    if isinstance(name, str) and _global_registry.contains(ENV_CREATOR, name):
        return _global_registry.get(ENV_CREATOR, name)
    return None


def make_env_like_env_runners(env: Any, env_config: Mapping[str, Any], worker_index: int = 0):
    """The env RLlib's env runners make from ``config.env`` and ``config.env_config`` (one copy, no vector).

    A Tune-registered name gets its creator with an ``EnvContext``; anything else goes through RLlib's own
    ``_gym_env_creator`` (an env class or callable is called with the context, a string is ``gym.make``'s id
    with the config as keyword arguments). A string that names nothing raises RLlib's ``EnvError`` with
    Gymnasium's error as its ``__context__``.
    """
    from ray.rllib.env.env_context import EnvContext
    from ray.rllib.env.utils import _gym_env_creator

    context = env_config if isinstance(env_config, EnvContext) else EnvContext(dict(env_config), worker_index)
    creator = registered_env_creator(env)
    if creator is not None:
        return creator(context)
    return _gym_env_creator(context, env)


def tuner_restoring_checkpoint(trainable: str, param_space: Any, run_config: Any, checkpoint: Optional[str]):
    """``tune.Tuner(trainable, ...)`` whose new trial starts from ``checkpoint`` (a fresh one if None).

    RLlib's checkpoint holds the iteration and the lifetime step counters, so the trial continues where the
    checkpoint was taken. ``Tuner.restore`` is the public API for a whole *experiment*; it cannot start a
    trial of a new experiment from one checkpoint, which is what a restart after a damaged experiment needs.
    """
    from ray import tune

    tuner_kwargs = {"restore": checkpoint} if checkpoint else None
    return tune.Tuner(trainable, param_space=param_space, run_config=run_config, _tuner_kwargs=tuner_kwargs)


@contextmanager
def local_ray_in_new_session() -> Iterator[None]:
    """Around ``ray.init``: the processes of a local Ray it starts lead a session of their own.

    Only where the kernel kills Ray's processes with their parent (Linux ``PR_SET_PDEATHSIG``, Ray's
    "kernel fate-sharing"); elsewhere nothing changes, as Ray's reaper cleans up by process group there.
    """
    from ray._private import services, utils

    if not sys.platform.startswith("linux") or not utils.detect_fate_sharing_support():
        yield
        return
    original = services.ConsolePopen

    class _OwnSessionPopen(original):  # Ray looks this name up for every process it starts
        def __init__(self, *args, **kwargs):
            kwargs.setdefault("start_new_session", True)
            super().__init__(*args, **kwargs)

    services.ConsolePopen = _OwnSessionPopen
    try:
        yield
    finally:
        services.ConsolePopen = original
