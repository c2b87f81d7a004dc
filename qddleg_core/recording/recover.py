"""Salvage a recording interrupted by SIGKILL, a crash or a power cut, or whose files were cut.

An MCAP file only gets its index and footer when it is closed; readers refuse a file without
them, or one cut short later (a copy that ran out of space, a file system that lost its end).
:func:`salvage_mcap` walks the data section record by record and keeps every schema, channel
and message up to the last *complete* chunk (a chunk cut short is dropped). Of a sqlite3 file
every committed message row whose page survived is kept, page by page, past missing or cut
pages (:func:`salvage_sqlite3`).

:func:`recover_bag` checks every storage file of a bag folder -- the files ``metadata.yaml``
lists, the ``_partial_<i>/`` file being written, files it does not list -- whatever the
metadata says: an intact file is kept as it is, a damaged one is rewritten from its salvage
(the CDR bytes unchanged), a listed file that is gone is dropped, and ``metadata.yaml`` is
rewritten from what the files now hold (as rosbags reads them). Given one storage file, it
recovers the bag the file belongs to, or repairs a file that belongs to none in place.
"""

from __future__ import annotations

import io
import re
import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, BinaryIO

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from qddleg_core.recording.bag import PARTIAL_PREFIX, ROSBAG2_VERSION, RecordingError
from qddleg_core.recording.metadata import compose_metadata, read_metadata, write_metadata
from qddleg_core.recording.types import typestore_for

MCAP_MAGIC = b"\x89MCAP0\r\n"
MCAP_FOOTER_START = b"\x02" + struct.pack("<Q", 20)  # footer opcode and its fixed length
SQLITE_MAGIC = b"SQLite format 3\x00"
STORAGE_SUFFIXES = {".mcap": "mcap", ".db3": "sqlite3"}
"""Storage file suffix -> rosbag2 storage identifier."""
RECOVERING_PREFIX = "_recovering_"


@dataclass
class SalvagedTopic:
    """A channel found in a damaged file."""

    topic: str
    msgtype: str
    definition: str
    offered_qos_profiles: str


@dataclass
class Salvage:
    """What could be read from a damaged storage file.

    Attributes:
        topics: Channel id -> topic.
        messages: ``(channel id, log time ns, CDR bytes)`` in file order.
        complete_chunks: Chunks read completely (MCAP).
        truncated: Whether data had to be left out (MCAP: the file ended inside a record;
            sqlite3: pages are missing or damaged).
    """

    topics: dict[int, SalvagedTopic] = field(default_factory=dict)
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)
    complete_chunks: int = 0
    truncated: bool = False


@dataclass(frozen=True)
class RecoveryResult:
    """Outcome of :func:`recover_bag`.

    Attributes:
        bag_dir: The recording folder (now readable by rosbag2 tools), or the storage file
            repaired alone.
        recovered_files: Files rewritten from damaged or partial data.
        messages_recovered: Messages in those files.
        truncated: Whether the end of a damaged file had to be dropped (a cut chunk or page).
        files: Every file of the bag after recovery (as ``metadata.yaml`` lists them).
        message_count: Messages in the whole bag after recovery.
        dropped_files: Files the old ``metadata.yaml`` listed that no longer exist.
    """

    bag_dir: Path
    recovered_files: tuple[str, ...]
    messages_recovered: int
    truncated: bool
    files: tuple[str, ...] = ()
    message_count: int = 0
    dropped_files: tuple[str, ...] = ()


def _read(stream: BinaryIO, size: int) -> bytes:
    data = stream.read(size)
    if len(data) != size:
        raise EOFError
    return data


def _string(stream: BinaryIO) -> str:
    (length,) = struct.unpack("<I", _read(stream, 4))
    return _read(stream, length).decode()


