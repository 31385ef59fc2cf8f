"""Ray's workers get one string-hash seed, so a seeded multi-agent run repeats in a new process."""

import os
import subprocess
import sys

import pytest

from rllib_sipo.population.hash_seed import HASH_SEED_VARIABLE, with_fixed_hash_seed, worker_hash_seed

AGENTS = "agent_0 agent_1 agent_2 agent_3 agent_4 agent_5"

# A fresh driver starts Ray through the package (as `rllib-sipo train` and `train_population` do) and
# asks a worker for hash("agent_0") and the iteration order of a set of agent IDs, which is what RLlib's
# multi-agent connectors batch agents by.
WORKER_PROBE = f"""
import ray
from rllib_sipo.population.driver import ensure_ray
ensure_ray()
@ray.remote
def probe():
    return hash("agent_0"), list(set({AGENTS.split()!r}))
print(ray.get(probe.remote()))
ray.shutdown()
"""

LOCAL_PROBE = f'print((hash("agent_0"), list(set({AGENTS.split()!r}))))'


def _python(code: str, hash_seed):
    env = {k: v for k, v in os.environ.items() if k not in (HASH_SEED_VARIABLE, "RAY_ADDRESS")}
    if hash_seed is not None:
        env[HASH_SEED_VARIABLE] = hash_seed
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout.strip().splitlines()[-1]


def test_worker_hash_seed_keeps_an_integer_and_replaces_random_or_none():
    assert worker_hash_seed({}) == "0"
    assert worker_hash_seed({HASH_SEED_VARIABLE: "random"}) == "0"
    assert worker_hash_seed({HASH_SEED_VARIABLE: " 17 "}) == "17"


def test_with_fixed_hash_seed_adds_the_variable_and_keeps_the_rest(monkeypatch):
    monkeypatch.delenv(HASH_SEED_VARIABLE, raising=False)
    user = {"env_vars": {"FOO": "1"}, "working_dir": "."}
    out = with_fixed_hash_seed(user)
    assert out == {"env_vars": {"FOO": "1", HASH_SEED_VARIABLE: "0"}, "working_dir": "."}
    assert user == {"env_vars": {"FOO": "1"}, "working_dir": "."}  # not modified
    assert with_fixed_hash_seed({"env_vars": {HASH_SEED_VARIABLE: "3"}})["env_vars"][HASH_SEED_VARIABLE] == "3"
    monkeypatch.setenv(HASH_SEED_VARIABLE, "9")
    assert with_fixed_hash_seed() == {"env_vars": {HASH_SEED_VARIABLE: "9"}}


@pytest.mark.slow
@pytest.mark.parametrize("driver_seed, worker_seed", [(None, "0"), ("5", "5")])
def test_workers_hash_with_the_fixed_seed_whatever_the_driver_drew(driver_seed, worker_seed):
    expected = _python(LOCAL_PROBE, worker_seed)
    assert expected != _python(LOCAL_PROBE, "1")  # the probe does tell seeds apart
    assert _python(WORKER_PROBE, driver_seed) == expected


# The command line (the console script's and `python -m rllib_sipo`'s entry) restarts itself with the seed
# fixed before it does anything: archives are collected and `evaluate` rolls out in the driver process.
# `_main` is replaced by a probe of this process's hash.
CLI_PROBE = """
import sys
from rllib_sipo import cli, command
cli._main = lambda args: print(hash("agent_0")) or 0
sys.argv = ["rllib-sipo", "summary", "RUN_DIR"]
sys.exit(command.main())
"""


@pytest.mark.parametrize("driver_seed, process_seed", [(None, "0"), ("5", "5")])
def test_the_command_line_runs_with_the_fixed_seed(driver_seed, process_seed):
    expected = _python('print(hash("agent_0"))', process_seed)
    assert _python(CLI_PROBE, driver_seed) == expected


def test_tests_calling_main_with_arguments_are_not_restarted(monkeypatch):
    from rllib_sipo import cli

    monkeypatch.delenv(HASH_SEED_VARIABLE, raising=False)
    monkeypatch.setattr(cli, "_main", lambda args: 0)
    monkeypatch.setattr(os, "execv", lambda *a: pytest.fail(f"restarted: {a}"))
    assert cli.main(["summary", "RUN_DIR"]) == 0
