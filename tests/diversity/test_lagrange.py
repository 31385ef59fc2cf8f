import numpy as np
import pytest

from rllib_sipo.diversity.lagrange import dual_ascent_step


def test_dual_step_matches_hand_computed_values():
    # lambda + lr * (delta - D), clipped to [0, lambda_max]:
    # 0.5 + 0.1 * (2 - 1)  = 0.6   (violated -> up)
    # 0.5 + 0.1 * (2 - 7)  = 0.0   (satisfied -> down, clipped at 0)
    # 0.9 + 0.1 * (2 - 0)  = 1.1 -> 1.0 (clipped at lambda_max)
    # 0.3 + 0.1 * (2 - 3)  = 0.2
    new = dual_ascent_step([0.5, 0.5, 0.9, 0.3], [1.0, 7.0, 0.0, 3.0], delta=2.0, lr=0.1, lambda_max=1.0)
    np.testing.assert_allclose(new, [0.6, 0.0, 1.0, 0.2], atol=1e-12)


def test_nan_diversity_keeps_multiplier():
    new = dual_ascent_step([0.4, 0.4], [np.nan, 0.0], delta=1.0, lr=0.5, lambda_max=10.0)
    np.testing.assert_allclose(new, [0.4, 0.9])


def test_shape_mismatch_is_a_clear_error():
    with pytest.raises(ValueError, match="one D_j per archive"):
        dual_ascent_step([0.1, 0.2], [1.0], delta=1.0, lr=0.1, lambda_max=1.0)


def test_decrease_scale_slows_only_the_steps_down():
    # 0.5 + 0.1 * (2 - 1)        = 0.6    (violated: full step up)
    # 0.5 + 0.1 * 0.25 * (2 - 6) = 0.4    (met: a quarter of the step down)
    # 0.05 + 0.1 * 0.25 * (2 - 6) = -0.05 -> 0.0 (still clipped at 0)
    new = dual_ascent_step([0.5, 0.5, 0.05], [1.0, 6.0, 6.0], delta=2.0, lr=0.1, lambda_max=1.0, decrease_scale=0.25)
    np.testing.assert_allclose(new, [0.6, 0.4, 0.0], atol=1e-12)
