"""The live view: ``qddleg viz`` (a Foxglove WebSocket server), the robot description, the
layout, ``bringup --viz``.

The whole-stack test connects with a Foxglove client of its own (``test/foxglove_client.py``:
the ``websockets`` package, the protocol by hand, protobuf decoded from the advertised
descriptors) while the simulated stand jumps in lockstep, and checks every received transform
against :func:`qddleg_core.kinematics.foot_position` of the joint state of the same stamp,
decoded from the forwarded CDR bytes by rclpy.
"""

from __future__ import annotations

import json
import math
import socket
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, spin_until, wait_for
from foxglove_client import FoxgloveClient, decode_protobuf, message_layouts

from qddleg_core.kinematics import foot_position
from qddleg_core.leg import config_path, load_leg_description
from qddleg_core.live_view import PlanTracking, RateLimiter, ground_force_arrow
from qddleg_core.plan import JumpPlan
from qddleg_core.records import LegState
from qddleg_core.robot_description import frame_transforms, leg_urdf
from qddleg_msgs_py import names

LEG = load_leg_description(config_path("leg_knee_extensor.yaml"))


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


# --- independent geometry: quaternions composed by hand -----------------------------------


def rotate(q: tuple[float, float, float, float], v: np.ndarray) -> np.ndarray:
    """``v`` rotated by the unit quaternion ``q = (x, y, z, w)`` (q v q*)."""
    x, y, z, w = q
    u = np.array([x, y, z])
    return 2.0 * u.dot(v) * u + (w * w - u.dot(u)) * v + 2.0 * w * np.cross(u, v)


def compose(chain: list[dict], frames: list[str]) -> tuple[np.ndarray, tuple]:
    """Pose of ``frames[-1]`` in ``frames[0]`` from decoded foxglove.FrameTransform dicts."""
    by_child = {t["child_frame_id"]: t for t in chain}
    position = np.zeros(3)
    rotation = (0.0, 0.0, 0.0, 1.0)
    for child in frames[1:]:
        t = by_child[child]
        tr = t.get("translation") or {}
        ro = t.get("rotation") or {}
        offset = np.array([tr.get("x", 0.0), tr.get("y", 0.0), tr.get("z", 0.0)])
        local = (ro.get("x", 0.0), ro.get("y", 0.0), ro.get("z", 0.0), ro.get("w", 0.0))
        position = position + rotate(rotation, offset)
        rotation = _multiply(rotation, local)
    return position, rotation


def _multiply(a: tuple, b: tuple) -> tuple:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def test_frame_transforms_put_the_foot_where_the_kinematics_do():
    rng = np.random.default_rng(3)
    for _ in range(50):
        rail, q_hip, q_knee = rng.uniform(0, 1), rng.uniform(-3, 3), rng.uniform(0.05, 3.1)
        chain = [{"parent_frame_id": t.parent, "child_frame_id": t.child,
                  "translation": dict(zip("xyz", t.translation_m)),
                  "rotation": dict(zip("xyzw", t.rotation_xyzw))}
                 for t in frame_transforms(LEG, rail, q_hip, q_knee)]
        shank, rotation = compose(chain, ["world", "carriage", "thigh", "shank"])
        foot = shank + rotate(rotation, np.array([LEG.shank.length_m, 0.0, 0.0]))
        fx, fz = foot_position(q_hip, q_knee, LEG.thigh.length_m, LEG.shank.length_m)
        assert foot == pytest.approx([fx, 0.0, rail + fz], abs=1e-12)
        knee, _ = compose(chain, ["world", "carriage", "thigh", "shank"])
        kx, kz = foot_position(q_hip, 0.0, LEG.thigh.length_m, 0.0)
        assert knee == pytest.approx([kx, 0.0, rail + kz], abs=1e-12)
    with pytest.raises(ValueError, match="not finite"):
        frame_transforms(LEG, math.nan, 0.0, 1.0)


def test_urdf_is_the_stand_tree_with_visuals():
    root = ET.fromstring(leg_urdf(LEG))
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert {"rail", "hip", "knee"} <= set(joints)
    assert joints["rail"].get("type") == "prismatic"
    assert joints["rail"].find("axis").get("xyz") == "0 0 1"
    for name in ("hip", "knee"):
        assert joints[name].get("type") == "revolute"
        assert joints[name].find("axis").get("xyz") == "0 -1 0"
    assert float(joints["knee"].find("origin").get("xyz").split()[0]) == LEG.thigh.length_m
    links = {link.get("name"): link for link in root.findall("link")}
    for name in ("world", "carriage", "thigh", "shank"):
        assert links[name].find("visual") is not None, name


