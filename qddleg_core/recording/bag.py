"""A rosbag2 recorder over ``rosbags``: raw CDR in, MCAP or sqlite3 bags out, on its own thread.

Layout of one recording (``output_dir/<prefix>_<UTC timestamp>/``)::

    qddleg_20261214T003012Z/
        metadata.yaml                    # rosbag2 version 9, lists every finished file
        qddleg_20261214T003012Z_0.mcap   # finished splits
        qddleg_20261214T003012Z_1.mcap
        _partial_2/_partial_2.mcap       # the file being written (rosbags names a storage
                                         # file after its folder); moved up when it closes

``metadata.yaml`` is rewritten every time a split closes, so a recording killed with SIGKILL
still has valid metadata for its finished files; :func:`qddleg_core.recording.recover_bag`
salvages the ``_partial_*`` file (MCAP: up to its last complete chunk; sqlite3: up to its last
commit) and completes the metadata.

Crash safety: the writer thread closes the pending MCAP chunk (and flushes the file) every
``flush_period_s``, or commits the sqlite3 transaction, so a kill -9 loses at most that much
data.
"""

from __future__ import annotations

import collections
import errno
import os
import queue
import shutil
import threading
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer

from qddleg_core.recording.metadata import compose_metadata, read_metadata, write_metadata
from qddleg_core.recording.types import MessageDefinition, message_definition

STORAGES = ("mcap", "sqlite3")
ROSBAG2_VERSION: Literal[9] = 9
PARTIAL_PREFIX = "_partial_"


class RecordingError(RuntimeError):
    """A recording cannot start or continue (unwritable path, full disk, bad settings)."""


@dataclass(frozen=True)
class TopicSpec:
    """A topic to record.

    Attributes:
        topic: Topic name.
        msgtype: ROS 2 type name, e.g. ``"sensor_msgs/msg/JointState"``.
        definition: Message definition stored in the bag (default: looked up by type).
        offered_qos: QoS profiles of the publishers (stored as ``offered_qos_profiles``).
    """

    topic: str
    msgtype: str
    definition: MessageDefinition | None = None
    offered_qos: tuple[Qos, ...] = ()


@dataclass
class RecorderStats:
    """Counters of a recording (read from any thread; written by the writer thread)."""

    path: str = ""
    messages_received: int = 0
    messages_written: int = 0
    dropped_queue_full: int = 0
    dropped_by_writer: int = 0
    bytes_written: int = 0
    files_closed: int = 0
    errors: int = 0
    last_error: str = ""
    per_topic: dict[str, int] = field(default_factory=dict)

    @property
    def messages_dropped(self) -> int:
        """Messages received but not written (queue full, unknown topic, writer failed)."""
        return self.dropped_queue_full + self.dropped_by_writer


def bag_name(prefix: str, when: datetime | None = None) -> str:
    """Folder name ``<prefix>_<YYYYmmddTHHMMSS>Z`` (UTC) of a new recording."""
    when = when or datetime.now(UTC)
    return f"{prefix}_{when.astimezone(UTC).strftime('%Y%m%dT%H%M%S')}Z"


def check_writable(directory: Path) -> None:
    """Create ``directory`` if needed and prove a file can be written there.

    Raises:
        RecordingError: with the path and the operating system's reason.
    """
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".qddleg_write_probe_{os.getpid()}"
        with open(probe, "wb") as handle:
            handle.write(b"\0" * 4096)
            handle.flush()
            os.fsync(handle.fileno())
        probe.unlink()
    except OSError as error:
        reason = error.strerror or str(error)
        if error.errno == errno.ENOSPC:
            reason = "no space left on device"
        raise RecordingError(f"cannot write bags to {directory}: {reason}") from error


_STOP = object()
WRITER_PERIOD_S = 0.01
"""The writer thread drains the queue this often (batches instead of a wake-up per message)."""


