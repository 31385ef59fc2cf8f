"""One string-hash seed for every Ray worker, so that a seeded multi-agent run repeats in a new process.

RLlib 2.61's ``MultiAgentEpisode`` hands out agent IDs as Python sets (``get_agents_to_act``,
``get_agents_that_stepped``, ``agent_ids``), and its connectors batch the agents for the module's
forward pass in that set's iteration order. A set of strings iterates in an order that depends on the
process's string-hash seed, which Python draws at random at every start unless ``PYTHONHASHSEED`` is set.
The sampled actions then meet the agents in another order, and two runs with the same ``seed`` part
after the first step. Measured on the cooperative example (three small training iterations, one process
each): ``PYTHONHASHSEED`` 1 twice gave the same weights bit for bit, 1 and 2 gave different ones.
Single-agent runs do not iterate such a set.

A process's hash seed is fixed when its interpreter starts, so it cannot be set from inside it. Two
places need it:

- Ray's workers (training runs in a Tune trial actor): Ray passes a job's ``runtime_env["env_vars"]`` to
  every worker it starts, local or on a cluster, before the interpreter runs. :func:`with_fixed_hash_seed`
  adds the variable to a runtime env; the package uses it wherever it starts Ray itself (the CLI,
  :func:`rllib_sipo.population.driver.ensure_ray`, the benchmarks).
- The driver process, which collects every archive (stochastic rollouts of the final policy) and runs
  ``rllib-sipo evaluate``: the ``rllib-sipo`` command and the multi-agent benchmarks restart themselves
  once with the variable set (:func:`restart_with_fixed_hash_seed`) when the shell did not set it. A
  Python program of your own that calls ``train_population`` needs ``PYTHONHASHSEED`` set in its shell.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Dict, Mapping, Optional

#: The variable Python reads at start-up.
HASH_SEED_VARIABLE = "PYTHONHASHSEED"

#: The workers' seed when the user set none (any fixed integer would do).
DEFAULT_HASH_SEED = "0"


def worker_hash_seed(environ: Mapping[str, str] = os.environ) -> str:
    """The hash seed for Ray's workers: the user's ``PYTHONHASHSEED`` if it is an integer, else 0.

    A value of ``random`` (or none) asks for a new order at every start, which is what this module removes.
    """
    return environ[HASH_SEED_VARIABLE].strip() if environ_has_fixed_seed(environ) else DEFAULT_HASH_SEED


def with_fixed_hash_seed(runtime_env: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """A copy of ``runtime_env`` whose ``env_vars`` fix ``PYTHONHASHSEED`` (an explicit value is kept).

    Pass it to ``ray.init(runtime_env=...)`` when you start Ray yourself for a multi-agent population.
    """
    out = dict(runtime_env or {})
    env_vars = dict(out.get("env_vars") or {})
    env_vars.setdefault(HASH_SEED_VARIABLE, worker_hash_seed())
    out["env_vars"] = env_vars
    return out


def restart_with_fixed_hash_seed() -> None:
    """Replaces this process by the same command with ``PYTHONHASHSEED`` fixed, unless it is an integer already.

    For command-line entry points only, before any work starts (``os.execv``: same process ID, terminal and
    arguments; ``sys.orig_argv`` keeps ``-m rllib_sipo`` as typed). The restarted process finds the variable
    set and goes on. On platforms without ``exec`` (Windows) it does nothing.
    """
    if environ_has_fixed_seed(os.environ) or os.name != "posix":
        return
    os.environ[HASH_SEED_VARIABLE] = DEFAULT_HASH_SEED
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])


def environ_has_fixed_seed(environ: Mapping[str, str]) -> bool:
    """Whether ``environ`` fixes the hash seed (an integer ``PYTHONHASHSEED``)."""
    return environ.get(HASH_SEED_VARIABLE, "").strip().isdigit()
