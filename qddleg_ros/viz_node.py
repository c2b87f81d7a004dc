"""``qddleg viz``: the live view -- a Foxglove WebSocket server on the contract's topics.

Serves (``foxglove-sdk``, protocol ``foxglove.websocket.v1``) on ``address``:``port``
(127.0.0.1:8765, what Foxglove's "Open connection" proposes):

* the contract's ROS topics as they are, CDR bytes with their ``ros2msg`` schemas (no
  deserialisation): ``/joint_states`` and ``/qddleg/wrench`` thinned to ``stream_rate_hz`` of
  their stamps, ``/qddleg/joint_trajectory`` (the drive commands), ``/qddleg/jump_plan``,
  ``/qddleg/jump_plan_info``, ``/qddleg/controller_state``, ``/qddleg/jump_metrics``,
  ``/diagnostics`` and ``/robot_description`` (the bridge's URDF, latched: re-sent to each
  client that subscribes);
* ``/tf`` (foxglove.FrameTransforms): the leg's frames (world, ground, carriage, thigh, shank,
  rotors) from each joint state at ``transform_rate_hz``,
  :func:`qddleg_core.robot_description.frame_transforms`, so the 3D panel's URDF layer draws
  the leg moving on its rail;
* ``/qddleg/viz/ground_force`` (foxglove.SceneUpdate): the ground reaction force as an arrow
  from the foot's point on the ground, ``force_arrow_m_per_n`` long per newton;
* ``/qddleg/viz/tracking`` (JSON): measured height, vertical force and joint torques beside
  the plan's at the same time from the controller's push-off start
  (:class:`qddleg_core.live_view.PlanTracking`), at ``stream_rate_hz``.

Time: every message is logged on the bridge's clock (the stamp of a stamped message, else the
newest joint-state stamp; the wall clock before the first) and the server advertises the
``time`` capability and broadcasts that clock at ``transform_rate_hz``, so Foxglove's current
time is the bridge's -- the simulated time of the pybullet stand in both timings, as
foxglove_bridge does with ``use_sim_time`` -- and the 3D panel finds the transforms of the
time it draws.

Costs little: a ROS topic is subscribed only while a Foxglove client subscribes to a channel
that needs it (the joint states while a client watches anything: they carry the clock; the
latched plan, plan info and robot description always, to hand them to a client that comes
later); the state streams are read best effort (a slow viewer never makes the
bridge repair samples); what is sent is thinned by stamp. Channel names are the node's resolved
topic names (under ``--ros-args -r __ns:=/leg1`` they are ``/leg1/...``).

Bad input never stops it: a message that does not fit the contract is counted, logged
(throttled) and reported in ``/diagnostics``; its raw bytes are still forwarded as they came.
A joint state or wrench is read only when its header stamp makes it due for sending (the
thinning looks at the stamp first): a malformed one that falls between two sent ones is
dropped unread.
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from qddleg_core.leg import load_leg_description, resolve_leg_path
from qddleg_core.live_view import PlanTracking, RateLimiter, ground_force_arrow
from qddleg_core.recording.cdr import header_stamp, wrench_stamped_fields
from qddleg_core.recording.types import message_definition
from qddleg_core.records import HealthStatus, LegState
from qddleg_core.robot_description import frame_transforms, static_transforms
from qddleg_msgs_py import names, qos
from qddleg_msgs_py.conversions import (
    MessageError,
    PlanPairing,
    diagnostics_to_msg,
    leg_state_from_cdr,
)
from qddleg_ros.node_support import ParameterSpec, declare_parameters, parameter_values, run_node

PARAMETERS: list[ParameterSpec] = [
    ParameterSpec("address", "127.0.0.1", "address the WebSocket server binds",
                  read_only=True),
    ParameterSpec("port", 8765, "WebSocket port (0: any free port, logged)", 0, 65535,
                  read_only=True),
    ParameterSpec("leg_description", "",
                  "leg description YAML for the link lengths of the transforms: a path, or a "
                  "name in config/; '' = leg.yaml", read_only=True),
    ParameterSpec("transform_rate_hz", 60.0,
                  "frame transforms and ground-force arrow per second of joint-state stamps "
                  "(Hz)", 1.0, 1000.0),
    ParameterSpec("stream_rate_hz", 250.0,
                  "joint states, wrench and plan tracking sent per second of their stamps (Hz)",
                  1.0, 10000.0),
    ParameterSpec("force_arrow_m_per_n", 0.005, "ground-force arrow length per newton (m/N)",
                  1e-6, 1.0),
    ParameterSpec("diagnostics_rate_hz", 1.0, "diagnostics publish rate (Hz)", 0.1, 100.0,
                  read_only=True),
]

TRACKING_SCHEMA: dict[str, Any] = {
    "type": "object",
    "title": "qddleg.PlanTracking",
    "properties": {
        key: {"type": "number", "description": text}
        for key, text in (
            ("stamp_s", "joint state stamp on the bridge's clock (s)"),
            ("height_m", "measured hip height, the rail position (m)"),
            ("force_z_n", "measured vertical ground force (N)"),
            ("hip_torque_nm", "applied hip torque (N m)"),
            ("knee_torque_nm", "applied knee torque (N m)"),
            ("time_from_push_start_s", "time since the push-off start, during the plan (s)"),
            ("plan_height_m", "the plan's hip height at that time (m)"),
            ("plan_force_z_n", "the plan's vertical ground force (N)"),
            ("plan_hip_torque_nm", "the plan's hip torque (N m)"),
            ("plan_knee_torque_nm", "the plan's knee torque (N m)"),
        )
    },
}


@dataclass(frozen=True)
class Forwarded:
    """A ROS topic the view forwards as it comes (CDR bytes, ros2msg schema)."""

    topic: str
    msg_class: Any
    msgtype: str
    qos: QoSProfile
    latched: bool = False


FORWARDED: tuple[Forwarded, ...] = (
    Forwarded(names.JOINT_STATES_TOPIC, JointState, "sensor_msgs/msg/JointState",
              qos.REALTIME_STATE_INPUT_QOS),
    Forwarded(names.WRENCH_TOPIC, WrenchStamped, "geometry_msgs/msg/WrenchStamped",
              qos.REALTIME_STATE_INPUT_QOS),
    Forwarded(names.JOINT_TRAJECTORY_TOPIC, JointTrajectory,
              "trajectory_msgs/msg/JointTrajectory", qos.STATUS_QOS),
    Forwarded(names.JUMP_PLAN_TOPIC, JointTrajectory, "trajectory_msgs/msg/JointTrajectory",
              qos.PLAN_QOS, latched=True),
    Forwarded(names.JUMP_PLAN_INFO_TOPIC, String, "std_msgs/msg/String", qos.PLAN_INFO_QOS,
              latched=True),
    Forwarded(names.CONTROLLER_STATE_TOPIC, String, "std_msgs/msg/String", qos.STATUS_QOS),
    Forwarded(names.JUMP_METRICS_TOPIC, DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray",
              qos.STATUS_QOS),
    Forwarded(names.DIAGNOSTICS_TOPIC, DiagnosticArray, "diagnostic_msgs/msg/DiagnosticArray",
              qos.STATUS_QOS),
    Forwarded(names.ROBOT_DESCRIPTION_TOPIC, String, "std_msgs/msg/String",
              qos.ROBOT_DESCRIPTION_QOS, latched=True),
)

NEEDED_BY: dict[str, tuple[str, ...]] = {
    names.JOINT_STATES_TOPIC: (names.VIZ_TRANSFORMS_CHANNEL, names.VIZ_TRACKING_CHANNEL,
                               names.VIZ_GROUND_FORCE_CHANNEL),
    names.WRENCH_TOPIC: (names.VIZ_TRACKING_CHANNEL, names.VIZ_GROUND_FORCE_CHANNEL),
    names.CONTROLLER_STATE_TOPIC: (names.VIZ_TRACKING_CHANNEL,),
}
"""Derived channels that need a ROS topic besides its own channel."""

RECONCILE_PERIOD_S = 0.1
"""How often the ROS subscriptions are matched to the clients' subscriptions (s)."""


