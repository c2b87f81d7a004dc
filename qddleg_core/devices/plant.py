"""The seam between simulated devices and a simulated plant (hardware-in-the-loop).

A simulated drive (:class:`~qddleg_core.devices.can_driver.SimulatedMitDrive`,
:class:`~qddleg_core.devices.cia402.SimulatedCia402Drive`, or any other drive simulator with
the same attributes) normally integrates its own rotor. Behind a plant (``rotor=False``) it
does not: every physics step the plant

1. writes the motor-side state of its joint into the drive (``theta_rad``, ``omega_rad_s``:
   the joint state through the drive's :class:`DriveMounting` -- gear ratio, direction, zero
   offset), so the drive's replies report the simulated joint;
2. reads the torque the drive decides on at that state (``torque_nm()``: the drive's own law,
   e.g. the MIT law ``t_ff + kp (p_des - theta) + kd (v_des - omega)`` clamped to its range,
   or a CiA 402 drive's target torque (CST) or own position loop (CSP) clamped to 0x6072)
   and applies it to the joint through the same mounting (``tau_joint = d GR tau_motor``).

Which drive a plant moves for which joint: each joint configuration of the host's drive bus
is a :class:`MountedJoint` (its mounting and its drive's bus id) and each drive simulator
offers its drives by that id (:class:`SimulatedDrives`), whatever the drive family.

The plant itself (:class:`Plant`) is the physics -- the pybullet stand in
:mod:`qddleg_core.simulation.hil` -- and the :class:`HardwareBackend
<qddleg_core.devices.hardware_backend.HardwareBackend>` advances it before each of its device
cycles. A plant may also offer a :class:`RailEncoder` (the carriage height measured on the
rail, which the kinematic estimate of the hardware backend cannot give in flight).

Nothing here imports python-can or pybullet.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Protocol


class SimulatedDrive(Protocol):
    """What a plant needs from a simulated drive (motor side, SI)."""

    theta_rad: float
    """Rotor angle (rad, the drive's own frame); set by the plant every physics step."""
    omega_rad_s: float
    """Rotor speed (rad/s); set by the plant every physics step."""

    def torque_nm(self) -> float:
        """The motor torque (N m) the drive applies at its present ``theta``/``omega``."""
        ...


class DriveMounting(Protocol):
    """How a drive sits on its joint (``JointMotorConfig`` is one)."""

    def motor_position(self, joint_rad: float) -> float:
        """Motor angle (rad) for a joint angle."""
        ...

    def motor_velocity(self, joint_rad_s: float) -> float:
        """Motor speed (rad/s) for a joint speed."""
        ...

    def joint_torque(self, motor_nm: float) -> float:
        """Joint torque (N m) from the motor torque."""
        ...


class MountedJoint(DriveMounting, Protocol):
    """A drive bus's joint configuration: its mounting and which drive serves it
    (``JointMotorConfig``, ``Cia402JointUnits``)."""

    @property
    def drive_id(self) -> int:
        """The drive's id on its bus (MIT: CAN id; CiA 402: node id)."""
        ...


class SimulatedDrives(Protocol):
    """Simulated drives on a bus by their id (``SimulatedMotorBus``, ``SimulatedCia402Bus``):
    ``drives[joint.drive_id]`` is the drive a plant moves for ``joint``."""

    @property
    def drives(self) -> Mapping[int, SimulatedDrive]:
        """The drives by bus id."""
        ...


class Plant(Protocol):
    """Physics behind simulated devices, advanced by the hardware backend."""

    simulates_time: bool
    """True: the plant's clock is simulated time (lockstep); False: it follows the wall."""

    def now_s(self) -> float:
        """The plant's time (s)."""
        ...

    def advance(self, duration_s: float) -> None:
        """Lockstep: step the physics by ``duration_s``; realtime: up to the wall clock's
        present (``duration_s`` ignored)."""
        ...

    def reset(self) -> None:
        """Put the simulated leg back into its start pose at rest."""
        ...

    def close(self) -> None:
        """Release the physics (and any simulated sensor it feeds)."""
        ...


class RailEncoder(Protocol):
    """A carriage-height sensor on the rail (optional device of a stand)."""

    def rail_m(self) -> tuple[float, float]:
        """``(height_m, speed_m_s)`` of the carriage (hip) above the ground."""
        ...
