"""delta='auto' / alpha='auto' estimators (rllib_sipo.diversity.calibration) against hand-computed values.

Seen failing: with the leave-one-out using the whole archive (not excluding the episode) the hand
values below are off by > 0.3; with the threshold multiplied instead of divided for the paper form,
test_paper_form_threshold fails; with the return range taken from 0 instead of the first iteration,
test_alpha_from_balance fails.
"""

import math

import numpy as np
import pytest
import torch

from rllib_sipo.diversity.calibration import (
    ORIENTATION_NEGATIVE,
    ORIENTATION_POSITIVE,
    RBF_LOG_DELTA_FLOOR,
    alpha_from_balance,
    calibrate,
    displaced_copy,
    lowest_per_step_diversity,
    measure_orientation,
    rbf_leave_one_out,
    task_return_range,
    threshold_from_level,
    train_critic,
    wd_split_half,
)

# Three 1-D episodes; sigma2 = 0.5 makes the kernel exp(-(s - x)^2).
EPISODES = [np.array([[0.0]]), np.array([[1.0]]), np.array([[0.0], [2.0]])]
E = math.exp


def _hand_log_novelty():
    a = -math.log((E(-1) + 1 + E(-4)) / 3 + 1e-8)  # [0] against {1, 0, 2}
    b = -math.log((E(-1) + E(-1) + E(-4 + 3)) / 3 + 1e-8)  # [1] against {0, 0, 2}: all at distance 1
    c0 = -math.log((1 + E(-1)) / 2 + 1e-8)  # 0 against {0, 1}
    c2 = -math.log((E(-4) + E(-1)) / 2 + 1e-8)  # 2 against {0, 1}
    return a, b, c0, c2


def test_rbf_leave_one_out_log_form_matches_hand_values():
    a, b, c0, c2 = _hand_log_novelty()
    spread = rbf_leave_one_out(EPISODES, sigma2=0.5, form="log", aggregate="mean")
    np.testing.assert_allclose(spread.values, [a, b, (c0 + c2) / 2], rtol=1e-9)
    summed = rbf_leave_one_out(EPISODES, sigma2=0.5, form="log", aggregate="sum")
    np.testing.assert_allclose(summed.values, [a, b, c0 + c2], rtol=1e-9)
    result = calibrate(spread, orientation=ORIENTATION_POSITIVE, c1=1.3)
    assert result.delta == pytest.approx(1.3 * (a + b + (c0 + c2) / 2) / 3, rel=1e-9)
    assert result.delta == pytest.approx(1.2065, abs=1e-3)


def test_log_form_floor_of_two_kernel_widths():
    """End states that all sit on one spot have a tiny self-spread; 1.3 x it would be met a fraction of a
    kernel width away. The floor is -log K two widths from the archive: exp(-(2 sigma)^2 / (2 sigma^2))."""
    sigma2 = 0.09
    archive = [np.array([[0.5 + 0.001 * k]]) for k in range(6)]  # one landmark, end states 0.001 apart
    spread = rbf_leave_one_out(archive, sigma2=sigma2, form="log", aggregate="mean")
    assert 1.3 * spread.mean < 1e-3
    result = calibrate(spread, orientation=ORIENTATION_POSITIVE, floor=RBF_LOG_DELTA_FLOOR)
    assert result.delta == RBF_LOG_DELTA_FLOOR == 2.0 and "two RBF kernel widths" in result.describe()
    two_widths = np.array([[0.5 + 2 * math.sqrt(sigma2)]])
    novelty = rbf_leave_one_out([*archive, two_widths], sigma2=sigma2, form="log", aggregate="mean").values[-1]
    assert novelty == pytest.approx(2.0, abs=0.05)  # a state two widths from the spot: about the floor
    # A self-spread above the floor is kept (the floor only raises), and a given delta is never floored.
    wide = rbf_leave_one_out(EPISODES, sigma2=0.5, form="log", aggregate="mean")
    assert calibrate(wide, orientation=ORIENTATION_POSITIVE, floor=0.1).delta == pytest.approx(1.3 * wide.mean)
    assert calibrate(spread, orientation=ORIENTATION_POSITIVE, floor=2.0, delta=0.5).delta == 0.5
    with pytest.raises(ValueError, match="orientation"):
        calibrate(spread, orientation=ORIENTATION_NEGATIVE, floor=2.0)


