"""Making ``"SIPO"`` and the package's env names known to Ray Tune, without importing Ray early.

``import rllib_sipo`` must stay cheap (the math needs no Ray), yet the README's
``import rllib_sipo; tune.Tuner("SIPO", ...)`` and ``.environment("Navigation2D")`` must work in
whichever order the user imports Ray and this package. Two hooks do it, each installed by
:func:`install_lazy_registration` (called from ``rllib_sipo/__init__.py``):

- When ``ray.tune.registry`` is loaded, the env names (``"Navigation2D"``, ``"GridWorld"``, ...)
  are registered with it (:func:`rllib_sipo.envs.registration.register_envs`). Their creators import
  the env classes only when called.
- When ``ray.rllib.algorithms.registry`` is loaded, ``"SIPO"`` is added to RLlib's table of
  algorithms, next to ``"PPO"``: Tune consults that table for a trainable it does not know
  (``ray.tune.registry._has_rllib_trainable``), so ``SIPO`` itself is imported on first use.

A module that is already loaded gets its hook at once. :func:`register_with_ray` is the eager form,
used by the population driver before it starts any trial.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from typing import Callable, Dict, List

#: The Tune trainable name of :class:`rllib_sipo.algorithm.sipo.SIPO`.
SIPO_TRAINABLE = "SIPO"

_TUNE_REGISTRY = "ray.tune.registry"
_RLLIB_ALGORITHMS = "ray.rllib.algorithms.registry"


def _sipo_class_and_config():
    """RLlib's registry entry format: ``() -> (algorithm class, default config)``."""
    from rllib_sipo.algorithm.sipo import SIPO

    return SIPO, SIPO.get_default_config()


def _add_sipo_to_rllib_algorithms(module) -> None:
    module.ALGORITHMS.setdefault(SIPO_TRAINABLE, _sipo_class_and_config)
    module.ALGORITHMS_CLASS_TO_NAME.setdefault(SIPO_TRAINABLE, SIPO_TRAINABLE)


def _register_env_names(module) -> None:
    """Registers the env names now and again after every ``ray.init``.

    Tune keeps registered names in the Ray cluster's key-value store, so a ``ray.shutdown()`` and a new
    ``ray.init()`` (a notebook restarting Ray, a test starting its own cluster) forget them; Tune
    re-flushes its own registry through the same post-init hook list.
    """
    import ray._private.worker

    from rllib_sipo.envs.registration import register_envs

    register_envs()
    if register_envs not in ray._private.worker._post_init_hooks:
        ray._private.worker._post_init_hooks.append(register_envs)


def register_with_ray() -> None:
    """Registers ``"SIPO"`` and every env name with Tune now (imports Ray and RLlib; idempotent)."""
    from ray.tune.registry import register_trainable

    from rllib_sipo.algorithm.sipo import SIPO
    from rllib_sipo.envs.registration import register_envs

    register_trainable(SIPO_TRAINABLE, SIPO)
    register_envs()


class _PostImportHooks(importlib.abc.MetaPathFinder):
    """Runs a callback on a module right after it is first executed (the module stays untouched)."""

    def __init__(self) -> None:
        self.hooks: Dict[str, List[Callable]] = {}

    def find_spec(self, fullname, path=None, target=None):
        if fullname not in self.hooks:
            return None
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return None
        original_exec = spec.loader.exec_module
        hooks = self.hooks.pop(fullname)

        def exec_module(module):
            original_exec(module)
            for hook in hooks:
                hook(module)

        spec.loader.exec_module = exec_module
        return spec

    def add(self, name: str, hook: Callable) -> None:
        if name in sys.modules:
            hook(sys.modules[name])
        else:
            self.hooks.setdefault(name, []).append(hook)


_HOOKS = _PostImportHooks()


def install_lazy_registration() -> None:
    """Registers with Tune when Ray is loaded (now, if it already is); idempotent."""
    if _HOOKS not in sys.meta_path:
        sys.meta_path.insert(0, _HOOKS)
        _HOOKS.add(_TUNE_REGISTRY, _register_env_names)
        _HOOKS.add(_RLLIB_ALGORITHMS, _add_sipo_to_rllib_algorithms)
