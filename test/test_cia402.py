"""CiA 402 drives (canopen) on python-can's virtual bus against the simulated drive."""

from __future__ import annotations

import itertools
import math
import re
import time

import canopen
import numpy as np
import pytest
from canopen.profiles.p402 import BaseNode402

from qddleg_core.devices import cia402 as c
from qddleg_core.devices.can_driver import open_bus
from qddleg_core.devices.cia402_units import (
    RMB20_PRESETS,
    Cia402JointUnits,
    encoder_counts_per_rev,
    interpolation_time_period,
)
from qddleg_core.records import HealthStatus

GR = 23.3594
_channels = itertools.count()


def units(joint: str = "hip", node_id: int = 1, direction: float = 1.0, zero: int = 0,
          counts: int = 4096) -> Cia402JointUnits:
    return Cia402JointUnits(joint, node_id, counts, GR, 0.5, direction, zero, 1000)


# --- units -----------------------------------------------------------------------------------
@pytest.mark.parametrize("counts", sorted(set(RMB20_PRESETS.values())))
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_unit_conversions_round_trip(counts: int, direction: float) -> None:
    u = units(direction=direction, zero=-12345, counts=counts)
    for q in (-2.41, -0.3, 0.0, 0.7, 1.68):
        n = u.position_counts(q)
        assert u.joint_position_rad(n) == pytest.approx(q, abs=0.5 * u.rad_per_count + 1e-12)
        assert u.position_counts(u.joint_position_rad(n)) == n  # counts survive exactly
    for qd in (-37.0, -1.0, 0.0, 0.01, 37.0):
        v = u.velocity_counts_per_s(qd)
        assert u.joint_velocity_rad_s(v) == pytest.approx(qd, abs=0.5 * u.rad_per_count)
        assert u.velocity_counts_per_s(u.joint_velocity_rad_s(v)) == v
    for tau in (-11.0, -0.2, 0.0, 3.3, 11.6):
        m = u.torque_permille(tau)
        assert u.joint_torque_nm(m) == pytest.approx(tau, abs=0.5 * u.joint_nm_per_permille)
        assert u.torque_permille(u.joint_torque_nm(m)) == m
    # one motor revolution is counts per rev; the gear divides it; the sign is the direction
    assert u.joint_position_rad(u.zero_offset_counts + counts) == pytest.approx(
        direction * 2 * math.pi / GR)
    assert u.joint_torque_nm(1000) == pytest.approx(direction * GR * 0.5)


def test_torque_saturates_at_the_drive_limit_and_presets() -> None:
    u = units()
    assert u.torque_permille(1e6) == 1000 and u.torque_permille(-1e6) == -1000
    assert u.torque_saturates(GR * 0.5 * 1.01) and not u.torque_saturates(GR * 0.5 * 0.99)
    assert u.rated_torque_mnm == 500
    assert encoder_counts_per_rev("RMB20-abs-13bit") == 8192
    assert encoder_counts_per_rev("RMB20-inc-320") == 320
    assert encoder_counts_per_rev("anything", 5000) == 5000
    with pytest.raises(ValueError, match="preset"):
        encoder_counts_per_rev("RMB99")
    with pytest.raises(ValueError, match="node id"):
        Cia402JointUnits("hip", 0, 4096, GR, 0.5)
    with pytest.raises(ValueError, match="rated"):
        Cia402JointUnits("hip", 1, 4096, GR, 0.0)


def test_interpolation_time_period() -> None:
    assert interpolation_time_period(0.001) == (1, -3)
    assert interpolation_time_period(0.00025) == (25, -5)  # the thesis's 4 kHz
    assert interpolation_time_period(0.0005) == (5, -4)
    with pytest.raises(ValueError):
        interpolation_time_period(1.0)


