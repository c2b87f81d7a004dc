"""Hardware-in-the-loop stand: the pybullet leg behind the real device interfaces.

Unit tests of the plant seam (a drive's own torque reaches its joint through the gear ratio,
the replies report the joint through the gear, no energy is created, the simulated Net F/T
streams the ground force through the mounting transform, the rail encoder), the same seam
with CiA 402 drives, and ``qddleg jump --stand hil`` end to end against the same plan on the
sim stand, with MIT and with CiA 402 drives.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, ros_env

from qddleg_core.backend import ActuatorSetpoint
from qddleg_core.devices import cia402
from qddleg_core.devices.hardware_backend import (
    ground_reaction,
    rotation_rpy,
    sensor_reading,
    standing_pose,
)
from qddleg_core.leg import config_path, load_leg_description
from qddleg_core.records import HealthStatus

LEG = load_leg_description(config_path("leg_knee_extensor.yaml"))
_channels = itertools.count()


@pytest.fixture
def hil():
    from qddleg_core.simulation.hil import create_backend

    made = []

    def _make(**parameters):
        values = {"can_interface": "virtual", "simulate_motors": True, "timing": "lockstep",
                  "can_channel": f"hil_{next(_channels)}_{time.monotonic_ns()}",
                  "netft_calibration": "check", **parameters}
        backend = create_backend(values, parameters.pop("leg", LEG))
        made.append(backend)
        return backend

    yield _make
    for backend in made:
        backend.close()


def hold_stand(kp: float = 30.0, kd: float = 0.5) -> ActuatorSetpoint:
    q0 = np.array(standing_pose(LEG))
    return ActuatorSetpoint(q0, np.zeros(2), np.full(2, kp), np.full(2, kd), np.zeros(2))


def test_sensor_reading_inverts_ground_reaction() -> None:
    rotation = rotation_rpy(np.pi, 0.1, -0.4)
    origin = np.array([0.05, -0.01, 0.02])
    force, torque = np.array([1.0, -0.5, 6.0]), np.array([0.01, 0.2, -0.03])
    reading = sensor_reading(force, torque, rotation, origin)
    back = ground_reaction(reading[0], reading[1], rotation, origin)
    assert back[0] == pytest.approx(force) and back[1] == pytest.approx(torque)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_drive_torque_reaches_the_joint_through_the_gear(hil, direction) -> None:
    backend = hil(motor_directions=[direction, direction])
    plant = backend.plant
    hold = hold_stand()
    setpoint = ActuatorSetpoint(hold.position_rad, hold.velocity_rad_s, hold.kp_nm_per_rad,
                                hold.kd_nm_s_per_rad, np.array([0.05, 0.2]))
    for _ in range(20):
        backend.advance(0.001, setpoint)
    start_q = plant.stand.joint_positions_velocities()[0][1:]
    plant.advance(plant.stand.dt_s)  # one physics step under the command the drives hold now
    for i, joint in enumerate(backend.motors.joints):
        drive = plant.drives[i]
        # what the drive decided (its MIT law at the step's state, motor side) x d GR is the
        # torque on the joint
        expected = direction * joint.gear_ratio * drive.torque_nm()
        assert abs(expected) > 0.01
        assert plant.drive_torque_nm[i] == pytest.approx(expected, rel=1e-12)
        assert plant.applied_torque_nm[i] == pytest.approx(expected, rel=1e-12)
        assert plant.stand.applied_torque_nm[i] == pytest.approx(expected, rel=1e-12)
        # the feed-forward went out through the codec: within one 12-bit torque LSB
        lsb = (drive.ranges.torque_max_nm - drive.ranges.torque_min_nm) / 4095
        assert direction * drive.command.torque_nm * joint.gear_ratio == pytest.approx(
            [0.05, 0.2][i], abs=joint.gear_ratio * lsb)
        # the gains through GR^2, the state through the mounting
        assert drive.command.kp == pytest.approx(30.0 / joint.gear_ratio**2, rel=2e-3)
        assert drive.theta_rad == pytest.approx(joint.motor_position(float(start_q[i])),
                                                abs=1e-9)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_cia402_drive_torque_reaches_the_joint_through_the_gear(hil, direction) -> None:
    """CiA 402 drives without a rotor (cyclic synchronous torque): the plant applies
    ``d GR torque_nm()`` of each drive -- the target torque it took at the last SYNC."""
    backend = hil(drive_families=["cia402", "cia402"], motor_directions=[direction, direction],
                  netft_enabled=False)
    plant = backend.plant
    drives = plant.drives
    assert all(not drive.rotor for drive in drives)
    assert [drive.node_id for drive in drives] == [j.node_id for j in backend.motors.joints]
    hold = hold_stand()
    setpoint = ActuatorSetpoint(hold.position_rad, hold.velocity_rad_s, hold.kp_nm_per_rad,
                                hold.kd_nm_s_per_rad, np.array([0.05, 0.2]))
    for _ in range(30):  # NMT, state machine walked one transition per cycle
        backend.advance(0.001, setpoint)
    assert all(drive.state == "OPERATION ENABLED" for drive in drives)
    assert backend.motors.fault is None
    start_q = plant.stand.joint_positions_velocities()[0][1:]
    plant.advance(plant.stand.dt_s)  # one physics step under the torque the drives hold now
    for i, joint in enumerate(backend.motors.joints):
        drive = drives[i]
        expected = direction * joint.gear_ratio * drive.torque_nm()
        assert abs(expected) > 0.01
        assert plant.drive_torque_nm[i] == pytest.approx(expected, rel=1e-12)
        assert plant.applied_torque_nm[i] == pytest.approx(expected, rel=1e-12)
        assert plant.stand.applied_torque_nm[i] == pytest.approx(expected, rel=1e-12)
        # the drive's torque is its target torque (per mille of 0x6076), as the host sent it
        assert drive.torque_nm() == pytest.approx(
            drive.values[cia402.TARGET_TORQUE] * drive.rated_torque_nm / 1000.0, rel=1e-12)
        # the state through the mounting (zero offset in counts, gear, direction), and the
        # drive's own step leaves it to the plant
        theta = joint.motor_position(float(start_q[i]))
        assert drive.theta_rad == pytest.approx(theta, abs=1e-9)
        drive.step(0.01)
        assert drive.theta_rad == theta
    # the replies report the simulated joints through the drive's counts
    backend.advance(0.001, setpoint)
    state, _ = backend.read()
    position = plant.stand.joint_positions_velocities()[0]
    counts = backend.motors.joints[0].rad_per_count
    assert state.position[1:] == pytest.approx(position[1:], abs=0.002 + 2 * counts)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_replies_report_the_joint_state_through_the_gear(hil, direction) -> None:
    backend = hil(motor_directions=[direction, direction], joint_zero_at_stand_pose=False,
                  joint_zero_positions_rad=[-2.3, 1.6])
    plant = backend.plant
    # put the simulated leg in the air, moving, and read it back over CAN
    plant.stand.reset((0.3, -2.35, 1.62), (0.0, 1.5, -2.0))
    plant.sync_drives()
    backend.advance(0.0, ActuatorSetpoint.zero_torque())
    state, _ = backend.read()
    position, velocity = plant.stand.joint_positions_velocities()
    gear = backend.motors.joints[1].gear_ratio
    assert state.position[1:] == pytest.approx(position[1:], abs=2 * 25.0 / 65535 / gear)
    assert state.velocity[1:] == pytest.approx(velocity[1:], abs=2 * 2400.0 / 4095 / gear)
    # the zero offset: the drive reads 0 where the joint is at its configured zero
    joint = backend.motors.joints[0]
    assert joint.motor_position(-2.3) == pytest.approx(0.0, abs=1e-12)
    assert plant.drives[0].theta_rad == pytest.approx(joint.motor_position(position[1]))
    # the rail encoder reports the carriage in flight (the kinematic estimate cannot)
    assert state.position[0] == pytest.approx(position[0], abs=1e-5)


def test_no_energy_created_under_damping(hil) -> None:
    """The plant adds no energy: the leg gains at most the drives' work, and under damping
    commanded through the drives that work is negative (a damping torque well above the
    codec's 6.8 mN m joint-side torque LSB, whose half-LSB offsets would otherwise dominate)."""
    backend = hil(netft_enabled=False)
    plant = backend.plant
    stand = plant.stand
    stand.reset((0.45, -2.2, 1.4), (0.5, 3.0, -3.0))  # in the air, joints swinging
    plant.sync_drives()
    law = plant.joint_torques_nm
    work = [0.0]
    last: list = []  # torques and speeds of the previous step: trapezoidal work

    def metered(positions, velocities):
        if last:
            torques, speeds = last.pop()
            work[0] += stand.dt_s * sum(t * 0.5 * (a + b)
                                        for t, a, b in zip(torques, speeds, velocities))
        torques = law(positions, velocities)
        last.append((torques, velocities))
        return torques

    plant.joint_torques_nm = metered
    backend.advance(0.0, ActuatorSetpoint.damping(0.05))  # enable, first command
    start = stand.mechanical_energy_j()
    for _ in range(100):
        backend.advance(0.001, ActuatorSetpoint.damping(0.05))
    metered(*(tuple(v[1:]) for v in stand.joint_positions_velocities()))
    end = stand.mechanical_energy_j()
    assert work[0] < -1e-4  # damping through the drives takes energy out
    assert end < start
    # no more energy than the drives put in (joint stops and the solver only take energy out)
    assert end - start <= work[0] + 2e-5


def test_force_sensor_streams_the_ground_force_through_the_mounting(hil) -> None:
    # sensor mounted upside down and 2 cm ahead: the bridge's transform must undo it
    backend = hil(netft_rpy_rad=[np.pi, 0.0, 0.0], netft_origin_m=[0.02, 0.0, 0.0])
    for _ in range(1500):
        backend.advance(0.001, hold_stand())
    _, wrench = backend.read()
    force, _ = backend.plant.stand.ground_force()
    assert wrench.force[2] == pytest.approx(LEG.total_mass_kg * 9.81, rel=0.02)
    assert wrench.force == pytest.approx(force, abs=0.01)  # 1e6 counts per N, 1 ms old
    assert backend.ft.calibration is not None  # the box's calibration page was read
    assert backend.now_s() == pytest.approx(1.5) and backend.simulates_time
    statuses = {s.name: s for s in backend.health()}
    assert statuses["qddleg hardware: force/torque"].level == HealthStatus.OK
    assert statuses["qddleg hardware: rail"].level == HealthStatus.OK
    # tare with the leg standing zeroes the load (the real client's software bias)
    assert backend.tare()
    for _ in range(5):
        backend.advance(0.001, hold_stand())
    assert abs(backend.read()[1].force[2]) < 0.05


def test_realtime_plant_follows_the_wall_clock(hil) -> None:
    backend = hil(timing="realtime", netft_enabled=False)
    assert not backend.simulates_time
    # Bounds from the clock readings around the advances, not a tolerance on the loop's
    # timing (a loaded host once slept 12 ms after the last advance): the plant's origin is
    # read during the first advance, the present during the last, whole 1 ms steps taken.
    first_before = time.monotonic()
    backend.advance(0.001, hold_stand())
    first_after = time.monotonic()
    while True:
        time.sleep(0.001)
        last_before = time.monotonic()
        backend.advance(0.001, hold_stand())
        last_after = time.monotonic()
        if last_after - first_before >= 0.2:
            break
    now, skipped, dt = backend.plant.now_s(), backend.plant.skipped_s, backend.plant.stand.dt_s
    assert now <= last_after - first_before - skipped + 1e-9
    assert now >= last_before - first_after - skipped - dt - 1e-9
    assert now > 0.0  # the plant ran


# --- end to end -----------------------------------------------------------------------------


def run_jump(out: Path, *options: str) -> dict:
    summary_path = out / "summary.json"
    out.mkdir(parents=True, exist_ok=True)
    completed = subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", "jump", "--out", str(out / "out"),
         "--json", str(summary_path), *options],
        capture_output=True, text=True, env=ros_env(), cwd=REPO, timeout=300,
    )
    log = out / "out" / "nodes.log"
    assert completed.returncode == 0, (
        completed.stdout + completed.stderr + (log.read_text()[-4000:] if log.exists() else "")
    )
    return json.loads(summary_path.read_text())


