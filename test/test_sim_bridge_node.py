"""The sim bridge driven over ROS from another process (started as ``qddleg sim-bridge``).

The probe plays the controller's part with hand-built trajectory_msgs/JointTrajectory messages
(as a third-party client would write them: gains in ``<joint>/kp`` / ``<joint>/kd`` channels)
and std_msgs/Header heartbeats.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("pybullet")

from builtin_interfaces.msg import Duration  # noqa: E402
from conftest import spin_until  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint  # noqa: E402

from qddleg_core.kinematics import inverse_kinematics  # noqa: E402
from qddleg_core.leg import config_path, load_leg_description  # noqa: E402
from qddleg_msgs_py import names, qos  # noqa: E402
from qddleg_msgs_py.conversions import (  # noqa: E402
    diagnostics_from_msg,
    time_from_msg,
    time_to_msg,
)

pytestmark = pytest.mark.ros
LEG = load_leg_description(config_path("leg.yaml"))
GAINS = ["hip", "knee", "hip/kp", "knee/kp", "hip/kd", "knee/kd"]


def point(t_s: float, positions=(), velocities=(), effort=()) -> JointTrajectoryPoint:
    p = JointTrajectoryPoint()
    p.positions = [float(v) for v in positions]
    p.velocities = [float(v) for v in velocities]
    p.effort = [float(v) for v in effort]
    seconds = math.floor(t_s)
    p.time_from_start = Duration(sec=int(seconds), nanosec=int(round((t_s - seconds) * 1e9)))
    return p


def hold(q, kp, kd, start_s: float = 0.0) -> JointTrajectory:
    """A one-point hold of ``q`` with gains (kp, kd per joint), stamped ``start_s``."""
    msg = JointTrajectory()
    msg.header.stamp = time_to_msg(start_s)
    msg.joint_names = list(GAINS)
    msg.points = [point(0.0, [*q, *kp, *kd], [0.0] * 6, [0.0] * 6)]
    return msg


def efforts(times_s, hip_nm, knee_nm, start_s: float = 0.0) -> JointTrajectory:
    """An effort-only trajectory (no gain channels: kp = kd = 0)."""
    msg = JointTrajectory()
    msg.header.stamp = time_to_msg(start_s)
    msg.joint_names = ["hip", "knee"]
    msg.points = [point(t, effort=(h, k)) for t, h, k in zip(times_s, hip_nm, knee_nm)]
    return msg


class Probe:
    """Subscribes to the bridge's outputs; publishes trajectories and heartbeats."""

    def __init__(self, node) -> None:
        self.node = node
        self.states: list[JointState] = []
        self.wrenches: list[WrenchStamped] = []
        self.clocks: list[Clock] = []
        self.diagnostics: list[DiagnosticArray] = []
        node.create_subscription(JointState, names.JOINT_STATES_TOPIC, self.states.append,
                                 qos.STATE_QOS)
        node.create_subscription(WrenchStamped, names.WRENCH_TOPIC, self.wrenches.append,
                                 qos.STATE_QOS)
        node.create_subscription(Clock, names.CLOCK_TOPIC, self.clocks.append, qos.STATE_QOS)
        node.create_subscription(DiagnosticArray, names.DIAGNOSTICS_TOPIC,
                                 self.diagnostics.append, qos.STATUS_QOS)
        self.trajectories = node.create_publisher(
            JointTrajectory, names.JOINT_TRAJECTORY_TOPIC, qos.COMMAND_QOS)
        self.heartbeats = node.create_publisher(
            Header, names.CONTROLLER_HEARTBEAT_TOPIC, qos.COMMAND_QOS)

    def wait_for_bridge(self, timeout_s: float = 30.0) -> None:
        assert spin_until(
            self.node,
            lambda: self.trajectories.get_subscription_count() > 0
            and self.heartbeats.get_subscription_count() > 0,
            timeout_s,
        ), "the bridge never subscribed to the command topics"

    def heartbeat(self, stamp_s: float = 0.0) -> None:
        self.heartbeats.publish(Header(stamp=time_to_msg(stamp_s)))

    def keep_alive_until(self, predicate, timeout_s: float) -> bool:
        """Send heartbeats (a live controller) until ``predicate`` holds or time runs out."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.keep_alive(0.02)
        return bool(predicate())

    def phase(self) -> str | None:
        """The command phase of the newest diagnostics (None before the first)."""
        status = self.status()
        return None if status is None else status["phase"]

    def keep_alive(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.heartbeat()
            self.spin_for(0.02)

    def spin_for(self, seconds: float) -> None:
        spin_until(self.node, lambda: False, seconds)

    def status(self, suffix: str = ": commands") -> dict[str, str] | None:
        for msg in reversed(self.diagnostics):
            for status in diagnostics_from_msg(msg):
                if status.name.endswith(suffix):
                    return dict(status.values)
        return None


def bridge_args(*extra: str) -> list[str]:
    return ["--ros-args", "--params-file", str(config_path("sim_bridge.yaml")),
            "-p", f"leg_description:={config_path('leg.yaml')}",
            "-p", "diagnostics_rate_hz:=20.0", *extra]


def set_double_parameter(node, node_name: str, name: str, value: float) -> bool:
    """Set one double parameter of another node through its set_parameters service."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = node.create_client(SetParameters, f"{node_name}/set_parameters")
    assert client.wait_for_service(timeout_sec=20.0)
    request = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)))])
    future = client.call_async(request)
    assert spin_until(node, future.done, 10.0)
    return bool(future.result().results[0].successful)