def _records(stream: BinaryIO) -> Any:
    """Yield ``(opcode, body)`` until the stream ends; EOFError on a cut-short record."""
    while True:
        opcode_byte = stream.read(1)
        if not opcode_byte:
            return
        (length,) = struct.unpack("<Q", _read(stream, 8))
        yield opcode_byte[0], _read(stream, length)


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        try:
            from compression import zstd
        except ImportError:
            from backports import zstd
        return bytes(zstd.decompress(data))
    if compression == "lz4":
        import lz4.frame

        return bytes(lz4.frame.decompress(data))
    raise RecordingError(f"unsupported MCAP chunk compression {compression!r}")


def _parse(opcode: int, body: bytes, schemas: dict[int, tuple[str, str]], out: Salvage) -> None:
    record = io.BytesIO(body)
    if opcode == 0x03:  # schema
        (schema_id,) = struct.unpack("<H", _read(record, 2))
        name = _string(record)
        _string(record)  # encoding
        (length,) = struct.unpack("<I", _read(record, 4))
        schemas[schema_id] = (name, _read(record, length).decode())
    elif opcode == 0x04:  # channel
        channel_id, schema_id = struct.unpack("<HH", _read(record, 4))
        topic = _string(record)
        _string(record)  # message encoding
        (map_length,) = struct.unpack("<I", _read(record, 4))
        metadata = io.BytesIO(_read(record, map_length))
        qos = ""
        while metadata.tell() < map_length:
            key, value = _string(metadata), _string(metadata)
            if key == "offered_qos_profiles":
                qos = value
        name, text = schemas.get(schema_id, ("", ""))
        out.topics[channel_id] = SalvagedTopic(topic, name, text, qos)
    elif opcode == 0x05:  # message
        channel_id, _, log_time, _ = struct.unpack("<HIQQ", _read(record, 22))
        out.messages.append((channel_id, log_time, record.read()))
    elif opcode == 0x06:  # chunk
        _, _, size, _ = struct.unpack("<QQQI", _read(record, 28))
        compression = _string(record)
        (compressed_size,) = struct.unpack("<Q", _read(record, 8))
        inner = io.BytesIO(_decompress(compression, _read(record, compressed_size), size))
        for inner_opcode, inner_body in _records(inner):
            _parse(inner_opcode, inner_body, schemas, out)
        out.complete_chunks += 1


def salvage_mcap(path: Path) -> Salvage:
    """Read an MCAP file without relying on its summary, up to the last complete record.

    Raises:
        RecordingError: not an MCAP file (a file cut inside its magic is an empty salvage).
    """
    out = Salvage()
    schemas: dict[int, tuple[str, str]] = {}
    with open(path, "rb") as stream:
        magic = stream.read(8)
        if magic != MCAP_MAGIC:
            if MCAP_MAGIC.startswith(magic):  # cut inside the magic: nothing left to read
                out.truncated = True
                return out
            raise RecordingError(f"{path} is not an MCAP file")
        try:
            for opcode, body in _records(stream):
                if opcode == 0x02:  # footer: file is complete
                    break
                # parse a chunk into a scratch salvage first so a corrupt chunk adds nothing
                scratch = Salvage(topics=dict(out.topics))
                scratch_schemas = dict(schemas)
                _parse(opcode, body, scratch_schemas, scratch)
                out.topics, schemas = scratch.topics, scratch_schemas
                out.messages.extend(scratch.messages)
                out.complete_chunks += scratch.complete_chunks
        except (EOFError, struct.error, UnicodeDecodeError, RecordingError):
            out.truncated = True
        except Exception:  # noqa: BLE001 - e.g. a chunk whose compressed bytes are cut
            out.truncated = True
    return out


