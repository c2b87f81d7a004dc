"""CAN motor driver over python-can (the only module importing python-can) + simulated MIT drive.

* :func:`open_bus` -- a python-can bus: ``socketcan`` in production, ``virtual`` in tests and
  for trying the bridge without hardware (multicast transports such as ``udp_multicast`` are
  refused).
* :class:`MotorBus` -- commands several MIT drives and collects their replies without blocking;
  per joint: CAN id, direction, zero offset and an external gear ratio; fault handling.
* :class:`SimulatedMitDrive` / :class:`SimulatedMotorBus` -- drives written from the protocol
  (rotor dynamics under the drive's PD law, replies as a drive sends them) served by a thread
  on the ``virtual`` bus, so they can run in the bridge's own process.

Joint <-> motor mapping (``d`` direction +-1, ``theta0`` zero offset, ``GR`` external gear
ratio, an ideal gearbox)::

    q = d (theta - theta0) / GR        qd = d omega / GR        tau_joint = d GR tau_motor
    theta_des = theta0 + d GR q_des    omega_des = d GR qd_des  tau_ff_motor = d tau_ff / GR

The drive applies ``tau_m = tau_ff_m + kp_m (theta_des - theta) + kd_m (omega_des - omega)``;
substituting gives ``tau_joint = tau_ff + d^2 GR^2 kp_m (q_des - q) + d^2 GR^2 kd_m (qd_des -
qd)``, so the joint gains reach the drive as ``kp_m = kp / GR^2`` and ``kd_m = kd / GR^2``.

The MIT position field spans only [P_min, P_max] (+-12.5 rad for AK drives, i.e. +-0.54 rad
of joint travel behind a 23.36:1 gearbox). Reply positions wrap with that period; the driver
unwraps them (a reply at least every half period of travel is needed, i.e. at 1 kHz up to
12.5 rad/ms). When the desired or present motor angle lies outside the field, or the desired
speed outside the velocity field, the drive's PD law cannot be used: the driver then evaluates
the same law on the host and sends it as feed-forward torque with zero gains (counted as
``host_pd_cycles``).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can
import numpy as np

from qddleg_core.backend import drive_law_nm
from qddleg_core.devices import mit_protocol as mit
from qddleg_core.devices.drive_readings import DriveReadings
from qddleg_core.records import HealthStatus

FORBIDDEN_INTERFACES = frozenset({"udp_multicast", "multicast"})
"""python-can interfaces that multicast (not allowed on the project's machines)."""


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000) -> can.BusABC:
    """Open a python-can bus.

    Args:
        interface: python-can interface name (``socketcan`` in production, ``virtual`` for the
            in-process simulated bus).
        channel: Channel (``can0``; any name for ``virtual``: buses on the same name talk).
        bitrate: Bit rate (bit/s). SocketCAN takes its bit rate from ``ip link``; it is passed
            on to interfaces that set it themselves.

    Raises:
        ValueError: for a multicast interface or an unknown interface name.
    """
    if interface in FORBIDDEN_INTERFACES:
        raise ValueError(f"CAN interface {interface!r} uses multicast and is not allowed")
    if interface not in can.VALID_INTERFACES:
        raise ValueError(f"unknown CAN interface {interface!r}")
    if interface in ("virtual", "socketcan"):
        return can.Bus(interface=interface, channel=channel, receive_own_messages=False)
    return can.Bus(interface=interface, channel=channel, bitrate=int(bitrate))


