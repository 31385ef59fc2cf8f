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
episodes and states, and a SHA-256 ``checksum``; ``b"rllib_sipo_sha256"`` holds the SHA-256 of that
JSON text.

Verification (format 2): ``checksum`` covers every column (name, type, every value, list lengths)
and the metadata the reader uses (everything but the checksum itself), and is recomputed on every
:func:`read_archive`; the footer digest lets :func:`read_archive_metadata` verify the metadata
without reading the states. Any archive that cannot be used (missing, empty, truncated, not
Parquet, 0 states, a changed byte in any column or in the metadata) is an :class:`ArchiveError` whose
message names the file, the policy it belongs to and the fix, on every path that reads archives
(the Python API, the learner, the population driver's resume and adopt steps, evaluation).

Format 1 archives (written before observation, action and metadata were covered) stay readable:
their checksum over ``episode_id``, ``timestep``, ``reward``, ``is_last`` and ``features`` is still
verified, so finished populations resume unchanged; the columns it does not cover are not verified.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from rllib_sipo.archives import storage
from rllib_sipo.archives.storage import filesystem_and_path
from rllib_sipo.diversity.features import FeatureSpec

FORMAT_VERSION = 2
#: Versions this code reads (1: checksum over five columns, see the module docstring).
READABLE_FORMAT_VERSIONS = (1, 2)
PARQUET_MAGIC = b"PAR1"
METADATA_KEY = b"rllib_sipo"
METADATA_DIGEST_KEY = b"rllib_sipo_sha256"
_V1_CHECKSUMMED_COLUMNS = ("episode_id", "timestep", "reward", "is_last", "features")
#: Columns every archive has, with their Arrow types (``features``: a fixed-size list of float32).
REQUIRED_COLUMNS = {
    "episode_id": pa.int64(),
    "agent_id": pa.string(),
    "timestep": pa.int32(),
    "reward": pa.float32(),
    "episode_return": pa.float32(),
    "is_last": pa.bool_(),
    "terminated": pa.bool_(),
}
OPTIONAL_LIST_COLUMNS = ("observation", "action")
_POLICY_IN_NAME = re.compile(r"archive_(\d+)")


class ArchiveError(ValueError):
    """An archive cannot be used: missing, unreadable, damaged or not an archive. The message names
    the file, the policy it belongs to and the fix."""


class ArchiveNotFoundError(ArchiveError, FileNotFoundError):
    """No file at an archive path (also a ``FileNotFoundError``)."""


class ArchiveMismatchError(ArchiveError):
    """An archive does not fit the config that wants to use it (feature spec, stack, dim, env)."""


def policy_of_path(path: str, metadata: Optional["ArchiveMetadata"] = None) -> str:
    """``"policy i"`` from the metadata, else from the file name (``archive_<i>``), else ``"unknown policy"``."""
    if metadata is not None:
        return f"policy {metadata.policy_index}"
    match = _POLICY_IN_NAME.search(os.path.basename(str(path)))
    return f"policy {match.group(1)}" if match else "an unknown policy"


def _damage_fix(path: str, policy: str) -> str:
    return (
        f"Fix: restore the original file from a copy of the run directory; without one, re-collect {policy}'s "
        "archive from its final checkpoint (rllib_sipo.collect_archive) and retrain the policies after it, "
        "which were trained against the lost archive."
    )


def _damaged(path: str, problem: str, metadata: Optional["ArchiveMetadata"] = None) -> ArchiveError:
    policy = policy_of_path(path, metadata)
    return ArchiveError(f"Archive {path!r} ({policy}) is damaged: {problem}. " + _damage_fix(path, policy))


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


def _checksum_v1(table: pa.Table) -> str:
    """Format 1's checksum: five content columns only (kept to verify archives written before format 2)."""
    digest = hashlib.sha256()
    for name in _V1_CHECKSUMMED_COLUMNS:
        column = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(column.type):
            column = column.values
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(column.to_numpy(zero_copy_only=False)).tobytes())
    return digest.hexdigest()


