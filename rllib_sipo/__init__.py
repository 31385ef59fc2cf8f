"""rllib-sipo: SIPO (State-based Intrinsic-reward Policy Optimization) for Ray RLlib.

The package has one layer per folder, each importing only from the layers before it::

    diversity/    the math: RBF and Wasserstein intrinsic rewards (Eq. 7, 8), dual ascent (Eq. 6), features
    archives/     the archive file format and run-directory storage
    algorithm/    one SIPO training run: SIPOConfig, SIPO, learner, RLModule, connectors, archive collection
    population/   M runs chained by archives: driver, sweeps, YAML experiment spec, manifest, progress
    evaluation/   rollouts of a finished population, measures, report, plots
    cli.py        the rllib-sipo command
    envs/         the package's environments (imported by any layer, importing none)

Importing the package is cheap and changes nothing in Ray: the public names below load their module on
first access (PEP 562); ``"SIPO"`` and the env names are registered with Ray Tune when ``SIPOConfig`` or
``SIPO`` is first used (:mod:`rllib_sipo.registration`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

#: The package version, stated only here (setup.cfg reads it: ``version = attr: rllib_sipo.__version__``).
__version__ = "0.1.0"

#: Public name -> the module that defines it.
_PUBLIC = {
    "SIPO": "rllib_sipo.algorithm.sipo",
    "SIPOConfig": "rllib_sipo.algorithm.sipo",
    "train_population": "rllib_sipo.population.driver",
    "train_sweep": "rllib_sipo.population.sweep",
    "collect_archive": "rllib_sipo.algorithm.collect",
    "read_archive": "rllib_sipo.archives.format",
    "rbf_intrinsic_reward": "rllib_sipo.diversity.rbf",
    "wd_intrinsic_reward": "rllib_sipo.diversity.wasserstein",
    "dual_ascent_step": "rllib_sipo.diversity.lagrange",
    "state_l2": "rllib_sipo.evaluation.metrics",
    "state_emd": "rllib_sipo.evaluation.metrics",
    "population_diversity": "rllib_sipo.evaluation.metrics",
    # Your own environment: named feature functions, a PettingZoo env's global state, repeatable multi-agent runs.
    "register_feature_fn": "rllib_sipo.diversity.features",
    "GlobalStateInfo": "rllib_sipo.envs.global_state",
    "with_fixed_hash_seed": "rllib_sipo.population.hash_seed",
}

__all__ = [
    "GlobalStateInfo",
    "SIPO",
    "SIPOConfig",
    "__version__",
    "collect_archive",
    "dual_ascent_step",
    "population_diversity",
    "rbf_intrinsic_reward",
    "read_archive",
    "register_feature_fn",
    "state_emd",
    "state_l2",
    "train_population",
    "train_sweep",
    "wd_intrinsic_reward",
    "with_fixed_hash_seed",
]

if TYPE_CHECKING:  # what IDEs and type checkers see
    from rllib_sipo.algorithm.collect import collect_archive
    from rllib_sipo.algorithm.sipo import SIPO, SIPOConfig
    from rllib_sipo.archives.format import read_archive
    from rllib_sipo.diversity.features import register_feature_fn
    from rllib_sipo.diversity.lagrange import dual_ascent_step
    from rllib_sipo.diversity.rbf import rbf_intrinsic_reward
    from rllib_sipo.diversity.wasserstein import wd_intrinsic_reward
    from rllib_sipo.envs.global_state import GlobalStateInfo
    from rllib_sipo.evaluation.metrics import population_diversity, state_emd, state_l2
    from rllib_sipo.population.driver import train_population
    from rllib_sipo.population.hash_seed import with_fixed_hash_seed
    from rllib_sipo.population.sweep import train_sweep


def __getattr__(name: str):
    if name not in _PUBLIC:
        raise AttributeError(f"module 'rllib_sipo' has no attribute {name!r}")
    value = getattr(importlib.import_module(_PUBLIC[name]), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_PUBLIC))
