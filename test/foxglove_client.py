"""A Foxglove WebSocket client for tests, on the ``websockets`` package (not the SDK).

It speaks the protocol as the Foxglove app does: subprotocol ``foxglove.sdk.v1`` (the SDK's
name of the ``foxglove.websocket.v1`` protocol, identical on the wire; both are offered),
JSON ``serverInfo`` / ``advertise`` from the server, a JSON ``subscribe`` from the client, then
binary message frames: opcode ``0x01``, ``uint32`` subscription id, ``uint64`` log time (ns),
the payload (all little endian); and time frames (opcode ``0x02``, ``uint64`` ns) of a server
with the ``time`` capability.

Protobuf payloads (the ``foxglove.*`` well-known schemas) are decoded by
:func:`decode_protobuf` with the message layout read from the ``FileDescriptorSet`` the server
advertises as the channel's schema -- no generated code, no protobuf package.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import websockets

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA_OPCODE = 0x01
TIME_OPCODE = 0x02


@dataclass
class Received:
    """Everything a client got, by channel topic."""

    channels: dict[str, dict[str, Any]] = field(default_factory=dict)
    messages: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    server_info: dict[str, Any] = field(default_factory=dict)
    protocol: str | None = None
    times_ns: list[int] = field(default_factory=list)
    """The server's time broadcasts (opcode 0x02, uint64 ns)."""


class FoxgloveClient:
    """Connects in a thread of its own, subscribes to ``topics`` once advertised, collects.

    Use as a context manager; :attr:`received` is filled while it runs (take
    :attr:`lock` to read it).
    """

    def __init__(self, port: int, topics: list[str], connect_timeout_s: float = 30.0) -> None:
        self.port = port
        self.topics = topics
        self.connect_timeout_s = connect_timeout_s
        self.received = Received()
        self.lock = threading.Lock()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.subscribed = threading.Event()

    def __enter__(self) -> FoxgloveClient:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10.0)

    def count(self, topic: str) -> int:
        with self.lock:
            return len(self.received.messages.get(topic, []))

    def messages(self, topic: str) -> list[tuple[int, bytes]]:
        with self.lock:
            return list(self.received.messages.get(topic, []))

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as error:  # noqa: BLE001 - reported to the test
            self.error = error

    async def _connect(self) -> Any:
        deadline = time.monotonic() + self.connect_timeout_s
        while True:
            try:
                return await websockets.connect(
                    f"ws://127.0.0.1:{self.port}", subprotocols=SUBPROTOCOLS, max_size=None)
            except OSError:
                if time.monotonic() > deadline:
                    raise
                await asyncio.sleep(0.2)

    async def _main(self) -> None:
        ws = await self._connect()
        self.received.protocol = ws.subprotocol
        subscription_topic: dict[int, str] = {}
        next_id = 0
        try:
            while not self._stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message["op"] == "serverInfo":
                        self.received.server_info = message
                    elif message["op"] == "advertise":
                        subscriptions = []
                        with self.lock:
                            for channel in message["channels"]:
                                self.received.channels[channel["topic"]] = channel
                                if channel["topic"] in self.topics:
                                    subscription_topic[next_id] = channel["topic"]
                                    subscriptions.append(
                                        {"id": next_id, "channelId": channel["id"]})
                                    next_id += 1
                        if subscriptions:
                            await ws.send(json.dumps(
                                {"op": "subscribe", "subscriptions": subscriptions}))
                            self.subscribed.set()
                    continue
                if frame[0] == TIME_OPCODE:
                    with self.lock:
                        self.received.times_ns.append(struct.unpack_from("<Q", frame, 1)[0])
                    continue
                if frame[0] != MESSAGE_DATA_OPCODE:
                    continue
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = subscription_topic[subscription]
                with self.lock:
                    self.received.messages.setdefault(topic, []).append(
                        (log_time, bytes(frame[13:])))
        finally:
            await ws.close()

    def schema_bytes(self, topic: str) -> bytes:
        """The channel's advertised schema (protobuf: a FileDescriptorSet, base64 on the
        wire)."""
        with self.lock:
            channel = self.received.channels[topic]
        if channel.get("schemaEncoding") == "protobuf":
            return base64.b64decode(channel["schema"])
        return str(channel["schema"]).encode()


