"""LegBridgeNode: the one bridge node of the simulated and the real test stand.

``qddleg sim-bridge`` (:mod:`qddleg_ros.sim_bridge_node`, backend ``pybullet``) and
``qddleg hardware-bridge`` (:mod:`qddleg_ros.hardware_bridge_node`, backend ``hardware``) both
start this class; a controller drives either the same way.

Topics and services:

* publishes ``/joint_states`` (sensor_msgs/JointState: rail, hip, knee; position, velocity,
  effort = applied torque, rail effort 0) and ``/qddleg/wrench`` (geometry_msgs/WrenchStamped,
  frame ``ground``: the force the ground applies to the foot, x forward, z up; standing still
  force.z = weight; torque about the ground point below the rail) at ``publish_rate_hz``;
  ``/clock`` (rosgraph_msgs/Clock) in lockstep timing of a simulating backend;
  ``/diagnostics`` at 1 Hz; ``robot_description`` (std_msgs/String, latched: the leg's URDF,
  :func:`qddleg_core.robot_description.leg_urdf`, once at start);
* subscribes ``/qddleg/joint_trajectory`` (trajectory_msgs/JointTrajectory: drive setpoints
  with their gains, executed at the physics/drive rate; layout in
  :mod:`qddleg_msgs_py.conversions`) and ``/qddleg/controller_heartbeat`` (std_msgs/Header:
  the controller is alive; the stamp is the newest joint state it has processed);
* serves ``/qddleg/reset`` (std_srvs/Trigger): start pose, zero torque until the next
  trajectory; ``/qddleg/tare`` (std_srvs/Trigger): bias the force/torque sensor with the leg
  unloaded (backends with a real sensor; others refuse with a reason).

Trajectory execution (:class:`qddleg_core.bridge_logic.SetpointScheduler`; the backend asks it
for the setpoint every physics step or drive cycle and applies it through the one drive law and
envelope clip, :class:`qddleg_core.backend.DriveLaw`): a trajectory starts at its header stamp
on the bridge's clock (the zero stamp: on receipt); a late one starts on arrival, whole, and is
counted; a newer one replaces the running one from its start time; the last point is held. The
bridge has no gains of its own: they travel with the setpoints (effort-only: kp = kd = 0).

Timing (``timing``): ``realtime`` -- a thread paced by the monotonic clock at
``publish_rate_hz`` advances the backend one publish period and publishes; ``lockstep`` -- after
publishing the state stamped t the bridge waits for the controller's answer to it (a heartbeat
stamped >= t, or a trajectory stamped >= t or with the zero stamp), then advances one period.

Watchdog (monotonic clock, in both modes): a controller silent for ``command_timeout_s`` past
the end of its trajectories -> damping (``damping_kd``) for ``damping_duration_s`` -> zero
torque, until a new trajectory arrives. In lockstep, a controller that has answered before and
is then silent for ``lockstep_timeout_s`` is lost: damping at once, and the bridge runs on at
the wall clock's pace until the controller answers again. Bad trajectories are rejected,
counted, reported in diagnostics and never applied.
"""

from __future__ import annotations

import collections
import sys
import threading
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock as RosClock
from rclpy.clock import ClockType
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from qddleg_core.bridge_logic import GateConfig, SetpointScheduler
from qddleg_core.clock import monotonic_s
from qddleg_core.leg import load_leg_description, resolve_leg_path
from qddleg_core.records import HealthStatus
from qddleg_core.robot_description import leg_urdf
from qddleg_msgs_py import names, qos
from qddleg_msgs_py.conversions import (
    MessageError,
    StateStreamEncoder,
    diagnostics_to_msg,
    setpoint_trajectory_from_msg,
    time_to_msg,
)
from qddleg_ros.backends import BACKEND_FACTORIES, BACKEND_PARAMETERS, make_backend
from qddleg_ros.node_support import (
    ParameterSpec,
    declare_parameters,
    parameter_values,
    run_paced_loop,
    set_middleware_priority,
    set_realtime_priority,
)

TIMING_MODES = ("realtime", "lockstep")
IO_PRIORITY_BELOW_STEPPING = 10
REAL_TIME_FACTOR_WINDOW_S = 1.0
"""The diagnostics' ``real_time_factor`` is measured over about this much monotonic time."""
"""On the wall clock the bridge's executor and middleware threads run at SCHED_FIFO
``realtime_priority - 10`` (40 in config/sim_bridge.yaml: above the controller's 20, below
the stepping thread's 50)."""


