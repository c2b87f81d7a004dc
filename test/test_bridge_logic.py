"""The bridge's trajectory scheduler and command watchdog, without ROS.

Trajectories here are chosen so that their setpoints identify them: a *ramp* has a
feed-forward torque equal to the time since its start (hip) and minus that (knee), so the
value read back says which trajectory runs and from which start time. Positions are checked
against scipy's CubicHermiteSpline or the analytic smoothstep.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.interpolate import CubicHermiteSpline

from qddleg_core.backend import ActuatorSetpoint
from qddleg_core.bridge_logic import PHASES, GateConfig, SetpointScheduler
from qddleg_core.errors import ConfigError
from qddleg_core.trajectory import SetpointTrajectory

ZERO_COUNTERS = {
    "accepted": 0, "rejected": 0, "late": 0, "replaced": 0, "stale": 0, "heartbeats": 0,
}


def ramp(start_s: float = math.nan, duration_s: float = 10.0, slope: float = 1.0):
    """Feed-forward (slope * t, -slope * t) for t in [0, duration_s]; no gains."""
    return SetpointTrajectory.from_points(
        [0.0, duration_s], np.zeros((2, 2)), np.zeros((2, 2)),
        [[0.0, 0.0], [slope * duration_s, -slope * duration_s]], (0.0, 0.0), (0.0, 0.0),
        start_s,
    )


def hold(position=(0.1, 0.2), start_s: float = math.nan):
    return SetpointTrajectory.hold(position, (10.0, 12.0), (0.5, 0.6), start_s=start_s)


def assert_zero_torque(setpoint: ActuatorSetpoint) -> None:
    for name in ("position_rad", "velocity_rad_s", "kp_nm_per_rad", "kd_nm_s_per_rad",
                 "feedforward_nm"):
        assert_array_equal(getattr(setpoint, name), [0.0, 0.0])


def assert_damping(setpoint: ActuatorSetpoint, kd: float) -> None:
    assert_array_equal(setpoint.kp_nm_per_rad, [0.0, 0.0])
    assert_array_equal(setpoint.feedforward_nm, [0.0, 0.0])
    assert_array_equal(setpoint.velocity_rad_s, [0.0, 0.0])
    assert_array_equal(setpoint.kd_nm_s_per_rad, [kd, kd])
    # tau = -kd qd whatever the position
    tau = setpoint.torque_nm(np.array([1.3, -0.7]), np.array([3.0, -4.0]))
    assert_allclose(tau, [-kd * 3.0, kd * 4.0], rtol=1e-15)


def assert_is_ramp(setpoint: ActuatorSetpoint, elapsed_s: float, slope: float = 1.0) -> None:
    value = slope * elapsed_s
    assert_allclose(setpoint.feedforward_nm, [value, -value], rtol=1e-12, atol=1e-12)
    assert_array_equal(setpoint.kp_nm_per_rad, [0.0, 0.0])


def assert_is_hold(setpoint: ActuatorSetpoint, position=(0.1, 0.2)) -> None:
    assert_array_equal(setpoint.position_rad, position)
    assert_array_equal(setpoint.kp_nm_per_rad, [10.0, 12.0])
    assert_array_equal(setpoint.kd_nm_s_per_rad, [0.5, 0.6])


# --- scheduling ----------------------------------------------------------------------------


def test_idle_is_zero_torque_and_the_watchdog_waits_for_a_first_trajectory():
    scheduler = SetpointScheduler()
    assert PHASES == ("idle", "active", "damping", "zero")
    assert scheduler.phase() == "idle"
    for t in (0.0, 1.0, 1e6):
        assert_zero_torque(scheduler.setpoint_at(t))
    assert scheduler.update(1e6, 1e6) == "idle"
    scheduler.controller_lost(1e6)
    assert scheduler.phase() == "idle"
    assert scheduler.authorised_until_s() == -math.inf
    assert scheduler.silent_s(5.0) == math.inf
    assert scheduler.counters() == ZERO_COUNTERS


def test_a_trajectory_without_start_time_starts_on_receipt():
    scheduler = SetpointScheduler()
    assert scheduler.submit(ramp(), backend_s=3.0, monotonic_s=50.0) == 0.0
    assert scheduler.phase() == "active"
    assert_is_ramp(scheduler.setpoint_at(3.0), 0.0)
    assert_is_ramp(scheduler.setpoint_at(3.25), 0.25)
    assert_is_ramp(scheduler.setpoint_at(20.0), 10.0)  # after the last point: held
    assert scheduler.authorised_until_s() == pytest.approx(13.0)
    assert scheduler.counters() == {**ZERO_COUNTERS, "accepted": 1}
    assert scheduler.silent_s(50.5) == pytest.approx(0.5)


def test_a_future_start_lets_the_previous_setpoint_go_on_until_then():
    scheduler = SetpointScheduler()
    scheduler.submit(hold(), 0.0, 0.0)
    assert_is_hold(scheduler.setpoint_at(0.0))
    assert scheduler.submit(ramp(start_s=2.0), backend_s=1.0, monotonic_s=1.0) == 0.0
    for t in (1.0, 1.5, np.nextafter(2.0, 0.0)):
        assert_is_hold(scheduler.setpoint_at(t))
    assert_is_ramp(scheduler.setpoint_at(2.0), 0.0)
    assert_is_ramp(scheduler.setpoint_at(2.5), 0.5)
    # a start exactly at the arrival time is on time
    assert scheduler.submit(ramp(start_s=4.0, slope=2.0), 4.0, 4.0) == 0.0
    assert_is_ramp(scheduler.setpoint_at(4.5), 0.5, slope=2.0)
    assert scheduler.counters() == {**ZERO_COUNTERS, "accepted": 3}


def test_from_idle_a_future_trajectory_waits_at_zero_torque():
    scheduler = SetpointScheduler()
    scheduler.submit(hold(start_s=5.0), 1.0, 1.0)
    assert_zero_torque(scheduler.setpoint_at(4.9))
    assert_is_hold(scheduler.setpoint_at(5.0))


def test_a_newer_trajectory_replaces_a_pending_one():
    scheduler = SetpointScheduler()
    scheduler.submit(hold(), 0.0, 0.0)
    scheduler.setpoint_at(0.0)
    scheduler.submit(ramp(start_s=2.0), 1.0, 1.0)
    scheduler.submit(ramp(start_s=3.0, slope=2.0), 1.5, 1.5)
    assert scheduler.replaced == 1
    # the replaced one never runs: the hold goes on until the newer one's start
    for t in (2.0, 2.5, np.nextafter(3.0, 0.0)):
        assert_is_hold(scheduler.setpoint_at(t))
    assert_is_ramp(scheduler.setpoint_at(3.0), 0.0, slope=2.0)
    assert_is_ramp(scheduler.setpoint_at(3.5), 0.5, slope=2.0)
    # a newer one with an earlier start than the pending one also replaces it
    scheduler.submit(ramp(start_s=8.0), 4.0, 4.0)
    scheduler.submit(ramp(start_s=6.0, slope=3.0), 4.1, 4.1)
    assert scheduler.replaced == 2
    assert_is_ramp(scheduler.setpoint_at(5.9), 2.9, slope=2.0)
    assert_is_ramp(scheduler.setpoint_at(6.0), 0.0, slope=3.0)
    assert_is_ramp(scheduler.setpoint_at(8.5), 2.5, slope=3.0)
    # replacing the running trajectory (nothing pending) is not a replacement of a pending one
    scheduler.submit(hold(), 9.0, 9.0)
    assert_is_hold(scheduler.setpoint_at(9.0))
    assert scheduler.counters() == {**ZERO_COUNTERS, "accepted": 6, "replaced": 2}


def test_a_late_trajectory_starts_on_arrival_whole_and_is_counted():
    scheduler = SetpointScheduler()
    lateness = scheduler.submit(ramp(start_s=4.7), backend_s=5.0, monotonic_s=5.0)
    assert lateness == pytest.approx(0.3, abs=1e-12)
    assert scheduler.late == 1
    assert scheduler.last_late_s == lateness and scheduler.max_late_s == lateness
    # its points are shifted to the arrival: the ramp starts at 0 at 5.0
    assert_is_ramp(scheduler.setpoint_at(5.0), 0.0)
    assert_is_ramp(scheduler.setpoint_at(5.1), 0.1)
    assert scheduler.authorised_until_s() == pytest.approx(15.0)
    second = scheduler.submit(ramp(start_s=5.9, slope=2.0), 6.0, 6.0)
    assert second == pytest.approx(0.1, abs=1e-12)
    assert scheduler.late == 2
    assert scheduler.last_late_s == second and scheduler.max_late_s == lateness
    assert_is_ramp(scheduler.setpoint_at(6.25), 0.25, slope=2.0)
    # an on-time one changes no lateness figure
    assert scheduler.submit(ramp(start_s=7.0), 6.5, 6.5) == 0.0
    assert scheduler.late == 2 and scheduler.last_late_s == second
    # any lateness counts, however small
    tiny = scheduler.submit(ramp(start_s=np.nextafter(8.0, 0.0)), 8.0, 8.0)
    assert 0.0 < tiny < 1e-14 and scheduler.late == 3 and scheduler.last_late_s == tiny
    assert scheduler.counters()["late"] == 3


def test_lead_in_from_the_previous_position_holding_setpoint():
    scheduler = SetpointScheduler()
    # previous: a smoothstep from (0, 0) to (1, -1) in 1 s, feed-forward ramp to (1, 2)
    previous = SetpointTrajectory.from_points(
        [0.0, 1.0], [[0.0, 0.0], [1.0, -1.0]], np.zeros((2, 2)), [[0.0, 0.0], [1.0, 2.0]],
        (20.0, 20.0), (1.0, 1.0),
    )
    scheduler.submit(previous, 0.0, 0.0)
    scheduler.setpoint_at(0.0)
    first_q, first_qd = np.array([2.0, 2.5]), np.array([1.0, -0.5])
    following = SetpointTrajectory.from_points(
        [0.5, 0.8], [first_q, [3.0, 3.0]], [first_qd, [0.0, 0.0]], [[5.0, 5.0], [0.0, 0.0]],
        (30.0, 31.0), (2.0, 2.1), start_s=0.4,
    )
    scheduler.submit(following, 0.1, 0.1)
    before = scheduler.setpoint_at(np.nextafter(0.4, 0.0))
    # the previous at 0.4: smoothstep s^2 (3 - 2 s), its derivative 6 s (1 - s)
    lead_q = np.array([1.0, -1.0]) * (0.4**2 * (3 - 2 * 0.4))
    lead_qd = np.array([1.0, -1.0]) * (6 * 0.4 * 0.6)
    lead_ff = np.array([0.4, 0.8])
    assert_allclose(before.position_rad, lead_q, rtol=1e-12)
    at = scheduler.setpoint_at(0.4)
    assert_allclose(at.position_rad, lead_q, rtol=1e-12)
    assert_allclose(at.velocity_rad_s, lead_qd, rtol=1e-12)
    assert_allclose(at.feedforward_nm, lead_ff, rtol=1e-12)
    assert_array_equal(at.kp_nm_per_rad, [30.0, 31.0])  # the first point's gains
    assert_array_equal(at.kd_nm_s_per_rad, [2.0, 2.1])
    times = np.linspace(0.4, 0.9, 26)[:-1]
    values = [scheduler.setpoint_at(float(t)) for t in times]
    for j in (0, 1):
        spline = CubicHermiteSpline([0.4, 0.9], [lead_q[j], first_q[j]], [lead_qd[j],
                                    first_qd[j]])
        assert_allclose([v.position_rad[j] for v in values], spline(times), atol=1e-12)
        assert_allclose([v.velocity_rad_s[j] for v in values], spline.derivative()(times),
                        atol=1e-11)
        assert_allclose([v.feedforward_nm[j] for v in values],
                        np.interp(times, [0.4, 0.9], [lead_ff[j], 5.0]), atol=1e-12)
    assert_allclose(scheduler.setpoint_at(0.9).position_rad, first_q, atol=1e-12)


def test_lead_in_from_the_measured_position_when_nothing_held_a_position():
    first_q, first_qd = np.array([0.9, -0.4]), np.array([0.5, 0.0])
    following = SetpointTrajectory.from_points(
        [0.5, 1.0], [first_q, first_q], [first_qd, [0.0, 0.0]], np.zeros((2, 2)),
        (30.0, 30.0), (1.0, 1.0),
    )
    measured = (0.3, -0.2)
    times = np.linspace(1.0, 1.5, 11)
    references = [
        CubicHermiteSpline([1.0, 1.5], [measured[j], first_q[j]], [0.0, first_qd[j]])
        for j in (0, 1)
    ]
    # nothing before (idle); an effort trajectory before; damping before
    for previous in (None, SetpointTrajectory.effort((1.0, 1.0)),
                     SetpointTrajectory.damping(0.4)):
        scheduler = SetpointScheduler()
        scheduler.observe((5.0, 5.0))
        if previous is not None:
            scheduler.submit(previous, 0.0, 0.0)
            scheduler.setpoint_at(0.0)
        scheduler.observe(measured)  # the newest measurement counts
        scheduler.submit(following, 1.0, 1.0)
        at = scheduler.setpoint_at(1.0)
        assert_allclose(at.position_rad, measured, atol=1e-15)
        assert_allclose(at.velocity_rad_s, [0.0, 0.0], atol=1e-15)
        values = [scheduler.setpoint_at(float(t)) for t in times]
        for j in (0, 1):
            assert_allclose([v.position_rad[j] for v in values], references[j](times),
                            atol=1e-12)
            assert_allclose([v.velocity_rad_s[j] for v in values],
                            references[j].derivative()(times), atol=1e-11)


# --- the watchdog --------------------------------------------------------------------------


def test_no_damping_while_silent_before_the_end_of_the_trajectory():
    scheduler = SetpointScheduler(GateConfig(command_timeout_s=0.25))
    scheduler.submit(ramp(duration_s=1.0), backend_s=0.0, monotonic_s=100.0)
    assert scheduler.update(0.5, 100.9) == "active"
    assert scheduler.update(np.nextafter(1.0, 0.0), 101.5) == "active"
    assert_is_ramp(scheduler.setpoint_at(0.75), 0.75)
    assert scheduler.counters()["stale"] == 0
    assert scheduler.update(1.0, 101.5) == "damping"
    assert scheduler.counters()["stale"] == 1


def test_messages_keep_a_hold_alive_and_silence_then_damps():
    scheduler = SetpointScheduler(GateConfig(command_timeout_s=0.25))
    scheduler.submit(hold(), 0.0, 0.0)
    for k in range(1, 17):  # heartbeats every 0.125 s until 2.0 s
        t = 0.125 * k
        scheduler.heartbeat(t)
        assert scheduler.update(t + 0.1, t + 0.1) == "active"
        assert_is_hold(scheduler.setpoint_at(t + 0.1))
    assert scheduler.heartbeats == 16
    assert scheduler.update(2.25, 2.25) == "active"  # silent exactly the timeout: not yet
    assert scheduler.update(2.26, 2.26) == "damping"
    assert_damping(scheduler.setpoint_at(2.26), 0.5)


def test_damping_lasts_its_duration_on_the_monotonic_clock_then_zero_torque():
    config = GateConfig(command_timeout_s=0.25, damping_kd_nm_s_per_rad=0.8,
                        damping_duration_s=1.0)
    scheduler = SetpointScheduler(config)
    scheduler.submit(hold(), 0.0, 100.0)
    assert scheduler.update(0.0, 101.0) == "damping"
    assert_damping(scheduler.setpoint_at(0.0), 0.8)
    assert scheduler.authorised_until_s() == -math.inf  # the trajectories are dropped
    # the backend clock does not matter for the duration, the monotonic clock does
    assert scheduler.update(1e6, 102.0) == "damping"
    assert_damping(scheduler.setpoint_at(1e6), 0.8)
    assert scheduler.update(0.0, 102.001) == "zero"
    assert_zero_torque(scheduler.setpoint_at(5.0))
    assert scheduler.update(0.0, 1e6) == "zero"
    assert scheduler.counters()["stale"] == 1


def test_a_heartbeat_does_not_leave_damping_only_a_new_trajectory_does():
    scheduler = SetpointScheduler()
    scheduler.submit(hold(), 0.0, 0.0)
    assert scheduler.update(0.0, 1.0) == "damping"
    scheduler.heartbeat(1.1)
    assert scheduler.update(0.0, 1.1) == "damping"
    assert_damping(scheduler.setpoint_at(1.0), 0.5)
    assert scheduler.update(0.0, 2.5) == "zero"
    scheduler.heartbeat(2.6)
    assert scheduler.update(0.0, 2.6) == "zero"
    assert_zero_torque(scheduler.setpoint_at(3.0))
    scheduler.submit(hold((0.5, 0.6)), 3.0, 3.0)
    assert scheduler.phase() == "active"
    assert_is_hold(scheduler.setpoint_at(3.0), (0.5, 0.6))
    assert scheduler.update(3.0, 3.0) == "active"
    assert scheduler.counters() == {
        **ZERO_COUNTERS, "accepted": 2, "stale": 1, "heartbeats": 2,
    }


def test_what_ran_before_the_fault_is_not_resumed():
    scheduler = SetpointScheduler()
    scheduler.submit(ramp(duration_s=10.0), 0.0, 0.0)
    scheduler.setpoint_at(0.0)
    scheduler.submit(ramp(start_s=3.0, slope=2.0), 0.5, 0.5)  # pending when the fault comes
    scheduler.controller_lost(1.0)
    assert scheduler.phase() == "damping"
    # a new trajectory with a future start: until then damping, not the old ramps
    scheduler.submit(hold(start_s=5.0), 2.0, 2.0)
    assert scheduler.phase() == "active"
    for t in (2.0, 3.0, 4.0):
        assert_damping(scheduler.setpoint_at(t), 0.5)
    assert_is_hold(scheduler.setpoint_at(5.0))
    # from zero torque the same: zero until the start, then the new trajectory
    scheduler = SetpointScheduler(GateConfig(damping_duration_s=0.0))
    scheduler.submit(ramp(duration_s=10.0), 0.0, 0.0)
    scheduler.setpoint_at(0.0)
    scheduler.controller_lost(1.0)
    assert scheduler.update(1.0, 1.001) == "zero"
    scheduler.submit(hold(start_s=5.0), 2.0, 2.0)
    assert_zero_torque(scheduler.setpoint_at(3.0))
    assert_is_hold(scheduler.setpoint_at(5.0))


def test_controller_lost_damps_at_once_and_only_once():
    scheduler = SetpointScheduler(GateConfig(damping_duration_s=1.0))
    scheduler.submit(ramp(duration_s=10.0), 0.0, 0.0)
    assert scheduler.update(1.0, 0.01) == "active"
    scheduler.controller_lost(0.01)
    assert scheduler.phase() == "damping"
    assert_damping(scheduler.setpoint_at(1.0), 0.5)
    scheduler.controller_lost(0.9)  # already damping: the damping clock is not restarted
    assert scheduler.update(1.0, 1.02) == "zero"
    scheduler.controller_lost(2.0)
    assert scheduler.phase() == "zero"
    assert scheduler.counters()["stale"] == 1


def test_a_pending_trajectory_authorises_motion_until_its_end():
    scheduler = SetpointScheduler(GateConfig(command_timeout_s=0.25))
    scheduler.submit(hold(), 0.0, 0.0)
    scheduler.setpoint_at(0.0)
    scheduler.submit(ramp(start_s=5.0, duration_s=1.0), 0.0, 0.0)
    assert scheduler.authorised_until_s() == pytest.approx(6.0)
    assert scheduler.update(3.0, 10.0) == "active"
    assert scheduler.update(5.99, 10.0) == "active"
    assert scheduler.update(6.0, 10.0) == "damping"
    assert_damping(scheduler.setpoint_at(6.5), 0.5)  # the pending one was dropped


def test_a_late_trajectory_authorises_motion_until_its_shifted_end():
    scheduler = SetpointScheduler(GateConfig(command_timeout_s=0.25))
    scheduler.submit(ramp(start_s=4.7, duration_s=1.0), 5.0, 0.0)
    assert scheduler.update(5.8, 10.0) == "active"
    assert scheduler.update(6.0, 10.0) == "damping"


def test_clear_forgets_every_trajectory():
    scheduler = SetpointScheduler()
    scheduler.submit(hold(), 0.0, 0.0)
    scheduler.setpoint_at(0.0)
    scheduler.submit(ramp(start_s=2.0), 1.0, 1.0)
    scheduler.clear()
    assert scheduler.phase() == "idle"
    for t in (1.0, 2.0, 3.0):
        assert_zero_torque(scheduler.setpoint_at(t))
    assert scheduler.authorised_until_s() == -math.inf
    assert scheduler.update(100.0, 100.0) == "idle"
    assert scheduler.counters() == {**ZERO_COUNTERS, "accepted": 2}
    # clear from damping too; the next trajectory runs
    scheduler.submit(hold(), 0.0, 200.0)
    scheduler.controller_lost(200.0)
    scheduler.clear()
    assert scheduler.phase() == "idle"
    assert_zero_torque(scheduler.setpoint_at(0.0))
    scheduler.submit(ramp(), 1.0, 201.0)
    assert_is_ramp(scheduler.setpoint_at(1.5), 0.5)


def test_rejections_are_counted_and_never_applied():
    scheduler = SetpointScheduler()
    scheduler.submit(hold(), 0.0, 0.0)
    scheduler.reject("unknown name 'ankle'")
    scheduler.reject("trajectory has no points")
    assert scheduler.rejected == 2 and scheduler.last_rejection == "trajectory has no points"
    assert_is_hold(scheduler.setpoint_at(1.0))
    assert scheduler.counters() == {**ZERO_COUNTERS, "accepted": 1, "rejected": 2}
    # a rejection is not a message from the controller
    assert scheduler.silent_s(3.0) == pytest.approx(3.0)


def test_message_gap_statistics():
    scheduler = SetpointScheduler()
    assert math.isnan(scheduler.gap_percentile_s(0.5)) and scheduler.max_gap_s == 0.0
    scheduler.submit(hold(), 0.0, 10.0)
    assert math.isnan(scheduler.gap_percentile_s(0.5)) and scheduler.max_gap_s == 0.0
    scheduler.heartbeat(10.125)
    scheduler.heartbeat(10.375)
    scheduler.submit(hold(), 0.5, 10.875)  # gaps 0.125, 0.25, 0.5
    assert scheduler.max_gap_s == 0.5
    assert scheduler.gap_percentile_s(0.0) == 0.125
    assert scheduler.gap_percentile_s(0.5) == 0.25
    assert scheduler.gap_percentile_s(1.0) == 0.5
    assert scheduler.gap_percentile_s(0.25) == pytest.approx(0.1875, abs=1e-15)
    assert scheduler.silent_s(11.0) == pytest.approx(0.125, abs=1e-12)


def test_reconfigure_takes_effect_from_now_on():
    scheduler = SetpointScheduler(GateConfig(command_timeout_s=0.25))
    scheduler.submit(hold(), 0.0, 0.0)
    scheduler.reconfigure(GateConfig(command_timeout_s=2.0, damping_kd_nm_s_per_rad=1.5))
    assert scheduler.update(0.0, 1.0) == "active"
    assert scheduler.update(0.0, 2.01) == "damping"
    assert_damping(scheduler.setpoint_at(0.0), 1.5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"command_timeout_s": 0.0},
        {"command_timeout_s": -0.1},
        {"command_timeout_s": math.inf},
        {"command_timeout_s": math.nan},
        {"damping_kd_nm_s_per_rad": -0.5},
        {"damping_kd_nm_s_per_rad": math.nan},
        {"damping_kd_nm_s_per_rad": math.inf},
        {"damping_duration_s": -1.0},
        {"damping_duration_s": math.nan},
        {"damping_duration_s": math.inf},
    ],
)
def test_gate_config_is_validated(kwargs):
    with pytest.raises(ConfigError):
        GateConfig(**kwargs)


def test_gate_config_defaults_and_edges():
    config = GateConfig()
    assert (config.command_timeout_s, config.damping_kd_nm_s_per_rad,
            config.damping_duration_s) == (0.25, 0.5, 1.0)
    edge = GateConfig(command_timeout_s=1e-6, damping_kd_nm_s_per_rad=0.0,
                      damping_duration_s=0.0)
    assert edge.damping_duration_s == 0.0
    assert SetpointScheduler().config == config