# --- protobuf, decoded from the wire format and the advertised descriptors -------------------


def _varint(data: bytes, offset: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        byte = data[offset]
        offset += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, offset
        shift += 7


def wire_fields(data: bytes) -> list[tuple[int, int, Any]]:
    """``(field number, wire type, raw value)`` of a protobuf message, in order."""
    out = []
    offset = 0
    while offset < len(data):
        key, offset = _varint(data, offset)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, offset = _varint(data, offset)
        elif wire == 1:
            value, offset = data[offset:offset + 8], offset + 8
        elif wire == 2:
            length, offset = _varint(data, offset)
            value, offset = data[offset:offset + length], offset + length
        elif wire == 5:
            value, offset = data[offset:offset + 4], offset + 4
        else:
            raise ValueError(f"wire type {wire} not supported")
        out.append((number, wire, value))
    return out


@dataclass(frozen=True)
class FieldInfo:
    name: str
    number: int
    type: int  # FieldDescriptorProto.Type: 1 double, 3 int64, 5 int32, 9 string, 11 message...
    type_name: str
    repeated: bool


def message_layouts(file_descriptor_set: bytes) -> dict[str, dict[int, FieldInfo]]:
    """``.package.Message`` -> field number -> FieldInfo, from a FileDescriptorSet."""
    layouts: dict[str, dict[int, FieldInfo]] = {}

    def add_messages(prefix: str, descriptor_list: list[bytes]) -> None:
        for descriptor in descriptor_list:
            name = ""
            fields: dict[int, FieldInfo] = {}
            nested: list[bytes] = []
            for number, _, value in wire_fields(descriptor):
                if number == 1:
                    name = value.decode()
                elif number == 2:  # FieldDescriptorProto
                    info: dict[int, Any] = {}
                    for fnumber, _, fvalue in wire_fields(value):
                        info[fnumber] = fvalue
                    fields[int(info[3])] = FieldInfo(
                        name=info[1].decode(), number=int(info[3]), type=int(info[5]),
                        type_name=info.get(6, b"").decode(), repeated=int(info.get(4, 1)) == 3)
                elif number == 3:
                    nested.append(value)
            layouts[f"{prefix}.{name}"] = fields
            add_messages(f"{prefix}.{name}", nested)

    for number, _, file_proto in wire_fields(file_descriptor_set):
        if number != 1:
            continue
        package = ""
        messages: list[bytes] = []
        for fnumber, _, value in wire_fields(file_proto):
            if fnumber == 2:
                package = value.decode()
            elif fnumber == 4:
                messages.append(value)
        add_messages(f".{package}" if package else "", messages)
    return layouts


def decode_protobuf(data: bytes, message: str, layouts: dict[str, dict[int, FieldInfo]]
                    ) -> dict[str, Any]:
    """A protobuf message as a dict (proto3 defaults filled for scalars left out)."""
    fields = layouts[message]
    out: dict[str, Any] = {}
    for info in fields.values():
        if info.repeated:
            out[info.name] = []
        elif info.type in (1, 2):
            out[info.name] = 0.0
        elif info.type in (3, 4, 5, 13, 8, 14):
            out[info.name] = 0
        elif info.type == 9:
            out[info.name] = ""
    for number, wire, value in wire_fields(data):
        info = fields.get(number)
        if info is None:
            continue
        if info.type == 1:  # double, maybe packed
            if wire == 2:
                decoded: Any = list(struct.unpack(f"<{len(value) // 8}d", value))
            else:
                decoded = struct.unpack("<d", value)[0]
        elif info.type == 2:
            decoded = struct.unpack("<f", value)[0]
        elif info.type in (3, 5):  # int64, int32 (two's complement varints)
            decoded = value - (1 << 64) if value >= 1 << 63 else value
        elif info.type == 9:
            decoded = value.decode()
        elif info.type == 11:
            decoded = decode_protobuf(value, info.type_name, layouts)
        else:
            decoded = value
        if info.repeated:
            if isinstance(decoded, list):
                out[info.name].extend(decoded)
            else:
                out[info.name].append(decoded)
        else:
            out[info.name] = decoded
    return out