# --- the state machine -----------------------------------------------------------------------
def test_state_machine_every_transition_and_refusal() -> None:
    ns = c.next_state
    assert ns(c.NOT_READY_TO_SWITCH_ON, 0, 0) == c.SWITCH_ON_DISABLED  # 1
    assert ns(c.SWITCH_ON_DISABLED, c.CW_SHUTDOWN, 0) == c.READY_TO_SWITCH_ON  # 2
    assert ns(c.READY_TO_SWITCH_ON, c.CW_SWITCH_ON, 0) == c.SWITCHED_ON  # 3
    assert ns(c.SWITCHED_ON, c.CW_ENABLE_OPERATION, 0) == c.OPERATION_ENABLED  # 4
    assert ns(c.OPERATION_ENABLED, c.CW_SWITCH_ON, 0) == c.SWITCHED_ON  # 5 disable operation
    assert ns(c.SWITCHED_ON, c.CW_SHUTDOWN, 0) == c.READY_TO_SWITCH_ON  # 6
    assert ns(c.READY_TO_SWITCH_ON, c.CW_DISABLE_VOLTAGE, 0) == c.SWITCH_ON_DISABLED  # 7
    assert ns(c.READY_TO_SWITCH_ON, c.CW_QUICK_STOP, 0) == c.SWITCH_ON_DISABLED  # 7
    assert ns(c.OPERATION_ENABLED, c.CW_SHUTDOWN, 0) == c.READY_TO_SWITCH_ON  # 8
    assert ns(c.OPERATION_ENABLED, c.CW_DISABLE_VOLTAGE, 0) == c.SWITCH_ON_DISABLED  # 9
    assert ns(c.SWITCHED_ON, c.CW_DISABLE_VOLTAGE, 0) == c.SWITCH_ON_DISABLED  # 10
    assert ns(c.OPERATION_ENABLED, c.CW_QUICK_STOP, 0) == c.QUICK_STOP_ACTIVE  # 11
    # quick stop option 2: the drive ends in switch on disabled (12); 6: it stays, 16 returns
    assert ns(c.QUICK_STOP_ACTIVE, c.CW_QUICK_STOP, 0, 2) == c.SWITCH_ON_DISABLED
    assert ns(c.QUICK_STOP_ACTIVE, c.CW_DISABLE_VOLTAGE, 0, 6) == c.SWITCH_ON_DISABLED  # 12
    assert ns(c.QUICK_STOP_ACTIVE, c.CW_QUICK_STOP, 0, 6) == c.QUICK_STOP_ACTIVE
    assert ns(c.QUICK_STOP_ACTIVE, c.CW_ENABLE_OPERATION, 0, 6) == c.OPERATION_ENABLED  # 16
    # fault: every command refused, only the rising edge of bit 7 resets (15)
    for word in (c.CW_SHUTDOWN, c.CW_SWITCH_ON, c.CW_ENABLE_OPERATION, c.CW_QUICK_STOP, 0):
        assert ns(c.FAULT, word, 0) == c.FAULT
    assert ns(c.FAULT, c.CW_FAULT_RESET, c.CW_FAULT_RESET) == c.FAULT  # no edge
    assert ns(c.FAULT, c.CW_FAULT_RESET, 0) == c.SWITCH_ON_DISABLED  # 15
    # refusals outside fault
    assert ns(c.SWITCH_ON_DISABLED, c.CW_ENABLE_OPERATION, 0) == c.SWITCH_ON_DISABLED
    assert ns(c.SWITCH_ON_DISABLED, c.CW_SWITCH_ON, 0) == c.SWITCH_ON_DISABLED
    # statusword round trip for every state
    for state in c.STATUSWORD_MASKS:
        assert c.state_of(c.statusword_of(state)) == state


# --- on the virtual bus ----------------------------------------------------------------------
@pytest.fixture
def rig():
    made = []

    def _make(mode: str = "cst", directions=(1.0, -1.0), zeros=(0, 1000), **kwargs):
        channel = f"test_cia402_{time.monotonic_ns()}_{next(_channels)}"
        drives = [c.SimulatedCia402Drive(1, 4096, inertia_kg_m2=2e-5),
                  c.SimulatedCia402Drive(2, 4096, inertia_kg_m2=2e-5)]
        sim = c.SimulatedCia402Bus(open_bus("virtual", channel), drives).start()
        joints = [units("hip", 1, directions[0], zeros[0]),
                  units("knee", 2, directions[1], zeros[1])]
        options = {"heartbeat_period_s": 0.01, "heartbeat_timeout_s": 0.1,
                   "pdo_timeout_s": 0.1, "max_missed_cycles": 50,
                   "fault_damping_duration_s": 0.1, **kwargs}
        host = c.Cia402Bus(c.open_network(open_bus("virtual", channel)), joints, mode=mode,
                           **options)
        made.append((host, sim))
        host.configure()
        return host, sim, drives

    yield _make
    for host, sim in made:
        host.shutdown()
        host.close()
        sim.stop()


def cycle(host: c.Cia402Bus, duration_s: float, torque=(0.0, 0.0), position=(0.0, 0.0)):
    zeros = np.zeros(2)
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        host.poll(wait_s=0.0009)
        host.command(np.asarray(position), zeros, zeros, zeros, zeros,
                     host_torque_nm=np.asarray(torque))
        time.sleep(0.0005)
    host.poll(wait_s=0.001)


