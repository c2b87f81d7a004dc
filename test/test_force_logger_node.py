"""force_logger as a separate process: complete bag on SIGTERM, kill -9 recovery, services."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
from conftest import ros_env, spin_until, wait_for
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from qddleg_core.trajectory import SetpointTrajectory
from qddleg_msgs_py import names, qos
from qddleg_msgs_py.conversions import setpoint_trajectory_to_msg
from qddleg_ros.tools import report

pytestmark = pytest.mark.ros

N = 300


def publishers(node):
    pubs = {
        names.WRENCH_TOPIC: node.create_publisher(
            WrenchStamped, names.WRENCH_TOPIC, qos.STATE_QOS),
        names.JOINT_STATES_TOPIC: node.create_publisher(
            JointState, names.JOINT_STATES_TOPIC, qos.STATE_QOS),
        names.JOINT_TRAJECTORY_TOPIC: node.create_publisher(
            JointTrajectory, names.JOINT_TRAJECTORY_TOPIC, qos.COMMAND_QOS),
        # type unknown to the logger until this publisher appears in the graph
        names.CONTROLLER_STATE_TOPIC: node.create_publisher(
            String, names.CONTROLLER_STATE_TOPIC, qos.STATUS_QOS),
    }
    assert spin_until(node, lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()),
                      20.0), "logger did not subscribe every topic"
    return pubs


def publish(node, pubs, start: int, count: int) -> None:
    for k in range(start, start + count):
        wrench = WrenchStamped()
        wrench.header.stamp.sec, wrench.header.stamp.nanosec = k // 1000, (k % 1000) * 1_000_000
        wrench.header.frame_id = "ground"
        wrench.wrench.force.z = float(k)
        pubs[names.WRENCH_TOPIC].publish(wrench)
        state = JointState(name=["rail", "hip", "knee"], position=[0.2, 0.1, float(k)],
                           velocity=[0.0, 0.0, 0.0], effort=[0.0, 0.0, 0.0])
        state.header.stamp = wrench.header.stamp
        pubs[names.JOINT_STATES_TOPIC].publish(state)
        command = setpoint_trajectory_to_msg(SetpointTrajectory.effort([float(k), -float(k)]))
        pubs[names.JOINT_TRAJECTORY_TOPIC].publish(command)
        if k % 10 == 0:
            pubs[names.CONTROLLER_STATE_TOPIC].publish(String(data=f"state {k}"))
        if k % 50 == 0:
            time.sleep(0.005)  # keep within the history depths of the reliable writers


def ROOT(name: str) -> str:  # noqa: N802 - the contract name as a root-namespace node records it
    return names.namespaced(None, name)


def expected(start: int, count: int) -> dict[str, list]:
    ks = range(start, start + count)
    return {
        ROOT(names.WRENCH_TOPIC): [float(k) for k in ks],
        ROOT(names.JOINT_STATES_TOPIC): [float(k) for k in ks],
        ROOT(names.JOINT_TRAJECTORY_TOPIC): [float(k) for k in ks],
        ROOT(names.CONTROLLER_STATE_TOPIC): [f"state {k}" for k in ks if k % 10 == 0],
    }


def key(topic: str, msg) -> object:
    if topic == ROOT(names.WRENCH_TOPIC):
        return float(msg.wrench.force.z)
    if topic == ROOT(names.JOINT_STATES_TOPIC):
        return float(msg.position[2])
    if topic == ROOT(names.JOINT_TRAJECTORY_TOPIC):
        return float(msg.points[0].effort[0])
    return msg.data


def read_rosbags(bag: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages():
            if connection.topic in expected(0, 0):
                msg = reader.deserialize(raw, connection.msgtype)
                out.setdefault(connection.topic, []).append(key(connection.topic, msg))
    return out


def read_mcap(bag: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
                if channel.topic in expected(0, 0):
                    out.setdefault(channel.topic, []).append(key(channel.topic, msg))
    return out


def only_bag(folder: Path) -> Path:
    bags = [p for p in folder.iterdir() if p.is_dir()]
    assert len(bags) == 1, bags
    return bags[0]


def written(latest, topic: str) -> int:
    text = latest.get("values", {}).get("written_per_topic", "")
    counts = dict(item.rsplit(":", 1) for item in text.split(",") if item)
    return int(counts.get(topic, 0))


def all_written(latest, start: int, count: int) -> bool:
    return all(written(latest, t) >= len(v) for t, v in expected(start, count).items())


def diagnostics_probe(node):
    latest: dict[str, dict[str, str]] = {}

    def on_diag(msg):
        for status in msg.status:
            if status.name == "qddleg force_logger: recorder":
                latest["values"] = {kv.key: kv.value for kv in status.values}
                latest["values"]["level"] = str(status.level[0])
                latest["values"]["message"] = status.message

    node.create_subscription(DiagnosticArray, names.DIAGNOSTICS_TOPIC, on_diag, qos.STATUS_QOS)
    return latest


def test_sigterm_closes_a_complete_bag_with_every_message(start_node, ros_node, tmp_path):
    logger = start_node("force-logger", "--ros-args", "-p", f"output_dir:={tmp_path}",
                        "-p", "flush_period_s:=0.2")
    latest = diagnostics_probe(ros_node)
    pubs = publishers(ros_node)
    publish(ros_node, pubs, 0, N)
    assert spin_until(ros_node, lambda: all_written(latest, 0, N), 20.0), latest
    code = logger.stop(signal.SIGTERM)
    output = logger.log_path.read_text()
    assert code == 0, output
    bag = only_bag(tmp_path)
    assert (bag / "metadata.yaml").exists(), output
    assert not list(bag.glob("_partial_*"))
    want = expected(0, N)
    assert read_rosbags(bag) == want
    assert read_mcap(bag) == want
    assert "recording closed" in output


def test_kill_9_then_recovery_keeps_what_was_flushed(start_node, ros_node, tmp_path):
    logger = start_node("force-logger", "--ros-args", "-p", f"output_dir:={tmp_path}",
                        "-p", "flush_period_s:=0.2")
    latest = diagnostics_probe(ros_node)
    pubs = publishers(ros_node)
    publish(ros_node, pubs, 0, N)
    assert spin_until(ros_node, lambda: all_written(latest, 0, N), 20.0), latest
    spin_until(ros_node, lambda: False, 0.8)  # > 2 flush periods: the data is in closed chunks
    logger.process.send_signal(signal.SIGKILL)
    logger.process.wait(10)
    bag = only_bag(tmp_path)
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(Exception):  # noqa: B017 - an unfinished bag is unreadable as is
        with AnyReader([bag]):
            pass
    assert report.main(["qddleg-report", str(bag), "--recover"]) == 0
    assert (bag / "metadata.yaml").exists()
    want = expected(0, N)
    assert read_rosbags(bag) == want
    assert read_mcap(bag) == want


def test_start_stop_services_record_one_experiment_each(start_node, ros_node, tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    logger = start_node("force-logger", "--ros-args", "-p", f"output_dir:={tmp_path}/bags",
                        "-p", "autostart:=false")
    latest = diagnostics_probe(ros_node)
    start = ros_node.create_client(Trigger, names.RECORD_START_SERVICE)
    stop = ros_node.create_client(Trigger, names.RECORD_STOP_SERVICE)

    def call(client):
        assert wait_for(lambda: client.wait_for_service(timeout_sec=0.1), 15.0)
        future = client.call_async(Trigger.Request())
        assert spin_until(ros_node, future.done, 15.0)
        return future.result()

    reply = call(stop)
    assert not reply.success and "not recording" in reply.message
    pubs = publishers(ros_node)
    folders = []
    for experiment in range(2):
        reply = call(start)
        assert reply.success, reply.message
        folders.append(Path(reply.message))
        assert not call(start).success  # one experiment at a time
        publish(ros_node, pubs, experiment * 100, 100)
        folder = str(folders[-1])

        def caught_up(folder=folder, first=experiment * 100):
            return latest.get("values", {}).get("bag") == folder and all_written(
                latest, first, 100)

        assert spin_until(ros_node, caught_up, 20.0), latest
        reply = call(stop)
        assert reply.success, reply.message
        if experiment == 0:
            time.sleep(1.1)  # next folder gets a new timestamp name
    assert folders[0] != folders[1]
    for experiment, folder in enumerate(folders):
        assert read_rosbags(folder) == expected(experiment * 100, 100)
    # an unwritable output_dir: clear error in the reply and diagnostics; the node keeps going
    set_param = ros_node.create_client(
        __import__("rcl_interfaces.srv", fromlist=["SetParameters"]).SetParameters,
        "/force_logger/set_parameters",
    )
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    request = SetParameters.Request(parameters=[Parameter(
        name="output_dir",
        value=ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=str(blocked / "x")),
    )])
    assert wait_for(lambda: set_param.wait_for_service(timeout_sec=0.1), 10.0)
    future = set_param.call_async(request)
    assert spin_until(ros_node, future.done, 10.0) and future.result().results[0].successful
    reply = call(start)
    assert not reply.success and "cannot write bags" in reply.message
    assert spin_until(ros_node, lambda: latest.get("values", {}).get("level") == "2", 5.0)
    assert "cannot write bags" in latest["values"]["last_error"]
    assert logger.alive()


def publish_jump_profile(pubs, t, force, z, zdot, start_s: float = 50.0) -> None:
    """Publish a synthetic jump (test_jump_metrics.profile) as joint states and wrenches
    stamped from ``start_s``, pausing now and then so no reader's history overflows."""
    from qddleg_msgs_py.conversions import time_to_msg

    for k in range(len(t)):
        stamp = time_to_msg(start_s + float(t[k]))
        state = JointState(name=["rail", "hip", "knee"], position=[float(z[k]), 0.0, 1.0],
                           velocity=[float(zdot[k]), 0.0, 0.0], effort=[0.0, 0.0, 0.0])
        state.header.stamp = stamp
        pubs[names.JOINT_STATES_TOPIC].publish(state)
        wrench = WrenchStamped()
        wrench.header.stamp = stamp
        wrench.wrench.force.z = float(force[k])
        pubs[names.WRENCH_TOPIC].publish(wrench)
        if k % 25 == 0:
            time.sleep(0.002)