def common_parameters(default_backend: str) -> list[ParameterSpec]:
    """The parameters every bridge declares (backend-specific ones come from the registry)."""
    del default_backend
    return [
        ParameterSpec("leg_description", "",
                      "leg description YAML: a path, or a name in config/; '' = leg.yaml",
                      read_only=True),
        ParameterSpec("publish_rate_hz", 1000.0, "joint state / wrench publish rate (Hz)",
                      1.0, 10000.0, read_only=True),
        ParameterSpec("physics_rate_hz", 4000.0,
                      "physics and drive-law rate of a simulating backend (Hz)", 100.0, 100000.0,
                      read_only=True),
        ParameterSpec("timing", "realtime", "realtime (wall-clock paced) or lockstep",
                      choices=TIMING_MODES, read_only=True),
        ParameterSpec("lockstep_timeout_s", 1.0,
                      "lockstep: wall time waited for the controller's answer; past it a "
                      "controller that had answered is lost (damping, wall-clock pace) (s)",
                      0.001, 3600.0),
        ParameterSpec("command_timeout_s", 0.25,
                      "controller silence past the end of its trajectories after which the "
                      "bridge damps (s, monotonic)", 0.001, 60.0),
        ParameterSpec("damping_kd", 0.5, "damping gain after a timeout (N m s/rad)", 0.0, 100.0),
        ParameterSpec("damping_duration_s", 1.0,
                      "damping time after a timeout before zero torque (s)", 0.0, 3600.0),
        ParameterSpec("gui", False, "open the pybullet GUI (needs a display)", read_only=True),
        ParameterSpec("diagnostics_rate_hz", 1.0, "diagnostics publish rate (Hz)", 0.1, 100.0,
                      read_only=True),
        ParameterSpec("realtime_priority", 0,
                      "realtime: SCHED_FIFO priority of the stepping thread; the executor "
                      "and middleware threads run 10 below (0 = normal scheduling; needs "
                      "CAP_SYS_NICE, else a warning)", 0, 99, read_only=True),
    ]


def _validate_all(values: dict[str, Any]) -> str | None:
    if values["physics_rate_hz"] < values["publish_rate_hz"]:
        return "physics_rate_hz must be >= publish_rate_hz"
    return None


def gate_config(values: dict[str, Any]) -> GateConfig:
    """The watchdog settings from the node's parameter values."""
    return GateConfig(
        command_timeout_s=float(values["command_timeout_s"]),
        damping_kd_nm_s_per_rad=float(values["damping_kd"]),
        damping_duration_s=float(values["damping_duration_s"]),
    )


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