def salvage_sqlite3(path: Path) -> Salvage:
    """Read a rosbag2 sqlite3 file; of a damaged one every row whose pages survived.

    Works on a scratch copy (the original is not touched): a hot ``-journal`` (a kill during a
    transaction) is rolled back as sqlite would on any open; a cut last page is dropped. The
    topics and definitions are read through sqlite (their pages come first in the file); the
    messages page by page (:func:`_sqlite3_message_rows`), so a missing interior page of the
    messages b-tree does not hide the leaves below it. A file cut inside its first pages (the
    schema and topic tables, a few kB) gives nothing.
    """
    path = Path(path)
    out = Salvage()
    with tempfile.TemporaryDirectory(prefix=RECOVERING_PREFIX, dir=path.parent) as scratch:
        copy = Path(scratch) / path.name
        shutil.copyfile(path, copy)
        for side in ("-journal", "-wal"):
            if path.with_name(path.name + side).exists():
                shutil.copyfile(path.with_name(path.name + side), copy.with_name(copy.name + side))
        _settle_sqlite3(copy)
        layout = _prepare_sqlite3_copy(copy)
        if layout is None:
            out.truncated = True
            return out
        page_size, usable, pages = layout
        connection = sqlite3.connect(f"file:{copy}?mode=ro", uri=True)
        try:
            try:
                definitions = dict(connection.execute(
                    "SELECT topic_type, encoded_message_definition FROM message_definitions"))
            except sqlite3.OperationalError:  # schema before message_definitions (pre-Iron)
                definitions = {}
            for topic_id, name, msgtype, qos in connection.execute(
                "SELECT id, name, type, offered_qos_profiles FROM topics"
            ):
                out.topics[topic_id] = SalvagedTopic(
                    name, msgtype, definitions.get(msgtype, ""), qos)
        except sqlite3.DatabaseError:
            connection.close()
            out.truncated = True
            return out
        try:
            complete = connection.execute("PRAGMA quick_check").fetchone() == ("ok",)
        except sqlite3.DatabaseError:
            complete = False
        finally:
            connection.close()
        with open(copy, "rb") as handle:
            rows = _sqlite3_message_rows(handle.read(), page_size, usable, pages)
    out.truncated = not complete
    out.messages = [rows[rowid] for rowid in sorted(rows)]
    return out


def _settle_sqlite3(path: Path) -> None:
    """Open ``path`` read-write once, so sqlite rolls a hot journal back (or replays a WAL)."""
    try:
        connection = sqlite3.connect(path)
        try:
            connection.execute("PRAGMA user_version").fetchall()
        finally:
            connection.close()
    except sqlite3.DatabaseError:
        pass  # damaged beyond that: the pages are read as they are


def _prepare_sqlite3_copy(path: Path) -> tuple[int, int, int] | None:
    """Make a cut copy openable: drop a cut last page, clear the header's page count (sqlite
    then sizes the database by the file) and pad zero pages up to the highest root page of
    the schema, so the tables whose pages are there can be queried.

    Returns:
        ``(page size, usable bytes per page, pages on disk)``, or None if the header is gone.
    """
    with open(path, "r+b") as handle:
        header = handle.read(100)
        if len(header) < 100 or not header.startswith(SQLITE_MAGIC):
            return None
        page_size = _sqlite3_page_size(header)
        usable = page_size - header[20]
        pages = path.stat().st_size // page_size
        if pages == 0:
            return None
        handle.truncate(pages * page_size)
        handle.seek(28)
        handle.write(b"\x00\x00\x00\x00")
        handle.seek(0)
        first = handle.read(page_size)
        roots = [row[3] for row in _leaf_records(first, 1, usable, lambda number: None)
                 if len(row) == 5 and isinstance(row[3], int)]
        if roots and max(roots) > pages:
            handle.seek(pages * page_size)
            handle.write(bytes(page_size * (max(roots) - pages)))
    return page_size, usable, pages


def _sqlite3_page_size(header: bytes) -> int:
    """The page size in a sqlite3 file header (stored as 1 for 65536)."""
    (page_size,) = struct.unpack(">H", header[16:18])
    return 65536 if page_size == 1 else int(page_size)


def _varint(buffer: bytes, position: int) -> tuple[int, int]:
    """sqlite's big-endian variable-length integer at ``position``: (value, next position)."""
    value = 0
    for offset in range(8):
        byte = buffer[position + offset]
        value = (value << 7) | (byte & 0x7F)
        if byte < 0x80:
            return value, position + offset + 1
    return (value << 8) | buffer[position + 8], position + 9


