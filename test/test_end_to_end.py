"""The main job end to end: optimise, jump, land, stand, on the simulated stands.

Runs ``qddleg jump`` (every node a process, the pybullet stand) in lockstep with both command
modes and on the realistic stand, and in realtime twice in a row. The references are the
optimiser's own prediction (h_max, v_to), the leg description's limits, and -- for the realtime
runs -- the lockstep run of the same plan. What the controller commanded is read back from the
bag (the trajectories it sent) and checked against the actuator envelope.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, ros_env

from qddleg_core.leg import config_path, load_leg_description

pytestmark = [pytest.mark.ros, pytest.mark.slow]

RESULTS: dict[str, dict] = {}


def run_jump(tmp_path: Path, *options: str) -> dict:
    summary_path = tmp_path / "summary.json"
    completed = subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", "jump", "--out", str(tmp_path / "out"),
         "--json", str(summary_path), *options],
        capture_output=True,
        text=True,
        env=ros_env(),
        cwd=REPO,
        timeout=300,
    )
    log = tmp_path / "out" / "nodes.log"
    assert completed.returncode == 0, (
        completed.stdout + completed.stderr + (log.read_text()[-4000:] if log.exists() else "")
    )
    return json.loads(summary_path.read_text())


def commanded_trajectories(bag: Path) -> list:
    """The trajectories the controller sent, decoded by the contract's own conversion from
    the bag (read with rosbags)."""
    from rclpy.serialization import deserialize_message
    from rosbags.highlevel import AnyReader
    from trajectory_msgs.msg import JointTrajectory

    from qddleg_msgs_py.conversions import setpoint_trajectory_from_msg

    trajectories = []
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/qddleg/joint_trajectory"]
        for _, _, raw in reader.messages(connections=connections):
            trajectories.append(setpoint_trajectory_from_msg(deserialize_message(raw,
                                                                                 JointTrajectory)))
    return trajectories


def check_jump(summary: dict, tolerance: float, commanded: bool = True) -> None:
    predicted = summary["predicted"]
    for achieved in summary["runs"]:
        assert achieved["apex_m"] == pytest.approx(predicted["apex_m"], rel=tolerance)
        assert achieved["take_off_velocity_m_s"] == pytest.approx(
            predicted["take_off_velocity_m_s"], rel=tolerance
        )
        assert achieved["stance_time_s"] == pytest.approx(predicted["stance_time_s"], rel=0.05)
        # The carriage really flew: the flight time matches a ballistic flight of that apex.
        assert achieved["apex_from_flight_time_m"] == pytest.approx(achieved["apex_m"],
                                                                    rel=0.10)
        limits = achieved["limits"]
        assert limits["within_limits"]
        for i in range(2):
            assert limits["max_speed_rad_s"][i] <= limits["speed_limit_rad_s"][i]
        assert achieved["final_height_m"] == pytest.approx(0.16, abs=0.01)
        if commanded:  # against the jump trajectory the controller sent
            assert achieved["tracking_reference"] == "commanded"
            assert max(achieved["tracking_rms_rad"]) < 0.02
        else:  # effort mode sends torques only: against the plan's point-foot nodes
            assert achieved["tracking_reference"] == "plan"
            assert max(achieved["tracking_rms_rad"]) < 0.1
    assert all(code == 0 for code in summary["node_exit_codes"].values())
    bag = Path(summary["bag"])
    assert bag.is_dir() and (bag / "metadata.yaml").exists()
    assert "0 dropped" in summary["bag_close"]
    for figure in summary["figures"]:
        assert Path(figure).exists(), figure


def check_commanded_torques_inside_the_envelope(summary: dict) -> None:
    """Every feed-forward the controller sent lies inside the envelope at the speed it was
    planned for (the drive law clips the PD on top, the plan must not need it)."""
    leg = load_leg_description(Path(summary["leg_description"]))
    envelopes = (leg.hip_actuator.envelope, leg.knee_actuator.envelope)
    sent = commanded_trajectories(Path(summary["bag"]))
    jumps = [t for t in sent if t.point_count > 30]
    assert jumps, "the jump trajectory is in the bag"
    for trajectory in sent:
        for j, envelope in enumerate(envelopes):
            tolerance = 0.006 * envelope.peak_torque_nm + 1e-6
            inside = envelope.contains(
                trajectory.feedforward_nm[:, j], trajectory.velocity_rad_s[:, j], tolerance
            )
            assert np.all(inside), (j, trajectory.feedforward_nm[~inside, j])
        assert np.all(trajectory.kp_nm_per_rad <= 1000.0)


def test_lockstep_jump_in_impedance_mode_within_five_percent_of_the_plan(tmp_path):
    summary = run_jump(tmp_path, "--timing", "lockstep")
    RESULTS["lockstep"] = summary
    assert summary["command_mode"] == "impedance"
    assert summary["thesis_plan"]["tau_max"] == 9.7 and summary["thesis_plan"]["omega_max"] == 37.0
    assert summary["thesis_plan"]["model"] == "knee_extensor"
    check_jump(summary, 0.05)
    check_commanded_torques_inside_the_envelope(summary)
    run = summary["runs"][0]
    assert run["bridge"]["late"] == 0 and run["bridge"]["stale"] == 0


def test_realtime_jumps_twice_in_a_row_like_the_lockstep_run(tmp_path):
    summary = run_jump(tmp_path, "--timing", "realtime", "--jumps", "2")
    # Against the plan 6 %: the lockstep run is -3.8 % (the links' momentum at take-off, which
    # the knee-extensor model ignores) and realtime runs spread -1.3 ... +0.6 % around it
    # (bench_realtime_jump.py; one in 30 runs at -1.33 %, i.e. -5.07 % of the plan). The
    # issue's own measure follows: within 2 % of the lockstep run.
    check_jump(summary, 0.06)
    assert len(summary["runs"]) == 2
    if "lockstep" in RESULTS:
        lockstep = RESULTS["lockstep"]["runs"][0]
        for run in summary["runs"]:
            assert run["apex_m"] == pytest.approx(lockstep["apex_m"], rel=0.02)
            assert run["take_off_velocity_m_s"] == pytest.approx(
                lockstep["take_off_velocity_m_s"], rel=0.02)


def test_lockstep_jump_in_effort_mode(tmp_path):
    summary = run_jump(tmp_path, "--timing", "lockstep", "--command-mode", "effort")
    assert summary["command_mode"] == "effort"
    check_jump(summary, 0.05, commanded=False)


def test_realistic_stand_jumps_the_detailed_plan_of_the_service(tmp_path):
    pytest.importorskip("qddleg_core.optimisation.detailed_leg")
    summary = run_jump(tmp_path, "--stand", "realistic")
    assert summary["planner"] == "detailed_leg"
    assert summary["thesis_plan"]["model"] == "detailed_leg"
    assert summary["leg_description"] == str(config_path("leg.yaml"))
    # issue 13: the detailed plan's predicted apex (from its info on the wire) within 3 %
    # (measured +0.07 %: 0.9131 m against 0.9125 m)
    check_jump(summary, 0.03)
    check_commanded_torques_inside_the_envelope(summary)


def test_lockstep_jump_to_a_target_apex(tmp_path):
    """Issue 13: ``--target-apex 0.6`` plans the least-heat jump to 0.6 m; the carriage's
    measured apex is within 5 % of the target."""
    summary = run_jump(tmp_path, "--timing", "lockstep", "--target-apex", "0.6")
    assert summary["target_apex_m"] == 0.6
    assert summary["thesis_plan"]["target_apex_m"] == 0.6
    assert summary["predicted"]["apex_m"] == pytest.approx(0.6, abs=1e-6)
    check_jump(summary, 0.05)
    for run in summary["runs"]:
        assert run["apex_m"] == pytest.approx(0.6, rel=0.05)