def call(node, service: str) -> Trigger.Response:
    client = node.create_client(Trigger, service)
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert spin_until(node, future.done, 5.0)
    return future.result()


def test_bridge_holds_with_the_gains_it_is_sent_rejects_bad_trajectories_and_times_out(
    start_node, ros_node
):
    bridge = start_node("sim-bridge", *bridge_args(
        "-p", "command_timeout_s:=1.0", "-p", "damping_duration_s:=0.5",
        "-p", "damping_kd:=0.2", "-p", "diagnostics_rate_hz:=20.0"))
    probe = Probe(ros_node)
    probe.wait_for_bridge()
    assert spin_until(ros_node, lambda: len(probe.states) > 10, 10.0), bridge.output()
    assert list(probe.states[-1].name) == ["rail", "hip", "knee"]
    assert spin_until(ros_node, lambda: bool(probe.wrenches), 10.0)
    assert probe.wrenches[-1].header.frame_id == "ground"
    assert not probe.clocks, "no /clock in realtime"

    # --- a hold of a deeper crouch, with the gains in the message: the leg goes there ------
    target_height = LEG.stand_height_m - 0.03
    target = inverse_kinematics(0.0, -target_height, LEG.thigh.length_m, LEG.shank.length_m)
    ff = LEG.standing_torque_nm(*target)
    msg = hold(target, (30.0, 30.0), (0.5, 0.5))
    for p in msg.points:
        p.effort = [float(ff[0]), float(ff[1]), 0.0, 0.0, 0.0, 0.0]
    probe.trajectories.publish(msg)

    def settled() -> bool:
        recent = probe.states[-50:]
        return len(recent) == 50 and all(max(map(abs, m.velocity)) < 0.02 for m in recent)

    started = time.monotonic()
    probe.states.clear()
    while time.monotonic() < started + 8.0 and not (time.monotonic() > started + 1.0
                                                    and settled()):
        probe.keep_alive(0.05)
    assert settled(), "the leg did not settle at the commanded pose"
    state = probe.states[-1]
    assert state.position[1:] == pytest.approx(target, abs=0.05)
    assert state.position[0] == pytest.approx(target_height, abs=0.01)
    # effort reports the applied torque: the law with the message's gains (the bridge has none)
    expected = ff + 30.0 * (np.array(target) - np.array(state.position[1:])) - 0.5 * np.array(
        state.velocity[1:])
    assert np.array(state.effort[1:]) == pytest.approx(expected, abs=0.05)
    settled_stamp = time_from_msg(state.header.stamp)

    def fresh_wrenches() -> list:
        return [m for m in probe.wrenches if time_from_msg(m.header.stamp) >= settled_stamp]

    deadline = time.monotonic() + 5.0
    while len(fresh_wrenches()) < 20 and time.monotonic() < deadline:
        probe.keep_alive(0.05)
    recent = [msg.wrench for msg in fresh_wrenches()[:20]]
    weight = LEG.total_mass_kg * 9.81
    forces = [round(w.force.z, 3) for w in recent]
    # a CI run once saw 55 % of the weight here: the test process, starved for longer than the
    # command timeout (then 0.3 s), had sent no heartbeat and the bridge damped. 1 s now, and
    # the status says so if it happens again.
    assert probe.status()["stale"] == "0", probe.status()
    assert float(np.mean(forces)) == pytest.approx(weight, rel=0.02), (forces, probe.status())
    # heartbeats while waiting: silent for command_timeout_s, the bridge would damp
    assert probe.keep_alive_until(lambda: probe.phase() == "active", 5.0), probe.status()

    # --- bad trajectories: rejected, counted, never applied, node keeps running ----------
    before = int(probe.status()["rejected"])
    bad = []
    nan = hold(target, (30.0, 30.0), (0.5, 0.5))
    nan.points[0].positions[0] = math.nan
    bad.append(nan)
    unknown = hold(target, (30.0, 30.0), (0.5, 0.5))
    unknown.joint_names[0] = "ankle"
    bad.append(unknown)
    ragged = hold(target, (30.0, 30.0), (0.5, 0.5))
    ragged.points[0].velocities = [0.0]
    bad.append(ragged)
    no_positions = hold(target, (30.0, 30.0), (0.5, 0.5))
    no_positions.points[0].positions = []
    bad.append(no_positions)
    too_stiff = hold(target, (3000.0, 30.0), (0.5, 0.5))
    bad.append(too_stiff)
    backwards = efforts([0.2, 0.1], [0.0, 0.0], [0.0, 0.0])
    bad.append(backwards)
    for msg in bad:
        probe.trajectories.publish(msg)
    assert probe.keep_alive_until(
        lambda: int(probe.status()["rejected"]) >= before + len(bad), 10.0
    ), probe.status()
    assert "time_from_start must increase" in probe.status()["last_rejection"]
    assert probe.status()["phase"] == "active"
    assert bridge.alive()

    # --- the controller falls silent: damping, then zero torque (monotonic clock) --------
    probe.states.clear()
    assert spin_until(ros_node, lambda: probe.status()["phase"] == "damping", 10.0)
    assert spin_until(ros_node, lambda: probe.status()["phase"] == "zero", 10.0)
    assert int(probe.status()["stale"]) >= 1
    assert spin_until(ros_node, lambda: list(probe.states[-1].effort) == [0.0] * 3, 10.0)
    damped = [m for m in probe.states
              if np.allclose(m.effort[1:], -0.2 * np.array(m.velocity[1:]), atol=0.01)
              and np.any(np.abs(m.velocity[1:]) > 0.05)]
    assert damped, "no state showed the damping law tau = -damping_kd qd"
    # a heartbeat alone does not leave zero torque; a new trajectory does
    probe.keep_alive(0.3)
    assert probe.status()["phase"] == "zero"
    probe.trajectories.publish(hold(target, (30.0, 30.0), (0.5, 0.5)))
    assert spin_until(ros_node, lambda: probe.status()["phase"] == "active", 5.0)

    # --- reset (its pose is checked in the lockstep test, where nothing moves after it) -----
    assert call(ros_node, names.RESET_SERVICE).success
    assert spin_until(ros_node, lambda: probe.status()["phase"] == "idle", 5.0)
    assert bridge.alive()
    assert "Traceback" not in bridge.output()


