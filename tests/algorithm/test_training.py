"""Short real SIPO runs against two real archives: the multipliers move the way the constraint says."""

import math

import pytest
import torch
from ray.rllib.core import DEFAULT_MODULE_ID

from tests.tiny import tiny_config

# With the log-form RBF reward D_j is a positive novelty (tens to hundreds here); the WD paper
# form gives D_j close to 0. A delta far above any reachable D_j violates the constraint,
# one far below satisfies it. The log form's delta must be > 0 (check_settings: D_j >= 0 always
# holds otherwise), so its trivial threshold is a tiny positive one.
UNREACHABLE = 1e6
TRIVIAL = {"rbf": 1e-6, "wd": -1e6}


@pytest.mark.parametrize("variant", ["rbf", "wd", "wd-exact"])
def test_violated_constraint_raises_and_satisfied_one_lowers_the_multipliers(two_archives, variant):
    """``wd-exact``: SIPO-WD with ``wd_estimator="exact"``, whose D_j is the exact W_1 (>= 0)."""
    measure = variant.split("-")[0]
    extra = {"wd_estimator": "exact"} if variant == "wd-exact" else {}
    for delta, direction in ((UNREACHABLE, +1), (TRIVIAL[measure], -1)):
        config = tiny_config(
            **extra,
            diversity_measure=measure,
            delta=delta,
            archives=two_archives,
            multiplier_init=0.5,
            multiplier_lr=0.01 if measure == "rbf" else 1e-7,
            multiplier_max=1.0,
        )
        algo = config.build_algo()
        try:
            lambdas = []
            for _ in range(3):
                result = algo.train()
                sipo = result["sipo"]
                assert sipo["num_archives"] == 2
                lambdas.append([sipo["lambda_1"], sipo["lambda_2"]])
                for j in (1, 2):
                    assert math.isfinite(sipo[f"diversity_{j}"]) and math.isfinite(sipo[f"intrinsic_reward_mean_{j}"])
                    assert sipo[f"D_{j}"] == sipo[f"diversity_{j}"]  # its name before 0.1.0, logged for one release
                    if extra:
                        assert sipo[f"diversity_{j}"] >= -1e-6  # a Wasserstein distance
                    assert sipo[f"constraint_satisfied_{j}"] == (0.0 if direction > 0 else 1.0)
            first, last = lambdas[0], lambdas[-1]
            for j in range(2):
                if direction > 0:
                    assert first[j] > 0.5 and last[j] >= first[j] and last[j] <= 1.0
                else:
                    assert first[j] < 0.5 and last[j] <= first[j] and last[j] >= 0.0
            # The pushed multipliers are the ones the learner's module uses for the advantage.
            module_lambdas = algo.learner_group._learner.module[DEFAULT_MODULE_ID].unwrapped().lambdas
            torch.testing.assert_close(module_lambdas, torch.tensor(last, dtype=module_lambdas.dtype))
            assert result["env_runners"]["num_env_steps_sampled_lifetime"] >= 600
        finally:
            algo.stop()


def test_fixed_lambda_and_warmup_keep_multipliers(two_archives):
    for settings in ({"hold_multipliers": True}, {"multiplier_warmup_iters": 5}):
        algo = tiny_config(delta=UNREACHABLE, archives=two_archives, multiplier_init=0.2, **settings).build_algo()
        try:
            for _ in range(2):
                sipo = algo.train()["sipo"]
                assert sipo["lambda_1"] == pytest.approx(0.2) and sipo["lambda_2"] == pytest.approx(0.2)
                assert sipo["dual_update_skipped"] == 1.0
        finally:
            algo.stop()


def _archive_after_one_iteration(config, path: str, num_episodes: int, *, explore: bool) -> str:
    """Trains ``config`` (no archives) for one iteration and collects its archive 1 at ``path``."""
    from rllib_sipo.algorithm.collect import collect_archive

    first = config.build_algo()
    try:
        first.train()
        collect_archive(first, path, num_episodes=num_episodes, policy_index=1, explore=explore)
    finally:
        first.stop()
    return path


def test_discrete_actions_grid_world(ray_session, tmp_path):
    """SIPO on a discrete action space (the grid world of Sec. 4.2), against an archive of its own."""

    def config(**training):
        return tiny_config(env="GridWorld", env_config={"size": 4}, seed=3, **training)

    path = _archive_after_one_iteration(config(), str(tmp_path / "grid_archive.parquet"), 3, explore=False)
    algo = config(delta=UNREACHABLE, archives=[path], multiplier_init=0.1, multiplier_lr=1e-7).build_algo()
    try:
        sipo = algo.train()["sipo"]
        assert math.isfinite(sipo["diversity_1"]) and sipo["lambda_1"] > 0.1
    finally:
        algo.stop()


