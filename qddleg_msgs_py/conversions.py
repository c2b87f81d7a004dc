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
``time_from_start``. Take-off height and speed, stance time and peak force follow from the
points; what does not -- the model, the limits solved with, the predicted apex (for the
detailed leg the apex of the centre of mass with the take-off configuration frozen, not the
hip's h_to + v_to^2 / 2g), the solver's outcome and the warm-start data -- rides on the
companion topic ``/qddleg/jump_plan_info``.

``/qddleg/jump_plan_info`` is a ``std_msgs/String`` holding one JSON object (the way
``/robot_description`` carries the URDF), latched with the plan's QoS::

    {"schema": "qddleg/jump_plan_info", "version": 1,
     "plan_stamp": {"sec": 12, "nanosec": 500000000},   # the plan's header.stamp: the key
     "model": "detailed_leg",                            # or "knee_extensor"
     "predicted_apex_m": 0.912, "h_to_m": 0.25, "v_to_m_s": 3.1, "stance_time_s": 0.08,
     "node_count": 50,
     "limits": {"tau_max_nm": 9.7, "omega_max_rad_s": 37.0,   # the knee's, as JumpPlan's
                "joints": {"hip": {"peak_torque_nm": ..., "speed_limit_rad_s": ...,
                                   "stall_torque_nm": ... | null,      # null: a box
                                   "no_load_speed_rad_s": ... | null,
                                   "gear_ratio": ... | null},          # null: effective
                           "knee": {...}}},
     "solver": {"status": "Solve_Succeeded", "iterations": 31, "solve_time_s": 0.2},
     "extras": {"z0": ..., "alpha_1": ..., ..., "stance_time_s": ..., "node_count": ...}}

Numbers are finite (``NaN``/``Infinity`` are refused), unknown keys are ignored (later
versions may add some), another ``version`` is refused. :class:`PlanPairing` is the one place
that pairs a plan with its info (by the exact stamp, in either arrival order); a plan whose
info has not arrived is used as before -- model unknown, ``h_max`` = h_to + v_to^2 / 2g of
its last point -- and described as soon as the info comes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from qddleg_core import ACTUATED_JOINT_NAMES, JOINT_NAMES
from qddleg_core.errors import CommandError
from qddleg_core.plan import JointLimits, JumpPlan, PlanInfo
from qddleg_core.recording.cdr import (
    JointStateEncoder,
    WrenchStampedEncoder,
    joint_state_fields,
    wrench_stamped_fields,
)
from qddleg_core.records import HealthStatus, LegState, WrenchSample
from qddleg_core.trajectory import SetpointTrajectory
from qddleg_msgs_py.names import JUMP_PLAN_INFO_TOPIC


class MessageError(ValueError):
    """A message does not fit the wire contract (names, lengths, non-finite values)."""


def time_to_msg(stamp_s: float) -> Time:
    """Seconds to builtin_interfaces/Time."""
    stamp = Time()
    set_stamp(stamp, stamp_s)
    return stamp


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


def set_stamp(stamp: Time, stamp_s: float) -> None:
    """Write ``stamp_s`` into an existing builtin_interfaces/Time (no new objects)."""
    seconds = math.floor(stamp_s)
    nanoseconds = int(round((stamp_s - seconds) * 1e9))
    if nanoseconds >= 1_000_000_000:
        seconds, nanoseconds = seconds + 1, nanoseconds - 1_000_000_000
    stamp.sec, stamp.nanosec = int(seconds), nanoseconds


def leg_state_to_msg(state: LegState, msg: JointState | None = None) -> JointState:
    """LegState to sensor_msgs/JointState (rail, hip, knee).

    Given ``msg`` (a message of a previous call), its fields are overwritten instead of building
    a new one: a publisher at 1 kHz spends a third of its conversion time constructing the
    message objects.
    """
    if msg is None:
        msg = JointState()
        msg.name = list(JOINT_NAMES)
    set_stamp(msg.header.stamp, float(state.stamp_s))
    msg.position = np.asarray(state.position, dtype=float).tolist()
    msg.velocity = np.asarray(state.velocity, dtype=float).tolist()
    msg.effort = np.asarray(state.effort, dtype=float).tolist()
    return msg


class StateStreamEncoder:
    """LegState and WrenchSample straight to the CDR bytes of /joint_states and
    /qddleg/wrench (``Publisher.publish`` takes bytes): the bridge's 1 kHz publishing path
    builds no message objects (the same bytes as :func:`leg_state_to_msg` /
    :func:`wrench_to_msg` serialised; tested against rclpy's deserialiser)."""

    def __init__(self, wrench_frame_id: str = "ground") -> None:
        self._state = JointStateEncoder(JOINT_NAMES)
        self._wrench = WrenchStampedEncoder(wrench_frame_id)
        self._frame = wrench_frame_id

    def state(self, state: LegState) -> bytes:
        """The /joint_states message of ``state``."""
        return self._state.encode(
            float(state.stamp_s),
            np.asarray(state.position, dtype=float).tolist(),
            np.asarray(state.velocity, dtype=float).tolist(),
            np.asarray(state.effort, dtype=float).tolist(),
        )

    def wrench(self, sample: WrenchSample) -> bytes:
        """The /qddleg/wrench message of ``sample`` (its frame must be the encoder's)."""
        if sample.frame_id != self._frame:
            return bytes(serialize_wrench(sample))
        return self._wrench.encode(
            float(sample.stamp_s),
            np.asarray(sample.force, dtype=float).tolist(),
            np.asarray(sample.torque, dtype=float).tolist(),
        )


def serialize_wrench(sample: WrenchSample) -> bytes:
    """A wrench of any frame serialised by rclpy (the encoder's slow path)."""
    from rclpy.serialization import serialize_message

    return bytes(serialize_message(wrench_to_msg(sample)))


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


def leg_state_from_cdr(data: bytes) -> LegState:
    """A serialised sensor_msgs/JointState (raw subscription bytes) to a validated LegState.

    The same contract as :func:`leg_state_from_msg`, read straight from the CDR bytes
    (:func:`qddleg_core.recording.cdr.joint_state_fields`) without building the message:
    about a third of the cost of taking the message as an object at 1 kHz. Bytes that are not
    plain little-endian CDR are deserialised the usual way.

    Raises:
        MessageError: as :func:`leg_state_from_msg`.
    """
    fields = joint_state_fields(data)
    if fields is None:
        from rclpy.serialization import deserialize_message

        try:
            return leg_state_from_msg(deserialize_message(data, JointState))
        except MessageError:
            raise
        except Exception as error:  # noqa: BLE001 - malformed bytes
            raise MessageError(f"joint state does not deserialise: {error}") from None
    stamp, names, positions, velocities, efforts = fields
    count = len(names)
    try:
        index = [names.index(joint) for joint in JOINT_NAMES]
    except ValueError:
        missing = [joint for joint in JOINT_NAMES if joint not in names]
        raise MessageError(f"joint state lacks joint {missing[0]!r}") from None
    for label, values in (("position", positions), ("velocity", velocities)):
        if len(values) != count:
            raise MessageError(f"{label} has {len(values)} values for {count} names")
    if efforts and len(efforts) != count:
        raise MessageError(f"effort has {len(efforts)} values for {count} names")
    position = [positions[i] for i in index]
    velocity = [velocities[i] for i in index]
    effort = [efforts[i] for i in index] if efforts else [0.0, 0.0, 0.0]
    for label, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        if not all(math.isfinite(v) for v in values):
            raise MessageError(f"{label} holds a non-finite value")
    return LegState(stamp, np.array(position), np.array(velocity), np.array(effort))


def vertical_force_from_cdr(data: bytes) -> tuple[float, float]:
    """``(stamp_s, force.z)`` of a serialised geometry_msgs/WrenchStamped (raw bytes).

    Raises:
        MessageError: if the bytes do not deserialise.
    """
    fields = wrench_stamped_fields(data)
    if fields is not None:
        return fields[0], fields[1][2]
    from rclpy.serialization import deserialize_message

    try:
        msg = deserialize_message(data, WrenchStamped)
    except Exception as error:  # noqa: BLE001 - malformed bytes
        raise MessageError(f"wrench does not deserialise: {error}") from None
    return time_from_msg(msg.header.stamp), float(msg.wrench.force.z)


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


def wrench_to_msg(sample: WrenchSample, msg: WrenchStamped | None = None) -> WrenchStamped:
    """WrenchSample to geometry_msgs/WrenchStamped (into ``msg`` if given, as
    :func:`leg_state_to_msg`)."""
    if msg is None:
        msg = WrenchStamped()
    set_stamp(msg.header.stamp, float(sample.stamp_s))
    msg.header.frame_id = sample.frame_id
    fx, fy, fz = np.asarray(sample.force, dtype=float).tolist()
    tx, ty, tz = np.asarray(sample.torque, dtype=float).tolist()
    force, torque = msg.wrench.force, msg.wrench.torque
    force.x, force.y, force.z = fx, fy, fz
    torque.x, torque.y, torque.z = tx, ty, tz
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


def jump_plan_from_msg(msg: JointTrajectory, info: PlanInfo | None = None) -> JumpPlan:
    """trajectory_msgs/JointTrajectory to a JumpPlan, described by ``info`` if given.

    Without ``info`` the scalars are derived from the last point: ``h_max_m`` is the hip's
    h_to + v_to^2 / 2g (the knee-extensor apex; a detailed-leg plan's predicted apex is lower)
    and the model and limits are unknown (``model == ""``). Consumers pair plans with their
    info through :class:`PlanPairing`.

    Raises:
        MessageError: wrong joints, fewer than two points, ragged or non-finite points,
            or times that do not increase; an ``info`` of another stamp or that does not
            describe these points.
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
    plan = JumpPlan(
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
    if info is None:
        return plan
    key = stamp_ns(msg.header.stamp)
    if info.plan_stamp_ns != key:
        raise MessageError(f"plan info is for stamp {info.plan_stamp_ns} ns, the plan's is {key}")
    reason = info.mismatch(plan)
    if reason:
        raise MessageError(f"plan info does not describe the plan: {reason}")
    return info.describe(plan)


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time (rclpy or rosbags) to integer nanoseconds (exact)."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# --- jump plan info ------------------------------------------------------------------------

PLAN_INFO_SCHEMA = "qddleg/jump_plan_info"
"""The ``schema`` of a ``/qddleg/jump_plan_info`` JSON object."""
PLAN_INFO_VERSION = 1
"""Its ``version``; another is refused (keys may be added within a version, never changed)."""

_JOINT_LIMIT_KEYS = ("peak_torque_nm", "speed_limit_rad_s")
_OPTIONAL_JOINT_LIMIT_KEYS = ("stall_torque_nm", "no_load_speed_rad_s", "gear_ratio")


def _finite(value: Any, where: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MessageError(f"plan info {where} must be a number, not {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise MessageError(f"plan info {where} must be finite, not {value!r}")
    if positive and number <= 0.0:
        raise MessageError(f"plan info {where} must be > 0, not {value!r}")
    return number


def _integer(value: Any, where: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise MessageError(f"plan info {where} must be an integer >= {minimum}, not {value!r}")
    return int(value)


def _mapping(data: Mapping[str, Any], key: str, where: str = "") -> Mapping[str, Any]:
    value = data.get(key)
    if not isinstance(value, Mapping):
        raise MessageError(f"plan info {where}{key} must be a JSON object, not {value!r}")
    return value


def _text(data: Mapping[str, Any], key: str, where: str = "", allow_empty: bool = False) -> str:
    value = data.get(key)
    if not isinstance(value, str) or (not value and not allow_empty):
        raise MessageError(f"plan info {where}{key} must be a non-empty string, not {value!r}")
    return value


def plan_info_to_mapping(info: PlanInfo) -> dict[str, Any]:
    """The JSON object of ``/qddleg/jump_plan_info`` (layout in the module docstring)."""
    seconds, nanoseconds = divmod(int(info.plan_stamp_ns), 1_000_000_000)
    joints = {
        name: {
            "peak_torque_nm": limits.peak_torque_nm,
            "speed_limit_rad_s": limits.speed_limit_rad_s,
            "stall_torque_nm": limits.stall_torque_nm,
            "no_load_speed_rad_s": limits.no_load_speed_rad_s,
            "gear_ratio": limits.gear_ratio,
        }
        for name, limits in info.joint_limits.items()
    }
    return {
        "schema": PLAN_INFO_SCHEMA,
        "version": PLAN_INFO_VERSION,
        "plan_stamp": {"sec": seconds, "nanosec": nanoseconds},
        "model": info.model,
        "predicted_apex_m": info.predicted_apex_m,
        "h_to_m": info.h_to_m,
        "v_to_m_s": info.v_to_m_s,
        "stance_time_s": info.stance_time_s,
        "node_count": info.node_count,
        "limits": {
            "tau_max_nm": info.tau_max_nm,
            "omega_max_rad_s": info.omega_max_rad_s,
            "joints": joints,
        },
        "solver": {
            "status": info.status,
            "iterations": info.iterations,
            "solve_time_s": info.solve_time_s,
        },
        "extras": dict(info.extras),
    }


def _joint_limits_from_mapping(data: Mapping[str, Any], joint: str) -> JointLimits:
    where = f"limits.joints.{joint}."
    values = {key: _finite(data.get(key), where + key, positive=True) for key in _JOINT_LIMIT_KEYS}
    optional: dict[str, float | None] = {}
    for key in _OPTIONAL_JOINT_LIMIT_KEYS:
        value = data.get(key)
        optional[key] = None if value is None else _finite(value, where + key, positive=True)
    if (optional["stall_torque_nm"] is None) != (optional["no_load_speed_rad_s"] is None):
        raise MessageError(
            f"plan info {where}stall_torque_nm and no_load_speed_rad_s: both or neither"
        )
    return JointLimits(**values, **optional)  # type: ignore[arg-type]


def plan_info_from_mapping(data: Any) -> PlanInfo:
    """A validated PlanInfo from the decoded JSON object.

    Raises:
        MessageError: not an object, another schema or version, a missing key, a value of
            the wrong type, a non-finite or out-of-range number.
    """
    if not isinstance(data, Mapping):
        raise MessageError(f"plan info must be a JSON object, not {type(data).__name__}")
    if data.get("schema") != PLAN_INFO_SCHEMA:
        raise MessageError(f"plan info schema {data.get('schema')!r} is not {PLAN_INFO_SCHEMA!r}")
    if data.get("version") != PLAN_INFO_VERSION:
        raise MessageError(
            f"plan info version {data.get('version')!r} is not {PLAN_INFO_VERSION} (the one "
            "this build reads)"
        )
    stamp = _mapping(data, "plan_stamp")
    seconds = _integer(stamp.get("sec"), "plan_stamp.sec")
    nanoseconds = _integer(stamp.get("nanosec"), "plan_stamp.nanosec")
    if nanoseconds >= 1_000_000_000:
        raise MessageError(f"plan info plan_stamp.nanosec {nanoseconds} is not below 1e9")
    limits = _mapping(data, "limits")
    joints = _mapping(limits, "joints", "limits.")
    if sorted(joints) != sorted(ACTUATED_JOINT_NAMES):
        raise MessageError(
            f"plan info limits.joints names {sorted(joints)}, not {list(ACTUATED_JOINT_NAMES)}"
        )
    joint_limits = {}
    for joint in ACTUATED_JOINT_NAMES:
        entry = joints[joint]
        if not isinstance(entry, Mapping):
            raise MessageError(f"plan info limits.joints.{joint} must be a JSON object")
        joint_limits[joint] = _joint_limits_from_mapping(entry, joint)
    solver = _mapping(data, "solver")
    extras = _mapping(data, "extras")
    return PlanInfo(
        plan_stamp_ns=seconds * 1_000_000_000 + nanoseconds,
        model=_text(data, "model"),
        predicted_apex_m=_finite(data.get("predicted_apex_m"), "predicted_apex_m"),
        h_to_m=_finite(data.get("h_to_m"), "h_to_m"),
        v_to_m_s=_finite(data.get("v_to_m_s"), "v_to_m_s"),
        stance_time_s=_finite(data.get("stance_time_s"), "stance_time_s", positive=True),
        node_count=_integer(data.get("node_count"), "node_count", minimum=2),
        tau_max_nm=_finite(limits.get("tau_max_nm"), "limits.tau_max_nm", positive=True),
        omega_max_rad_s=_finite(
            limits.get("omega_max_rad_s"), "limits.omega_max_rad_s", positive=True
        ),
        joint_limits=joint_limits,
        status=_text(solver, "status", "solver.", allow_empty=True),
        iterations=_integer(solver.get("iterations"), "solver.iterations"),
        solve_time_s=_finite(solver.get("solve_time_s"), "solver.solve_time_s"),
        extras={
            str(key): _finite(value, f"extras.{key}") for key, value in extras.items()
        },
    )


def _refuse_constant(token: str) -> float:
    raise MessageError(f"plan info holds {token}: numbers must be finite")


def jump_plan_info_to_msg(info: PlanInfo) -> String:
    """PlanInfo to the std_msgs/String of ``/qddleg/jump_plan_info``.

    Raises:
        MessageError: an info its readers would refuse (a non-finite number, no model, no
            limits per joint ...): what goes out is checked as what comes in.
    """
    mapping = plan_info_to_mapping(info)
    try:
        text = json.dumps(mapping, allow_nan=False)
    except ValueError as error:
        raise MessageError(f"plan info not encodable: {error}") from None
    plan_info_from_mapping(mapping)
    return String(data=text)


def jump_plan_info_from_msg(msg: Any) -> PlanInfo:
    """A std_msgs/String of ``/qddleg/jump_plan_info`` (rclpy or rosbags) to a PlanInfo.

    Raises:
        MessageError: not JSON, or a JSON object that does not fit (see
            :func:`plan_info_from_mapping`).
    """
    try:
        data = json.loads(str(msg.data), parse_constant=_refuse_constant)
    except MessageError:
        raise
    except (ValueError, TypeError, RecursionError) as error:
        raise MessageError(f"plan info is not JSON: {error}") from None
    return plan_info_from_mapping(data)


def jump_plan_to_msgs(plan: JumpPlan, stamp_s: float = 0.0) -> tuple[JointTrajectory, String]:
    """The plan and its info, stamped alike (publish the info first: see PlanPairing).

    Raises:
        MessageError: the plan is not described (no model or limits) or its scalars are not
            finite (a failed solve is not published).
    """
    msg = jump_plan_to_msg(plan, stamp_s)
    return msg, jump_plan_info_to_msg(PlanInfo.of_plan(plan, stamp_ns(msg.header.stamp)))


@dataclass(frozen=True)
class PlanUpdate:
    """A plan for a consumer, from :class:`PlanPairing`.

    Attributes:
        plan: The plan; described (model, limits, predicted apex) if ``described``.
        stamp_ns: The plan message's header stamp (ns).
        described: Whether its info was paired with it.
        redescribed: The same plan as the previous update, now described (a consumer that
            took the undescribed one may swap it in place).
        note: Why the plan is not described ('' when it is), for the consumer's log.
    """

    plan: JumpPlan
    stamp_ns: int
    described: bool
    redescribed: bool = False
    note: str = ""


class PlanPairing:
    """The one pairing of ``/qddleg/jump_plan`` with ``/qddleg/jump_plan_info``, by stamp.

    Feed it every message of both topics in arrival order (rclpy messages, or rosbags ones
    read from a bag). The two latched topics reach a subscriber in either order: an info
    arriving first waits for its plan (the last few are kept); a plan arriving first is
    returned at once undescribed (today's behaviour: model unknown, ``h_max`` from take-off,
    with a note to log) and again, described, when its info arrives. An info is used only for
    the plan of its exact stamp and only if its take-off values and node count agree with the
    points. Not thread-safe: call it from one callback group.
    """

    KEPT_INFOS = 4
    """Infos kept while waiting for their plans."""

    def __init__(self) -> None:
        self._plan: tuple[int, JumpPlan] | None = None
        self._current: PlanUpdate | None = None
        self._infos: dict[int, PlanInfo] = {}

    @property
    def current(self) -> PlanUpdate | None:
        """The latest update (None before the first valid plan)."""
        return self._current

    def add_plan(self, msg: Any) -> PlanUpdate:
        """A plan message arrived.

        Raises:
            MessageError: the plan does not fit the contract (see :func:`jump_plan_from_msg`);
                the previous plan stays current.
        """
        plan = jump_plan_from_msg(msg)
        key = stamp_ns(msg.header.stamp)
        self._plan = (key, plan)
        info = self._infos.get(key)
        if info is None:
            note = (
                f"no {JUMP_PLAN_INFO_TOPIC} for this plan (stamp {key} ns) yet: model and "
                "limits unknown, apex taken as the hip's h_to + v_to^2/2g"
            )
            update = PlanUpdate(plan, key, described=False, note=note)
        else:
            reason = info.mismatch(plan)
            if reason:
                self._infos.pop(key, None)
                update = PlanUpdate(
                    plan, key, described=False, note=f"plan info refused: {reason}"
                )
            else:
                update = PlanUpdate(info.describe(plan), key, described=True)
        self._current = update
        return update

    def add_info(self, msg: Any) -> PlanUpdate | None:
        """An info message arrived; returns the described plan when it completes the current
        one (None when it waits for its plan, or repeats what was already applied).

        Raises:
            MessageError: malformed info, or an info of the current plan's stamp that does not
                describe it; nothing is stored then.
        """
        info = jump_plan_info_from_msg(msg)
        current = self._current
        if self._plan is not None and self._plan[0] == info.plan_stamp_ns:
            key, plan = self._plan
            reason = info.mismatch(plan)
            if reason:
                raise MessageError(f"plan info for stamp {key} ns refused: {reason}")
            repeated = (
                current is not None and current.described and self._infos.get(key) == info
            )
            self._remember(info)
            if repeated:
                return None  # the same info again (a re-delivered latched sample)
            update = PlanUpdate(info.describe(plan), key, described=True, redescribed=True)
            self._current = update
            return update
        self._remember(info)
        return None

    def _remember(self, info: PlanInfo) -> None:
        self._infos.pop(info.plan_stamp_ns, None)
        self._infos[info.plan_stamp_ns] = info
        while len(self._infos) > self.KEPT_INFOS:
            self._infos.pop(next(iter(self._infos)))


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
