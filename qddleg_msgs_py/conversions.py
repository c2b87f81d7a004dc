"""Conversions between qddleg_core records and standard ROS messages.

JointTrajectory layout of a :class:`~qddleg_core.trajectory.SetpointTrajectory` (the drive
command, ``/qddleg/joint_trajectory``): ``header.stamp`` is the start time on the bridge's
clock (the zero stamp: start on receipt, as joint_trajectory_controller reads it);
``joint_names = ["hip", "knee", "hip/kp", "knee/kp", "hip/kd", "knee/kd"]`` -- the actuated
joints, then their stiffness and damping channels named as ros2_control names command
interfaces (``<joint>/<interface>``); each point carries ``positions = [q_hip, q_knee, kp_hip,
kp_knee, kd_hip, kd_knee]`` (the gains ride in the positions array, constant from this point to
the next), ``velocities = [qd_hip, qd_knee, 0, 0, 0, 0]``, ``effort = [tau_ff_hip, tau_ff_knee,
0, 0, 0, 0]`` and ``time_from_start``. An effort-only trajectory may leave the gain channels
and ``positions`` out. The controller's heartbeat (``/qddleg/controller_heartbeat``) is a
``std_msgs/Header`` whose stamp is the newest joint-state stamp it has processed.

JointTrajectory layout of a :class:`~qddleg_core.plan.JumpPlan` (``/qddleg/jump_plan``):
``joint_names = ["rail", "hip", "knee"]``; each point carries ``positions = [z, q_hip, q_knee]``,
``velocities = [z_dot, q_hip_dot, q_knee_dot]``, ``effort = [F_z, tau_hip, tau_knee]`` and
``time_from_start``. Everything scalar about the plan (take-off height and speed, apex, stance
time, peak force) is derived from the points, so nothing rides outside the standard message.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from qddleg_core import ACTUATED_JOINT_NAMES, JOINT_NAMES
from qddleg_core.errors import CommandError
from qddleg_core.plan import JumpPlan
from qddleg_core.records import HealthStatus, LegState, WrenchSample
from qddleg_core.trajectory import SetpointTrajectory


class MessageError(ValueError):
    """A message does not fit the wire contract (names, lengths, non-finite values)."""


def time_to_msg(stamp_s: float) -> Time:
    """Seconds to builtin_interfaces/Time."""
    seconds = math.floor(stamp_s)
    nanoseconds = int(round((stamp_s - seconds) * 1e9))
    if nanoseconds >= 1_000_000_000:
        seconds, nanoseconds = seconds + 1, nanoseconds - 1_000_000_000
    return Time(sec=int(seconds), nanosec=nanoseconds)


def time_from_msg(stamp: Time) -> float:
    """builtin_interfaces/Time to seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def duration_to_msg(duration_s: float) -> Duration:
    """Seconds to builtin_interfaces/Duration."""
    stamp = time_to_msg(duration_s)
    return Duration(sec=stamp.sec, nanosec=stamp.nanosec)


def duration_from_msg(duration: Duration) -> float:
    """builtin_interfaces/Duration to seconds."""
    return duration.sec + duration.nanosec * 1e-9


# --- joint states --------------------------------------------------------------------------


def leg_state_to_msg(state: LegState) -> JointState:
    """LegState to sensor_msgs/JointState (rail, hip, knee)."""
    msg = JointState()
    msg.header.stamp = time_to_msg(state.stamp_s)
    msg.name = list(JOINT_NAMES)
    msg.position = [float(v) for v in state.position]
    msg.velocity = [float(v) for v in state.velocity]
    msg.effort = [float(v) for v in state.effort]
    return msg


