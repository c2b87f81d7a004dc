"""The MIT mini-cheetah CAN protocol ("MIT mode" of T-motor/CubeMars AK drives and compatible).

Pure stdlib; no python-can here. Sources (see ``config/mit_motors.yaml`` and docs/hardware.md):

* Ben Katz's mini-cheetah motor controller firmware and CanMasterTest (``math_ops.cpp``:
  ``float_to_uint``/``uint_to_float``; ``pack_cmd``/``unpack_reply``), as mirrored in
  e.g. github.com/threevc/TMotor-Motor-Control-via-ROS (``motor_functions.ino``).
* CubeMars AK series driver manual, "MIT mode" chapter (special frames, 8-byte reply with
  temperature and error code), as implemented in github.com/neurobionics/TMotorCANControl
  (``src/TMotorCANControl/mit_can.py``: ``MIT_Params``, ``parse_MIT_message``).

Frames (standard 11-bit ids, 8 data bytes unless said):

* special commands to the drive's CAN id: ``FF FF FF FF FF FF FF FC`` enter motor mode,
  ``... FD`` exit motor mode, ``... FE`` set the current position as zero;
* command (to the drive's CAN id), big-endian bit fields::

      byte 0..1  position      16 bit   [P_min, P_max] rad
      byte 2..3h velocity      12 bit   [V_min, V_max] rad/s
      byte 3l..4 kp            12 bit   [Kp_min, Kp_max] N m/rad
      byte 5..6h kd            12 bit   [Kd_min, Kd_max] N m s/rad
      byte 6l..7 torque (ff)   12 bit   [T_min, T_max] N m

* reply (drive -> host; the host tells drives apart by byte 0, the arbitration id is the
  drive's master id): ``byte 0`` driver id, ``1..2`` position 16 bit, ``3..4h`` velocity
  12 bit, ``4l..5`` torque 12 bit (the drive's q-current times its torque constant, over
  [T_min, T_max]). **Classic** replies (mini-cheetah firmware) are 6 bytes; the **CubeMars**
  8-byte reply adds ``byte 6`` temperature and ``byte 7`` error code. :func:`unpack_reply`
  accepts both (chosen by the frame length); :func:`pack_reply` writes either.

The temperature byte: the default offset -40 (``temperature_c = byte - 40``,
:attr:`MitRanges.temperature_offset_c`) rests on one piece of evidence, the temperature range
-40..215 degC that this project's first reading of the CubeMars AK driver manual noted for the
8-byte reply (an 8-bit value over a span of 255 with offset -40). It has not been
re-confirmed: the reply table of the CubeMars "AK Series Actuator Driver Manual V1.0.8"
(MIT power mode, p. 49) only names byte 6 "Motor temperature", without a scale; other hosts
read it differently -- TMotorCANControl takes the byte as degC directly (offset 0), an
AK70-10 host library (``AKMotor_Constants.h``) as a field over -20..127 degC. The offset is
therefore a per-preset field, and the bench check decides: a drive at room temperature
(~25 degC) reports a byte near 65 if the offset is -40, near 25 if it is 0.

Presets (``config/mit_motors.yaml``): the ranges are firmware constants that differ between
firmware releases of one model, so versioned presets are named ``MODEL@FIRMWARE``
(e.g. ``AK80-9@fw-manual-1.0.8`` V +-50 rad/s, ``AK80-9@fw-alt-25.64`` V +-25.64 rad/s) with a
``firmware`` field; the file's ``aliases`` keep the old plain names (``AK80-9``, ``AK70-10``)
as documented aliases. The MIT protocol cannot report the drive's firmware version (no such
frame): read it with the vendor's tool (the file's header says how, and how to check the
ranges on the drive).

``float_to_uint`` is the reference firmware's truncating map ``int((x - min) * (2^b - 1) /
span)`` after clamping ``x`` to the range, with a 1e-9-step guard so the range's upper end maps
exactly to ``2^b - 1`` despite floating-point rounding; ``uint_to_float`` is
``x * span / (2^b - 1) + min``. A round trip is therefore within one quantisation step
``span / (2^b - 1)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from qddleg_core.errors import ConfigError
from qddleg_core.validation import require_finite, require_keys, require_ordered

ENTER_MOTOR_MODE = bytes([0xFF] * 7 + [0xFC])
"""Special frame: enter motor mode (the drive starts its current loop and PD law)."""
EXIT_MOTOR_MODE = bytes([0xFF] * 7 + [0xFD])
"""Special frame: exit motor mode (the drive stops producing torque)."""
SET_ZERO = bytes([0xFF] * 7 + [0xFE])
"""Special frame: take the present rotor position as zero."""

SPECIAL_FRAMES: dict[bytes, str] = {
    ENTER_MOTOR_MODE: "enter_motor_mode",
    EXIT_MOTOR_MODE: "exit_motor_mode",
    SET_ZERO: "set_zero",
}

POSITION_BITS = 16
FIELD_BITS = 12
CLASSIC_REPLY_LENGTH = 6
CUBEMARS_REPLY_LENGTH = 8
COMMAND_LENGTH = 8

ERROR_CODES: dict[int, str] = {
    0: "no error",
    1: "over temperature",
    2: "over current",
    3: "over voltage",
    4: "under voltage",
    5: "encoder fault",
    6: "phase current unbalance",
}
"""CubeMars MIT-mode reply error codes (byte 7 of the 8-byte reply)."""


class MitFrameError(ValueError):
    """A CAN frame is not a valid MIT-protocol frame (length, content)."""


def float_to_uint(x: float, x_min: float, x_max: float, bits: int) -> int:
    """Map ``x`` in ``[x_min, x_max]`` onto ``[0, 2^bits - 1]`` (reference firmware, truncating).

    ``x`` is clamped to the range first (the host-side ``pack_cmd`` does the same); a NaN maps
    to the range's middle rather than to an undefined integer.
    """
    span = x_max - x_min
    top = (1 << bits) - 1
    if not math.isfinite(x):
        x = x_max if x == math.inf else x_min if x == -math.inf else 0.5 * (x_min + x_max)
    x = min(max(x, x_min), x_max)
    scaled = (x - x_min) * top / span
    return min(top, max(0, int(scaled + 1e-9)))


def uint_to_float(x_int: int, x_min: float, x_max: float, bits: int) -> float:
    """Map ``x_int`` in ``[0, 2^bits - 1]`` back onto ``[x_min, x_max]`` (reference firmware)."""
    span = x_max - x_min
    return x_int * span / ((1 << bits) - 1) + x_min


def quantisation_step(x_min: float, x_max: float, bits: int) -> float:
    """One least-significant bit of a field: ``span / (2^bits - 1)``."""
    return (x_max - x_min) / ((1 << bits) - 1)


@dataclass(frozen=True)
class MitRanges:
    """The encoding ranges of one drive model (firmware constants, not physical limits).

    Attributes:
        model: Preset name (e.g. ``"AK80-9"``).
        position_min_rad: P_min (rad, at the motor module's output).
        position_max_rad: P_max (rad).
        velocity_min_rad_s: V_min (rad/s).
        velocity_max_rad_s: V_max (rad/s).
        torque_min_nm: T_min (N m).
        torque_max_nm: T_max (N m).
        kp_min: Kp_min (N m/rad).
        kp_max: Kp_max (N m/rad).
        kd_min: Kd_min (N m s/rad).
        kd_max: Kd_max (N m s/rad).
        temperature_offset_c: Added to the reply's temperature byte to give degC (see the
            module docstring for the evidence behind the default -40).
        source: Where the numbers come from.
        firmware: Which drive firmware uses these ranges (versioned presets), or "".
    """

    model: str
    position_min_rad: float
    position_max_rad: float
    velocity_min_rad_s: float
    velocity_max_rad_s: float
    torque_min_nm: float
    torque_max_nm: float
    kp_min: float
    kp_max: float
    kd_min: float
    kd_max: float
    temperature_offset_c: float = -40.0
    source: str = ""
    firmware: str = ""

    @property
    def position_span_rad(self) -> float:
        """P_max - P_min: the period with which reply positions wrap (rad)."""
        return self.position_max_rad - self.position_min_rad

    @staticmethod
    def from_mapping(model: str, data: Mapping[str, Any]) -> MitRanges:
        """Build and validate from a ``config/mit_motors.yaml`` entry.

        Raises:
            ConfigError: on a missing, non-finite or inverted range.
        """
        field = f"mit_motors.{model}"
        pairs = (
            ("position_min_rad", "position_max_rad"),
            ("velocity_min_rad_s", "velocity_max_rad_s"),
            ("torque_min_nm", "torque_max_nm"),
            ("kp_min", "kp_max"),
            ("kd_min", "kd_max"),
        )
        require_keys(field, data, tuple(name for pair in pairs for name in pair))
        values: dict[str, float] = {}
        for low, high in pairs:
            values[low] = require_finite(f"{field}.{low}", data[low])
            values[high] = require_finite(f"{field}.{high}", data[high])
            require_ordered(f"{field}.{low}", values[low], values[high])
        for gain in ("kp_min", "kd_min"):
            if values[gain] < 0.0:
                raise ConfigError(f"{field}.{gain}", "gains cannot be negative")
        offset = require_finite(
            f"{field}.temperature_offset_c", data.get("temperature_offset_c", -40.0)
        )
        return MitRanges(
            model=model,
            temperature_offset_c=offset,
            source=str(data.get("source", "")),
            firmware=str(data.get("firmware", "")),
            **values,
        )


def load_mit_presets(path: Path | None = None) -> dict[str, MitRanges]:
    """Every preset of ``config/mit_motors.yaml`` (or ``path``), aliases included.

    An alias (``aliases: {old name: preset}``) maps to the very preset it names (its
    :attr:`MitRanges.model` is the preset's name).

    Raises:
        ConfigError: unreadable file, invalid preset, or an alias to no preset / shadowing one.
    """
    if path is None:
        from qddleg_core.leg import config_path

        path = config_path("mit_motors.yaml")
    try:
        with open(path, encoding="utf-8") as stream:
            data = yaml.safe_load(stream)
    except OSError as error:
        raise ConfigError(str(path), f"cannot read: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise ConfigError(str(path), f"invalid YAML: {error}") from None
    models = require_keys(str(path), data, ("mit_motors",))["mit_motors"]
    if not isinstance(models, Mapping) or not models:
        raise ConfigError("mit_motors", "expected a non-empty mapping of presets")
    presets = {str(name): MitRanges.from_mapping(str(name), spec)
               for name, spec in models.items()}
    aliases = data.get("aliases") or {}
    if not isinstance(aliases, Mapping):
        raise ConfigError("aliases", "expected a mapping of old name -> preset name")
    for alias, target in aliases.items():
        if str(alias) in presets:
            raise ConfigError(f"aliases.{alias}", "shadows a preset of that name")
        if str(target) not in presets:
            raise ConfigError(f"aliases.{alias}", f"names no preset: {target!r}")
        presets[str(alias)] = presets[str(target)]
    return presets


@dataclass(frozen=True)
class MitCommand:
    """A decoded command frame (motor-side units)."""

    position_rad: float
    velocity_rad_s: float
    kp: float
    kd: float
    torque_nm: float


@dataclass(frozen=True)
class MitReply:
    """A decoded reply frame (motor-side units).

    Attributes:
        driver_id: Byte 0, the replying drive's CAN id.
        position_rad: Position, wrapped into [P_min, P_max] by the encoding.
        velocity_rad_s: Velocity.
        torque_nm: Torque estimate (q-current times the drive's torque constant).
        temperature_c: Drive temperature (8-byte replies only), else None.
        error_code: Error code (8-byte replies only; see :data:`ERROR_CODES`), else None.
    """

    driver_id: int
    position_rad: float
    velocity_rad_s: float
    torque_nm: float
    temperature_c: float | None = None
    error_code: int | None = None


def pack_command(
    ranges: MitRanges,
    position_rad: float,
    velocity_rad_s: float,
    kp: float,
    kd: float,
    torque_nm: float,
) -> bytes:
    """Encode a command frame; every value is clamped to its range first.

    All-full-scale position, velocity and gains with a torque code of 0xFFC..0xFFE would be
    byte-identical to a special frame; the torque is then lowered by LSBs to 0xFFB.
    """
    p = float_to_uint(position_rad, ranges.position_min_rad, ranges.position_max_rad, 16)
    v = float_to_uint(velocity_rad_s, ranges.velocity_min_rad_s, ranges.velocity_max_rad_s, 12)
    kp_int = float_to_uint(kp, ranges.kp_min, ranges.kp_max, 12)
    kd_int = float_to_uint(kd, ranges.kd_min, ranges.kd_max, 12)
    t = float_to_uint(torque_nm, ranges.torque_min_nm, ranges.torque_max_nm, 12)
    if (p, v, kp_int, kd_int) == (0xFFFF, 0xFFF, 0xFFF, 0xFFF) and t in (0xFFC, 0xFFD, 0xFFE):
        t = 0xFFB  # would read as a special frame: one torque LSB less
    return bytes(
        [
            p >> 8,
            p & 0xFF,
            v >> 4,
            ((v & 0xF) << 4) | (kp_int >> 8),
            kp_int & 0xFF,
            kd_int >> 4,
            ((kd_int & 0xF) << 4) | (t >> 8),
            t & 0xFF,
        ]
    )


def unpack_command(ranges: MitRanges, data: bytes) -> MitCommand:
    """Decode a command frame (what a drive does on reception).

    Raises:
        MitFrameError: if ``data`` is not 8 bytes or is a special frame.
    """
    data = bytes(data)
    if len(data) != COMMAND_LENGTH:
        raise MitFrameError(f"command frame must have 8 bytes, got {len(data)}")
    if data in SPECIAL_FRAMES:
        raise MitFrameError(f"{SPECIAL_FRAMES[data]} is a special frame, not a command")
    p = (data[0] << 8) | data[1]
    v = (data[2] << 4) | (data[3] >> 4)
    kp_int = ((data[3] & 0xF) << 8) | data[4]
    kd_int = (data[5] << 4) | (data[6] >> 4)
    t = ((data[6] & 0xF) << 8) | data[7]
    return MitCommand(
        position_rad=uint_to_float(p, ranges.position_min_rad, ranges.position_max_rad, 16),
        velocity_rad_s=uint_to_float(v, ranges.velocity_min_rad_s, ranges.velocity_max_rad_s, 12),
        kp=uint_to_float(kp_int, ranges.kp_min, ranges.kp_max, 12),
        kd=uint_to_float(kd_int, ranges.kd_min, ranges.kd_max, 12),
        torque_nm=uint_to_float(t, ranges.torque_min_nm, ranges.torque_max_nm, 12),
    )


def wrap_position(ranges: MitRanges, position_rad: float) -> float:
    """A multi-turn position wrapped into [P_min, P_max) as the reply encoding wraps it.

    The firmware packs its multi-turn angle without clamping, so the 16-bit field overflows
    and the reported position jumps by ``P_max - P_min`` (TMotorCANControl notes the same).
    """
    span = ranges.position_span_rad
    return (position_rad - ranges.position_min_rad) % span + ranges.position_min_rad


def pack_reply(
    ranges: MitRanges,
    driver_id: int,
    position_rad: float,
    velocity_rad_s: float,
    torque_nm: float,
    temperature_c: float | None = None,
    error_code: int | None = None,
) -> bytes:
    """Encode a reply as a drive sends it: 6 bytes (classic), or 8 bytes when a temperature
    and an error code are given (CubeMars). The position is wrapped (:func:`wrap_position`);
    velocity and torque saturate at their range ends."""
    if not 0 <= driver_id <= 0xFF:
        raise ValueError(f"driver id {driver_id} does not fit in one byte")
    p = float_to_uint(
        wrap_position(ranges, position_rad), ranges.position_min_rad, ranges.position_max_rad, 16
    )
    v = float_to_uint(velocity_rad_s, ranges.velocity_min_rad_s, ranges.velocity_max_rad_s, 12)
    t = float_to_uint(torque_nm, ranges.torque_min_nm, ranges.torque_max_nm, 12)
    frame = [driver_id, p >> 8, p & 0xFF, v >> 4, ((v & 0xF) << 4) | (t >> 8), t & 0xFF]
    if temperature_c is not None or error_code is not None:
        raw_temperature = int(round((temperature_c or 0.0) - ranges.temperature_offset_c))
        frame += [min(255, max(0, raw_temperature)), int(error_code or 0) & 0xFF]
    return bytes(frame)


def unpack_reply(ranges: MitRanges, data: bytes) -> MitReply:
    """Decode a 6-byte (classic) or 8-byte (CubeMars) reply.

    Raises:
        MitFrameError: on any other length, or an 8-byte special frame.
    """
    data = bytes(data)
    if len(data) not in (CLASSIC_REPLY_LENGTH, CUBEMARS_REPLY_LENGTH):
        raise MitFrameError(f"reply frame must have 6 or 8 bytes, got {len(data)}")
    if data in SPECIAL_FRAMES:
        raise MitFrameError(f"{SPECIAL_FRAMES[data]} is a special frame, not a reply")
    p = (data[1] << 8) | data[2]
    v = (data[3] << 4) | (data[4] >> 4)
    t = ((data[4] & 0xF) << 8) | data[5]
    temperature = error = None
    if len(data) == CUBEMARS_REPLY_LENGTH:
        temperature = data[6] + ranges.temperature_offset_c
        error = int(data[7])
    return MitReply(
        driver_id=int(data[0]),
        position_rad=uint_to_float(p, ranges.position_min_rad, ranges.position_max_rad, 16),
        velocity_rad_s=uint_to_float(v, ranges.velocity_min_rad_s, ranges.velocity_max_rad_s, 12),
        torque_nm=uint_to_float(t, ranges.torque_min_nm, ranges.torque_max_nm, 12),
        temperature_c=temperature,
        error_code=error,
    )