class BagRecorder:
    """Records raw CDR messages into a rosbag2 bag on a background thread.

    Usage::

        recorder = BagRecorder(Path("bags"), storage="mcap")
        path = recorder.start()                 # raises RecordingError if unwritable
        recorder.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
        recorder.write("/joint_states", stamp_ns, cdr_bytes)   # never blocks
        recorder.stop()                         # drains the queue, writes metadata.yaml

    ``write`` only appends to a bounded queue: when the queue is full (the disk is slower
    than the message stream for longer than the queue covers) the message is counted as
    dropped instead of stalling the caller.
    """

    def __init__(
        self,
        output_dir: Path | str,
        storage: str = "mcap",
        split_size_bytes: int = 0,
        split_duration_s: float = 0.0,
        queue_depth: int = 100_000,
        prefix: str = "qddleg",
        flush_period_s: float = 1.0,
    ) -> None:
        """Configure (nothing is created until :meth:`start`).

        Args:
            output_dir: Folder the recording folders are created in.
            storage: ``"mcap"`` or ``"sqlite3"``.
            split_size_bytes: Start a new file after this many bytes (0: never).
            split_duration_s: Start a new file after this much message time (0: never).
            queue_depth: Messages buffered between the caller and the writer thread.
            prefix: Start of the recording folder's name.
            flush_period_s: Wall time between chunk closes / commits (bounds kill -9 loss).

        Raises:
            RecordingError: invalid settings.
        """
        if storage not in STORAGES:
            raise RecordingError(f"storage {storage!r} is not one of {list(STORAGES)}")
        if split_size_bytes < 0 or split_duration_s < 0:
            raise RecordingError("split size and duration must be >= 0 (0 disables)")
        if queue_depth < 1:
            raise RecordingError("queue depth must be >= 1")
        if flush_period_s <= 0:
            raise RecordingError("flush period must be > 0")
        self.output_dir = Path(output_dir)
        self.storage = storage
        self.split_size_bytes = int(split_size_bytes)
        self.split_duration_ns = int(split_duration_s * 1e9)
        self.queue_depth = int(queue_depth)
        self.prefix = prefix
        self.flush_period_s = flush_period_s
        self.stats = RecorderStats()
        self.path: Path | None = None
        # A deque between the callers and the writer thread: appending is one atomic call (no
        # lock, no wake-up per message); the writer drains it every WRITER_PERIOD_S.
        self._queue: collections.deque[Any] = collections.deque()
        self._wake = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._topics: dict[str, TopicSpec] = {}
        self._failed = threading.Event()
        # writer-thread state
        self._writer: Writer | None = None
        self._connections: dict[str, Any] = {}
        self._split_index = 0
        self._split_bytes = 0
        self._split_start_ns: int | None = None
        self._file_metadata: list[dict[str, Any]] = []
        self._last_flush = 0.0

    # --- caller side --------------------------------------------------------------------

    @property
    def recording(self) -> bool:
        """Whether a recording is running (started and not stopped or failed)."""
        return self._thread is not None and self._thread.is_alive() and not self._failed.is_set()

    @property
    def active(self) -> bool:
        """Whether :meth:`start` succeeded and :meth:`stop` was not called yet (even if failed)."""
        return self._thread is not None

    @property
    def failed(self) -> bool:
        """Whether the writer hit an error (see ``stats.last_error``)."""
        return self._failed.is_set()

    def start(self, name: str | None = None) -> Path:
        """Create the recording folder and open its first file.

        Args:
            name: Folder name (default :func:`bag_name` of the prefix and the time).

        Returns:
            The recording folder.

        Raises:
            RecordingError: already recording, the folder exists, or it cannot be written.
        """
        if self._thread is not None:
            raise RecordingError("already recording; stop first")
        check_writable(self.output_dir)
        path = self.output_dir / (name or bag_name(self.prefix))
        suffix = 1
        while path.exists():
            path = self.output_dir / f"{name or bag_name(self.prefix)}_{suffix}"
            suffix += 1
        try:
            path.mkdir(parents=True)
        except OSError as error:
            raise RecordingError(f"cannot create {path}: {error.strerror or error}") from error
        self.path = path
        self.stats = RecorderStats(path=str(path))
        self._failed.clear()
        self._file_metadata = []
        self._split_index = 0
        self._queue = collections.deque()
        self._wake.clear()
        opened: queue.Queue[BaseException | None] = queue.Queue()
        self._thread = threading.Thread(
            target=self._run, args=(opened,), name="qddleg-bag-writer", daemon=True
        )
        self._thread.start()
        failure = opened.get()
        if failure is not None:
            self._thread.join()
            self._thread = None
            raise RecordingError(f"cannot open a bag in {path}: {failure}") from failure
        with self._lock:
            topics = list(self._topics.values())
        for spec in topics:
            self._queue.append(("topic", spec))
        return path

    def add_topic(self, spec: TopicSpec) -> None:
        """Declare a topic (kept across recordings; re-declaring the same topic is a no-op)."""
        if spec.definition is None:
            spec = TopicSpec(spec.topic, spec.msgtype, message_definition(spec.msgtype),
                             spec.offered_qos)
        with self._lock:
            if spec.topic in self._topics:
                return
            self._topics[spec.topic] = spec
        if self.recording:
            self._queue.append(("topic", spec))

    def topics(self) -> dict[str, TopicSpec]:
        """The declared topics."""
        with self._lock:
            return dict(self._topics)

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> bool:
        """Queue one serialized message; returns False (and counts a drop) if not queued."""
        if not self.recording:
            return False
        self.stats.messages_received += 1
        if len(self._queue) >= self.queue_depth:
            self.stats.dropped_queue_full += 1
            return False
        self._queue.append(("msg", topic, int(timestamp_ns), data))
        return True

    def queue_fill(self) -> int:
        """Messages waiting for the writer thread."""
        return len(self._queue)

    def stop(self, timeout_s: float = 30.0) -> Path | None:
        """Write what is queued, close the file, write ``metadata.yaml``; returns the folder.

        Raises:
            RecordingError: if the recording had failed (the folder keeps what was written).
        """
        thread, self._thread = self._thread, None
        if thread is None:
            return None
        self._queue.append(_STOP)
        self._wake.set()
        thread.join(timeout_s)
        if thread.is_alive():
            raise RecordingError(f"bag writer did not finish within {timeout_s} s")
        if self._failed.is_set():
            raise RecordingError(self.stats.last_error)
        return self.path

    # --- writer thread ------------------------------------------------------------------

    def _run(self, opened: queue.Queue[BaseException | None]) -> None:
        try:
            self._open_split()
        except Exception as error:  # noqa: BLE001 - reported to start()
            opened.put(error)
            return
        opened.put(None)
        self._last_flush = time.monotonic()
        while True:
            try:
                while self._queue:
                    item = self._queue.popleft()
                    if item is _STOP:
                        self._close_split(final=True)
                        return
                    self._handle(item)
                if time.monotonic() - self._last_flush >= self.flush_period_s:
                    self._flush()
            except Exception as error:  # noqa: BLE001 - a disk error must not kill the caller
                self._fail(error)
                self._drain_after_failure()
                return
            self._wake.wait(min(WRITER_PERIOD_S, self.flush_period_s / 2))

    def _handle(self, item: tuple[Any, ...]) -> None:
        if item[0] == "topic":
            self._add_connection(item[1])
            return
        _, topic, timestamp_ns, data = item
        connection = self._connections.get(topic)
        if connection is None:
            self.stats.dropped_by_writer += 1
            return
        if self._needs_split(timestamp_ns, len(data)):
            self._close_split(final=False)
            self._open_split()
            connection = self._connections[topic]
        assert self._writer is not None
        self._writer.write(connection, timestamp_ns, data)
        if self._split_start_ns is None:
            self._split_start_ns = timestamp_ns
        self._split_bytes += len(data) + 31  # MCAP message record overhead
        self.stats.messages_written += 1
        self.stats.bytes_written += len(data)
        self.stats.per_topic[topic] = self.stats.per_topic.get(topic, 0) + 1

    def _needs_split(self, timestamp_ns: int, size: int) -> bool:
        if self._split_start_ns is None:
            return False
        if self.split_size_bytes and self._split_bytes + size > self.split_size_bytes:
            return True
        elapsed_ns = timestamp_ns - self._split_start_ns
        return bool(self.split_duration_ns and elapsed_ns >= self.split_duration_ns)

    def _partial_dir(self) -> Path:
        assert self.path is not None
        return self.path / f"{PARTIAL_PREFIX}{self._split_index}"

    def _open_split(self) -> None:
        plugin = StoragePlugin.MCAP if self.storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(self._partial_dir(), version=ROSBAG2_VERSION, storage_plugin=plugin)
        writer.open()
        self._writer = writer
        self._connections = {}
        self._split_bytes = 0
        self._split_start_ns = None
        with self._lock:
            topics = list(self._topics.values())
        for spec in topics:
            self._add_connection(spec)

    def _add_connection(self, spec: TopicSpec) -> None:
        if spec.topic in self._connections or self._writer is None:
            return
        definition = spec.definition or message_definition(spec.msgtype)
        self._connections[spec.topic] = self._writer.add_connection(
            spec.topic,
            spec.msgtype,
            msgdef=definition.text,
            rihs01=definition.rihs01 or "",
            offered_qos_profiles=list(spec.offered_qos),
        )

    def _flush(self) -> None:
        """Make everything written so far survive a kill -9 of this process."""
        self._last_flush = time.monotonic()
        storage: Any = self._writer.storage if self._writer is not None else None
        if storage is None:
            return
        if self.storage == "mcap":
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        else:
            storage.conn.commit()

    def _close_split(self, final: bool) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        writer.close()
        partial = self._partial_dir()
        assert self.path is not None
        file_metadata = read_metadata(partial)
        final_files = []
        for name in file_metadata["relative_file_paths"]:
            target = f"{self.path.name}_{self._split_index}{Path(name).suffix}"
            shutil.move(str(partial / name), str(self.path / target))
            final_files.append(target)
        for entry in file_metadata["files"]:
            entry["path"] = final_files[0]
        file_metadata["relative_file_paths"] = final_files
        shutil.rmtree(partial)
        self._file_metadata.append(file_metadata)
        write_metadata(self.path, compose_metadata(self._file_metadata))
        self.stats.files_closed += 1
        self._split_index += 1

    def _fail(self, error: BaseException) -> None:
        reason = getattr(error, "strerror", None) or str(error)
        if isinstance(error, OSError) and error.errno == errno.ENOSPC:
            reason = "no space left on device"
        self.stats.errors += 1
        self.stats.last_error = f"bag writer failed ({self.path}): {reason}"
        self._failed.set()
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.abort()
            except Exception:  # noqa: BLE001, S110 - already failing
                pass

    def _drain_after_failure(self) -> None:
        while True:
            try:
                item = self._queue.popleft()
            except IndexError:
                return
            if isinstance(item, tuple) and item[0] == "msg":
                self.stats.dropped_by_writer += 1
