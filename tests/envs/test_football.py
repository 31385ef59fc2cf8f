"""Tests of the optional GRF adapter ``rllib_sipo.envs.football`` (paper App. C.2).

The tests that need gfootball take the ``gfootball`` fixture, which skips them when the package is
absent (``pytest.importorskip``); the missing-package error and the argument checks run always.
"""

import math
import os
import sys

import numpy as np
import pytest

from rllib_sipo.envs.football import INSTALL_HINT, SCENARIOS, Football

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
THREE_V_ONE = "academy_3_vs_1_with_keeper"
RIGHT, SHOT = 5, 12  # gfootball's default action set


@pytest.fixture
def gfootball():
    return pytest.importorskip("gfootball")


def run_episode(env, seed, policy):
    """Steps ``env`` from ``reset(seed)`` to the episode's end; returns the per-step records."""
    observations, infos = env.reset(seed=seed)
    records = [(observations, None, None, None, infos)]
    step = 0
    while env.agents:
        actions = {agent: policy(step, agent) for agent in env.agents}
        records.append(env.step(actions))
        step += 1
    return records


# --- Always: the missing-package error and argument checks. -----------------------------------------

def test_missing_gfootball_raises_import_error_with_the_install_command(monkeypatch):
    # ``None`` in sys.modules makes Python's import machinery refuse the import, as if it were absent.
    for name in ("gfootball", "gfootball.env", "gfootball.env.wrappers"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(ImportError) as raised:
        Football()
    message = str(raised.value)
    assert "'gfootball'" in message and INSTALL_HINT in message
    assert 'pip install --no-build-isolation gfootball==2.10.2 "gym==0.25.2" six' in message
    assert "docs/football.md" in message

    from rllib_sipo.envs.registration import _make_football

    with pytest.raises(ImportError, match="gfootball"):
        _make_football({"scenario": THREE_V_ONE})


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"scenario": "11_vs_11_stochastic"}, "scenario='11_vs_11_stochastic' is invalid: it must be one of"),
        ({"rewards": "checkpoints"}, "rewards='checkpoints' is invalid: it must be one of"),
    ],
)
def test_invalid_arguments_raise_clear_errors_before_importing_gfootball(kwargs, message, monkeypatch):
    monkeypatch.setitem(sys.modules, "gfootball", None)  # the check must not need the package
    with pytest.raises(ValueError, match=message):
        Football(**kwargs)


def test_scenarios_use_mappo_player_counts():
    counts = {level: s.num_agents for level, s in SCENARIOS.items()}
    assert counts == {THREE_V_ONE: 3, "academy_counterattack_easy": 4, "academy_corner": 10}
