"""Hardware-in-the-loop stand: the pybullet leg behind the real device interfaces.

The bridge's ``hil`` backend is the :class:`~qddleg_core.devices.hardware_backend.
HardwareBackend` -- either drive family (``drive_families``: MIT codec and
:class:`~qddleg_core.devices.can_driver.MotorBus`, or CANopen CiA 402 and
:class:`~qddleg_core.devices.cia402.Cia402Bus`) on the python-can ``virtual`` bus,
:class:`~qddleg_core.devices.netft.NetFtClient` over a real UDP RDT stream on 127.0.0.1, the
mounting transform, tare and diagnostics, all unchanged -- with a :class:`HilPlant` behind its
simulated devices instead of independent rotors and a canned force profile:

* drives: the simulated drives without a rotor of their own (``SimulatedMitDrive(rotor=
  False)`` or ``SimulatedCia402Drive(rotor=False)``) on the virtual bus decode the host's
  frames and reply as before; every physics step (the stand's 4 kHz) the plant writes each
  joint's state through its :class:`~qddleg_core.devices.plant.DriveMounting` (``theta =
  theta0 + d GR q``, ``omega = d GR qd``) into its drive, takes the drive's own decision at
  that state (``torque_nm()``: MIT, ``t_ff + kp (p_des - theta) + kd (v_des - omega)`` clamped
  to the drive's range; CiA 402 CST, the target torque of the last SYNC, CSP its own position
  loop, clamped to 0x6072) and applies ``d GR tau_motor`` to the joint, cut only by the
  actuator's torque-speed envelope at the joint's speed (the motor's physics: the same
  :class:`~qddleg_core.actuator.TorqueSpeedEnvelope` the sim stand clips to). The drive of a
  joint is ``simulator.drives[joint.drive_id]`` (:class:`~qddleg_core.devices.plant.
  MountedJoint`, :class:`~qddleg_core.devices.plant.SimulatedDrives`) for either family;
* force/torque: a :class:`~qddleg_core.devices.fake_netft.FakeNetFt` box (sample count,
  sequences, calibration page) on an ephemeral 127.0.0.1 port whose load is the stand's ground
  reaction turned into sensor axes by the bridge's configured mounting
  (:func:`~qddleg_core.devices.hardware_backend.sensor_reading`, the inverse of
  ``ground_reaction``) and counts; the plant sends one record per ``1 / netft_rate_hz`` of
  plant time;
* rail: a simulated rail encoder (``rail_encoder``, resolution ``rail_encoder_resolution_m``)
  reports the carriage height, which the kinematic estimate cannot give in flight.

Timing: ``timing: lockstep`` -- the plant steps by the bridge's period on each cycle and its
simulated time is the backend's clock (``simulates_time``): deterministic on a loaded machine;
``timing: realtime`` -- the plant catches up with the wall clock on each cycle (at most
``MAX_CATCH_UP_S`` at once; a longer stall is skipped and counted), so the device cycle runs
on real time as on the stand.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from qddleg_core.actuator import TorqueSpeedEnvelope
from qddleg_core.devices import hardware_backend
from qddleg_core.devices.fake_netft import FakeNetFt, FakeNetFtConfig
from qddleg_core.devices.plant import DriveMounting, SimulatedDrive
from qddleg_core.leg import LegDescription
from qddleg_core.simulation.pybullet_backend import stand_config_from_parameters
from qddleg_core.simulation.stand import SimulatedStand

MAX_CATCH_UP_S = 0.05
"""Realtime: the most plant time one cycle simulates; a longer stall is skipped (counted)."""


class HilPlant:
    """The pybullet stand driven by simulated drives, feeding a simulated Net F/T and a rail
    encoder (a :class:`~qddleg_core.devices.plant.Plant` and
    :class:`~qddleg_core.devices.plant.RailEncoder`).

    Args:
        stand: The simulated stand (its own drive law is not used).
        mountings: Per actuated joint (hip, knee): how its drive is mounted.
        drives: The drives, same order, moved by the plant (``rotor=False``).
        envelopes: The actuators' torque-speed envelopes (hip, knee), or None for no cut.
        simulates_time: Lockstep (advance by the given duration) or realtime (to the wall).
        netft: A fake box to feed (None: no sensor); it gets :meth:`sensor_wrench` as source.
        ft_rotation: Sensor axes in ``ground`` (as configured on the bridge).
        ft_origin_m: Sensor origin in ``ground`` (m).
        rail_resolution_m: Rail encoder resolution (m; 0 = exact).
        clock: Monotonic clock (s) of the realtime mode.
    """

    def __init__(
        self,
        stand: SimulatedStand,
        mountings: Sequence[DriveMounting],
        drives: Sequence[SimulatedDrive],
        envelopes: Sequence[TorqueSpeedEnvelope] | None = None,
        simulates_time: bool = True,
        netft: FakeNetFt | None = None,
        ft_rotation: np.ndarray | None = None,
        ft_origin_m: np.ndarray | None = None,
        rail_resolution_m: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if len(mountings) != 2 or len(drives) != 2:
            raise ValueError("a HIL plant needs two drives (hip, knee) with their mountings")
        self.stand = stand
        self.mountings = tuple(mountings)
        self.drives = tuple(drives)
        self.envelopes = tuple(envelopes) if envelopes is not None else None
        self.simulates_time = bool(simulates_time)
        self.netft = netft
        self.ft_rotation = np.eye(3) if ft_rotation is None else np.asarray(ft_rotation, float)
        self.ft_origin_m = np.zeros(3) if ft_origin_m is None else np.asarray(ft_origin_m, float)
        self.rail_resolution_m = float(rail_resolution_m)
        self.clock = clock
        self.drive_torque_nm = [0.0, 0.0]
        """Joint-side torque the drives decided on in the last physics step (d GR tau_m)."""
        self.applied_torque_nm = [0.0, 0.0]
        """Joint torque applied in the last physics step (after the envelope)."""
        self.envelope_cut_steps = 0
        self.skipped_s = 0.0
        """Realtime: plant time skipped after stalls longer than :data:`MAX_CATCH_UP_S`."""
        self._remainder_s = 0.0
        self._wall_origin_s: float | None = None
        self._wrench_step = -1
        self._wrench: tuple[np.ndarray, np.ndarray] = (np.zeros(3), np.zeros(3))
        self._record_steps = 0
        self._steps_to_record = 0
        if netft is not None:
            netft.wrench_source = self.sensor_wrench
            self._record_steps = max(1, round(stand.config.physics_rate_hz
                                              / netft.config.rate_hz))
            self._steps_to_record = self._record_steps
        self.sync_drives()

    # --- the seam -----------------------------------------------------------------------------
    def sync_drives(self) -> None:
        """Write the joints' present state into the drives (motor side)."""
        position, velocity = self.stand.joint_positions_velocities()
        for i, (mounting, drive) in enumerate(zip(self.mountings, self.drives)):
            drive.theta_rad = mounting.motor_position(float(position[i + 1]))
            drive.omega_rad_s = mounting.motor_velocity(float(velocity[i + 1]))

    def joint_torques_nm(
        self, positions: tuple[float, float], velocities: tuple[float, float]
    ) -> tuple[float, float]:
        """One physics step of the drives: state in, each drive's own torque out, through
        its mounting (and the motor's envelope)."""
        applied = [0.0, 0.0]
        for i in (0, 1):
            mounting, drive = self.mountings[i], self.drives[i]
            drive.theta_rad = mounting.motor_position(positions[i])
            drive.omega_rad_s = mounting.motor_velocity(velocities[i])
            torque = mounting.joint_torque(drive.torque_nm())
            self.drive_torque_nm[i] = torque
            if self.envelopes is not None:
                limit = self.envelopes[i].torque_limit_nm(torque, velocities[i])
                if abs(torque) > limit:
                    torque = math.copysign(limit, torque)
                    self.envelope_cut_steps += 1
            applied[i] = torque
        self.applied_torque_nm = applied
        return applied[0], applied[1]

    # --- Plant --------------------------------------------------------------------------------
    def now_s(self) -> float:
        """Simulated time of the stand (s)."""
        return self.stand.time_s

    def _steps_for(self, duration_s: float) -> int:
        dt = self.stand.dt_s
        if self.simulates_time:
            total = duration_s + self._remainder_s
            steps = int(math.floor(total / dt + 1e-9))
            self._remainder_s = total - steps * dt
            return steps
        now = self.clock()
        if self._wall_origin_s is None:
            self._wall_origin_s = now - self.stand.time_s
        behind_s = now - self._wall_origin_s - self.stand.time_s
        if behind_s > MAX_CATCH_UP_S:  # a stall: do not run the leg in fast motion after it
            self.skipped_s += behind_s - MAX_CATCH_UP_S
            self._wall_origin_s += behind_s - MAX_CATCH_UP_S
            behind_s = MAX_CATCH_UP_S
        return max(0, int(math.floor(behind_s / dt + 1e-9)))

    def advance(self, duration_s: float) -> None:
        """Step the physics (see :class:`~qddleg_core.devices.plant.Plant`), the drives'
        laws every step, one F/T record every ``1 / rate`` of plant time."""
        steps = self._steps_for(duration_s)
        netft = self.netft
        if netft is not None:
            netft.handle_requests(self.clock())
        while steps > 0:
            chunk = steps if netft is None else min(steps, self._steps_to_record)
            self.stand.step_torques(chunk, self.joint_torques_nm)
            steps -= chunk
            if netft is not None:
                self._steps_to_record -= chunk
                if self._steps_to_record <= 0:
                    self._steps_to_record = self._record_steps
                    netft.send_record(self.clock())

    def reset(self) -> None:
        """Back to the start pose at rest (time keeps running)."""
        self.stand.reset()
        self.sync_drives()

    def close(self) -> None:
        """Stop the simulated sensor and disconnect pybullet."""
        if self.netft is not None:
            self.netft.stop()
        self.stand.close()

    # --- the simulated sensors ----------------------------------------------------------------
    def sensor_wrench(self) -> tuple[np.ndarray, np.ndarray]:
        """The Net F/T's reading now (sensor axes, N and N m) of the stand's ground force."""
        if self._wrench_step != self.stand.step_count:
            force, torque = self.stand.ground_force()
            self._wrench = hardware_backend.sensor_reading(force, torque, self.ft_rotation,
                                                           self.ft_origin_m)
            self._wrench_step = self.stand.step_count
        return self._wrench

    def rail_m(self) -> tuple[float, float]:
        """The rail encoder: carriage height (m, quantised) and speed (m/s)."""
        position, velocity = self.stand.joint_positions_velocities()
        height = float(position[0])
        if self.rail_resolution_m > 0.0:
            height = round(height / self.rail_resolution_m) * self.rail_resolution_m
        return height, float(velocity[0])