def test_live_jump_metrics_are_published_against_the_plan(start_node, ros_node, tmp_path):
    from test_jump_metrics import PEAK_N, profile
    from test_report import make_plan
    from trajectory_msgs.msg import JointTrajectory

    from qddleg_msgs_py.conversions import jump_plan_to_msg

    start_node("force-logger", "--ros-args", "-p", f"output_dir:={tmp_path}")
    reports = []
    ros_node.create_subscription(DiagnosticArray, names.JUMP_METRICS_TOPIC,
                                 lambda msg: reports.append(msg), qos.STATUS_QOS)
    plan_pub = ros_node.create_publisher(JointTrajectory, names.JUMP_PLAN_TOPIC, qos.PLAN_QOS)
    plan = make_plan()
    plan_pub.publish(jump_plan_to_msg(plan))  # transient local: reaches the logger late too
    pubs = publishers(ros_node)
    assert spin_until(ros_node, lambda: plan_pub.get_subscription_count() >= 1, 10.0)
    t, force, z, zdot, exp = profile()
    publish_jump_profile(pubs, t, force, z, zdot)
    assert spin_until(ros_node, lambda: bool(reports), 10.0), "no jump metrics published"
    (status,) = reports[0].status
    values = {kv.key: float(kv.value) for kv in status.values}
    assert values["takeoff_s"] - 50.0 == pytest.approx(exp["takeoff_s"], abs=5e-5)
    assert values["flight_time_s"] == pytest.approx(exp["flight"], abs=5e-5)
    assert values["impulse_n_s"] == pytest.approx(exp["impulse"], rel=2e-3)
    assert values["peak_force_n"] == pytest.approx(PEAK_N, rel=1e-3)
    assert values["plan_h_max_m"] == pytest.approx(plan.h_max_m, rel=1e-5)
    assert values["error_peak_force_n"] == pytest.approx(values["peak_force_n"]
                                                         - plan.peak_force_n, rel=1e-4)


