"""The bridge's hardware-access interface (ros2_control style read/write backend) and the one
drive law every backend applies.

One bridge node (:mod:`qddleg_ros.leg_bridge_node`) serves both ``qddleg sim-bridge`` and
``qddleg hardware-bridge``; what it talks to is a :class:`LegBackend` chosen by the
``backend`` parameter: ``pybullet`` (simulation), ``hardware`` (CAN motors + Net F/T) or
``fake`` (an in-memory model for tests).

What a backend applies is an :class:`ActuatorSetpoint` -- the MIT-drive command (q_des, qd_des,
kp, kd, tau_ff) per joint -- that it asks a :class:`SetpointSource` for at its own rate (every
physics step of a simulation, every drive cycle of the hardware): the bridge's trajectory
scheduler (:class:`qddleg_core.bridge_logic.SetpointScheduler`) is that source, and a single
:class:`ActuatorSetpoint` is a constant source. Every backend turns the setpoint into torque
with :class:`DriveLaw` -- the law and the actuator-envelope clip, in this one place::

    tau = clip_envelope(tau_ff + kp (q_des - q) + kd (qd_des - qd), qd)

Effort-only setpoints have ``kp = kd = 0``; damping is ``kp = 0, kd > 0, qd_des = 0,
tau_ff = 0``; zero torque is all zeros.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from qddleg_core.actuator import TorqueSpeedEnvelope
from qddleg_core.records import HealthStatus, LegState, WrenchSample

FloatArray = NDArray[np.float64]


def drive_law_nm(
    position_setpoint: Any,
    velocity_setpoint: Any,
    kp: Any,
    kd: Any,
    feedforward: Any,
    position: Any,
    velocity: Any,
) -> Any:
    """The drive law ``tau_ff + kp (q_des - q) + kd (qd_des - qd)`` (floats or arrays).

    The only place it is written: :class:`ActuatorSetpoint`, :class:`DriveLaw`, the CAN
    driver's host fallback and the controller's effort mode all evaluate it here.
    """
    return feedforward + kp * (position_setpoint - position) + kd * (velocity_setpoint - velocity)


@dataclass(frozen=True, eq=False)
class ActuatorSetpoint:
    """Per-joint drive setpoint for (hip, knee).

    Attributes:
        position_rad: Position setpoints (rad), shape (2,).
        velocity_rad_s: Velocity setpoints (rad/s), shape (2,).
        kp_nm_per_rad: Stiffness gains (N m / rad), shape (2,).
        kd_nm_s_per_rad: Damping gains (N m s / rad), shape (2,).
        feedforward_nm: Feed-forward torques (N m), shape (2,).
    """

    position_rad: FloatArray
    velocity_rad_s: FloatArray
    kp_nm_per_rad: FloatArray
    kd_nm_s_per_rad: FloatArray
    feedforward_nm: FloatArray

    @staticmethod
    def zero_torque() -> ActuatorSetpoint:
        """All gains and torques zero: the motors produce no torque."""
        zeros = np.zeros(2)
        return ActuatorSetpoint(zeros, zeros, zeros, zeros, zeros)

    @staticmethod
    def damping(kd_nm_s_per_rad: float | Sequence[float] | FloatArray) -> ActuatorSetpoint:
        """Pure damping ``tau = -kd qd``."""
        zeros = np.zeros(2)
        kd = np.broadcast_to(np.asarray(kd_nm_s_per_rad, dtype=float), (2,)).copy()
        return ActuatorSetpoint(zeros, zeros, zeros, kd, zeros)

    @staticmethod
    def effort(torque_nm: Sequence[float] | FloatArray) -> ActuatorSetpoint:
        """A pure feed-forward torque (kp = kd = 0)."""
        zeros = np.zeros(2)
        return ActuatorSetpoint(zeros, zeros, zeros, zeros, np.asarray(torque_nm, dtype=float))

    def torque_nm(self, position_rad: FloatArray, velocity_rad_s: FloatArray) -> FloatArray:
        """The law evaluated at a joint state (hip, knee), before envelope clipping."""
        result: FloatArray = drive_law_nm(
            self.position_rad,
            self.velocity_rad_s,
            self.kp_nm_per_rad,
            self.kd_nm_s_per_rad,
            self.feedforward_nm,
            np.asarray(position_rad, dtype=float),
            np.asarray(velocity_rad_s, dtype=float),
        )
        return result

    def setpoint_at(self, time_s: float) -> ActuatorSetpoint:
        """A constant :class:`SetpointSource`: this setpoint at every time."""
        del time_s
        return self


class SetpointSource(Protocol):
    """What a backend asks for the setpoint to apply at a time of its clock."""

    def setpoint_at(self, time_s: float) -> ActuatorSetpoint:
        """The setpoint to apply at ``time_s`` (backend clock, s)."""
        ...


class DriveLaw:
    """The drive law and the actuator-envelope clip of every backend (hip, knee).

    Args:
        envelopes: The two joints' torque-speed envelopes (hip, knee).
        clip_to_envelope: Clip to the envelopes (off only for physics tests of the plant).
    """

    def __init__(
        self, envelopes: Sequence[TorqueSpeedEnvelope], clip_to_envelope: bool = True
    ) -> None:
        if len(envelopes) != 2:
            raise ValueError(f"DriveLaw needs two envelopes (hip, knee), got {len(envelopes)}")
        self.envelopes = tuple(envelopes)
        self.clip_to_envelope = bool(clip_to_envelope)
        self.clipped_evaluations = 0
        self._setpoint: ActuatorSetpoint | None = None
        self._terms: tuple[tuple[float, ...], ...] = ()

    def _law_terms(self, setpoint: ActuatorSetpoint) -> tuple[tuple[float, ...], ...]:
        if setpoint is not self._setpoint:  # plain floats once per setpoint: the loop is hot
            self._setpoint = setpoint
            columns = zip(
                setpoint.position_rad.tolist(),
                setpoint.velocity_rad_s.tolist(),
                setpoint.kp_nm_per_rad.tolist(),
                setpoint.kd_nm_s_per_rad.tolist(),
                setpoint.feedforward_nm.tolist(),
            )
            self._terms = tuple(tuple(column) for column in columns)
        return self._terms

    def requested_nm(
        self, setpoint: ActuatorSetpoint, positions: Sequence[float], velocities: Sequence[float]
    ) -> tuple[float, float]:
        """The law's torques at the joint state (before the clip)."""
        (q0, qd0, kp0, kd0, ff0), (q1, qd1, kp1, kd1, ff1) = self._law_terms(setpoint)
        return (
            float(drive_law_nm(q0, qd0, kp0, kd0, ff0, positions[0], velocities[0])),
            float(drive_law_nm(q1, qd1, kp1, kd1, ff1, positions[1], velocities[1])),
        )

    def torques_nm(
        self, setpoint: ActuatorSetpoint, positions: Sequence[float], velocities: Sequence[float]
    ) -> tuple[tuple[float, float], tuple[float, float]]:
        """``(requested, applied)`` torques (hip, knee) at the joint state.

        ``applied`` is ``requested`` clipped to each envelope at the joint's speed.
        """
        requested = self.requested_nm(setpoint, positions, velocities)
        if not self.clip_to_envelope:
            return requested, requested
        hip, knee = requested
        hip_limit = self.envelopes[0].torque_limit_nm(hip, float(velocities[0]))
        knee_limit = self.envelopes[1].torque_limit_nm(knee, float(velocities[1]))
        applied = (
            max(-hip_limit, min(hip_limit, hip)),
            max(-knee_limit, min(knee_limit, knee)),
        )
        if applied != requested:
            self.clipped_evaluations += 1
        return requested, applied


class LegBackend(Protocol):
    """What the bridge node needs from a leg: read state, advance time applying a source."""

    def read(self) -> tuple[LegState, WrenchSample]:
        """Newest joint state (rail, hip, knee) and ground wrench. Never blocks."""
        ...

    def advance(self, duration_s: float, source: SetpointSource) -> None:
        """Let ``duration_s`` of leg time pass applying ``source``'s setpoints through the
        :class:`DriveLaw`: a simulation steps its physics, asking ``source`` every physics
        step; real hardware services its devices once (one command per drive, from the
        source at the current time) and returns at once (time passes by itself)."""
        ...

    def now_s(self) -> float:
        """The backend's clock (s): simulated time, or a monotonic wall-aligned clock."""
        ...

    def reset(self) -> None:
        """Put the leg back into its start pose (simulation) or re-zero faults (hardware)."""
        ...

    def health(self) -> list[HealthStatus]:
        """Backend-specific diagnostics (device faults, counters)."""
        ...

    def close(self) -> None:
        """Release devices (hardware: exit motor mode on every motor)."""
        ...