def create_backend(
    parameters: Mapping[str, Any], leg: LegDescription
) -> hardware_backend.HardwareBackend:
    """The bridge's ``hil`` backend: the hardware backend with the pybullet stand behind its
    simulated drives and Net F/T (registry factory, see :mod:`qddleg_ros.backends`).

    Raises:
        ValueError: on parameters the HIL stand cannot serve.
    """
    p = dict(parameters)
    if not bool(p.get("simulate_motors", False)) or str(p.get("can_interface")) != "virtual":
        raise ValueError("the hil backend needs simulate_motors true and can_interface virtual")
    if bool(p.get("sim_motor_thread", False)):
        raise ValueError("the hil backend serves its drives within each cycle: "
                         "sim_motor_thread must be false")
    lockstep = str(p.get("timing", "realtime")) == "lockstep"
    stand = SimulatedStand(leg, stand_config_from_parameters(p))
    fake: FakeNetFt | None = None
    try:
        if bool(p.get("netft_enabled", True)):
            fake = FakeNetFt(FakeNetFtConfig(
                address="127.0.0.1", port=0, http_port=0,
                rate_hz=float(p.get("netft_rate_hz", 1000.0)),
                counts_per_force=float(p.get("netft_counts_per_force", 1e6)),
                counts_per_torque=float(p.get("netft_counts_per_torque", 1e6)),
                product_name="qddleg HIL Net F/T",
            ))
            p.update(netft_address="127.0.0.1", netft_local_address="127.0.0.1",
                     netft_port=fake.port, netft_http_port=fake.http_port)
        # lockstep: the drive bus's timeouts run on the plant's time (as the backend's clock)
        drive_clock = (lambda: stand.time_s) if lockstep else None
        backend = hardware_backend.create_backend(p, leg, simulated_rotors=False,
                                                  drive_clock=drive_clock)
    except Exception:
        if fake is not None:
            fake.stop()
        stand.close()
        raise
    motors, simulator = backend.motors, backend.simulator
    assert simulator is not None  # simulate_motors (checked above)
    rpy = [float(v) for v in p.get("netft_rpy_rad", [0.0, 0.0, 0.0])]
    plant = HilPlant(
        stand,
        motors.joints,
        [simulator.drives[joint.drive_id] for joint in motors.joints],
        envelopes=(leg.hip_actuator.envelope, leg.knee_actuator.envelope),
        simulates_time=lockstep,
        netft=fake,
        ft_rotation=hardware_backend.rotation_rpy(*rpy),
        ft_origin_m=np.array([float(v) for v in p.get("netft_origin_m", [0.0, 0.0, 0.0])]),
        rail_resolution_m=float(p.get("rail_encoder_resolution_m", 1e-5)),
    )
    backend.attach_plant(plant, plant if bool(p.get("rail_encoder", True)) else None)
    return backend