class LegBridgeNode(Node):
    """The leg bridge (see the module docstring).

    Args:
        node_name: ``sim_bridge`` or ``hardware_bridge``.
        default_backend: Default of the ``backend`` parameter.
    """

    def __init__(self, node_name: str = "sim_bridge", default_backend: str = "pybullet") -> None:
        super().__init__(node_name)
        backend_spec = ParameterSpec(
            "backend", default_backend, "what the bridge talks to",
            choices=tuple(BACKEND_FACTORIES), read_only=True,
        )
        try:
            kind = declare_parameters(self, [backend_spec])["backend"]
            self._specs = common_parameters(default_backend) + list(BACKEND_PARAMETERS[kind])
            values = declare_parameters(self, self._specs, _validate_all)
        except InvalidParameterValueException as error:  # out-of-range start-up value
            raise ValueError(str(error)) from None
        values["backend"] = kind
        self._values = values
        self._name = node_name
        self.leg = load_leg_description(resolve_leg_path(str(values["leg_description"])))
        self._lock = threading.RLock()
        self._scheduler = SetpointScheduler(gate_config(values))
        self._period_s = 1.0 / float(values["publish_rate_hz"])
        self._timing = str(values["timing"])
        if kind == "hardware" and self._timing == "lockstep":
            # A real leg moves on the wall clock: the bridge cannot hold the drives still
            # while it waits for the controller.
            raise ValueError("timing lockstep needs a simulated backend (pybullet or fake); "
                             "the hardware runs on the wall clock: timing realtime")
        try:
            self._backend = make_backend(kind, values, self.leg)
        except (RuntimeError, OSError) as error:  # e.g. no display for the GUI, no CAN device
            raise ValueError(f"backend {kind!r} cannot start: {error}") from None
        self._simulates_time = bool(getattr(self._backend, "simulates_time", False))

        self._state_pub = self.create_publisher(
            JointState, names.JOINT_STATES_TOPIC, qos.STATE_QOS
        )
        self._wrench_pub = self.create_publisher(WrenchStamped, names.WRENCH_TOPIC, qos.STATE_QOS)
        # /clock in lockstep, where the other nodes run on the simulated time (in realtime they
        # use the wall clock, and 1 kHz of /clock would cost CPU for no reader).
        self._clock_pub = (
            self.create_publisher(Clock, names.CLOCK_TOPIC, qos.STATE_QOS)
            if self._simulates_time and self._timing == "lockstep"
            else None
        )
        self._diag_pub = self.create_publisher(
            DiagnosticArray, names.DIAGNOSTICS_TOPIC, qos.STATUS_QOS
        )
        # The URDF of the model the backend runs (rotor links as the pybullet stand has
        # them), latched for viewers that start later (RViz, Foxglove, qddleg viz).
        self._description_pub = self.create_publisher(
            String, names.ROBOT_DESCRIPTION_TOPIC, qos.ROBOT_DESCRIPTION_QOS
        )
        self._description_pub.publish(
            String(data=leg_urdf(self.leg, bool(values.get("reflected_inertia", True))))
        )
        self.create_subscription(
            JointTrajectory,
            names.JOINT_TRAJECTORY_TOPIC,
            self._on_trajectory,
            qos.COMMAND_INPUT_QOS,
        )
        self.create_subscription(
            Header, names.CONTROLLER_HEARTBEAT_TOPIC, self._on_heartbeat, qos.CONTROL_INPUT_QOS
        )
        self.create_service(Trigger, names.RESET_SERVICE, self._on_reset)
        self.create_service(Trigger, names.TARE_SERVICE, self._on_tare)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        steady = RosClock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(
            1.0 / float(values["diagnostics_rate_hz"]), self._publish_diagnostics, clock=steady
        )

        self.published = 0
        self._encoder = StateStreamEncoder(names.GROUND_FRAME)
        self._periods_s: collections.deque[float] = collections.deque(maxlen=5000)
        self._tick_s: collections.deque[float] = collections.deque(maxlen=5000)
        # (monotonic, backend) time pairs at each diagnostics tick: the real-time factor
        self._pace_samples: collections.deque[tuple[float, float]] = collections.deque()
        self._priority = int(values["realtime_priority"])
        self.overruns = 0
        self.lockstep_timeouts = 0
        self._last_publish_wall = monotonic_s()
        self._published_ns = -1
        self._controller_seen = False  # lockstep: the controller has answered a state
        self._controller_lost = False  # lockstep: it then fell silent (wall-clock pace)
        self._lost_at = (0.0, 0.0)  # (monotonic, backend) time when it was lost
        self._running = True
        self._thread: threading.Thread | None = None
        self._middleware_priority_pending = 0
        with self._lock:
            self._publish_state()
        if self._timing == "realtime":
            # A short GIL switch interval: the stepping thread gets the GIL back within 0.2 ms
            # when the executor thread runs a callback (default 5 ms).
            sys.setswitchinterval(2e-4)
            if self._priority > IO_PRIORITY_BELOW_STEPPING:
                # Commands in: the executor and the middleware threads that deliver the
                # controller's trajectories and heartbeats, below the stepping thread.
                io_priority = self._priority - IO_PRIORITY_BELOW_STEPPING
                set_realtime_priority(self.get_logger(), "executor thread", io_priority)
                # The middleware threads follow at the first heartbeat, once the controller is
                # connected both ways: at SCHED_FIFO through its own discovery a restarted
                # node could come up deaf (the controller's comment, _watchdog).
                self._middleware_priority_pending = io_priority
            self._thread = threading.Thread(target=self._realtime_loop, daemon=True)
            self._thread.start()
        else:
            check = min(0.02, float(values["lockstep_timeout_s"]) / 4.0)
            self.create_timer(check, self._lockstep_watchdog, clock=steady)
        self.get_logger().info(
            f"{node_name}: backend {kind}, {self._timing} at {values['publish_rate_hz']:g} Hz, "
            f"leg {self.leg.name}"
        )

    # --- stepping and publishing -----------------------------------------------------------

    def _tick(self) -> None:
        """Watchdog, advance one publish period applying the schedule, publish (lock held)."""
        self._scheduler.update(self._backend.now_s(), monotonic_s())
        self._backend.advance(self._period_s, self._scheduler)
        self._publish_state()

    def _publish_state(self) -> None:
        state, wrench = self._backend.read()
        self._scheduler.observe((float(state.position[1]), float(state.position[2])))
        # serialised here and published as bytes: no message objects at 1 kHz, nothing for
        # the middleware to convert (a quarter of this thread's CPU)
        self._state_pub.publish(self._encoder.state(state))
        self._wrench_pub.publish(self._encoder.wrench(wrench))
        stamp = time_to_msg(float(state.stamp_s))  # converted once: /clock and lockstep
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=stamp))
        self._published_ns = _stamp_ns(stamp)
        now = monotonic_s()
        self._periods_s.append(now - self._last_publish_wall)
        self._last_publish_wall = now
        self.published += 1

    def _realtime_loop(self) -> None:
        set_realtime_priority(self.get_logger(), "stepping thread", self._priority)
        run_paced_loop(
            self._period_s,
            self._timed_tick,
            lambda: self._running and self.context.ok(),
            realtime=self._priority > 0,
            on_overrun=self._count_overrun,
            on_error=self._step_failed,
        )

    def _timed_tick(self) -> None:
        started = monotonic_s()
        with self._lock:
            self._tick()
        self._tick_s.append(monotonic_s() - started)

    def _count_overrun(self) -> None:
        self.overruns += 1

    def _step_failed(self, error: Exception) -> bool:
        if not self._running or not self.context.ok():
            return True  # shutting down: the context went away under the loop
        self.get_logger().error(f"bridge step failed: {error}")
        return False

    def _lockstep_watchdog(self) -> None:
        """Lockstep without an answer: the controller is lost once it had answered before
        (damping at once, then the wall clock's pace); before that, one step per timeout."""
        timeout = float(self.get_parameter("lockstep_timeout_s").value)
        now = monotonic_s()
        with self._lock:
            if self._controller_lost:
                wall0, backend0 = self._lost_at
                target = backend0 + (now - wall0)
                for _ in range(500):  # at most 0.5 s of leg time per call
                    if self._backend.now_s() > target - 0.5 * self._period_s:
                        break
                    self._tick()
                return
            if now - self._last_publish_wall < timeout:
                return
            self.lockstep_timeouts += 1
            if self._controller_seen:
                self._controller_lost = True
                self._lost_at = (now, self._backend.now_s())
                self._scheduler.controller_lost(now)
                self.get_logger().error(
                    f"lockstep: no answer from the controller for {timeout:g} s: damping, "
                    "running at the wall clock's pace until it answers again"
                )
            self._tick()

    def _answered(self, stamp_ns: int | None) -> None:
        """Lockstep: a controller message answering the newest state releases the step."""
        if self._timing != "lockstep":
            return
        if stamp_ns is not None and stamp_ns < self._published_ns - 1000:
            return  # answers an older state
        self._controller_seen = True
        if self._controller_lost:
            self._controller_lost = False
            self.get_logger().info("lockstep: the controller answers again")
        self._tick()

    # --- callbacks -------------------------------------------------------------------------

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        with self._lock:
            try:
                trajectory = setpoint_trajectory_from_msg(msg)
            except MessageError as error:
                self._scheduler.reject(str(error))
                self.get_logger().warning(
                    f"rejected trajectory: {error}", throttle_duration_sec=1.0
                )
                return
            lateness = self._scheduler.submit(trajectory, self._backend.now_s(), monotonic_s())
            if lateness > 0.0:
                self.get_logger().warning(
                    f"trajectory arrived {lateness * 1e3:.1f} ms after its start time: started "
                    "on arrival, whole", throttle_duration_sec=1.0,
                )
            stamp = msg.header.stamp
            zero = stamp.sec == 0 and stamp.nanosec == 0
            self._answered(None if zero else _stamp_ns(stamp))

    def _on_heartbeat(self, msg: Header) -> None:
        with self._lock:
            self._scheduler.heartbeat(monotonic_s())
            self._answered(_stamp_ns(msg.stamp))
        if self._middleware_priority_pending:
            priority, self._middleware_priority_pending = self._middleware_priority_pending, 0
            set_middleware_priority(self.get_logger(), priority)

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        del request
        try:
            with self._lock:
                self._backend.reset()
                self._scheduler.clear()
                if self._timing == "lockstep":
                    self._publish_state()
            response.success = True
            response.message = "leg reset to the start pose; zero torque until the next command"
        except Exception as error:  # noqa: BLE001 - report, keep running
            response.success = False
            response.message = f"reset failed: {error}"
        return response

    def _on_tare(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        del request
        tare = getattr(self._backend, "tare", None)
        if not callable(tare):
            response.success = False
            response.message = (
                f"backend {self._values['backend']!r} has no force/torque sensor to tare"
            )
            return response
        try:
            with self._lock:
                biased = tare()
            response.success = bool(biased)
            response.message = (
                "force/torque sensor biased" if biased
                else "no force/torque sample yet to take the bias from"
            )
        except Exception as error:  # noqa: BLE001 - report, keep running
            response.success = False
            response.message = f"tare failed: {error}"
        return response

    def _on_parameters_set(self, parameters: list[Any]) -> None:
        del parameters
        values = parameter_values(self, self._specs)
        with self._lock:
            self._scheduler.reconfigure(gate_config(values))

    def _publish_diagnostics(self) -> None:
        with self._lock:
            now = self._backend.now_s()
            statuses = [self._command_status(), self._timing_status()]
            try:
                statuses += self._backend.health()
            except Exception as error:  # noqa: BLE001
                statuses.append(
                    HealthStatus(f"qddleg {self._name}: backend", HealthStatus.ERROR, str(error))
                )
        self._diag_pub.publish(diagnostics_to_msg(statuses, now))

    def _command_status(self) -> HealthStatus:
        scheduler = self._scheduler
        phase = scheduler.phase()
        counters = scheduler.counters()
        level = HealthStatus.WARN if phase in ("damping", "zero") else HealthStatus.OK
        message = f"{phase}; {counters['rejected']} rejected, {counters['late']} late"

        def ms(value: float) -> str:
            return f"{value * 1e3:.3f}"

        return HealthStatus(
            f"qddleg {self._name}: commands",
            level,
            message,
            (
                ("phase", phase),
                ("accepted", str(counters["accepted"])),
                ("rejected", str(counters["rejected"])),
                ("late", str(counters["late"])),
                ("last_late_ms", ms(scheduler.last_late_s)),
                ("max_late_ms", ms(scheduler.max_late_s)),
                ("replaced", str(counters["replaced"])),
                ("stale", str(counters["stale"])),
                ("heartbeats", str(counters["heartbeats"])),
                ("controller_gap_p99_ms", ms(scheduler.gap_percentile_s(0.99))),
                ("controller_gap_max_ms", ms(scheduler.max_gap_s)),
                ("controller_gap_max_ago_s",
                 f"{monotonic_s() - scheduler.max_gap_at_mono_s:.3f}"),
                ("controller_silent_ms", ms(scheduler.silent_s(monotonic_s()))),
                ("last_rejection", scheduler.last_rejection),
            ),
        )

    def _real_time_factor(self) -> float | None:
        """Backend seconds per monotonic second over the last second or so (None at first).

        1 on the wall clock and for a lost lockstep controller; in answered lockstep the
        controller's pace (above 1 when it is faster than the wall clock).
        """
        now_mono, now_backend = monotonic_s(), self._backend.now_s()
        samples = self._pace_samples
        samples.append((now_mono, now_backend))
        while len(samples) > 2 and now_mono - samples[1][0] >= REAL_TIME_FACTOR_WINDOW_S:
            samples.popleft()
        then_mono, then_backend = samples[0]
        if now_mono - then_mono <= 0.0:
            return None
        return (now_backend - then_backend) / (now_mono - then_mono)

    def _timing_status(self) -> HealthStatus:
        periods = sorted(self._periods_s)
        ticks = sorted(self._tick_s)
        factor = self._real_time_factor()

        def percentile_ms(values: list[float], fraction: float) -> str:
            if not values:
                return "n/a"
            return f"{values[min(len(values) - 1, int(fraction * len(values)))] * 1e3:.3f}"

        return HealthStatus(
            f"qddleg {self._name}: timing",
            HealthStatus.OK,
            f"{self._timing} at {1.0 / self._period_s:g} Hz",
            (
                ("timing", self._timing),
                ("published", str(self.published)),
                ("overruns", str(self.overruns)),
                ("lockstep_timeouts", str(self.lockstep_timeouts)),
                ("controller_lost", str(self._controller_lost)),
                ("backend_time_s", f"{self._backend.now_s():.6f}"),
                ("real_time_factor", "n/a" if factor is None else f"{factor:.3f}"),
                ("publish_period_p50_ms", percentile_ms(periods, 0.5)),
                ("publish_period_p99_ms", percentile_ms(periods, 0.99)),
                ("publish_period_max_ms", percentile_ms(periods, 1.0)),
                ("tick_p50_ms", percentile_ms(ticks, 0.5)),
                ("tick_p99_ms", percentile_ms(ticks, 0.99)),
            ),
        )

    def close(self) -> None:
        """Stop the real-time loop and release the backend (called by run_node)."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            if self._thread.is_alive():
                # never pull the backend (pybullet, the buses) from under a running step
                self.get_logger().error("the stepping thread did not stop within 5 s; the "
                                        "backend is left open")
                return
        with self._lock:
            try:
                self._backend.close()
            except Exception as error:  # noqa: BLE001
                self.get_logger().error(f"backend close failed: {error}")
