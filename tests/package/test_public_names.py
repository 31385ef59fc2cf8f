"""The lazy top-level names, and Tune finding "SIPO" and the env names whichever is imported first."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import rllib_sipo


def test_every_public_name_resolves_to_its_module():
    assert set(rllib_sipo.__all__) == set(rllib_sipo._PUBLIC) | {"__version__"}
    for name, module in rllib_sipo._PUBLIC.items():
        value = getattr(rllib_sipo, name)
        assert value.__module__ == module, (name, value.__module__)


def test_version_is_stated_once():
    """setup.cfg takes the version from ``rllib_sipo.__version__`` rather than repeating it."""
    import configparser
    import os

    from setuptools.config.setupcfg import read_configuration

    setup_cfg = os.path.join(os.path.dirname(os.path.dirname(rllib_sipo.__file__)), "setup.cfg")
    parser = configparser.ConfigParser()
    parser.read(setup_cfg)
    assert parser["metadata"]["version"] == "attr: rllib_sipo.__version__"
    assert read_configuration(setup_cfg)["metadata"]["version"] == rllib_sipo.__version__


def test_unknown_name_is_an_attribute_error():
    try:
        rllib_sipo.not_a_name  # noqa: B018
    except AttributeError as error:
        assert "not_a_name" in str(error)
    else:
        raise AssertionError("expected AttributeError")


def run_python(code: str) -> str:
    result = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-3000:]
    return result.stdout


CHECK = """
    from ray.tune.registry import ENV_CREATOR, _global_registry, get_trainable_cls
    print(get_trainable_cls("SIPO").__module__)
    print(all(_global_registry.contains(ENV_CREATOR, n) for n in ("Navigation2D", "GridWorld", "CooperativeLandmarks")))
"""


def test_tune_finds_sipo_when_the_package_is_imported_before_ray():
    out = run_python(
        "import sys\nimport rllib_sipo\nassert 'ray' not in sys.modules\nfrom rllib_sipo import SIPOConfig\n"
        "from ray import tune\n" + textwrap.dedent(CHECK)
    )
    assert out.split() == ["rllib_sipo.algorithm.sipo", "True"]


def test_tune_finds_sipo_when_ray_is_imported_first():
    out = run_python(
        "from ray import tune\nimport ray.rllib\nfrom rllib_sipo import SIPOConfig\n" + textwrap.dedent(CHECK)
    )
    assert out.split() == ["rllib_sipo.algorithm.sipo", "True"]


def test_readme_tuner_call_builds_with_the_registered_names():
    """``tune.Tuner("SIPO", param_space=SIPOConfig().environment("Navigation2D"))`` resolves both names."""
    out = run_python("""
        import rllib_sipo
        from ray import tune
        from ray.tune.registry import get_trainable_cls
        config = rllib_sipo.SIPOConfig().environment("Navigation2D", env_config={"num_landmarks": 3})
        tuner = tune.Tuner("SIPO", param_space=config)
        algo = config.env_runners(num_env_runners=0).build_algo()
        print(type(algo).__name__)
        algo.stop()
    """)
    assert out.split()[0] == "SIPO"


def test_sipo_and_the_env_names_survive_a_ray_restart():
    """Tune's registry lives in the cluster's key-value store, which a new ``ray.init`` starts empty: the
    trainable name still resolves (RLlib's table of algorithms) and building a SIPO algorithm registers the
    env names again."""
    out = run_python("""
        import ray
        from ray.tune.registry import ENV_CREATOR, _global_registry, get_trainable_cls
        from rllib_sipo import SIPOConfig
        config = SIPOConfig().environment("Navigation2D", env_config={"num_landmarks": 3}).env_runners(num_env_runners=0)
        for _ in range(2):
            ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)
            print(get_trainable_cls("SIPO").__name__)
            algo = config.build_algo()
            print(_global_registry.contains(ENV_CREATOR, "Navigation2D"))
            algo.stop()
            ray.shutdown()
    """)
    assert out.split() == ["SIPO", "True", "SIPO", "True"]