# --- live_view numerics ------------------------------------------------------------------


def test_rate_limiter_thins_by_stamp_and_restarts_when_time_goes_back():
    limiter = RateLimiter(100.0)
    passed = [k for k in range(1000) if limiter.due(k * 1e-3)]  # 1 s of 1 kHz stamps
    assert passed == list(range(0, 1000, 10))
    assert limiter.due(0.0005)  # a reset: time went back
    with pytest.raises(ValueError):
        RateLimiter(0.0)


def test_ground_force_arrow_points_along_the_force_at_the_foot():
    for force in ((0.0, 0.0, 50.0), (10.0, 0.0, 40.0), (-20.0, 3.0, 15.0), (-5.0, 0.0, 0.0)):
        arrow = ground_force_arrow(force, 0.03, 0.005)
        assert arrow is not None
        f = np.array(force)
        direction = rotate(arrow.rotation_xyzw, np.array([1.0, 0.0, 0.0]))
        assert direction == pytest.approx(f / np.linalg.norm(f), abs=1e-12)
        assert arrow.length_m == pytest.approx(0.005 * np.linalg.norm(f))
        assert arrow.origin_m == (0.03, 0.0, 0.0)
    assert ground_force_arrow((0.0, 0.0, 0.1), 0.0, 0.005) is None  # flight
    assert ground_force_arrow((0.0, 0.0, math.nan), 0.0, 0.005) is None


def _plan() -> JumpPlan:
    t = np.linspace(0.0, 0.2, 11)
    z = 0.1 + 0.5 * t**2
    return JumpPlan(time_s=t, z_m=z, z_dot_m_s=t, force_z_n=100.0 - 200 * t,
                    hip_position_rad=0 * t, hip_velocity_rad_s=0 * t, hip_torque_nm=-t,
                    knee_position_rad=0 * t + 1, knee_velocity_rad_s=0 * t,
                    knee_torque_nm=3.0 + 0 * t, h_to_m=0.12, v_to_m_s=0.2, h_max_m=0.13,
                    stance_time_s=0.2, success=True, status="ok")


def test_plan_tracking_gives_the_plan_at_the_time_since_push_off_start():
    tracking = PlanTracking()
    state = LegState(10.05, np.array([0.2, -1.0, 2.0]), np.zeros(3), np.array([0.0, -0.5, 2.5]))
    assert "plan_height_m" not in tracking.sample(state, 80.0)  # no plan yet
    tracking.set_plan(_plan())
    tracking.set_push_start(10.0)
    sample = tracking.sample(state, 80.0)
    assert sample["time_from_push_start_s"] == pytest.approx(0.05)
    # z is sampled every 20 ms: linear between the nodes at 0.04 and 0.06 s
    expected = 0.1 + 0.5 * (0.5 * 0.04**2 + 0.5 * 0.06**2)
    assert sample["plan_height_m"] == pytest.approx(expected)
    assert sample["plan_force_z_n"] == pytest.approx(90.0)
    assert sample["plan_knee_torque_nm"] == pytest.approx(3.0)
    assert sample["height_m"] == 0.2 and sample["force_z_n"] == 80.0
    assert sample["hip_torque_nm"] == -0.5 and sample["knee_torque_nm"] == 2.5
    late = LegState(10.3, state.position, state.velocity, state.effort)
    assert "plan_height_m" not in tracking.sample(late, 0.0)  # after the stance


# --- layout and bringup ---------------------------------------------------------------------


def test_shipped_layout_is_the_generated_one_and_uses_served_channels():
    from qddleg_ros.tools.viz_layout import LAYOUT_PATH, layout_json

    assert LAYOUT_PATH == REPO / "config" / "foxglove_layout.json"
    assert json.loads(LAYOUT_PATH.read_text()) == json.loads(layout_json())
    text = LAYOUT_PATH.read_text()
    layout = json.loads(text)
    assert layout["content"]["type"] == "split"
    panel_types = set()

    def walk(node: dict) -> None:
        if node.get("type") == "panel":
            panel_types.add(node["panelType"])
        for item in node.get("items", []):
            walk(item["content"])

    walk(layout["content"])
    assert {"ThreeDee", "Plot"} <= panel_types
    from qddleg_ros.viz_node import FORWARDED

    served = {"/" + name.lstrip("/") for name in [spec.topic for spec in FORWARDED] + [
        names.VIZ_TRANSFORMS_CHANNEL, names.VIZ_GROUND_FORCE_CHANNEL,
        names.VIZ_TRACKING_CHANNEL]}
    import re

    mentioned = set(re.findall(r'"(/[a-z_]+(?:/[a-z_]+)*)[."\[]', text))
    assert {"/robot_description", "/qddleg/viz/ground_force", "/qddleg/viz/tracking",
            "/qddleg/controller_state", "/qddleg/jump_metrics"} <= mentioned
    assert mentioned <= served, mentioned - served