class _Listener:
    """Counts the clients subscribed to each channel (called from the server's threads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.subscribers: dict[int, int] = {}
        self.new_subscriptions: set[int] = set()

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.subscribers[channel.id] = self.subscribers.get(channel.id, 0) + 1
            self.new_subscriptions.add(channel.id)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            count = self.subscribers.get(channel.id, 0) - 1
            if count > 0:
                self.subscribers[channel.id] = count
            else:
                self.subscribers.pop(channel.id, None)

    def take(self) -> tuple[set[int], set[int]]:
        """(channels with subscribers, channels subscribed since the last call)."""
        with self.lock:
            fresh, self.new_subscriptions = self.new_subscriptions, set()
            return set(self.subscribers), fresh


class VizNode(Node):
    """The live view (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("viz")
        import foxglove
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel
        from foxglove.websocket import Capability

        try:
            values = declare_parameters(self, PARAMETERS)
        except InvalidParameterValueException as error:
            raise ValueError(str(error)) from None
        self.leg = load_leg_description(resolve_leg_path(str(values["leg_description"])))
        self._values = values
        self._transform_limit = RateLimiter(float(values["transform_rate_hz"]))
        self._arrow_limit = RateLimiter(float(values["transform_rate_hz"]))
        self._state_limit = RateLimiter(float(values["stream_rate_hz"]))
        self._wrench_limit = RateLimiter(float(values["stream_rate_hz"]))
        self._arrow_scale = float(values["force_arrow_m_per_n"])
        self.add_post_set_parameters_callback(self._on_parameters_set)

        self._foxglove_context = foxglove.Context()
        self._listener = _Listener()
        self._channels: dict[str, Any] = {}  # ROS topic or derived name -> channel
        for spec in FORWARDED:
            definition = message_definition(spec.msgtype)
            self._channels[spec.topic] = foxglove.Channel(
                self.resolve_topic_name(spec.topic),
                message_encoding="cdr",
                schema=foxglove.Schema(name=spec.msgtype, encoding="ros2msg",
                                       data=definition.text.encode()),
                context=self._foxglove_context,
            )
        self._channels[names.VIZ_TRANSFORMS_CHANNEL] = FrameTransformsChannel(
            self.resolve_topic_name(names.VIZ_TRANSFORMS_CHANNEL), context=self._foxglove_context)
        self._channels[names.VIZ_GROUND_FORCE_CHANNEL] = SceneUpdateChannel(
            self.resolve_topic_name(names.VIZ_GROUND_FORCE_CHANNEL),
            context=self._foxglove_context)
        self._channels[names.VIZ_TRACKING_CHANNEL] = foxglove.Channel(
            self.resolve_topic_name(names.VIZ_TRACKING_CHANNEL), schema=TRACKING_SCHEMA,
            context=self._foxglove_context)
        self._name_of_id = {channel.id(): key for key, channel in self._channels.items()}
        address, port = str(values["address"]), int(values["port"])
        try:
            self._server = foxglove.start_server(
                name="qddleg", host=address, port=port, context=self._foxglove_context,
                server_listener=self._listener, capabilities=[Capability.Time],
            )
        except Exception as error:  # noqa: BLE001 - the SDK's error for a taken port, a bad address
            raise ValueError(f"cannot serve on {address}:{port}: {error}") from None
        self.port = int(self._server.port)

        self._ros_subscriptions: dict[str, Any] = {}
        self._watched: set[str] = set()  # channels with a client
        self._latest: dict[str, bytes] = {}  # latched topic -> its last bytes
        self._state: LegState | None = None
        self._clock_ns: int | None = None  # the bridge's clock: the newest joint-state stamp
        self._time_limit = RateLimiter(float(values["transform_rate_hz"]))
        self._force_n: tuple[float, float, float] | None = None
        self._tracking = PlanTracking()
        self._pairing = PlanPairing()
        self.forwarded: dict[str, int] = {key: 0 for key in self._channels}
        self.rejected: dict[str, int] = {}
        self.last_rejection = ""
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self._diag_pub = self.create_publisher(
            DiagnosticArray, names.DIAGNOSTICS_TOPIC, qos.STATUS_QOS)
        for spec in FORWARDED:
            if spec.latched:
                self._subscribe(spec)
        self.create_timer(RECONCILE_PERIOD_S, self._reconcile, clock=steady)
        self.create_timer(1.0 / float(values["diagnostics_rate_hz"]), self._publish_diagnostics,
                          clock=steady)
        self.get_logger().info(
            f"viz: Foxglove WebSocket on ws://{address}:{self.port} (leg {self.leg.name})")

    # --- subscriptions follow the clients --------------------------------------------------

    def _subscribe(self, spec: Forwarded) -> None:
        handlers: dict[str, Callable[[bytes], None]] = {
            names.JOINT_STATES_TOPIC: self._on_joint_state,
            names.WRENCH_TOPIC: self._on_wrench,
            names.JUMP_PLAN_TOPIC: self._on_plan,
            names.JUMP_PLAN_INFO_TOPIC: self._on_plan_info,
            names.CONTROLLER_STATE_TOPIC: self._on_controller_state,
        }
        handler = handlers.get(spec.topic) or self._forwarder(spec)
        self._ros_subscriptions[spec.topic] = self.create_subscription(
            spec.msg_class, spec.topic, handler, spec.qos, raw=True)

    def _forwarder(self, spec: Forwarded) -> Callable[[bytes], None]:
        def forward(data: bytes) -> None:
            self._forward(spec.topic, data, spec.latched)

        return forward

    def _forward(self, key: str, data: bytes, latched: bool = False,
                 log_time_ns: int | None = None) -> None:
        if latched:
            self._latest[key] = data
        if key in self._watched:
            self._channels[key].log(
                data, log_time=self._clock_ns if log_time_ns is None else log_time_ns)
            self.forwarded[key] += 1

    def _reconcile(self) -> None:
        """Subscribe to what the clients watch, drop what nobody watches; re-send latched
        messages to channels a client has just subscribed to."""
        watched_ids, fresh_ids = self._listener.take()
        self._watched = {self._name_of_id[i] for i in watched_ids if i in self._name_of_id}
        for spec in FORWARDED:
            # the joint states whenever a client watches anything: they carry the clock
            wanted = spec.latched or spec.topic in self._watched or any(
                channel in self._watched for channel in NEEDED_BY.get(spec.topic, ())) or (
                spec.topic == names.JOINT_STATES_TOPIC and bool(self._watched))
            if wanted and spec.topic not in self._ros_subscriptions:
                self._subscribe(spec)
            elif not wanted and spec.topic in self._ros_subscriptions:
                self.destroy_subscription(self._ros_subscriptions.pop(spec.topic))
        for channel_id in fresh_ids:
            key = self._name_of_id.get(channel_id)
            if key in self._latest:
                self._channels[key].log(self._latest[key], log_time=self._clock_ns)
                self.forwarded[key] += 1

    # --- callbacks ---------------------------------------------------------------------

    def _reject(self, topic: str, reason: str) -> None:
        topic = self.resolve_topic_name(topic)  # as the user sees it: /leg1/joint_states
        self.rejected[topic] = self.rejected.get(topic, 0) + 1
        self.last_rejection = f"{topic}: {reason}"
        self.get_logger().warning(f"ignored a message on {topic}: {reason}",
                                  throttle_duration_sec=1.0)

    def _on_joint_state(self, data: bytes) -> None:
        topic = names.JOINT_STATES_TOPIC
        # thinned by the header stamp before anything else is read: at 1 kHz most states are
        # neither sent nor turned into transforms
        quick = header_stamp(data)
        if quick is not None:
            send = self._state_limit.due(quick)
            transform = (names.VIZ_TRANSFORMS_CHANNEL in self._watched
                         and self._transform_limit.due(quick))
            if not (send or transform):
                return
        try:
            state = leg_state_from_cdr(data)
        except MessageError as error:
            self._reject(topic, str(error))
            self._forward(topic, data)
            return
        self._state = state
        stamp = float(state.stamp_s)
        self._clock_ns = _nanoseconds(stamp)
        if self._time_limit.due(stamp):  # the clients' current time: the bridge's clock
            self._server.broadcast_time(self._clock_ns)
        if quick is None:  # not plain CDR: thinned after reading it
            send = self._state_limit.due(stamp)
            transform = (names.VIZ_TRANSFORMS_CHANNEL in self._watched
                         and self._transform_limit.due(stamp))
        if send:
            self._forward(topic, data)
            if names.VIZ_TRACKING_CHANNEL in self._watched:
                force_z = self._force_n[2] if self._force_n is not None else math.nan
                sample = self._tracking.sample(state, force_z)
                self._channels[names.VIZ_TRACKING_CHANNEL].log(
                    {k: v for k, v in sample.items() if math.isfinite(v)},
                    log_time=self._clock_ns)
                self.forwarded[names.VIZ_TRACKING_CHANNEL] += 1
        if transform:
            self._send_transforms(state)

    def _send_transforms(self, state: LegState) -> None:
        from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Vector3

        rail, q_hip, q_knee = (float(v) for v in state.position)
        stamp = _timestamp(float(state.stamp_s))
        transforms = [
            FrameTransform(
                timestamp=stamp, parent_frame_id=t.parent, child_frame_id=t.child,
                translation=Vector3(x=t.translation_m[0], y=t.translation_m[1],
                                    z=t.translation_m[2]),
                rotation=Quaternion(x=t.rotation_xyzw[0], y=t.rotation_xyzw[1],
                                    z=t.rotation_xyzw[2], w=t.rotation_xyzw[3]),
            )
            for t in static_transforms(self.leg) + frame_transforms(self.leg, rail, q_hip, q_knee)
        ]
        self._channels[names.VIZ_TRANSFORMS_CHANNEL].log(
            FrameTransforms(transforms=transforms), log_time=_nanoseconds(float(state.stamp_s)))
        self.forwarded[names.VIZ_TRANSFORMS_CHANNEL] += 1

    def _on_wrench(self, data: bytes) -> None:
        topic = names.WRENCH_TOPIC
        quick = header_stamp(data)
        if quick is not None:
            send = self._wrench_limit.due(quick)
            arrow = (names.VIZ_GROUND_FORCE_CHANNEL in self._watched
                     and self._arrow_limit.due(quick))
            if not (send or arrow):
                return
        fields = wrench_stamped_fields(data)
        if fields is None:
            try:
                msg = deserialize_message(data, WrenchStamped)
            except Exception as error:  # noqa: BLE001 - malformed bytes
                self._reject(topic, f"does not deserialise: {error}")
                self._forward(topic, data)
                return
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            force = (msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z)
        else:
            stamp, values = fields
            force = (values[0], values[1], values[2])
        if not all(math.isfinite(v) for v in force):
            self._reject(topic, "force holds a non-finite value")
            self._forward(topic, data)
            return
        self._force_n = force
        if quick is None:
            send = self._wrench_limit.due(stamp)
            arrow = (names.VIZ_GROUND_FORCE_CHANNEL in self._watched
                     and self._arrow_limit.due(stamp))
        if send:
            self._forward(topic, data, log_time_ns=_nanoseconds(stamp))
        if arrow:
            self._send_arrow(stamp, force)

    def _send_arrow(self, stamp_s: float, force: tuple[float, float, float]) -> None:
        from foxglove.messages import (
            ArrowPrimitive,
            Color,
            Pose,
            Quaternion,
            SceneEntity,
            SceneUpdate,
            Vector3,
        )

        from qddleg_core.robot_description import GROUND_FRAME, foot_contact_point_m

        state = self._state
        contact_x = 0.0 if state is None else foot_contact_point_m(
            self.leg, float(state.position[1]), float(state.position[2]))[0]
        arrow = ground_force_arrow(force, contact_x, self._arrow_scale)
        arrows = []
        if arrow is not None:
            head = min(0.3 * arrow.length_m, 0.05)
            arrows.append(ArrowPrimitive(
                pose=Pose(position=Vector3(x=arrow.origin_m[0], y=arrow.origin_m[1],
                                           z=arrow.origin_m[2]),
                          orientation=Quaternion(x=arrow.rotation_xyzw[0],
                                                 y=arrow.rotation_xyzw[1],
                                                 z=arrow.rotation_xyzw[2],
                                                 w=arrow.rotation_xyzw[3])),
                shaft_length=arrow.length_m - head, shaft_diameter=0.012,
                head_length=head, head_diameter=0.03,
                color=Color(r=0.85, g=0.1, b=0.1, a=1.0)))
        entity = SceneEntity(timestamp=_timestamp(stamp_s), frame_id=GROUND_FRAME,
                             id="ground_force", arrows=arrows)
        self._channels[names.VIZ_GROUND_FORCE_CHANNEL].log(
            SceneUpdate(entities=[entity]), log_time=_nanoseconds(stamp_s))
        self.forwarded[names.VIZ_GROUND_FORCE_CHANNEL] += 1

    def _on_plan(self, data: bytes) -> None:
        topic = names.JUMP_PLAN_TOPIC
        self._forward(topic, data, latched=True)
        try:
            update = self._pairing.add_plan(deserialize_message(data, JointTrajectory))
        except Exception as error:  # noqa: BLE001 - MessageError, or bytes that do not decode
            self._reject(topic, str(error))
            return
        self._tracking.set_plan(update.plan)

    def _on_plan_info(self, data: bytes) -> None:
        topic = names.JUMP_PLAN_INFO_TOPIC
        self._forward(topic, data, latched=True)
        try:
            update = self._pairing.add_info(deserialize_message(data, String))
        except Exception as error:  # noqa: BLE001 - MessageError, or bytes that do not decode
            self._reject(topic, str(error))
            return
        if update is not None:
            self._tracking.set_plan(update.plan)

    def _on_controller_state(self, data: bytes) -> None:
        topic = names.CONTROLLER_STATE_TOPIC
        self._forward(topic, data)
        try:
            status = json.loads(deserialize_message(data, String).data)
            push = status.get("push_start") if isinstance(status, dict) else None
            if push is not None and not (isinstance(push, (int, float))
                                         and math.isfinite(push)):
                raise ValueError(f"push_start {push!r} is not a finite number")
        except Exception as error:  # noqa: BLE001 - not JSON, not an object, bad bytes
            self._reject(topic, str(error))
            return
        if push is not None:
            self._tracking.set_push_start(float(push))

    # --- parameters, diagnostics, close ----------------------------------------------------

    def _on_parameters_set(self, parameters: list[Any]) -> None:
        del parameters
        values = parameter_values(self, PARAMETERS)
        self._transform_limit.set_rate(float(values["transform_rate_hz"]))
        self._time_limit.set_rate(float(values["transform_rate_hz"]))
        self._arrow_limit.set_rate(float(values["transform_rate_hz"]))
        self._state_limit.set_rate(float(values["stream_rate_hz"]))
        self._wrench_limit.set_rate(float(values["stream_rate_hz"]))
        self._arrow_scale = float(values["force_arrow_m_per_n"])

    def _publish_diagnostics(self) -> None:
        rejected = sum(self.rejected.values())
        level = HealthStatus.WARN if rejected else HealthStatus.OK
        status = HealthStatus(
            "qddleg viz: live view",
            level,
            f"ws://{self._values['address']}:{self.port}; {len(self._watched)} channels "
            f"watched; {rejected} messages rejected",
            (
                ("port", str(self.port)),
                ("watched_channels", ",".join(sorted(self._watched))),
                ("ros_subscriptions", ",".join(sorted(self._ros_subscriptions))),
                *((f"sent {key}", str(count)) for key, count in sorted(self.forwarded.items())),
                *((f"rejected {key}", str(count)) for key, count in sorted(self.rejected.items())),
                ("last_rejection", self.last_rejection),
            ),
        )
        self._diag_pub.publish(
            diagnostics_to_msg([status], self.get_clock().now().nanoseconds * 1e-9))

    def close(self) -> None:
        """Stop the WebSocket server (called by run_node)."""
        server = getattr(self, "_server", None)
        if server is not None:
            server.stop()


def _nanoseconds(stamp_s: float) -> int:
    """A stamp (s) as a non-negative nanosecond count (a log time)."""
    return max(0, int(round(stamp_s * 1e9)))


def _timestamp(stamp_s: float) -> Any:
    from foxglove.messages import Timestamp

    seconds = math.floor(stamp_s)
    nanoseconds = min(999_999_999, int(round((stamp_s - seconds) * 1e9)))
    return Timestamp(sec=int(seconds), nsec=nanoseconds)


def main(args: Sequence[str] | None = None) -> int:
    """Entry point (``qddleg viz`` / ``ros2 run qddleg_ros viz``); raw callbacks on the
    EventsExecutor, as the controller and the force logger (docs/ARCHITECTURE.md)."""
    from rclpy.experimental import EventsExecutor

    return run_node(VizNode, args, executor_factory=EventsExecutor, spin_timeout_s=0.1)


if __name__ == "__main__":
    raise SystemExit(main())
