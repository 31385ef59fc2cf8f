"""The smallest ``delta`` that ``delta: auto`` chooses (rllib_sipo.population.calibration.delta_floor).

SIPO-WD's self-spread on an archive whose end states sit on one spot is ~0 (two halves of one spot),
so 1.3 x it is met by the same strategy; the floor is the critic's D of the archive moved by two RBF
kernel widths. Seen failing: with the floor dropped from ``auto_calibration`` the chosen delta is the
tiny 1.3 x self-spread; with the displacement not scaled by sigma the floor does not grow with gamma.
"""

import numpy as np
import pytest

from rllib_sipo.diversity.calibration import ORIENTATION_POSITIVE, RBF_LOG_DELTA_FLOOR, calibrate
from rllib_sipo.population.calibration import MeasureSettings, cross_diversity, delta_floor, self_spread


def settings(**overrides) -> MeasureSettings:
    values = dict(
        diversity_measure="wd",
        rbf_reward_form="log",
        wd_reward_form="paper",
        rbf_sigma2=None,
        rbf_variance_per_dim=0.02,
        diversity_aggregate="sum",
        intrinsic_reward_horizon=1.0,
        intrinsic_reward_at="episode_end",
        feature_normalization="none",
        feature_bounds=None,
        archive_start_fraction=0.0,
        wd_critic_lr=1e-3,
        wd_clip=0.1,
        wd_critic_hidden=[64, 64],
    )
    values.update(overrides)
    return MeasureSettings(**values)


def one_spot_archive(rng, n=20, centre=(0.5, -0.3), spread=0.01):
    """Episode-end archive: one final 2-D state per episode, all within ``spread`` of one landmark."""
    return [np.asarray(centre) + spread * rng.standard_normal((1, 2)) for _ in range(n)]


@pytest.mark.slow
def test_wd_floor_is_far_above_the_self_spread_of_one_spot_and_below_another_landmark():
    rng = np.random.default_rng(0)
    archive = one_spot_archive(rng)
    config = settings()
    spread = self_spread(archive, config)
    floor = delta_floor(archive, config)
    assert floor > 10 * abs(spread.mean)
    # A policy on a landmark 0.8 away (twice the floor's 0.4 displacement) clears it.
    other = one_spot_archive(rng, centre=(-0.3, -0.3))
    assert np.mean(cross_diversity(other, archive, config)) > 1.1 * floor
    chosen = calibrate(spread, orientation=ORIENTATION_POSITIVE, floor=floor)
    assert chosen.delta == floor and "critic's D of archive 1 moved by" in chosen.describe()


@pytest.mark.slow
def test_wd_floor_grows_with_the_kernel_width():
    rng = np.random.default_rng(1)
    archive = one_spot_archive(rng)
    narrow = delta_floor(archive, settings(rbf_variance_per_dim=0.005))  # 2 sigma = 0.2
    wide = delta_floor(archive, settings(rbf_variance_per_dim=0.08))  # 2 sigma = 0.8
    assert wide > 2 * narrow > 0


@pytest.mark.parametrize(
    "overrides, expected",
    [
        (dict(diversity_measure="rbf"), RBF_LOG_DELTA_FLOOR),  # episode-end log form: per-state D
        (dict(diversity_measure="rbf", intrinsic_reward_at="every_step", diversity_aggregate="mean"), 2.0),
        (dict(diversity_measure="rbf", intrinsic_reward_at="every_step"), None),  # summed: scales with length
        (dict(diversity_measure="rbf", rbf_reward_form="paper"), None),  # D <= 0
    ],
)
def test_rbf_floor_only_where_d_is_a_per_state_log_novelty(overrides, expected):
    archive = one_spot_archive(np.random.default_rng(2))
    assert delta_floor(archive, settings(**overrides)) == expected
