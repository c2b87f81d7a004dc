"""The bridge's ``hardware`` LegBackend: two CAN drives (hip, knee) and an ATI Net F/T.

* Drive families (``drive_families``): ``mit`` (default; MIT mini-cheetah protocol,
  :class:`.can_driver.MotorBus`) or ``cia402`` (CANopen CiA 402 drives such as the thesis's
  Elmo Gold Twitter, :class:`.cia402.Cia402Bus`, cyclic synchronous torque with the host's
  DriveLaw torque). Both are a :class:`DriveBus`; one family per bus (mixing them on one CAN
  bus is refused: an MIT drive's replies go to id 0, CANopen's NMT id).

* :meth:`~HardwareBackend.advance` services the devices once and returns at once: drain CAN
  replies, check timeouts, ask the setpoint source for the setpoint now, evaluate the drive law
  (:class:`~qddleg_core.backend.DriveLaw`, the envelope clip of every backend) at the newest
  measurement, send one command frame per drive, drain the F/T socket. The drive runs the PD
  part itself at its own rate (gains scaled through the gear, see :mod:`.can_driver`); where
  the envelope cuts the law's torque, the feed-forward sent is lowered by the cut, so that the
  drive's law at the measured state gives exactly the clipped torque (between two cycles the
  drive's PD responds to the motion since). :meth:`~HardwareBackend.read` returns the newest
  state; nothing blocks.
* Clock: :class:`~qddleg_core.clock.SteadyWallClock` -- wall-aligned at start, monotonic after
  (stamps, the trajectory schedule and every timeout never jump with the system clock).
* Rail position (hip height): the thesis's stand has a rail but does not describe a rail
  encoder, so by default the backend derives the hip height from the leg kinematics assuming
  the foot is on the ground: ``z = -p_z(q)`` and ``z_dot = -J_z(q) q_dot`` (eq. 2.9). The
  estimate is exact in stance and meaningless in flight; the F/T force tells which
  (``foot_contact`` in the diagnostics, WARN while the foot is unloaded). It is always finite
  (no NaN in ``/joint_states``). A stand with a rail encoder
  (:class:`~qddleg_core.devices.plant.RailEncoder`; the hardware-in-the-loop stand has a
  simulated one) reports the measured height instead, valid in flight too.
* Hardware-in-the-loop (:mod:`qddleg_core.simulation.hil`): with a
  :class:`~qddleg_core.devices.plant.Plant` attached (:meth:`HardwareBackend.attach_plant`),
  :meth:`~HardwareBackend.advance` first advances the plant (the simulated drives' torques act
  on the pybullet joints, the simulated Net F/T streams the ground force), then runs the same
  device cycle as on the real stand. A plant that simulates time (lockstep) gives the
  backend its clock (``simulates_time``).
* Wrench: the Net F/T under the foot reports the load the foot applies to it, in the sensor
  frame. With ``R`` the sensor's axes in the ``ground`` frame (``netft_rpy_rad``: roll, pitch,
  yaw, ``R = Rz(yaw) Ry(pitch) Rx(roll)``) and ``p`` its origin in ``ground``
  (``netft_origin_m``), the ground reaction on the foot is ``F = -R F_s`` and its moment about
  the ``ground`` origin ``T = -(R T_s + p x R F_s)``. The default (sensor upright, axes
  aligned with ``ground``, origin at the ground origin) turns the sensor's ``Fz = -weight``
  into ``force.z = +weight``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np

from qddleg_core.backend import DriveLaw, SetpointSource
from qddleg_core.clock import SteadyWallClock
from qddleg_core.contact import ContactConfig, ContactDetector
from qddleg_core.devices import can_driver
from qddleg_core.devices.mit_protocol import load_mit_presets
from qddleg_core.devices.netft import NetFtClient, check_calibration, read_calibration
from qddleg_core.devices.plant import MountedJoint, Plant, RailEncoder, SimulatedDrive
from qddleg_core.errors import CalibrationMismatchError, CalibrationReadError
from qddleg_core.kinematics import foot_jacobian, foot_position, inverse_kinematics
from qddleg_core.leg import LegDescription
from qddleg_core.records import HealthStatus, LegState, WrenchSample

JOINTS = ("hip", "knee")


def rotation_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)``."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


def ground_reaction(
    force_sensor_n: np.ndarray,
    torque_sensor_nm: np.ndarray,
    rotation: np.ndarray,
    origin_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Ground reaction on the foot in ``ground`` from a sensor reading (see module docstring)."""
    force_g = rotation @ force_sensor_n
    px, py, pz = (float(v) for v in origin_m)
    fx, fy, fz = (float(v) for v in force_g)
    moment = np.array([py * fz - pz * fy, pz * fx - px * fz, px * fy - py * fx])  # p x F
    torque_g = rotation @ torque_sensor_nm + moment
    return -force_g, -torque_g