def leg_state_from_msg(msg: JointState) -> LegState:
    """sensor_msgs/JointState to LegState, reordered to (rail, hip, knee).

    Raises:
        MessageError: if a joint is missing, arrays are short, or a value is not finite.
    """
    names = list(msg.name)
    index = []
    for joint in JOINT_NAMES:
        if joint not in names:
            raise MessageError(f"joint state lacks joint {joint!r}")
        index.append(names.index(joint))
    arrays = []
    for label, values in (("position", msg.position), ("velocity", msg.velocity)):
        if len(values) != len(names):
            raise MessageError(f"{label} has {len(values)} values for {len(names)} names")
        arrays.append(np.array([values[i] for i in index], dtype=float))
    effort = np.zeros(3) if len(msg.effort) == 0 else None
    if effort is None:
        if len(msg.effort) != len(names):
            raise MessageError(f"effort has {len(msg.effort)} values for {len(names)} names")
        effort = np.array([msg.effort[i] for i in index], dtype=float)
    for label, values in (("position", arrays[0]), ("velocity", arrays[1]), ("effort", effort)):
        if not np.all(np.isfinite(values)):
            raise MessageError(f"{label} holds a non-finite value")
    return LegState(time_from_msg(msg.header.stamp), arrays[0], arrays[1], effort)


# --- drive setpoint trajectories -----------------------------------------------------------

GAIN_INTERFACES: tuple[str, str] = ("kp", "kd")
"""The gain channels of a setpoint trajectory: ``<joint>/kp``, ``<joint>/kd``."""


def gain_channel(joint: str, gain: str) -> str:
    """The joint_names entry carrying ``gain`` (``kp`` | ``kd``) of ``joint``: ``hip/kp``."""
    return f"{joint}/{gain}"


def setpoint_trajectory_to_msg(trajectory: SetpointTrajectory) -> JointTrajectory:
    """SetpointTrajectory to trajectory_msgs/JointTrajectory (layout in the module docstring).

    A NaN start goes out as the zero stamp ("start on receipt").
    """
    msg = JointTrajectory()
    if not math.isnan(trajectory.start_s):
        msg.header.stamp = time_to_msg(trajectory.start_s)
    joints = list(ACTUATED_JOINT_NAMES)
    carries_positions = trajectory.has_position or bool(
        np.any(trajectory.kp_nm_per_rad > 0.0) or np.any(trajectory.kd_nm_s_per_rad > 0.0)
    )
    channels = (
        [gain_channel(j, g) for g in GAIN_INTERFACES for j in joints] if carries_positions else []
    )
    msg.joint_names = joints + channels
    padding = [0.0] * len(channels)
    for k in range(trajectory.point_count):
        point = JointTrajectoryPoint()
        if carries_positions:
            point.positions = (
                [float(v) for v in trajectory.position_rad[k]]
                + [float(v) for v in trajectory.kp_nm_per_rad[k]]
                + [float(v) for v in trajectory.kd_nm_s_per_rad[k]]
            )
        if trajectory.has_velocity:
            point.velocities = [float(v) for v in trajectory.velocity_rad_s[k]] + padding
        point.effort = [float(v) for v in trajectory.feedforward_nm[k]] + padding
        point.time_from_start = duration_to_msg(float(trajectory.time_from_start_s[k]))
        msg.points.append(point)
    return msg


