"""The hardware backend and the hardware bridge node with simulated MIT drives + fake Net F/T."""

from __future__ import annotations

import itertools
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import CONFIG, REPO, ros_env, spin_until, wait_for

from qddleg_core.backend import ActuatorSetpoint
from qddleg_core.devices.fake_netft import FakeNetFt, FakeNetFtConfig
from qddleg_core.devices.hardware_backend import (
    create_backend,
    ground_reaction,
    rotation_rpy,
    standing_pose,
)
from qddleg_core.kinematics import foot_position
from qddleg_core.leg import load_leg_description
from qddleg_core.records import HealthStatus

LEG = load_leg_description()
_channels = itertools.count()


def effort(hip_nm: float, knee_nm: float) -> ActuatorSetpoint:
    zeros = np.zeros(2)
    return ActuatorSetpoint(zeros, zeros, zeros, zeros, np.array([hip_nm, knee_nm]))


def run(backend, setpoint: ActuatorSetpoint, duration_s: float) -> None:
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        backend.advance(0.001, setpoint)
        time.sleep(0.001)


def run_until(backend, setpoint: ActuatorSetpoint, done, timeout_s: float) -> bool:
    """Cycle at about 1 kHz until ``done()`` (checked every 10 cycles) or ``timeout_s``: a loaded
    host cycles less often and the held leg takes longer to settle."""
    deadline = time.monotonic() + timeout_s
    cycles = 0
    while time.monotonic() < deadline:
        backend.advance(0.001, setpoint)
        time.sleep(0.001)
        cycles += 1
        if cycles % 10 == 0 and done():
            return True
    return bool(done())


def status(backend, suffix: str) -> HealthStatus:
    return next(s for s in backend.health() if s.name.endswith(suffix))


@pytest.fixture
def rig():
    made = []

    def _make(fake_config: FakeNetFtConfig | None = None, **parameters):
        fake = FakeNetFt(fake_config or FakeNetFtConfig(port=0)).start()
        values = {"can_interface": "virtual", "can_channel": f"hw_{next(_channels)}_"
                  f"{time.monotonic_ns()}", "simulate_motors": True, "netft_port": fake.port,
                  "motor_reply_timeout_s": 0.05, **parameters}
        backend = create_backend(values, LEG)
        made.append((backend, fake))
        return backend, fake

    yield _make
    for backend, fake in made:
        backend.close()
        fake.stop()


def test_ground_reaction_transform() -> None:
    # upright sensor: the foot pressing down reads Fz < 0; the ground pushes the foot up
    force, torque = ground_reaction(np.array([0, 0, -6.0]), np.zeros(3), np.eye(3), np.zeros(3))
    assert force == pytest.approx([0, 0, 6.0]) and torque == pytest.approx([0, 0, 0])
    # sensor mounted upside down (roll pi), 5 cm ahead of the ground origin
    rotation = rotation_rpy(np.pi, 0.0, 0.0)
    force, torque = ground_reaction(np.array([1.0, 0, 6.0]), np.zeros(3), rotation,
                                    np.array([0.05, 0.0, 0.0]))
    assert force == pytest.approx([-1.0, 0.0, 6.0])
    # moment of the ground force F = (-1, 0, 6) at (0.05, 0, 0): r x F = (0, -0.3, 0)
    assert torque == pytest.approx([0.0, -0.3, 0.0])


def test_backend_state_wrench_and_commanded_torque(rig) -> None:
    backend, _ = rig()
    run(backend, effort(0.0, 0.0), 0.1)
    state, wrench = backend.read()
    q_stand = standing_pose(LEG)
    # the drives read zero at the standing pose: joint angles and kinematic rail height
    assert state.position[1:] == pytest.approx(q_stand, abs=0.01)
    assert state.position[0] == pytest.approx(LEG.stand_height_m, abs=0.003)
    assert wrench.frame_id == "ground" and wrench.force[2] == pytest.approx(6.47, abs=1e-4)
    assert status(backend, "rail").level == HealthStatus.OK  # foot loaded
    run(backend, effort(0.0, 0.3), 0.15)
    moved, _ = backend.read()
    assert moved.position[2] - state.position[2] > 0.05
    assert moved.effort[2] == pytest.approx(0.3, abs=0.01)
    _, z = foot_position(moved.position[1], moved.position[2], 0.12, 0.12)
    assert moved.position[0] == pytest.approx(-z)
    assert status(backend, "motors").level == HealthStatus.OK