def test_trajectories_run_on_the_bridge_clock_and_late_ones_start_whole(start_node, ros_node):
    """Fake backend (independent joint inertias): effort-only trajectories, so the applied
    torque in the joint states is the trajectory's own feed-forward at each stamp."""
    bridge = start_node("sim-bridge", "--ros-args", "-p", "backend:=fake",
                        "-p", "diagnostics_rate_hz:=20.0", "-p", "command_timeout_s:=5.0")
    probe = Probe(ros_node)
    probe.wait_for_bridge()
    assert spin_until(ros_node, lambda: len(probe.states) > 5, 10.0), bridge.output()
    now = time_from_msg(probe.states[-1].header.stamp)
    start = now + 0.5  # on the bridge's clock: its state stamps
    ramp = efforts([0.0, 0.2], [0.0, 0.0], [0.0, 0.2], start_s=start)
    probe.trajectories.publish(ramp)
    assert spin_until(
        ros_node,
        lambda: probe.states and time_from_msg(probe.states[-1].header.stamp) > start + 0.4,
        10.0,
    )
    samples = [(time_from_msg(m.header.stamp), m.effort[2]) for m in probe.states]
    before = [e for t, e in samples if now < t < start - 0.002]
    assert before and all(e == 0.0 for e in before)  # idle (zero torque) until its start
    during = [(t, e) for t, e in samples if start + 0.005 < t < start + 0.195]
    assert len(during) > 100
    # the state's effort was applied in the physics step before its stamp (0.25 ms at 4 kHz)
    for t, e in during:
        assert e == pytest.approx((t - 2.5e-4 - start), abs=2e-4)
    after = [e for t, e in samples if t > start + 0.21]
    assert after and all(e == pytest.approx(0.2) for e in after)  # the last point held
    assert probe.status()["late"] == "0"

    # a trajectory whose start is 0.3 s in the past: it starts on arrival, whole
    now = time_from_msg(probe.states[-1].header.stamp)
    probe.states.clear()
    late = efforts([0.0, 0.2], [0.0, 0.0], [-0.2, 0.0], start_s=now - 0.3)
    probe.trajectories.publish(late)
    assert spin_until(ros_node, lambda: probe.status()["late"] == "1", 5.0)
    assert float(probe.status()["max_late_ms"]) >= 300.0
    # past its 0.2 s from the arrival (which the bridge, not this probe, knows) and held
    assert spin_until(
        ros_node,
        lambda: probe.states and time_from_msg(probe.states[-1].header.stamp) > now + 0.5
        and probe.states[-1].effort[2] == 0.0,
        10.0,
    )
    efforts_seen = [m.effort[2] for m in probe.states if time_from_msg(m.header.stamp) > now]
    started = [e for e in efforts_seen if e != 0.2]
    # whole: from -0.2 N m (its first point) through the ramp to 0, not from 0.3 s into it
    assert min(started) == pytest.approx(-0.2, abs=0.01)
    assert efforts_seen[-1] == pytest.approx(0.0)
    assert "arrived" in bridge.output() and bridge.alive()