def test_configuration_read_back_by_sdo(rig) -> None:
    host, _, drives = rig()
    for index, joint in enumerate(host.joints):
        mapping = host.read_pdo_mapping(index)
        assert mapping["rpdo1"] == [(0x6040, 0, 16), (0x6071, 0, 16), (0x60B2, 0, 16)]
        assert mapping["rpdo2"] == [(0x607A, 0, 32)]
        assert mapping["tpdo1"] == [(0x6041, 0, 16), (0x6077, 0, 16), (0x6061, 0, 8)]
        assert mapping["tpdo2"] == [(0x6064, 0, 32), (0x606C, 0, 32)]
        assert mapping["rpdo1_com"] == [(0x200 + joint.node_id, 1, 0)]  # synchronous
        assert mapping["tpdo2_com"] == [(0x280 + joint.node_id, 1, 0)]
        sdo = host.nodes[index].sdo
        assert sdo[0x60C2][1].raw == 1 and sdo[0x60C2][2].raw == -3  # 1 ms
        assert sdo[0x6060].raw == 10  # cyclic synchronous torque
        assert sdo[0x6076].raw == 500 and sdo[0x6072].raw == 1000
        assert sdo[0x1017].raw == 10
        assert sdo[0x1000].raw == 0x00020192  # CiA 402 servo drive
    # canopen's own PDO reader agrees (code the project did not write)
    node = host.nodes[0]
    node.tpdo.read()
    assert [(v.index, v.length) for v in node.tpdo[1].map] == [(0x6041, 16), (0x6077, 16),
                                                                 (0x6061, 8)]
    assert node.tpdo[2].trans_type == 1 and node.tpdo[2].cob_id == 0x281
    assert drives[0].node.nmt.state == "OPERATIONAL"


def test_enable_torque_moves_the_rotor_and_latency(rig) -> None:
    host, _, drives = rig()
    host.enable()
    assert host.wait_enabled(2.0), (host.fault, [s.state for s in host.status])
    assert host.health("m").level in (HealthStatus.OK, HealthStatus.WARN)
    start = host.positions()
    cycle(host, 0.2, torque=(1.0, 1.0))
    moved = host.positions() - start
    assert moved[0] > 0.01 and moved[1] > 0.01  # both joints forward, whatever the direction
    assert drives[0].omega_rad_s > 0.0 and drives[1].omega_rad_s < 0.0  # knee direction -1
    assert host.torques() == pytest.approx([1.0, 1.0], abs=0.02)
    # the wire's units: counts of the rotor angle, direction and zero offset of each joint
    cycle(host, 0.01, torque=(1.0, 1.0))
    hip, knee = host.joints
    theta_hip, theta_knee = drives[0].theta_rad, drives[1].theta_rad
    counts_per_rad = 4096 / (2 * math.pi)
    assert host.positions()[0] == pytest.approx(theta_hip / GR, abs=3 * hip.rad_per_count
                                                + 0.02)
    assert host.positions()[1] == pytest.approx(
        -(theta_knee * counts_per_rad - 1000) * knee.rad_per_count, abs=0.02)
    assert drives[0].torque_nm() == pytest.approx(1.0 / GR, abs=0.5 * 0.5e-3)  # motor side
    assert host.status[0].mode_display == 10
    p50, p99 = host.latency_percentiles_s(50, 99)
    print(f"SYNC->TPDO latency p50 {p50 * 1e6:.0f} us, p99 {p99 * 1e6:.0f} us, "
          f"missed {host.missed_cycles} of {host.syncs_sent}")
    assert p50 < 0.05  # loose: timing targets are in bench/bench_hardware.py
    assert host.fault is None


def _assert_trip(host, drives, match: str) -> None:
    assert host.fault is not None and match in host.fault, host.fault
    health = host.health("m")
    assert health.level == HealthStatus.ERROR and "drive fault" in health.message
    cycle(host, 0.2)  # damping 0.1 s, then quick stop
    assert "quick stop" in host.health("m").message
    for drive in drives:
        if drive.state != c.FAULT and not drive.silent:
            assert drive.state == c.SWITCH_ON_DISABLED and drive.torque_nm() == 0.0