def sensor_reading(
    force_ground_n: np.ndarray,
    torque_ground_nm: np.ndarray,
    rotation: np.ndarray,
    origin_m: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The sensor reading (sensor axes) of a ground reaction on the foot: the inverse of
    :func:`ground_reaction` (``F_s = -R^T F``, ``T_s = R^T (p x F - T)``)."""
    force_ground_n = np.asarray(force_ground_n, dtype=float)
    force_sensor = -(rotation.T @ force_ground_n)
    moment = np.cross(np.asarray(origin_m, dtype=float), force_ground_n)  # p x F
    torque_sensor = rotation.T @ (moment - np.asarray(torque_ground_nm, dtype=float))
    return force_sensor, torque_sensor


class DriveBus(Protocol):
    """What the backend needs from a drive family's host driver (MotorBus, Cia402Bus)."""

    fault: str | None

    @property
    def joints(self) -> Sequence[MountedJoint]:
        """Per joint (hip, knee): its configuration (mounting, drive id)."""
        ...

    def enable(self, set_zero: bool = False) -> None:
        """Bring the drives into operation (non-blocking)."""
        ...

    def poll(self, wait_s: float = 0.0) -> int:
        """Take the drives' newest replies (wait at most ``wait_s``), check timeouts."""
        ...

    def command(self, position_rad: Any, velocity_rad_s: Any, kp: Any, kd: Any,
                feedforward_nm: Any, host_torque_nm: Any = None) -> None:
        """Send one cycle's setpoints (joint side) and the DriveLaw's clipped torque."""
        ...

    def positions(self) -> np.ndarray:
        """Joint positions (rad)."""
        ...

    def velocities(self) -> np.ndarray:
        """Joint velocities (rad/s)."""
        ...

    def torques(self) -> np.ndarray:
        """Joint torques (N m) the drives report."""
        ...

    def reset_fault(self) -> None:
        """Clear a latched fault and enable the drives again."""
        ...

    def shutdown(self) -> None:
        """Disable the drives."""
        ...

    def close(self) -> None:
        """Release the bus."""
        ...

    def health(self, name: str) -> HealthStatus:
        """One diagnostic status."""
        ...


class DriveSimulator(Protocol):
    """In-process simulated drives serving a DriveBus's bus."""

    @property
    def drives(self) -> Mapping[int, SimulatedDrive]:
        """The simulated drives by bus id (``drives[joint.drive_id]``, see
        :class:`~qddleg_core.devices.plant.SimulatedDrives`)."""
        ...

    def pump(self) -> int:
        """Serve the frames waiting (synchronous simulators)."""
        ...

    def stop(self) -> None:
        """Stop serving and release the bus."""
        ...


def _pair(values: Any, name: str) -> list[float]:
    items = list(values) if values is not None else []
    if len(items) == 1:
        items = items * 2
    if len(items) != 2:
        raise ValueError(f"{name} needs 2 values (hip, knee), got {len(items)}")
    return [float(item) for item in items]


class HardwareBackend:
    """Two MIT CAN drives + a Net F/T as a :class:`~qddleg_core.backend.LegBackend`.

    Args:
        leg: Leg description (link lengths for the rail estimate, gear ratios, start pose).
        motors: The drives' host driver (already constructed and configured; enabled here).
        ft: The Net F/T client, or None to run without a sensor (zero wrench).
        simulator: In-process simulated drives serving ``motors``' bus, or None.
        ft_rotation: Sensor axes in ``ground``.
        ft_origin_m: Sensor origin in ``ground`` (m).
        contact: Thresholds of the shared contact detector (the controller's defaults) that
            tells the ``foot_contact`` diagnostic, fed every new F/T sample.
        set_zero_on_start: Send "set zero" before entering motor mode.
        tare_on_start: Tare the F/T at the first sample.
        simulator_threaded: The simulated drives run their own thread (else the backend pumps
            them synchronously in :meth:`advance`, right after sending the commands).
        reply_wait_s: Real drives: wait at most this long in :meth:`advance` for the replies
            to this cycle's commands (0: never block; replies are then read a cycle later).
    """

    simulates_time = False

    def __init__(
        self,
        leg: LegDescription,
        motors: DriveBus,
        ft: NetFtClient | None,
        simulator: DriveSimulator | None = None,
        ft_rotation: np.ndarray | None = None,
        ft_origin_m: np.ndarray | None = None,
        contact: ContactConfig | None = None,
        set_zero_on_start: bool = False,
        tare_on_start: bool = False,
        simulator_threaded: bool = False,
        reply_wait_s: float = 0.0,
    ) -> None:
        self.leg = leg
        self.motors = motors
        self.ft = ft
        self.simulator = simulator
        self.simulator_threaded = bool(simulator_threaded)
        self.reply_wait_s = float(reply_wait_s)
        self.ft_rotation = np.eye(3) if ft_rotation is None else np.asarray(ft_rotation, float)
        self.ft_origin_m = np.zeros(3) if ft_origin_m is None else np.asarray(ft_origin_m, float)
        self.contact = ContactDetector(contact)
        self._tare_pending = bool(tare_on_start)
        self.drive = DriveLaw((leg.hip_actuator.envelope, leg.knee_actuator.envelope))
        if getattr(motors, "drive_law", False) is None:  # the CiA 402 fault damping's clip
            motors.drive_law = self.drive  # type: ignore[attr-defined]
        self.requested_torque_nm = np.zeros(2)
        self.applied_torque_nm = np.zeros(2)
        self.cycles = 0
        self.max_service_s = 0.0
        self._closed = False
        self._clock = SteadyWallClock()
        self._wrench_cache: tuple[Any, WrenchSample] | None = None
        self.plant: Plant | None = None
        self.rail_encoder: RailEncoder | None = None
        self.motors.enable(set_zero=set_zero_on_start)
        if self.ft is not None:
            self.ft.start()

    def attach_plant(self, plant: Plant, rail_encoder: RailEncoder | None = None) -> None:
        """Put ``plant`` behind the simulated devices (hardware-in-the-loop).

        From now on :meth:`advance` advances the plant before each device cycle, and a plant
        that simulates time gives the backend its clock; ``rail_encoder`` (if any) reports
        the carriage height in :meth:`read`.
        """
        self.plant = plant
        self.rail_encoder = rail_encoder
        self.simulates_time = bool(plant.simulates_time)

    # --- LegBackend ---------------------------------------------------------------------
    def now_s(self) -> float:
        """The stand's clock (s): wall-aligned monotonic time (time passes by itself), or the
        plant's simulated time in lockstep hardware-in-the-loop."""
        if self.simulates_time and self.plant is not None:
            return self.plant.now_s()
        return self._clock.now_s()

    def advance(self, duration_s: float, source: SetpointSource) -> None:
        """Service the devices once, commanding ``source``'s setpoint now; return at once.

        With a plant attached it is advanced first (by ``duration_s`` when it simulates time,
        else to the present), so the cycle sees the plant's state at the cycle's time."""
        started = time.perf_counter()
        if self.plant is not None:
            self.plant.advance(duration_s)
        pumped = None if self.simulator_threaded else self.simulator
        if pumped is not None:
            pumped.pump()  # frames sent since the last cycle (e.g. enter motor mode)
        self.motors.poll()
        s = source.setpoint_at(self.now_s())
        requested, applied = self.drive.torques_nm(
            s, self.motors.positions().tolist(), self.motors.velocities().tolist()
        )
        cut = np.array(applied) - np.array(requested)  # zero unless the envelope clipped
        self.requested_torque_nm = np.array(requested)
        self.applied_torque_nm = np.array(applied)
        self.motors.command(s.position_rad, s.velocity_rad_s, s.kp_nm_per_rad,
                            s.kd_nm_s_per_rad, s.feedforward_nm + cut, host_torque_nm=applied)
        if pumped is not None:
            pumped.pump()  # the simulated drives answer within this cycle
            self.motors.poll()
        elif self.reply_wait_s > 0.0:
            self.motors.poll(wait_s=self.reply_wait_s)
        if self.ft is not None:
            self.ft.poll()
            if self._tare_pending and self.ft.tare():
                self._tare_pending = False
        self.cycles += 1
        self.max_service_s = max(self.max_service_s, time.perf_counter() - started)

    def read(self) -> tuple[LegState, WrenchSample]:
        """Newest joint state (rail from kinematics) and ground wrench; never blocks."""
        now = self.now_s()
        q = self.motors.positions()
        qd = self.motors.velocities()
        tau = self.motors.torques()
        l1, l2 = self.leg.thigh.length_m, self.leg.shank.length_m
        _, foot_z = foot_position(q[0], q[1], l1, l2)
        jacobian = foot_jacobian(float(q[0]), float(q[1]), l1, l2)
        z = -float(foot_z)
        z_dot = -float(jacobian[1] @ qd)
        if self.rail_encoder is not None:
            z, z_dot = self.rail_encoder.rail_m()
        if not (math.isfinite(z) and math.isfinite(z_dot)):
            z, z_dot = 0.0, 0.0
        state = LegState(
            stamp_s=now,
            position=np.array([z, q[0], q[1]]),
            velocity=np.array([z_dot, qd[0], qd[1]]),
            effort=np.array([0.0, tau[0], tau[1]]),
        )
        return state, self._wrench(now)

    def _wrench(self, now: float) -> WrenchSample:
        sample = self.ft.latest if self.ft is not None else None
        if sample is None:
            return WrenchSample(now, np.zeros(3), np.zeros(3))
        if self._wrench_cache is None or self._wrench_cache[0] is not sample:
            force, torque = ground_reaction(sample.force_n, sample.torque_nm, self.ft_rotation,
                                            self.ft_origin_m)
            # lockstep HIL: records arrive within the advance that made them, at plant time
            stamp = (now if self.simulates_time
                     else self._clock.from_monotonic_s(sample.received_s))
            self._wrench_cache = (sample, WrenchSample(stamp, force, torque))
            self.contact.update(stamp, float(force[2]))
        return self._wrench_cache[1]

    def reset(self) -> None:
        """Clear a latched motor fault and re-enter motor mode (the leg is not moved; a
        hardware-in-the-loop plant puts its simulated leg back into the start pose)."""
        if self.plant is not None:
            self.plant.reset()
        self.motors.reset_fault()

    def tare(self) -> bool:
        """Bias the F/T sensor (the bridge's tare service, where it offers one)."""
        return self.ft.tare() if self.ft is not None else False

    def health(self) -> list[HealthStatus]:
        """Motor bus, F/T stream and rail-estimate diagnostics."""
        statuses = [self.motors.health("qddleg hardware: motors")]
        if self.ft is not None:
            statuses.append(self.ft.health("qddleg hardware: force/torque"))
        else:
            statuses.append(HealthStatus("qddleg hardware: force/torque", HealthStatus.WARN,
                                         "no F/T sensor configured (wrench is zero)"))
        self.read()  # feeds the newest F/T sample to the contact detector
        contact = self.contact.in_contact is True
        encoder = self.rail_encoder is not None
        values = (
            ("rail_source", "rail encoder" if encoder
             else "kinematics (hip height with the foot on the ground)"),
            ("foot_contact", str(contact)),
            ("cycles", str(self.cycles)),
            ("max_service_s", f"{self.max_service_s:.6f}"),
            ("simulated_motors", str(self.simulator is not None)),
            ("hardware_in_the_loop", str(self.plant is not None)),
        )
        level = HealthStatus.OK if contact or encoder or self.ft is None else HealthStatus.WARN
        message = ("rail from its encoder" if encoder else
                   "rail from kinematics, foot on the ground" if contact else
                   "rail from kinematics; foot unloaded: rail estimate not valid in flight")
        statuses.append(HealthStatus("qddleg hardware: rail", level, message, values))
        return statuses

    def close(self) -> None:
        """Exit motor mode on every drive, stop the F/T stream, release the buses."""
        if self._closed:
            return
        self._closed = True
        try:
            self.motors.shutdown()
            if self.simulator is not None:  # let the simulated drives see the exit frames
                if self.simulator_threaded:
                    time.sleep(0.01)
                else:
                    self.simulator.pump()
        finally:
            if self.ft is not None:
                self.ft.close()
            self.motors.close()
            if self.simulator is not None:
                self.simulator.stop()
            if self.plant is not None:
                self.plant.close()


def rotor_side_inertia_kg_m2(leg: LegDescription, joint: str, gear_ratio: float) -> float:
    """A simulated rotor's inertia: the rotor's plus the link's about its joint through GR^2."""
    actuator = leg.actuator(joint)
    link = leg.thigh if joint == "hip" else leg.shank
    link_inertia = link.inertia_kg_m2 + link.mass_kg * (link.com_fraction * link.length_m) ** 2
    rotor = actuator.motor.rotor_inertia_kg_m2 * actuator.motor.internal_gear_ratio**2
    return max(rotor + link_inertia / gear_ratio**2, 1e-7)


def standing_pose(leg: LegDescription) -> tuple[float, float]:
    """Joint angles of the standing pose (foot at the stand height below the hip)."""
    return inverse_kinematics(leg.foot_offset_x_m, -leg.stand_height_m, leg.thigh.length_m,
                              leg.shank.length_m)


def _netft_calibration(ft: NetFtClient, p: Mapping[str, Any]) -> None:
    """``netft_calibration``: ``parameters`` (use them), ``check`` (read the box's page and
    refuse differing counts, rate or calibration index), ``sensor`` (take the box's counts,
    converted to N and N m; the rate and the index are still checked)."""
    mode = str(p.get("netft_calibration", "parameters"))
    if mode == "parameters":
        return
    if mode not in ("check", "sensor"):
        raise ValueError(f"netft_calibration must be parameters, check or sensor, got {mode!r}")
    index = int(p.get("netft_calibration_index", -1))
    calibration = read_calibration(ft.sensor_address, int(p.get("netft_http_port", 80)),
                                   float(p.get("netft_http_timeout_s", 1.0)))
    if mode == "sensor":
        ft.use_calibration(calibration)
    check_calibration(calibration, ft.counts_per_force, ft.counts_per_torque, ft.rate_hz,
                      index if index >= 0 else None, field_prefix="netft_")
    ft.calibration = calibration


def create_backend(
    parameters: Mapping[str, Any], leg: LegDescription, simulated_rotors: bool = True,
    drive_clock: Callable[[], float] | None = None,
) -> HardwareBackend:
    """The backend from the bridge's parameter values (see qddleg_ros/backends.py).

    ``simulated_rotors=False`` (hardware-in-the-loop, :mod:`qddleg_core.simulation.hil`):
    the simulated drives do not integrate rotors of their own; a plant attached afterwards
    moves them. ``drive_clock``: the clock of the drive bus's timeouts (reply, heartbeat,
    TPDO age, fault damping; default the monotonic wall clock) -- a lockstep plant's simulated
    time, so that a slow cycle on a loaded machine (or the bridge waiting for the controller)
    is no missed reply.

    Raises:
        ValueError: on inconsistent parameters (the node reports it and does not start);
            :class:`~qddleg_core.errors.CalibrationMismatchError` (a ``ConfigError``) when
            ``netft_calibration`` is ``check``/``sensor`` and the box's calibration differs.
        CalibrationReadError: the box's calibration page could not be read (a
            ``RuntimeError``: the node reports that the backend cannot start).
    """
    p = dict(parameters)
    contact = ContactConfig(  # checked before any device is opened
        contact_on_n=float(p.get("contact_on_n", 2.0)),
        contact_off_n=float(p.get("contact_off_n", 1.0)),
        contact_samples=int(p.get("contact_samples", 2)),
    )
    families = [str(f) for f in p.get("drive_families", ["mit", "mit"])]
    if len(families) == 1:
        families *= 2
    for family in families:
        if family not in DRIVE_FAMILIES:
            raise ValueError(f"drive_families: unknown family {family!r}; known: "
                             f"{list(DRIVE_FAMILIES)}")
    if len(families) != 2 or families[0] != families[1]:
        raise ValueError("drive_families: one family for both joints (an MIT drive replies "
                         "on CAN id 0, CANopen's NMT id, so the two cannot share a bus)")
    family = families[0]
    can_ids = [int(v) for v in _pair(p.get("motor_can_ids", [1, 2]), "motor_can_ids")]
    directions = _pair(p.get("motor_directions", [1.0, 1.0]), "motor_directions")
    leg_gears = (leg.hip_actuator.gear_ratio, leg.knee_actuator.gear_ratio)
    gears = [g if g > 0.0 else leg_gears[i]
             for i, g in enumerate(_pair(p.get("gear_ratios", [0.0, 0.0]), "gear_ratios"))]
    if bool(p.get("joint_zero_at_stand_pose", True)):
        zero_pose = list(standing_pose(leg))
    else:
        zero_pose = _pair(p.get("joint_zero_positions_rad", [0.0, 0.0]),
                          "joint_zero_positions_rad")
    rpy = [float(v) for v in p.get("netft_rpy_rad", [0.0, 0.0, 0.0])]
    origin = [float(v) for v in p.get("netft_origin_m", [0.0, 0.0, 0.0])]
    if len(rpy) != 3 or len(origin) != 3:
        raise ValueError("netft_rpy_rad and netft_origin_m need 3 values each")
    interface = str(p.get("can_interface", "socketcan"))
    channel = str(p.get("can_channel", "can0"))
    simulate = bool(p.get("simulate_motors", False))
    if simulate and interface != "virtual":
        raise ValueError("simulate_motors needs can_interface 'virtual'")
    motors: DriveBus
    simulator: DriveSimulator | None
    if family == "cia402":
        if bool(p.get("motor_set_zero_on_start", False)):
            raise ValueError("motor_set_zero_on_start is not supported with cia402 drives "
                             "(zero them by the drive's homing or joint_zero_positions_rad)")
        from qddleg_core.devices import cia402_backend

        motors, simulator = cia402_backend.create_drives(p, leg, can_ids, directions, gears,
                                                         zero_pose, interface, channel,
                                                         simulate, simulated_rotors,
                                                         drive_clock)
        threaded = bool(p.get("sim_motor_thread", False))
        reply_wait_s = float(p.get("cia402_tpdo_wait_s", 0.0005))
    else:
        motors, simulator = _create_mit_drives(p, leg, can_ids, directions, gears, zero_pose,
                                               interface, channel, simulate, simulated_rotors,
                                               drive_clock)
        threaded = bool(p.get("sim_motor_thread", False))
        reply_wait_s = float(p.get("motor_reply_wait_s", 0.0))
    ft = None
    if bool(p.get("netft_enabled", True)):
        try:
            ft = NetFtClient(
                sensor_address=str(p.get("netft_address", "127.0.0.1")),
                sensor_port=int(p.get("netft_port", 49152)),
                local_address=str(p.get("netft_local_address", "127.0.0.1")),
                counts_per_force=float(p.get("netft_counts_per_force", 1e6)),
                counts_per_torque=float(p.get("netft_counts_per_torque", 1e6)),
                rate_hz=float(p.get("netft_rate_hz", 1000.0)),
                stale_timeout_s=float(p.get("netft_stale_timeout_s", 0.05)),
                hardware_bias=bool(p.get("netft_hardware_bias", False)),
                buffered=bool(p.get("netft_buffered", False)),
                sequence_window=int(p.get("netft_sequence_window", 1000)),
                start_retry_max_s=float(p.get("netft_start_retry_max_s", 1.0)),
                tare_samples=int(p.get("netft_tare_samples", 1)),
            )
        except (OSError, ValueError) as error:
            motors.close()
            if simulator is not None:
                simulator.stop()
            raise ValueError(f"cannot open the Net F/T client: {error}") from error
        try:
            _netft_calibration(ft, p)
        except (CalibrationReadError, CalibrationMismatchError, ValueError):
            ft.close()
            motors.close()
            if simulator is not None:
                simulator.stop()
            raise
    return HardwareBackend(
        leg, motors, ft, simulator,
        ft_rotation=rotation_rpy(*rpy),
        ft_origin_m=np.array(origin),
        contact=contact,
        set_zero_on_start=bool(p.get("motor_set_zero_on_start", False)),
        tare_on_start=bool(p.get("netft_tare_on_start", False)),
        simulator_threaded=threaded,
        reply_wait_s=reply_wait_s,
    )


DRIVE_FAMILIES = ("mit", "cia402")
"""Values of ``drive_families``: MIT mini-cheetah protocol, CANopen CiA 402."""


def _create_mit_drives(
    p: Mapping[str, Any], leg: LegDescription, can_ids: Sequence[int],
    directions: Sequence[float], gears: Sequence[float], zero_pose: Sequence[float],
    interface: str, channel: str, simulate: bool, simulated_rotors: bool = True,
    clock: Callable[[], float] | None = None,
) -> tuple[can_driver.MotorBus, can_driver.SimulatedMotorBus | None]:
    """The MIT drives' host driver (and simulated drives) from the parameters."""
    presets = load_mit_presets()
    models = [str(m) for m in p.get("motor_models", ["thesis_bldc", "thesis_bldc"])]
    if len(models) == 1:
        models *= 2
    for model in models:
        if model not in presets:
            raise ValueError(f"unknown motor model {model!r}; known: {sorted(presets)}")
    joints = [
        can_driver.JointMotorConfig(
            joint=JOINTS[i],
            can_id=can_ids[i],
            ranges=presets[models[i]],
            direction=directions[i],
            # the drive reads 0 at joint angle zero_pose[i]: theta0 = -d GR q0
            zero_offset_rad=-directions[i] * gears[i] * zero_pose[i],
            gear_ratio=gears[i],
        )
        for i in range(2)
    ]
    simulator = None
    if simulate:
        silent_after = _pair(p.get("sim_motor_silent_after_s", [0.0, 0.0]),
                             "sim_motor_silent_after_s")
        drives = []
        for i, name in enumerate(JOINTS):
            drives.append(can_driver.SimulatedMitDrive(
                can_id=can_ids[i],
                ranges=presets[models[i]],
                inertia_kg_m2=rotor_side_inertia_kg_m2(leg, name, gears[i]),
                viscous_nm_s_per_rad=float(p.get("sim_motor_viscous_nm_s_per_rad", 1e-6)),
                coulomb_nm=float(p.get("sim_motor_coulomb_nm", 0.002)),
                reply_format=str(p.get("sim_motor_reply_format", "cubemars")),
                silent_after_s=silent_after[i],
                rotor=simulated_rotors,
            ))
        simulator = can_driver.SimulatedMotorBus(
            can_driver.open_bus(interface, channel), drives,
            garbage_rate_hz=float(p.get("sim_garbage_rate_hz", 0.0)),
        )
        if bool(p.get("sim_motor_thread", False)):
            simulator.start()
    try:
        motors = can_driver.MotorBus(
            can_driver.open_bus(interface, channel, int(p.get("can_bitrate", 1_000_000))),
            joints,
            reply_timeout_s=float(p.get("motor_reply_timeout_s", 0.05)),
            fault_damping_kd=float(p.get("motor_fault_damping_kd", 0.5)),
            fault_damping_duration_s=float(p.get("motor_fault_damping_duration_s", 1.0)),
            clock=clock if clock is not None else time.monotonic,
        )
    except Exception:
        if simulator is not None:
            simulator.stop()
        raise
    return motors, simulator