def test_empty_output_dir_records_into_the_default_folder_and_says_where(tmp_path):
    """output_dir '' means the default ./bags (logged with its absolute path), not the cwd."""
    import subprocess
    import sys

    params = 'force_logger:\n  ros__parameters:\n    output_dir: ""\n'
    (tmp_path / "params.yaml").write_text(params)
    log = tmp_path / "logger.log"
    with open(log, "wb") as handle:
        process = subprocess.Popen(
            [sys.executable, "-m", "qddleg_ros.cli", "force-logger", "--ros-args",
             "--params-file", "params.yaml"],
            cwd=tmp_path, stdout=handle, stderr=subprocess.STDOUT, env=ros_env(),
        )
        try:
            assert wait_for(lambda: "recording to" in log.read_text(), 30.0), log.read_text()
        finally:
            process.send_signal(signal.SIGINT)
            process.wait(30)
    output = log.read_text()
    assert process.returncode == 0, output
    assert f"output_dir is empty: recordings go to {tmp_path / 'bags'}" in output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bags", "logger.log", "params.yaml"]
    (bag,) = (tmp_path / "bags").iterdir()
    assert bag.name.startswith("qddleg_") and (bag / "metadata.yaml").exists()


def test_the_plan_info_is_recorded_and_the_metrics_use_the_predicted_apex(
    start_node, ros_node, tmp_path, capsys
):
    """A detailed-leg plan with its info (latched, published before the logger starts): the
    live metrics compare with the predicted apex (not the hip's take-off apex), the bag holds
    the info (read by mcap + mcap-ros2-support), and qddleg report names model and apex."""
    import json

    from test_jump_metrics import profile
    from test_plan_conversion import detailed_plan

    from qddleg_core.recording import needs_recovery
    from qddleg_msgs_py.conversions import jump_plan_to_msgs
    from qddleg_ros.force_logger_node import DEFAULT_TOPICS

    assert names.JUMP_PLAN_INFO_TOPIC in DEFAULT_TOPICS
    plan = detailed_plan()
    assert plan.h_max_m < plan.take_off_apex_m - 0.02
    plan_pub = ros_node.create_publisher(JointTrajectory, names.JUMP_PLAN_TOPIC, qos.PLAN_QOS)
    info_pub = ros_node.create_publisher(String, names.JUMP_PLAN_INFO_TOPIC, qos.PLAN_INFO_QOS)
    plan_msg, info_msg = jump_plan_to_msgs(plan, stamp_s=42.0)
    info_pub.publish(info_msg)  # latched, before the logger exists: it joins late
    plan_pub.publish(plan_msg)
    logger = start_node("force-logger", "--ros-args", "-p", f"output_dir:={tmp_path}",
                        "-p", "flush_period_s:=0.2")
    reports = []
    ros_node.create_subscription(DiagnosticArray, names.JUMP_METRICS_TOPIC,
                                 lambda msg: reports.append(msg), qos.STATUS_QOS)
    pubs = publishers(ros_node)
    assert spin_until(ros_node, lambda: info_pub.get_subscription_count() >= 1
                      and plan_pub.get_subscription_count() >= 1, 10.0)
    assert spin_until(ros_node, lambda: "plan described" in logger.output()
                      or "plan received: model detailed_leg" in logger.output(), 10.0), (
        logger.output())
    t, force, z, zdot, _ = profile()
    publish_jump_profile(pubs, t, force, z, zdot)
    assert spin_until(ros_node, lambda: bool(reports), 10.0), "no jump metrics published"
    values = {kv.key: float(kv.value) for kv in reports[0].status[0].values}
    assert values["plan_h_max_m"] == pytest.approx(plan.h_max_m, rel=1e-5)
    assert logger.stop(signal.SIGTERM) == 0, logger.output()
    bag = only_bag(tmp_path)
    assert not needs_recovery(bag)
    infos = []
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
                if channel.topic == ROOT(names.JUMP_PLAN_INFO_TOPIC):
                    infos.append(json.loads(msg.data))
    (info,) = infos
    assert info["model"] == "detailed_leg" and info["predicted_apex_m"] == plan.h_max_m
    knee = plan.joint_limits["knee"]
    assert info["limits"]["joints"]["knee"]["stall_torque_nm"] == knee.stall_torque_nm
    assert info["limits"]["joints"]["knee"]["gear_ratio"] == knee.gear_ratio
    out = tmp_path / "report"
    capsys.readouterr()
    assert report.main(["qddleg-report", str(bag), "--out", str(out)]) == 0
    assert f"plan: model detailed_leg, predicted apex {plan.h_max_m:.4f} m" in (
        capsys.readouterr().out)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["plan"]["model"] == "detailed_leg"
    assert summary["plan"]["predicted_apex_m"] == pytest.approx(plan.h_max_m, rel=1e-12)