def _record(payload: bytes) -> list[Any]:
    """The column values of one sqlite record (the row's payload)."""
    header_size, position = _varint(payload, 0)
    kinds = []
    while position < header_size:
        kind, position = _varint(payload, position)
        kinds.append(kind)
    values: list[Any] = []
    position = header_size
    for kind in kinds:
        if kind in (0, 8, 9):
            values.append(None if kind == 0 else kind - 8)
            continue
        if 1 <= kind <= 6:
            size = (1, 2, 3, 4, 6, 8)[kind - 1]
            values.append(int.from_bytes(payload[position:position + size], "big", signed=True))
        elif kind == 7:
            size = 8
            values.append(struct.unpack(">d", payload[position:position + size])[0])
        elif kind >= 12:
            size = (kind - 12) // 2
            raw = bytes(payload[position:position + size])
            values.append(raw if kind % 2 == 0 else raw.decode())
        else:
            raise ValueError(f"serial type {kind} is reserved")
        position += size
    if position > len(payload):
        raise ValueError("record runs past its payload")
    return values


def _leaf_records(page: bytes, number: int, usable: int, page_of: Callable[[int], bytes | None],
                  rowids: list[int] | None = None) -> list[list[Any]]:
    """The records of a table b-tree leaf page (empty for any other page); a record whose
    payload or overflow chain is damaged or missing is left out.

    ``page_of`` gives a page by number (None if it is not on disk); ``rowids`` collects the
    row ids of the records returned.
    """
    head = 100 if number == 1 else 0
    if page[head] != 0x0D:
        return []
    (cells,) = struct.unpack(">H", page[head + 3:head + 5])
    limit = usable - 35
    minimum = (usable - 12) * 32 // 255 - 23
    records = []
    for index in range(cells):
        try:
            (cell,) = struct.unpack(">H", page[head + 8 + 2 * index:head + 10 + 2 * index])
            size, position = _varint(page, cell)
            rowid, position = _varint(page, position)
            local = size if size <= limit else minimum + (size - minimum) % (usable - 4)
            if local > limit:
                local = minimum
            payload = bytearray(page[position:position + local])
            if local < size:
                (next_page,) = struct.unpack(">I", page[position + local:position + local + 4])
                seen = set()
                while len(payload) < size:
                    chunk = None if next_page in seen else page_of(next_page)
                    if chunk is None:
                        raise ValueError("overflow chain broken")
                    seen.add(next_page)
                    (following,) = struct.unpack(">I", chunk[:4])
                    payload += chunk[4:min(usable, 4 + size - len(payload))]
                    next_page = following
            records.append(_record(bytes(payload)))
            if rowids is not None:
                rowids.append(rowid)
        except (IndexError, ValueError, struct.error, UnicodeDecodeError):
            continue
    return records


def _sqlite3_message_rows(image: bytes, page_size: int, usable: int,
                          pages: int) -> dict[int, tuple[int, int, bytes]]:
    """Row id -> (topic id, timestamp, data) of every rosbag2 ``messages`` row stored whole in
    the pages of ``image``, found by a scan of the table leaf pages (a ``messages`` record is
    ``(id, topic_id INTEGER, timestamp INTEGER, data BLOB)``; no other rosbag2 table has
    that shape), whatever is left of the b-tree above them."""

    def page_of(number: int) -> bytes | None:
        if not 1 <= number <= pages:
            return None
        return image[(number - 1) * page_size:number * page_size]

    rows: dict[int, tuple[int, int, bytes]] = {}
    for number in range(1, pages + 1):
        rowids: list[int] = []
        page = page_of(number)
        assert page is not None
        records = _leaf_records(page, number, usable, page_of, rowids)
        for rowid, values in zip(rowids, records, strict=True):
            if (len(values) == 4 and values[0] is None and isinstance(values[1], int)
                    and isinstance(values[2], int) and isinstance(values[3], bytes)):
                rows[rowid] = (values[1], values[2], values[3])
    return rows


