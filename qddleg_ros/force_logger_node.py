"""``force_logger``: records the experiment topics into rosbag2 bags and reports jump metrics.

Subscriptions take the raw CDR bytes (``raw=True``) and hand them to a
:class:`qddleg_core.recording.BagRecorder`, whose own thread writes the bag, so the callbacks
never wait for the disk. The wrench and joint-state bytes are also deserialised for the live
jump metrics (:mod:`qddleg_core.jump_metrics`), published on ``/qddleg/jump_metrics``; the
plan they are compared with is ``/qddleg/jump_plan`` paired with ``/qddleg/jump_plan_info``
(:class:`~qddleg_msgs_py.conversions.PlanPairing`): the apex is compared with the optimiser's
predicted apex (for a detailed-leg plan lower than the hip's h_to + v_to^2 / 2g, which is only
the fallback while a plan's info has not arrived).

Topics of the wire contract are subscribed at start with their contract types and QoS; any
other topic (e.g. ``/qddleg/controller_state``) is subscribed as soon as a publisher shows
its type in the ROS graph (polled every ``graph_poll_s``). QoS follows the publishers: best
effort if any publisher is best effort, transient-local if all are.
"""

from __future__ import annotations

import importlib
import time
from pathlib import Path
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.validate_topic_name import validate_topic_name
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from qddleg_core.errors import ConfigError
from qddleg_core.hopping import HopRun
from qddleg_core.jump_metrics import ContactConfig, JumpMetrics, JumpTracker
from qddleg_core.recording import BagRecorder, RecordingError, TopicSpec
from qddleg_core.recording.cdr import joint_state_joint, wrench_stamped_fields
from qddleg_core.records import HealthStatus
from qddleg_msgs_py import names, qos
from qddleg_msgs_py.conversions import (
    MessageError,
    PlanPairing,
    PlanUpdate,
    diagnostics_to_msg,
    time_from_msg,
)
from qddleg_ros.node_support import ParameterSpec, declare_parameters, run_node

DEFAULT_TOPICS = [
    names.WRENCH_TOPIC,
    names.JOINT_STATES_TOPIC,
    names.JOINT_TRAJECTORY_TOPIC,
    names.CONTROLLER_HEARTBEAT_TOPIC,
    names.JUMP_PLAN_TOPIC,
    names.JUMP_PLAN_INFO_TOPIC,
    names.CONTROLLER_STATE_TOPIC,
    names.DIAGNOSTICS_TOPIC,
]
"""Every topic of the wire contract but the force logger's own output (``/qddleg/jump_metrics``)
and ``/clock`` (lockstep only); ``config/force_logger.yaml`` lists the same."""

CONTRACT_TYPES: dict[str, tuple[type, QoSProfile]] = {
    names.WRENCH_TOPIC: (WrenchStamped, qos.STATE_QOS),
    names.JOINT_STATES_TOPIC: (JointState, qos.STATE_QOS),
    names.JOINT_TRAJECTORY_TOPIC: (JointTrajectory, qos.COMMAND_QOS),
    names.CONTROLLER_HEARTBEAT_TOPIC: (Header, qos.COMMAND_QOS),
    names.JUMP_PLAN_TOPIC: (JointTrajectory, qos.PLAN_QOS),
    names.JUMP_PLAN_INFO_TOPIC: (String, qos.PLAN_INFO_QOS),
    names.DIAGNOSTICS_TOPIC: (DiagnosticArray, qos.STATUS_QOS),
}
"""Types and publisher QoS the contract fixes (used before any publisher is seen)."""

DEFAULT_OUTPUT_DIR = "bags"
"""Where recordings go when ``output_dir`` is left at its default or set empty (relative to the
working directory, like ``ros2 bag record``'s default output)."""