def _digest_array(digest, array: pa.Array) -> None:
    """Feeds an array's values (and, for lists, every list's length) into ``digest``, independent of
    how Arrow chunks, slices or pads them."""
    digest.update(len(array).to_bytes(8, "little"))
    kind = array.type
    if pa.types.is_list(kind) or pa.types.is_large_list(kind):
        lengths = pc.list_value_length(array).to_numpy(zero_copy_only=False).astype(np.int64)
        digest.update(np.ascontiguousarray(lengths).tobytes())
        _digest_array(digest, array.flatten())
    elif pa.types.is_fixed_size_list(kind):
        digest.update(kind.list_size.to_bytes(8, "little"))
        _digest_array(digest, array.flatten())
    elif pa.types.is_string(kind) or pa.types.is_large_string(kind):
        values = [value.encode("utf-8") for value in array.to_pylist()]
        digest.update(np.asarray([len(v) for v in values], dtype=np.int64).tobytes())
        digest.update(b"".join(values))
    else:
        digest.update(np.ascontiguousarray(array.to_numpy(zero_copy_only=False)).tobytes())


def _type_name(kind: pa.DataType) -> str:
    """An Arrow type without its list-child field names (Parquet renames ``item`` to ``element``)."""
    if pa.types.is_list(kind) or pa.types.is_large_list(kind):
        return f"list<{_type_name(kind.value_type)}>"
    if pa.types.is_fixed_size_list(kind):
        return f"fixed_size_list<{_type_name(kind.value_type)}>[{kind.list_size}]"
    return str(kind)


def _metadata_for_checksum(metadata: "ArchiveMetadata") -> bytes:
    return dataclasses.replace(metadata, checksum="").to_json().encode()


def _checksum(table: pa.Table, metadata: "ArchiveMetadata") -> str:
    """Format 2's checksum: every column (in schema order, with its name and type) and the metadata."""
    digest = hashlib.sha256(b"rllib_sipo archive v2\0")
    digest.update(_metadata_for_checksum(metadata))
    for name, column in zip(table.column_names, table.columns):
        digest.update(f"\0{name}\0{_type_name(column.type)}\0".encode())
        _digest_array(digest, column.combine_chunks())
    return digest.hexdigest()


def compute_checksum(table: pa.Table, metadata: "ArchiveMetadata") -> str:
    """The checksum an archive of ``metadata.format_version`` records for ``table``."""
    return _checksum_v1(table) if metadata.format_version == 1 else _checksum(table, metadata)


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
    if n == 0:
        raise ValueError("write_archive: no states to archive (0 rows); collect at least one episode.")
    table = pa.table(columns)
    metadata = dataclasses.replace(
        metadata,
        num_states=n,
        num_episodes=int(len(np.unique(columns["episode_id"].to_numpy()))),
        format_version=FORMAT_VERSION,
        checksum="",
    )
    metadata = dataclasses.replace(metadata, checksum=_checksum(table, metadata))
    text = metadata.to_json().encode()
    table = table.replace_schema_metadata(
        {METADATA_KEY: text, METADATA_DIGEST_KEY: hashlib.sha256(text).hexdigest().encode()}
    )
    buffer = pa.BufferOutputStream()
    # Page CRCs let pyarrow refuse a damaged page before decoding it; the checksum covers the rest.
    pq.write_table(table, buffer, write_page_checksum=True)
    try:
        # Temp file + rename: a writer killed mid-way leaves no half archive at ``path``.
        storage.write_bytes_atomic(path, buffer.getvalue().to_pybytes(), overwrite=overwrite)
    except FileExistsError:
        raise FileExistsError(
            f"Archive {path!r} already exists and archives are never overwritten silently; "
            "choose another path or pass overwrite=True."
        ) from None
    return metadata


def _not_found(path: str) -> ArchiveNotFoundError:
    return ArchiveNotFoundError(
        f"Archive {path!r} ({policy_of_path(path)}) does not exist; pass paths written by "
        "rllib_sipo.archives.format (e.g. by train_population or collect_archive)."
    )


