"""The optional MuJoCo Humanoid adapter (paper Sec. 6, App. C.2): features, errors, a short SIPO-WD run."""

import math
import sys

import numpy as np
import pytest

from rllib_sipo.envs.humanoid import HUMANOID_FEATURES, make_humanoid, require_mujoco


def test_missing_mujoco_names_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # makes `import mujoco` raise ImportError
    with pytest.raises(ImportError, match=r'pip install "rllib-sipo\[mujoco\]"'):
        require_mujoco()
    with pytest.raises(ImportError, match="needs MuJoCo"):
        make_humanoid({})


def test_bad_env_config_is_rejected_with_the_rule():
    with pytest.raises(ValueError, match=r"version='v3'.*\('v4', 'v5'\)"):
        make_humanoid({"version": "v3"})
    with pytest.raises(ValueError, match="exclude_current_positions_from_observation=False"):
        make_humanoid({"exclude_current_positions_from_observation": False})


@pytest.mark.parametrize("version", ["v4", "v5"])
def test_features_are_joint_positions_without_xy_then_velocities(version):
    pytest.importorskip("mujoco")
    env = make_humanoid({"version": version})
    try:
        observation, _ = env.reset(seed=0)
        for _ in range(5):
            data = env.unwrapped.data
            expected = np.concatenate([data.qpos[2:], data.qvel])  # App. C.2: the first 45 dims
            assert len(expected) == len(HUMANOID_FEATURES) == 45
            np.testing.assert_allclose(observation[list(HUMANOID_FEATURES)], expected, rtol=1e-6, atol=1e-6)
            observation, *_ = env.step(env.action_space.sample())
    finally:
        env.close()


def test_short_sipo_wd_run_against_a_real_archive(tmp_path, ray_session):
    pytest.importorskip("mujoco")
    from rllib_sipo import SIPOConfig
    from rllib_sipo.algorithm.collect import collect_archive
    from rllib_sipo.archives.format import read_archive

    def config(**training):
        return (
            SIPOConfig()
            .environment("SIPOHumanoid")
            .env_runners(num_env_runners=0)
            .training(
                train_batch_size_per_learner=400,
                minibatch_size=200,
                num_epochs=1,
                diversity_features={"slice": [0, 45]},
                state_stack=4,
                **training,
            )
            .rl_module(model_config={"fcnet_hiddens": [32, 32]})
            .debugging(seed=3)
        )

    first = config().build_algo()
    try:
        first.train()
        archive = str(tmp_path / "archive_1.parquet")
        collect_archive(first, archive, num_episodes=3, policy_index=1, explore=True)
    finally:
        first.stop()
    assert read_archive(archive).features.shape[1] == 4 * 45

    second = config(
        diversity_measure="wd", archives=[archive], delta=0.004, alpha=1.0, multiplier_max=1.0, multiplier_lr=0.1
    ).build_algo()
    try:
        results = [second.train() for _ in range(2)]
    finally:
        second.stop()
    sipo = results[-1]["sipo"]
    assert sipo["num_archives"] == 1
    assert math.isfinite(sipo["intrinsic_reward_mean_1"])
    assert 0.0 <= sipo["lambda_1"] <= 1.0