def test_bringup_viz_adds_the_live_view_with_the_leg():
    from qddleg_ros.tools.bringup import build_parser, node_set

    specs = node_set("sim", "leg_knee_extensor.yaml", viz=True)
    viz = [s for s in specs if s.subcommand == "viz"]
    assert len(viz) == 1
    assert viz[0].params_file == REPO / "config" / "viz.yaml"
    assert viz[0].overrides["leg_description"] == str(config_path("leg_knee_extensor.yaml"))
    assert "viz" not in [s.subcommand for s in node_set("sim")]
    assert build_parser().parse_args(["sim", "--viz"]).viz


# --- the nodes ------------------------------------------------------------------------------


BRIDGES = {
    "sim-bridge": (("-p", "backend:=fake", "-p", "leg_description:=leg_knee_extensor.yaml"),
                   "sim_bridge: backend fake", "leg_knee_extensor.yaml"),
    # simulated MIT drives on the virtual bus, no F/T sensor (test_hardware_bridge.py)
    "hardware-bridge": (("--params-file", "config/hardware_bridge_sim.yaml",
                         "-p", "netft_enabled:=false"),
                        "hardware_bridge: backend hardware", "leg.yaml"),
}


@pytest.mark.parametrize("bridge_name", sorted(BRIDGES))
def test_bridge_latches_the_urdf_on_robot_description(start_node, ros_node, bridge_name):
    from std_msgs.msg import String

    from qddleg_msgs_py import qos

    args, started, leg_file = BRIDGES[bridge_name]
    bridge = start_node(bridge_name, "--ros-args", *args)
    assert wait_for(lambda: started in bridge.output(), 30.0), bridge.output()
    time.sleep(0.5)  # published well before this subscriber exists: latched
    received: list[str] = []
    ros_node.create_subscription(String, names.ROBOT_DESCRIPTION_TOPIC,
                                 lambda msg: received.append(msg.data), qos.ROBOT_DESCRIPTION_QOS)
    assert spin_until(ros_node, lambda: bool(received), 20.0), bridge.output()
    assert ros_node.resolve_topic_name(names.ROBOT_DESCRIPTION_TOPIC) == "/robot_description"
    root = ET.fromstring(received[0])
    joints = {j.get("name"): j.get("type") for j in root.findall("joint")}
    assert joints["rail"] == "prismatic" and joints["hip"] == joints["knee"] == "revolute"
    # the model of the leg the bridge runs
    assert received[0] == leg_urdf(load_leg_description(config_path(leg_file)))
    assert bridge.alive()


def _probe_publishers(node):
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory

    from qddleg_msgs_py import qos

    return {
        "state": node.create_publisher(JointState, names.JOINT_STATES_TOPIC, qos.STATE_QOS),
        "wrench": node.create_publisher(WrenchStamped, names.WRENCH_TOPIC, qos.STATE_QOS),
        "controller": node.create_publisher(String, names.CONTROLLER_STATE_TOPIC,
                                            qos.STATUS_QOS),
        "plan": node.create_publisher(JointTrajectory, names.JUMP_PLAN_TOPIC, qos.PLAN_QOS),
        "description": node.create_publisher(String, names.ROBOT_DESCRIPTION_TOPIC,
                                             qos.ROBOT_DESCRIPTION_QOS),
    }