@pytest.fixture(scope="module")
def mit_hil_jump(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``qddleg jump --stand hil`` (MIT drives), run once for the module's end-to-end tests."""
    return run_jump(tmp_path_factory.mktemp("hil_mit"), "--stand", "hil")


@pytest.mark.ros
@pytest.mark.slow
def test_hil_jump_matches_the_sim_stand(tmp_path: Path, mit_hil_jump: dict) -> None:
    """``qddleg jump --stand hil`` (lockstep: deterministic on the loaded 2-core CI machine)
    jumps, lands and stands, the apex within 5 % of the same plan on the sim stand."""
    hil_summary = mit_hil_jump
    sim_summary = run_jump(tmp_path / "sim")
    assert hil_summary["predicted"]["apex_m"] == pytest.approx(
        sim_summary["predicted"]["apex_m"], rel=1e-6)  # the same plan
    hil_run, sim_run = hil_summary["achieved"], sim_summary["achieved"]
    assert hil_run["apex_m"] == pytest.approx(sim_run["apex_m"], rel=0.05)
    # the rail encoder's apex agrees with the flight time the force sensor saw
    assert hil_run["apex_from_flight_time_m"] == pytest.approx(hil_run["apex_m"], rel=0.10)
    assert hil_summary["lands_and_stands"] and hil_run["limits"]["within_limits"]
    assert hil_run["final_height_m"] == pytest.approx(LEG.stand_height_m, abs=0.01)


@pytest.mark.ros
@pytest.mark.slow
def test_hil_jump_through_cia402_drives_matches_the_mit_drives(
    tmp_path: Path, mit_hil_jump: dict
) -> None:
    """Issue 15: ``qddleg jump --stand hil --hil-drives cia402`` -- the bridge's CiA 402 code
    path (CANopen master, SYNC, CST target torque) against the pybullet leg -- jumps, lands and
    stands, the apex within 5 % of the MIT-drive path."""
    summary = run_jump(tmp_path / "cia402", "--stand", "hil", "--hil-drives", "cia402")
    assert summary["hil_drives"] == "cia402" and mit_hil_jump["hil_drives"] == "mit"
    assert summary["predicted"]["apex_m"] == pytest.approx(
        mit_hil_jump["predicted"]["apex_m"], rel=1e-6)  # the same plan
    run, mit_run = summary["achieved"], mit_hil_jump["achieved"]
    assert run["apex_m"] == pytest.approx(mit_run["apex_m"], rel=0.05)
    assert run["apex_from_flight_time_m"] == pytest.approx(run["apex_m"], rel=0.10)
    assert summary["lands_and_stands"] and run["limits"]["within_limits"]
    assert run["final_height_m"] == pytest.approx(LEG.stand_height_m, abs=0.01)