def test_backend_silent_motor_and_lost_stream(rig) -> None:
    backend, fake = rig(FakeNetFtConfig(port=0, stop_after_s=0.2),
                        sim_motor_silent_after_s=[0.0, 0.15])
    run(backend, effort(0.0, 0.0), 0.35)
    motors = status(backend, "motors")
    assert motors.level == HealthStatus.ERROR and "knee" in motors.message
    ft = status(backend, "force/torque")
    assert ft.level == HealthStatus.ERROR and "stale" in ft.message
    sim = backend.simulator
    with sim.lock:  # every drive commanded damping (kp 0, tau 0, kd > 0) after the fault
        hip = sim.drives[1].command
    assert hip.kp == 0.0 and hip.kd > 0.0
    backend.close()
    with sim.lock:
        assert not sim.drives[1].enabled  # exit motor mode reached the drive


def test_backend_survives_garbage(rig) -> None:
    backend, fake = rig(FakeNetFtConfig(port=0, garbage_every=5), sim_garbage_rate_hz=200.0)
    run(backend, effort(0.0, 0.0), 0.1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk:
        for payload in (b"", b"\x12\x34", bytes(40), bytes(35)):
            junk.sendto(payload, ("127.0.0.1", backend.ft.local_port))
    run(backend, effort(0.0, 0.0), 0.1)
    assert backend.motors.malformed_frames + backend.motors.unknown_frames > 5
    assert backend.ft.malformed > 5
    assert backend.motors.fault is None
    state, wrench = backend.read()
    assert np.all(np.isfinite(state.position)) and np.all(np.isfinite(wrench.force))


def test_bad_parameters_raise_value_error() -> None:
    with pytest.raises(ValueError, match="virtual"):
        create_backend({"can_interface": "socketcan", "simulate_motors": True}, LEG)
    with pytest.raises(ValueError, match="motor model"):
        create_backend({"can_interface": "virtual", "motor_models": ["AK99"]}, LEG)
    with pytest.raises(ValueError, match="multicast"):
        create_backend({"can_interface": "udp_multicast", "netft_enabled": False}, LEG)


# --- the node ------------------------------------------------------------------------------


def _level_of(diagnostics: list, suffix: str) -> int | None:
    for array in reversed(diagnostics):
        for entry in array.status:
            if entry.name.endswith(suffix):
                return entry.level[0] if isinstance(entry.level, bytes) else entry.level
    return None


def _subscribe(ros_node):
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from qddleg_msgs_py import names, qos

    states: list = []
    wrenches: list = []
    diagnostics: list = []
    ros_node.create_subscription(JointState, names.JOINT_STATES_TOPIC,
                                 lambda m: states.append((time.monotonic(), m)), qos.STATE_QOS)
    ros_node.create_subscription(WrenchStamped, names.WRENCH_TOPIC, wrenches.append,
                                 qos.STATE_QOS)
    ros_node.create_subscription(DiagnosticArray, names.DIAGNOSTICS_TOPIC, diagnostics.append,
                                 qos.STATUS_QOS)
    return states, wrenches, diagnostics


SIM_ARGS = ("--ros-args", "--params-file", "config/hardware_bridge_sim.yaml")


@pytest.mark.parametrize("name", ["hardware_bridge.yaml", "hardware_bridge_sim.yaml",
                                  "hardware_bridge_cia402_sim.yaml"])
def test_config_files_hold_only_valid_declared_parameters(name: str) -> None:
    import yaml

    from qddleg_ros.backends import HARDWARE_PARAMETERS
    from qddleg_ros.leg_bridge_node import common_parameters

    values = yaml.safe_load((CONFIG / name).read_text())["hardware_bridge"]["ros__parameters"]
    specs = {spec.name: spec for spec in common_parameters("hardware") + HARDWARE_PARAMETERS}
    unknown = set(values) - set(specs) - {"backend"}
    assert not unknown
    for key, value in values.items():
        if key in specs:
            assert specs[key].check(value) is None, (key, value)
    assert {spec.name for spec in HARDWARE_PARAMETERS} <= set(values)


@pytest.mark.ros
@pytest.mark.slow
def test_hardware_bridge_node_streams_moves_and_flags_a_lost_stream(start_node, ros_node) -> None:
    from std_msgs.msg import Header
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    from qddleg_msgs_py import names, qos

    fake = FakeNetFt(FakeNetFtConfig(port=0, garbage_every=50)).start()
    stopped = False
    try:
        node = start_node("hardware-bridge", *SIM_ARGS, "-p", f"netft_port:={fake.port}",
                          "-p", "sim_garbage_rate_hz:=50.0", "-p", "netft_stale_timeout_s:=0.5")
        states, wrenches, diagnostics = _subscribe(ros_node)
        command_pub = ros_node.create_publisher(JointTrajectory, names.JOINT_TRAJECTORY_TOPIC,
                                                qos.COMMAND_QOS)
        heartbeat_pub = ros_node.create_publisher(Header, names.CONTROLLER_HEARTBEAT_TOPIC,
                                                  qos.COMMAND_QOS)
        assert spin_until(ros_node, lambda: len(states) > 50, 30.0), node.output()
        # rate over one second of wall time
        states.clear()
        spin_until(ros_node, lambda: False, 1.0)
        rate_hz = (len(states) - 1) / (states[-1][0] - states[0][0])
        print(f"joint_states rate {rate_hz:.0f} Hz")
        # nominally 1 kHz (979 Hz measured on an idle machine); a loose bound so a loaded CI
        # machine does not fail it -- bench/bench_hardware.py measures the timing
        assert rate_hz > 100.0, rate_hz
        assert len(wrenches) > 50
        assert wrenches[-1].header.frame_id == "ground"
        assert wrenches[-1].wrench.force.z == pytest.approx(6.47, abs=1e-3)
        assert list(states[-1][1].name) == ["rail", "hip", "knee"]
        knee_before = states[-1][1].position[2]
        hip_before = states[-1][1].position[1]
        # publish until the knee has moved (discovery of our publisher by the bridge may take
        # a moment on a loaded machine; messages before it are lost)
        assert wait_for(lambda: command_pub.get_subscription_count() > 0, 5.0)
        # a third party's effort-only trajectory for the knee alone (the hip gets no torque),
        # started on receipt and held, kept alive by heartbeats
        command = JointTrajectory(joint_names=["knee"])
        command.points = [JointTrajectoryPoint(effort=[0.2])]
        command_pub.publish(command)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and states[-1][1].position[2] - knee_before < 0.05:
            heartbeat_pub.publish(Header())
            spin_until(ros_node, lambda: False, 0.01)
        knee_after = states[-1][1].position[2]
        assert knee_after - knee_before > 0.05, (knee_before, knee_after, node.output())
        assert abs(states[-1][1].position[1] - hip_before) < 0.05  # the hip stays
        # garbage on both links was counted (WARN at most), never fatal
        assert spin_until(ros_node, lambda: _level_of(diagnostics, "force/torque") == 1
                          and _level_of(diagnostics, "motors") == 1, 5.0)
        # the F/T stream is lost: flagged ERROR (stale), the bridge keeps running
        fake.stop()
        stopped = True
        assert spin_until(ros_node, lambda: _level_of(diagnostics, "force/torque") == 2, 5.0)
        assert node.alive()
    finally:
        if not stopped:
            fake.stop()
    assert node.stop() == 0, node.output()


@pytest.mark.ros
@pytest.mark.slow
def test_hardware_bridge_node_silent_motor_trips_the_fault(start_node, ros_node) -> None:
    node = start_node("hardware-bridge", *SIM_ARGS, "-p", "netft_enabled:=false",
                      "-p", "sim_motor_silent_after_s:=[0.0, 0.5]")
    states, _, diagnostics = _subscribe(ros_node)
    assert spin_until(ros_node, lambda: _level_of(diagnostics, "motors") == 2, 30.0), \
        node.output()
    message = next(e.message for a in reversed(diagnostics) for e in a.status
                   if e.name.endswith("motors"))
    assert "knee" in message and ("damping" in message or "zero torque" in message)
    assert states and node.alive()
    assert node.stop() == 0, node.output()


def test_foot_contact_diagnostic_is_the_shared_detector(rig) -> None:
    """The rail diagnostic's foot_contact comes from the one ContactDetector with the
    controller's thresholds (hysteresis: 1.5 N, between off 1 N and on 2 N, still counts as
    contact for a foot that starts loaded; a single 2 N threshold said "unloaded")."""
    from qddleg_core.contact import ContactDetector

    backend, _ = rig(FakeNetFtConfig(port=0, weight_n=1.5))
    run(backend, effort(0.0, 0.0), 0.1)
    assert isinstance(backend.contact, ContactDetector)
    rail = status(backend, "rail")
    assert dict(rail.values)["foot_contact"] == "True" and rail.level == HealthStatus.OK
    # the thresholds are the parameters': 6.47 N of weight under off 7 N is no contact
    backend, _ = rig(contact_on_n=10.0, contact_off_n=7.0)
    run(backend, effort(0.0, 0.0), 0.1)
    rail = status(backend, "rail")
    assert dict(rail.values)["foot_contact"] == "False" and rail.level == HealthStatus.WARN
    with pytest.raises(ValueError, match="contact_off_n"):
        rig(contact_on_n=1.0, contact_off_n=2.0)


def test_hardware_bridge_refuses_lockstep() -> None:
    """A real leg moves on the wall clock: lockstep is refused at start, with the reason."""
    result = subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", "hardware-bridge", *SIM_ARGS,
         "-p", "timing:=lockstep"],
        cwd=REPO, capture_output=True, text=True, timeout=60, env=ros_env(),
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert "lockstep needs a simulated backend" in result.stderr
    assert "Traceback" not in result.stderr