def test_viz_survives_bad_messages_and_serves_latched_ones_to_late_clients(
        start_node, ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from std_msgs.msg import String
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from qddleg_msgs_py import qos
    from qddleg_msgs_py.conversions import diagnostics_from_msg, leg_state_to_msg

    port = free_port()
    viz = start_node("viz", "--ros-args", "-p", f"port:={port}",
                     "-p", "leg_description:=leg_knee_extensor.yaml")
    pubs = _probe_publishers(ros_node)
    pubs["description"].publish(String(data="<robot name='probe'/>"))
    diagnostics: list = []
    ros_node.create_subscription(DiagnosticArray, names.DIAGNOSTICS_TOPIC, diagnostics.append,
                                 qos.STATUS_QOS)
    topics = ["/tf", "/joint_states", "/robot_description", "/qddleg/viz/ground_force"]
    with FoxgloveClient(port, topics) as client:
        assert wait_for(client.subscribed.is_set, 30.0), (client.error, viz.output())
        assert client.received.protocol == "foxglove.sdk.v1"
        # the latched description, published before the client came, is handed to it
        assert spin_until(ros_node, lambda: client.count("/robot_description") >= 1, 20.0), \
            viz.output()
        # the viz subscribes to /joint_states once a client watches /tf: wait for the match
        assert spin_until(ros_node, lambda: ros_node.count_subscribers(
            names.JOINT_STATES_TOPIC) >= 1, 20.0), viz.output()
        short_plan = JointTrajectory(joint_names=["rail", "hip", "knee"],
                                     points=[JointTrajectoryPoint(positions=[0.1, 0.0, 1.0])])
        for k in range(3):
            # stamps 0.1 s apart: each is due for sending (the view reads only those)
            bad_state = leg_state_to_msg(LegState(1.0 + 0.2 * k, np.zeros(3), np.zeros(3),
                                                  np.zeros(3)))
            bad_state.name = ["rail", "hip"]  # a joint missing
            nan_state = leg_state_to_msg(LegState(1.1 + 0.2 * k, np.array([0.1, math.nan, 1.0]),
                                                  np.zeros(3), np.zeros(3)))
            nan_wrench = WrenchStamped()
            nan_wrench.header.stamp.sec = k + 1
            nan_wrench.wrench.force.z = math.nan
            pubs["state"].publish(bad_state)
            pubs["state"].publish(nan_state)
            pubs["state"].publish(b"\x00\x01\x00\x00\xff\xff\xff\x7f")  # not a JointState
            pubs["wrench"].publish(nan_wrench)
            pubs["controller"].publish(String(data="{not json"))
            pubs["controller"].publish(String(data='{"push_start": "soon"}'))
            pubs["plan"].publish(short_plan)
            spin_until(ros_node, lambda: False, 0.05)
        # still serving: a good state afterwards comes back as transforms of its angles
        good = LegState(2.0, np.array([0.15, -1.2, 2.1]), np.zeros(3), np.zeros(3))
        pubs["state"].publish(leg_state_to_msg(good))
        assert spin_until(ros_node, lambda: client.count("/tf") >= 1, 20.0), viz.output()
        layouts = message_layouts(client.schema_bytes("/tf"))
        transforms = decode_protobuf(client.messages("/tf")[-1][1], ".foxglove.FrameTransforms",
                                     layouts)["transforms"]
        carriage, _ = compose(transforms, ["world", "carriage"])
        assert carriage == pytest.approx([0.0, 0.0, 0.15])
        assert transforms[0]["timestamp"]["seconds"] == 2

        def rejected() -> dict[str, int]:
            for msg in reversed(diagnostics):
                for status in diagnostics_from_msg(msg):
                    if status.name == "qddleg viz: live view":
                        return {k.removeprefix("rejected "): int(v) for k, v in status.values
                                if k.startswith("rejected ")}
            return {}

        # 9 bad joint states sent (best effort: a few may be lost under load)
        assert spin_until(ros_node, lambda: rejected().get("/joint_states", 0) >= 6
                          and rejected().get("/qddleg/wrench", 0) >= 1, 20.0), rejected()
    assert viz.alive(), viz.output()
    # the client gone, the view drops the streams it read for it; the latched topics stay
    assert spin_until(ros_node, lambda: ros_node.count_subscribers(
        names.JOINT_STATES_TOPIC) == 0 and ros_node.count_subscribers(names.WRENCH_TOPIC) == 0,
        20.0), viz.output()
    assert ros_node.count_subscribers(names.JUMP_PLAN_TOPIC) >= 1
    counts = rejected()
    # the wrench and controller-state subscriptions exist only for channels a client
    # watches (ground force: wrench; nobody watched the tracking: no controller state)
    assert counts.get("/qddleg/wrench", 0) >= 1, counts
    assert counts.get("/qddleg/jump_plan", 0) >= 1, counts  # latched: always subscribed
    assert "ignored a message on /joint_states" in viz.output()


@pytest.mark.slow
def test_viz_shows_the_stand_jumping_with_transforms_from_the_kinematics(tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from stack import Stack
    from std_msgs.msg import String

    port = free_port()
    topics = ["/joint_states", "/qddleg/wrench", "/tf", "/qddleg/viz/ground_force",
              "/qddleg/viz/tracking", "/robot_description"]
    # every state and wrench forwarded (the thinning is tested above): each transform and
    # arrow has the state or wrench of its stamp in the stream
    with Stack(tmp_path, "lockstep", skip=("force-logger",),
               viz={"port": port, "stream_rate_hz": 1000.0}) as stack:
        stack.prepare()
        with FoxgloveClient(port, topics) as client:
            assert wait_for(lambda: client.count("/tf") > 10, 30.0), (client.error, stack.log())
            push = stack.jump()
            stack.wait_phase(("stand",), 60.0)
            time.sleep(0.5)
    assert client.error is None, client.error

    def stamp(header) -> float:
        return header.stamp.sec + header.stamp.nanosec * 1e-9

    states = {}
    for _, payload in client.messages("/joint_states"):
        msg = deserialize_message(payload, JointState)
        index = [list(msg.name).index(j) for j in ("rail", "hip", "knee")]
        states[round(stamp(msg.header), 6)] = [msg.position[i] for i in index]
    wrenches = [deserialize_message(p, WrenchStamped)
                for _, p in client.messages("/qddleg/wrench")]
    force_at = {round(stamp(w.header), 6): w.wrench.force for w in wrenches}
    assert len(states) > 200 and len(wrenches) > 200
    weight = LEG.total_mass_kg * 9.81
    push_forces = [w.wrench.force.z for w in wrenches if push <= stamp(w.header) <= push + 0.3]
    assert max(push_forces) > 2.0 * weight  # the push-off is in the stream

    # on the bridge's clock: the server's time and every log time follow the stamps
    assert "time" in client.received.server_info["capabilities"]
    times = np.array(client.received.times_ns) * 1e-9
    assert len(times) > 20 and np.all(np.diff(times) >= 0)
    assert times[-1] == pytest.approx(max(states), abs=0.1)
    layouts = message_layouts(client.schema_bytes("/tf"))
    checked = 0
    heights = []
    for log_time, payload in client.messages("/tf"):
        transforms = decode_protobuf(payload, ".foxglove.FrameTransforms", layouts)["transforms"]
        ts = transforms[0]["timestamp"]
        key = round(ts.get("seconds", 0) + ts.get("nanos", 0) * 1e-9, 6)
        assert log_time == pytest.approx(key * 1e9, abs=1000)
        if key not in states:
            continue  # a state the stream thinning left out (transforms run at their own rate)
        rail, q_hip, q_knee = states[key]
        shank, rotation = compose(transforms, ["world", "carriage", "thigh", "shank"])
        foot = shank + rotate(rotation, np.array([LEG.shank.length_m, 0.0, 0.0]))
        fx, fz = foot_position(q_hip, q_knee, LEG.thigh.length_m, LEG.shank.length_m)
        assert foot == pytest.approx([fx, 0.0, rail + fz], abs=1e-9)
        ground, _ = compose(transforms, ["world", "ground"])
        assert ground == pytest.approx([0.0, 0.0, -LEG.foot_radius_m])
        heights.append(rail)
        checked += 1
    assert checked > 20, checked
    assert max(heights) > LEG.stand_height_m + 0.3  # the leg rose on its rail in the view

    scene_layouts = message_layouts(client.schema_bytes("/qddleg/viz/ground_force"))
    arrows = 0
    for _, payload in client.messages("/qddleg/viz/ground_force"):
        entity = decode_protobuf(payload, ".foxglove.SceneUpdate", scene_layouts)["entities"][0]
        assert entity["frame_id"] == "ground"
        key = round(entity["timestamp"].get("seconds", 0)
                    + entity["timestamp"].get("nanos", 0) * 1e-9, 6)
        if key not in force_at or not entity["arrows"]:
            continue
        force = force_at[key]
        arrow = entity["arrows"][0]
        magnitude = math.sqrt(force.x**2 + force.y**2 + force.z**2)
        assert arrow["shaft_length"] + arrow["head_length"] == pytest.approx(0.005 * magnitude)
        orientation = arrow["pose"]["orientation"]
        direction = rotate(tuple(orientation.get(k, 0.0) for k in "xyzw"),
                           np.array([1.0, 0.0, 0.0]))
        assert direction == pytest.approx(
            np.array([force.x, force.y, force.z]) / magnitude, abs=1e-9)
        arrows += 1
    assert arrows > 5, arrows

    tracking = [json.loads(p) for _, p in client.messages("/qddleg/viz/tracking")]
    during = [s for s in tracking if "plan_height_m" in s]
    assert during and all(0.0 <= s["time_from_push_start_s"] <= 0.5 for s in during)
    for sample in during:
        assert sample["height_m"] == pytest.approx(states[round(sample["stamp_s"], 6)][0])
    description = deserialize_message(client.messages("/robot_description")[0][1], String)
    assert {j.get("name") for j in ET.fromstring(description.data).findall("joint")} >= {
        "rail", "hip", "knee"}


def test_viz_refuses_a_taken_port_with_a_reason(start_node):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        port = sock.getsockname()[1]
        viz = start_node("viz", "--ros-args", "-p", f"port:={port}")
        assert wait_for(lambda: not viz.alive(), 30.0)
    assert viz.process.returncode == 1
    assert f"cannot serve on 127.0.0.1:{port}" in viz.output()


def test_viz_help_lists_its_parameters():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "qddleg_ros.cli", "viz", "--help"],
                         capture_output=True, text=True, timeout=60, cwd=REPO).stdout
    for name in ("address", "port", "transform_rate_hz", "stream_rate_hz"):
        assert name in out
    assert Path(REPO / "config" / "viz.yaml").exists()


