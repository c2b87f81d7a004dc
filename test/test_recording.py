"""BagRecorder: contract types round-trip, a second reader agrees, splits, errors, recovery."""

from __future__ import annotations

import errno
import shutil
import sqlite3
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from qddleg_core.recording import (
    PARTIAL_PREFIX,
    BagRecorder,
    RecordingError,
    TopicSpec,
    needs_recovery,
    recover_bag,
)

TOPICS = {
    "/qddleg/wrench": "geometry_msgs/msg/WrenchStamped",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/qddleg/joint_command": "sensor_msgs/msg/JointState",
    "/qddleg/jump_plan": "trajectory_msgs/msg/JointTrajectory",
    "/qddleg/controller_state": "std_msgs/msg/String",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


STORE = get_typestore(Stores.ROS2_JAZZY)
NUMERIC = {"double": np.float64, "float": np.float32, "int32": np.int32, "uint32": np.uint32,
           "int64": np.int64, "uint64": np.uint64, "uint8": np.uint8, "octet": np.uint8}


def _to_rosbags(msg, typename: str):
    """An rclpy message as a rosbags message object (for rosbags' CDR serializer)."""
    fields = {}
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if kind.startswith("sequence<") and "/" in kind:
            inner = kind[len("sequence<"):-1]
            package, short = inner.split("/")
            fields[name] = [_to_rosbags(v, f"{package}/msg/{short}") for v in value]
        elif "/" in kind:
            package, short = kind.split("/")
            fields[name] = _to_rosbags(value, f"{package}/msg/{short}")
        elif kind.startswith("sequence<") and kind[9:-1] in NUMERIC:
            fields[name] = np.array(value, dtype=NUMERIC[kind[9:-1]])
        elif kind == "octet":
            fields[name] = value[0] if isinstance(value, bytes) else int(value)
        else:
            fields[name] = list(value) if kind.startswith("sequence<") else value
    return STORE.types[typename](**fields)


def serialize(msg, typename: str) -> bytes:
    """CDR bytes as DDS puts them on the wire.

    ``rclpy.serialization.serialize_message`` of these wheels appends stray bytes to some
    types (JointTrajectory), which received messages never carry, so the test serialises
    with rosbags' CDR serializer instead.
    """
    return bytes(STORE.serialize_cdr(_to_rosbags(msg, typename), typename))


def sample(topic: str, k: int):
    """A distinct message of the topic's type for index k."""
    if topic == "/qddleg/wrench":
        msg = WrenchStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 100 + k // 1000, (k % 1000) * 1000000
        msg.header.frame_id = "ground"
        msg.wrench.force.z = 6.5 + 0.25 * k
        msg.wrench.torque.x = -0.125 * k
        return msg
    if topic in ("/joint_states", "/qddleg/joint_command"):
        msg = JointState()
        msg.header.stamp.sec = k
        msg.name = ["rail", "hip", "knee"] if topic == "/joint_states" else ["hip", "knee"]
        n = len(msg.name)
        msg.position = [0.1 * k + i for i in range(n)]
        msg.velocity = [-0.5 * k + i for i in range(n)]
        msg.effort = [0.01 * k * (i + 1) for i in range(n)]
        return msg
    if topic == "/qddleg/jump_plan":
        msg = JointTrajectory()
        msg.joint_names = ["rail", "hip", "knee"]
        for j in range(3):
            point = JointTrajectoryPoint()
            point.positions = [0.2 + j * 0.01, 0.5 * k, 1.0]
            point.velocities = [0.1 * j, 0.0, 0.0]
            point.effort = [10.0 * j + k, 0.1, 0.2]
            point.time_from_start.nanosec = 10_000_000 * j
            msg.points.append(point)
        return msg
    if topic == "/qddleg/controller_state":
        return String(data=f"state {k}: pushing")
    msg = DiagnosticArray()
    status = DiagnosticStatus(name=f"qddleg test {k}", message="ok", level=bytes([k % 3]))
    status.values = [KeyValue(key="k", value=str(k))]
    msg.status = [status]
    return msg


def record(tmp_path: Path, storage: str = "mcap", count: int = 40, **kwargs):
    recorder = BagRecorder(tmp_path / "bags", storage=storage, **kwargs)
    for topic, msgtype in TOPICS.items():
        recorder.add_topic(TopicSpec(topic, msgtype))
    path = recorder.start()
    sent = []
    for k in range(count):
        for j, (topic, msgtype) in enumerate(TOPICS.items()):
            data = serialize(sample(topic, k), msgtype)
            stamp = 1_700_000_000_000_000_000 + k * 1_000_000 + j
            assert recorder.write(topic, stamp, data)
            sent.append((topic, stamp, data))
    assert recorder.stop() == path
    return path, sent, recorder


def read_anyreader(path: Path):
    with AnyReader([path]) as reader:
        return [(c.topic, t, bytes(raw), reader.deserialize(raw, c.msgtype))
                for c, t, raw in reader.messages()]


def test_every_contract_type_round_trips_with_identical_bytes(tmp_path):
    path, sent, recorder = record(tmp_path)
    got = read_anyreader(path)
    assert [(t, s, d) for t, s, d, _ in got] == sent  # bytes unchanged: no re-serialisation
    assert recorder.stats.messages_written == len(sent)
    assert recorder.stats.messages_dropped == 0
    by_topic = {}
    for topic, _, _, msg in got:
        by_topic.setdefault(topic, []).append(msg)
    assert by_topic["/qddleg/wrench"][7].wrench.force.z == pytest.approx(6.5 + 0.25 * 7)
    assert list(by_topic["/qddleg/joint_command"][3].name) == ["hip", "knee"]
    assert by_topic["/qddleg/jump_plan"][2].points[1].effort[0] == pytest.approx(12.0)
    assert by_topic["/qddleg/controller_state"][5].data == "state 5: pushing"
    assert by_topic["/diagnostics"][4].status[0].values[0].value == "4"


def test_independent_mcap_reader_decodes_the_same_messages(tmp_path):
    path, sent, _ = record(tmp_path)
    files = sorted(path.glob("*.mcap"))
    assert len(files) == 1
    decoded = []
    with open(files[0], "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        schemas = {s.name for s in reader.get_summary().schemas.values()}
        assert set(TOPICS.values()) <= schemas  # definitions embedded for every type
        messages = reader.iter_decoded_messages(log_time_order=False)
        for schema, channel, message, ros_msg in messages:
            decoded.append((channel.topic, message.log_time, bytes(message.data), ros_msg))
            assert schema.encoding == "ros2msg"
    assert [(t, s, d) for t, s, d, _ in decoded] == sent
    for (topic, _, _, ros_msg), (_, _, _, expected) in zip(decoded, [
        (t, s, d, sample(t, i // len(TOPICS))) for i, (t, s, d) in enumerate(sent)
    ]):
        if topic == "/qddleg/wrench":
            assert ros_msg.wrench.force.z == expected.wrench.force.z
            assert ros_msg.header.frame_id == "ground"
        elif topic in ("/joint_states", "/qddleg/joint_command"):
            assert list(ros_msg.name) == list(expected.name)
            assert list(ros_msg.position) == list(expected.position)
            assert list(ros_msg.effort) == list(expected.effort)
        elif topic == "/qddleg/jump_plan":
            got_efforts = [list(p.effort) for p in ros_msg.points]
            assert got_efforts == [list(p.effort) for p in expected.points]
        elif topic == "/qddleg/controller_state":
            assert ros_msg.data == expected.data
        else:
            assert ros_msg.status[0].name == expected.status[0].name


def test_metadata_is_rosbag2_version_9_with_counts(tmp_path):
    path, sent, _ = record(tmp_path)
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["message_count"] == len(sent)
    counts = {e["topic_metadata"]["name"]: e["message_count"]
              for e in info["topics_with_message_count"]}
    assert counts == {topic: len(sent) // len(TOPICS) for topic in TOPICS}
    hashes = {e["topic_metadata"]["type_description_hash"]
              for e in info["topics_with_message_count"]}
    assert all(h.startswith("RIHS01_") for h in hashes)
    assert path.name.startswith("qddleg_") and path.name.endswith("Z")
    assert not list(path.glob(f"{PARTIAL_PREFIX}*"))


def test_sqlite3_storage(tmp_path):
    path, sent, _ = record(tmp_path, storage="sqlite3")
    assert [p.suffix for p in path.iterdir() if p.name != "metadata.yaml"] == [".db3"]
    assert [(t, s, d) for t, s, d, _ in read_anyreader(path)] == sent
    info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "sqlite3" and info["version"] == 9


def test_split_by_size_and_duration_keeps_every_message_in_one_bag(tmp_path):
    path, sent, recorder = record(tmp_path / "size", count=400, split_size_bytes=20_000)
    files = sorted(path.glob("*.mcap"))
    assert len(files) >= 3 and recorder.stats.files_closed == len(files)
    assert [(t, s, d) for t, s, d, _ in read_anyreader(path)] == sent
    path, sent, _ = record(tmp_path / "time", count=400, split_duration_s=0.1)  # 1 ms per k
    assert len(list(path.glob("*.mcap"))) == 4
    assert [(t, s, d) for t, s, d, _ in read_anyreader(path)] == sent


def test_unwritable_output_dir_is_a_clear_error(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("x")
    recorder = BagRecorder(blocker / "bags")
    with pytest.raises(RecordingError, match="cannot write bags to .*not_a_folder"):
        recorder.start()
    assert not recorder.recording
    with pytest.raises(RecordingError, match="storage"):
        BagRecorder(tmp_path, storage="rosbag1")


def test_disk_full_while_recording_fails_cleanly(tmp_path):
    recorder = BagRecorder(tmp_path / "bags")
    recorder.add_topic(TopicSpec("/s", "std_msgs/msg/String"))
    recorder.start()

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    deadline = time.monotonic() + 5
    while recorder._writer is None and time.monotonic() < deadline:
        time.sleep(0.01)
    recorder._writer.write = full  # fault injection: the storage write hits a full disk
    recorder.write("/s", 1, serialize(String(data="a"), "std_msgs/msg/String"))
    deadline = time.monotonic() + 5
    while not recorder.failed and time.monotonic() < deadline:
        time.sleep(0.01)
    assert recorder.failed
    assert "no space left on device" in recorder.stats.last_error
    assert recorder.write("/s", 2, b"x") is False
    with pytest.raises(RecordingError, match="no space left"):
        recorder.stop()


def test_truncated_mcap_is_recovered_up_to_the_last_complete_chunk(tmp_path):
    path, sent, _ = record(tmp_path, count=3000)  # several 1 MiB chunks
    (original,) = path.glob("*.mcap")
    with open(original, "rb") as handle:
        summary = make_reader(handle).get_summary()
    chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 3
    # cut the file in the middle of the third chunk, as a kill -9 during a write would
    cut = chunks[2].chunk_start_offset + chunks[2].chunk_length // 2
    complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
    end_time = max(c.message_end_time for c in complete)
    expected = [m for m in sent if m[1] <= end_time]  # stamps increase with the write order
    crashed = tmp_path / "crashed" / "qddleg_20260101T000000Z"
    partial = crashed / f"{PARTIAL_PREFIX}0"
    partial.mkdir(parents=True)
    data = original.read_bytes()[:cut]
    (partial / f"{PARTIAL_PREFIX}0.mcap").write_bytes(data)
    assert needs_recovery(crashed)
    result = recover_bag(crashed)
    assert result.truncated and result.messages_recovered == len(expected)
    assert not needs_recovery(crashed)
    got = [(t, s, d) for t, s, d, _ in read_anyreader(crashed)]
    assert got == expected
    assert len(expected) < len(sent)
    # the recovered file is a proper MCAP for the independent reader too
    (recovered,) = crashed.glob("*.mcap")
    with open(recovered, "rb") as handle:
        count = sum(1 for _ in make_reader(handle, decoder_factories=[DecoderFactory()])
                    .iter_decoded_messages())
    assert count == len(expected)


def test_fast_cdr_field_readers_agree_with_the_full_deserialiser():
    from rclpy.serialization import deserialize_message

    from qddleg_core.recording.cdr import joint_state_joint, wrench_stamped_fields

    for frame in ("", "g", "ground", "abcdefg"):  # every alignment of the header string
        wrench = sample("/qddleg/wrench", 1234)
        wrench.header.frame_id = frame
        wrench.wrench.force.y = -3.25
        data = serialize(wrench, "geometry_msgs/msg/WrenchStamped")
        full = deserialize_message(data, WrenchStamped)
        stamp, values = wrench_stamped_fields(data)
        assert stamp == pytest.approx(full.header.stamp.sec + full.header.stamp.nanosec * 1e-9)
        f, t = full.wrench.force, full.wrench.torque
        assert values == (f.x, f.y, f.z, t.x, t.y, t.z)
        for names_ in (["rail", "hip", "knee"], ["hip", "knee", "rail"], ["knee_x", "rail"]):
            state = JointState(name=names_, position=[0.5 + i for i in range(len(names_))],
                               velocity=[-1.5 - i for i in range(len(names_))])
            state.header.frame_id = frame
            state.header.stamp.sec, state.header.stamp.nanosec = 7, 250_000_000
            data = serialize(state, "sensor_msgs/msg/JointState")
            k = names_.index("rail")
            assert joint_state_joint(data, "rail") == (7.25, 0.5 + k, -1.5 - k)
    assert joint_state_joint(serialize(JointState(name=["hip"], position=[1.0], velocity=[2.0]),
                                       "sensor_msgs/msg/JointState"), "rail") is None
    empty = JointState(name=["rail"])  # no positions: nothing to read
    assert joint_state_joint(serialize(empty, "sensor_msgs/msg/JointState"), "rail") is None
    assert wrench_stamped_fields(b"\x00\x00\x00\x00" + bytes(80)) is None  # big-endian CDR
    assert wrench_stamped_fields(b"\x00\x01\x00\x00\x01") is None  # truncated


def test_crash_snapshot_of_a_split_recording_recovers_finished_and_partial_files(tmp_path):
    """Copy the folder mid-recording (what a kill -9 leaves on disk) and recover the copy."""
    recorder = BagRecorder(tmp_path / "bags", split_size_bytes=30_000, flush_period_s=0.1)
    for topic, msgtype in TOPICS.items():
        recorder.add_topic(TopicSpec(topic, msgtype))
    path = recorder.start()
    sent = []
    for k in range(300):
        for j, (topic, msgtype) in enumerate(TOPICS.items()):
            data = serialize(sample(topic, k), msgtype)
            stamp = 1_700_000_000_000_000_000 + k * 1_000_000 + j
            recorder.write(topic, stamp, data)
            sent.append((topic, stamp, data))
    deadline = time.monotonic() + 10
    while recorder.queue_fill() and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)  # > flush period: the partial file's chunks are closed and flushed
    snapshot = tmp_path / "snapshot" / path.name
    shutil.copytree(path, snapshot)
    recorder.stop()
    assert list(snapshot.glob(f"{PARTIAL_PREFIX}*")) and len(list(snapshot.glob("*.mcap"))) >= 2
    result = recover_bag(snapshot)
    assert result.recovered_files and result.messages_recovered > 0
    assert [(t, s, d) for t, s, d, _ in read_anyreader(snapshot)] == sent
    info = yaml.safe_load((snapshot / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == len(sent)
    assert len(info["relative_file_paths"]) == len(list(snapshot.glob("*.mcap")))


# --- damaged files of finished bags (issue 12, item 6) ---------------------------------------

FLUSH_S = 0.005


def close_chunk(recorder: BagRecorder) -> None:
    """Let the writer thread drain the queue and close the pending chunk (as it does every
    flush period): every batch of messages written between two calls is its own chunk."""
    deadline = time.monotonic() + 10
    while recorder.queue_fill() and time.monotonic() < deadline:
        time.sleep(0.001)
    time.sleep(3 * FLUSH_S)


def record_chunked(folder: Path, storage: str = "mcap", batches: int = 200,
                   split_size_bytes: int = 0):
    """A finished bag whose files hold many small chunks (a force-logger bag of a long run)."""
    recorder = BagRecorder(folder, storage=storage, split_size_bytes=split_size_bytes,
                           flush_period_s=FLUSH_S)
    for topic, msgtype in TOPICS.items():
        recorder.add_topic(TopicSpec(topic, msgtype))
    path = recorder.start()
    sent = []
    for k in range(batches * 3):
        for j, (topic, msgtype) in enumerate(TOPICS.items()):
            data = serialize(sample(topic, k), msgtype)
            stamp = 1_700_000_000_000_000_000 + k * 1_000_000 + j
            assert recorder.write(topic, stamp, data)
            sent.append((topic, stamp, data))
        if k % 3 == 2:
            close_chunk(recorder)
    recorder.stop()
    return path, sent


def metadata_of(path: Path) -> dict:
    return yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def complete_chunk_messages(original: Path, cut: int):
    """(topic, log time, data) of the messages in the chunks of ``original`` that end before
    byte ``cut``, in file order, by the independent mcap reader (chunk index and records)."""
    with open(original, "rb") as handle:
        ends = sorted(c.chunk_start_offset + c.chunk_length
                      for c in make_reader(handle).get_summary().chunk_indexes)
    topics, kept, index = {}, [], 0
    with open(original, "rb") as handle:
        for record in StreamReader(handle, emit_chunks=True).records:
            if not isinstance(record, Chunk):
                continue
            complete, index = ends[index] <= cut, index + 1
            for inner in breakup_chunk(record):
                if isinstance(inner, Channel):
                    topics[inner.id] = inner.topic
                elif isinstance(inner, Message) and complete:
                    kept.append((topics[inner.channel_id], inner.log_time, bytes(inner.data)))
    assert index == len(ends)
    return kept


def read_mcap_file(path: Path):
    """Messages and summary statistics of one file, by the independent mcap reader."""
    with open(path, "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        messages = [(channel.topic, message.log_time, bytes(message.data))
                    for _, channel, message, _ in reader.iter_decoded_messages(
                        log_time_order=False)]
        summary = reader.get_summary()
    stats = summary.statistics
    channels = {cid: c.topic for cid, c in summary.channels.items()}
    counts = {channels[cid]: n for cid, n in stats.channel_message_counts.items()}
    return messages, stats, counts


def assert_metadata_matches_files(bag: Path) -> dict:
    """metadata.yaml against every file as the independent reader sees it."""
    info = metadata_of(bag)
    total = 0
    topic_counts: dict[str, int] = {}
    for name, entry in zip(info["relative_file_paths"], info["files"], strict=True):
        messages, stats, counts = read_mcap_file(bag / name)
        assert entry["path"] == name
        assert entry["message_count"] == len(messages) == stats.message_count
        if messages:
            assert entry["starting_time"]["nanoseconds_since_epoch"] == stats.message_start_time
            assert entry["duration"]["nanoseconds"] == (stats.message_end_time
                                                        - stats.message_start_time)
        total += len(messages)
        for topic, n in counts.items():
            topic_counts[topic] = topic_counts.get(topic, 0) + n
    assert info["message_count"] == total
    listed = {e["topic_metadata"]["name"]: e["message_count"]
              for e in info["topics_with_message_count"]}
    assert {t: n for t, n in listed.items() if n} == topic_counts
    return info


@pytest.fixture(scope="module")
def chunked_bag(tmp_path_factory):
    path, sent = record_chunked(tmp_path_factory.mktemp("chunked"))
    (original,) = path.glob("*.mcap")
    with open(original, "rb") as handle:
        assert len(make_reader(handle).get_summary().chunk_indexes) >= 150
    assert complete_chunk_messages(original, original.stat().st_size) == sent
    return path, sent


@pytest.mark.parametrize("fraction", [0.01, 0.5, 0.9])
def test_cut_file_of_a_finished_bag_is_recovered_from_every_complete_chunk(
        chunked_bag, tmp_path, fraction):
    """metadata.yaml lists the cut file: it is salvaged anyway and the metadata follows."""
    original_bag, sent = chunked_bag
    bag = tmp_path / original_bag.name
    shutil.copytree(original_bag, bag)
    (cut_file,) = bag.glob("*.mcap")
    cut = int(cut_file.stat().st_size * fraction)
    with open(cut_file, "r+b") as handle:
        handle.truncate(cut)
    expected = complete_chunk_messages(original_bag / cut_file.name, cut)
    assert 0 < len(expected) < len(sent) and expected == sent[:len(expected)]
    assert needs_recovery(bag)
    result = recover_bag(bag)
    assert result.recovered_files == (cut_file.name,) and result.truncated
    assert result.messages_recovered == result.message_count == len(expected)
    assert [(t, s, d) for t, s, d, _ in read_anyreader(bag)] == expected  # rosbags
    messages, _, _ = read_mcap_file(cut_file)
    assert messages == expected  # the independent reader
    info = assert_metadata_matches_files(bag)
    hashes = {e["topic_metadata"]["name"]: e["topic_metadata"]["type_description_hash"]
              for e in metadata_of(original_bag)["topics_with_message_count"]}
    assert {e["topic_metadata"]["name"]: e["topic_metadata"]["type_description_hash"]
            for e in info["topics_with_message_count"]} == hashes
    assert not needs_recovery(bag)


def test_split_recording_with_cut_unlisted_and_missing_files(tmp_path):
    path, sent = record_chunked(tmp_path / "bags", batches=120, split_size_bytes=40_000)
    files = sorted(path.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    assert len(files) >= 4
    originals = tmp_path / "originals"
    shutil.copytree(path, originals)
    cuts = {files[1].name: 0.5, files[-1].name: 0.9}
    expected = []
    for file in files:
        cut = int(file.stat().st_size * cuts.get(file.name, 1.0))
        if file.name in cuts:
            with open(file, "r+b") as handle:
                handle.truncate(cut)
        expected += complete_chunk_messages(originals / file.name, cut)
    info = metadata_of(path)
    # metadata that no longer matches: one file unlisted, one listed that is gone
    info["relative_file_paths"] = [f.name for f in files if f != files[2]] + ["gone_9.mcap"]
    info["message_count"] = len(sent)
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    result = recover_bag(path)
    assert set(result.recovered_files) == set(cuts)
    assert result.dropped_files == ("gone_9.mcap",)
    assert result.files == tuple(f.name for f in files)
    assert result.message_count == len(expected) < len(sent)
    assert [(t, s, d) for t, s, d, _ in read_anyreader(path)] == expected
    info = assert_metadata_matches_files(path)
    assert info["relative_file_paths"] == [f.name for f in files]
    for file in files:
        if file.name not in cuts:  # intact files are kept byte for byte
            assert file.read_bytes() == (originals / file.name).read_bytes()


def test_a_single_mcap_file_is_recovered_alone_or_with_its_bag(chunked_bag, tmp_path):
    original_bag, sent = chunked_bag
    (original,) = original_bag.glob("*.mcap")
    cut = original.stat().st_size // 2
    expected = complete_chunk_messages(original, cut)
    # a file of a bag: the bag is recovered (its metadata.yaml follows)
    bag = tmp_path / "bag" / original_bag.name
    shutil.copytree(original_bag, bag)
    with open(bag / original.name, "r+b") as handle:
        handle.truncate(cut)
    result = recover_bag(bag / original.name)
    assert result.bag_dir == bag and result.message_count == len(expected)
    assert_metadata_matches_files(bag)
    # a file on its own: repaired in place, no metadata.yaml written next to it
    alone = tmp_path / "downloads" / "jump.mcap"
    alone.parent.mkdir()
    alone.write_bytes(original.read_bytes()[:cut])
    result = recover_bag(alone)
    assert result.recovered_files == ("jump.mcap",) and result.message_count == len(expected)
    assert read_mcap_file(alone)[0] == expected
    assert sorted(p.name for p in alone.parent.iterdir()) == ["jump.mcap"]
    assert [(t, s, d) for t, s, d, _ in read_anyreader(alone)] == expected
    assert recover_bag(alone).recovered_files == ()  # now whole: left alone


def sqlite_rows(path: Path):
    """(topic, timestamp, data) in id order, read with the sqlite3 module (not rosbags)."""
    connection = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        return [(t, s, bytes(d)) for t, s, d in connection.execute(
            "SELECT topics.name, timestamp, data FROM messages "
            "JOIN topics ON topics.id = messages.topic_id ORDER BY messages.id")]
    finally:
        connection.close()


def sqlite_rows_on_pages(path: Path, pages: int):
    """The rows of ``path`` whose leaf page and overflow pages are among its first ``pages``,
    from sqlite's own page map (the dbstat table) of the uncut file."""
    rows = sqlite_rows(path)
    connection = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        tree = connection.execute("SELECT path, pageno, pagetype, ncell FROM dbstat "
                                  "WHERE name = 'messages' ORDER BY path").fetchall()
    finally:
        connection.close()
    lost_cells = {tree_path[:-7] for tree_path, page, kind, _ in tree
                  if kind == "overflow" and page > pages}  # '<leaf path><cell>' prefixes
    kept, first = [], 0
    for tree_path, page, kind, cells in tree:
        if kind != "leaf":
            continue
        for cell in range(cells):
            if page <= pages and f"{tree_path}{cell:03x}" not in lost_cells:
                kept.append(rows[first + cell])
        first += cells
    assert first == len(rows)
    return kept


@pytest.mark.parametrize("fraction", [0.01, 0.5, 0.9])
def test_cut_sqlite3_file_keeps_every_row_whose_pages_survived(tmp_path, fraction):
    """sqlite3: every row on an intact leaf page, whatever is left of the b-tree above it."""
    recorder = BagRecorder(tmp_path / "bags", storage="sqlite3")
    for topic, msgtype in TOPICS.items():
        recorder.add_topic(TopicSpec(topic, msgtype))
    path = recorder.start()
    big = serialize(String(data="x" * 12_000), "std_msgs/msg/String")  # overflow pages
    recorder.write("/qddleg/controller_state", 1_600_000_000_000_000_000, big)
    for k in range(3000):
        for j, (topic, msgtype) in enumerate(TOPICS.items()):
            stamp = 1_700_000_000_000_000_000 + k * 1_000_000 + j
            recorder.write(topic, stamp, serialize(sample(topic, k), msgtype))
    recorder.stop()
    (db,) = path.glob("*.db3")
    original = tmp_path / "original.db3"
    shutil.copyfile(db, original)
    page_size = 4096
    assert sqlite3.connect(original).execute("PRAGMA page_size").fetchone() == (page_size,)
    cut = int(db.stat().st_size * fraction)
    with open(db, "r+b") as handle:
        handle.truncate(cut)
    expected = sqlite_rows_on_pages(original, cut // page_size)
    assert len(expected) < 18_001 and (len(expected) > 0 or fraction < 0.05)
    assert needs_recovery(path)
    result = recover_bag(path)
    assert result.recovered_files == (db.name,) and result.truncated
    assert sqlite_rows(db) == expected
    assert result.message_count == len(expected) == metadata_of(path)["message_count"]
    assert [(t, s, d) for t, s, d, _ in read_anyreader(path)] == expected
    topics = {e["topic_metadata"]["name"] for e in metadata_of(path)["topics_with_message_count"]}
    assert topics == set(TOPICS)  # the topic table (first pages) survived even the 1 % cut
    assert not needs_recovery(path)