def test_envelope_cut_lowers_the_feedforward_the_drive_gets(rig) -> None:
    """Where the envelope clips the drive law, the backend lowers the feed-forward it sends
    by the cut, so the drive's own PD at the measured state gives the clipped torque (without
    the cut the drive would apply the whole 15 N m its PD and feed-forward ask for)."""
    backend, _ = rig()
    q_stand = np.array(standing_pose(LEG))
    envelope = LEG.knee_actuator.envelope
    setpoint = ActuatorSetpoint(q_stand + np.array([0.0, 0.05]), np.zeros(2),
                                np.array([0.0, 200.0]), np.zeros(2), np.array([0.0, 5.0]))
    backend.advance(0.001, setpoint)  # one cycle, the leg still at rest
    q = backend.motors.positions()
    requested_knee = 5.0 + 200.0 * (q_stand[1] + 0.05 - q[1])
    assert backend.requested_torque_nm[1] == pytest.approx(requested_knee, abs=0.5)
    limit = envelope.torque_limit_nm(requested_knee, float(backend.motors.velocities()[1]))
    assert requested_knee > limit + 2.0  # the envelope cuts
    assert backend.applied_torque_nm[1] == pytest.approx(limit)
    # what the simulated drive computed from the frame it received (12-bit torque quantum)
    assert backend.motors.torques()[1] == pytest.approx(limit, abs=0.1)


