"""DvD (Parker-Holder et al. 2020; App. D.3): the math, the reward source, the bandit and the settings' refusals.

* ``log det K`` and the substitution reward against brute-force numpy loops (the kernel built entry by
  entry, the determinant by Leibniz's permutation sum), on constructed populations: identical members
  give the jittered minimum ``log(M + eps) + (M - 1) log eps``, far-apart members ``K = I``, ``log det 0``.
* The embedding: one-hot actions, padding and truncation to the horizon, continuous action vectors.
* The source on hand-built episode chunks: each ended episode's reward is the brute-force one, an episode
  split over two batches is embedded from both chunks, one whose start was not seen is paid 0.
* The bandit: posterior counts, the warm-up's random arms, the posterior's arm, its state round trip.
* The settings: each refusal names the value, the rule and the fix.

How these tests were seen to fail: with the kernel's ``2 sigma^2`` written ``sigma^2`` the brute-force
comparison breaks; with the source pairing episodes with the wrong member row (``k`` of the module
order instead of the present members' order) the member-absent case breaks; with ``observe`` comparing
against the returns including the current one, no iteration ever improves and the feedback test fails.
"""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

from rllib_sipo.algorithm.reward_sources import REWARD_SOURCES, DvDSource, SourceInput, takes_dual_step
from rllib_sipo.algorithm.settings import SIPOSettingsError, check_settings
from rllib_sipo.baselines import METHODS, MethodError, method_config, method_of
from rllib_sipo.diversity.dvd import (
    DVD_JITTER,
    ThompsonBandit,
    log_det_kernel,
    rbf_kernel_matrix,
    step_rows,
    substitution_rewards,
    trajectory_embedding,
)


# --- brute force -----------------------------------------------------------------------------------
def brute_kernel(x, sigma2):
    m = len(x)
    k = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            squared = sum((x[i][d] - x[j][d]) ** 2 for d in range(len(x[i])))
            k[i, j] = math.exp(-squared / (2 * sigma2))
    return k


def brute_det(a):
    """Leibniz: sum over permutations of sign * prod a[i, p(i)]."""
    n = len(a)
    total = 0.0
    for perm in itertools.permutations(range(n)):
        inversions = sum(1 for i in range(n) for j in range(i + 1, n) if perm[i] > perm[j])
        term = (-1.0) ** inversions
        for i in range(n):
            term *= a[i][perm[i]]
        total += term
    return total


def brute_log_det(x, sigma2, jitter=DVD_JITTER):
    k = brute_kernel(x, sigma2)
    for i in range(len(k)):
        k[i, i] += jitter
    return math.log(brute_det(k))


def test_log_det_matches_brute_force_and_spans_identical_to_far_members():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4, 6))
    sigma2 = 6.0
    np.testing.assert_allclose(rbf_kernel_matrix(x, sigma2), brute_kernel(x, sigma2), rtol=1e-12)
    assert log_det_kernel(x, sigma2) == pytest.approx(brute_log_det(x, sigma2), rel=1e-9)
    # Identical members: K is all ones (singular), and the jitter gives log(M + eps) + (M - 1) log eps.
    same = np.tile(x[:1], (4, 1))
    minimum = math.log(4 + DVD_JITTER) + 3 * math.log(DVD_JITTER)
    assert log_det_kernel(same, sigma2) == pytest.approx(minimum, rel=1e-6)
    pair = np.tile(x[:1], (2, 1))  # (Leibniz's sum cancels to round-off beyond two identical rows)
    assert log_det_kernel(pair, sigma2) == pytest.approx(brute_log_det(pair, sigma2), rel=1e-6)
    # Far-apart members: K = I, the maximum log det (M log(1 + eps) ~ 0).
    far = np.eye(4) * 1e3
    assert log_det_kernel(far, sigma2) == pytest.approx(4 * math.log(1 + DVD_JITTER), abs=1e-12)
    for _ in range(20):  # any population lies between the two
        population = rng.normal(size=(4, 6))
        assert minimum < log_det_kernel(population, sigma2) < 4 * math.log(1 + DVD_JITTER) + 1e-12


