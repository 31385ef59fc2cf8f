import dataclasses

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from rllib_sipo.archives.format import (
    ArchiveError,
    ArchiveMetadata,
    ArchiveMismatchError,
    read_archive,
    read_archive_metadata,
    validate_archive,
    write_archive,
)
from rllib_sipo.diversity.features import FeatureSpec


def _write(path, n=6, **overrides):
    meta = ArchiveMetadata(
        feature_spec=FeatureSpec([0, 1]).to_dict(),
        feature_dim=2,
        state_stack=2,
        env_id="Navigation2D",
        policy_index=1,
        seed=3,
    )
    meta = dataclasses.replace(meta, **overrides)
    features = np.arange(n * 4, dtype=np.float32).reshape(n, 4)
    return write_archive(
        str(path),
        features=features,
        episode_ids=[0, 0, 0, 1, 1, 1][:n],
        timesteps=[1, 2, 3, 1, 2, 3][:n],
        rewards=np.zeros(n),
        episode_returns=np.ones(n),
        is_last=[0, 0, 1, 0, 0, 1][:n],
        terminated=[0, 0, 1, 0, 0, 0][:n],
        metadata=meta,
        observations=list(features),
        actions=list(np.ones((n, 2))),
    ), features


def test_roundtrip_keeps_states_metadata_and_checksum(tmp_path):
    meta, features = _write(tmp_path / "a.parquet")
    assert meta.num_states == 6 and meta.num_episodes == 2 and len(meta.checksum) == 64
    archive = read_archive(str(tmp_path / "a.parquet"))
    np.testing.assert_array_equal(archive.features, features)
    np.testing.assert_array_equal(archive.final_state_mask(), [False, False, True, False, False, True])
    assert archive.metadata == meta == read_archive_metadata(str(tmp_path / "a.parquet"))
    assert archive.metadata.stacked_dim == 4
    assert set(archive.table.column_names) >= {
        "episode_id",
        "timestep",
        "reward",
        "episode_return",
        "features",
        "observation",
        "action",
    }


def test_never_overwrites_and_detects_tampering(tmp_path):
    path = tmp_path / "a.parquet"
    _write(path)
    with pytest.raises(FileExistsError, match="never overwritten"):
        _write(path)
    table = pq.read_table(path)
    tampered = table.set_column(table.column_names.index("reward"), "reward", pa.array([9.0] * 6, type=pa.float32()))
    pq.write_table(tampered.replace_schema_metadata(table.schema.metadata), path)
    with pytest.raises(ArchiveError, match="fails its checksum"):
        read_archive(str(path))


def test_validation_names_the_mismatch_and_the_fix(tmp_path):
    meta, _ = _write(tmp_path / "a.parquet")
    validate_archive(meta, path="a", feature_spec=FeatureSpec([0, 1]), state_stack=2)
    with pytest.raises(ArchiveMismatchError, match=r"state_stack 2 != the config's 4 \(set state_stack=2\)"):
        validate_archive(meta, path="a", feature_spec=FeatureSpec([0, 1]), state_stack=4)
    with pytest.raises(ArchiveMismatchError, match="feature spec .*set diversity_features"):
        validate_archive(meta, path="a", feature_spec=FeatureSpec(None), state_stack=2)


def test_shape_errors_and_missing_files(tmp_path):
    with pytest.raises(ValueError, match=r"pass features of shape \(n_states, 4\)"):
        meta = ArchiveMetadata(
            feature_spec={"kind": "observation", "arg": None},
            feature_dim=2,
            state_stack=2,
            env_id="x",
            policy_index=1,
            seed=0,
        )
        write_archive(
            str(tmp_path / "b.parquet"),
            features=np.zeros((3, 5)),
            episode_ids=[0] * 3,
            timesteps=[1] * 3,
            rewards=[0] * 3,
            episode_returns=[0] * 3,
            is_last=[1] * 3,
            terminated=[1] * 3,
            metadata=meta,
        )
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_archive(str(tmp_path / "missing.parquet"))
    with pytest.raises(ValueError, match="no states to archive"):
        write_archive(
            str(tmp_path / "empty.parquet"),
            features=np.zeros((0, 4)),
            episode_ids=[],
            timesteps=[],
            rewards=[],
            episode_returns=[],
            is_last=[],
            terminated=[],
            metadata=meta,
        )
    assert not (tmp_path / "empty.parquet").exists()


def test_collected_archive_matches_the_rollouts(two_archives):
    archive = read_archive(two_archives[0])
    meta = archive.metadata
    assert meta.env_id == "Navigation2D" and meta.policy_index == 1 and meta.state_stack == 4 and meta.feature_dim == 2
    assert meta.num_episodes == 4 and meta.explore is True
    table = archive.table.to_pandas()
    # Features of the reached state end with the agent position, which is the observation's first two dims.
    last_frame = np.stack(table["features"].to_numpy())[:, -2:]
    np.testing.assert_allclose(last_frame, np.stack(table["observation"].to_numpy())[:, :2], rtol=1e-6)
    per_episode = table.groupby("episode_id")
    assert (per_episode["is_last"].sum() == 1).all()
    assert (per_episode["timestep"].max() == per_episode.size()).all()
    np.testing.assert_allclose(per_episode["reward"].sum(), per_episode["episode_return"].first(), rtol=1e-6)


def test_collected_states_come_from_the_trained_policy(ray_session, tmp_path):
    """collect_archive must roll out the learner's current weights, not the initial ones."""
    import torch
    from ray.rllib.core import DEFAULT_MODULE_ID
    from ray.rllib.core.columns import Columns

    from rllib_sipo.algorithm.collect import collect_archive
    from tests.tiny import tiny_config

    algo = tiny_config().training(lr=1e-2).build_algo()
    try:
        initial = algo.learner_group._learner.module[DEFAULT_MODULE_ID]
        initial_weights = {k: v.clone() for k, v in initial.state_dict().items()}
        for _ in range(2):
            algo.train()
        path = str(tmp_path / "deterministic.parquet")
        collect_archive(algo, path, num_episodes=1, policy_index=1, explore=False)
        table = read_archive(path).table.to_pandas()
        module = algo.learner_group._learner.module[DEFAULT_MODULE_ID]
        env = algo.env_runner.env.unwrapped.envs[0].unwrapped
        obs0, _ = env.reset()
        with torch.no_grad():
            mean = module.forward_inference({Columns.OBS: torch.as_tensor(obs0)[None]})[Columns.ACTION_DIST_INPUTS][
                0, :2
            ]
            initial_module = type(module.unwrapped())(
                observation_space=module.observation_space,
                action_space=module.action_space,
                model_config=module.model_config,
                catalog_class=module.unwrapped().catalog.__class__,
            )
            initial_module.load_state_dict(initial_weights)
            initial_mean = initial_module.forward_inference({Columns.OBS: torch.as_tensor(obs0)[None]})[
                Columns.ACTION_DIST_INPUTS
            ][0, :2]
        first_action = np.asarray(table["action"].iloc[0])
        expected = np.clip(mean.numpy(), -1.0, 1.0)
        np.testing.assert_allclose(np.clip(first_action, -1, 1), expected, rtol=1e-4, atol=1e-5)
        assert not np.allclose(np.clip(initial_mean.numpy(), -1, 1), expected, atol=1e-3)
    finally:
        algo.stop()