def test_displaced_copy_moves_every_state_by_the_distance_along_one_direction():
    rng = np.random.default_rng(3)
    episodes = [rng.standard_normal((n, 4)) for n in (3, 5, 1)]
    moved = displaced_copy(episodes, 0.4, seed=7)
    shifts = np.concatenate([m - e for m, e in zip(moved, episodes)])
    np.testing.assert_allclose(np.linalg.norm(shifts, axis=1), 0.4, rtol=1e-12)
    np.testing.assert_allclose(shifts, np.broadcast_to(shifts[0], shifts.shape), atol=1e-12)  # one direction
    again = displaced_copy(episodes, 0.4, seed=7)
    assert all(np.array_equal(a, b) for a, b in zip(moved, again))
    with pytest.raises(ValueError, match="distance"):
        displaced_copy(episodes, 0.0)


def test_rbf_leave_one_out_paper_form_and_threshold():
    spread = rbf_leave_one_out(EPISODES, sigma2=0.5, form="paper", aggregate="mean", horizon=2.0)
    expected = np.array([-(E(-1) + 1 + E(-4)) / 3, -E(-1), -((1 + E(-1)) / 2 + (E(-4) + E(-1)) / 2) / 2]) / 2.0
    np.testing.assert_allclose(spread.values, expected, rtol=1e-9)
    result = calibrate(spread, orientation=measure_orientation("rbf", "paper"), c1=1.3)
    assert result.delta == pytest.approx(expected.mean() / 1.3, rel=1e-9)
    assert expected.mean() < result.delta < 0  # less similar than the archive's own episodes


def test_paper_form_threshold():
    assert threshold_from_level(-0.5, ORIENTATION_NEGATIVE, 1.25) == pytest.approx(-0.4)
    assert threshold_from_level(2.0, ORIENTATION_POSITIVE, 1.25) == pytest.approx(2.5)


def test_self_spread_ignores_other_archives_and_a_distinct_archive_lies_far_above_it():
    """The level comes from one archive's own episodes, so two archives that already differ do not
    raise it; the D of the other archive's episodes against this one lies far above the threshold."""
    rng = np.random.default_rng(0)
    route_a = [rng.normal(0.0, 0.05, size=(10, 2)) for _ in range(6)]
    route_b = [rng.normal(1.0, 0.05, size=(10, 2)) + [0.0, -2.0] for _ in range(6)]
    spread = rbf_leave_one_out(route_a, sigma2=0.04, form="log", aggregate="mean")
    delta = calibrate(spread, orientation=ORIENTATION_POSITIVE).delta
    import torch

    from rllib_sipo.diversity.rbf import rbf_intrinsic_reward

    d_b = float(
        rbf_intrinsic_reward(
            torch.from_numpy(np.concatenate(route_b)),
            torch.from_numpy(np.concatenate(route_a)),
            sigma2=0.04,
            form="log",
        ).mean()
    )
    assert spread.mean < delta < d_b
    assert d_b > 5 * delta


def test_wd_split_half_is_zero_on_identical_episodes_and_positive_on_two_clusters():
    same = [np.array([[0.1, 0.2], [0.3, -0.4]])] * 6
    flat = wd_split_half(same, form="paper", aggregate="mean", steps=50)
    np.testing.assert_allclose(flat.values, 0.0, atol=1e-12)
    # Episodes of one cluster: a small level; a critic trained the same way between that cluster and a
    # distinct one finds a gap far above it.
    rng = np.random.default_rng(1)
    cluster = [rng.normal(0.0, 0.05, size=(8, 2)) for _ in range(8)]
    spread = wd_split_half(cluster, form="paper", aggregate="mean", steps=300, lr=1e-3, seed=3)
    assert np.isfinite(spread.values).all()
    again = wd_split_half(cluster, form="paper", aggregate="mean", steps=300, lr=1e-3, seed=3)
    np.testing.assert_array_equal(spread.values, again.values)  # seeded: the same numbers every time
    other = torch.from_numpy(rng.normal(1.0, 0.05, size=(64, 2)))
    critic = train_critic(
        other, torch.from_numpy(np.concatenate(cluster)), steps=300, lr=1e-3, clip=0.01, hidden=(64, 64),
        batch_size=64, generator=torch.Generator().manual_seed(0), seed=0,
    )  # fmt: skip
    with torch.no_grad():
        gap = float(critic(other).mean() - critic(torch.from_numpy(np.concatenate(cluster))).mean())
    assert gap > 20 * abs(spread.mean)
    # TD form: each episode's D telescopes to f(last) - f(first): one value per half's critic.
    td = wd_split_half(same, form="td", aggregate="sum", steps=20)
    assert len(np.unique(np.round(td.values, 12))) <= 2