def test_emcy_trips_damping_then_quick_stop_and_fault_needs_reset(rig) -> None:
    host, _, drives = rig()
    host.enable()
    assert host.wait_enabled(2.0), host.fault
    cycle(host, 0.05, torque=(0.5, 0.5))
    drives[1].inject_fault(0x2310, 0x03)
    cycle(host, 0.02)
    assert host.status[1].emcy_code == 0x2310 and host.status[1].emcy_register == 0x03
    assert "EMCY 0x2310" in host.fault
    # during the damping phase the healthy drive is commanded -kd qd
    assert drives[0].state == c.OPERATION_ENABLED
    _assert_trip(host, drives, "EMCY")
    # enabling again without a reset is refused: the latch stays, the drive stays in fault
    host.enable()
    cycle(host, 0.1)
    assert host.fault is not None and drives[1].state == c.FAULT
    # the explicit reset sends the fault reset edge and walks both drives back
    host.reset_fault()
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline and not all(
            d.state == c.OPERATION_ENABLED for d in drives):
        cycle(host, 0.01)
    assert [d.state for d in drives] == [c.OPERATION_ENABLED] * 2
    assert host.fault is None and host.status[1].emcy_text == "error reset"


def test_missing_heartbeat_trips(rig) -> None:
    host, _, drives = rig()
    host.enable()
    assert host.wait_enabled(2.0), host.fault
    drives[0].go_silent()
    cycle(host, 0.3)
    # whichever watch sees it first: the SYNC overrun, the TPDO or the heartbeat timeout
    assert host.fault is not None and "hip" in host.fault, host.fault
    assert any(word in host.fault for word in ("heartbeat", "TPDO", "SYNC overrun"))
    _assert_trip(host, drives, "hip")


def test_heartbeat_alone_lost_trips_with_its_reason(rig) -> None:
    host, _, drives = rig(pdo_timeout_s=5.0, max_missed_cycles=0)
    host.enable()
    assert host.wait_enabled(2.0), host.fault
    drives[1].node.nmt.stop_heartbeat()  # PDOs go on, the heartbeat stops
    cycle(host, 0.3)
    assert host.fault is not None and "knee" in host.fault and "heartbeat" in host.fault


def test_pdo_that_stops_arriving_trips(rig) -> None:
    host, _, drives = rig(pdo_timeout_s=0.05, max_missed_cycles=0)
    host.enable()
    assert host.wait_enabled(2.0), host.fault
    drives[0]._mapping_dirty = False
    drives[0]._tpdo = []  # the drive goes on with its heartbeat but sends no TPDO
    cycle(host, 0.2)
    assert host.fault is not None and "no TPDO" in host.fault
    _assert_trip(host, drives, "hip")


def test_sync_overrun_trips(rig) -> None:
    host, _, drives = rig(pdo_timeout_s=5.0, max_missed_cycles=5)
    host.enable()
    assert host.wait_enabled(2.0), host.fault
    drives[1]._mapping_dirty = False
    drives[1]._tpdo = drives[1]._tpdo[:1]  # only TPDO1 answers: every cycle incomplete
    cycle(host, 0.1)
    # the knee is named as the drive that overran; a busy host may make the hip late at the
    # last SYNC too (CI once), which the reason mentions apart
    assert host.fault is not None and re.match(
        r"SYNC overrun: TPDOs of knee missing for \d+ consecutive cycles", host.fault), (
        host.fault, host.missed_cycles, host.consecutive_missed, host.syncs_sent,
        [s.tpdos for s in host.status], [s.fresh for s in host.status])
    assert host.missed_cycles >= 5


def test_sync_overrun_names_the_drive_late_at_every_cycle(rig) -> None:
    host, _, _ = rig(pdo_timeout_s=5.0, max_missed_cycles=5)
    host.consecutive_missed = 6
    host.consecutive_missed_by_joint = [1, 6]
    assert host._overrun_reason() == ("SYNC overrun: TPDOs of knee missing for 6 consecutive "
                                      "cycles (late at the last of them too: hip 1)")
    host.consecutive_missed_by_joint = [6, 6]
    assert host._overrun_reason() == ("SYNC overrun: TPDOs of hip, knee missing for 6 "
                                      "consecutive cycles")
    host.consecutive_missed_by_joint = [2, 1]  # late in turn: neither drive at every cycle
    assert host._overrun_reason() == ("SYNC overrun: TPDOs missing for 6 consecutive cycles, "
                                      "drives late in turn (hip 2, knee 1)")


def test_shutdown_disables_the_drives(rig) -> None:
    host, _, drives = rig()
    host.enable()
    assert host.wait_enabled(2.0), host.fault
    host.shutdown()
    time.sleep(0.02)
    assert [d.state for d in drives] == [c.SWITCH_ON_DISABLED] * 2
    assert all(d.node.nmt.state == "PRE-OPERATIONAL" for d in drives)


def test_csp_holds_a_position_with_the_drive_gains(rig) -> None:
    host, _, drives = rig(mode="csp", directions=(1.0, 1.0), zeros=(0, 0))
    assert host.nodes[0].sdo[0x6060].raw == 8  # SDO before the loop reads the bus itself
    host.enable()
    assert host.wait_enabled(2.0), host.fault
    target = np.array([0.05, -0.03])
    cycle(host, 0.6, position=target)
    assert host.positions() == pytest.approx(target, abs=0.005)
    assert host.status[0].mode_display == 8


