"""The controller node's refusals and safety behaviour, driven by a probe that plays the bridge.

The probe publishes joint states and wrenches of a leg standing still at the stand pose
(stamped with a steadily advancing clock), plans on /qddleg/jump_plan, records the
trajectories and heartbeats the controller sends and calls the services. The controller runs
as its own process.
"""

from __future__ import annotations

import json
import math
import signal
import time

import numpy as np
import pytest

from qddleg_core.kinematics import inverse_kinematics
from qddleg_core.leg import config_path, load_leg_description
from qddleg_core.plan import JumpPlan

pytestmark = pytest.mark.ros

LEG = config_path("leg_knee_extensor.yaml")


@pytest.fixture(scope="module")
def plan() -> JumpPlan:
    optimisation = pytest.importorskip("qddleg_core.optimisation.knee_extensor")
    result = optimisation.KneeExtensorOptimiser(optimisation.KneeExtensorConfig()).solve(9.7, 37.0)
    assert result.success
    return result


class Probe:
    """Plays the bridge (joint states, wrench) and the optimiser (plans); calls the services."""

    def __init__(self, node, period_s: float = 0.002, auto: bool = True) -> None:
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Header, String
        from trajectory_msgs.msg import JointTrajectory

        from qddleg_msgs_py import names, qos

        self.node = node
        self.names = names
        self.executor = SingleThreadedExecutor(context=node.context)
        self.executor.add_node(node)
        self.leg = load_leg_description(LEG)
        self.q = list(inverse_kinematics(0.0, -self.leg.stand_height_m, 0.12, 0.12))
        self.rail_m = self.leg.stand_height_m
        self.force_z_n = self.leg.total_mass_kg * 9.81
        self.state_pub = node.create_publisher(JointState, names.JOINT_STATES_TOPIC, qos.STATE_QOS)
        self.wrench_pub = node.create_publisher(WrenchStamped, names.WRENCH_TOPIC, qos.STATE_QOS)
        self.plan_pub = node.create_publisher(JointTrajectory, names.JUMP_PLAN_TOPIC, qos.PLAN_QOS)
        self.info_pub = None
        self.qos = qos
        self.controller: list[dict] = []
        self.trajectories: list[tuple[float, object]] = []
        self.heartbeats: list[float] = []
        self.published: list[float] = []
        node.create_subscription(
            String,
            names.CONTROLLER_STATE_TOPIC,
            lambda m: self.controller.append(json.loads(m.data)),
            qos.STATUS_QOS,
        )
        node.create_subscription(
            JointTrajectory, names.JOINT_TRAJECTORY_TOPIC, self._on_trajectory, qos.RECORDER_QOS
        )
        node.create_subscription(
            Header, names.CONTROLLER_HEARTBEAT_TOPIC, self._on_heartbeat, qos.RECORDER_QOS
        )
        self.publishing = True
        self.bad_state = False
        self.clock_offset_s = 0.0
        self.t0 = time.monotonic()
        if auto:
            node.create_timer(period_s, self.publish_state)

    def _on_trajectory(self, msg) -> None:
        from qddleg_msgs_py.conversions import setpoint_trajectory_from_msg

        self.trajectories.append((time.monotonic(), setpoint_trajectory_from_msg(msg)))

    def _on_heartbeat(self, msg) -> None:
        from qddleg_msgs_py.conversions import time_from_msg

        self.heartbeats.append(time_from_msg(msg.stamp))

    def stamp(self) -> float:
        return time.monotonic() - self.t0 + self.clock_offset_s

    def publish_state(self, stamp_s: float | None = None) -> None:
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState

        from qddleg_msgs_py.conversions import time_to_msg

        if not self.publishing:
            return
        stamp = self.stamp() if stamp_s is None else stamp_s
        msg = JointState()
        msg.header.stamp = time_to_msg(stamp)
        msg.name = ["rail", "hip", "knee"]
        msg.position = [self.rail_m, *self.q]
        msg.velocity = [0.0, 0.0, math.nan if self.bad_state else 0.0]
        msg.effort = [0.0, 0.0, 0.0]
        self.state_pub.publish(msg)
        wrench = WrenchStamped()
        wrench.header.stamp = msg.header.stamp
        wrench.header.frame_id = "ground"
        wrench.wrench.force.z = self.force_z_n
        self.wrench_pub.publish(wrench)
        self.published.append(stamp)

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.002)

    def spin_until(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.002)
            if predicate():
                return True
        return False

    def last(self) -> dict:
        return self.controller[-1] if self.controller else {}

    def call(self, service: str, data: bool | None = None):
        from std_srvs.srv import SetBool, Trigger

        kind = Trigger if data is None else SetBool
        client = self.node.create_client(kind, service)
        assert client.wait_for_service(timeout_sec=20.0), service
        request = kind.Request()
        if data is not None:
            request.data = data
        future = client.call_async(request)
        deadline = time.monotonic() + 10.0
        while not future.done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.002)
        self.node.destroy_client(client)
        return future.result()

    def publish_plan(self, plan: JumpPlan) -> None:
        from qddleg_msgs_py.conversions import jump_plan_to_msg

        self.plan_pub.publish(jump_plan_to_msg(plan))

    def publish_described(self, plan: JumpPlan, stamp_s: float, parts=("info", "plan")) -> None:
        """The plan and its info as the optimiser publishes them (``parts``: which, in order)."""
        from std_msgs.msg import String

        from qddleg_msgs_py.conversions import jump_plan_to_msgs

        if self.info_pub is None:
            self.info_pub = self.node.create_publisher(
                String, self.names.JUMP_PLAN_INFO_TOPIC, self.qos.PLAN_INFO_QOS
            )
            self.spin_until(lambda: self.info_pub.get_subscription_count() >= 1, 10.0)
        plan_msg, info_msg = jump_plan_to_msgs(plan, stamp_s)
        for part in parts:
            if part == "plan":
                self.plan_pub.publish(plan_msg)
            elif part == "info":
                self.info_pub.publish(info_msg)
            else:
                self.info_pub.publish(String(data=part))  # a raw (malformed) info