def test_alpha_from_balance():
    assert task_return_range([0.1, 0.5, 0.9, 0.7]) == pytest.approx(0.8)
    assert task_return_range([-500.0, -200.0, -90.0]) == pytest.approx(410.0)
    # Solved from the first iteration (Navigation2D's success reward): no rise, the paper's literal max J.
    assert task_return_range([1.0, 1.0, 0.98]) == pytest.approx(1.0)
    assert alpha_from_balance(0.8, 2.0, 1.0, c2=0.9) == pytest.approx(0.8 / 1.8)
    assert alpha_from_balance(0.8, -0.5, 10.0, c2=0.8) == pytest.approx(0.2)
    # With the same-strategy level: the gap to delta, on either side of zero (log form D >= 0, paper form D <= 0).
    assert alpha_from_balance(0.8, 2.0, 1.0, c2=0.9, level=1.5) == pytest.approx(0.8 / (0.9 * 0.5))
    assert alpha_from_balance(1.08, -10.6, 1.0, c2=0.9, level=-13.8) == pytest.approx(1.08 / (0.9 * 3.2))
    spread = rbf_leave_one_out(EPISODES, sigma2=0.5, form="log", aggregate="mean")
    result = calibrate(spread, orientation=1, task_returns=[0.1, 0.9], multiplier_max=2.0, c2=0.9)
    # auto balances the gain from the same-strategy level to the threshold, not |delta| (App. B.6 literal).
    assert result.alpha == pytest.approx(0.8 / (0.9 * 2.0 * (result.delta - spread.mean)))
    assert "delta=" in result.describe() and "alpha=" in result.describe()


def test_the_excess_balance_is_measured_from_the_forms_lowest_per_step_d():
    # Paper RBF: r = -mean K >= -1 (a state on every archived state); log RBF: -log mean K >= 0; WD: unbounded.
    assert lowest_per_step_diversity("rbf", "paper") == -1.0
    assert lowest_per_step_diversity("rbf", "log") == 0.0
    assert lowest_per_step_diversity("wd") is None
    spread = rbf_leave_one_out(EPISODES, sigma2=0.5, form="paper", aggregate="mean")
    result = calibrate(
        spread,
        orientation=ORIENTATION_NEGATIVE,
        task_returns=[20.0, 480.0],
        multiplier_max=1.0,
        c2=2.0,
        steps_per_episode=460.0,
        balance_level=-1.0,
    )
    # CartPole seed 1's numbers by hand: delta -0.504 from the level -0.655 gave alpha 3.42 (gap 0.151); from
    # -1 the gap is 1 + delta, and the cost per step at multiplier_max is at most half the task's reward per step.
    assert result.delta == pytest.approx(spread.mean / 1.3)
    assert result.alpha == pytest.approx(460.0 / (2.0 * 1.0 * (result.delta + 1.0) * 460.0))
    assert result.balance_level == -1.0 and "lowest per-step D -1" in result.describe()
    assert result.alpha * 1.0 * (result.delta + 1.0) == pytest.approx(0.5)  # per step, task reward 1 per step


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: rbf_leave_one_out([np.zeros((3, 1))], sigma2=1.0, form="log", aggregate="mean"), "at least 2"),
        (lambda: rbf_leave_one_out(EPISODES, sigma2=1.0, form="log", aggregate="median"), "diversity_aggregate"),
        (lambda: threshold_from_level(0.0, ORIENTATION_POSITIVE), "<= 0"),
        (lambda: threshold_from_level(0.2, ORIENTATION_NEGATIVE), ">= 0"),
        (lambda: threshold_from_level(1.0, ORIENTATION_POSITIVE, c1=0.9), "c1=0.9"),
        (lambda: task_return_range([0.0, -0.5]), "never rose"),
        (lambda: alpha_from_balance(1.0, 0.0, 1.0), "delta"),
        (lambda: alpha_from_balance(1.0, 2.0, 1.0, level=1.99), "same-strategy level"),
    ],
)
def test_bad_input_names_the_value_and_the_fix(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_alpha_under_excess_balances_the_per_step_gap_over_an_average_episode():
    """Under "excess" every step pays the per-step gap, so one episode's intrinsic gain is T x gap: alpha is
    T times smaller than for an aggregate whose episode return is D itself (CartPole: 6.6 against 3226)."""
    per_episode = alpha_from_balance(478.7, -0.5496, 1.0, c2=0.9, level=-0.7144)
    assert per_episode == pytest.approx(478.7 / (0.9 * 0.1648), rel=1e-3)
    per_step = alpha_from_balance(478.7, -0.5496, 1.0, c2=0.9, level=-0.7144, steps_per_episode=487.5)
    assert per_step == pytest.approx(per_episode / 487.5)
