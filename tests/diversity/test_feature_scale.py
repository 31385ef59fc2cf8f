"""The population's feature scale (rllib_sipo.diversity.feature_scale) against hand-computed bounds."""

import gymnasium as gym
import numpy as np
import pytest

from rllib_sipo.diversity.feature_scale import (
    SOURCE_CONFIG,
    SOURCE_OBSERVATION_SPACE,
    SOURCE_POLICY_1_TRAINING,
    FeatureScale,
    choose_feature_scale,
    range_key,
    space_bounds,
    training_range,
    union_bounds,
)
from rllib_sipo.diversity.features import FeatureSpec, minmax_normalize


def test_bounded_space_gives_the_bounds_at_the_feature_dims_tiled_per_stacked_state():
    space = gym.spaces.Box(low=np.array([-2.0, 0.0, -5.0]), high=np.array([2.0, 1.0, 5.0]), dtype=np.float32)
    low, high = space_bounds(space, FeatureSpec([2, 0]), state_stack=2)
    np.testing.assert_allclose(low, [-5.0, -2.0, -5.0, -2.0])
    np.testing.assert_allclose(high, [5.0, 2.0, 5.0, 2.0])
    low, high = space_bounds(space, FeatureSpec({"slice": [1, 3]}), state_stack=1)
    np.testing.assert_allclose(low, [0.0, -5.0])
    np.testing.assert_allclose(high, [1.0, 5.0])


@pytest.mark.parametrize(
    "space, spec",
    [
        (gym.spaces.Box(-np.inf, np.inf, (4,), np.float32), FeatureSpec([0, 1])),  # unbounded
        (gym.spaces.Box(np.float32(-3.4e38), np.float32(3.4e38), (2,), np.float32), FeatureSpec([0, 1])),
        (gym.spaces.Box(np.array([-1.0, -np.inf]), np.array([1.0, np.inf])), FeatureSpec([0, 1])),  # one dim
        (gym.spaces.Box(-1.0, 1.0, (2,)), FeatureSpec("info:global_state")),  # not observation dims
        (gym.spaces.Discrete(4), FeatureSpec([0])),  # no Box
        (None, FeatureSpec([0])),
    ],
)
def test_unbounded_or_unusable_spaces_give_no_bounds(space, spec):
    assert space_bounds(space, spec, state_stack=1) is None


def test_a_space_bounded_only_where_the_features_are_is_enough():
    space = gym.spaces.Box(np.array([-1.0, -np.inf]), np.array([1.0, np.inf]))
    low, high = space_bounds(space, FeatureSpec([0]), state_stack=1)
    assert (low.tolist(), high.tolist()) == ([-1.0], [1.0])


def test_union_of_agent_spaces():
    a = (np.array([0.0, -1.0]), np.array([1.0, 1.0]))
    b = (np.array([-2.0, 0.0]), np.array([0.5, 3.0]))
    low, high = union_bounds([a, b])
    assert (low.tolist(), high.tolist()) == ([-2.0, -1.0], [1.0, 3.0])
    assert union_bounds([a, None]) is None


def _iteration(low, high):
    row = {"num_archives": 0.0}
    for d, (lo, hi) in enumerate(zip(low, high)):
        row[range_key("feature_low", d)] = lo
        row[range_key("feature_high", d)] = hi
    return row


def test_training_range_is_the_union_of_every_iterations_range():
    results = [_iteration([0.0, -0.1], [1.0, 0.2]), {}, _iteration([-0.5, float("nan")], [0.3, 2.0])]
    low, high = training_range(results)
    assert (low.tolist(), high.tolist()) == ([-0.5, -0.1], [1.0, 2.0])
    assert training_range([{}, {"num_archives": 0.0}]) is None


def test_the_scale_from_training_does_not_stretch_a_narrow_archive():
    """The issue's maze: archive 1 (the straight corridor) spans 4.2 m in x and 0.69 m in y, while policy 1's
    training visited the whole 4.2 x 4.2 m maze. Archive-only min-max bounds stretch y 6x; the training
    range does not, so a state 0.3 m beside the corridor is the same short distance in both dims."""
    rng = np.random.default_rng(0)
    archive = np.column_stack([rng.uniform(0.0, 4.2, 500), rng.uniform(1.75, 2.44, 500)])
    batches = [
        _iteration([0.0, 0.0], [4.2, 1.0]),  # exploring the lower detour
        _iteration([0.1, 1.5], [4.1, 4.2]),  # exploring the upper detour
    ]
    low, high = training_range(batches)
    np.testing.assert_allclose([low, high], [[0.0, 0.0], [4.2, 4.2]])
    beside = np.array([[2.0, 2.44 + 0.3]])
    inside = np.array([[2.0, 2.44]])
    step_archive = minmax_normalize(beside, *(archive.min(0), archive.max(0))) - minmax_normalize(
        inside, *(archive.min(0), archive.max(0))
    )
    step_scale = minmax_normalize(beside, low, high) - minmax_normalize(inside, low, high)
    assert step_archive[0, 1] == pytest.approx(2 * 0.3 / (archive[:, 1].max() - archive[:, 1].min()))
    assert step_archive[0, 1] > 5.5 * step_scale[0, 1]  # 0.87 against 0.14 normalized units
    assert step_scale[0, 1] == pytest.approx(2 * 0.3 / 4.2)


def test_choose_follows_the_order_config_space_training():
    space = (np.array([-1.0]), np.array([1.0]))
    trained = (np.array([-0.2]), np.array([0.4]))
    assert choose_feature_scale(feature_bounds=[[0.0], [2.0]], observation_bounds=space).source == SOURCE_CONFIG
    chosen = choose_feature_scale(observation_bounds=space, training_bounds=trained)
    assert (chosen.source, chosen.bounds) == (SOURCE_OBSERVATION_SPACE, [[-1.0], [1.0]])
    chosen = choose_feature_scale(training_bounds=trained)
    assert (chosen.source, chosen.bounds) == (SOURCE_POLICY_1_TRAINING, [[-0.2], [0.4]])
    assert choose_feature_scale() is None


def test_feature_scale_round_trips_and_refuses_bad_input():
    scale = FeatureScale([0.0, -1.0], [1.0, 1.0], SOURCE_POLICY_1_TRAINING)
    assert FeatureScale.from_dict(scale.to_dict()) == scale
    assert "policy 1 training" in scale.describe()
    with pytest.raises(ValueError, match="source"):
        FeatureScale([0.0], [1.0], "archive")
    with pytest.raises(ValueError, match="one low and one high"):
        FeatureScale([0.0], [1.0, 2.0], SOURCE_CONFIG)