def _scaled(plan: JumpPlan, factor: float) -> JumpPlan:
    values = {name: getattr(plan, name) for name in plan.__dataclass_fields__}
    values["knee_torque_nm"] = plan.knee_torque_nm * factor
    return JumpPlan(**values)


def _controller(start_node, *extra: str):
    return start_node(
        "controller",
        "--ros-args",
        "--params-file",
        str(config_path("controller.yaml")),
        "-p",
        f"leg_description:={LEG}",
        *extra,
    )


def test_refusals_heartbeats_and_a_lost_or_restarted_bridge(start_node, ros_node, plan):
    controller = _controller(start_node, "-p", "state_timeout_s:=0.25")
    probe = Probe(ros_node)
    assert probe.spin_until(lambda: probe.last().get("phase") == "idle", 20.0), (
        controller.output()
    )
    # enabling sent the move to the stand pose: a trajectory with the stance gains
    assert probe.spin_until(lambda: bool(probe.trajectories), 5.0)
    _, move = probe.trajectories[0]
    np.testing.assert_allclose(move.kp_nm_per_rad, 30.0)
    np.testing.assert_allclose(move.position_rad[-1], probe.q, atol=1e-3)
    # realtime: heartbeats at about 50 Hz, stamped with the states it processed
    probe.heartbeats.clear()
    probe.spin(1.0)
    assert 30 <= len(probe.heartbeats) <= 70
    assert max(probe.heartbeats) <= probe.published[-1] + 1e-9
    assert probe.spin_until(lambda: probe.last().get("standing"), 10.0)

    reply = probe.call(probe.names.JUMP_SERVICE)
    assert not reply.success and "no plan" in reply.message
    probe.publish_plan(_scaled(plan, 1.05))
    assert probe.spin_until(lambda: "envelope" in probe.last().get("plan_refusal", ""), 10.0)
    assert not probe.last()["plan_loaded"]
    probe.publish_plan(plan)
    assert probe.spin_until(lambda: probe.last().get("plan_loaded"), 10.0)
    assert probe.last()["plan_refusal"] == ""

    # bad states are rejected and counted, the node keeps running
    probe.bad_state = True
    probe.spin(0.3)
    probe.bad_state = False
    assert controller.alive()
    assert "joint state rejected" in controller.output()

    # --- the bridge falls silent: damping (sent to whatever bridge listens), latched -------
    probe.publishing = False
    assert probe.spin_until(lambda: probe.last().get("phase") == "damping", 5.0), (
        controller.output()
    )
    assert probe.last()["bridge"] == "lost"
    _, damping = probe.trajectories[-1]
    np.testing.assert_allclose(damping.kp_nm_per_rad, 0.0)
    np.testing.assert_allclose(damping.kd_nm_s_per_rad[0], [0.05, 0.05])
    # status keeps coming without states (the timers run on the steady clock)
    count = len(probe.controller)
    probe.spin(0.5)
    assert len(probe.controller) >= count + 3
    probe.publishing = True
    probe.spin(0.8)
    assert probe.last()["phase"] == "damping", "a lost bridge needs a fresh enable"
    reply = probe.call(probe.names.JUMP_SERVICE)
    assert not reply.success and "damping" in reply.message
    assert probe.call(probe.names.ENABLE_SERVICE, True).success
    assert probe.spin_until(lambda: probe.last().get("phase") == "idle", 5.0)

    # --- the bridge restarts: its clock starts again from 0 -> damping, latched -----------
    probe.clock_offset_s = -(time.monotonic() - probe.t0)
    assert probe.spin_until(lambda: probe.last().get("phase") == "damping", 5.0)
    assert "bridge restarted" in probe.last()["reason"]
    # states flow again (bridge ok) but the fault stays latched
    assert probe.spin_until(lambda: probe.last().get("bridge") == "ok", 5.0)
    probe.spin(0.5)
    assert probe.last()["phase"] == "damping"
    assert probe.call(probe.names.ENABLE_SERVICE, True).success
    assert probe.spin_until(lambda: probe.last().get("phase") == "idle", 5.0)

    # --- in the air (rail high above the ground, no ground force): enable refused ---------
    assert probe.call(probe.names.STOP_SERVICE).success
    probe.rail_m = probe.leg.stand_height_m + 0.3
    probe.force_z_n = 0.0
    probe.spin(0.3)
    reply = probe.call(probe.names.ENABLE_SERVICE, True)
    assert not reply.success and "off the ground" in reply.message
    assert probe.last()["phase"] == "damping"
    probe.rail_m = probe.leg.stand_height_m
    probe.force_z_n = probe.leg.total_mass_kg * 9.81
    probe.spin(0.3)
    assert probe.call(probe.names.ENABLE_SERVICE, True).success
    assert controller.alive()
    assert "Traceback" not in controller.output()


