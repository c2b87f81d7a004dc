"""The ``controller`` node: the supervisor, a thin ROS shell around
:class:`qddleg_core.controller.JumpController`.

Topics:

* subscribes ``/joint_states`` (rail, hip, knee; one supervisor step per state),
  ``/qddleg/wrench`` (with ``use_wrench``: every sample feeds the shared contact detector) and
  ``/qddleg/jump_plan`` and ``/qddleg/jump_plan_info`` (transient-local: the optimiser's
  latest plan and its model, limits and predicted apex, paired by the plan's stamp through
  :class:`~qddleg_msgs_py.conversions.PlanPairing`; a plan whose info has not arrived is
  taken with its apex derived from take-off and described when the info comes; a plan the
  leg's actuators cannot follow is refused with a logged reason, whatever its model);
* publishes ``/qddleg/joint_trajectory`` (trajectory_msgs/JointTrajectory: drive setpoints with
  their gains, executed by the bridge at its physics/drive rate; the whole jump -- crouch,
  push-off, retraction -- goes out as one trajectory ahead of time),
  ``/qddleg/controller_heartbeat`` (std_msgs/Header stamped with the newest joint state
  processed: at ``heartbeat_rate_hz`` in realtime; in lockstep once per state unless a
  trajectory answers it),
  ``/qddleg/controller_state`` (std_msgs/String holding a JSON object ``{"phase", "reason",
  "stamp", "plan_loaded", "plan_h_max", "plan_model", "jumps", "standing", "last_refusal",
  "plan_refusal", "command_mode", "push_start", "bridge", "hops", "hop_apex_last",
  "hop_strategy", "command_readers"}``; at every transition and at 10 Hz
  of wall time) and ``/diagnostics`` (1 Hz of wall time).

Services: ``/qddleg/jump`` (std_srvs/Trigger: run the plan from standing; refused with the
reason when no plan is loaded, the controller is disabled or damping, the leg is in flight or
jumping, or not standing still), ``/qddleg/stop`` (Trigger: damping from the next step),
``/qddleg/enable`` (std_srvs/SetBool: true -> move to the stand pose and hold, refused unless
the foot is on the ground and the leg is slow; false -> zero torque).

The bridge is watched on the monotonic clock, in every timing mode: no joint state for
``state_timeout_s`` (while this node itself was running on time: a stall of the controller
process is not a lost bridge) or a joint-state clock that jumps backwards (a restarted bridge)
is a fault: damping, latched until ``/qddleg/enable true``. Every timer runs on the steady
clock, so status and diagnostics keep coming when ``/clock`` stops.

``command_mode``: ``impedance`` (default) sends trajectories; ``effort`` plays them here and
sends the drive law's torque per joint state (see the core module).
"""

from __future__ import annotations

import json
import math
import threading
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Header, String
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from qddleg_core.clock import monotonic_s
from qddleg_core.controller import (
    HOP_STRATEGIES,
    ControllerConfig,
    JumpController,
    Phase,
    StepResult,
)
from qddleg_core.errors import ConfigError
from qddleg_core.leg import load_leg_description, resolve_leg_path
from qddleg_core.records import HealthStatus, LegState
from qddleg_core.trajectory import SetpointTrajectory
from qddleg_msgs_py import names, qos
from qddleg_msgs_py.conversions import (
    MessageError,
    PlanPairing,
    PlanUpdate,
    diagnostics_to_msg,
    heartbeat_to_msg,
    leg_state_from_cdr,
    setpoint_trajectory_to_msg,
    vertical_force_from_cdr,
)
from qddleg_ros.node_support import (
    ParameterSpec,
    declare_parameters,
    run_node,
    set_middleware_priority,
    set_realtime_priority,
)

NODE_NAME = "controller"
EXECUTORS = ("auto", "single_threaded", "events")
_D = ControllerConfig()


def _gain(name: str, default: tuple[float, float], what: str, top: float) -> ParameterSpec:
    return ParameterSpec(name, list(default), f"{what} [hip, knee]", 0.0, top)