def test_config_file_records_every_default_topic():
    import yaml
    from conftest import REPO

    from qddleg_ros.force_logger_node import CONTRACT_TYPES, DEFAULT_TOPICS

    configured = yaml.safe_load((REPO / "config" / "force_logger.yaml").read_text())
    topics = configured["force_logger"]["ros__parameters"]["topics"]
    assert topics == DEFAULT_TOPICS
    assert set(CONTRACT_TYPES) <= set(DEFAULT_TOPICS)
    assert {names.JUMP_PLAN_TOPIC, names.JUMP_PLAN_INFO_TOPIC} <= set(CONTRACT_TYPES)


def test_live_return_map_is_published_while_hopping(start_node, ros_node, tmp_path):
    """Six ballistic hops whose apexes follow x_n+1 = 0.3 + 0.5 (x_n - 0.3): from the fourth
    flight on, /qddleg/jump_metrics also carries the run's fitted return map."""
    from test_hopping import ballistic_streams, linear_hops

    from qddleg_msgs_py.conversions import time_to_msg

    start_node("force-logger", "--ros-args", "-p", f"output_dir:={tmp_path}")
    reports = []
    ros_node.create_subscription(DiagnosticArray, names.JUMP_METRICS_TOPIC,
                                 lambda msg: reports.append(msg), qos.STATUS_QOS)
    pubs = publishers(ros_node)
    t, force, z, v = ballistic_streams(list(linear_hops(0.5, 0.3, 0.24, 6, noise_m=0.0)))
    for k in range(len(t)):
        stamp = time_to_msg(50.0 + float(t[k]))
        state = JointState(name=["rail", "hip", "knee"], position=[float(z[k]), 0.0, 1.0],
                           velocity=[float(v[k]), 0.0, 0.0], effort=[0.0, 0.0, 0.0])
        state.header.stamp = stamp
        pubs[names.JOINT_STATES_TOPIC].publish(state)
        wrench = WrenchStamped()
        wrench.header.stamp = stamp
        wrench.wrench.force.z = float(force[k])
        pubs[names.WRENCH_TOPIC].publish(wrench)
        if k % 25 == 0:
            time.sleep(0.002)
    assert spin_until(ros_node, lambda: len(reports) >= 6, 15.0), len(reports)
    maps = [s for msg in reports for s in msg.status if s.name == "qddleg return map"]
    assert len(maps) == 3  # after the 4th, 5th and 6th flight
    values = {kv.key: kv.value for kv in maps[-1].values}
    assert float(values["slope"]) == pytest.approx(0.5, abs=1e-3)
    assert float(values["fixed_point_m"]) == pytest.approx(0.3, abs=1e-4)
    assert values["verdict"] == "stable" and values["hops"] == "6"


