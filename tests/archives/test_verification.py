"""Archives are verified whole: every column and the metadata, and every unreadable file is an ArchiveError.

How each test was seen to fail: restoring format 1's five-column checksum (``_checksum_v1`` for
every version) makes ``test_checksum_covers_every_column_and_the_metadata`` fail for
``observation``, ``action``, ``agent_id``, ``episode_return``, ``terminated`` and the metadata;
removing the ``except (pa.ArrowException, OSError)`` clauses of ``read_archive_metadata`` and
``read_archive`` makes the unreadable-file cases raise raw pyarrow errors; dropping the footer
digest check lets the edited-metadata case through ``read_archive_metadata``.
"""

import dataclasses
import hashlib
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from rllib_sipo.archives import format as F
from rllib_sipo.archives.format import (
    ArchiveError,
    ArchiveNotFoundError,
    read_archive,
    read_archive_metadata,
)
from tests.archives.test_archive import _write

COLUMNS = (
    "episode_id",
    "agent_id",
    "timestep",
    "reward",
    "episode_return",
    "is_last",
    "terminated",
    "features",
    "observation",
    "action",
)


@pytest.fixture
def archive(tmp_path):
    path = tmp_path / "archives" / "archive_1.parquet"
    _write(path)
    return str(path)


def _rewrite(path, table, metadata_json=None, digest=True):
    """Writes ``table`` back with (possibly edited) archive metadata, as a tool or a bad sync would."""
    meta = dict(pq.read_schema(path).metadata)
    if metadata_json is not None:
        meta[F.METADATA_KEY] = metadata_json.encode()
        if digest:
            meta[F.METADATA_DIGEST_KEY] = hashlib.sha256(meta[F.METADATA_KEY]).hexdigest().encode()
    pq.write_table(table.replace_schema_metadata(meta), path)


def _changed(column: pa.ChunkedArray) -> pa.Array:
    """The same column with one value changed (same type and length)."""
    values = column.to_pylist()
    first = values[0]
    if isinstance(first, bool):
        values[0] = not first
    elif isinstance(first, str):
        values[0] = first + "x"
    elif isinstance(first, list):
        values[0] = [first[0] + 1.0, *first[1:]]
    else:
        values[0] = first + 1
    return pa.array(values, type=column.type)


def _assert_names_file_policy_fix(error, path, policy="policy 1"):
    message = str(error.value)
    assert repr(path) in message and policy in message and "Fix:" in message, message


@pytest.mark.parametrize("column", COLUMNS)
def test_checksum_covers_every_column_and_the_metadata(archive, column):
    table = pq.read_table(archive)
    index = table.column_names.index(column)
    _rewrite(archive, table.set_column(index, column, _changed(table.column(column))))
    read_archive_metadata(archive)  # the footer is intact
    with pytest.raises(ArchiveError, match="fails its checksum") as error:
        read_archive(archive)
    _assert_names_file_policy_fix(error, archive)


def test_edited_metadata_fails_the_footer_digest_and_the_checksum(archive):
    table = pq.read_table(archive)
    raw = json.loads(pq.read_schema(archive).metadata[F.METADATA_KEY])
    raw["env_id"] = "GridWorld"
    _rewrite(archive, table, json.dumps(raw, sort_keys=True), digest=False)
    with pytest.raises(ArchiveError, match="does not match its recorded digest") as error:
        read_archive_metadata(archive)
    _assert_names_file_policy_fix(error, archive)
    # A tool that also rewrote the digest still fails the checksum, which covers the metadata.
    _rewrite(archive, table, json.dumps(raw, sort_keys=True), digest=True)
    assert read_archive_metadata(archive).env_id == "GridWorld"
    with pytest.raises(ArchiveError, match="fails its checksum"):
        read_archive(archive)


def _chunk_ranges(path):
    """Byte range of every column chunk of the (single) row group: ``{column: (start, end)}``."""
    metadata = pq.ParquetFile(path).metadata.row_group(0)
    ranges = {}
    for i in range(metadata.num_columns):
        chunk = metadata.column(i)
        start = chunk.dictionary_page_offset if chunk.has_dictionary_page else chunk.data_page_offset
        ranges[chunk.path_in_schema.split(".")[0]] = (start, start + chunk.total_compressed_size)
    return ranges


def test_a_flipped_byte_in_any_column_is_refused_never_read_as_data(archive):
    """Flips bytes across each column chunk of the file: every flip either leaves the content as it
    was or is refused as an ArchiveError naming the file; in each column some flip changes it."""
    original_bytes = open(archive, "rb").read()
    original = pq.read_table(archive)
    refused = {}
    for column, (start, end) in _chunk_ranges(archive).items():
        refused[column] = 0
        for position in np.unique(np.linspace(start, end - 1, 24).astype(int)):
            data = bytearray(original_bytes)
            data[position] ^= 0xFF
            with open(archive, "wb") as handle:
                handle.write(data)
            try:
                content_changed = not pq.read_table(archive).equals(original)
            except Exception:  # noqa: BLE001  (what pyarrow alone makes of the damage)
                content_changed = True
            try:
                loaded = read_archive(archive)
            except ArchiveError as error:
                assert repr(archive) in str(error) and "Fix:" in str(error)
                refused[column] += 1
            else:
                assert not content_changed, f"a flipped byte at {position} ({column}) was read as data"
                assert loaded.table.equals(original)
    assert set(refused) == set(COLUMNS)
    assert all(count > 0 for count in refused.values()), refused