def test_robot_description_and_the_viz_node_import_without_pybullet():
    import subprocess
    import sys

    code = ("import sys, qddleg_core.robot_description, qddleg_core.live_view, "
            "qddleg_ros.viz_node; assert 'pybullet' not in sys.modules, 'pybullet'")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=60, cwd=REPO)
    assert result.returncode == 0, result.stderr


def test_viz_figure_draws_a_recorded_jump(tmp_path):
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String
    from test_recording import serialize

    from qddleg_core.recording import BagRecorder, TopicSpec
    from qddleg_msgs_py.conversions import jump_plan_to_msg, time_to_msg
    from qddleg_ros.tools.viz_figure import draw

    plan = _plan()
    recorder = BagRecorder(tmp_path / "bags")
    for topic, msgtype in (("/qddleg/wrench", "geometry_msgs/msg/WrenchStamped"),
                           ("/joint_states", "sensor_msgs/msg/JointState"),
                           ("/qddleg/jump_plan", "trajectory_msgs/msg/JointTrajectory"),
                           ("/qddleg/jump_plan_info", "std_msgs/msg/String"),
                           ("/qddleg/controller_state", "std_msgs/msg/String")):
        recorder.add_topic(TopicSpec(topic, msgtype))
    bag = recorder.start()
    # rosbags' serializer for the trajectory (rclpy's adds stray bytes, test_recording.py)
    recorder.write("/qddleg/jump_plan", 1, serialize(jump_plan_to_msg(plan, 1.0),
                                                     "trajectory_msgs/msg/JointTrajectory"))
    recorder.write("/qddleg/controller_state", 2,
                   serialize_message(String(data='{"phase": "push_off", "push_start": 2.0}')))
    q_hip, q_knee = -1.9, 2.4
    for k in range(1600):  # 1.6 s at 1 kHz; the hip rises 0.3 m in flight after 2.2 s
        t = 1.7 + k * 1e-3
        z = 0.1 + (0.3 * math.sin(math.pi * (t - 2.2) / 0.5) if 2.2 <= t <= 2.7 else 0.0)
        force = 100.0 if 2.0 <= t <= 2.2 else (0.0 if 2.2 < t < 2.7 else 6.5)
        state = JointState(name=["rail", "hip", "knee"], position=[z, q_hip, q_knee],
                           velocity=[0.0] * 3, effort=[0.0, -0.1, 3.0])
        state.header.stamp = time_to_msg(t)
        wrench = WrenchStamped()
        wrench.header.stamp = time_to_msg(t)
        wrench.wrench.force.z = force
        recorder.write("/joint_states", 10 + k, serialize_message(state))
        recorder.write("/qddleg/wrench", 10 + k, serialize_message(wrench))
    recorder.stop()
    shown = draw(bag, tmp_path / "live_view.png")
    assert (tmp_path / "live_view.png").stat().st_size > 20_000
    assert shown["push_start_s"] == 2.0
    assert shown["apex_m"] == pytest.approx(0.4, abs=1e-4)
    assert shown["peak_force_n"] == 100.0
