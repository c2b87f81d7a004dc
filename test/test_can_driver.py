"""CAN motor driver on python-can's virtual bus against simulated MIT drives."""

from __future__ import annotations

import itertools
import math
import time

import can
import numpy as np
import pytest

from qddleg_core.devices import can_driver as cd
from qddleg_core.devices import mit_protocol as mit

PRESETS = mit.load_mit_presets()
GR = 23.3594
_channels = itertools.count()


def make_rig(reply_format: str = "cubemars", silent_after_s: float = 0.0,
             timeout_s: float = 0.05, directions=(1.0, -1.0), offsets=(0.0, 0.3),
             threaded: bool = False):
    """Host + two simulated drives; pumped (served synchronously by run()) unless threaded."""
    channel = f"test_can_driver_{time.monotonic_ns()}_{next(_channels)}"
    ranges = PRESETS["thesis_bldc"]
    joints = [
        cd.JointMotorConfig("hip", 1, ranges, directions[0], offsets[0], GR),
        cd.JointMotorConfig("knee", 2, ranges, directions[1], offsets[1], GR),
    ]
    drives = [
        cd.SimulatedMitDrive(1, ranges, inertia_kg_m2=2e-5, reply_format=reply_format),
        cd.SimulatedMitDrive(2, ranges, inertia_kg_m2=2e-5, reply_format=reply_format,
                             silent_after_s=silent_after_s),
    ]
    drives[1].theta_rad = 0.3  # the knee drive sits at its zero offset: joint angle 0
    sim = cd.SimulatedMotorBus(cd.open_bus("virtual", channel), drives)
    if threaded:
        sim.start()
    host = cd.MotorBus(cd.open_bus("virtual", channel), joints, reply_timeout_s=timeout_s,
                       fault_damping_kd=0.2, fault_damping_duration_s=0.3)
    host.test_pump = None if threaded else sim  # type: ignore[attr-defined]
    return host, sim, drives