def setpoint_trajectory_from_msg(msg: JointTrajectory) -> SetpointTrajectory:
    """trajectory_msgs/JointTrajectory to a validated SetpointTrajectory.

    ``joint_names`` holds actuated joints (a subset of hip, knee; a joint left out gets zero
    torque) and, for named joints, gain channels ``<joint>/kp`` and ``<joint>/kd`` whose
    values ride in ``positions`` (a missing channel is a gain of 0). ``positions``,
    ``velocities`` and ``effort`` are each empty or one value per name, the same in every
    point; ``accelerations`` are ignored.

    Raises:
        MessageError: unknown or repeated names, a gain channel of a joint not named, gain
            channels without positions, ragged points, non-finite values, times that do not
            increase, gains out of range.
    """
    names = list(msg.joint_names)
    if len(set(names)) != len(names):
        raise MessageError("repeated name in joint_names")
    joints = [name for name in names if name in ACTUATED_JOINT_NAMES]
    if not joints:
        raise MessageError(f"trajectory names no actuated joint {list(ACTUATED_JOINT_NAMES)}")
    channels = {}
    for name in names:
        if name in ACTUATED_JOINT_NAMES:
            continue
        joint, _, gain = name.partition("/")
        if gain not in GAIN_INTERFACES or joint not in ACTUATED_JOINT_NAMES:
            raise MessageError(
                f"unknown name {name!r} in joint_names; allowed {list(ACTUATED_JOINT_NAMES)} "
                f"and gain channels like {gain_channel('hip', 'kp')!r}"
            )
        if joint not in joints:
            raise MessageError(f"gain channel {name!r} of a joint the trajectory does not name")
        channels[(joint, gain)] = names.index(name)
    if not msg.points:
        raise MessageError("trajectory has no points")
    width = len(names)
    present = {}
    for label in ("positions", "velocities", "effort"):
        lengths = {len(getattr(point, label)) for point in msg.points}
        if len(lengths) != 1 or lengths.pop() not in (0, width):
            raise MessageError(
                f"every point's {label} must be empty or hold {width} values (one per name)"
            )
        present[label] = len(getattr(msg.points[0], label)) == width
    if channels and not present["positions"]:
        raise MessageError("gain channels ride in positions: the points need positions")
    count = len(msg.points)
    table = {key: np.zeros((count, 2)) for key in ("q", "qd", "ff", "kp", "kd")}
    times = np.zeros(count)
    for k, point in enumerate(msg.points):
        times[k] = duration_from_msg(point.time_from_start)
        positions, velocities, effort = point.positions, point.velocities, point.effort
        for name in names:
            i = names.index(name)
            values = [
                float(array[i]) for array in (positions, velocities, effort) if len(array)
            ]
            if not all(math.isfinite(v) for v in values):
                raise MessageError(f"point {k} holds a non-finite value for {name!r}")
        for joint in joints:
            j = ACTUATED_JOINT_NAMES.index(joint)
            i = names.index(joint)
            if present["positions"]:
                table["q"][k, j] = positions[i]
            if present["velocities"]:
                table["qd"][k, j] = velocities[i]
            if present["effort"]:
                table["ff"][k, j] = effort[i]
            for gain in GAIN_INTERFACES:
                if (joint, gain) in channels:
                    table[gain][k, j] = positions[channels[(joint, gain)]]
    stamp = msg.header.stamp
    start = math.nan if stamp.sec == 0 and stamp.nanosec == 0 else time_from_msg(stamp)
    try:
        return SetpointTrajectory(
            start,
            times,
            table["q"],
            table["qd"],
            table["ff"],
            table["kp"],
            table["kd"],
            has_position=present["positions"],
            has_velocity=present["velocities"],
        )
    except CommandError as error:
        raise MessageError(str(error)) from None


def heartbeat_to_msg(stamp_s: float, source: str = "") -> Header:
    """The controller's heartbeat: the newest joint-state stamp it has processed."""
    msg = Header()
    msg.stamp = time_to_msg(stamp_s)
    msg.frame_id = source
    return msg


# --- wrench --------------------------------------------------------------------------------


def wrench_to_msg(sample: WrenchSample) -> WrenchStamped:
    """WrenchSample to geometry_msgs/WrenchStamped."""
    msg = WrenchStamped()
    msg.header.stamp = time_to_msg(sample.stamp_s)
    msg.header.frame_id = sample.frame_id
    fx, fy, fz = (float(v) for v in sample.force)
    tx, ty, tz = (float(v) for v in sample.torque)
    msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z = fx, fy, fz
    msg.wrench.torque.x, msg.wrench.torque.y, msg.wrench.torque.z = tx, ty, tz
    return msg


def wrench_from_msg(msg: WrenchStamped) -> WrenchSample:
    """geometry_msgs/WrenchStamped to WrenchSample."""
    force = msg.wrench.force
    torque = msg.wrench.torque
    return WrenchSample(
        time_from_msg(msg.header.stamp),
        np.array([force.x, force.y, force.z]),
        np.array([torque.x, torque.y, torque.z]),
        msg.header.frame_id,
    )


# --- jump plan -----------------------------------------------------------------------------