def _write_zero_rows(path):
    """A Parquet file with the archive's schema and valid-looking metadata but no rows."""
    table = pq.read_table(path)
    empty = table.slice(0, 0)
    raw = json.loads(pq.read_schema(path).metadata[F.METADATA_KEY])
    raw["num_states"] = 0
    _rewrite(path, empty, json.dumps(raw, sort_keys=True))


@pytest.mark.parametrize(
    "damage, expected",
    [
        (lambda p: open(p, "wb").close(), r"empty \(0 bytes\)"),
        (lambda p: open(p, "r+b").truncate(len(open(p, "rb").read()) // 2), "not a readable Parquet file"),
        (lambda p: _overwrite(p, 0, b"XXXX"), "does not start with Parquet's magic"),
        (lambda p: _overwrite(p, -4, b"XXXX"), "not a readable Parquet file"),
        (lambda p: open(p, "wb").write(b"not parquet at all\n" * 10), "magic bytes"),
        (lambda p: pq.write_table(pa.table({"x": [1, 2]}), p), "without rllib_sipo metadata"),
        (_write_zero_rows, "holds 0 states"),
    ],
    ids=["0-byte", "truncated", "wrong-head-magic", "wrong-tail-magic", "text-file", "foreign-parquet", "0-rows"],
)
def test_unreadable_archives_are_archive_errors_naming_file_policy_and_fix(archive, damage, expected):
    damage(archive)
    with pytest.raises(ArchiveError, match=expected) as error:
        read_archive(archive)
    _assert_names_file_policy_fix(error, archive)


def _overwrite(path, offset, data):
    with open(path, "r+b") as handle:
        handle.seek(offset, 2 if offset < 0 else 0)
        handle.write(data)


def test_missing_archive_and_directory(tmp_path):
    missing = str(tmp_path / "archive_3.parquet")
    with pytest.raises(ArchiveNotFoundError, match=r"\(policy 3\) does not exist") as error:
        read_archive(missing)
    assert isinstance(error.value, FileNotFoundError) and isinstance(error.value, ArchiveError)
    with pytest.raises(ArchiveError, match="is a directory") as error:
        read_archive_metadata(str(tmp_path))


def _write_format_1(path, observation_delta=0.0):
    """An archive as rllib-sipo's format 1 wrote it: checksum over five columns, no footer digest."""
    path_2 = f"{path}.{observation_delta}.v2"
    meta, _ = _write(path_2)
    table = pq.read_table(path_2)
    digest = hashlib.sha256()
    for name in ("episode_id", "timestep", "reward", "is_last", "features"):
        column = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(column.type):
            column = column.values
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(column.to_numpy(zero_copy_only=False)).tobytes())
    v1 = dataclasses.replace(meta, format_version=1, checksum=digest.hexdigest())
    if observation_delta:
        index = table.column_names.index("observation")
        table = table.set_column(index, "observation", _changed(table.column("observation")))
    pq.write_table(table.replace_schema_metadata({F.METADATA_KEY: v1.to_json().encode()}), str(path))
    return v1


def test_format_1_archives_stay_readable_with_their_five_column_checksum(tmp_path):
    path = str(tmp_path / "archive_1.parquet")
    v1 = _write_format_1(path)
    archive = read_archive(path)
    assert archive.metadata == v1 and archive.metadata.format_version == 1
    table = pq.read_table(path)
    index = table.column_names.index("reward")
    pq.write_table(
        table.set_column(index, "reward", _changed(table.column("reward"))).replace_schema_metadata(
            table.schema.metadata
        ),
        path,
    )
    with pytest.raises(ArchiveError, match=r"fails its checksum \(format 1\)"):
        read_archive(path)
    # What format 1 never covered stays uncovered for its files (documented in the format's docstring).
    _write_format_1(path, observation_delta=1.0)
    read_archive(path)


def test_archives_on_a_file_uri_roundtrip_and_refuse_damage(tmp_path):
    uri = f"file://{tmp_path}/uri/archive_2.parquet"
    meta, features = _write(uri, policy_index=2)
    np.testing.assert_array_equal(read_archive(uri).features, features)
    assert read_archive_metadata(uri) == meta
    with pytest.raises(FileExistsError, match="never overwritten"):
        _write(uri, policy_index=2)
    open(f"{tmp_path}/uri/archive_2.parquet", "r+b").truncate(100)
    with pytest.raises(ArchiveError, match="policy 2") as error:
        read_archive(uri)
    assert uri in str(error.value)
    with pytest.raises(ArchiveNotFoundError):
        read_archive(f"file://{tmp_path}/uri/archive_9.parquet")
