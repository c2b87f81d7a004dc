"""CiA 402 drive units <-> joint SI units (pure stdlib, no CAN): encoder counts, per-mille torque.

A CiA 402 drive (Elmo Gold Twitter in the thesis's stand, section 5.1.3) reports and takes
positions in encoder counts of the motor (0x6064 position actual value, 0x607A target
position), speeds in counts per second (0x606C velocity actual value; the profile's default
velocity unit, Elmo's default too) and torques in per mille of the motor rated torque 0x6076
(0x6071 target torque, 0x6077 torque actual value, 0x60B2 torque offset, 0x6072 max torque;
INTEGER16, CiA 402 part 2). With ``d`` the direction (+-1), ``c`` the counts per motor
revolution, ``n0`` the count at joint angle 0, ``GR`` the external gear ratio and ``T_r`` the
rated torque (N m, motor side)::

    q = d 2 pi (n - n0) / (c GR)        qd = d 2 pi v / (c GR)      tau = d GR T_r m / 1000
    n = n0 + d q c GR / (2 pi)          v = d qd c GR / (2 pi)      m = 1000 d tau / (GR T_r)

Counts and per-mille values are integers on the wire: a conversion to the drive rounds to the
nearest integer and saturates at the object's range (INTEGER32 positions and speeds, INTEGER16
torques, and ``max_torque_permille`` for torques).

Encoder presets (:data:`RMB20_PRESETS`): the RLS RMB20 magnetic encoder module as listed in
RLS's RMB20 data sheet -- binary absolute resolutions 10 to 13 bit (1024 to 8192 counts per
revolution; SSI/binary output) and the incremental quadrature interpolation settings 320 to
2048 counts per revolution (after x4 decoding). These are quoted from the data sheet as
remembered when this was written (no copy at hand): confirm the ordering code of the part
fitted, or set ``counts_per_motor_rev`` explicitly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

INT16_MIN, INT16_MAX = -(2**15), 2**15 - 1
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1

RMB20_PRESETS: dict[str, int] = {
    "RMB20-abs-10bit": 1024,
    "RMB20-abs-11bit": 2048,
    "RMB20-abs-12bit": 4096,
    "RMB20-abs-13bit": 8192,
    "RMB20-inc-320": 320,
    "RMB20-inc-400": 400,
    "RMB20-inc-500": 500,
    "RMB20-inc-512": 512,
    "RMB20-inc-800": 800,
    "RMB20-inc-1000": 1000,
    "RMB20-inc-1024": 1024,
    "RMB20-inc-2000": 2000,
    "RMB20-inc-2048": 2048,
}
"""Counts per motor revolution of the RLS RMB20 variants (see the module docstring)."""


def encoder_counts_per_rev(preset: str, counts_per_motor_rev: int = 0) -> int:
    """Counts per motor revolution: ``counts_per_motor_rev`` when > 0, else the preset's.

    Raises:
        ValueError: unknown preset (and no explicit count).
    """
    if counts_per_motor_rev > 0:
        return int(counts_per_motor_rev)
    if preset not in RMB20_PRESETS:
        raise ValueError(f"unknown encoder preset {preset!r}; known: {sorted(RMB20_PRESETS)}"
                         " (or set the counts per revolution)")
    return RMB20_PRESETS[preset]


def _saturate(value: float, low: int, high: int) -> int:
    if math.isnan(value):
        return 0
    return int(max(low, min(high, round(value))))


@dataclass(frozen=True)
class Cia402JointUnits:
    """How one joint maps onto one CiA 402 drive's units.

    Attributes:
        joint: Joint name (``"hip"`` or ``"knee"``).
        node_id: The drive's CANopen node id (1..127).
        counts_per_motor_rev: Encoder counts per motor revolution (after quadrature decoding).
        gear_ratio: External gearbox ratio (motor turns per joint turn), > 0.
        rated_torque_nm: Motor rated torque (N m, motor side): the drive's 0x6076 (written in
            mN m), the unit of every per-mille torque object.
        direction: +1 or -1: sign between motor and joint rotation.
        zero_offset_counts: Motor position (counts) at joint angle 0.
        max_torque_permille: The drive's torque limit 0x6072 (per mille of rated torque).
    """

    joint: str
    node_id: int
    counts_per_motor_rev: int
    gear_ratio: float
    rated_torque_nm: float
    direction: float = 1.0
    zero_offset_counts: int = 0
    max_torque_permille: int = 1000

    def __post_init__(self) -> None:
        if self.direction not in (1.0, -1.0):
            raise ValueError(f"{self.joint}: direction must be +1 or -1, got {self.direction}")
        if not 1 <= self.node_id <= 127:
            raise ValueError(f"{self.joint}: CANopen node id {self.node_id} not in 1..127")
        if self.counts_per_motor_rev < 1:
            raise ValueError(f"{self.joint}: counts per revolution must be >= 1")
        if not (math.isfinite(self.gear_ratio) and self.gear_ratio > 0.0):
            raise ValueError(f"{self.joint}: gear ratio must be > 0, got {self.gear_ratio}")
        if not (math.isfinite(self.rated_torque_nm) and self.rated_torque_nm > 0.0):
            raise ValueError(f"{self.joint}: rated torque must be > 0, got "
                             f"{self.rated_torque_nm}")
        if not 1 <= self.max_torque_permille <= INT16_MAX:
            raise ValueError(f"{self.joint}: max torque {self.max_torque_permille} per mille "
                             f"not in 1..{INT16_MAX}")

    @property
    def rad_per_count(self) -> float:
        """Joint radians per motor count (unsigned)."""
        return 2.0 * math.pi / (self.counts_per_motor_rev * self.gear_ratio)

    @property
    def joint_nm_per_permille(self) -> float:
        """Joint N m per per-mille torque unit (unsigned)."""
        return self.gear_ratio * self.rated_torque_nm / 1000.0

    @property
    def rated_torque_mnm(self) -> int:
        """0x6076 as written to the drive (UNSIGNED32, mN m)."""
        return max(1, round(self.rated_torque_nm * 1000.0))

    # drive -> joint
    def joint_position_rad(self, counts: int) -> float:
        """Joint angle (rad) from the position actual value (counts)."""
        return self.direction * (counts - self.zero_offset_counts) * self.rad_per_count

    def joint_velocity_rad_s(self, counts_per_s: int) -> float:
        """Joint speed (rad/s) from the velocity actual value (counts/s)."""
        return self.direction * counts_per_s * self.rad_per_count

    def joint_torque_nm(self, permille: int) -> float:
        """Joint torque (N m) from a per-mille torque (ideal gearbox)."""
        return self.direction * permille * self.joint_nm_per_permille

    # joint -> drive
    def position_counts(self, joint_rad: float) -> int:
        """Target position (counts, INTEGER32) for a joint angle."""
        value = self.zero_offset_counts + self.direction * joint_rad / self.rad_per_count
        return _saturate(value, INT32_MIN, INT32_MAX)

    def velocity_counts_per_s(self, joint_rad_s: float) -> int:
        """Speed (counts/s, INTEGER32) for a joint speed."""
        return _saturate(self.direction * joint_rad_s / self.rad_per_count, INT32_MIN,
                         INT32_MAX)

    def torque_permille(self, joint_nm: float) -> int:
        """Target torque (per mille of rated, INTEGER16) for a joint torque, saturated at
        ``max_torque_permille``."""
        limit = self.max_torque_permille
        return _saturate(self.direction * joint_nm / self.joint_nm_per_permille, -limit, limit)

    def torque_saturates(self, joint_nm: float) -> bool:
        """Whether ``joint_nm`` lies beyond the drive's torque limit."""
        return abs(joint_nm) / self.joint_nm_per_permille > self.max_torque_permille + 0.5

    # motor side (the simulated drive's rotor; a plant's DriveMounting, qddleg_core.devices.plant)
    @property
    def drive_id(self) -> int:
        """The drive's id on its bus: the node id."""
        return self.node_id

    def motor_position(self, joint_rad: float) -> float:
        """Motor angle (rad, the drive's frame: 0 at 0 counts) for a joint angle:
        ``theta0 + d GR q`` with ``theta0`` the zero offset's angle."""
        return (self.motor_rad(self.zero_offset_counts)
                + self.direction * self.gear_ratio * joint_rad)

    def motor_velocity(self, joint_rad_s: float) -> float:
        """Motor speed (rad/s) for a joint speed: ``d GR qd``."""
        return self.direction * self.gear_ratio * joint_rad_s

    def joint_torque(self, motor_nm: float) -> float:
        """Joint torque (N m) from a motor torque in N m (ideal gearbox): ``d GR tau``."""
        return self.direction * self.gear_ratio * motor_nm

    def motor_rad(self, counts: float) -> float:
        """Motor angle (rad) of a count (no offset)."""
        return 2.0 * math.pi * counts / self.counts_per_motor_rev

    def motor_counts(self, motor_rad: float) -> int:
        """Motor count of a motor angle (rad, no offset)."""
        return _saturate(motor_rad * self.counts_per_motor_rev / (2.0 * math.pi), INT32_MIN,
                         INT32_MAX)


def interpolation_time_period(period_s: float) -> tuple[int, int]:
    """0x60C2 (interpolation time period): ``(value, index)`` with ``period = value 10^index``,
    value an UNSIGNED8 and index an INTEGER8 in -6..-3 (the exact one, else the closest).

    Raises:
        ValueError: a period that is not in 1 us .. 0.255 s.
    """
    if not (math.isfinite(period_s) and 1e-6 <= period_s <= 0.255):
        raise ValueError(f"interpolation period {period_s} s not in 1 us .. 0.255 s")
    best: tuple[float, int, int] | None = None
    for index in (-3, -4, -5, -6):
        value = round(period_s / 10.0**index)
        if 1 <= value <= 255:
            error = abs(value * 10.0**index - period_s)
            if best is None or error < best[0] - 1e-15:
                best = (error, value, index)
    assert best is not None
    return best[1], best[2]