PARAMETERS = [
    ParameterSpec("topics", list(DEFAULT_TOPICS), "topics to record", read_only=True),
    ParameterSpec("output_dir", DEFAULT_OUTPUT_DIR,
                  f"folder the recording folders are created in ('' = {DEFAULT_OUTPUT_DIR})"),
    ParameterSpec("storage", "mcap", "bag storage plugin", choices=("mcap", "sqlite3")),
    ParameterSpec(
        "split_size_mb",
        0.0,
        "start a new bag file after this size (MB, 0 off)",
        minimum=0.0,
        maximum=1e6,
    ),
    ParameterSpec(
        "split_duration_s",
        0.0,
        "start a new bag file after this time (s, 0 off)",
        minimum=0.0,
        maximum=1e6,
    ),
    ParameterSpec("autostart", True, "start recording at start-up", read_only=True),
    ParameterSpec(
        "queue_depth",
        200_000,
        "messages buffered for the bag writer thread",
        minimum=100,
        maximum=10_000_000,
    ),
    ParameterSpec(
        "subscription_depth",
        10000,
        "history depth of each recording subscription",
        minimum=1,
        maximum=100_000,
        read_only=True,
    ),
    ParameterSpec(
        "flush_period_s",
        1.0,
        "chunk close / commit period: bounds kill -9 loss (s)",
        minimum=0.05,
        maximum=60.0,
    ),
    ParameterSpec(
        "graph_poll_s",
        0.5,
        "period of the ROS graph poll for new publishers (s)",
        minimum=0.05,
        maximum=10.0,
        read_only=True,
    ),
    ParameterSpec(
        "diagnostics_period_s",
        1.0,
        "period of /diagnostics (s)",
        minimum=0.1,
        maximum=60.0,
        read_only=True,
    ),
    ParameterSpec(
        "contact_on_n",
        ContactConfig.contact_on_n,
        "F_z above which the foot is in contact (N)",
        minimum=-1e4,
        maximum=1e5,
    ),
    ParameterSpec(
        "contact_off_n",
        ContactConfig.contact_off_n,
        "F_z below which the foot is in flight (N)",
        minimum=-1e4,
        maximum=1e5,
    ),
    ParameterSpec(
        "contact_samples",
        ContactConfig.contact_samples,
        "consecutive samples a contact change needs (the controller's detector's)",
        minimum=1,
        maximum=100,
    ),
    ParameterSpec(
        "push_on_n",
        ContactConfig.push_on_n,
        "F_z whose last rise before take-off starts push-off (N)",
        minimum=-1e4,
        maximum=1e5,
    ),
    ParameterSpec(
        "min_flight_s",
        ContactConfig.min_flight_s,
        "shorter flights are merged into the stance (s)",
        minimum=0.0,
        maximum=10.0,
    ),
]


def _contact_config(values: dict[str, Any]) -> ContactConfig:
    return ContactConfig(
        contact_on_n=float(values["contact_on_n"]),
        contact_off_n=float(values["contact_off_n"]),
        push_on_n=float(values["push_on_n"]),
        min_flight_s=float(values["min_flight_s"]),
        contact_samples=int(values["contact_samples"]),
    )


def _validate(values: dict[str, Any]) -> str | None:
    try:
        _contact_config(values)
    except ConfigError as error:
        return str(error)
    for topic in values["topics"]:
        try:
            validate_topic_name(topic)
        except (InvalidTopicNameException, TypeError):
            return f"topic {topic!r} is not a valid topic name"
    return None


def _qos_time(duration: Any) -> QosTime:
    nanoseconds = int(duration.nanoseconds)
    return QosTime(nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000)