def test_the_controller_takes_the_model_and_predicted_apex_from_the_plan_info(
    start_node, ros_node
):
    """A detailed-leg plan of this leg (its apex is not the hip's h_to + v_to^2/2g): taken
    with its info in either order, and a malformed info is refused without harm."""
    from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser
    from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig
    from qddleg_ros.optimiser_node import describe_plan

    config = KneeExtensorConfig()
    optimiser = DetailedLegOptimiser(load_leg_description(LEG), config)
    plan = describe_plan(optimiser.solve(), "detailed_leg", optimiser, config)
    assert plan.success and plan.h_max_m < plan.take_off_apex_m - 0.01
    controller = _controller(start_node)
    probe = Probe(ros_node)
    assert probe.spin_until(lambda: probe.last().get("phase") == "idle", 20.0), (
        controller.output()
    )
    # the plan before its info: taken at once, undescribed (today's apex), then described
    probe.publish_described(plan, 10.0, parts=("plan",))
    assert probe.spin_until(lambda: probe.last().get("plan_loaded"), 10.0), controller.output()
    assert probe.last()["plan_model"] is None
    assert probe.last()["plan_h_max"] == pytest.approx(plan.take_off_apex_m, rel=1e-9)
    probe.publish_described(plan, 10.0, parts=("info",))
    assert probe.spin_until(lambda: probe.last().get("plan_model") == "detailed_leg", 10.0), (
        controller.output()
    )
    assert probe.last()["plan_h_max"] == plan.h_max_m
    # malformed infos: refused, logged, nothing changes
    probe.publish_described(plan, 10.0, parts=("{not json", '{"schema": "x"}'))
    assert probe.spin_until(lambda: "plan info rejected" in controller.output(), 10.0)
    # the optimiser's order for a new plan: info, then plan (described on arrival, or at
    # once after it if DDS delivered the plan first)
    probe.publish_described(plan, 20.0)
    assert probe.spin_until(lambda: controller.output().count("model detailed_leg") >= 2,
                            10.0), controller.output()
    assert probe.last()["plan_model"] == "detailed_leg"
    assert probe.last()["plan_h_max"] == plan.h_max_m and probe.last()["plan_refusal"] == ""
    assert controller.alive() and "Traceback" not in controller.output()