PARAMETER_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("leg_description", "",
                  "leg description YAML (a path, or a name in config/); '' = config/leg.yaml",
                  read_only=True),
    ParameterSpec("command_mode", _D.command_mode,
                  "impedance (trajectories with gains, executed by the bridge) or effort "
                  "(the controller closes the PD per joint state: lockstep only)",
                  choices=("effort", "impedance")),
    ParameterSpec("timing", "realtime",
                  "realtime (heartbeat at heartbeat_rate_hz) or lockstep (one answer per joint "
                  "state, which the lockstep bridge waits for)",
                  choices=("realtime", "lockstep"), read_only=True),
    ParameterSpec("heartbeat_rate_hz", 50.0,
                  "realtime: heartbeat rate that keeps the bridge's hold alive (Hz)", 1.0, 1000.0,
                  read_only=True),
    ParameterSpec("executor", "auto",
                  "rclpy executor: single_threaded, events (rclpy.experimental.EventsExecutor) "
                  "or auto (events)", choices=EXECUTORS, read_only=True),
    ParameterSpec("realtime_priority", 0,
                  "SCHED_FIFO priority of the executor thread, and on the wall clock of the "
                  "middleware threads (0 = normal scheduling; needs CAP_SYS_NICE, else a "
                  "warning)", 0, 99, read_only=True),
    ParameterSpec("state_timeout_s", 0.25,
                  "no joint state for this long (monotonic) while the controller runs on time: "
                  "the bridge is lost -> damping, latched (s)", 1e-3, 60.0),
    ParameterSpec("auto_enable", True,
                  "enable (move to the stand pose) at the first joint state where enabling "
                  "is allowed", read_only=True),
    ParameterSpec("use_wrench", True, "detect contact from /qddleg/wrench (else kinematics)"),
    ParameterSpec("rail_is_measured", _D.rail_is_measured,
                  "the rail height is measured (simulation), not derived from the kinematics "
                  "(hardware): a foot on the ground by the kinematics may then be enabled"),
    _gain("kp", _D.kp_nm_per_rad, "stance stiffness (N m/rad)", 1e3),
    _gain("kd", _D.kd_nm_s_per_rad, "stance damping (N m s/rad)", 100.0),
    _gain("flight_kp", _D.flight_kp_nm_per_rad, "flight stiffness (N m/rad)", 1e3),
    _gain("flight_kd", _D.flight_kd_nm_s_per_rad, "flight damping (N m s/rad)", 100.0),
    _gain("landing_kp", _D.landing_kp_nm_per_rad, "landing stiffness (N m/rad)", 1e3),
    _gain("landing_kd", _D.landing_kd_nm_s_per_rad, "landing damping (N m s/rad)", 100.0),
    _gain("damping_kd", _D.damping_kd_nm_s_per_rad, "damping-phase gain (N m s/rad)", 100.0),
    ParameterSpec("move_speed_rad_s", _D.move_speed_rad_s,
                  "peak joint speed of the slow moves (rad/s)", 0.01, 50.0),
    ParameterSpec("settle_time_s", _D.settle_time_s,
                  "hold before push-off / settling to stand (s)", 0.0, 10.0),
    ParameterSpec("retract_time_s", _D.retract_time_s,
                  "retraction to the landing pose after the plan's end (s)", 0.005, 1.0),
    ParameterSpec("trajectory_lead_s", _D.trajectory_lead_s,
                  "the jump trajectory starts this long after the newest joint state (s)",
                  0.0, 1.0),
    ParameterSpec("contact_on_n", _D.contact_on_n,
                  "contact detector: vertical force above which the foot is loaded (N)",
                  0.0, 1e4),
    ParameterSpec("contact_off_n", _D.contact_off_n,
                  "contact detector: vertical force below which the foot is unloaded (N)",
                  0.0, 1e4),
    ParameterSpec("contact_samples", _D.contact_samples,
                  "contact detector: consecutive samples a change needs", 1, 100),
    ParameterSpec("touchdown_clearance_m", _D.touchdown_clearance_m,
                  "kinematic contact: foot height below this (m)", 0.0, 0.1),
    ParameterSpec("plan_torque_tolerance", _D.plan_torque_tolerance,
                  "relative tolerance of a plan's torques against the envelope (-)", 0.0, 0.2),
    ParameterSpec("diagnostics_rate_hz", 1.0, "diagnostics rate (Hz)", 0.1, 100.0,
                  read_only=True),
    # hopping (/qddleg/hop; docs/controller.md "Hopping")
    ParameterSpec("hop_strategy", _D.hop_strategy,
                  "impedance (the stability study's impedance-plus-thrust law, thesis ch. 3) "
                  "or optimised (the loaded plan's push-off every hop, from the stand)",
                  choices=HOP_STRATEGIES),
    ParameterSpec("hop_count", _D.hop_count, "hops (take-offs) per /qddleg/hop request", 1,
                  1000000),
    ParameterSpec("hop_apex_m", _D.hop_apex_m, "commanded apex of the carriage (m)", 0.01,
                  10.0),
    ParameterSpec("hop_height_m", _D.hop_height_m,
                  "hip height of the pose the hopping PD holds (m)", 0.01, 10.0),
    _gain("hop_kp", _D.hop_kp_nm_per_rad, "hopping stance stiffness (N m/rad)", 1e3),
    _gain("hop_kd", _D.hop_kd_nm_s_per_rad, "hopping stance damping (N m s/rad)", 100.0),
    ParameterSpec("hop_thrust_n", _D.hop_thrust_n,
                  "decompression thrust force (N); 0 = estimated from the apex's energy "
                  "(`qddleg hop` sets the one the shot stand predicts for hop_apex_m)",
                  0.0, 1e4),
    ParameterSpec("hop_apex_gain_n_per_m", _D.hop_apex_gain_n_per_m,
                  "apex feedback: thrust += gain (hop_apex_m - previous apex) (N/m; 0 = the "
                  "plain chapter 3 law)", 0.0, 1e6),
    ParameterSpec("hop_thrust_max_n", _D.hop_thrust_max_n, "upper bound of the thrust (N)",
                  0.0, 1e4),
    ParameterSpec("hop_thrust_adapt_n_per_m", _D.hop_thrust_adapt_n_per_m,
                  "with hop_thrust_n 0: the energy estimate's trim grows by this times each "
                  "apex's error (N/m per hop)", 0.0, 1e6),
    ParameterSpec("hop_start_apex_m", _D.hop_start_apex_m,
                  "apex the first hop from the stand aims at (m; 0 = hop_apex_m): a "
                  "perturbed start for the return map", 0.0, 10.0),
    ParameterSpec("hop_kick_every", _D.hop_kick_every,
                  "every this many hops the thrust gets +-hop_kick_thrust_n, alternating "
                  "(perturbations for the return map; 0 = none)", 0, 1000000),
    ParameterSpec("hop_kick_thrust_n", _D.hop_kick_thrust_n, "the kick's thrust change (N)",
                  0.0, 1e4),
)