def to_bag_qos(profile: QoSProfile) -> Qos:
    """rclpy QoS profile to the rosbags record stored as ``offered_qos_profiles``."""

    def enum(kind: Any, value: Any, unknown: Any) -> Any:
        try:
            return kind(int(value))
        except ValueError:
            return unknown

    return Qos(
        history=enum(QosHistory, profile.history, QosHistory.UNKNOWN),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability, QosReliability.UNKNOWN),
        durability=enum(QosDurability, profile.durability, QosDurability.UNKNOWN),
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness, QosLiveliness.UNKNOWN),
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def message_class(msgtype: str) -> type:
    """Python class of ``package/msg/Name`` (raises ImportError/AttributeError if absent)."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)  # type: ignore[no-any-return]


class ForceLoggerNode(Node):
    """Bag recorder plus live jump metrics (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__("force_logger")
        self.values = declare_parameters(self, PARAMETERS, _validate)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self.tracker = JumpTracker(config=_contact_config(self.values))
        self.hop_run = HopRun()
        self.plans = PlanPairing()
        self.recorder: BagRecorder | None = None
        self.start_error = ""
        self.failure_logged = False
        self.subscriptions_by_topic: dict[str, tuple[Any, str, bool]] = {}
        self.rejected: dict[str, int] = {}
        self.last_bag = ""
        self.metrics_publisher = self.create_publisher(
            DiagnosticArray, names.JUMP_METRICS_TOPIC, qos.STATUS_QOS
        )
        self.diagnostics_publisher = self.create_publisher(
            DiagnosticArray, names.DIAGNOSTICS_TOPIC, qos.STATUS_QOS
        )
        self.create_service(Trigger, names.RECORD_START_SERVICE, self._on_start)
        self.create_service(Trigger, names.RECORD_STOP_SERVICE, self._on_stop)
        self._recorder_factory()
        # names resolve in this node's namespace: /leg1/joint_states under /leg1, and the bag
        # holds the resolved names (its own stack's topics only)
        self.topics = [self.resolve_topic_name(topic) for topic in self.values["topics"]]
        self.contract_names = {self.resolve_topic_name(name): name for name in CONTRACT_TYPES}
        for topic in self.topics:
            if topic in self.contract_names:
                msg_class, contract_qos = CONTRACT_TYPES[self.contract_names[topic]]
                self._subscribe(
                    topic,
                    f"{msg_class.__module__.split('.')[0]}/msg/{msg_class.__name__}",
                    msg_class,
                    contract_qos,
                )
        self._poll_graph()
        # On the steady clock, as every timer of the controller and the bridges: the health of
        # a recorder must not wait for /clock. With use_sim_time (lockstep) these timers ran on
        # sim time, which rclpy's EventsExecutor does not fully support (rclcpp#2457's
        # TimersManager); a fresh-clone run once got no status for 30 s while the sim ran.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(float(self.values["graph_poll_s"]), self._poll_graph, clock=steady)
        self.create_timer(float(self.values["diagnostics_period_s"]), self._publish_diagnostics,
                          clock=steady)
        if self.values["autostart"]:
            self.start_recording()

    # --- parameters -------------------------------------------------------------------

    def _on_parameters_set(self, parameters: list[Any]) -> None:
        for parameter in parameters:
            if parameter.name in self.values:
                self.values[parameter.name] = parameter.value
        self.tracker.reconfigure(_contact_config(self.values))

    def _recorder_factory(self) -> BagRecorder:
        output_dir = str(self.values["output_dir"])
        if not output_dir.strip():  # '' would be the working directory itself: say where
            output_dir = DEFAULT_OUTPUT_DIR
            self.get_logger().warning(  # once for the start-up's two calls
                f"output_dir is empty: recordings go to {Path(output_dir).absolute()} "
                "(the default)",
                throttle_duration_sec=1.0,
            )
        self.recorder = BagRecorder(
            Path(output_dir).expanduser(),
            storage=str(self.values["storage"]),
            split_size_bytes=int(float(self.values["split_size_mb"]) * 1e6),
            split_duration_s=float(self.values["split_duration_s"]),
            queue_depth=int(self.values["queue_depth"]),
            flush_period_s=float(self.values["flush_period_s"]),
            prefix="qddleg",
        )
        return self.recorder

    # --- subscriptions ----------------------------------------------------------------

    def _publisher_qos(self, topic: str) -> tuple[list[Any], str | None]:
        infos = self.get_publishers_info_by_topic(topic)
        types = {info.topic_type for info in infos}
        return infos, (types.pop() if len(types) == 1 else None)

    def _subscription_qos(self, infos: list[Any], fallback: QoSProfile) -> QoSProfile:
        depth = int(self.values["subscription_depth"])
        if not infos:
            reliable = fallback.reliability != ReliabilityPolicy.BEST_EFFORT
            transient = fallback.durability == DurabilityPolicy.TRANSIENT_LOCAL
        else:
            reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
            transient = all(
                i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
            )
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=(
                DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE
            ),
        )

    def _subscribe(self, topic: str, msgtype: str, msg_class: type, fallback: QoSProfile) -> None:
        infos, _ = self._publisher_qos(topic)
        profile = self._subscription_qos(infos, fallback)
        offered = [to_bag_qos(i.qos_profile) for i in infos] or [to_bag_qos(fallback)]
        old = self.subscriptions_by_topic.pop(topic, None)
        if old is not None:
            self.destroy_subscription(old[0])
        handler = self._handler(topic, msgtype)
        subscription = self.create_subscription(msg_class, topic, handler, profile, raw=True)
        best_effort = profile.reliability == ReliabilityPolicy.BEST_EFFORT
        self.subscriptions_by_topic[topic] = (subscription, msgtype, best_effort)
        assert self.recorder is not None
        self.recorder.add_topic(TopicSpec(topic, msgtype, offered_qos=tuple(offered)))
        self.get_logger().info(
            f"recording {topic} [{msgtype}] "
            f"({'best effort' if best_effort else 'reliable'}, "
            f"{'transient local' if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL else 'volatile'})"  # noqa: E501
        )

    def _poll_graph(self) -> None:
        for topic in self.topics:
            try:
                infos, msgtype = self._publisher_qos(topic)
                current = self.subscriptions_by_topic.get(topic)
                if current is None:
                    if msgtype is None:
                        continue  # no publisher yet (or conflicting types): type unknown
                    self._subscribe(topic, msgtype, message_class(msgtype), qos.RECORDER_QOS)
                elif (
                    infos
                    and not current[2]
                    and any(
                        i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos
                    )
                ):
                    # a best-effort publisher cannot match our reliable subscription
                    cls = message_class(current[1])
                    self._subscribe(topic, current[1], cls, qos.RECORDER_QOS)
            except (ImportError, AttributeError, ValueError) as error:
                count = self.rejected.get(topic, 0)
                self.rejected[topic] = count + 1
                if count == 0:
                    self.get_logger().error(f"cannot subscribe {topic}: {error}")

    def _handler(self, topic: str, msgtype: str) -> Any:
        recorder_write = self._write
        contract = self.contract_names.get(topic)
        if contract == names.WRENCH_TOPIC and msgtype == "geometry_msgs/msg/WrenchStamped":

            def on_wrench(data: bytes) -> None:
                recorder_write(topic, data)
                fields = wrench_stamped_fields(data)
                if fields is not None:
                    stamp_s, force_z = fields[0], fields[1][2]
                else:  # not little-endian plain CDR: full deserialisation
                    msg = deserialize_message(data, WrenchStamped)
                    stamp_s, force_z = time_from_msg(msg.header.stamp), msg.wrench.force.z
                result = self.tracker.add_wrench(stamp_s, float(force_z))
                if result is not None:
                    self._report_jump(result)

            return on_wrench
        if contract == names.JOINT_STATES_TOPIC and msgtype == "sensor_msgs/msg/JointState":

            def on_state(data: bytes) -> None:
                recorder_write(topic, data)
                fields = joint_state_joint(data, "rail")
                if fields is None:  # rail missing, short arrays, or not plain CDR
                    msg = deserialize_message(data, JointState)
                    try:
                        k = list(msg.name).index("rail")
                        fields = (
                            time_from_msg(msg.header.stamp),
                            msg.position[k],
                            msg.velocity[k],
                        )
                    except (ValueError, IndexError):
                        self.rejected[topic] = self.rejected.get(topic, 0) + 1
                        return
                self.tracker.add_joint_state(*fields)

            return on_state
        if contract == names.JUMP_PLAN_TOPIC and msgtype == "trajectory_msgs/msg/JointTrajectory":

            def on_plan(data: bytes) -> None:
                recorder_write(topic, data)
                try:
                    update = self.plans.add_plan(deserialize_message(data, JointTrajectory))
                except MessageError as error:
                    self.rejected[topic] = self.rejected.get(topic, 0) + 1
                    self.get_logger().warning(f"plan ignored for metrics: {error}")
                    return
                self._set_plan(update)

            return on_plan
        if contract == names.JUMP_PLAN_INFO_TOPIC and msgtype == "std_msgs/msg/String":

            def on_plan_info(data: bytes) -> None:
                recorder_write(topic, data)
                try:
                    update = self.plans.add_info(deserialize_message(data, String))
                except MessageError as error:
                    self.rejected[topic] = self.rejected.get(topic, 0) + 1
                    self.get_logger().warning(f"plan info ignored for metrics: {error}")
                    return
                if update is not None:
                    self._set_plan(update)

            return on_plan_info

        def on_message(data: bytes) -> None:
            recorder_write(topic, data)

        return on_message

    def _set_plan(self, update: PlanUpdate) -> None:
        """The plan the next jumps are compared with (described: the predicted apex)."""
        plan = update.plan
        self.tracker.set_plan(plan)
        if update.note:
            self.get_logger().warning(update.note)
        self.get_logger().info(
            f"plan {'described' if update.redescribed else 'received'}: model "
            f"{plan.model or 'unknown'}, predicted apex {plan.h_max_m:.3f} m, v_to "
            f"{plan.v_to_m_s:.3f} m/s, stance {plan.stance_time_s * 1e3:.1f} ms, peak "
            f"{plan.peak_force_n:.1f} N"
        )

    def _write(self, topic: str, data: bytes) -> None:
        recorder = self.recorder
        if recorder is not None and recorder.recording:
            # the log time is the wall clock at the callback, as rosbag2's recorder takes it
            # (the EventsExecutor passes no message info)
            recorder.write(topic, time.time_ns(), data)

    # --- recording control --------------------------------------------------------------

    def start_recording(self) -> tuple[bool, str]:
        """Open a new bag; returns (success, message). Errors are logged, never raised."""
        if self.recorder is not None and self.recorder.recording:
            return False, f"already recording to {self.recorder.path}"
        old = self.recorder
        recorder = self._recorder_factory()
        if old is not None:
            for spec in old.topics().values():
                recorder.add_topic(spec)
        try:
            path = recorder.start()
        except RecordingError as error:
            self.start_error = str(error)
            self.get_logger().error(f"recording not started: {error}")
            return False, str(error)
        self.start_error = ""
        self.failure_logged = False
        self.last_bag = str(path)
        self.get_logger().info(f"recording to {path}")
        return True, str(path)

    def stop_recording(self) -> tuple[bool, str]:
        """Close the bag with complete metadata; returns (success, message)."""
        recorder = self.recorder
        if recorder is None or not recorder.active:
            return False, "not recording"
        try:
            path = recorder.stop()
        except RecordingError as error:
            self.get_logger().error(f"recording stopped with an error: {error}")
            return False, str(error)
        stats = recorder.stats
        message = (
            f"{path}: {stats.messages_written} messages written, {stats.messages_dropped} dropped"
        )
        self.get_logger().info(f"recording closed: {message}")
        return True, message

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        del request
        response.success, response.message = self.start_recording()
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Any:
        del request
        response.success, response.message = self.stop_recording()
        return response

    def close(self) -> None:
        """Called by run_node on SIGINT/SIGTERM: finish the bag (metadata.yaml included)."""
        if self.recorder is not None and self.recorder.active:
            self.stop_recording()

    # --- outputs ------------------------------------------------------------------------

    def _report_jump(self, metrics: JumpMetrics) -> None:
        status = HealthStatus(
            name=f"qddleg jump {metrics.index}",
            level=HealthStatus.OK,
            message=(
                f"stance {metrics.stance_time_s * 1e3:.1f} ms, flight "
                f"{metrics.flight_time_s * 1e3:.1f} ms, apex {metrics.apex_m:.3f} m "
                f"(from the flight time {metrics.apex_from_flight_m:.3f} m)"
            ),
            values=tuple(metrics.key_values()),
            hardware_id="force_logger",
        )
        statuses = [status]
        fit = self.hop_run.add(metrics)
        if fit is not None:  # hopping: the run's return map so far (qddleg_core.hopping)
            statuses.append(HealthStatus(
                name="qddleg return map",
                level=HealthStatus.OK if fit.stable else HealthStatus.WARN,
                message=(
                    f"{len(self.hop_run.apexes)} hops: fixed point {fit.fixed_point_m:.4f} m, "
                    f"eigenvalue {fit.slope:.3f} [{fit.slope_interval[0]:.3f}, "
                    f"{fit.slope_interval[1]:.3f}]: {fit.verdict}"
                ),
                values=tuple(
                    (key, f"{value:.6g}" if isinstance(value, float) else str(value))
                    for key, value in fit.as_dict().items()
                ) + (("hops", str(len(self.hop_run.apexes))),
                     ("apex_last_m", f"{self.hop_run.apexes[-1]:.6g}")),
                hardware_id="force_logger",
            ))
        self.metrics_publisher.publish(diagnostics_to_msg(statuses, self._now_s()))
        text = ", ".join(
            f"{key} {row['measured']:.4g} (plan {row['planned']:.4g}, {row['error_pct']:+.1f} %)"
            for key, row in metrics.comparison().items()
        )
        self.get_logger().info(
            f"jump {metrics.index}: stance {metrics.stance_time_s * 1e3:.1f} ms, peak "
            f"{metrics.peak_force_n:.1f} N, impulse {metrics.impulse_n_s:.3f} N s, flight "
            f"{metrics.flight_time_s * 1e3:.1f} ms, apex {metrics.apex_m:.3f} m "
            f"(from the flight time {metrics.apex_from_flight_m:.3f} m)"
            + (f"; vs plan: {text}" if text else "; no plan received")
        )

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish_diagnostics(self) -> None:
        recorder = self.recorder
        stats = recorder.stats if recorder is not None else None
        recording = bool(recorder and recorder.recording)
        if recorder is not None and recorder.failed:
            level, message = HealthStatus.ERROR, stats.last_error if stats else "failed"
            if not self.failure_logged:
                self.get_logger().error(message)
                self.failure_logged = True
        elif self.start_error:
            level, message = HealthStatus.ERROR, self.start_error
        elif stats is not None and stats.messages_dropped:
            level, message = HealthStatus.WARN, f"{stats.messages_dropped} messages dropped"
        else:
            level, message = HealthStatus.OK, "recording" if recording else "idle"
        values = [
            ("recording", str(recording)),
            ("bag", str(recorder.path) if recorder is not None and recorder.path else ""),
            ("storage", str(self.values["storage"])),
            ("messages_received", str(stats.messages_received if stats else 0)),
            ("messages_written", str(stats.messages_written if stats else 0)),
            ("messages_dropped", str(stats.messages_dropped if stats else 0)),
            ("bytes_written", str(stats.bytes_written if stats else 0)),
            ("files_closed", str(stats.files_closed if stats else 0)),
            ("queue_fill", str(recorder.queue_fill() if recorder is not None else 0)),
            ("errors", str((stats.errors if stats else 0) + (1 if self.start_error else 0))),
            ("last_error", (stats.last_error if stats else "") or self.start_error),
            ("topics", ",".join(sorted(self.subscriptions_by_topic))),
            ("rejected", ",".join(f"{t}:{n}" for t, n in sorted(self.rejected.items()))),
            ("jumps", str(len(self.tracker.jumps))),
            (
                "written_per_topic",
                ",".join(
                    f"{t}:{n}" for t, n in sorted((stats.per_topic if stats else {}).items())
                ),
            ),
        ]
        status = HealthStatus(
            name="qddleg force_logger: recorder",
            level=level,
            message=message,
            values=tuple(values),
            hardware_id="force_logger",
        )
        self.diagnostics_publisher.publish(diagnostics_to_msg([status], self._now_s()))


def main(args: list[str] | None = None) -> int:
    """Entry point (``qddleg force-logger`` / ``ros2 run qddleg_ros force_logger``)."""
    # rclpy's EventsExecutor: about 40 % of a core less than the SingleThreadedExecutor for the
    # 2 kHz of state and wrench messages (bench/bench_cpu.py). It cannot pass message info to
    # a callback ("SystemError: null argument to internal routine" with two-argument raw
    # callbacks), so the callbacks take the bytes only.
    from rclpy.experimental import EventsExecutor

    return run_node(ForceLoggerNode, args, executor_factory=EventsExecutor, spin_timeout_s=0.1)


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv))