@lru_cache(maxsize=256)
def _rihs01(msgtype: str, definition: str) -> str:
    """The RIHS01 type hash of a definition stored in a bag ('' if it cannot be hashed)."""
    if not definition:
        return ""
    try:
        return str(typestore_for({msgtype: definition}).hash_rihs01(msgtype))
    except Exception:  # noqa: BLE001 - keep the data even if its type cannot be hashed
        return ""


def _rewrite(salvage: Salvage, staging: Path, storage: str) -> Path:
    """Write the salvaged messages into a new file in ``staging``; return the file."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(staging, version=ROSBAG2_VERSION, storage_plugin=plugin)
    writer.open()
    connections = {}
    for channel_id, topic in salvage.topics.items():
        connections[channel_id] = writer.add_connection(
            topic.topic,
            topic.msgtype,
            msgdef=topic.definition,
            rihs01=_rihs01(topic.msgtype, topic.definition),
            offered_qos_profiles=parse_qos(topic.offered_qos_profiles),
        )
    for channel_id, stamp, data in salvage.messages:
        if channel_id in connections:
            writer.write(connections[channel_id], stamp, data)
    writer.close()
    return staging / str(read_metadata(staging)["relative_file_paths"][0])


def storage_file_complete(path: Path) -> bool:
    """A cheap test whether a storage file was finished and is whole.

    MCAP: the header magic, and the footer record and end magic at the end. sqlite3: the
    header, a file at least as long as the header's page count says, no ``-journal`` or
    ``-wal`` beside it. (:func:`recover_bag` also reads every file it keeps.)
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        with open(path, "rb") as handle:
            head = handle.read(100)
            if path.suffix == ".mcap":
                if size < 8 + 37 or head[:8] != MCAP_MAGIC:
                    return False
                handle.seek(size - 37)
                tail = handle.read(37)
                return tail[:9] == MCAP_FOOTER_START and tail[-8:] == MCAP_MAGIC
    except OSError:
        return False
    if path.suffix != ".db3" or len(head) < 100 or not head.startswith(SQLITE_MAGIC):
        return False
    if any(path.with_name(path.name + side).exists() for side in ("-journal", "-wal")):
        return False
    page_size = _sqlite3_page_size(head)
    (pages,) = struct.unpack(">I", head[28:32])
    return size % page_size == 0 and size >= pages * page_size


def _describe(path: Path, name: str, hashes: dict[tuple[str, str], str]) -> dict[str, Any]:
    """The single-file ``rosbag2_bagfile_information`` of ``path`` as rosbags reads it.

    Raises:
        Exception: whatever the reader raises for a file it cannot read.
    """
    storage = STORAGE_SUFFIXES[path.suffix]
    with Reader(path) as reader:
        count = int(reader.message_count)
        start = int(reader.start_time) if count else 0
        duration = int(reader.end_time) - 1 - start if count else 0  # end_time: last + 1 ns
        topics = [
            {
                "topic_metadata": {
                    "name": c.topic,
                    "type": c.msgtype,
                    "serialization_format": getattr(c.ext, "serialization_format", "cdr"),
                    "offered_qos_profiles": dump_qos_v9(
                        list(getattr(c.ext, "offered_qos_profiles", []))
                    ),
                    "type_description_hash": (
                        c.digest
                        or _rihs01(c.msgtype, c.msgdef.data)
                        or hashes.get((c.topic, c.msgtype), "")
                    ),
                },
                "message_count": int(c.msgcount),
            }
            for c in reader.connections
        ]
    span = {"starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": duration}}
    return {
        "version": ROSBAG2_VERSION,
        "storage_identifier": storage,
        "relative_file_paths": [name],
        **span,
        "message_count": count,
        "topics_with_message_count": topics,
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": name, **span, "message_count": count}],
        "custom_data": None,
    }


def _intact(path: Path, name: str, hashes: dict[tuple[str, str], str]) -> dict[str, Any] | None:
    """:func:`_describe` of a whole, readable file; None for a damaged one."""
    if not storage_file_complete(path):
        return None
    try:
        if path.suffix == ".db3":
            connection = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
            try:
                if connection.execute("PRAGMA quick_check").fetchone() != ("ok",):
                    return None
            finally:
                connection.close()
        return _describe(path, name, hashes)
    except Exception:  # noqa: BLE001 - any reader error: the file needs salvaging
        return None


