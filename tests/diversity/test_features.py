import numpy as np
import pytest
from ray.rllib.env.single_agent_episode import SingleAgentEpisode

from rllib_sipo.diversity.features import (
    FeatureSpec,
    episode_state_features,
    minmax_bounds,
    minmax_normalize,
    register_feature_fn,
    stack_recent,
)


def test_stack_recent_edge_pads_and_orders_oldest_first():
    f = np.arange(10, dtype=np.float32).reshape(5, 2)  # rows [0,1],[2,3],...
    out = stack_recent(f, 3, first_target=1)
    np.testing.assert_array_equal(out[0], [0, 1, 0, 1, 2, 3])  # row 1: (row0, row0, row1)
    np.testing.assert_array_equal(out[-1], [4, 5, 6, 7, 8, 9])  # row 4: (row2, row3, row4)
    assert out.shape == (4, 6)
    np.testing.assert_array_equal(stack_recent(f, 1), f)


@pytest.mark.parametrize(
    "value, kind, arg",
    [
        (None, "observation", None),
        ([0, 1], "indices", [0, 1]),
        ({"slice": [2, 4]}, "slice", [2, 4]),
        ("info:global_state", "info_key", "global_state"),
        ({"function": "f"}, "function", "f"),
    ],
)
def test_feature_spec_forms(value, kind, arg):
    spec = FeatureSpec(value)
    assert (spec.kind, spec.arg) == (kind, arg)
    assert FeatureSpec.from_dict(spec.to_dict()) == spec


@pytest.mark.parametrize("bad", [[], "obs", {"slice": [3, 1]}, {"slice": [-2, 1]}, {"nope": 1}, [0.5]])
def test_bad_feature_spec_names_the_value_and_the_fix(bad):
    with pytest.raises(ValueError, match="is not a feature spec.*info:KEY"):
        FeatureSpec(bad)


def test_negative_indices_are_refused_not_counted_from_the_end():
    """[-5] on a 6-dim observation used to select index 1; seen failing with the check removed."""
    for bad in ([-5], [0, -1], {"indices": [-5]}):
        with pytest.raises(ValueError, match=r"index -\d is negative.*Fix: use indices >= 0"):
            FeatureSpec(bad)
    with pytest.raises(IndexError, match=r"index 4 is out of range for observations of 4 dims.*\[0, 3\]"):
        FeatureSpec([0, 4]).check_fits(4)
    with pytest.raises(IndexError, match="stop 5 exceeds"):
        FeatureSpec({"slice": [1, 5]}).check_fits(4)
    FeatureSpec([0, 3]).check_fits(4)


def test_extract_each_kind():
    obs = np.arange(12, dtype=np.float32).reshape(3, 4)
    infos = [{"g": [i, -i]} for i in range(3)]
    np.testing.assert_array_equal(FeatureSpec([3, 0]).extract(obs), obs[:, [3, 0]])
    np.testing.assert_array_equal(FeatureSpec({"slice": [1, 3]}).extract(obs), obs[:, 1:3])
    np.testing.assert_array_equal(FeatureSpec("info:g").extract(obs, infos), [[0, 0], [1, -1], [2, -2]])
    register_feature_fn("double_first", lambda o, i: o[:, :1] * 2)
    np.testing.assert_array_equal(FeatureSpec("fn:double_first").extract(obs), obs[:, :1] * 2)
    with pytest.raises(KeyError, match="no key 'missing'"):
        FeatureSpec("info:missing").extract(obs, infos)
    with pytest.raises(IndexError, match="out of range"):
        FeatureSpec([9]).extract(obs)


def _episode(observations, lookback=0):
    n = len(observations) - 1 - lookback
    return SingleAgentEpisode(
        observations=list(observations),
        actions=[0] * (n + lookback),
        rewards=[0.0] * (n + lookback),
        infos=[{"g": o} for o in observations],
        len_lookback_buffer=lookback,
    )


def test_episode_features_use_lookback_like_the_whole_episode():
    """A chunk with a lookback buffer gives exactly the stacked features the whole episode gives."""
    obs = [np.array([float(i), 10.0 * i], np.float32) for i in range(8)]
    spec = FeatureSpec(None)
    whole = episode_state_features(_episode(obs), spec, 4)  # states s_0..s_7
    chunk = episode_state_features(_episode(obs[2:], lookback=3), spec, 4)  # chunk starting at s_5
    assert whole.shape == (8, 8)
    np.testing.assert_array_equal(chunk, whole[5:])
    via_info = episode_state_features(_episode(obs[2:], lookback=3), FeatureSpec("info:g"), 4)
    np.testing.assert_array_equal(via_info, whole[5:])


def test_minmax_maps_bounds_to_unit_interval_and_constant_columns_to_zero():
    a = np.array([[0.0, 5.0], [2.0, 5.0]], np.float32)
    low, high = minmax_bounds([a])
    np.testing.assert_array_equal(minmax_normalize(a, low, high), [[-1.0, 0.0], [1.0, 0.0]])
    np.testing.assert_array_equal(minmax_normalize(np.array([[3.0, 9.0]]), low, high), [[2.0, 0.0]])