CIA402_SIM_ARGS = ("--ros-args", "--params-file", "config/hardware_bridge_cia402_sim.yaml")


CIA402_HOLD_GAINS = ((5.0, 5.0), (0.15, 0.15))
"""kp (N m/rad), kd (N m s/rad) of the hold on simulated CiA 402 drives. The host computes the
PD and a drive holds its target torque until the next SYNC: with the joints' 1.8e-3 kg m^2 this
zero-order hold is stable for cycle gaps below 24 ms (zeta 0.79), where kp 30, kd 0.8 was stable
only below 4.5 ms (a fresh clone's loaded run diverged with those, at 26 rad/s)."""


def test_backend_with_cia402_drives_holds_a_pose_and_trips_on_emcy(rig) -> None:
    """drive_families cia402: simulated CiA 402 drives behind the same backend; the DriveLaw's
    torque goes out as target torque; an EMCY trips damping then quick stop; reset enables."""
    backend, _ = rig(drive_families=["cia402", "cia402"], netft_enabled=False,
                     sim_cia402_fault_after_s=[0.0, 2.0])
    q_stand = np.array(standing_pose(LEG))
    target = q_stand + np.array([0.08, -0.06])
    kp, kd = CIA402_HOLD_GAINS
    hold = ActuatorSetpoint(target, np.zeros(2), np.array(kp), np.array(kd), np.zeros(2))
    # held within 1 cm and slow (settled, not passing through) well before the knee's fault
    settled = run_until(backend, hold, lambda: np.max(np.abs(
        backend.read()[0].position[1:] - target)) < 0.01 and np.max(np.abs(
            backend.read()[0].velocity[1:])) < 0.05, 1.8)
    state, _ = backend.read()
    assert settled, (state.position[1:], target, state.velocity[1:])
    assert status(backend, "motors").level != HealthStatus.ERROR, status(backend, "motors")
    # the knee drive faults 2 s after its first SYNC
    run_until(backend, hold, lambda: status(backend, "motors").level == HealthStatus.ERROR, 4.0)
    motors = status(backend, "motors")
    assert motors.level == HealthStatus.ERROR and "EMCY" in motors.message, motors.message
    backend.reset()
    run(backend, hold, 0.3)
    assert backend.motors.fault is None and status(backend, "motors").level != HealthStatus.ERROR
    backend.close()
    assert all(d.state == "SWITCH ON DISABLED" for d in backend.simulator.drives.values())