def test_lockstep_answers_each_state_exactly_once(start_node, ros_node):
    controller = _controller(start_node, "-p", "timing:=lockstep")
    probe = Probe(ros_node, auto=False)
    probe.spin_until(lambda: probe.state_pub.get_subscription_count() > 0, 20.0)
    answers_before = 0
    stamp = 0.0
    for k in range(60):
        stamp = k * 1e-3
        probe.publish_state(stamp)
        assert probe.spin_until(
            lambda before=answers_before: len(probe.heartbeats) + len(probe.trajectories)
            > before,
            10.0,
        ), controller.output()
        probe.spin(0.01)  # a second answer to the same state would show up here
        answers = len(probe.heartbeats) + len(probe.trajectories)
        assert answers == answers_before + 1, (k, probe.heartbeats[-3:])
        answers_before = answers
    assert probe.heartbeats and probe.heartbeats[-1] == pytest.approx(stamp)
    assert probe.trajectories, "enabling answered with the move to the stand pose"
    assert controller.alive()


def test_the_controller_state_counts_the_readers_of_its_drive_commands(start_node, ros_node):
    """``command_readers`` is the number of readers the drive-command publisher has matched:
    the probe's, then one more when a second reader (a recorder) joins (qddleg jump waits for
    its set's readers before it asks for a jump)."""
    from trajectory_msgs.msg import JointTrajectory

    from qddleg_msgs_py import names, qos

    controller = _controller(start_node)
    probe = Probe(ros_node, auto=False)
    assert probe.spin_until(lambda: bool(probe.controller)
                            and probe.controller[-1].get("command_readers") == 1, 20.0), (
        probe.controller[-1:], controller.output())
    second = ros_node.create_subscription(JointTrajectory, names.JOINT_TRAJECTORY_TOPIC,
                                          lambda msg: None, qos.RECORDER_QOS)
    assert probe.spin_until(lambda: probe.controller[-1].get("command_readers") == 2, 20.0), (
        probe.controller[-1:])
    ros_node.destroy_subscription(second)
    assert probe.spin_until(lambda: probe.controller[-1].get("command_readers") == 1, 20.0), (
        probe.controller[-1:])
    assert controller.alive()


def test_bad_parameters_are_refused(start_node, ros_node):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    controller = start_node("controller", "--ros-args", "-p", f"leg_description:={LEG}")
    client = ros_node.create_client(SetParameters, "/controller/set_parameters")
    assert client.wait_for_service(timeout_sec=20.0)

    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=ros_node.context)
    executor.add_node(ros_node)

    def set_param(name, value) -> bool:
        if isinstance(value, str):
            pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        elif isinstance(value, float):
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        else:
            pv = ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value
            )
        future = client.call_async(
            SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
        )
        deadline = time.monotonic() + 10
        while not future.done() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        return future.result().results[0].successful

    assert not set_param("command_mode", "torque")
    assert not set_param("kp", [1.0, 2.0, 3.0])
    assert not set_param("kd", [-1.0, 0.5])
    assert not set_param("contact_off_n", 5.0)  # above contact_on_n: no hysteresis
    assert set_param("kp", [20.0, 25.0])
    assert controller.alive()
    broken = start_node(
        "controller",
        "--ros-args",
        "-p",
        "leg_description:=/nonexistent/leg.yaml",
        "-r",
        "__node:=controller_broken",
    )
    deadline = time.monotonic() + 20
    while broken.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not broken.alive()
    assert "cannot start" in broken.output() and "cannot read" in broken.output()
    assert controller.alive()


@pytest.mark.parametrize("stop_signal", ["SIGTERM", "SIGINT"])
def test_the_controller_stops_cleanly(start_node, ros_node, stop_signal):
    controller = _controller(start_node)
    probe = Probe(ros_node)
    assert probe.spin_until(lambda: probe.last().get("phase") == "idle", 20.0)
    code = controller.stop(getattr(signal, stop_signal))
    output = controller.log_path.read_text(errors="replace")
    assert code == 0, output
    assert "Traceback" not in output