def wait_until(predicate, timeout_s: float = 2.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not predicate():
        time.sleep(0.005)
    return bool(predicate())


def run(host: cd.MotorBus, duration_s: float, setpoint, period_s: float = 0.001) -> None:
    pump = getattr(host, "test_pump", None)
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        if pump is not None:
            pump.pump()
        host.poll()
        host.command(*setpoint)
        if pump is not None:
            pump.pump()
        time.sleep(period_s)
    if pump is not None:
        pump.pump()
    host.poll()


@pytest.fixture
def rig():
    made = []

    def _make(**kwargs):
        parts = make_rig(**kwargs)
        made.append(parts)
        return parts

    yield _make
    for host, sim, _ in made:
        host.shutdown()
        host.bus.shutdown()
        sim.stop()


def test_joint_mapping_and_gain_scaling_derivation() -> None:
    ranges = PRESETS["thesis_bldc"]
    joint = cd.JointMotorConfig("knee", 2, ranges, -1.0, 0.7, GR)
    q, qd, tau = 0.4, -2.0, 3.0
    theta, omega = joint.motor_position(q), joint.motor_velocity(qd)
    assert joint.joint_position(theta) == pytest.approx(q)
    assert joint.joint_velocity(omega) == pytest.approx(qd)
    assert joint.joint_torque(joint.motor_torque(tau)) == pytest.approx(tau)
    # The drive's PD law with scaled gains, mapped to the joint, equals the joint law.
    kp, kd, q_des, qd_des, q_now, qd_now = 40.0, 0.8, 0.5, 1.0, 0.45, 0.2
    kp_m, kd_m = joint.motor_gain(kp), joint.motor_gain(kd)
    tau_m = (joint.motor_torque(tau) + kp_m * (joint.motor_position(q_des)
             - joint.motor_position(q_now)) + kd_m * (joint.motor_velocity(qd_des)
             - joint.motor_velocity(qd_now)))
    expected = tau + kp * (q_des - q_now) + kd * (qd_des - qd_now)
    assert joint.joint_torque(tau_m) == pytest.approx(expected)


def test_open_bus_refuses_multicast() -> None:
    with pytest.raises(ValueError, match="multicast"):
        cd.open_bus("udp_multicast", "239.0.0.1")
    with pytest.raises(ValueError):
        cd.open_bus("no_such_interface", "x")


def test_enter_motor_mode_and_commanded_torque_moves_the_joint(rig) -> None:
    # the asynchronous variant: drives answer from their own thread
    host, sim, drives = rig(threaded=True, timeout_s=0.5)
    host.enable()
    assert wait_until(lambda: all(d.enabled for d in drives))
    # 2 N m at the knee joint, effort mode: kp = kd = 0
    run(host, 0.2, ([0, 0], [0, 0], [0, 0], [0, 0], [0.0, 2.0]))
    assert host.fault is None
    with sim.lock:
        # the knee drive received the torque divided by the gear, with direction -1
        assert drives[1].command.kp == 0.0 and drives[1].command.kd == 0.0
        assert drives[1].command.torque_nm == pytest.approx(-2.0 / GR, abs=1.2 / 4095)
        omega = drives[1].omega_rad_s
    assert omega < -1.0  # rotor spins negative
    assert host.velocities()[1] > 0.05  # joint spins positive (direction -1)
    assert host.positions()[1] > 0.0
    assert host.torques()[1] == pytest.approx(2.0, abs=GR * 1.2 / 4095 + 1e-9)
    # hip only drifts from the half-LSB zero-torque offset of the 12-bit field
    assert abs(host.positions()[0]) < 0.1 * host.positions()[1]
    assert host.status[1].temperature_c == pytest.approx(30.0)


def test_impedance_mode_holds_a_position_through_the_drive(rig) -> None:
    host, sim, drives = rig(reply_format="classic")
    host.enable()
    run(host, 0.4, ([0.2, 0.1], [0, 0], [30.0, 30.0], [0.5, 0.5], [0, 0]))
    assert host.fault is None
    assert host.positions() == pytest.approx([0.2, 0.1], abs=0.01)
    with sim.lock:
        assert drives[0].command.kp == pytest.approx(30.0 / GR**2, abs=5.0 / 4095)
        assert drives[0].command.kd == pytest.approx(0.5 / GR**2, abs=0.05 / 4095)
    assert host.host_pd_cycles == 0
    assert math.isnan(host.status[0].temperature_c)  # classic replies carry no temperature


def test_position_beyond_the_field_falls_back_to_host_pd_and_unwraps(rig) -> None:
    host, _, _ = rig()
    host.enable()
    # 1.0 rad at the joint is 23.4 rad at the rotor: beyond +-12.5 rad of the MIT field.
    run(host, 0.8, ([1.0, 0.0], [0, 0], [20.0, 20.0], [0.4, 0.4], [0, 0]))
    assert host.fault is None
    assert host.host_pd_cycles > 0
    assert host.positions()[0] == pytest.approx(1.0, abs=0.02)
    assert host.status[0].turns == 1


def test_silent_motor_trips_damping_then_zero_torque(rig) -> None:
    host, sim, drives = rig(silent_after_s=0.1, timeout_s=0.03)
    host.enable()
    deadline = time.monotonic() + 1.0
    while host.fault is None and time.monotonic() < deadline:
        run(host, 0.002, ([0, 0], [0, 0], [0, 0], [0, 0], [1.0, 1.0]))
    assert host.fault is not None and "knee" in host.fault
    run(host, 0.01, ([0, 0], [0, 0], [0, 0], [0, 0], [1.0, 1.0]))
    health = host.health("motors")
    assert health.level == health.ERROR and "damping" in health.message
    with sim.lock:
        assert drives[0].command.kd == pytest.approx(0.2 / GR**2, abs=0.05 / 4095)
        assert drives[0].command.torque_nm == pytest.approx(0.0, abs=1.2 / 4095)
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and "zero torque" not in host.health("motors").message:
        run(host, 0.02, ([0, 0], [0, 0], [0, 0], [0, 0], [1.0, 1.0]))
    run(host, 0.01, ([0, 0], [0, 0], [0, 0], [0, 0], [1.0, 1.0]))
    with sim.lock:
        assert drives[0].command.kd == 0.0
        assert drives[0].command.torque_nm == pytest.approx(0.0, abs=1.2 / 4095)
    assert "zero torque" in host.health("motors").message


def test_drive_error_code_trips_the_fault(rig) -> None:
    host, sim, drives = rig()
    host.enable()
    with sim.lock:
        drives[0].error_code = 1
    run(host, 0.05, ([0, 0], [0, 0], [0, 0], [0, 0], [0, 0]))
    assert host.fault is not None and "over temperature" in host.fault


def test_garbage_frames_are_counted_not_fatal(rig) -> None:
    host, sim, _ = rig()
    host.enable()
    garbage = [
        can.Message(arbitration_id=0, data=bytes([1, 2]), is_extended_id=False),
        can.Message(arbitration_id=0, data=bytes([9, 0, 0, 0, 0, 0, 0, 0]), is_extended_id=False),
        can.Message(arbitration_id=0x1FFFFFFF, data=bytes(8), is_extended_id=True),
        can.Message(arbitration_id=0, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0, data=bytes([2, 1, 2, 3, 4, 5, 6]), is_extended_id=False),
    ]
    for message in garbage:
        sim.bus.send(message)
    run(host, 0.05, ([0, 0], [0, 0], [0, 0], [0, 0], [0, 0]))
    assert host.malformed_frames >= 2  # wrong lengths from known drives
    assert host.unknown_frames >= 3
    assert host.fault is None
    assert host.health("motors").level == 1


def test_shutdown_sends_exit_motor_mode_to_every_motor(rig) -> None:
    host, sim, drives = rig()
    channel = host.bus.channel_id
    listener = cd.open_bus("virtual", channel)
    try:
        host.enable()
        host.shutdown()
        sim.pump()
        seen = []
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and len(seen) < 10:
            message = listener.recv(timeout=0.05)
            if message is None:
                break
            seen.append((message.arbitration_id, bytes(message.data)))
        exits = {arb for arb, data in seen if data == mit.EXIT_MOTOR_MODE}
        assert exits == {1, 2}, (channel, seen)
        assert ({arb for arb, data in seen if data == mit.ENTER_MOTOR_MODE}) == {1, 2}
    finally:
        listener.shutdown()
    time.sleep(0.02)
    assert not any(d.enabled for d in drives)


def test_simulated_drive_pd_law_matches_analytic_spring() -> None:
    """Undamped drive PD on a rotor: theta(t) = A cos(sqrt(kp/J) t)."""
    ranges = PRESETS["AK80-9"]
    drive = cd.SimulatedMitDrive(1, ranges, inertia_kg_m2=1e-3, viscous_nm_s_per_rad=0.0)
    drive.handle(mit.ENTER_MOTOR_MODE, 0.0)
    drive.theta_rad = 0.5
    drive.command = mit.MitCommand(0.0, 0.0, 2.0, 0.0, 0.0)
    omega_n = np.sqrt(2.0 / 1e-3)
    for k in range(1, 6):
        drive.step(0.01, max_step_s=1e-5)
        assert drive.theta_rad == pytest.approx(0.5 * np.cos(omega_n * 0.01 * k), abs=2e-3)


def test_a_host_that_pauses_does_not_make_the_drives_look_silent(rig) -> None:
    host, _, _ = rig(timeout_s=0.03)
    host.enable()
    run(host, 0.05, ([0, 0], [0, 0], [0, 0], [0, 0], [0, 0]))
    time.sleep(0.1)  # no frames sent for > 3 timeouts: the drives had nothing to answer
    host.poll()
    assert host.fault is None
    run(host, 0.05, ([0, 0], [0, 0], [0, 0], [0, 0], [0, 0]))
    assert host.fault is None


def test_the_motor_bus_owns_its_bus_as_a_context_manager_and_closes_it_once():
    """Leaving the block sends exit motor mode to every drive (seen on the bus by another
    node) and shuts the bus down; close() again does nothing."""
    channel = f"test_can_driver_ctx_{time.monotonic_ns()}"
    ranges = PRESETS["thesis_bldc"]
    joints = [cd.JointMotorConfig("hip", 1, ranges, 1.0, 0.0, GR),
              cd.JointMotorConfig("knee", 2, ranges, 1.0, 0.0, GR)]
    observer = can.Bus(interface="virtual", channel=channel)
    bus = cd.open_bus("virtual", channel)
    shutdowns = []
    original = bus.shutdown
    bus.shutdown = lambda: (shutdowns.append(1), original())[1]  # type: ignore[method-assign]
    try:
        with cd.MotorBus(bus, joints) as motors:
            assert not motors.enabled
        frames = []
        while (message := observer.recv(timeout=0.2)) is not None:
            frames.append((message.arbitration_id, bytes(message.data)))
        assert (1, mit.EXIT_MOTOR_MODE) in frames and (2, mit.EXIT_MOTOR_MODE) in frames
        assert shutdowns == [1]
        motors.close()
        assert shutdowns == [1]  # closed once
    finally:
        observer.shutdown()