def test_mixed_drive_families_refused() -> None:
    with pytest.raises(ValueError, match="one family"):
        create_backend({"can_interface": "virtual", "drive_families": ["mit", "cia402"]}, LEG)
    with pytest.raises(ValueError, match="unknown family"):
        create_backend({"can_interface": "virtual", "drive_families": ["ethercat"]}, LEG)


@pytest.mark.ros
@pytest.mark.slow
def test_hardware_bridge_node_on_cia402_drives_holds_a_pose(start_node, ros_node) -> None:
    """config/hardware_bridge_cia402_sim.yaml: the bridge publishes joint states and holds a
    commanded pose on simulated CiA 402 drives."""
    from std_msgs.msg import Header
    from trajectory_msgs.msg import JointTrajectory

    from qddleg_core.trajectory import SetpointTrajectory
    from qddleg_msgs_py import names, qos
    from qddleg_msgs_py.conversions import setpoint_trajectory_to_msg

    node = start_node("hardware-bridge", *CIA402_SIM_ARGS, "-p", "netft_enabled:=false")
    states, _, diagnostics = _subscribe(ros_node)
    command_pub = ros_node.create_publisher(JointTrajectory, names.JOINT_TRAJECTORY_TOPIC,
                                            qos.COMMAND_QOS)
    heartbeat_pub = ros_node.create_publisher(Header, names.CONTROLLER_HEARTBEAT_TOPIC,
                                              qos.COMMAND_QOS)
    assert spin_until(ros_node, lambda: len(states) > 50, 30.0), node.output()
    assert list(states[-1][1].name) == ["rail", "hip", "knee"]
    start = np.array(states[-1][1].position[1:])
    assert start == pytest.approx(standing_pose(LEG), abs=0.01)
    target = start + np.array([0.1, -0.1])
    assert wait_for(lambda: command_pub.get_subscription_count() > 0, 5.0)
    hold = setpoint_trajectory_to_msg(SetpointTrajectory.hold(target, *CIA402_HOLD_GAINS))
    deadline = time.monotonic() + 10.0
    sent = 0
    while time.monotonic() < deadline and np.max(np.abs(
            np.array(states[-1][1].position[1:]) - target)) > 0.01:
        if sent % 25 == 0:  # again until it moves: one sent before discovery is lost
            command_pub.publish(hold)
        sent += 1
        heartbeat_pub.publish(Header())
        spin_until(ros_node, lambda: False, 0.02)
    for _ in range(25):  # held for half a second more
        heartbeat_pub.publish(Header())
        spin_until(ros_node, lambda: False, 0.02)
    commands = [e.message for a in diagnostics[-1:] for e in a.status]
    assert np.array(states[-1][1].position[1:]) == pytest.approx(target, abs=0.01), (
        commands, node.output())
    assert spin_until(ros_node, lambda: _level_of(diagnostics, "motors") is not None, 5.0)
    assert _level_of(diagnostics, "motors") != 2, node.output()
    assert node.alive()
    assert node.stop() == 0, node.output()