CONFIG_FIELDS = {
    "command_mode": "command_mode",
    "kp": "kp_nm_per_rad",
    "kd": "kd_nm_s_per_rad",
    "flight_kp": "flight_kp_nm_per_rad",
    "flight_kd": "flight_kd_nm_s_per_rad",
    "landing_kp": "landing_kp_nm_per_rad",
    "landing_kd": "landing_kd_nm_s_per_rad",
    "damping_kd": "damping_kd_nm_s_per_rad",
    "move_speed_rad_s": "move_speed_rad_s",
    "settle_time_s": "settle_time_s",
    "retract_time_s": "retract_time_s",
    "trajectory_lead_s": "trajectory_lead_s",
    "contact_on_n": "contact_on_n",
    "contact_off_n": "contact_off_n",
    "contact_samples": "contact_samples",
    "touchdown_clearance_m": "touchdown_clearance_m",
    "plan_torque_tolerance": "plan_torque_tolerance",
    "rail_is_measured": "rail_is_measured",
    "hop_strategy": "hop_strategy",
    "hop_count": "hop_count",
    "hop_apex_m": "hop_apex_m",
    "hop_height_m": "hop_height_m",
    "hop_kp": "hop_kp_nm_per_rad",
    "hop_kd": "hop_kd_nm_s_per_rad",
    "hop_thrust_n": "hop_thrust_n",
    "hop_apex_gain_n_per_m": "hop_apex_gain_n_per_m",
    "hop_thrust_max_n": "hop_thrust_max_n",
    "hop_thrust_adapt_n_per_m": "hop_thrust_adapt_n_per_m",
    "hop_start_apex_m": "hop_start_apex_m",
    "hop_kick_every": "hop_kick_every",
    "hop_kick_thrust_n": "hop_kick_thrust_n",
}