def _check_salvageable(path: Path) -> None:
    """Raise RecordingError for a file that is no MCAP/sqlite3 file at all (before any change)."""
    magic = MCAP_MAGIC if path.suffix == ".mcap" else SQLITE_MAGIC
    with open(path, "rb") as handle:
        head = handle.read(len(magic))
    if head != magic and not magic.startswith(head):
        kind = "an MCAP" if path.suffix == ".mcap" else "a sqlite3"
        raise RecordingError(f"{path} is not {kind} file; nothing was changed")


def _repair(source: Path, target: Path) -> Salvage:
    """Salvage ``source`` and write it as a proper file at ``target`` (replacing it)."""
    storage = STORAGE_SUFFIXES[source.suffix]
    salvage = salvage_mcap(source) if storage == "mcap" else salvage_sqlite3(source)
    staging = target.parent / f"{RECOVERING_PREFIX}{target.stem}"
    if staging.exists():
        shutil.rmtree(staging)
    written = _rewrite(salvage, staging, storage)
    shutil.move(str(written), str(target))  # a rename: the old file is replaced in one step
    shutil.rmtree(staging)
    if source != target:
        source.unlink()
    return salvage


def _remove(path: Path) -> None:
    if path.is_dir():
        shutil.rmtree(path)
    else:
        path.unlink()


