"""The archive format: the visited states of one finished policy, as one Parquet file.

SIPO's iteration i compares the states it visits with the archived states of policies 1..i-1
(Alg. 1 lines 30-31: "collect many trajectories chi_i; X <- X u {chi_i}"). Archives are files, not
objects, so a run is reproducible from its manifest, any iteration can be rerun alone, and a
cluster can read them from shared storage (any pyarrow filesystem URI: ``s3://``, ``gs://``, ...).

Columns (one row per *reached* state ``s_{t+1}``, matching what the intrinsic reward scores):

==================  ==========================  =================================================
column              type                        meaning
==================  ==========================  =================================================
``episode_id``      int64                       0-based episode number within the archive
``agent_id``        string                      agent of the row ("" for single-agent envs)
``timestep``        int32                       t + 1 for the state reached by step t
``reward``          float32                     env reward of step t
``episode_return``  float32                     the whole episode's env return
``is_last``         bool                        last state of its episode
``terminated``      bool                        episode terminated (not truncated) at this row
``features``        fixed_size_list<float32>    stacked diversity features (``state_stack`` x d)
``observation``     list<float32>, optional     flattened raw observation of the reached state
``action``          list<float32>, optional     flattened action of step t
==================  ==========================  =================================================

The schema metadata key ``b"rllib_sipo"`` holds a JSON :class:`ArchiveMetadata`: format version,
feature spec and per-step feature dimension, stack size, env id, policy index, seed, number of
episodes and states, and a SHA-256 checksum of the content columns, re-verified on every read.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from rllib_sipo.archives.storage import filesystem_and_path
from rllib_sipo.diversity.features import FeatureSpec

FORMAT_VERSION = 1
METADATA_KEY = b"rllib_sipo"
_CHECKSUMMED_COLUMNS = ("episode_id", "timestep", "reward", "is_last", "features")


class ArchiveMismatchError(ValueError):
    """An archive does not fit the config that wants to use it (feature spec, stack, dim, env)."""


@dataclass
class ArchiveMetadata:
    """What an archive holds and how it was made; stored as JSON in the Parquet schema."""

    feature_spec: Dict[str, Any]
    feature_dim: int  # per-step feature dimension d (the archive's vectors have state_stack * d)
    state_stack: int
    env_id: str
    policy_index: int  # 1-based: archive of policy i
    seed: Optional[int]
    num_episodes: int = 0
    num_states: int = 0
    explore: bool = True
    checksum: str = ""
    format_version: int = FORMAT_VERSION
    extra: Dict[str, Any] = field(default_factory=dict)

    @property
    def stacked_dim(self) -> int:
        return self.feature_dim * self.state_stack

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "ArchiveMetadata":
        raw = json.loads(text)
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in raw.items() if k in names})


@dataclass
class Archive:
    """An archive in memory: the metadata and the table (``features`` as an ``(N, D)`` array)."""

    path: str
    metadata: ArchiveMetadata
    table: pa.Table

    @property
    def features(self) -> np.ndarray:
        column = self.table.column("features").combine_chunks()
        return column.values.to_numpy(zero_copy_only=False).reshape(len(self.table), -1).astype(np.float32)

    def final_state_mask(self) -> np.ndarray:
        """Rows that are the last state of an episode (for ``intrinsic_reward_at="episode_end"``)."""
        return self.table.column("is_last").to_numpy(zero_copy_only=False).astype(bool)

    def __len__(self) -> int:
        return len(self.table)


def _checksum(table: pa.Table) -> str:
    digest = hashlib.sha256()
    for name in _CHECKSUMMED_COLUMNS:
        column = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(column.type):
            column = column.values
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(column.to_numpy(zero_copy_only=False)).tobytes())
    return digest.hexdigest()


def _list_column(rows: Optional[Sequence[np.ndarray]], n: int) -> Optional[pa.Array]:
    if rows is None:
        return None
    flat = [np.asarray(r, dtype=np.float32).reshape(-1) for r in rows]
    if len(flat) != n:
        raise ValueError(f"Optional archive column has {len(flat)} rows, expected {n} (one per state).")
    return pa.array(flat, type=pa.list_(pa.float32()))


def write_archive(
    path: str,
    *,
    features: np.ndarray,
    episode_ids: np.ndarray,
    timesteps: np.ndarray,
    rewards: np.ndarray,
    episode_returns: np.ndarray,
    is_last: np.ndarray,
    terminated: np.ndarray,
    metadata: ArchiveMetadata,
    agent_ids: Optional[Sequence[str]] = None,
    observations: Optional[Sequence[np.ndarray]] = None,
    actions: Optional[Sequence[np.ndarray]] = None,
    overwrite: bool = False,
) -> ArchiveMetadata:
    """Writes one archive; returns its metadata with counts and checksum filled in.

    Refuses to replace an existing file unless ``overwrite=True``: archives are the results of
    finished iterations and later iterations depend on them.
    """
    features = np.asarray(features, dtype=np.float32)
    n = features.shape[0]
    if features.ndim != 2 or features.shape[1] != metadata.stacked_dim:
        raise ValueError(
            f"write_archive: features have shape {features.shape}, but the metadata says "
            f"state_stack={metadata.state_stack} x feature_dim={metadata.feature_dim} = "
            f"{metadata.stacked_dim} columns; pass features of shape (n_states, {metadata.stacked_dim})."
        )
    columns = {
        "episode_id": pa.array(np.asarray(episode_ids, dtype=np.int64)),
        "agent_id": pa.array(list(agent_ids) if agent_ids is not None else [""] * n, type=pa.string()),
        "timestep": pa.array(np.asarray(timesteps, dtype=np.int32)),
        "reward": pa.array(np.asarray(rewards, dtype=np.float32)),
        "episode_return": pa.array(np.asarray(episode_returns, dtype=np.float32)),
        "is_last": pa.array(np.asarray(is_last, dtype=bool)),
        "terminated": pa.array(np.asarray(terminated, dtype=bool)),
        "features": pa.FixedSizeListArray.from_arrays(pa.array(features.reshape(-1)), metadata.stacked_dim),
    }
    for name, rows in (("observation", observations), ("action", actions)):
        column = _list_column(rows, n)
        if column is not None:
            columns[name] = column
    lengths = {name: len(col) for name, col in columns.items()}
    if len(set(lengths.values())) != 1:
        raise ValueError(f"write_archive: columns have different lengths {lengths}; pass one value per state.")
    table = pa.table(columns)
    metadata = dataclasses.replace(
        metadata,
        num_states=n,
        num_episodes=int(len(np.unique(columns["episode_id"].to_numpy()))),
        checksum=_checksum(table),
    )
    table = table.replace_schema_metadata({METADATA_KEY: metadata.to_json().encode()})
    filesystem, fs_path = filesystem_and_path(path)
    if not overwrite and filesystem.get_file_info(fs_path).type != pafs.FileType.NotFound:
        raise FileExistsError(
            f"Archive {path!r} already exists and archives are never overwritten silently; "
            "choose another path or pass overwrite=True."
        )
    parent = fs_path.rsplit("/", 1)[0] if "/" in fs_path else ""
    if parent:
        filesystem.create_dir(parent, recursive=True)
    pq.write_table(table, fs_path, filesystem=filesystem)
    return metadata


def read_archive_metadata(path: str) -> ArchiveMetadata:
    """Reads only the metadata (the Parquet footer), without loading the states."""
    filesystem, fs_path = filesystem_and_path(path)
    try:
        schema = pq.read_schema(fs_path, filesystem=filesystem)
    except FileNotFoundError:
        raise FileNotFoundError(
            f"Archive {path!r} does not exist; pass paths written by rllib_sipo.archives.format "
            "(e.g. by train_population or collect_archive)."
        ) from None
    raw = (schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise ArchiveMismatchError(
            f"{path!r} is a Parquet file without rllib_sipo metadata; archives must be written by "
            "rllib_sipo.archives.format.write_archive."
        )
    metadata = ArchiveMetadata.from_json(raw.decode())
    if metadata.format_version > FORMAT_VERSION:
        raise ArchiveMismatchError(
            f"Archive {path!r} has format version {metadata.format_version}, newer than this "
            f"rllib-sipo reads ({FORMAT_VERSION}); upgrade rllib-sipo."
        )
    return metadata


def read_archive(path: str, *, verify_checksum: bool = True) -> Archive:
    """Reads an archive and verifies its content checksum."""
    metadata = read_archive_metadata(path)
    filesystem, fs_path = filesystem_and_path(path)
    table = pq.read_table(fs_path, filesystem=filesystem)
    if verify_checksum and _checksum(table) != metadata.checksum:
        raise ArchiveMismatchError(
            f"Archive {path!r} fails its checksum: the file changed after it was written. "
            "Re-collect it (rllib_sipo.algorithm.collect.collect_archive) or restore the original file."
        )
    return Archive(path=path, metadata=metadata, table=table)


def validate_archive(
    metadata: ArchiveMetadata,
    *,
    path: str,
    feature_spec: FeatureSpec,
    state_stack: int,
    env_id: Optional[str] = None,
) -> None:
    """Raises :class:`ArchiveMismatchError` if the archive was made with other features than the config's."""
    problems: List[str] = []
    if FeatureSpec.from_dict(metadata.feature_spec) != feature_spec:
        problems.append(
            f"feature spec {metadata.feature_spec} != the config's {feature_spec.to_dict()} "
            "(set diversity_features to the archive's)"
        )
    if metadata.state_stack != state_stack:
        problems.append(
            f"state_stack {metadata.state_stack} != the config's {state_stack} (set state_stack={metadata.state_stack})"
        )
    if env_id is not None and metadata.env_id and metadata.env_id != env_id:
        problems.append(f"env {metadata.env_id!r} != the config's {env_id!r} (use archives of the same env)")
    if problems:
        raise ArchiveMismatchError(f"Archive {path!r} does not fit this SIPO config: " + "; ".join(problems) + ".")