def test_lockstep_advances_only_when_answered_and_damps_a_lost_controller(
    start_node, ros_node
):
    # Unanswered, the bridge steps once per lockstep_timeout_s of wall time, and discovery
    # between it and this probe took 0-3 s (with 1 s, the probe saw 1-4 steps it had not
    # answered): 60 s until the controller-lost part below sets 1 s.
    bridge = start_node("sim-bridge", *bridge_args(
        "-p", "timing:=lockstep", "-p", "lockstep_timeout_s:=60.0",
        "-p", "publish_rate_hz:=1000.0", "-p", "damping_duration_s:=60.0"))
    probe = Probe(ros_node)
    probe.wait_for_bridge()
    probe.spin_for(0.3)
    # the t = 0 state may have gone out before we matched; nothing else comes unanswered
    assert all(time_from_msg(msg.header.stamp) == 0.0 for msg in probe.states)
    initial = len(probe.states)
    stand = inverse_kinematics(0.0, -LEG.stand_height_m, LEG.thigh.length_m, LEG.shank.length_m)
    probe.trajectories.publish(hold(stand, (30.0, 30.0), (0.5, 0.5)))  # zero stamp: answers
    assert spin_until(ros_node, lambda: len(probe.states) >= initial + 1, 5.0), bridge.output()
    assert time_from_msg(probe.states[-1].header.stamp) == pytest.approx(1e-3, abs=1e-9)
    for k in range(2, 51):
        stamp = time_from_msg(probe.states[-1].header.stamp)
        probe.heartbeat(stamp)
        assert spin_until(ros_node, lambda k=k: len(probe.states) >= initial + k, 5.0)
        assert time_from_msg(probe.states[-1].header.stamp) == pytest.approx(k * 1e-3, abs=1e-9)
    # a heartbeat for an older state does not advance time
    probe.heartbeat(time_from_msg(probe.states[-1].header.stamp) - 1e-3)
    probe.spin_for(0.3)
    assert len(probe.states) == initial + 50
    assert time_from_msg(probe.clocks[-1].clock) == pytest.approx(0.05, abs=1e-9)

    # reset: the start pose is published at once, at the same stamp, and time stays put
    assert call(ros_node, names.RESET_SERVICE).success
    assert spin_until(ros_node, lambda: len(probe.states) == initial + 51, 5.0)
    after = probe.states[-1]
    assert time_from_msg(after.header.stamp) == pytest.approx(0.05, abs=1e-9)
    assert after.position[0] == pytest.approx(LEG.stand_height_m, abs=1e-9)
    assert after.position[1:] == pytest.approx(stand, abs=1e-6)
    assert list(after.effort) == [0.0, 0.0, 0.0]

    # the controller answered before and now falls silent: after lockstep_timeout_s of wall
    # time it is lost -- damping at once, and time runs at the wall clock's pace
    assert set_double_parameter(ros_node, "/sim_bridge", "lockstep_timeout_s", 1.0)
    probe.trajectories.publish(hold(stand, (30.0, 30.0), (0.5, 0.5)))
    silent_since = time.monotonic()
    assert spin_until(ros_node, lambda: probe.status() is not None
                      and probe.status()["phase"] == "damping", 10.0), probe.status()
    assert time.monotonic() - silent_since < 3.0
    assert spin_until(ros_node, lambda: probe.status(": timing")["controller_lost"] == "True",
                      5.0)
    # the pace as the bridge measures it (backend over monotonic time, the last second): the
    # probe's own view lags by however many 1 kHz states it has not yet taken in (0.57 once)
    def real_time_factor() -> float | None:
        value = probe.status(": timing")["real_time_factor"]
        return None if value == "n/a" else float(value)

    assert spin_until(ros_node, lambda: real_time_factor() is not None
                      and abs(real_time_factor() - 1.0) < 0.1, 5.0), probe.status(": timing")
    assert "no answer from the controller" in bridge.output()
    # it answers again: lockstep resumes, and its new trajectory leaves the damping
    probe.trajectories.publish(hold(stand, (30.0, 30.0), (0.5, 0.5)))
    assert spin_until(ros_node, lambda: probe.status()["phase"] == "active", 5.0)
    assert spin_until(ros_node, lambda: probe.status(": timing")["controller_lost"] == "False",
                      5.0)
    assert bridge.alive()