def _natural(name: str) -> list[Any]:
    """Sort key putting ``bag_10.mcap`` after ``bag_9.mcap``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def needs_recovery(path: Path) -> bool:
    """Whether a bag folder (or storage file) looks unfinished or damaged.

    A folder: an unfinished ``_partial_*`` file, no (readable) ``metadata.yaml``, a listed file
    that is missing or fails :func:`storage_file_complete`, or a storage file it does not list.
    """
    path = Path(path)
    if path.is_file():
        return path.suffix in STORAGE_SUFFIXES and not storage_file_complete(path)
    if not path.is_dir():
        return False
    if any(path.glob(f"{PARTIAL_PREFIX}*")) or not (path / "metadata.yaml").exists():
        return True
    try:
        listed = [str(name) for name in read_metadata(path)["relative_file_paths"]]
    except Exception:  # noqa: BLE001 - unreadable metadata
        return True
    if any(not storage_file_complete(path / name) for name in listed
           if Path(name).suffix in STORAGE_SUFFIXES):  # (e.g. .mcap.zstd: not judged here)
        return True
    return any(
        f.suffix in STORAGE_SUFFIXES and f.name not in listed for f in path.iterdir()
    )


def recover_bag(path: Path | str) -> RecoveryResult:
    """Make an interrupted or damaged recording readable; rewrite its ``metadata.yaml``.

    Every storage file of the folder is checked, whatever ``metadata.yaml`` says: the files it
    lists, the ``_partial_<i>/`` files of :class:`qddleg_core.recording.BagRecorder`, and
    ``.mcap``/``.db3`` files it does not list (e.g. ``ros2 bag record`` killed with SIGKILL).
    Intact files stay as they are; damaged ones are rewritten from every complete chunk
    (sqlite3: every intact row); ``metadata.yaml`` then describes exactly what the files hold
    (files, message counts per topic and per file, start and duration).

    Args:
        path: The bag folder, or one ``.mcap``/``.db3`` file: a file of a bag (its folder has a
            ``metadata.yaml``, or it is a ``_partial_`` file) recovers that bag; any other
            file is repaired alone, in place, without writing metadata.

    Returns:
        What was recovered.

    Raises:
        RecordingError: nothing to recover from, or a file is no MCAP/sqlite3 file at all.
    """
    path = Path(path)
    if path.is_file():
        if path.suffix not in STORAGE_SUFFIXES:
            raise RecordingError(f"{path} is not an .mcap or .db3 file")
        if path.parent.name.startswith(PARTIAL_PREFIX):
            return _recover_folder(path.parent.parent)
        if (path.parent / "metadata.yaml").exists():
            return _recover_folder(path.parent)
        return _recover_file(path)
    if not path.is_dir():
        raise RecordingError(f"{path} is not a bag folder")
    return _recover_folder(path)


def _recover_file(path: Path) -> RecoveryResult:
    info = _intact(path, path.name, {})
    if info is None:
        _check_salvageable(path)
        salvage = _repair(path, path)
        info = _describe(path, path.name, {})
        return RecoveryResult(path, (path.name,), info["message_count"], salvage.truncated,
                              (path.name,), info["message_count"])
    return RecoveryResult(path, (), 0, False, (path.name,), info["message_count"])


def _recover_folder(bag_dir: Path) -> RecoveryResult:
    old: dict[str, Any] | None = None
    if (bag_dir / "metadata.yaml").exists():
        try:
            old = read_metadata(bag_dir)
        except Exception:  # noqa: BLE001 - unreadable metadata is rebuilt from the files
            old = None
    listed = [str(name) for name in (old or {}).get("relative_file_paths", [])]
    for name in listed:
        if Path(name).suffix not in STORAGE_SUFFIXES:
            raise RecordingError(f"{bag_dir / name}: only .mcap and .db3 files can be recovered")
    hashes = {
        (e["topic_metadata"]["name"], e["topic_metadata"]["type"]):
            str(e["topic_metadata"].get("type_description_hash", ""))
        for e in (old or {}).get("topics_with_message_count", [])
    }
    for stale in bag_dir.glob(f"{RECOVERING_PREFIX}*"):  # an interrupted earlier recovery
        _remove(stale)
    sources: dict[str, Path] = {}
    dropped = tuple(name for name in listed if not (bag_dir / name).is_file())
    sources.update((name, bag_dir / name) for name in listed if name not in dropped)
    for partial in sorted(bag_dir.glob(f"{PARTIAL_PREFIX}*"), key=lambda p: _natural(p.name)):
        index = partial.name[len(PARTIAL_PREFIX):]
        for storage_file in sorted(partial.iterdir()) if partial.is_dir() else []:
            if storage_file.suffix in STORAGE_SUFFIXES:
                name = f"{bag_dir.name}_{index}{storage_file.suffix}"
                while name in sources or (bag_dir / name).exists():
                    name = f"{Path(name).stem}_recovered{storage_file.suffix}"
                sources[name] = storage_file
    for storage_file in sorted(bag_dir.iterdir()):
        if storage_file.suffix in STORAGE_SUFFIXES and storage_file.is_file():
            sources.setdefault(storage_file.name, storage_file)
    if not sources:
        raise RecordingError(f"{bag_dir} holds no .mcap or .db3 file")
    order = sorted(sources, key=_natural)
    intact = {name: _intact(sources[name], name, hashes) for name in order}
    for name in order:  # refuse before changing anything
        if intact[name] is None:
            _check_salvageable(sources[name])
    files: list[dict[str, Any]] = []
    recovered: list[str] = []
    count = 0
    truncated = False
    for name in order:
        source, target = sources[name], bag_dir / name
        info = intact[name]
        if info is None:
            salvage = _repair(source, target)
            truncated = truncated or salvage.truncated
            info = _describe(target, name, hashes)
            recovered.append(name)
            count += int(info["message_count"])
        elif source != target:  # a finished file still in its _partial_ folder
            shutil.move(str(source), str(target))
        files.append(info)
    for partial in bag_dir.glob(f"{PARTIAL_PREFIX}*"):
        _remove(partial)
    metadata = compose_metadata(files)
    for key in ("compression_format", "compression_mode", "custom_data"):
        if old is not None and old.get(key):
            metadata[key] = old[key]
    write_metadata(bag_dir, metadata)
    return RecoveryResult(bag_dir, tuple(recovered), count, truncated, tuple(order),
                          int(metadata["message_count"]), dropped)