def read_archive_metadata(path: str) -> ArchiveMetadata:
    """Reads only the metadata (the Parquet footer), without loading the states, and verifies it
    against its footer digest (format 2)."""
    filesystem, fs_path = filesystem_and_path(path)
    info = filesystem.get_file_info(fs_path)
    if info.type == pafs.FileType.NotFound:
        raise _not_found(path)
    if info.type != pafs.FileType.File:
        raise ArchiveError(
            f"Archive path {path!r} ({policy_of_path(path)}) is a directory, not an archive file. "
            "Fix: pass the path of an archive_<i>.parquet file."
        )
    if info.size == 0:
        raise _damaged(path, "the file is empty (0 bytes), e.g. from a copy or sync that did not complete")
    try:
        with filesystem.open_input_file(fs_path) as handle:
            head = handle.read(len(PARQUET_MAGIC))
    except FileNotFoundError:
        raise _not_found(path) from None
    if head != PARQUET_MAGIC:
        raise _damaged(path, f"it does not start with Parquet's magic bytes {PARQUET_MAGIC!r} (found {head!r})")
    try:
        schema = pq.read_schema(fs_path, filesystem=filesystem)
    except FileNotFoundError:
        raise _not_found(path) from None
    except (pa.ArrowException, OSError) as error:
        raise _damaged(
            path, f"it is not a readable Parquet file (truncated or overwritten? pyarrow: {error})"
        ) from None
    raw = (schema.metadata or {}).get(METADATA_KEY)
    if raw is None:
        raise ArchiveError(
            f"{path!r} ({policy_of_path(path)}) is a Parquet file without rllib_sipo metadata, not an archive. "
            "Fix: pass archives written by rllib_sipo.archives.format.write_archive."
        )
    digest = schema.metadata.get(METADATA_DIGEST_KEY)
    if digest is not None and hashlib.sha256(raw).hexdigest().encode() != digest:
        raise _damaged(path, "its metadata (Parquet footer) does not match its recorded digest")
    try:
        metadata = ArchiveMetadata.from_json(raw.decode())
    except (ValueError, TypeError, UnicodeDecodeError) as error:
        raise _damaged(path, f"its metadata is not valid archive metadata ({error})") from None
    if metadata.format_version > FORMAT_VERSION:
        raise ArchiveMismatchError(
            f"Archive {path!r} ({policy_of_path(path, metadata)}) has format version {metadata.format_version}, "
            f"newer than this rllib-sipo reads ({FORMAT_VERSION}). Fix: upgrade rllib-sipo."
        )
    if metadata.format_version not in READABLE_FORMAT_VERSIONS:
        raise _damaged(path, f"its format version {metadata.format_version!r} is not one of {READABLE_FORMAT_VERSIONS}")
    if digest is None and metadata.format_version != 1:
        raise _damaged(path, "its metadata digest is missing from the Parquet footer")
    return metadata


def _check_table(path: str, table: pa.Table, metadata: ArchiveMetadata) -> None:
    """The columns, types and row count a reader relies on (before the checksum names a changed byte)."""
    for name, kind in REQUIRED_COLUMNS.items():
        if name not in table.column_names:
            raise _damaged(path, f"column {name!r} is missing", metadata)
        if table.schema.field(name).type != kind:
            raise _damaged(path, f"column {name!r} has type {table.schema.field(name).type}, not {kind}", metadata)
    if "features" not in table.column_names:
        raise _damaged(path, "column 'features' is missing", metadata)
    features = table.schema.field("features").type
    if (
        not pa.types.is_fixed_size_list(features)
        or features.list_size != metadata.stacked_dim
        or features.value_type != pa.float32()
    ):
        raise _damaged(
            path,
            f"column 'features' has type {features}, not fixed_size_list<float>[{metadata.stacked_dim}] "
            f"(state_stack {metadata.state_stack} x feature_dim {metadata.feature_dim})",
            metadata,
        )
    if len(table) == 0 or len(table) != metadata.num_states:
        raise _damaged(path, f"it holds {len(table)} states, but its metadata records {metadata.num_states}", metadata)
    nulls = [name for name, column in zip(table.column_names, table.columns) if column.null_count]
    if nulls:
        raise _damaged(path, f"columns {nulls} have missing values, which archives never hold", metadata)


def read_archive(path: str, *, verify_checksum: bool = True) -> Archive:
    """Reads an archive and verifies it whole (columns, row count, checksum); see the module docstring."""
    metadata = read_archive_metadata(path)
    filesystem, fs_path = filesystem_and_path(path)
    try:
        table = pq.read_table(fs_path, filesystem=filesystem, page_checksum_verification=True)
    except FileNotFoundError:
        raise _not_found(path) from None
    except (pa.ArrowException, OSError) as error:
        raise _damaged(path, f"its states cannot be decoded (pyarrow: {error})", metadata) from None
    _check_table(path, table, metadata)
    if verify_checksum:
        try:
            checksum = compute_checksum(table, metadata)
        except (pa.ArrowException, ValueError) as error:
            raise _damaged(path, f"its columns cannot be checksummed ({error})", metadata) from None
        if checksum != metadata.checksum:
            raise _damaged(
                path,
                f"it fails its checksum (format {metadata.format_version}): the file changed after it was written",
                metadata,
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
