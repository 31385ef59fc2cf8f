"""The one home of Ray's private API: every name it uses exists, and nothing else in the package uses one."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import gymnasium as gym
import pytest
from ray.rllib.utils.error import EnvError

from rllib_sipo import ray_compat

PACKAGE_DIR = Path(ray_compat.__file__).resolve().parent


def test_every_private_name_it_relies_on_exists_in_the_installed_ray():
    missing = ray_compat.missing_private_names()
    assert not missing, (
        f"The installed Ray lacks {missing}, which rllib_sipo/ray_compat.py uses; port that module to this Ray "
        "(each function there names the public API that would replace it)."
    )


def _private_ray_uses(path: Path):
    """``(line, text)`` of every import of a private Ray name, or attribute access ``ray...._name``."""
    uses = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("ray"):
            private_module = any(part.startswith("_") for part in node.module.split("."))
            private_names = [a.name for a in node.names if a.name.startswith("_")]
            if private_module or private_names:
                uses.append((node.lineno, f"from {node.module} import {', '.join(a.name for a in node.names)}"))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("ray") and any(p.startswith("_") for p in alias.name.split(".")):
                    uses.append((node.lineno, f"import {alias.name}"))
    text = path.read_text()
    for match in re.finditer(r"\b_rl_modules\b|\b_tuner_kwargs\b|\b_post_init_hooks\b", text):
        uses.append((text.count("\n", 0, match.start()) + 1, match.group(0)))
    return uses


def test_no_other_module_uses_rays_private_api():
    found = []
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        if path.name == "ray_compat.py":
            continue
        found += [f"{path.relative_to(PACKAGE_DIR.parent)}:{line}: {text}" for line, text in _private_ray_uses(path)]
    assert not found, "Ray's private API outside rllib_sipo/ray_compat.py:\n" + "\n".join(found)


def test_the_check_itself_finds_a_private_use(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("from ray.tune.registry import _global_registry\nimport ray._private.worker\nx._rl_modules\n")
    assert [line for line, _ in _private_ray_uses(sample)] == [1, 2, 3]


def test_the_env_is_made_as_the_env_runners_make_it():
    from rllib_sipo.algorithm.sipo import register_with_ray

    register_with_ray()
    navigation = ray_compat.make_env_like_env_runners("Navigation2D", {"num_landmarks": 3})  # a registered name
    assert navigation.observation_space is not None
    cartpole = ray_compat.make_env_like_env_runners("CartPole-v1", {"max_episode_steps": 7})  # a gymnasium id
    assert cartpole.spec.max_episode_steps == 7
    seen = {}

    def creator(context):
        seen.update(context)
        return gym.make("CartPole-v1")

    ray_compat.make_env_like_env_runners(creator, {"a": 1})  # a callable gets the EnvContext
    assert seen == {"a": 1}
    with pytest.raises(EnvError) as error:
        ray_compat.make_env_like_env_runners("NoSuchEnv-v9", {})
    assert isinstance(error.value.__context__, gym.error.Error)
