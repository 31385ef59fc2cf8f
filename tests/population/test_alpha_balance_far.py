"""SIPO-WD's ``alpha: auto``: the balance spans the same-strategy level to a policy parked in the farthest
corner of the feature box (rllib_sipo.diversity.calibration.parked_at_corners,
rllib_sipo.population.calibration.farthest_parked_diversity).

Seen failing: with the gap measured to ``delta`` (the previous rule) ``alpha`` is the value that made every
MiniGrid policy 3 park in a corner; with the corners not stacked like a parked policy's states the exact
potential's ``D`` is not the corner's distance.
"""

import numpy as np
import pytest

from rllib_sipo.diversity.calibration import (
    MAX_PARKED_CORNERS,
    ORIENTATION_POSITIVE,
    calibrate,
    parked_at_corners,
    rbf_leave_one_out,
)
from rllib_sipo.population.calibration import farthest_parked_diversity
from tests.population.test_delta_floor import settings


def test_one_parked_episode_per_corner_stacked_like_a_policy_that_stays_put():
    low, high = np.array([-1.0, 0.0, -1.0, 0.0]), np.array([1.0, 2.0, 1.0, 2.0])  # 2 features, state_stack 2
    episodes = parked_at_corners(4, 2, low=low, high=high, length=3)
    assert len(episodes) == 4 and all(e.shape == (3, 4) for e in episodes)
    corners = {tuple(e[0, 2:]) for e in episodes}
    assert corners == {(-1.0, 0.0), (-1.0, 2.0), (1.0, 0.0), (1.0, 2.0)}
    assert all(np.array_equal(e[:, :2], e[:, 2:]) and np.all(e == e[0]) for e in episodes)
    many = parked_at_corners(8, 1, low=-np.ones(8), high=np.ones(8), length=1)  # 256 corners: a sample
    assert len(many) == MAX_PARKED_CORNERS and all(set(np.abs(e[0])) == {1.0} for e in many)
    with pytest.raises(ValueError, match="multiple of state_stack"):
        parked_at_corners(3, 2, low=low[:3], high=high[:3], length=1)


def test_farthest_corner_d_is_the_corners_distance_under_the_exact_potential():
    # Archive: every state at (0.5, 0.5) in [-1, 1]^2, mean aggregate. The exact W1 potential between a
    # point mass on a corner and one on the archive's spot is their distance, per step (horizon 1): the
    # farthest corner (-1, -1) is sqrt(1.5^2 + 1.5^2) = 2.121 away (the nearest, (1, 1), only 0.707).
    archive = [np.full((5, 2), 0.5) for _ in range(4)]
    config = settings(
        wd_estimator="exact",
        diversity_aggregate="mean",
        intrinsic_reward_at="every_step",
        feature_normalization="minmax",
    )
    assert farthest_parked_diversity(archive, config, state_stack=1) == pytest.approx(1.5 * np.sqrt(2), rel=1e-3)


def test_the_wd_balance_goes_to_the_far_corner_and_never_short_of_delta():
    spread = rbf_leave_one_out(
        [np.zeros((2, 1)), np.ones((2, 1)), np.full((2, 1), 0.5)], sigma2=0.5, form="log", aggregate="mean"
    )
    kwargs = dict(orientation=ORIENTATION_POSITIVE, task_returns=[0.0, 0.9], multiplier_max=1.0, c2=0.9)
    near = calibrate(spread, **kwargs)
    far = calibrate(spread, **kwargs, balance_to=near.delta + 3.0)
    # alpha = J_range / (c2 multiplier_max (D_far - level)), by hand; the threshold itself does not move.
    assert far.delta == near.delta and far.balance_to == near.delta + 3.0
    assert far.alpha == pytest.approx(0.9 / (0.9 * 1.0 * (near.delta + 3.0 - spread.mean)))
    assert "parked in the farthest corner" in far.describe()
    # A corner nearer than delta (a box the archive fills) never makes alpha larger than the delta balance.
    short = calibrate(spread, **kwargs, balance_to=near.delta - 0.1)
    assert short.balance_to == near.delta and short.alpha == pytest.approx(near.alpha)
