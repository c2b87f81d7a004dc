"""qddleg report on a bag written here from a synthetic jump with analytic metrics."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, ros_env
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from test_jump_metrics import PEAK_N, profile
from test_recording import FLUSH_S, close_chunk, complete_chunk_messages, serialize

from qddleg_core import GRAVITY_M_S2
from qddleg_core.plan import JumpPlan
from qddleg_core.recording import BagRecorder, TopicSpec
from qddleg_core.trajectory import SetpointTrajectory
from qddleg_msgs_py.conversions import (
    jump_plan_info_from_msg,
    jump_plan_to_msg,
    jump_plan_to_msgs,
    setpoint_trajectory_to_msg,
    time_to_msg,
)
from qddleg_ros.tools import report

T0_NS = 1_700_000_000_000_000_000
LATER_START_S = 100.05
HOLD = SetpointTrajectory.from_points([0.0], [(0.3, 1.0)], [(0.0, 0.0)], [(0.5, -1.0)],
                                      (30.0, 20.0), (0.5, 0.4))
"""At the recorded state q = (0.2, 1.2), qd = (1, -2): tau = ff + kp (q_des - q) + kd (0 - qd)
= (0.5 + 3 - 0.5, -1 - 4 + 0.8) = (3.0, -4.2) N m."""
LATER = SetpointTrajectory.from_points([0.0, 0.1], [(0.2, 1.2), (0.2, 1.2)],
                                       [(0.0, 0.0), (0.0, 0.0)], [(0.0, 0.0), (2.0, 4.0)],
                                       (0.0, 0.0), (0.0, 0.0), start_s=LATER_START_S)
"""From 100.05 s on, no gains: the feed-forward, ramping linearly from 0 to (2, 4) in 0.1 s."""


def make_plan() -> JumpPlan:
    grid = np.linspace(0.0, 0.1, 21)
    force = 35.0 * np.sin(np.pi * grid / 0.1) + 1.0
    z = 0.15 + 0.5 * grid
    zeros = np.zeros_like(grid)
    return JumpPlan(
        time_s=grid, z_m=z, z_dot_m_s=np.full_like(grid, 1.1), force_z_n=force,
        hip_position_rad=zeros, hip_velocity_rad_s=zeros, hip_torque_nm=zeros + 0.3,
        knee_position_rad=zeros + 1.0, knee_velocity_rad_s=zeros, knee_torque_nm=zeros - 0.5,
        h_to_m=float(z[-1]), v_to_m_s=1.1,
        h_max_m=JumpPlan.apex_height_m(float(z[-1]), 1.1), stance_time_s=0.1,
        success=True, status="ok",
    )


def write_bag(tmp_path, storage="mcap", chunk_every=0, plan=None, info_first=None):
    """The synthetic jump as a finished bag; ``chunk_every`` > 0: a chunk per that many samples
    (as the force logger closes one every flush period). ``plan``: a described plan recorded
    with its /qddleg/jump_plan_info, before the plan (``info_first``) or after it; else the
    undescribed ``make_plan()`` alone, as before the info existed."""
    t, force, z, zdot, exp = profile()
    recorder = BagRecorder(tmp_path / "bags", storage=storage,
                           flush_period_s=FLUSH_S if chunk_every else 1.0)
    for topic, msgtype in (("/qddleg/wrench", "geometry_msgs/msg/WrenchStamped"),
                           ("/joint_states", "sensor_msgs/msg/JointState"),
                           ("/qddleg/joint_trajectory", "trajectory_msgs/msg/JointTrajectory"),
                           ("/qddleg/jump_plan", "trajectory_msgs/msg/JointTrajectory"),
                           ("/qddleg/jump_plan_info", "std_msgs/msg/String")):
        recorder.add_topic(TopicSpec(topic, msgtype))
    bag = recorder.start()
    if plan is None:
        plan = make_plan()
        recorder.write("/qddleg/jump_plan", T0_NS,
                       serialize(jump_plan_to_msg(plan), "trajectory_msgs/msg/JointTrajectory"))
    else:
        plan_msg, info_msg = jump_plan_to_msgs(plan, stamp_s=99.5)
        records = [("/qddleg/jump_plan",
                    serialize(plan_msg, "trajectory_msgs/msg/JointTrajectory")),
                   ("/qddleg/jump_plan_info", serialize(info_msg, "std_msgs/msg/String"))]
        for k, (topic, data) in enumerate(records[::-1] if info_first else records):
            recorder.write(topic, T0_NS + k, data)
    for k, ti in enumerate(t):
        stamp = time_to_msg(100.0 + float(ti))
        wrench = WrenchStamped()
        wrench.header.stamp = stamp
        wrench.header.frame_id = "ground"
        wrench.wrench.force.z = float(force[k])
        state = JointState(name=["rail", "hip", "knee"], position=[float(z[k]), 0.2, 1.2],
                           velocity=[float(zdot[k]), 1.0, -2.0], effort=[0.0, 0.4, -0.8])
        state.header.stamp = stamp
        ns = T0_NS + int(ti * 1e9) + 1
        recorder.write("/qddleg/wrench", ns, serialize(wrench, "geometry_msgs/msg/WrenchStamped"))
        recorder.write("/joint_states", ns, serialize(state, "sensor_msgs/msg/JointState"))
        if k in (0, 1):  # a hold on receipt (zero stamp), then one stamped to start later
            hold = setpoint_trajectory_to_msg(HOLD if k == 0 else LATER)
            recorder.write("/qddleg/joint_trajectory", ns,
                           serialize(hold, "trajectory_msgs/msg/JointTrajectory"))
        if chunk_every and k % chunk_every == chunk_every - 1:
            close_chunk(recorder)
    recorder.stop()
    return bag, plan, exp, len(t)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_report_figures_and_json_match_the_synthetic_jump(tmp_path, storage, capsys):
    bag, plan, exp, samples = write_bag(tmp_path, storage)
    out = tmp_path / "report"
    assert report.main(["qddleg-report", str(bag), "--out", str(out)]) == 0
    assert "1 jump(s)" in capsys.readouterr().out
    for name in ("ground_force.png", "joints.png", "carriage_height.png",
                 "plan_vs_measured.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    summary = json.loads((out / "summary.json").read_text())
    assert summary["samples"] == {"wrench": samples, "joint_states": samples}
    assert summary["message_counts"]["/qddleg/joint_trajectory"] == 2
    (jump,) = summary["jumps"]
    assert jump["takeoff_s"] - 100.0 == pytest.approx(exp["takeoff_s"], abs=5e-5)
    assert jump["stance_time_s"] == pytest.approx(exp["takeoff_s"] - exp["push_s"], abs=1e-4)
    assert jump["flight_time_s"] == pytest.approx(exp["flight"], abs=5e-5)
    assert jump["impulse_n_s"] == pytest.approx(exp["impulse"], rel=2e-3)
    assert jump["peak_force_n"] == pytest.approx(PEAK_N, rel=1e-3)
    rise = GRAVITY_M_S2 * exp["flight"] ** 2 / 8
    assert jump["apex_rise_from_flight_m"] == pytest.approx(rise, rel=2e-3)
    assert jump["takeoff_speed_m_s"] == pytest.approx(exp["v_to"], rel=1e-2)
    # plan side: read back from the bag, compared with the plan written
    assert summary["plan"]["h_max"] == pytest.approx(plan.h_max_m)
    assert summary["plan"]["peak_force"] == pytest.approx(plan.peak_force_n)
    row = jump["vs_plan"]["impulse_n_s"]
    assert row["planned"] == pytest.approx(float(np.trapezoid(plan.force_z_n, plan.time_s)))
    assert row["error"] == pytest.approx(jump["impulse_n_s"] - row["planned"])
    assert jump["vs_plan"]["v_to_m_s"]["planned"] == pytest.approx(1.1)
    assert math.isfinite(jump["vs_plan"]["h_max_m"]["error_pct"])


def test_report_errors_are_clear(tmp_path, capsys):
    assert report.main(["qddleg-report", str(tmp_path / "missing"), "--out", str(tmp_path)]) == 2
    assert "does not exist" in capsys.readouterr().err
    empty = tmp_path / "empty"
    empty.mkdir()
    assert report.main(["qddleg-report", str(empty), "--out", str(tmp_path / "o")]) == 1
    assert "no .mcap or .db3" in capsys.readouterr().err


@pytest.mark.parametrize("argument", ["folder", "file"])
def test_report_recover_salvages_a_cut_file_the_metadata_still_lists(tmp_path, argument):
    """A finished bag whose file was cut to 90 %: `qddleg report BAG --recover` (or the .mcap
    itself) keeps every complete chunk, rewrites metadata.yaml, and reports the jump."""
    bag, _, exp, _ = write_bag(tmp_path, chunk_every=20)
    (file,) = bag.glob("*.mcap")
    original = tmp_path / "original.mcap"
    original.write_bytes(file.read_bytes())
    cut = int(file.stat().st_size * 0.9)
    with open(file, "r+b") as handle:
        handle.truncate(cut)
    kept = complete_chunk_messages(original, cut)
    out = tmp_path / "report"
    result = subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", "report",
         str(bag if argument == "folder" else file), "--recover", "--out", str(out)],
        capture_output=True, text=True, env=ros_env(), cwd=REPO, timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"recovered {len(kept)} messages from {file.name}" in result.stdout
    assert f"metadata.yaml: {len(kept)} messages in 1 file(s)" in result.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert sum(summary["message_counts"].values()) == len(kept)
    (jump,) = summary["jumps"]  # the jump (t < 0.7 s of 1 s) is in the complete chunks
    assert jump["takeoff_s"] - 100.0 == pytest.approx(exp["takeoff_s"], abs=5e-5)


def test_commanded_torque_is_the_drive_law_of_the_setpoint_in_force(tmp_path):
    """joints.png's commanded torque: the zero-stamped hold from the state it followed, the
    stamped trajectory from its own start (not from when it was recorded)."""
    bag, _, _, samples = write_bag(tmp_path)
    streams = report.read_streams(bag)
    assert [start for start, _ in streams.trajectories] == pytest.approx(
        [streams.state_t[0], LATER_START_S])
    torque = report.commanded_torque_nm(streams)
    assert torque.shape == (samples, 2)
    held = streams.state_t < LATER_START_S
    assert torque[held] == pytest.approx(np.tile([3.0, -4.2], (int(held.sum()), 1)))
    ramp = (streams.state_t >= LATER_START_S) & (streams.state_t <= LATER_START_S + 0.1)
    fraction = (streams.state_t[ramp] - LATER_START_S) / 0.1
    assert torque[ramp] == pytest.approx(np.outer(fraction, [2.0, 4.0]), abs=1e-9)
    after = streams.state_t > LATER_START_S + 0.1
    assert torque[after] == pytest.approx(np.tile([2.0, 4.0], (int(after.sum()), 1)))


def described_plan(model: str) -> JumpPlan:
    from test_plan_conversion import detailed_plan, knee_extensor_plan

    return knee_extensor_plan() if model == "knee_extensor" else detailed_plan()


@pytest.mark.parametrize("model", ["knee_extensor", "detailed_leg"])
def test_independent_mcap_reader_finds_model_limits_and_predicted_apex(tmp_path, model):
    """The bag's /qddleg/jump_plan_info, read by mcap + mcap-ros2-support (not this project's
    reader), names the model, the limits and the predicted apex, and its stamp is the plan's."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    plan = described_plan(model)
    bag, _, _, _ = write_bag(tmp_path, plan=plan, info_first=True)
    (file,) = bag.glob("*.mcap")
    decoded = {}
    with open(file, "rb") as handle:
        reader = make_reader(handle, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages():
            if channel.topic in ("/qddleg/jump_plan", "/qddleg/jump_plan_info"):
                decoded[channel.topic] = (schema.name, msg)
    schema, info_msg = decoded["/qddleg/jump_plan_info"]
    assert schema == "std_msgs/msg/String"
    info = json.loads(info_msg.data)  # plain JSON: any consumer can read it
    assert info["schema"] == "qddleg/jump_plan_info" and info["version"] == 1
    assert info["model"] == model
    assert info["predicted_apex_m"] == plan.h_max_m
    _, plan_msg = decoded["/qddleg/jump_plan"]
    assert info["plan_stamp"] == {"sec": plan_msg.header.stamp.sec,
                                  "nanosec": plan_msg.header.stamp.nanosec}
    assert len(plan_msg.points) == info["node_count"] == plan.node_count
    knee = info["limits"]["joints"]["knee"]
    expected = plan.joint_limits["knee"]
    assert knee["peak_torque_nm"] == expected.peak_torque_nm
    assert knee["speed_limit_rad_s"] == expected.speed_limit_rad_s
    if model == "detailed_leg":  # the motor line through the gear ratio
        assert knee["stall_torque_nm"] == expected.stall_torque_nm is not None
        assert knee["no_load_speed_rad_s"] == expected.no_load_speed_rad_s
        assert knee["gear_ratio"] == plan.extras["gear_ratio"]
        # the apex is not the hip's own take-off apex, which is all the points give
        last = plan_msg.points[-1]
        hip_apex = JumpPlan.apex_height_m(last.positions[0], last.velocities[0])
        assert info["predicted_apex_m"] < hip_apex - 0.02
    else:  # the effective box
        assert knee["stall_torque_nm"] is None and knee["gear_ratio"] is None
        assert info["limits"]["tau_max_nm"] == 9.7 and info["limits"]["omega_max_rad_s"] == 37.0
    assert {"z0", "alpha_1", "alpha_4", "stance_time_s", "node_count"} <= set(info["extras"])
    assert jump_plan_info_from_msg(info_msg).model == model  # the project's reader agrees


@pytest.mark.parametrize(("model", "info_first"),
                         [("knee_extensor", True), ("detailed_leg", True),
                          ("detailed_leg", False)])
def test_report_names_the_model_limits_and_predicted_apex(tmp_path, capsys, model, info_first):
    plan = described_plan(model)
    bag, _, _, _ = write_bag(tmp_path, plan=plan, info_first=info_first)
    out = tmp_path / "report"
    assert report.main(["qddleg-report", str(bag), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"plan: model {model}, predicted apex {plan.h_max_m:.4f} m" in printed
    assert "knee peak" in printed
    summary = json.loads((out / "summary.json").read_text())
    described = summary["plan"]
    assert described["described"] and described["model"] == model
    assert described["predicted_apex_m"] == pytest.approx(plan.h_max_m, rel=1e-12)
    assert described["h_max"] == pytest.approx(plan.h_max_m, rel=1e-12)
    assert described["limits"]["joints"]["knee"]["peak_torque_nm"] == (
        plan.joint_limits["knee"].peak_torque_nm)
    assert described["extras"]["alpha_1"] == plan.extras["alpha_1"]
    assert summary["plan_note"] is None
    (jump,) = summary["jumps"]
    assert jump["vs_plan"]["h_max_m"]["planned"] == pytest.approx(plan.h_max_m, rel=1e-12)


def test_report_of_a_plan_without_info_says_so(tmp_path, capsys):
    bag, plan, _, _ = write_bag(tmp_path)
    out = tmp_path / "report"
    assert report.main(["qddleg-report", str(bag), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "plan: model unknown" in printed and "no qddleg/jump_plan_info" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert not summary["plan"]["described"] and summary["plan"]["model"] is None
    assert summary["plan"]["predicted_apex_m"] == pytest.approx(plan.take_off_apex_m)
