"""Read the fields the live jump metrics and the controller need straight from CDR bytes.

``rclpy.serialization.deserialize_message`` costs about 90-130 us per WrenchStamped or
JointState with these wheels, most of the logger's budget at 3 kHz; these readers take a few
microseconds. They handle the little-endian plain CDR (XCDR1) encapsulation every ROS 2 RMW
uses by default and return None for anything else (the caller then falls back to a full
deserialisation).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_SIX_DOUBLES = struct.Struct("<6d")
_DOUBLE = struct.Struct("<d")
_ORIGIN = 4  # CDR alignment counts from the end of the encapsulation header


def _align(offset: int, size: int) -> int:
    rel = offset - _ORIGIN
    return _ORIGIN + (rel + size - 1) // size * size


def _little_endian_cdr(data: bytes) -> bool:
    return len(data) >= 16 and data[0] == 0 and data[1] == 1


def _header(data: bytes) -> tuple[float, int]:
    """(stamp_s, offset after header) of a message starting with std_msgs/Header."""
    sec, nanosec = _STAMP.unpack_from(data, 4)
    (length,) = _U32.unpack_from(data, 12)
    return sec + nanosec * 1e-9, 16 + length


def header_stamp(data: bytes) -> float | None:
    """The header stamp (s) of a message that starts with std_msgs/Header (JointState,
    WrenchStamped, ...) in plain little-endian CDR, without reading the rest; else None."""
    if not _little_endian_cdr(data):
        return None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    return sec + nanosec * 1e-9


def wrench_stamped_fields(data: bytes) -> tuple[float, tuple[float, ...]] | None:
    """``(stamp_s, (fx, fy, fz, tx, ty, tz))`` of a geometry_msgs/WrenchStamped, or None."""
    try:
        if not _little_endian_cdr(data):
            return None
        stamp, offset = _header(data)
        offset = _align(offset, 8)
        return stamp, _SIX_DOUBLES.unpack_from(data, offset)
    except struct.error:
        return None


def joint_state_joint(data: bytes, joint: str) -> tuple[float, float, float] | None:
    """``(stamp_s, position, velocity)`` of one joint in a sensor_msgs/JointState, or None.

    None also when the joint is missing or its position/velocity entry is absent.
    """
    try:
        if not _little_endian_cdr(data):
            return None
        stamp, offset = _header(data)
        offset = _align(offset, 4)
        (count,) = _U32.unpack_from(data, offset)
        offset += 4
        wanted = joint.encode()
        index = -1
        for k in range(count):
            offset = _align(offset, 4)
            (length,) = _U32.unpack_from(data, offset)
            if data[offset + 4 : offset + 4 + length - 1] == wanted:
                index = k
            offset += 4 + length
        if index < 0:
            return None
        values = []
        for _ in range(2):  # position, velocity
            offset = _align(offset, 4)
            (n,) = _U32.unpack_from(data, offset)
            offset += 4
            if n:
                offset = _align(offset, 8)
            if index >= n:
                return None
            values.append(_DOUBLE.unpack_from(data, offset + 8 * index)[0])
            offset += 8 * n
        return stamp, values[0], values[1]
    except struct.error:
        return None


def joint_state_fields(
    data: bytes,
) -> tuple[float, tuple[str, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]] | None:
    """``(stamp_s, names, positions, velocities, efforts)`` of a sensor_msgs/JointState, or
    None (not plain little-endian CDR, or truncated)."""
    try:
        if not _little_endian_cdr(data):
            return None
        stamp, offset = _header(data)
        offset = _align(offset, 4)
        (count,) = _U32.unpack_from(data, offset)
        offset += 4
        names = []
        for _ in range(count):
            offset = _align(offset, 4)
            (length,) = _U32.unpack_from(data, offset)
            if length < 1:
                return None
            names.append(data[offset + 4 : offset + 3 + length].decode())
            offset += 4 + length
        arrays = []
        for _ in range(3):  # position, velocity, effort
            offset = _align(offset, 4)
            (n,) = _U32.unpack_from(data, offset)
            offset += 4
            if n:
                offset = _align(offset, 8)
            arrays.append(struct.unpack_from(f"<{n}d", data, offset))
            offset += 8 * n
        return stamp, tuple(names), arrays[0], arrays[1], arrays[2]
    except (struct.error, UnicodeDecodeError):
        return None


def _pad(buffer: bytearray, size: int) -> None:
    rel = len(buffer) - _ORIGIN
    buffer.extend(b"\0" * ((-rel) % size))


def _string(buffer: bytearray, text: str) -> None:
    _pad(buffer, 4)
    raw = text.encode()
    buffer.extend(_U32.pack(len(raw) + 1))
    buffer.extend(raw + b"\0")


class JointStateEncoder:
    """Serialises sensor_msgs/JointState with fixed joint names straight to CDR bytes.

    The names, the frame id and every length are fixed, so the bytes are a precomputed layout
    with the stamp and three arrays of doubles written in: no message object, no conversion
    from Python to C, nothing for the middleware to serialise (the bridge publishes these bytes
    at 1 kHz). Little-endian plain CDR (XCDR1), as every ROS 2 RMW reads by default.

    Args:
        names: Joint names (every message has the same).
        frame_id: Header frame id.
    """

    def __init__(self, names: tuple[str, ...] | list[str], frame_id: str = "") -> None:
        self.count = len(names)
        layout = bytearray(b"\x00\x01\x00\x00")  # encapsulation: CDR little endian
        self._stamp_offset = len(layout)
        layout.extend(b"\0" * 8)
        _string(layout, frame_id)
        _pad(layout, 4)
        layout.extend(_U32.pack(self.count))
        for name in names:
            _string(layout, name)
        self._array_offsets = []
        for _ in range(3):  # position, velocity, effort
            _pad(layout, 4)
            layout.extend(_U32.pack(self.count))
            if self.count:
                _pad(layout, 8)
            self._array_offsets.append(len(layout))
            layout.extend(b"\0" * (8 * self.count))
        self._layout = bytes(layout)
        self._doubles = struct.Struct(f"<{self.count}d")

    def encode(
        self,
        stamp_s: float,
        positions: Sequence[float],
        velocities: Sequence[float],
        efforts: Sequence[float],
    ) -> bytes:
        """The message bytes (each sequence holds one value per name)."""
        buffer = bytearray(self._layout)
        sec = math.floor(stamp_s)
        nanosec = int(round((stamp_s - sec) * 1e9))
        if nanosec >= 1_000_000_000:
            sec, nanosec = sec + 1, nanosec - 1_000_000_000
        _STAMP.pack_into(buffer, self._stamp_offset, int(sec), nanosec)
        for offset, values in zip(self._array_offsets, (positions, velocities, efforts)):
            self._doubles.pack_into(buffer, offset, *values)
        return bytes(buffer)


class WrenchStampedEncoder:
    """Serialises geometry_msgs/WrenchStamped with a fixed frame id to CDR bytes (as
    :class:`JointStateEncoder`)."""

    def __init__(self, frame_id: str) -> None:
        layout = bytearray(b"\x00\x01\x00\x00")
        self._stamp_offset = len(layout)
        layout.extend(b"\0" * 8)
        _string(layout, frame_id)
        _pad(layout, 8)
        self._wrench_offset = len(layout)
        layout.extend(b"\0" * 48)
        self._layout = bytes(layout)

    def encode(
        self, stamp_s: float, force: Sequence[float], torque: Sequence[float]
    ) -> bytes:
        """The message bytes (force and torque: x, y, z)."""
        buffer = bytearray(self._layout)
        sec = math.floor(stamp_s)
        nanosec = int(round((stamp_s - sec) * 1e9))
        if nanosec >= 1_000_000_000:
            sec, nanosec = sec + 1, nanosec - 1_000_000_000
        _STAMP.pack_into(buffer, self._stamp_offset, int(sec), nanosec)
        _SIX_DOUBLES.pack_into(buffer, self._wrench_offset, *force, *torque)
        return bytes(buffer)