def test_recorder_status_keeps_coming_while_the_sim_clock_stands_still(start_node, ros_node,
                                                                       tmp_path):
    """With use_sim_time (lockstep) and /clock standing still at 5 s: the recorder's status
    still comes once per diagnostics_period_s of wall time, stamped 5 s. On the node's clock it
    waited for /clock to advance (a fresh-clone run once saw no status for 30 s while the
    recorder wrote 106683 messages)."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock as ClockMsg

    start_node("force-logger", "--ros-args", "-p", f"output_dir:={tmp_path}",
               "-p", "use_sim_time:=true", "-p", "diagnostics_period_s:=0.5")
    clock_pub = ros_node.create_publisher(ClockMsg, names.CLOCK_TOPIC, qos.STATE_QOS)
    stamps: list[float] = []

    def on_diag(msg):
        if any(status.name == "qddleg force_logger: recorder" for status in msg.status):
            stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    ros_node.create_subscription(DiagnosticArray, names.DIAGNOSTICS_TOPIC, on_diag,
                                 qos.STATUS_QOS)
    ros_node.create_timer(0.1, lambda: clock_pub.publish(ClockMsg(clock=Time(sec=5))))
    assert spin_until(ros_node, lambda: bool(stamps) and stamps[-1] == 5.0, 20.0), stamps
    first = len(stamps)
    spin_until(ros_node, lambda: False, 3.0)  # /clock stands at 5 s
    assert len(stamps) - first >= 3, stamps  # about 6 in 3 s of wall time
    assert stamps[-1] == 5.0  # stamped with the node's (sim) time