def jump_plan_to_msg(plan: JumpPlan, stamp_s: float = 0.0) -> JointTrajectory:
    """JumpPlan to trajectory_msgs/JointTrajectory (see the module docstring for the layout)."""
    msg = JointTrajectory()
    msg.header.stamp = time_to_msg(stamp_s)
    msg.joint_names = list(JOINT_NAMES)
    for k in range(plan.node_count):
        point = JointTrajectoryPoint()
        point.positions = [
            float(plan.z_m[k]),
            float(plan.hip_position_rad[k]),
            float(plan.knee_position_rad[k]),
        ]
        point.velocities = [
            float(plan.z_dot_m_s[k]),
            float(plan.hip_velocity_rad_s[k]),
            float(plan.knee_velocity_rad_s[k]),
        ]
        point.effort = [
            float(plan.force_z_n[k]),
            float(plan.hip_torque_nm[k]),
            float(plan.knee_torque_nm[k]),
        ]
        point.time_from_start = duration_to_msg(float(plan.time_s[k]))
        msg.points.append(point)
    return msg


def jump_plan_from_msg(msg: JointTrajectory) -> JumpPlan:
    """trajectory_msgs/JointTrajectory to a JumpPlan (scalars derived from the last point).

    Raises:
        MessageError: wrong joints, fewer than two points, ragged or non-finite points,
            or times that do not increase.
    """
    names = list(msg.joint_names)
    if sorted(names) != sorted(JOINT_NAMES):
        raise MessageError(f"plan joints {names} are not {list(JOINT_NAMES)}")
    if len(msg.points) < 2:
        raise MessageError("plan needs at least two points")
    index = [names.index(joint) for joint in JOINT_NAMES]
    rows = {"positions": [], "velocities": [], "effort": []}
    times = []
    for k, point in enumerate(msg.points):
        for label in rows:
            values = getattr(point, label)
            if len(values) != 3:
                raise MessageError(f"point {k} has {len(values)} {label} for 3 joints")
            rows[label].append([values[i] for i in index])
        times.append(duration_from_msg(point.time_from_start))
    time_s = np.array(times)
    if np.any(np.diff(time_s) <= 0.0):
        raise MessageError("plan times must increase")
    position, velocity, effort = (np.array(rows[k], dtype=float) for k in rows)
    for label, values in (("positions", position), ("velocities", velocity), ("effort", effort)):
        if not np.all(np.isfinite(values)):
            raise MessageError(f"plan {label} hold a non-finite value")
    h_to, v_to = float(position[-1, 0]), float(velocity[-1, 0])
    return JumpPlan(
        time_s=time_s,
        z_m=position[:, 0],
        z_dot_m_s=velocity[:, 0],
        force_z_n=effort[:, 0],
        hip_position_rad=position[:, 1],
        hip_velocity_rad_s=velocity[:, 1],
        hip_torque_nm=effort[:, 1],
        knee_position_rad=position[:, 2],
        knee_velocity_rad_s=velocity[:, 2],
        knee_torque_nm=effort[:, 2],
        h_to_m=h_to,
        v_to_m_s=v_to,
        h_max_m=JumpPlan.apex_height_m(h_to, v_to),
        stance_time_s=float(time_s[-1]),
        success=True,
        status="received",
    )


# --- diagnostics ---------------------------------------------------------------------------


def diagnostics_to_msg(statuses: Sequence[HealthStatus], stamp_s: float) -> DiagnosticArray:
    """HealthStatus records to diagnostic_msgs/DiagnosticArray."""
    msg = DiagnosticArray()
    msg.header.stamp = time_to_msg(stamp_s)
    for status in statuses:
        entry = DiagnosticStatus()
        entry.level = bytes([int(status.level)])
        entry.name = status.name
        entry.message = status.message
        entry.hardware_id = status.hardware_id
        entry.values = [KeyValue(key=str(k), value=str(v)) for k, v in status.values]
        msg.status.append(entry)
    return msg


def diagnostics_from_msg(msg: DiagnosticArray) -> list[HealthStatus]:
    """diagnostic_msgs/DiagnosticArray to HealthStatus records."""
    statuses = []
    for entry in msg.status:
        level = entry.level
        level_value = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
        statuses.append(
            HealthStatus(
                name=entry.name,
                level=level_value,
                message=entry.message,
                values=tuple((kv.key, kv.value) for kv in entry.values),
                hardware_id=entry.hardware_id,
            )
        )
    return statuses