def test_canopen_base_node_402_drives_the_simulated_drive() -> None:
    """canopen's own CiA 402 master (BaseNode402) against the simulated drive."""
    channel = f"test_cia402_p402_{time.monotonic_ns()}"
    drive = c.SimulatedCia402Drive(5, 4096, inertia_kg_m2=2e-5)
    sim = c.SimulatedCia402Bus(open_bus("virtual", channel), [drive]).start()
    network = canopen.Network(open_bus("virtual", channel)).connect()
    try:
        node = BaseNode402(5, str(c.default_eds_path()))
        network.add_node(node)
        node.nmt.state = "PRE-OPERATIONAL"
        node.sdo[0x1017].raw = 10
        node.nmt.wait_for_heartbeat(1.0)
        # canopen's PDO API maps the drive by SDO (its PdoMap.save)
        node.tpdo.read()
        node.rpdo.read()
        node.tpdo[1].clear()
        node.tpdo[1].add_variable(0x6041)
        node.tpdo[1].add_variable(0x6061)
        node.tpdo[1].trans_type = 1
        node.tpdo[1].enabled = True
        node.rpdo[1].clear()
        node.rpdo[1].add_variable(0x6040)
        node.rpdo[1].add_variable(0x6071)
        node.rpdo[1].trans_type = 1
        node.rpdo[1].enabled = True
        for number in (2, 3, 4):
            node.tpdo[number].enabled = False
            node.rpdo[number].enabled = False
        node.tpdo.save()
        node.rpdo.save()
        node.setup_402_state_machine(read_pdos=True)
        node.nmt.state = "OPERATIONAL"
        network.sync.start(0.002)
        node.rpdo[1].start(0.002)
        assert node.is_op_mode_supported("CYCLIC SYNCHRONOUS TORQUE")
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
        node.state = "OPERATION ENABLED"
        assert node.state == "OPERATION ENABLED" and drive.state == c.OPERATION_ENABLED
        node.rpdo[1]["Target torque"].raw = 200  # 20 % of rated
        time.sleep(0.05)
        assert drive.torque_nm() == pytest.approx(0.2 * drive.rated_torque_nm)
        drive.inject_fault()
        node.check_statusword(0.2)
        time.sleep(0.01)
        assert node.is_faulted()
        for word in (0x06, 0x07, 0x0F):  # enabling without the reset edge is refused
            node.controlword = word
            time.sleep(0.01)
            node.check_statusword(0.2)
            assert node.is_faulted() and drive.state == c.FAULT
        node.reset_from_fault()
        assert node.state == "OPERATION ENABLED" and drive.state == c.OPERATION_ENABLED
        node.state = "SWITCH ON DISABLED"
        assert drive.state == c.SWITCH_ON_DISABLED
    finally:
        network.sync.stop()
        network.disconnect()
        sim.stop()


def test_the_host_activity_clock_leaves_out_the_hosts_own_stalls():
    """Readings 1 ms apart advance it 1 ms; a 200 ms gap advances it by max_step_s only."""
    from qddleg_core.clock import HostActivityClock

    now = [100.0]
    clock = HostActivityClock(max_step_s=0.01, source=lambda: now[0])
    t0 = clock()
    for _ in range(10):
        now[0] += 0.001
    assert clock() - t0 == pytest.approx(0.010)
    now[0] += 0.2  # the host was descheduled
    assert clock() - t0 == pytest.approx(0.020)
    assert clock.stalled_s == pytest.approx(0.19)
    now[0] += 0.005
    assert clock() - t0 == pytest.approx(0.025)


def test_the_tpdo_timeout_runs_from_the_first_sync_after_enable(rig) -> None:
    """A bridge builds its node for a while between enable() and its first cycle, the drives'
    heartbeats arriving meanwhile: no TPDO is due before the first SYNC (a fresh-clone run
    tripped "no TPDO for 0.053 s" at the first poll). A drive that then stays silent trips."""
    host, _, drives = rig(pdo_timeout_s=0.05, max_missed_cycles=0)
    host.enable()
    time.sleep(0.3)
    host.poll()
    assert host.fault is None, host.fault
    cycle(host, 0.1)
    assert host.fault is None, host.fault
    drives[0]._mapping_dirty = False
    drives[0]._tpdo = []  # silent from now on: the timeout still trips
    cycle(host, 0.2)
    assert host.fault is not None and "hip drive (node 1): no TPDO" in host.fault, host.fault
