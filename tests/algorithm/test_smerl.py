"""SMERL (``method: smerl``, App. D.3): the latent env, the settings' refusals, the reward on real episodes,
training, and the driver (one archive per latent, resume).

* The wrapper: the one-hot latent is appended to the env's observation, drawn per episode, fixed when asked.
* The refusals: every setting SMERL would ignore, a missing threshold, features that would show z.
* The reward on sampled episodes through the learner pipeline: each complete episode's intrinsic return is
  the hand-computed ``sum_t log q(z | s_{t+1}) + log M`` of the module's discriminator (a numpy forward pass of
  its weights and a hand log-softmax) where the task return reaches the threshold, 0 below it.
* Training: the discriminator's accuracy on fresh states rises above chance (1 / M).
* The driver: one joint trial, one archive per latent with that latent fixed, resume after a kill.

How these were seen to fail: with the discriminator's input the whole observation (the one-hot included) the
accuracy was 1 from the first batch; without ``log M`` the reward of a successful episode was below a failed
one's and the tiny run's return fell to 0.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from ray.rllib.utils.metrics.metrics_logger import MetricsLogger

from rllib_sipo.algorithm import constants as C
from rllib_sipo.algorithm.latent_policy import LATENT_INFO_KEY, LatentEnv, latent_env_config
from rllib_sipo.algorithm.settings import SIPOSettingsError, check_settings
from rllib_sipo.archives.format import read_archive
from rllib_sipo.baselines.methods import MethodError, method_config, method_of, method_settings
from rllib_sipo.envs.registration import register_envs
from rllib_sipo.population import manifest as M
from rllib_sipo.population import progress
from rllib_sipo.population.driver import train_population
from tests.tiny import NAV_ENV_CONFIG, TINY, tiny_config

LATENTS = 3
THRESHOLD = 0.9  # App. D.3: 0.9 x the success return; Navigation2D's landmark pays 1
SMERL = {
    "smerl_latents": LATENTS,
    "smerl_return_threshold": THRESHOLD,
    "state_stack": 1,
    "feature_normalization": "none",
}


def smerl_config(**overrides):
    return tiny_config(**method_settings("smerl", **{**SMERL, **overrides}))


# --- the latent env -----------------------------------------------------------------------------------------
def test_the_latent_is_appended_one_hot_drawn_per_episode_and_fixed_when_asked():
    register_envs()
    env = LatentEnv(latent_env_config("Navigation2D", NAV_ENV_CONFIG, LATENTS))
    observation, info = env.reset(seed=3)
    inner_dim = 2 + 2 * NAV_ENV_CONFIG["num_landmarks"]
    assert observation.shape == (inner_dim + LATENTS,) and env.observation_space.contains(observation)
    one_hot = observation[inner_dim:]
    assert sorted(one_hot.tolist()) == [0.0, 0.0, 1.0] and one_hot.argmax() == info[LATENT_INFO_KEY]
    np.testing.assert_array_equal(observation[:2], info["agent_position"])  # the env's own observation first
    step_observation, *_, step_info = env.step(np.zeros(2, np.float32))
    np.testing.assert_array_equal(step_observation[inner_dim:], one_hot)  # z stays for the whole episode
    drawn = [env.reset()[1][LATENT_INFO_KEY] for _ in range(60)]
    assert set(drawn) == {0, 1, 2} and max(np.bincount(drawn)) < 35  # every latent, about 1/M each
    fixed = LatentEnv(latent_env_config("Navigation2D", NAV_ENV_CONFIG, LATENTS, member=2))
    for seed in range(5):
        observation, info = fixed.reset(seed=seed)
        assert observation[inner_dim:].tolist() == [0.0, 1.0, 0.0] and info[LATENT_INFO_KEY] == 1
    with pytest.raises(ValueError, match="multi-agent"):
        LatentEnv(latent_env_config("CooperativeLandmarks", {"num_landmarks": 3}, LATENTS))


# --- settings and the method --------------------------------------------------------------------------------
BASE = {"diversity_measure": "smerl", "smerl_latents": 3, "smerl_return_threshold": 0.9}
BASE_OK = {**BASE, "diversity_features": [0, 1], "feature_normalization": "none"}


@pytest.mark.parametrize(
    "values, words",
    [
        ({**BASE_OK, "delta": 1.0}, "delta=1.0 would be ignored"),
        ({**BASE_OK, "constraint_mode": "filter"}, "constraint_mode='filter' would be ignored"),
        ({**BASE_OK, "multiplier_lr": 0.5}, "multiplier_lr=0.5 would be ignored"),
        ({**BASE_OK, "multiplier_max": 10.0}, "multiplier_max=10.0 would be ignored"),
        ({**BASE_OK, "hold_multipliers": True}, "hold_multipliers=True would be ignored"),
        ({**BASE_OK, "intrinsic_min_return": 0.5}, "intrinsic_min_return=0.5 would be ignored"),
        ({**BASE_OK, "archives": ["a.parquet"]}, "archives=['a.parquet'] would be ignored"),
        ({**BASE_OK, "pbt_members": 3}, "pbt_members=3 would be ignored"),
        ({**BASE_OK, "alpha": "auto"}, "alpha='auto'"),
        ({**BASE_OK, "smerl_return_threshold": None}, "none is given"),
        ({**BASE, "feature_normalization": "none"}, "show the discriminator z itself"),
        ({**BASE, "diversity_features": [0, 1]}, "SMERL has none"),
        ({**BASE_OK, "smerl_latents": 1}, "M >= 2"),
        ({**BASE_OK, "smerl_latents": 0}, "go together"),
        ({"smerl_latents": 3, "diversity_features": [0, 1]}, "go together"),
    ],
)
def test_settings_smerl_would_ignore_or_cannot_do_without_are_refused(values, words):
    with pytest.raises(SIPOSettingsError) as error:
        check_settings(values)
    message = str(error.value)
    assert words in message and "Fix:" in message and "SIPOConfig: smerl_" in message, message


def test_a_threshold_without_smerl_is_refused_and_the_valid_settings_pass():
    with pytest.raises(SIPOSettingsError, match="smerl_return_threshold=0.9 is invalid: only SMERL reads it"):
        check_settings({"smerl_return_threshold": 0.9})
    check_settings(BASE_OK)
    check_settings({**BASE_OK, "feature_normalization": "minmax", "feature_bounds": [[-1, -1], [1, 1]]})


def test_the_method_entry_has_app_d3s_alpha_and_needs_the_latents_and_the_threshold():
    settings = method_config("smerl", {"smerl_latents": 3, "smerl_return_threshold": 0.9})
    assert settings["diversity_measure"] == "smerl" and settings["alpha"] == 0.1
    assert method_of(settings) == "smerl"
    with pytest.raises(MethodError, match="needs smerl_return_threshold"):
        method_config("smerl", {"smerl_latents": 3})
    with pytest.raises(MethodError, match="would not be SMERL"):
        method_config("smerl", {"diversity_measure": "wd", "smerl_latents": 3, "smerl_return_threshold": 0.9})


# --- the reward on real episodes ----------------------------------------------------------------------------
def hand_log_q(discriminator, states: np.ndarray) -> np.ndarray:
    """``log q(. | s)`` of a ReLU MLP from its weights, in float64, with a hand log-softmax."""
    import torch

    layers = [m for m in discriminator.modules() if isinstance(m, torch.nn.Linear)]
    h = states.astype(np.float64)
    for i, layer in enumerate(layers):
        h = h @ layer.weight.detach().cpu().numpy().astype(np.float64).T + layer.bias.detach().cpu().numpy()
        if i < len(layers) - 1:
            h = np.maximum(h, 0.0)
    top = h.max(axis=1, keepdims=True)
    return h - top - np.log(np.exp(h - top).sum(axis=1, keepdims=True))


def test_complete_episodes_above_the_threshold_get_log_q_plus_log_m_and_the_others_nothing(ray_session):
    algo = smerl_config().build_algo()
    try:
        learner = algo.learner_group._learner
        module = learner.module["default_policy"].unwrapped()
        assert module.lambdas.tolist() == [1.0] and algo.config.alpha == 0.1  # MultiHeadGAE: alpha x 1
        episodes = []
        while len(episodes) < 12:
            episodes += [e for e in algo.env_runner.sample(num_episodes=4, explore=True) if e.is_done]
        returns = [e.get_return() for e in episodes]
        assert min(returns) < THRESHOLD <= max(returns)  # both sides of the threshold are tested
        expected, paid_episodes = 0.0, 0
        for episode in episodes:
            observations = np.asarray(episode.get_observations(), dtype=np.float32)
            latent = int(observations[0, -LATENTS:].argmax())
            assert (observations[:, -LATENTS:].argmax(axis=1) == latent).all()
            if episode.get_return() >= THRESHOLD:
                log_q = hand_log_q(module.smerl_discriminator, observations[1:, :2])  # reached positions
                expected += float((log_q[:, latent] + math.log(LATENTS)).sum())
                paid_episodes += 1
        steps = sum(len(e) for e in episodes)  # before the pipeline adds its artificial step to each
        metrics = MetricsLogger()
        learner._learner_connector(
            rl_module=learner.module, batch={}, episodes=episodes, shared_data={}, metrics=metrics
        )
        assert metrics.peek(("default_policy", C.NUM_COMPLETE_EPISODES)) == len(episodes)
        logged = metrics.peek(("default_policy", C.per_archive_key(C.DIVERSITY_SUM, 1)))
        assert 0 < paid_episodes < len(episodes) and logged == pytest.approx(expected, rel=1e-4, abs=1e-4)
        assert metrics.peek(("default_policy", C.SMERL_NUM_JUDGED)) == steps
    finally:
        algo.stop()


# --- training -----------------------------------------------------------------------------------------------
def test_training_raises_the_discriminators_accuracy_above_chance(ray_session):
    # lr 1e-3 (the discriminator's too, App. D.3: the critic's) and alpha 1, so that a few tiny iterations
    # separate the latents; the discriminator reads only the position (diversity_features), never z.
    algo = smerl_config(alpha=1.0).training(lr=1e-3).build_algo()
    try:
        accuracies = []
        for _ in range(14):
            result = algo.train()
            accuracies.append(result[C.RESULTS_KEY][C.per_archive_key(C.DISCRIMINATOR_ACCURACY, 1)])
        assert np.mean(accuracies[:2]) < 0.45  # about chance (1/3) at first: the policy ignores z
        assert np.mean(accuracies[-3:]) > 0.5, accuracies
        assert algo.config.train_batch_size_per_learner == LATENTS * 200  # M x the per-policy batch
    finally:
        algo.stop()


def test_the_discriminator_and_its_optimizer_survive_a_checkpoint(ray_session, tmp_path):
    import torch
    from ray.rllib.algorithms.algorithm import Algorithm

    def state(algo):
        learner = algo.learner_group._learner
        module = learner.module["default_policy"].unwrapped()
        weights = {k: v.clone() for k, v in module.state_dict().items() if k.startswith(C.MODULE_SMERL_DISCRIMINATOR)}
        return weights, learner.get_optimizer("default_policy", C.SMERL_OPTIMIZER_NAME).state_dict()

    algo = smerl_config().build_algo()
    try:
        initial, _ = state(algo)
        algo.train()
        weights, optimizer = state(algo)
        checkpoint = algo.save_to_path(str(tmp_path / "ckpt"))
    finally:
        algo.stop()
    assert weights and optimizer["state"]  # it exists and it trained
    assert any(not torch.equal(weights[k], initial[k]) for k in weights)
    restored = Algorithm.from_checkpoint(checkpoint)
    try:
        new_weights, new_optimizer = state(restored)
        for key, value in weights.items():
            torch.testing.assert_close(new_weights[key], value, rtol=0, atol=0, msg=key)
        for param_id, entries in optimizer["state"].items():
            for name, value in entries.items():
                torch.testing.assert_close(new_optimizer["state"][param_id][name], value, rtol=0, atol=0)
        # The env runners' modules are inference-only: no discriminator is shipped to them.
        assert restored.env_runner.module.smerl_discriminator is None
    finally:
        restored.stop()


# --- the driver ---------------------------------------------------------------------------------------------
DRIVER = {
    **{k: v for k, v in TINY.items() if k not in ("delta", "rbf_reward_form")},
    "method": "smerl",
    "smerl_latents": 2,
    "smerl_return_threshold": THRESHOLD,
}


def test_population_driver_writes_one_archive_per_latent_and_resumes_after_a_kill(tmp_path, ray_session, monkeypatch):
    run_dir = str(tmp_path / "run")
    stop = {"num_env_steps_sampled_lifetime": 200}
    result = train_population(DRIVER, 2, run_dir, stop, archive_episodes=3, progress_output=False)
    records = result.manifest[M.POLICIES]
    assert [r[M.STATUS] for r in records] == [M.STATUS_FINISHED] * 2
    assert records[0][M.CHECKPOINT_PATH] == records[1][M.CHECKPOINT_PATH]  # one joint trial
    assert records[0][M.STOP] == {"num_env_steps_sampled_lifetime": 400}  # M x the per-policy budget
    for k, record in enumerate(records, start=1):
        archive = read_archive(os.path.join(run_dir, record[M.ARCHIVE_PATH]))
        assert archive.metadata.policy_index == k and archive.metadata.env_id == "Navigation2D"
        observations = np.stack(archive.table.column("observation").to_pylist())
        # Every state of archive k was played with latent k - 1, and its features are the position only.
        assert (observations[:, -2:].argmax(axis=1) == k - 1).all() and archive.features.shape[1] == 2
    checksums = [r[M.ARCHIVE_CHECKSUM] for r in records]
    table = progress.population_table(result.manifest)
    assert "method: SMERL" in table and "verdict" not in table  # no delta to judge the latents by
    # `evaluate` rolls each policy out with its own latent fixed (the rollouts run in this process).
    from rllib_sipo.evaluation.rollouts import evaluate_population

    played, reset = [], LatentEnv.reset

    def recording_reset(self, **kwargs):
        out = reset(self, **kwargs)
        played.append(self.latent)
        return out

    monkeypatch.setattr(LatentEnv, "reset", recording_reset)
    evaluation = evaluate_population(run_dir, episodes=6, policies=[2])
    assert evaluation.policies == [2] and len(played) >= 6 and set(played) == {1}  # by chance: 2^-6
    monkeypatch.undo()

    # A kill after policy 1's archive: policy 2 trained (the joint trial) but its archive not recorded.
    manifest_path = os.path.join(run_dir, "population.json")
    data = json.load(open(manifest_path))
    second = data[M.POLICIES][1]
    os.remove(os.path.join(run_dir, second[M.ARCHIVE_PATH]))
    for key in (M.ARCHIVE_PATH, M.ARCHIVE_CHECKSUM):
        second.pop(key, None)
    second[M.STATUS] = M.STATUS_TRAINED
    json.dump(data, open(manifest_path, "w"))
    again = train_population(DRIVER, 2, run_dir, stop, archive_episodes=3, progress_output=False)
    records = again.manifest[M.POLICIES]
    assert [r[M.STATUS] for r in records] == [M.STATUS_FINISHED] * 2
    assert records[0][M.ARCHIVE_CHECKSUM] == checksums[0]  # policy 1 untouched
    archive = read_archive(os.path.join(run_dir, records[1][M.ARCHIVE_PATH]))
    observations = np.stack(archive.table.column("observation").to_pylist())
    assert (observations[:, -2:].argmax(axis=1) == 1).all()  # collected again with latent 1


@pytest.mark.slow
def test_the_cli_resumes_a_smerl_run_killed_mid_training(tmp_path):
    """A real SIGKILL of ``rllib-sipo train file`` during the joint trial, then the same command again."""
    import glob
    import subprocess

    from tests.test_cli import REPO, TIMEOUT_S, cli_command, kill_when, load_manifest, write_experiment

    config = {k: v for k, v in DRIVER.items() if k != "env"}
    path = write_experiment(tmp_path, name="smerl", stop=1000, num_policies=2, checkpoint_frequency=1, config=config)
    run_dir = str(tmp_path / "out" / "smerl")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")

    def has_checkpoints():
        return bool(glob.glob(os.path.join(run_dir, M.policy_dir(1), "SIPO_*", "checkpoint_000001")))

    assert kill_when(command, has_checkpoints, log_path=str(tmp_path / "first.log")), "the run ended before the kill"
    assert load_manifest(run_dir)[M.POLICIES][0][M.STATUS] == M.STATUS_RUNNING
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    records = load_manifest(run_dir)[M.POLICIES]
    assert [r[M.STATUS] for r in records] == [M.STATUS_FINISHED] * 2
    events = [e[M.EVENT_NAME] for e in records[0][M.EVENTS]]
    assert events[1] in (M.EVENT_RESUMED, M.EVENT_RESTARTED) and records[0][M.ATTEMPTS] == 2, events
    assert records[0][M.ENV_STEPS] >= 1000  # policy 1's share of the joint trial's 2 x 1000 steps
    for k, record in enumerate(records, start=1):
        archive = read_archive(os.path.join(run_dir, record[M.ARCHIVE_PATH]))
        observations = np.stack(archive.table.column("observation").to_pylist())
        assert (observations[:, -2:].argmax(axis=1) == k - 1).all()


@pytest.mark.slow
def test_every_latent_reaches_a_landmark_with_the_papers_alpha_and_threshold(ray_session, tmp_path):
    """App. D.3's SMERL (alpha 0.1, threshold 0.9 x the landmark's reward) on the tiny navigation task: after
    training, each latent's own rollouts (z fixed, as its archive) end on a landmark in most episodes."""
    from rllib_sipo.algorithm.collect import collect_archive

    algo = smerl_config(intrinsic_reward_at="episode_end").training(lr=1e-3).build_algo()
    try:
        for _ in range(45):  # measured: every latent >= 0.9 at iterations 40 and 45 (seed 7)
            algo.train()
        for k in range(1, LATENTS + 1):
            path = str(tmp_path / f"archive_{k}.parquet")
            collect_archive(algo, path, num_episodes=20, policy_index=k, member=k, explore=True)
            table = read_archive(path).table
            last = np.asarray(table.column("is_last").to_pylist())
            returns = np.asarray(table.column("episode_return").to_pylist())[last]
            observations = np.stack(table.column("observation").to_pylist())
            assert (observations[:, -LATENTS:].argmax(axis=1) == k - 1).all()
            assert np.mean(returns >= THRESHOLD) >= 0.75, (k, returns)
    finally:
        algo.stop()


def test_the_progress_line_says_the_trial_trains_every_latent(capsys):
    line = progress.PopulationProgress(1, 3, {"num_env_steps_sampled_lifetime": 600}, latents=3)
    line.on_trial_start(0, [], None)
    assert "[policy 1/3] training all 3 policies as the latents of one (SMERL)" in capsys.readouterr().out


def test_a_population_size_other_than_the_latents_is_refused(tmp_path):
    from rllib_sipo.population.experiment import ExperimentSpecError

    with pytest.raises(ExperimentSpecError, match=r"smerl_latents=2 trains 2 policies jointly, but num_policies=3"):
        train_population(DRIVER, 3, str(tmp_path / "run"), {"num_env_steps_sampled_lifetime": 200})
    assert not (tmp_path / "run").exists()


def test_restarts_are_refused_for_smerl(tmp_path):
    from rllib_sipo.population.experiment import ExperimentSpecError

    with pytest.raises(ExperimentSpecError, match=r"SMERL \(smerl_latents\) train all the population's policies"):
        train_population(
            DRIVER, 2, str(tmp_path / "run"), {"num_env_steps_sampled_lifetime": 200}, restart_infeasible=2
        )