@pytest.mark.parametrize("factor", [0.8, 1.0, 1.25])
def test_reported_multiplier_is_the_clipped_dual_step_from_the_reported_diversity(three_archives, factor):
    """For deltas around the measured diversity D_0 (App. B.6 sets delta = 1.2-1.4 x D), every
    iteration reports lambda_j = clip(lambda_j(previous) + lr (delta - D_j), 0, multiplier_max) with the
    D_j it reports, and D_j = the learners' summed episode diversity / their complete episodes.
    A sign flip, a missing clip, or a D_j from another iteration fails; the three deltas between
    them move the multipliers up, down and into both clips."""
    archives = three_archives[:2]
    probe = tiny_config(delta=1.0, archives=archives, hold_multipliers=True).build_algo()
    try:
        d0 = probe.train()["sipo"]["diversity_1"]
    finally:
        probe.stop()
    lr, multiplier_max, delta = 0.01, 1.0, factor * d0
    algo = tiny_config(
        delta=delta, archives=archives, multiplier_init=0.5, multiplier_lr=lr, multiplier_max=multiplier_max
    ).build_algo()
    try:
        previous = [0.5, 0.5]
        for _ in range(3):
            result = algo.train()
            sipo, learner = result["sipo"], result["learners"][DEFAULT_MODULE_ID]
            for j in (1, 2):
                d = sipo[f"diversity_{j}"]
                assert d == pytest.approx(
                    learner[f"sipo_episode_diversity_sum_{j}"] / learner["sipo_num_complete_episodes"], rel=1e-12
                )
                expected = min(max(previous[j - 1] + lr * (delta - d), 0.0), multiplier_max)
                assert sipo[f"lambda_{j}"] == pytest.approx(expected, abs=1e-6)  # float32 in the module
                assert sipo[f"constraint_satisfied_{j}"] == float(d >= delta)
                previous[j - 1] = sipo[f"lambda_{j}"]
            assert sipo["diversity_1"] != sipo["diversity_2"]  # two different archives
    finally:
        algo.stop()


def test_wd_critic_weights_are_clipped_after_every_learner_step(three_archives):
    """Sec. 5.2: the critics' weights stay in [-wd_clip, wd_clip] after each update. With a step
    (lr 0.05) far larger than the clip (1e-3) the update moves them out of it, so the test fails
    without the clip in apply_gradients; the critics did train (their weights changed)."""
    clip = 1e-3
    algo = tiny_config(
        diversity_measure="wd", delta=1.0, archives=three_archives[:2], wd_clip=clip, wd_critic_lr=0.05
    ).build_algo()
    try:
        critics = algo.learner_group._learner.module[DEFAULT_MODULE_ID].unwrapped().wd_critics
        before = [p.detach().clone() for p in critics.parameters()]
        bound = torch.tensor(clip, dtype=before[0].dtype)
        assert all(p.abs().max() <= bound for p in before)  # clipped at build
        algo.train()
        after = list(critics.parameters())
        assert any(not torch.equal(a, b) for a, b in zip(after, before))
        assert max(p.abs().max().item() for p in after) == pytest.approx(clip)
        assert all(p.abs().max() <= bound for p in after)
    finally:
        algo.stop()


def test_episodes_longer_than_a_batch_still_measure_the_constraint(ray_session, tmp_path):
    """Pendulum's episodes are always 200 steps and each iteration samples 150, so no episode ever lies in
    one batch whole. ``D_j`` counts an episode in the batch of its last chunk, with its earlier chunks'
    intrinsic rewards carried over: finite from iteration 2 on, so the multiplier moves (counting only
    single-chunk episodes left ``D_j`` NaN and ``lambda_j`` frozen for good)."""

    def config(**training):
        return tiny_config(env="Pendulum-v1", env_config={}, diversity_features=[0, 1], **training).training(
            train_batch_size_per_learner=150, minibatch_size=75
        )

    path = _archive_after_one_iteration(config(), str(tmp_path / "pendulum_archive.parquet"), 2, explore=True)
    algo = config(delta=UNREACHABLE, archives=[path], multiplier_init=0.1, multiplier_lr=1e-7).build_algo()
    try:
        results = [algo.train() for _ in range(4)]
    finally:
        algo.stop()
    complete = [r["learners"][DEFAULT_MODULE_ID]["sipo_num_complete_episodes"] for r in results]
    assert complete[0] == 0 and sum(complete[1:]) >= 2  # episodes end at env steps 200, 400 (iterations 2, 3)
    measured = [r["sipo"] for r in results if r["learners"][DEFAULT_MODULE_ID]["sipo_num_complete_episodes"] > 0]
    assert all(math.isfinite(s["diversity_1"]) for s in measured)
    assert measured[-1]["lambda_1"] > 0.1  # violated (delta unreachable) -> raised once D_1 was measured