def test_substitution_rewards_match_brute_force():
    rng = np.random.default_rng(1)
    members = rng.normal(size=(3, 5))
    episodes = rng.normal(size=(7, 5))
    owners = [0, 0, 1, 2, 2, 2, 1]
    rewards = substitution_rewards(members, episodes, owners, sigma2=2.5)
    base = brute_log_det(members.tolist(), 2.5)
    for e, k in enumerate(owners):
        swapped = members.tolist()
        swapped[k] = episodes[e].tolist()
        assert rewards[e] == pytest.approx(brute_log_det(swapped, 2.5) - base, rel=1e-8, abs=1e-10)
    # An episode that makes its member a copy of another member is paid the most negative reward.
    assert substitution_rewards(members, members[1:2], [0], sigma2=2.5)[0] < -10


def test_embedding_is_one_hot_actions_padded_and_truncated_to_the_horizon():
    rows = step_rows(np.array([1, 0, 2]), gym.spaces.Discrete(3))
    np.testing.assert_array_equal(rows, [[0, 1, 0], [1, 0, 0], [0, 0, 1]])
    padded = trajectory_embedding(rows, horizon=5)
    np.testing.assert_array_equal(padded, [0, 1, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(trajectory_embedding(rows, horizon=2), [0, 1, 0, 1, 0, 0])
    box = step_rows(np.array([[0.5, -1.0], [0.25, 0.0]]), gym.spaces.Box(-1, 1, (2,)))
    np.testing.assert_array_equal(trajectory_embedding(box, 3), [0.5, -1.0, 0.25, 0.0, 0.0, 0.0])
    multi = step_rows(np.array([[1, 0]]), gym.spaces.MultiDiscrete([2, 3]))
    np.testing.assert_array_equal(multi, [[0, 1, 1, 0, 0]])
    with pytest.raises(ValueError, match="dvd_embedding='states'"):
        step_rows(np.zeros((1, 2)), gym.spaces.Tuple([gym.spaces.Discrete(2)]))


# --- the source on hand-built chunks -------------------------------------------------------------------
class Chunk:
    """The SingleAgentEpisode surface DvDSource reads, with the connector's artificial extra step."""

    def __init__(self, id_, actions, t_started=0, agent_id="agent"):
        self.id_, self.agent_id, self.t_started = id_, agent_id, t_started
        self.actions = np.asarray(actions)

    def __len__(self):
        return len(self.actions) + 1

    def get_actions(self, indices):
        return self.actions[indices]


SPACE = gym.spaces.Discrete(2)


def source_input(module_id, chunks, ended):
    """Episode-end scoring: only the last step of each ended chunk is scored (the connector's rows)."""
    scored = np.concatenate([np.eye(len(c) - 1)[-1].astype(bool) & e for c, e in zip(chunks, ended)])
    return SourceInput(module_id, SimpleNamespace(action_space=SPACE), chunks, scored)


def embedding(actions, horizon):
    return trajectory_embedding(step_rows(np.asarray(actions), SPACE), horizon)


def test_each_episode_is_paid_its_log_det_change_and_split_episodes_are_joined():
    horizon = 4
    source = DvDSource(horizon=horizon, embedding="actions", sigma2=None)
    member_1 = [Chunk("a", [0, 0, 0, 0]), Chunk("b", [0, 1, 0]), Chunk("c", [1, 1])]
    member_2 = [Chunk("d", [1, 1, 1, 1]), Chunk("e", [1, 0]), Chunk("f", [0, 1], t_started=5)]
    member_3 = [Chunk("g", [0, 1, 1])]
    batches = {
        "member_1": source_input("member_1", member_1, [True, True, False]),  # c goes on in the next batch
        "member_2": source_input("member_2", member_2, [True, True, True]),  # f began before: not embedded
        "member_3": source_input("member_3", member_3, [True]),
    }
    source.prepare_batch(batches)
    embedded = {
        "member_1": [embedding([0, 0, 0, 0], horizon), embedding([0, 1, 0], horizon)],
        "member_2": [embedding([1, 1, 1, 1], horizon), embedding([1, 0], horizon)],
        "member_3": [embedding([0, 1, 1], horizon)],
    }
    means = np.stack([np.mean(v, axis=0) for v in embedded.values()])
    sigma2 = float(means.shape[1])  # App. D.3: the embedding's length (4 steps x 2 actions)
    assert sigma2 == 8
    base = brute_log_det(means.tolist(), sigma2)
    assert source._log_det == pytest.approx(base, rel=1e-9)

    def expected(k, phi):
        swapped = means.tolist()
        swapped[k] = phi.tolist()
        return brute_log_det(swapped, sigma2) - base

    got = {mid: source.scored_rewards(batch).numpy()[:, 0] for mid, batch in batches.items()}
    np.testing.assert_allclose(got["member_1"], [expected(0, e) for e in embedded["member_1"]], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(
        got["member_2"], [*(expected(1, e) for e in embedded["member_2"]), 0.0], rtol=1e-5, atol=1e-6
    )
    np.testing.assert_allclose(got["member_3"], [expected(2, embedded["member_3"][0])], rtol=1e-5, atol=1e-6)

    # Next batch: c's second chunk ends it; its embedding joins both chunks (truncated to 4 steps). Member 3
    # (first in the batch) has no ended episode, so the population is members 1 and 2, in that order.
    later = {
        "member_3": source_input("member_3", [Chunk("i", [0])], [False]),
        "member_1": source_input("member_1", [Chunk("c", [0, 1, 1], t_started=2)], [True]),
        "member_2": source_input("member_2", [Chunk("h", [1, 1, 1])], [True]),
    }
    source.prepare_batch(later)
    c = embedding([1, 1, 0, 1], horizon)
    h = embedding([1, 1, 1], horizon)
    pair = np.stack([c, h])
    assert source._log_det == pytest.approx(brute_log_det(pair.tolist(), sigma2), rel=1e-9)
    assert source.scored_rewards(later["member_1"]).numpy()[0, 0] == pytest.approx(0.0, abs=1e-6)  # phi_e = Phi_k
    assert source.scored_rewards(later["member_2"]).numpy()[0, 0] == pytest.approx(0.0, abs=1e-6)
    assert source.scored_rewards(later["member_3"]) is None


def test_the_states_embedding_uses_each_chunks_reached_states():
    import torch

    source = DvDSource(horizon=3, embedding="states", sigma2=2.0)
    assert source.scores_states  # the connector then hands over the normalized features
    # Chunks of 2 and 1 real steps: rows s_0..s_T per chunk laid end to end (3 + 2 rows).
    chunks = [Chunk("a", [0, 0]), Chunk("b", [1])]
    states = torch.tensor([[9.0, 9.0], [1.0, 2.0], [3.0, 4.0], [9.0, 9.0], [5.0, 6.0]])
    scored = np.array([False, True, True])
    other = [Chunk("c", [0])]
    other_states = torch.tensor([[9.0, 9.0], [0.0, 0.0]])
    batches = {
        "member_1": SourceInput("member_1", SimpleNamespace(), chunks, scored, states=states),
        "member_2": SourceInput("member_2", SimpleNamespace(), other, np.array([True]), states=other_states),
    }
    source.prepare_batch(batches)
    a, b = np.array([1.0, 2.0, 3.0, 4.0, 0, 0]), np.array([5.0, 6.0, 0, 0, 0, 0])  # s_0 never, zero padding
    members = np.stack([(a + b) / 2, np.zeros(6)])
    assert source._log_det == pytest.approx(brute_log_det(members.tolist(), 2.0), rel=1e-9)
    expected = substitution_rewards(members, np.stack([a, b]), [0, 0], sigma2=2.0)
    np.testing.assert_allclose(source.scored_rewards(batches["member_1"]).numpy()[:, 0], expected, rtol=1e-5)


def test_a_population_of_one_present_member_is_paid_nothing():
    source = DvDSource(horizon=3, embedding="actions", sigma2=None)
    batches = {"member_1": source_input("member_1", [Chunk("a", [0, 1])], [True])}
    source.prepare_batch(batches)
    assert source.scored_rewards(batches["member_1"]).numpy().tolist() == [[0.0]] and math.isnan(source._log_det)


def test_dvd_is_registered_and_takes_no_dual_step():
    assert REWARD_SOURCES["dvd"] is DvDSource
    assert not takes_dual_step(SimpleNamespace(diversity_measure="dvd", constraint_mode="lagrangian"))


# --- the bandit ----------------------------------------------------------------------------------------
def test_bandit_feedback_posteriors_and_arm_choice():
    bandit = ThompsonBandit(arms=(0.0, 0.5), lookback=2, window=50, seed=0)
    bandit.arm = 1
    assert bandit.observe(1.0) is None and bandit.observe(2.0) is None  # fewer than `lookback` returns before
    assert bandit.observe(3.0) == 1.0  # beats max(1, 2)
    assert bandit.observe(2.5) == 0.0  # does not beat max(2, 3)
    bandit.arm = 0
    assert bandit.observe(float("nan")) is None and bandit.returns == [1.0, 2.0, 3.0, 2.5]
    assert bandit.observe(2.0) == 0.0
    assert bandit.posteriors() == [(1.0, 2.0), (2.0, 2.0)]  # arm 0: 0 of 1; arm 1: 1 of 2
    # The posterior's arm: arm 1 always improved, arm 0 never.
    bandit.history = [(1, 1.0)] * 30 + [(0, 0.0)] * 30
    choices = [bandit.choose() for _ in range(200)]
    assert choices.count(1) > 190 and bandit.weight == 0.5
    # The window forgets old feedback: only the last 10 count.
    short = ThompsonBandit(window=10, history=[(0, 1.0)] * 30 + [(1, 1.0)] * 10)
    assert short.posteriors() == [(1.0, 1.0), (11.0, 1.0)]
    # Warm-up: fewer than `lookback` returns, the arm is drawn uniformly.
    fresh = ThompsonBandit(arms=(0.0, 0.5), lookback=5, seed=1)
    warm = [fresh.choose() for _ in range(400)]
    assert 150 < warm.count(0) < 250


def test_bandit_state_round_trip_continues_the_same_choices():
    bandit = ThompsonBandit(lookback=1, seed=3)
    for value in (0.1, 0.3, 0.2, 0.5):
        bandit.choose()
        bandit.observe(value)
    copy = ThompsonBandit(seed=99)
    copy.set_state(bandit.get_state())
    assert [copy.choose() for _ in range(20)] == [bandit.choose() for _ in range(20)]
    assert copy.posteriors() == bandit.posteriors()


# --- settings and the method ----------------------------------------------------------------------------
DVD = method_config("dvd", {"pbt_members": 3})


def test_the_method_is_app_d3s_dvd():
    assert DVD["diversity_measure"] == "dvd" and DVD["dvd_embedding"] == "actions"
    assert DVD["dvd_arms"] == [0.0, 0.5] and DVD["intrinsic_reward_at"] == "episode_end"
    check_settings(DVD)
    assert method_of(DVD) == "dvd" and method_of({**DVD, "pbt_members": 3}) == "dvd"
    assert "dvd" in METHODS
    with pytest.raises(MethodError, match="method='dvd' needs pbt_members"):
        method_config("dvd", {})
    with pytest.raises(MethodError, match="method='dvd' is DvD by diversity_measure='dvd'"):
        method_config("dvd", {"pbt_members": 3, "diversity_measure": "rbf"})


@pytest.mark.parametrize(
    "overrides, words",
    [
        ({"delta": 1.0}, "delta=1.0 would be ignored"),
        ({"multiplier_lr": 0.5}, "multiplier_lr=0.5 would be ignored"),
        ({"multiplier_init": 0.2, "multiplier_max": 1.0}, "multiplier_init=0.2 would be ignored"),
        ({"hold_multipliers": True}, "hold_multipliers=True would be ignored"),
        ({"pbt_members": 0}, "pbt_members=0 trains one policy"),
        ({"intrinsic_reward_at": "every_step"}, "intrinsic_reward_at='every_step'"),
        ({"constraint_mode": "filter"}, "drop constraint_mode"),
        ({"diversity_aggregate": "excess"}, "DIPG and DvD have no threshold"),
        ({"dvd_arms": []}, "non-empty list of diversity weights"),
        ({"dvd_arms": [0.5, -1]}, "non-empty list of diversity weights"),
        ({"dvd_horizon": 0}, "int >= 1"),
        ({"dvd_embedding": "pixels"}, "one of ['actions', 'states']"),
        ({"dvd_embedding": "states", "feature_normalization": "minmax"}, "feature_bounds"),  # normalized like PBT
    ],
)
def test_settings_dvd_would_ignore_or_cannot_honour_are_refused(overrides, words):
    with pytest.raises(SIPOSettingsError) as error:
        check_settings({**DVD, **overrides})
    message = str(error.value)
    assert words in message and "is invalid" in message and "Fix:" in message, message


@pytest.mark.parametrize("setting, value", [("dvd_horizon", 10), ("dvd_sigma2", 2.0), ("dvd_arms", [0.5])])
def test_dvd_settings_are_refused_without_dvd(setting, value):
    with pytest.raises(SIPOSettingsError, match=rf"{setting}=.*only acts with diversity_measure='dvd'"):
        check_settings({setting: value})


def test_the_states_embedding_with_bounds_and_a_fixed_arm_are_accepted():
    check_settings({**DVD, "dvd_embedding": "states", "feature_normalization": "none", "dvd_arms": [1.0]})
    check_settings({**DVD, "dvd_horizon": 12, "dvd_sigma2": 3.0})


# --- training, checkpoints, the driver ------------------------------------------------------------------
def dvd_grid_config(**overrides):
    """DvD on the 5 x 5 grid world (Discrete(2) actions, 16-step episodes): 3 members, the weight fixed at 1
    (one arm) and a large alpha, so the diversity term dominates within a few iterations."""
    from rllib_sipo.baselines import method_settings
    from tests.tiny import tiny_config

    settings = method_settings("dvd", pbt_members=3, **{"dvd_arms": [1.0], "alpha": 5.0, **overrides})
    return tiny_config(env="GridWorld", env_config={"size": 5}, seed=3, **settings).training(lr=1e-3)


def test_training_spreads_the_members_apart_and_the_bandit_survives_a_checkpoint(ray_session, tmp_path):
    """Measured (seed 3): log det K -9.1, -8.1, -5.5, -4.0, -3.1, -2.9 over the first six iterations; with
    the weight 0 (dvd_arms=[0.0], PPO alone) -9.1, -7.3, -6.1, -5.7, -6.7, -7.7, which fails the rise asked."""
    from rllib_sipo.algorithm import constants as C
    from rllib_sipo.algorithm.joint_population import member_id
    from rllib_sipo.algorithm.sipo import SIPO

    algo = dvd_grid_config().build_algo()
    try:
        log_dets = []
        for _ in range(6):
            result = algo.train()
            sipo = result[C.RESULTS_KEY]
            log_dets.append(sipo[C.DVD_LOG_DET])
            assert sipo[C.DVD_WEIGHT] == 1.0 and sipo[member_id(2)][C.per_archive_key(C.LAMBDA, 1)] == 1.0
            assert set(sipo) >= {member_id(k) for k in (1, 2, 3)}
        # Random initial policies take alike actions (near the identical-members minimum); DvD spreads them.
        assert log_dets[0] < -6 and np.mean(log_dets[-2:]) > log_dets[0] + 4, log_dets
        assert algo.config.num_archives == 1  # one head: the population's diversity
        checkpoint = algo.save_to_path(str(tmp_path / "checkpoint"))
        state = algo._source_driver().get_state()
        assert len(state["returns"]) == 6
    finally:
        algo.stop()
    restored = SIPO.from_checkpoint(checkpoint)
    try:
        assert restored._source_driver().get_state() == state
    finally:
        restored.stop()


#: A DvD population of 2 members on the tiny navigation run (no delta: DvD has no threshold).
TINY_DVD = {"method": "dvd", "pbt_members": 2}


def test_the_driver_trains_a_dvd_population_and_archives_each_member(tmp_path, ray_session):
    from rllib_sipo.archives.format import read_archive
    from rllib_sipo.population import manifest as M
    from rllib_sipo.population import progress
    from rllib_sipo.population.driver import train_population
    from tests.tiny import TINY

    config = {**{k: v for k, v in TINY.items() if k != "delta"}, **TINY_DVD}
    stop = {"num_env_steps_sampled_lifetime": 200}
    result = train_population(config, 2, str(tmp_path / "run"), stop, archive_episodes=3, progress_output=False)
    records = result.manifest[M.POLICIES]
    assert [r[M.MEMBER] for r in records] == ["member_1", "member_2"]
    assert [r[M.STATUS] for r in records] == [M.STATUS_FINISHED] * 2
    assert records[0][M.CHECKPOINT_PATH] == records[1][M.CHECKPOINT_PATH]  # one joint trial
    archives = [read_archive(str(tmp_path / "run" / r[M.ARCHIVE_PATH])) for r in records]
    assert [a.metadata.policy_index for a in archives] == [1, 2]
    # One head per member (the population's diversity), its weight one of DvD's arms.
    assert all(list(r[M.LAMBDA]) == ["1"] and r[M.LAMBDA]["1"] in (0.0, 0.5) for r in records)
    assert result.manifest[M.CONFIG]["diversity_measure"] == "dvd"
    # The summary names the method and gives no threshold verdict (DvD has no delta).
    assert "method: DvD" in progress.population_table(result.manifest)
    assert progress.population_verdict(result.manifest) is None


@pytest.mark.slow
def test_a_killed_dvd_population_resumes_its_trial_and_its_bandit(tmp_path):
    """SIGKILL of the CLI once the joint trial has 2 checkpoints; the rerun restores the trial (not a restart)
    and the bandit: the final checkpoint's bandit saw every iteration's return, before and after the kill."""
    import glob
    import os
    import pickle
    import subprocess

    from rllib_sipo.population import manifest as M
    from tests.test_cli import REPO, TIMEOUT_S, cli_command, kill_when, last_result, load_manifest, write_experiment
    from tests.tiny import TINY_CONFIG

    config = {**{k: v for k, v in TINY_CONFIG.items() if k != "delta"}, **TINY_DVD}
    path = write_experiment(tmp_path, name="dvd", stop=1000, num_policies=2, checkpoint_frequency=1, config=config)
    run_dir = str(tmp_path / "out" / "dvd")
    command = cli_command("train", "file", path, "--storage-path", str(tmp_path / "out"), "--num-cpus", "2")

    def has_checkpoints():
        return bool(glob.glob(os.path.join(run_dir, M.policy_dir(1), "SIPO_*", "checkpoint_000002")))

    assert kill_when(command, has_checkpoints, log_path=str(tmp_path / "first.log")), "the run ended before the kill"
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    records = load_manifest(run_dir)[M.POLICIES]
    assert [r[M.STATUS] for r in records] == [M.STATUS_FINISHED] * 2
    assert all(os.path.isfile(os.path.join(run_dir, r[M.ARCHIVE_PATH])) for r in records)
    final = last_result(os.path.join(run_dir, records[0][M.TRIAL_PATH]))
    iterations = final["training_iteration"]  # 2 x 1000 steps in 2 x 200-step iterations
    assert iterations == 5 and 0 < final["iterations_since_restore"] < iterations
    with open(os.path.join(run_dir, records[0][M.CHECKPOINT_PATH], "algorithm_state.pkl"), "rb") as handle:
        bandit = pickle.load(handle)["sipo_dvd_bandit"]
    assert len(bandit["returns"]) == iterations  # a bandit started afresh would hold only the rerun's


def test_a_multi_agent_population_embeds_every_agents_trajectory(ray_session):
    """CooperativeLandmarks (2 agents, continuous actions): each member plays both agents of its episodes, and
    each agent's trajectory is one sample of its member's behaviour: the population's log det and every
    member's D_1 (its ended trajectories' mean reward) are measured."""
    from rllib_sipo.algorithm import constants as C
    from rllib_sipo.baselines import method_settings
    from tests.tiny import tiny_config

    settings = method_settings("dvd", pbt_members=2, dvd_horizon=20)
    algo = tiny_config(env="CooperativeLandmarks", env_config={"num_landmarks": 3}, **settings).build_algo()
    try:
        sipo = algo.train()[C.RESULTS_KEY]
        assert math.isfinite(sipo[C.DVD_LOG_DET]) and sipo[C.DVD_LOG_DET] < 0
        for member in ("member_1", "member_2"):
            assert math.isfinite(sipo[member][C.per_archive_key(C.DIVERSITY, 1)])
    finally:
        algo.stop()