def test_the_bridge_has_no_gains_and_validates_its_parameters(start_node, ros_node):
    bridge = start_node("sim-bridge", "--ros-args", "-p", "backend:=fake",
                        "-p", "publish_rate_hz:=200.0", "-p", "diagnostics_rate_hz:=20.0")
    probe = Probe(ros_node)
    probe.wait_for_bridge()
    assert spin_until(ros_node, lambda: bool(probe.wrenches), 10.0), bridge.output()
    assert probe.wrenches[-1].wrench.force.z == pytest.approx(
        load_leg_description().total_mass_kg * 9.81)
    from rcl_interfaces.srv import ListParameters
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(ros_node, "sim_bridge")
    assert client.wait_for_services(timeout_sec=5.0)
    listing = ros_node.create_client(ListParameters, "/sim_bridge/list_parameters")
    future = listing.call_async(ListParameters.Request())
    assert spin_until(ros_node, future.done, 5.0)
    declared = set(future.result().result.names)
    assert "command_timeout_s" in declared
    assert not {"hip_kp", "hip_kd", "knee_kp", "knee_kd", "command_mode"} & declared

    def set_parameters(*parameters: Parameter) -> list:
        future = client.set_parameters(list(parameters))
        assert spin_until(ros_node, future.done, 5.0)
        return list(future.result().results)

    assert not set_parameters(Parameter("command_timeout_s", value=-1.0))[0].successful
    assert not set_parameters(Parameter("damping_kd", value=math.inf))[0].successful
    assert set_parameters(Parameter("command_timeout_s", value=0.5))[0].successful
    assert bridge.alive()