@dataclass(frozen=True)
class JointMotorConfig:
    """How one joint maps onto one MIT drive.

    Attributes:
        joint: Joint name (``"hip"`` or ``"knee"``).
        can_id: The drive's CAN id (commands go to it; its replies carry it in byte 0).
        ranges: The drive model's encoding ranges.
        direction: +1 or -1: sign between motor and joint rotation.
        zero_offset_rad: Motor angle (drive frame, motor side) at joint angle 0.
        gear_ratio: External gearbox ratio (motor turns per joint turn), >= 1.
    """

    joint: str
    can_id: int
    ranges: mit.MitRanges
    direction: float = 1.0
    zero_offset_rad: float = 0.0
    gear_ratio: float = 1.0

    def __post_init__(self) -> None:
        if self.direction not in (1.0, -1.0):
            raise ValueError(f"{self.joint}: direction must be +1 or -1, got {self.direction}")
        if not 0 <= self.can_id <= 0x7FF:
            raise ValueError(f"{self.joint}: CAN id {self.can_id} is not an 11-bit id")
        if not (math.isfinite(self.gear_ratio) and self.gear_ratio > 0.0):
            raise ValueError(f"{self.joint}: gear ratio must be > 0, got {self.gear_ratio}")

    @property
    def drive_id(self) -> int:
        """The drive's id on its bus: the CAN id."""
        return self.can_id

    def joint_position(self, motor_rad: float) -> float:
        """Joint angle (rad) from the unwrapped motor angle."""
        return self.direction * (motor_rad - self.zero_offset_rad) / self.gear_ratio

    def joint_velocity(self, motor_rad_s: float) -> float:
        """Joint speed (rad/s) from the motor speed."""
        return self.direction * motor_rad_s / self.gear_ratio

    def joint_torque(self, motor_nm: float) -> float:
        """Joint torque (N m) from the motor torque (ideal gearbox)."""
        return self.direction * self.gear_ratio * motor_nm

    def motor_position(self, joint_rad: float) -> float:
        """Motor angle (rad) for a joint angle."""
        return self.zero_offset_rad + self.direction * self.gear_ratio * joint_rad

    def motor_velocity(self, joint_rad_s: float) -> float:
        """Motor speed (rad/s) for a joint speed."""
        return self.direction * self.gear_ratio * joint_rad_s

    def motor_torque(self, joint_nm: float) -> float:
        """Motor torque (N m) for a joint torque."""
        return self.direction * joint_nm / self.gear_ratio

    def motor_gain(self, joint_gain: float) -> float:
        """Motor-side kp or kd for a joint-side gain: ``gain / GR^2``."""
        return joint_gain / self.gear_ratio**2


@dataclass
class MotorStatus:
    """Live state of one drive as the driver sees it (joint side unless named motor)."""

    position_rad: float = 0.0
    velocity_rad_s: float = 0.0
    torque_nm: float = 0.0
    motor_position_rad: float = 0.0
    temperature_c: float = math.nan
    error_code: int = 0
    replies: int = 0
    last_reply_s: float = -math.inf
    turns: int = 0
    last_raw_position_rad: float | None = None
    last_latency_s: float = math.nan
    max_latency_s: float = 0.0
    pending_since_s: float | None = None
    torque_saturations: int = 0


