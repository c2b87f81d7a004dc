"""Time-stamped trajectories of drive setpoints and their one interpolation, ROS-free.

A :class:`SetpointTrajectory` is what the controller sends and the bridge executes (on the
wire: ``trajectory_msgs/JointTrajectory`` on ``/qddleg/joint_trajectory``, see
:mod:`qddleg_msgs_py.conversions`): a start time on the bridge's clock and N points, each with
``time_from_start`` and per actuated joint (hip, knee) the drive setpoint of an MIT-style drive
or a ros2_control joint with position, velocity, effort, stiffness and damping command
interfaces: ``q_des``, ``qd_des``, ``tau_ff``, ``kp``, ``kd``.

Interpolation (:class:`TrajectoryPlayer`, the one place it is done; the bridge evaluates it
every physics step, the controller's effort mode every joint state):

* position: cubic Hermite through the point positions with the point velocities as slopes
  (C1, exact at the points); the velocity setpoint is the derivative of that interpolant.
  Without velocities: linear positions, the velocity setpoint their slope;
* feed-forward torque: linear between points;
* gains: per segment, the values of the segment's first point (a gain schedule switches at
  a point);
* before the first point (``time_from_start > 0``): a lead-in segment from the setpoint in
  force when the trajectory started (the previous trajectory's, or the measured position at
  rest if nothing held a position), with the first point's gains;
* after the last point: hold the last point (its position and torque, velocity setpoint 0,
  its gains), as joint_trajectory_controller does.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from qddleg_core.backend import ActuatorSetpoint
from qddleg_core.errors import CommandError

FloatArray = NDArray[np.float64]

GAIN_MAX_KP_NM_PER_RAD = 1000.0
"""Largest stiffness a trajectory may carry (N m/rad); more is refused, not clipped."""
GAIN_MAX_KD_NM_S_PER_RAD = 100.0
"""Largest damping a trajectory may carry (N m s/rad)."""


def _table(name: str, values: object, count: int) -> FloatArray:
    array = np.array(values, dtype=float)
    if array.shape != (count, 2):
        raise CommandError(f"{name} has shape {array.shape}, expected ({count}, 2)")
    if not np.all(np.isfinite(array)):
        raise CommandError(f"{name} holds a non-finite value")
    return array


@dataclass(frozen=True, eq=False)
class SetpointTrajectory:
    """A trajectory of drive setpoints for (hip, knee); validated on construction.

    Attributes:
        start_s: Start time on the bridge's clock (s); NaN: start when it is received.
        time_from_start_s: Point times after the start (s), shape (N,), increasing, >= 0.
        position_rad: Position setpoints (rad), shape (N, 2).
        velocity_rad_s: Velocity setpoints (rad/s), shape (N, 2).
        feedforward_nm: Feed-forward torques (N m), shape (N, 2).
        kp_nm_per_rad: Stiffness per point (N m/rad), shape (N, 2), in [0, 1000].
        kd_nm_s_per_rad: Damping per point (N m s/rad), shape (N, 2), in [0, 100].
        has_position: Whether positions are given (else kp must be 0).
        has_velocity: Whether velocities are given (else positions interpolate linearly).

    Raises:
        CommandError: on shapes, non-finite values, times that do not increase, gains out of
            range, or stiffness without positions.
    """

    start_s: float
    time_from_start_s: FloatArray
    position_rad: FloatArray
    velocity_rad_s: FloatArray
    feedforward_nm: FloatArray
    kp_nm_per_rad: FloatArray
    kd_nm_s_per_rad: FloatArray
    has_position: bool = True
    has_velocity: bool = True

    def __post_init__(self) -> None:
        times = np.array(self.time_from_start_s, dtype=float).reshape(-1)
        count = len(times)
        if count < 1:
            raise CommandError("a trajectory needs at least one point")
        if not np.all(np.isfinite(times)) or times[0] < 0.0:
            raise CommandError("time_from_start must be finite and >= 0")
        if np.any(np.diff(times) <= 0.0):
            raise CommandError("time_from_start must increase from point to point")
        if not (math.isnan(self.start_s) or math.isfinite(self.start_s)):
            raise CommandError("start time is not finite")
        object.__setattr__(self, "time_from_start_s", times)
        for name in (
            "position_rad",
            "velocity_rad_s",
            "feedforward_nm",
            "kp_nm_per_rad",
            "kd_nm_s_per_rad",
        ):
            object.__setattr__(self, name, _table(name, getattr(self, name), count))
        for name, top in (
            ("kp_nm_per_rad", GAIN_MAX_KP_NM_PER_RAD),
            ("kd_nm_s_per_rad", GAIN_MAX_KD_NM_S_PER_RAD),
        ):
            gains = getattr(self, name)
            if np.any(gains < 0.0) or np.any(gains > top):
                raise CommandError(f"{name} must lie in [0, {top:g}]")
        if not self.has_position and np.any(self.kp_nm_per_rad > 0.0):
            raise CommandError("a stiffness kp > 0 needs position setpoints")

    # --- construction ---------------------------------------------------------------------

    @staticmethod
    def from_points(
        time_from_start_s: Sequence[float] | FloatArray,
        position_rad: object,
        velocity_rad_s: object,
        feedforward_nm: object,
        kp_nm_per_rad: object,
        kd_nm_s_per_rad: object,
        start_s: float = math.nan,
    ) -> SetpointTrajectory:
        """A trajectory from per-point rows; gains may be one (2,) pair for every point."""
        times = np.array(time_from_start_s, dtype=float).reshape(-1)
        count = len(times)

        def rows(values: object) -> FloatArray:
            array = np.array(values, dtype=float)
            return np.broadcast_to(array, (count, 2)).copy() if array.shape == (2,) else array

        return SetpointTrajectory(
            start_s,
            times,
            rows(position_rad),
            rows(velocity_rad_s),
            rows(feedforward_nm),
            rows(kp_nm_per_rad),
            rows(kd_nm_s_per_rad),
        )

    @staticmethod
    def hold(
        position_rad: Sequence[float] | FloatArray,
        kp_nm_per_rad: Sequence[float] | FloatArray,
        kd_nm_s_per_rad: Sequence[float] | FloatArray,
        feedforward_nm: Sequence[float] | FloatArray = (0.0, 0.0),
        start_s: float = math.nan,
    ) -> SetpointTrajectory:
        """One point at ``time_from_start`` 0: hold ``position_rad`` with these gains."""
        return SetpointTrajectory.from_points(
            [0.0], [position_rad], [(0.0, 0.0)], [feedforward_nm], [kp_nm_per_rad],
            [kd_nm_s_per_rad], start_s,
        )

    @staticmethod
    def zero_torque(start_s: float = math.nan) -> SetpointTrajectory:
        """One point: no torque (kp = kd = tau_ff = 0)."""
        zeros = np.zeros((1, 2))
        return SetpointTrajectory(start_s, np.zeros(1), zeros, zeros, zeros, zeros, zeros)

    @staticmethod
    def damping(
        kd_nm_s_per_rad: Sequence[float] | FloatArray, start_s: float = math.nan
    ) -> SetpointTrajectory:
        """One point: pure damping ``tau = -kd qd``."""
        zeros = np.zeros((1, 2))
        kd = np.broadcast_to(np.asarray(kd_nm_s_per_rad, dtype=float), (1, 2)).copy()
        return SetpointTrajectory(start_s, np.zeros(1), zeros, zeros, zeros, zeros, kd)

    @staticmethod
    def effort(
        torque_nm: Sequence[float] | FloatArray, start_s: float = math.nan
    ) -> SetpointTrajectory:
        """One point: a pure feed-forward torque (kp = kd = 0)."""
        zeros = np.zeros((1, 2))
        torque = np.asarray(torque_nm, dtype=float).reshape(1, 2)
        return SetpointTrajectory(
            start_s, np.zeros(1), zeros, zeros, torque, zeros, zeros, has_position=False,
            has_velocity=False,
        )

    def with_start(self, start_s: float) -> SetpointTrajectory:
        """The same points starting at ``start_s`` (bridge clock)."""
        return replace(self, start_s=float(start_s))

    def then(self, other: SetpointTrajectory, gap_s: float) -> SetpointTrajectory:
        """This trajectory followed by ``other``, whose points start ``gap_s`` after the last
        point here (``gap_s`` > 0 unless ``other``'s first point has time_from_start > 0)."""
        offset = float(self.time_from_start_s[-1]) + float(gap_s)
        return SetpointTrajectory(
            self.start_s,
            np.concatenate([self.time_from_start_s, other.time_from_start_s + offset]),
            np.vstack([self.position_rad, other.position_rad]),
            np.vstack([self.velocity_rad_s, other.velocity_rad_s]),
            np.vstack([self.feedforward_nm, other.feedforward_nm]),
            np.vstack([self.kp_nm_per_rad, other.kp_nm_per_rad]),
            np.vstack([self.kd_nm_s_per_rad, other.kd_nm_s_per_rad]),
            self.has_position and other.has_position,
            self.has_velocity and other.has_velocity,
        )

    # --- properties -----------------------------------------------------------------------

    @property
    def point_count(self) -> int:
        """Number of points."""
        return len(self.time_from_start_s)

    @property
    def duration_s(self) -> float:
        """``time_from_start`` of the last point (s)."""
        return float(self.time_from_start_s[-1])

    @property
    def holds_position(self) -> bool:
        """Whether any point holds a position (a stiffness > 0)."""
        return bool(np.any(self.kp_nm_per_rad > 0.0))

    def same_points(self, other: SetpointTrajectory) -> bool:
        """Whether ``other`` has exactly these points (its start may differ)."""
        return bool(
            self.point_count == other.point_count
            and self.has_position == other.has_position
            and self.has_velocity == other.has_velocity
            and all(
                np.array_equal(getattr(self, name), getattr(other, name))
                for name in (
                    "time_from_start_s",
                    "position_rad",
                    "velocity_rad_s",
                    "feedforward_nm",
                    "kp_nm_per_rad",
                    "kd_nm_s_per_rad",
                )
            )
        )


@dataclass(frozen=True)
class LeadIn:
    """Where a trajectory's lead-in segment starts: the setpoint in force at its start."""

    position_rad: tuple[float, float]
    velocity_rad_s: tuple[float, float]
    feedforward_nm: tuple[float, float]


class TrajectoryPlayer:
    """Evaluates one :class:`SetpointTrajectory` started at ``start_s`` (see module docstring).

    Args:
        trajectory: The trajectory.
        start_s: Its resolved start time (s, the clock ``setpoint_at`` is asked in).
        lead_in: The setpoint in force at the start, used when the first point's
            ``time_from_start`` is > 0 (None: hold the first point until then).
    """

    def __init__(
        self, trajectory: SetpointTrajectory, start_s: float, lead_in: LeadIn | None = None
    ) -> None:
        self.trajectory = trajectory
        self.start_s = float(start_s)
        self.end_s = self.start_s + trajectory.duration_s
        self._times = [float(t) for t in trajectory.time_from_start_s]
        self._position = [tuple(row) for row in trajectory.position_rad.tolist()]
        self._velocity = [tuple(row) for row in trajectory.velocity_rad_s.tolist()]
        self._effort = [tuple(row) for row in trajectory.feedforward_nm.tolist()]
        self._kp = [tuple(row) for row in trajectory.kp_nm_per_rad.tolist()]
        self._kd = [tuple(row) for row in trajectory.kd_nm_s_per_rad.tolist()]
        self._has_position = trajectory.has_position
        self._has_velocity = trajectory.has_velocity
        self._lead_in = lead_in if self._times[0] > 0.0 else None
        last = len(self._times) - 1
        self._hold = self._setpoint(
            self._position[last] if self._has_position else (0.0, 0.0),
            (0.0, 0.0),
            self._kp[last],
            self._kd[last],
            self._effort[last],
        )

    @staticmethod
    def _setpoint(
        position: Sequence[float],
        velocity: Sequence[float],
        kp: Sequence[float],
        kd: Sequence[float],
        effort: Sequence[float],
    ) -> ActuatorSetpoint:
        rows = np.array([position, velocity, kp, kd, effort], dtype=float)
        return ActuatorSetpoint(rows[0], rows[1], rows[2], rows[3], rows[4])

    def setpoint_at(self, time_s: float) -> ActuatorSetpoint:
        """The setpoint at ``time_s`` (before the start: the first point, or the lead-in's)."""
        tau = float(time_s) - self.start_s
        times = self._times
        if tau >= times[-1]:
            return self._hold
        if tau < times[0]:
            return self._lead_in_at(max(tau, 0.0))
        k = bisect.bisect_right(times, tau) - 1
        t0, t1 = times[k], times[k + 1]
        return self._segment(
            tau - t0,
            t1 - t0,
            self._position[k],
            self._velocity[k],
            self._effort[k],
            self._position[k + 1],
            self._velocity[k + 1],
            self._effort[k + 1],
            k,
        )

    def _lead_in_at(self, tau: float) -> ActuatorSetpoint:
        lead = self._lead_in
        if lead is None:  # hold the first point: velocity setpoint 0
            return self._setpoint(
                self._position[0], (0.0, 0.0), self._kp[0], self._kd[0], self._effort[0]
            )
        return self._segment(
            tau,
            self._times[0],
            lead.position_rad,
            lead.velocity_rad_s,
            lead.feedforward_nm,
            self._position[0],
            self._velocity[0] if self._has_velocity else (0.0, 0.0),
            self._effort[0],
            0,
            always_hermite=True,
        )

    def _segment(
        self,
        elapsed: float,
        length: float,
        p0: Sequence[float],
        v0: Sequence[float],
        e0: Sequence[float],
        p1: Sequence[float],
        v1: Sequence[float],
        e1: Sequence[float],
        gains_index: int,
        always_hermite: bool = False,
    ) -> ActuatorSetpoint:
        s = elapsed / length
        position = [0.0, 0.0]
        velocity = [0.0, 0.0]
        if self._has_position and (self._has_velocity or always_hermite):
            s2, s3 = s * s, s * s * s
            h00, h10 = 2 * s3 - 3 * s2 + 1, (s3 - 2 * s2 + s) * length
            h01, h11 = -2 * s3 + 3 * s2, (s3 - s2) * length
            d00, d10 = (6 * s2 - 6 * s) / length, 3 * s2 - 4 * s + 1
            d01, d11 = (-6 * s2 + 6 * s) / length, 3 * s2 - 2 * s
            for j in (0, 1):
                position[j] = h00 * p0[j] + h10 * v0[j] + h01 * p1[j] + h11 * v1[j]
                velocity[j] = d00 * p0[j] + d10 * v0[j] + d01 * p1[j] + d11 * v1[j]
        elif self._has_position:
            for j in (0, 1):
                position[j] = p0[j] + s * (p1[j] - p0[j])
                velocity[j] = (p1[j] - p0[j]) / length
        elif self._has_velocity:
            for j in (0, 1):
                velocity[j] = v0[j] + s * (v1[j] - v0[j])
        effort = (e0[0] + s * (e1[0] - e0[0]), e0[1] + s * (e1[1] - e0[1]))
        return self._setpoint(
            position, velocity, self._kp[gains_index], self._kd[gains_index], effort
        )