def controller_config(values: dict[str, Any]) -> ControllerConfig:
    """The core config from the node's parameter values (raises ConfigError)."""
    kwargs: dict[str, Any] = {}
    for parameter, field in CONFIG_FIELDS.items():
        value = values[parameter]
        kwargs[field] = (
            tuple(float(v) for v in value) if isinstance(value, (list, tuple)) else value
        )
    return ControllerConfig(**kwargs)


def _validate(values: dict[str, Any]) -> str | None:
    try:
        controller_config(values)
    except ConfigError as error:
        return str(error)
    return None


class ControllerNode(Node):
    """The supervisor node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self._specs = PARAMETER_SPECS
        values = declare_parameters(self, self._specs, _validate)
        self.values = values
        try:
            self.leg = load_leg_description(resolve_leg_path(str(values["leg_description"])))
            config = controller_config(values)
        except ConfigError as error:
            raise ValueError(str(error)) from None
        self.controller = JumpController(self.leg, config)
        self._lockstep = str(values["timing"]) == "lockstep"
        self._timeout_s = float(values["state_timeout_s"])
        self._use_wrench = bool(values["use_wrench"])
        self._auto_enable = bool(values["auto_enable"])
        self._priority = int(values["realtime_priority"])
        self.executor_kind = "events" if values["executor"] == "auto" else str(values["executor"])
        # Guards the controller and the inputs (services and timers share them).
        self._lock = threading.RLock()
        self._state: LegState | None = None
        self._state_mono_s = -math.inf
        self._watchdog_mono_s = monotonic_s()
        self._stall_mono_s = -math.inf
        """When this process was last found to have stalled: silence is counted from the later
        of that and the newest state (a stall is no evidence against the bridge)."""
        self._watchdog_period_s = 0.02
        self._bridge = "waiting"  # waiting | ok | lost | restarted
        self._last_sent: SetpointTrajectory | None = None
        self._subscribers = 0
        self.rejected_states = 0
        self.rejected_wrenches = 0
        self.rejected_plans = 0
        self.rejected_plan_infos = 0
        self._plans = PlanPairing()
        self.published_trajectories = 0
        self.published_efforts = 0
        self.heartbeats = 0
        self.self_stalls = 0
        self._state_gaps_s: deque[float] = deque(maxlen=5000)
        self._step_s: deque[float] = deque(maxlen=5000)

        self._trajectory_pub = self.create_publisher(
            JointTrajectory, names.JOINT_TRAJECTORY_TOPIC, qos.COMMAND_QOS
        )
        self._heartbeat_pub = self.create_publisher(
            Header, names.CONTROLLER_HEARTBEAT_TOPIC, qos.COMMAND_QOS
        )
        self._state_pub = self.create_publisher(
            String, names.CONTROLLER_STATE_TOPIC, qos.STATUS_QOS
        )
        self._diag_pub = self.create_publisher(
            DiagnosticArray, names.DIAGNOSTICS_TOPIC, qos.STATUS_QOS
        )
        # raw: the states and wrenches are read straight from their CDR bytes (building the
        # message objects was a third of this node's CPU at 2 kHz). Realtime: best effort, the
        # newest sample at once after a stall of this process (qos.REALTIME_STATE_INPUT_QOS);
        # lockstep: reliable, every state is answered.
        state_qos = qos.CONTROL_INPUT_QOS if self._lockstep else qos.REALTIME_STATE_INPUT_QOS
        self.create_subscription(
            JointState, names.JOINT_STATES_TOPIC, self._on_state, state_qos, raw=True
        )
        self.create_subscription(
            JointTrajectory, names.JUMP_PLAN_TOPIC, self._on_plan, qos.PLAN_QOS
        )
        self.create_subscription(
            String, names.JUMP_PLAN_INFO_TOPIC, self._on_plan_info, qos.PLAN_INFO_QOS
        )
        self.create_subscription(
            WrenchStamped, names.WRENCH_TOPIC, self._on_wrench, state_qos, raw=True
        )
        self.create_service(Trigger, names.JUMP_SERVICE, self._on_jump)
        self.create_service(Trigger, names.STOP_SERVICE, self._on_stop)
        self.create_service(Trigger, names.HOP_SERVICE, self._on_hop)
        self.create_service(SetBool, names.ENABLE_SERVICE, self._on_enable)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self._watchdog_period_s, self._watchdog, clock=steady)
        if not self._lockstep:
            self.create_timer(
                1.0 / float(values["heartbeat_rate_hz"]), self._heartbeat_timer, clock=steady
            )
        self.create_timer(0.1, self._publish_controller_state, clock=steady)
        self.create_timer(
            1.0 / float(values["diagnostics_rate_hz"]), self._publish_diagnostics, clock=steady
        )
        # On the wall clock the middleware threads that deliver its states must not wait behind
        # ordinary load (lockstep has no deadline to meet) -- but only once the bridge is
        # connected both ways (see _watchdog): a controller whose middleware threads ran at
        # SCHED_FIFO through its own discovery came up deaf in 4 of 21 restarts during a jump
        # (no state, plan or service request ever arrived; cause inside Fast DDS not isolated);
        # 0 of 47 with normal middleware threads at start-up, 15 of them with this deferral.
        self._middleware_priority_pending = self._priority > 0 and not self._lockstep
        if self._priority > 0:
            set_realtime_priority(self.get_logger(), "executor thread", self._priority)
        self.get_logger().info(
            f"controller: leg {self.leg.name}, {config.command_mode} mode, "
            f"{'lockstep' if self._lockstep else 'realtime'}, executor {self.executor_kind}"
        )

    # --- inputs -------------------------------------------------------------------------

    def _on_state(self, data: bytes) -> None:
        try:
            state = leg_state_from_cdr(data)
        except MessageError as error:
            self.rejected_states += 1
            self.get_logger().warning(f"joint state rejected: {error}", throttle_duration_sec=1.0)
            return
        with self._lock:
            now = monotonic_s()
            previous = self._state
            if previous is not None:
                self._state_gaps_s.append(now - self._state_mono_s)
                if state.stamp_s < previous.stamp_s - 1e-6:
                    self._state = state
                    self._state_mono_s = now
                    self.controller.restart_clock()
                    self._bridge_fault(
                        "restarted",
                        f"bridge restarted: its clock went back from {previous.stamp_s:.3f} s "
                        f"to {state.stamp_s:.3f} s",
                    )
                    self._answer(state, None)
                    return
            self._state = state
            self._state_mono_s = now
            self._bridge = "ok"  # states flow (a fault stays latched until enable)
            if self._auto_enable and self.controller.counters.steps > 0:
                self._try_auto_enable()
            started = monotonic_s()
            result = self.controller.step(state)
            self._step_s.append(monotonic_s() - started)
            self._answer(state, result)
            if result.transitions:
                self._log_transitions(result)

    def _try_auto_enable(self) -> None:
        if self.controller.phase != Phase.DISABLED:
            self._auto_enable = False
            return
        accepted, _ = self.controller.enable(True)
        if accepted:
            self._auto_enable = False

    def _answer(self, state: LegState, result: StepResult | None) -> None:
        """Publish what the step decided; in lockstep exactly one message answers a state."""
        answered = False
        if result is not None and result.trajectory is not None:
            self._send(result.trajectory)
            answered = True
        if result is not None and result.effort_nm is not None and not answered:
            self._trajectory_pub.publish(
                setpoint_trajectory_to_msg(SetpointTrajectory.effort(result.effort_nm))
            )
            self.published_efforts += 1
            answered = True
        if self._lockstep and not answered:
            self._publish_heartbeat(state.stamp_s)

    def _send(self, trajectory: SetpointTrajectory) -> None:
        self._trajectory_pub.publish(setpoint_trajectory_to_msg(trajectory))
        self._last_sent = trajectory
        self.published_trajectories += 1

    def _publish_heartbeat(self, stamp_s: float) -> None:
        self._heartbeat_pub.publish(heartbeat_to_msg(stamp_s, NODE_NAME))
        self.heartbeats += 1

    def _on_wrench(self, data: bytes) -> None:
        if not self._use_wrench:
            return
        try:
            stamp_s, force_z_n = vertical_force_from_cdr(data)
        except MessageError:
            self.rejected_wrenches += 1
            return
        with self._lock:
            self.controller.add_vertical_force(stamp_s, force_z_n)

    def _on_plan(self, msg: JointTrajectory) -> None:
        try:
            with self._lock:
                update = self._plans.add_plan(msg)
        except MessageError as error:
            self.rejected_plans += 1
            self.controller.counters.last_refusal = f"plan message rejected: {error}"
            self.controller.plan_refusal = self.controller.counters.last_refusal
            self.get_logger().error(self.controller.counters.last_refusal)
            return
        if update.note:
            self.get_logger().warning(update.note)
        self._take_plan(update)

    def _on_plan_info(self, msg: String) -> None:
        try:
            with self._lock:
                update = self._plans.add_info(msg)
        except MessageError as error:
            self.rejected_plan_infos += 1
            self.get_logger().error(f"plan info rejected: {error}")
            return
        if update is not None:
            self._take_plan(update)

    def _take_plan(self, update: PlanUpdate) -> None:
        plan = update.plan
        with self._lock:
            if update.redescribed and self.controller.describe_plan(plan):
                reason = None
            else:
                reason = self.controller.load_plan(plan)
        if reason:
            self.get_logger().error(f"plan refused: {reason}")
        else:
            self.get_logger().info(
                f"plan {'described' if update.redescribed else 'loaded'}: model "
                f"{plan.model or 'unknown'}, {plan.node_count} nodes, T_st "
                f"{plan.stance_time_s * 1e3:.1f} ms, predicted apex {plan.h_max_m:.3f} m, "
                f"v_to {plan.v_to_m_s:.3f} m/s"
            )
        self._publish_controller_state()

    # --- timers -------------------------------------------------------------------------

    def _heartbeat_timer(self) -> None:
        with self._lock:
            if self._state is not None:
                self._publish_heartbeat(self._state.stamp_s)

    def _watchdog(self) -> None:
        """Lost bridge (no states while this node ran on time), own stalls, new bridges."""
        now = monotonic_s()
        with self._lock:
            late_by = now - self._watchdog_mono_s - self._watchdog_period_s
            self._watchdog_mono_s = now
            if late_by > self._timeout_s / 2.0:
                # This process itself stalled: queued states are still to come; do not blame
                # the bridge now, and renew the hold the bridge may have dropped meanwhile.
                self.self_stalls += 1
                self._stall_mono_s = now
                self._reassert("the controller stalled")
                return
            # Silence while this process ran: after a stall of its own the executor may run
            # this timer again before the states queued meanwhile (measured: a 280 ms SIGSTOP
            # latched a false "bridge lost" and its damping cut the jump).
            silent_s = now - max(self._state_mono_s, self._stall_mono_s)
            if self._state is not None and self._bridge == "ok" and silent_s > self._timeout_s:
                self._bridge_fault(
                    "lost", f"bridge lost: no joint state for {now - self._state_mono_s:.3f} s"
                )
            count = self._trajectory_pub.get_subscription_count()
            if count > self._subscribers:
                self._reassert("a bridge subscribed")
            self._subscribers = count
            if self._middleware_priority_pending and count > 0 and self._fresh():
                self._middleware_priority_pending = False
                set_middleware_priority(self.get_logger(), self._priority)

    def _reassert(self, why: str) -> None:
        """Send the current hold again (start on receipt) once the schedule has ended."""
        sent = self._last_sent
        state = self._state
        if sent is None or state is None or self.controller.config.command_mode == "effort":
            return
        if state.stamp_s < self.controller.schedule.end_s:
            return  # the running trajectory is still authorised at the bridge
        hold = SetpointTrajectory(
            math.nan,
            np.zeros(1),
            sent.position_rad[-1:],
            np.zeros((1, 2)),
            sent.feedforward_nm[-1:],
            sent.kp_nm_per_rad[-1:],
            sent.kd_nm_s_per_rad[-1:],
            sent.has_position,
            sent.has_velocity,
        )
        self._send(hold)
        self.get_logger().info(f"{why}: the hold sent again", throttle_duration_sec=1.0)

    def _bridge_fault(self, kind: str, reason: str) -> None:
        self._bridge = kind
        stamp = self._state.stamp_s if self._state is not None else 0.0
        trajectory = self.controller.fault(reason, stamp)
        if trajectory is not None:
            self._send(trajectory)
            self.get_logger().error(f"{reason}: damping until /qddleg/enable true")
            self._log_transitions(None)

    # --- services -----------------------------------------------------------------------

    def _fresh(self) -> bool:
        return self._state is not None and monotonic_s() - self._state_mono_s <= self._timeout_s

    def _on_jump(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            if not self._fresh():
                response.success, response.message = False, "no fresh joint states"
            else:
                response.success, response.message = self.controller.request_jump()
        if response.success:
            self.get_logger().info(f"jump accepted: {response.message}")
        else:
            self.get_logger().warning(f"jump refused: {response.message}")
        return response

    def _on_hop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            if not self._fresh():
                response.success, response.message = False, "no fresh joint states"
            else:
                response.success, response.message = self.controller.request_hop()
        if response.success:
            self.get_logger().info(f"hop accepted: {response.message}")
        else:
            self.get_logger().warning(f"hop refused: {response.message}")
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            response.success, response.message = True, self.controller.stop()
        self.get_logger().info("stop: damping")
        return response

    def _on_enable(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        with self._lock:
            if request.data and not self._fresh():
                response.success, response.message = False, "no fresh joint states"
            else:
                response.success, response.message = self.controller.enable(bool(request.data))
        self.get_logger().info(f"enable {request.data}: {response.message}")
        return response

    def _on_parameters_set(self, parameters: Sequence[Any]) -> None:
        changed = {p.name for p in parameters}
        for spec in self._specs:
            self.values[spec.name] = self.get_parameter(spec.name).value
        if changed & set(CONFIG_FIELDS):
            config = controller_config(self.values)
            with self._lock:
                self.controller.reconfigure(config)
        self._timeout_s = float(self.values["state_timeout_s"])
        self._use_wrench = bool(self.values["use_wrench"])

    # --- status -------------------------------------------------------------------------

    def status(self) -> dict[str, Any]:
        """The controller state as published on /qddleg/controller_state."""
        controller = self.controller
        plan = controller.plan
        push = controller.push_start_s
        return {
            "phase": controller.phase.value,
            "reason": controller.last_reason,
            "stamp": controller.transitions[-1].stamp_s if controller.transitions else 0.0,
            "plan_loaded": plan is not None,
            "plan_h_max": plan.h_max_m if plan is not None else None,
            "plan_model": (plan.model or None) if plan is not None else None,
            "jumps": controller.counters.jumps,
            "standing": controller.is_standing(),
            "last_refusal": controller.counters.last_refusal,
            "plan_refusal": controller.plan_refusal,
            "command_mode": controller.config.command_mode,
            "push_start": push if math.isfinite(push) else None,
            "bridge": self._bridge,
            "hops": controller.hops,
            "hop_apex_last": controller.hop_apexes[-1][1] if controller.hop_apexes else None,
            "hop_strategy": controller.config.hop_strategy,
            # readers matched to the drive commands (the bridge, a recorder, ...): a tool that
            # records waits for its recorder here before it asks for a jump (a reader that
            # matches late misses the jump's one trajectory: it is volatile)
            "command_readers": self._trajectory_pub.get_subscription_count(),
        }

    def _log_transitions(self, result: StepResult | None) -> None:
        transitions = (
            result.transitions if result is not None else self.controller.transitions[-1:]
        )
        for transition in transitions:
            self.get_logger().info(
                f"phase {transition.previous.value} -> {transition.phase.value} at "
                f"t={transition.stamp_s:.4f} s: {transition.reason}"
            )
        self._publish_controller_state()

    def _publish_controller_state(self) -> None:
        with self._lock:
            status = self.status()
        self._state_pub.publish(String(data=json.dumps(status)))

    def loop_statistics(self) -> dict[str, float]:
        """Percentiles (ms) of the wall time between joint states and of the step's compute."""
        stats: dict[str, float] = {}
        with self._lock:
            series = (("state_gap", list(self._state_gaps_s)), ("step", list(self._step_s)))
        for label, values in series:
            if values:
                array = np.asarray(values) * 1e3
                stats[f"{label}_p50_ms"] = float(np.percentile(array, 50))
                stats[f"{label}_p99_ms"] = float(np.percentile(array, 99))
                stats[f"{label}_max_ms"] = float(np.max(array))
        return stats

    def _publish_diagnostics(self) -> None:
        stats = self.loop_statistics()
        with self._lock:
            counters = self.controller.counters
            phase = self.controller.phase
            level = HealthStatus.OK
            if phase == Phase.DAMPING or self.rejected_states or counters.refused_plans:
                level = HealthStatus.WARN
            if self._bridge in ("lost", "restarted"):
                level = HealthStatus.ERROR
            values = [
                ("phase", phase.value),
                ("reason", self.controller.last_reason),
                ("bridge", self._bridge),
                ("plan_loaded", str(self.controller.plan is not None)),
                ("plan_model", self.controller.plan.model if self.controller.plan else ""),
                ("steps", str(counters.steps)),
                ("trajectories_published", str(self.published_trajectories)),
                ("efforts_published", str(self.published_efforts)),
                ("heartbeats", str(self.heartbeats)),
                ("clipped_steps", str(counters.clipped_steps)),
                ("jumps", str(counters.jumps)),
                ("refused_jumps", str(counters.refused_jumps)),
                ("refused_enables", str(counters.refused_enables)),
                ("refused_plans", str(counters.refused_plans + self.rejected_plans)),
                ("rejected_states", str(self.rejected_states)),
                ("rejected_wrenches", str(self.rejected_wrenches)),
                ("rejected_plan_infos", str(self.rejected_plan_infos)),
                ("faults", str(counters.faults)),
                ("self_stalls", str(self.self_stalls)),
                ("last_refusal", counters.last_refusal),
                ("executor", self.executor_kind),
                ("monotonic_s", f"{monotonic_s():.6f}"),
            ]
            stamp = self._state.stamp_s if self._state is not None else 0.0
        values += [(key, f"{value:.4f}") for key, value in stats.items()]
        status = HealthStatus(f"qddleg {NODE_NAME}", level, f"phase {phase.value}", tuple(values))
        self._diag_pub.publish(diagnostics_to_msg([status], stamp))


def main(args: Sequence[str] | None = None) -> int:
    """Start the controller with the executor its ``executor`` parameter names."""
    holder: dict[str, ControllerNode] = {}

    def factory() -> ControllerNode:
        holder["node"] = ControllerNode()
        return holder["node"]

    def executor() -> Any:
        node = holder["node"]
        if node.executor_kind == "events":
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor()

    return run_node(factory, args, executor_factory=executor, spin_timeout_s=0.1)


if __name__ == "__main__":
    raise SystemExit(main())