class MotorBus(DriveReadings[MotorStatus]):
    """Commands MIT drives and collects their replies, never blocking.

    Call :meth:`enable` once, then per control cycle :meth:`poll` (drain replies, check
    timeouts) and :meth:`command` (send one frame per drive); :meth:`shutdown` at the end.

    Faults: a drive that has not answered a frame sent more than ``reply_timeout_s`` ago, or
    a drive reporting a non-zero error code, latches a fault: every drive is commanded pure
    damping (``kd = fault_damping_kd`` at the joint) for ``fault_damping_duration_s``, then
    zero torque, until :meth:`reset_fault`. Malformed frames (wrong length) and unknown frames
    (a driver id or arbitration id that is not ours) are counted and dropped; diagnostics are
    WARN for :attr:`PROBLEM_HOLD_S` after one.
    """

    PROBLEM_HOLD_S = 2.0

    def __init__(
        self,
        bus: can.BusABC,
        joints: Sequence[JointMotorConfig],
        reply_timeout_s: float = 0.05,
        fault_damping_kd: float = 0.5,
        fault_damping_duration_s: float = 1.0,
        master_id: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bus = bus
        self.joints = list(joints)
        if len({joint.can_id for joint in self.joints}) != len(self.joints):
            raise ValueError("every motor needs its own CAN id")
        self.reply_timeout_s = float(reply_timeout_s)
        self.fault_damping_kd = float(fault_damping_kd)
        self.fault_damping_duration_s = float(fault_damping_duration_s)
        self.master_id = master_id
        self.clock = clock
        # before the first reply: the pose at which the drives read zero
        self.status = [MotorStatus(position_rad=joint.joint_position(0.0))
                       for joint in self.joints]
        self._by_id = {joint.can_id: index for index, joint in enumerate(self.joints)}
        self.enabled = False
        self.enabled_at_s = -math.inf
        self.fault: str | None = None
        self.fault_at_s = math.nan
        self.frames_sent = 0
        self.send_errors = 0
        self.malformed_frames = 0
        self.unknown_frames = 0
        self.bus_errors = 0
        """CAN error frames and receive errors of the bus (not malformed frames)."""
        self.host_pd_cycles = 0
        self.cycles = 0
        self._problem_count = 0
        self._last_problem_s = -math.inf

    # --- lifecycle ----------------------------------------------------------------------
    def enable(self, set_zero: bool = False) -> None:
        """Enter motor mode on every drive (optionally set zero first)."""
        for joint in self.joints:
            if set_zero:
                self._send(joint.can_id, mit.SET_ZERO)
            self._send(joint.can_id, mit.ENTER_MOTOR_MODE)
        now = self.clock()
        for status in self.status:
            status.pending_since_s = now
            status.turns = 0
            status.last_raw_position_rad = None
        self.enabled = True
        self.enabled_at_s = now

    def shutdown(self) -> None:
        """Exit motor mode on every drive (safe to call twice)."""
        for joint in self.joints:
            self._send(joint.can_id, mit.EXIT_MOTOR_MODE)
        self.enabled = False

    def close(self) -> None:
        """Release the bus (once: a second call does nothing). The MotorBus owns its bus."""
        if getattr(self, "_closed", False):
            return
        self._closed = True
        self.bus.shutdown()

    def __enter__(self) -> MotorBus:
        return self

    def __exit__(self, *exc_info: object) -> None:
        """Exit motor mode on every drive, then release the bus."""
        try:
            self.shutdown()
        finally:
            self.close()

    def reset_fault(self) -> None:
        """Clear a latched fault and re-enter motor mode (drives must answer again in time)."""
        self.fault = None
        self.fault_at_s = math.nan
        for status in self.status:
            status.error_code = 0
        self.enable()

    # --- cyclic -------------------------------------------------------------------------
    def poll(self, wait_s: float = 0.0) -> int:
        """Read every frame waiting on the bus, then check the timeouts.

        Args:
            wait_s: With 0 (default) never block. Otherwise wait at most this long (blocking
                receive, which releases the GIL so an in-process simulated drive can answer)
                until every drive has answered its newest command.

        Returns:
            Number of valid replies taken.
        """
        taken = 0
        deadline = time.monotonic() + wait_s
        while True:
            timeout = 0.0
            if wait_s > 0.0 and any(s.pending_since_s is not None for s in self.status):
                timeout = max(0.0, deadline - time.monotonic())
            try:
                message = self.bus.recv(timeout=timeout)
            except (can.CanError, OSError, ValueError):
                self.bus_errors += 1  # the bus failed to deliver, no frame was malformed
                break
            if message is None:
                break
            taken += self._take(message)
        self._check_timeouts()
        return taken

    def command(
        self,
        position_rad: Sequence[float] | np.ndarray,
        velocity_rad_s: Sequence[float] | np.ndarray,
        kp: Sequence[float] | np.ndarray,
        kd: Sequence[float] | np.ndarray,
        feedforward_nm: Sequence[float] | np.ndarray,
        host_torque_nm: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Send one command frame per drive (joint-side setpoints in joint order).

        ``host_torque_nm`` is the drive law's torque at the newest measurement, clipped to the
        envelope (:class:`~qddleg_core.backend.DriveLaw`): sent as a pure torque command where
        the drive's PD fields cannot represent the setpoint (else the law's own torque at the
        newest reply). While a fault is latched the setpoint is replaced by damping, then zero
        torque.
        """
        if not self.enabled:
            return
        self.cycles += 1
        n = len(self.joints)
        q_des = np.asarray(position_rad, dtype=float).reshape(n)
        qd_des = np.asarray(velocity_rad_s, dtype=float).reshape(n)
        kp_j = np.asarray(kp, dtype=float).reshape(n)
        kd_j = np.asarray(kd, dtype=float).reshape(n)
        tau_ff = np.asarray(feedforward_nm, dtype=float).reshape(n)
        host = None if host_torque_nm is None else np.asarray(host_torque_nm, float).reshape(n)
        if self.fault is not None:
            host = None
            zeros = np.zeros(n)
            q_des, qd_des, kp_j, tau_ff = zeros, zeros, zeros, zeros
            damping = self.clock() - self.fault_at_s < self.fault_damping_duration_s
            kd_j = np.full(n, self.fault_damping_kd if damping else 0.0)
        now = self.clock()
        for index, joint in enumerate(self.joints):
            frame = self._motor_frame(index, joint, q_des[index], qd_des[index], kp_j[index],
                                      kd_j[index], tau_ff[index],
                                      None if host is None else float(host[index]))
            status = self.status[index]
            if self._send(joint.can_id, frame) and status.pending_since_s is None:
                status.pending_since_s = now

    def _motor_frame(self, index: int, joint: JointMotorConfig, q_des: float, qd_des: float,
                     kp: float, kd: float, tau_ff: float, host_torque: float | None) -> bytes:
        ranges = joint.ranges
        status = self.status[index]
        theta_des = joint.motor_position(q_des) if kp > 0.0 else 0.0
        omega_des = joint.motor_velocity(qd_des) if kd > 0.0 else 0.0
        kp_m, kd_m = joint.motor_gain(kp), joint.motor_gain(kd)
        tau_m = joint.motor_torque(tau_ff)
        in_field = (
            ranges.position_min_rad <= theta_des <= ranges.position_max_rad
            and ranges.velocity_min_rad_s <= omega_des <= ranges.velocity_max_rad_s
            and kp_m <= ranges.kp_max
            and kd_m <= ranges.kd_max
            and (kp == 0.0 or ranges.position_min_rad <= status.motor_position_rad
                 <= ranges.position_max_rad)
        )
        if not in_field:  # the drive's PD law cannot represent it: send the law's torque
            self.host_pd_cycles += 1
            if host_torque is None:  # used without the bridge: the law at the newest reply
                host_torque = float(drive_law_nm(q_des, qd_des, kp, kd, tau_ff,
                                                 status.position_rad, status.velocity_rad_s))
            tau_m = joint.motor_torque(host_torque)
            theta_des, omega_des, kp_m, kd_m = 0.0, 0.0, 0.0, 0.0
        if not ranges.torque_min_nm <= tau_m <= ranges.torque_max_nm:
            status.torque_saturations += 1
        return mit.pack_command(ranges, theta_des, omega_des, kp_m, kd_m, tau_m)

    def _send(self, can_id: int, data: bytes) -> bool:
        try:
            self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False),
                          timeout=0.0)
        except (can.CanError, OSError, ValueError):
            self.send_errors += 1
            return False
        self.frames_sent += 1
        return True

    def _take(self, message: can.Message) -> int:
        if message.is_error_frame:
            self.bus_errors += 1
            return 0
        if message.is_remote_frame or message.is_extended_id:
            self.unknown_frames += 1
            return 0
        data = bytes(message.data)
        if message.arbitration_id in self._by_id:
            self.unknown_frames += 1  # a command to one of our drives (another master?)
            return 0
        if self.master_id is not None and message.arbitration_id != self.master_id:
            self.unknown_frames += 1
            return 0
        if not data or data[0] not in self._by_id:
            self.unknown_frames += 1
            return 0
        index = self._by_id[data[0]]
        joint = self.joints[index]
        try:
            reply = mit.unpack_reply(joint.ranges, data)
        except mit.MitFrameError:
            self.malformed_frames += 1
            return 0
        now = self.clock()
        status = self.status[index]
        span = joint.ranges.position_span_rad
        if status.last_raw_position_rad is not None:
            jump = reply.position_rad - status.last_raw_position_rad
            if jump > 0.5 * span:
                status.turns -= 1
            elif jump < -0.5 * span:
                status.turns += 1
        status.last_raw_position_rad = reply.position_rad
        motor_rad = reply.position_rad + status.turns * span
        status.motor_position_rad = motor_rad
        status.position_rad = joint.joint_position(motor_rad)
        status.velocity_rad_s = joint.joint_velocity(reply.velocity_rad_s)
        status.torque_nm = joint.joint_torque(reply.torque_nm)
        if reply.temperature_c is not None:
            status.temperature_c = reply.temperature_c
        if status.pending_since_s is not None:
            status.last_latency_s = now - status.pending_since_s
            status.max_latency_s = max(status.max_latency_s, status.last_latency_s)
            status.pending_since_s = None
        status.replies += 1
        status.last_reply_s = now
        if reply.error_code:
            status.error_code = reply.error_code
            self._trip(f"{joint.joint} drive error {reply.error_code} "
                       f"({mit.ERROR_CODES.get(reply.error_code, 'unknown')})", now)
        return 1

    def _check_timeouts(self) -> None:
        if not self.enabled or self.fault is not None:
            return
        now = self.clock()
        for joint, status in zip(self.joints, self.status):
            # a drive answers every frame: only an unanswered frame counts (a stalled host
            # that sends nothing does not make the drives look silent)
            since = status.pending_since_s
            if since is not None and now - since > self.reply_timeout_s:
                self._trip(f"{joint.joint} motor (CAN id {joint.can_id}) has not answered "
                           f"for {now - since:.3f} s", now)
                return

    # --- reporting (positions, velocities, torques: DriveReadings) ------------------------
    def health(self, name: str) -> HealthStatus:
        """One diagnostic status for the motor bus."""
        now = self.clock()
        values: list[tuple[str, str]] = [
            ("enabled", str(self.enabled)),
            ("fault", self.fault or ""),
            ("frames_sent", str(self.frames_sent)),
            ("send_errors", str(self.send_errors)),
            ("malformed_frames", str(self.malformed_frames)),
            ("unknown_frames", str(self.unknown_frames)),
            ("bus_errors", str(self.bus_errors)),
            ("host_pd_cycles", str(self.host_pd_cycles)),
        ]
        for joint, status in zip(self.joints, self.status):
            prefix = f"{joint.joint}_"
            values += [
                (prefix + "can_id", str(joint.can_id)),
                (prefix + "replies", str(status.replies)),
                (prefix + "reply_age_s", f"{now - status.last_reply_s:.4f}"),
                (prefix + "latency_s", f"{status.last_latency_s:.6f}"),
                (prefix + "max_latency_s", f"{status.max_latency_s:.6f}"),
                (prefix + "temperature_c", f"{status.temperature_c:.1f}"),
                (prefix + "error_code", str(status.error_code)),
                (prefix + "torque_saturations", str(status.torque_saturations)),
            ]
        if self.fault is not None:
            phase = ("damping" if now - self.fault_at_s < self.fault_damping_duration_s
                     else "zero torque")
            return HealthStatus(name, HealthStatus.ERROR, f"motor fault ({phase}): {self.fault}",
                                tuple(values), "can")
        if not self.enabled:
            return HealthStatus(name, HealthStatus.WARN, "motors not in motor mode",
                                tuple(values), "can")
        problems = (self.malformed_frames + self.unknown_frames + self.send_errors
                    + self.bus_errors)
        if problems != self._problem_count:
            self._problem_count = problems
            self._last_problem_s = now
        if now - self._last_problem_s < self.PROBLEM_HOLD_S:
            return HealthStatus(name, HealthStatus.WARN,
                                f"bad frames in the last {self.PROBLEM_HOLD_S:g} s "
                                f"({self.malformed_frames} malformed, {self.unknown_frames} "
                                f"unknown, {self.bus_errors} bus errors, {self.send_errors} "
                                f"send errors in all)",
                                tuple(values), "can")
        return HealthStatus(name, HealthStatus.OK, "motors replying", tuple(values), "can")


# --- simulated drive -----------------------------------------------------------------------


@dataclass
class SimulatedMitDrive:
    """An MIT drive with its rotor, written from the protocol.

    On each frame to its CAN id it acts (special frames, or a new command) and replies with
    its state. In motor mode it applies ``tau = t_ff + kp (p_des - theta) + kd (v_des -
    omega)`` clamped to the torque range; the rotor obeys ``J domega/dt = tau - b omega -
    tau_c sign(omega) + load``. Out of motor mode the drive produces no torque.

    Attributes:
        can_id: The drive's CAN id.
        ranges: Encoding ranges (shared with the host).
        inertia_kg_m2: Rotor inertia plus any load inertia reflected to the rotor.
        viscous_nm_s_per_rad: Viscous friction b.
        coulomb_nm: Coulomb friction tau_c.
        reply_format: ``"cubemars"`` (8 bytes) or ``"classic"`` (6 bytes).
        master_id: Arbitration id of the replies.
        silent_after_s: Stop replying this long after the first frame (0: never).
        temperature_c: Reported temperature.
        error_code: Reported error code.
        rotor: Integrate its own rotor (default). False: a plant sets ``theta_rad`` and
            ``omega_rad_s`` and applies :meth:`torque_nm` to its joint every physics step
            (hardware-in-the-loop, :mod:`qddleg_core.devices.plant`); :meth:`step` does
            nothing.
    """

    can_id: int
    ranges: mit.MitRanges
    inertia_kg_m2: float = 5e-5
    viscous_nm_s_per_rad: float = 1e-5
    coulomb_nm: float = 0.0
    reply_format: str = "cubemars"
    master_id: int = 0
    silent_after_s: float = 0.0
    temperature_c: float = 30.0
    error_code: int = 0
    rotor: bool = True
    load_torque_nm: float = 0.0
    theta_rad: float = 0.0
    omega_rad_s: float = 0.0
    enabled: bool = False
    silent: bool = False
    command: mit.MitCommand = field(default_factory=lambda: mit.MitCommand(0, 0, 0, 0, 0))
    frames_received: int = 0
    first_frame_s: float | None = None

    def torque_nm(self) -> float:
        """The torque the drive applies now."""
        if not self.enabled:
            return 0.0
        c = self.command
        tau = c.torque_nm + c.kp * (c.position_rad - self.theta_rad) + c.kd * (
            c.velocity_rad_s - self.omega_rad_s)
        return min(max(tau, self.ranges.torque_min_nm), self.ranges.torque_max_nm)

    def step(self, duration_s: float, max_step_s: float = 2e-4) -> None:
        """Integrate the rotor for ``duration_s`` (semi-implicit Euler, sub-stepped); behind a
        plant (``rotor=False``) the plant moves it instead."""
        if duration_s <= 0.0 or not self.rotor:
            return
        # keep the explicit PD update stable: dt kd / J and dt sqrt(kp / J) well below 1
        c = self.command
        if c.kd > 0.0:
            max_step_s = min(max_step_s, 0.2 * self.inertia_kg_m2 / c.kd)
        if c.kp > 0.0:
            max_step_s = min(max_step_s, 0.2 * math.sqrt(self.inertia_kg_m2 / c.kp))
        max_step_s = max(max_step_s, 1e-6)
        steps = max(1, math.ceil(duration_s / max_step_s))
        dt = duration_s / steps
        for _ in range(steps):
            drive = self.torque_nm() + self.load_torque_nm
            if self.omega_rad_s == 0.0 and abs(drive) <= self.coulomb_nm:
                continue  # stiction holds the rotor
            friction = self.viscous_nm_s_per_rad * self.omega_rad_s
            friction += math.copysign(self.coulomb_nm, self.omega_rad_s if self.omega_rad_s
                                      else drive)
            accel = (drive - friction) / self.inertia_kg_m2
            new_omega = self.omega_rad_s + accel * dt
            if self.coulomb_nm > 0.0 and self.omega_rad_s * new_omega < 0.0:
                new_omega = 0.0  # Coulomb friction stops the rotor rather than reversing it
            self.omega_rad_s = new_omega
            self.theta_rad += self.omega_rad_s * dt

    def handle(self, data: bytes, now_s: float) -> bytes | None:
        """Act on a frame to this drive; the reply payload, or None when silent/invalid."""
        if self.first_frame_s is None:
            self.first_frame_s = now_s
        self.frames_received += 1
        if self.silent_after_s > 0.0 and now_s - self.first_frame_s >= self.silent_after_s:
            self.silent = True
        data = bytes(data)
        if data == mit.ENTER_MOTOR_MODE:
            self.enabled = True
        elif data == mit.EXIT_MOTOR_MODE:
            self.enabled = False
            self.command = mit.MitCommand(0, 0, 0, 0, 0)
        elif data == mit.SET_ZERO:
            self.theta_rad = 0.0
        else:
            try:
                self.command = mit.unpack_command(self.ranges, data)
            except mit.MitFrameError:
                return None  # a drive ignores frames it cannot parse
        if self.silent:
            return None
        extra = self.reply_format == "cubemars"
        return mit.pack_reply(
            self.ranges, self.can_id & 0xFF, self.theta_rad, self.omega_rad_s, self.torque_nm(),
            temperature_c=self.temperature_c if extra else None,
            error_code=self.error_code if extra else None,
        )


class SimulatedMotorBus:
    """Serves simulated drives on a python-can bus, from a background thread or synchronously.

    :meth:`start` runs a thread that waits for frames (blocking ``recv`` with a short timeout,
    so it idles without spinning), integrates every rotor up to the present wall time, lets
    the addressed drive act and sends its reply. :meth:`pump` does the same for the frames
    waiting, in the caller's thread. ``garbage_rate_hz`` injects malformed and unknown frames.
    """

    def __init__(
        self,
        bus: can.BusABC,
        drives: Sequence[SimulatedMitDrive],
        garbage_rate_hz: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bus = bus
        self.drives = {drive.can_id: drive for drive in drives}
        self.garbage_rate_hz = float(garbage_rate_hz)
        self.clock = clock
        self.lock = threading.Lock()
        self.garbage_sent = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_s = clock()
        self._next_garbage_s = self._last_s

    def start(self) -> SimulatedMotorBus:
        """Start the serving thread."""
        self._last_s = self.clock()
        self._thread = threading.Thread(target=self._run, name="sim-mit-drives", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop the thread (if started) and close the bus."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.bus.shutdown()

    def pump(self) -> int:
        """Serve every frame waiting, synchronously in the caller's thread (no blocking).

        The alternative to :meth:`start`: with the host calling ``pump()`` between sending
        its commands and polling the replies, there is no thread (and no GIL hand-off), and
        every command is answered within the same control cycle.

        Returns:
            Number of frames served.
        """
        served = 0
        while True:
            try:
                message = self.bus.recv(timeout=0.0)
            except (can.CanError, OSError):
                break
            if message is None:
                break
            self.service(message)
            served += 1
        if not served:
            self.service(None)
        return served

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                message = self.bus.recv(timeout=0.002)
            except (can.CanError, OSError):
                continue
            self.service(message)

    def service(self, message: can.Message | None) -> None:
        """Advance the rotors to now and act on ``message`` (None: time only)."""
        now = self.clock()
        with self.lock:
            for drive in self.drives.values():
                drive.step(now - self._last_s)
            self._last_s = now
            if message is not None and not message.is_extended_id:
                target = self.drives.get(message.arbitration_id)
                if target is not None:
                    reply = target.handle(bytes(message.data), now)
                    if reply is not None:
                        self._send(target.master_id, reply)
            if self.garbage_rate_hz > 0.0 and now >= self._next_garbage_s:
                self._next_garbage_s = now + 1.0 / self.garbage_rate_hz
                self._send_garbage()

    def _send(self, arbitration_id: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=arbitration_id, data=data,
                                      is_extended_id=False), timeout=0.0)
        except (can.CanError, OSError):
            pass

    def _send_garbage(self) -> None:
        some_id = next(iter(self.drives))
        patterns = [
            (0, bytes([some_id & 0xFF, 1, 2])),  # truncated reply from a known drive
            (0, bytes([0x7E, 0, 0, 0, 0, 0, 0, 0])),  # reply from an unknown drive
            (0x321, bytes([1, 2, 3, 4])),  # unrelated frame
            (0, b""),  # empty frame
        ]
        arbitration_id, data = patterns[self.garbage_sent % len(patterns)]
        self.garbage_sent += 1
        self._send(arbitration_id, data)
