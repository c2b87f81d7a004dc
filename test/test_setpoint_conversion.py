"""SetpointTrajectory <-> trajectory_msgs/JointTrajectory and the heartbeat (message classes
only, no node). Hand-built messages are written as a third-party user would, from the layout
in :mod:`qddleg_msgs_py.conversions`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Duration, Time
from numpy.testing import assert_allclose, assert_array_equal
from std_msgs.msg import Header
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from qddleg_core.trajectory import SetpointTrajectory
from qddleg_msgs_py.conversions import (
    MessageError,
    heartbeat_to_msg,
    setpoint_trajectory_from_msg,
    setpoint_trajectory_to_msg,
)

FULL_NAMES = ["hip", "knee", "hip/kp", "knee/kp", "hip/kd", "knee/kd"]
TABLES = ("position_rad", "velocity_rad_s", "feedforward_nm", "kp_nm_per_rad",
          "kd_nm_s_per_rad")


def point(time_s: float, positions=(), velocities=(), effort=(), accelerations=()):
    sec = math.floor(time_s)
    return JointTrajectoryPoint(
        positions=[float(v) for v in positions],
        velocities=[float(v) for v in velocities],
        accelerations=[float(v) for v in accelerations],
        effort=[float(v) for v in effort],
        time_from_start=Duration(sec=sec, nanosec=int(round((time_s - sec) * 1e9))),
    )


def message(names, points, stamp=(0, 0)) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp = Time(sec=stamp[0], nanosec=stamp[1])
    msg.joint_names = list(names)
    msg.points = list(points)
    return msg


def random_trajectory(seed: int, count: int = 5, start_s: float = math.nan):
    rng = np.random.default_rng(seed)
    times = np.round(np.cumsum(rng.uniform(0.01, 0.3, count)) - 0.01, 9)
    times[0] = 0.0
    return SetpointTrajectory(
        start_s,
        times,
        rng.uniform(-2, 2, (count, 2)),
        rng.uniform(-5, 5, (count, 2)),
        rng.uniform(-3, 3, (count, 2)),
        rng.uniform(0, 1000, (count, 2)),
        rng.uniform(0, 100, (count, 2)),
    )


def assert_same_trajectory(decoded: SetpointTrajectory, original: SetpointTrajectory) -> None:
    assert decoded.point_count == original.point_count
    assert decoded.has_position == original.has_position
    assert decoded.has_velocity == original.has_velocity
    assert_allclose(decoded.time_from_start_s, original.time_from_start_s, rtol=0, atol=1e-9)
    for name in TABLES:
        assert_array_equal(getattr(decoded, name), getattr(original, name), err_msg=name)


# --- round trips ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(3))
def test_round_trip_with_a_start_time(seed):
    original = random_trajectory(seed, start_s=1234.567891234 + seed)
    msg = setpoint_trajectory_to_msg(original)
    assert list(msg.joint_names) == FULL_NAMES
    assert msg.header.stamp.sec == 1234 + seed
    assert msg.header.stamp.nanosec == pytest.approx(567891234, abs=1)
    # the wire layout: gains ride in positions; padding zeros in velocities and effort
    k = 2
    assert_allclose(msg.points[k].positions, [*original.position_rad[k],
                                              *original.kp_nm_per_rad[k],
                                              *original.kd_nm_s_per_rad[k]], rtol=0)
    assert_allclose(msg.points[k].velocities, [*original.velocity_rad_s[k], 0, 0, 0, 0], rtol=0)
    assert_allclose(msg.points[k].effort, [*original.feedforward_nm[k], 0, 0, 0, 0], rtol=0)
    decoded = setpoint_trajectory_from_msg(msg)
    assert_same_trajectory(decoded, original)
    assert decoded.start_s == pytest.approx(original.start_s, abs=2e-9)


def test_round_trip_of_a_nan_start_is_the_zero_stamp():
    original = random_trajectory(7)
    msg = setpoint_trajectory_to_msg(original)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (0, 0)
    decoded = setpoint_trajectory_from_msg(msg)
    assert math.isnan(decoded.start_s)
    assert_same_trajectory(decoded, original)


def test_round_trip_of_the_factories():
    cases = [
        SetpointTrajectory.hold((0.3, -1.1), (40.0, 35.0), (1.0, 0.9), (0.2, -0.1), 5.5),
        SetpointTrajectory.damping((0.4, 0.6)),
        SetpointTrajectory.zero_torque(),
        SetpointTrajectory.effort((1.5, -2.5), start_s=2.25),
    ]
    for original in cases:
        decoded = setpoint_trajectory_from_msg(setpoint_trajectory_to_msg(original))
        assert_same_trajectory(decoded, original)
        if math.isnan(original.start_s):
            assert math.isnan(decoded.start_s)
        else:
            assert decoded.start_s == pytest.approx(original.start_s, abs=1e-9)
    # an effort-only trajectory goes out without gain channels or positions
    msg = setpoint_trajectory_to_msg(SetpointTrajectory.effort((1.5, -2.5)))
    assert list(msg.joint_names) == ["hip", "knee"]
    assert list(msg.points[0].positions) == [] and list(msg.points[0].velocities) == []
    assert list(msg.points[0].effort) == [1.5, -2.5]


def test_round_trip_without_velocities():
    base = random_trajectory(8)
    original = SetpointTrajectory(
        3.0, base.time_from_start_s, base.position_rad, np.zeros((5, 2)), base.feedforward_nm,
        base.kp_nm_per_rad, base.kd_nm_s_per_rad, has_velocity=False,
    )
    msg = setpoint_trajectory_to_msg(original)
    assert all(len(p.velocities) == 0 for p in msg.points)
    assert_same_trajectory(setpoint_trajectory_from_msg(msg), original)


# --- messages as a third party writes them -------------------------------------------------


def test_only_the_knee_with_its_gains():
    msg = message(
        ["knee", "knee/kp", "knee/kd"],
        [point(0.0, [0.7, 20.0, 0.5], [0.1, 0.0, 0.0], [0.3, 0.0, 0.0]),
         point(0.25, [0.9, 25.0, 0.6], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])],
        stamp=(12, 500_000_000),
    )
    trajectory = setpoint_trajectory_from_msg(msg)
    assert trajectory.start_s == pytest.approx(12.5, abs=1e-12)
    assert_allclose(trajectory.time_from_start_s, [0.0, 0.25], atol=1e-12)
    # the hip, not named, gets no torque: no gains and no feed-forward
    assert_array_equal(trajectory.position_rad[:, 1], [0.7, 0.9])
    assert_array_equal(trajectory.velocity_rad_s[:, 1], [0.1, 0.0])
    assert_array_equal(trajectory.feedforward_nm[:, 1], [0.3, 0.0])
    assert_array_equal(trajectory.kp_nm_per_rad, [[0.0, 20.0], [0.0, 25.0]])
    assert_array_equal(trajectory.kd_nm_s_per_rad, [[0.0, 0.5], [0.0, 0.6]])
    assert_array_equal(trajectory.feedforward_nm[:, 0], [0.0, 0.0])
    assert trajectory.has_position and trajectory.has_velocity


def test_joint_order_swapped_and_interleaved():
    points = [point(0.0, [1.0, 2.0, 30.0, 40.0, 3.0, 4.0], [0.1, 0.2, 0, 0, 0, 0],
                    [0.5, 0.6, 0, 0, 0, 0])]
    for names in (["knee", "hip", "knee/kp", "hip/kp", "knee/kd", "hip/kd"],
                  ["knee/kp", "hip", "knee/kd", "knee", "hip/kp", "hip/kd"]):
        pos = dict(zip(names, [1.0, 2.0, 30.0, 40.0, 3.0, 4.0]))
        vel = dict(zip(names, [0.1, 0.2, 0, 0, 0, 0]))
        eff = dict(zip(names, [0.5, 0.6, 0, 0, 0, 0]))
        trajectory = setpoint_trajectory_from_msg(message(names, points))
        assert_array_equal(trajectory.position_rad, [[pos["hip"], pos["knee"]]])
        assert_array_equal(trajectory.kp_nm_per_rad, [[pos["hip/kp"], pos["knee/kp"]]])
        assert_array_equal(trajectory.kd_nm_s_per_rad, [[pos["hip/kd"], pos["knee/kd"]]])
        assert_array_equal(trajectory.velocity_rad_s, [[vel["hip"], vel["knee"]]])
        assert_array_equal(trajectory.feedforward_nm, [[eff["hip"], eff["knee"]]])


def test_positions_and_gains_without_velocities_or_effort():
    msg = message(["hip", "knee", "hip/kp", "knee/kp"],
                  [point(0.1, [0.2, -0.3, 15.0, 16.0]), point(0.3, [0.4, -0.5, 17.0, 18.0])])
    trajectory = setpoint_trajectory_from_msg(msg)
    assert trajectory.has_position and not trajectory.has_velocity
    assert_array_equal(trajectory.position_rad, [[0.2, -0.3], [0.4, -0.5]])
    assert_array_equal(trajectory.kp_nm_per_rad, [[15.0, 16.0], [17.0, 18.0]])
    assert_array_equal(trajectory.kd_nm_s_per_rad, np.zeros((2, 2)))  # a missing channel: 0
    assert_array_equal(trajectory.velocity_rad_s, np.zeros((2, 2)))
    assert_array_equal(trajectory.feedforward_nm, np.zeros((2, 2)))
    assert_allclose(trajectory.time_from_start_s, [0.1, 0.3], atol=1e-12)


def test_effort_only_for_both_joints_and_for_one():
    msg = message(["knee", "hip"], [point(0.0, effort=[1.0, -2.0]), point(0.5, effort=[3, 4])])
    trajectory = setpoint_trajectory_from_msg(msg)
    assert not trajectory.has_position and not trajectory.has_velocity
    assert_array_equal(trajectory.feedforward_nm, [[-2.0, 1.0], [4.0, 3.0]])
    assert_array_equal(trajectory.kp_nm_per_rad, np.zeros((2, 2)))
    assert_array_equal(trajectory.kd_nm_s_per_rad, np.zeros((2, 2)))
    assert math.isnan(trajectory.start_s)
    hip_only = setpoint_trajectory_from_msg(message(["hip"], [point(0.0, effort=[0.8])]))
    assert_array_equal(hip_only.feedforward_nm, [[0.8, 0.0]])


def test_accelerations_are_ignored():
    msg = message(["hip", "knee"], [point(0.0, effort=[1.0, 2.0], accelerations=[9.0]),
                                    point(0.1, effort=[1.0, 2.0], accelerations=[math.nan] * 5)])
    assert_array_equal(setpoint_trajectory_from_msg(msg).feedforward_nm, [[1, 2], [1, 2]])


def test_largest_gains_are_accepted():
    msg = message(["hip", "hip/kp", "hip/kd"], [point(0.0, [0.0, 1000.0, 100.0])])
    trajectory = setpoint_trajectory_from_msg(msg)
    assert_array_equal(trajectory.kp_nm_per_rad, [[1000.0, 0.0]])
    assert_array_equal(trajectory.kd_nm_s_per_rad, [[100.0, 0.0]])


# --- malformed messages --------------------------------------------------------------------


def good_point(time_s: float = 0.0, **changes):
    values = {"positions": [0.1, 0.2, 10, 10, 1, 1], "velocities": [0.0] * 6,
              "effort": [0.0] * 6}
    values.update(changes)
    return point(time_s, values["positions"], values["velocities"], values["effort"])


BAD_MESSAGES = {
    "repeated joint": message(["hip", "hip"], [point(0.0, effort=[1, 1])]),
    "repeated gain channel": message(["hip", "knee", "hip/kp", "hip/kp"],
                                     [point(0.0, [0, 0, 1, 1])]),
    "unknown joint": message(["hip", "ankle"], [point(0.0, effort=[1, 1])]),
    "the passive rail": message(["rail", "hip", "knee"], [point(0.0, effort=[0, 1, 1])]),
    "unknown interface": message(["hip", "hip/ki"], [point(0.0, [0.0, 1.0])]),
    "unknown joint's channel": message(["hip", "ankle/kp"], [point(0.0, [0.0, 1.0])]),
    "nested channel": message(["hip", "hip/kp/x"], [point(0.0, [0.0, 1.0])]),
    "wrong case": message(["Hip", "knee"], [point(0.0, effort=[1, 1])]),
    "no actuated joint": message(["hip/kp"], [point(0.0, [1.0])]),
    "no names": message([], [point(0.0)]),
    "channel of a joint not named": message(["hip", "knee/kp"], [point(0.0, [0.0, 1.0])]),
    "gain channels without positions": message(
        ["hip", "knee", "hip/kd", "knee/kd"], [point(0.0, effort=[1, 1, 0, 0])]),
    "no points": message(FULL_NAMES, []),
    "short positions": message(FULL_NAMES, [good_point(positions=[0.1, 0.2, 10, 10, 1])]),
    "long effort": message(FULL_NAMES, [good_point(effort=[0.0] * 7)]),
    "effort for the joints only": message(FULL_NAMES, [good_point(effort=[0.5, 0.5])]),
    "ragged between points": message(FULL_NAMES, [
        good_point(0.0), good_point(0.1, velocities=[])]),
    "positions in one point only": message(["hip", "knee"], [
        point(0.0, [0.1, 0.2], effort=[0, 0]), point(0.1, effort=[0, 0])]),
    "nan position": message(FULL_NAMES, [good_point(positions=[math.nan, 0.2, 10, 10, 1, 1])]),
    "inf gain": message(FULL_NAMES, [good_point(positions=[0.1, 0.2, math.inf, 10, 1, 1])]),
    "nan velocity": message(FULL_NAMES, [good_point(velocities=[0, math.nan, 0, 0, 0, 0])]),
    "nan in padding": message(FULL_NAMES, [good_point(effort=[0, 0, 0, 0, math.nan, 0])]),
    "-inf effort": message(["hip", "knee"], [point(0.0, effort=[-math.inf, 0.0])]),
    "decreasing times": message(FULL_NAMES, [good_point(0.2), good_point(0.1)]),
    "repeated time": message(FULL_NAMES, [good_point(0.1), good_point(0.1)]),
    "negative time": message(["hip", "knee"], [JointTrajectoryPoint(
        effort=[1.0, 1.0], time_from_start=Duration(sec=-1, nanosec=0))]),
    "negative kp": message(FULL_NAMES, [good_point(positions=[0.1, 0.2, -1, 10, 1, 1])]),
    "negative kd": message(FULL_NAMES, [good_point(positions=[0.1, 0.2, 10, 10, 1, -0.1])]),
    "kp above 1000": message(FULL_NAMES, [good_point(positions=[0.1, 0.2, 10, 1000.5, 1, 1])]),
    "kd above 100": message(FULL_NAMES, [good_point(positions=[0.1, 0.2, 10, 10, 100.5, 1])]),
}




def expected_reason(case: str) -> str:
    """A fragment of the refusal each malformed case must give (so it fails for its reason)."""
    for words, fragment in (
        (("repeated joint", "repeated gain"), "repeated name"),
        (("unknown", "rail", "nested", "case"), "unknown name"),
        (("no actuated", "no names"), "no actuated joint"),
        (("not named",), "does not name"),
        (("without positions",), "need positions"),
        (("no points",), "no points"),
        (("short", "long", "ragged", "one point", "joints only"), "must be empty or hold"),
        (("nan", "inf"), "non-finite"),
        (("time",), "time_from_start"),
        (("kp", "kd"), "must lie in"),
    ):
        if any(word in case for word in words):
            return fragment
    raise AssertionError(case)


@pytest.mark.parametrize("case", sorted(BAD_MESSAGES))
def test_malformed_messages_are_refused(case):
    with pytest.raises(MessageError, match=expected_reason(case)):
        setpoint_trajectory_from_msg(BAD_MESSAGES[case])


def test_the_good_point_of_the_malformed_cases_is_good():
    # the malformed cases above differ from an accepted message in one thing only
    trajectory = setpoint_trajectory_from_msg(message(FULL_NAMES, [good_point(0.0),
                                                                   good_point(0.1)]))
    assert_array_equal(trajectory.kp_nm_per_rad, [[10, 10], [10, 10]])


# --- heartbeat -----------------------------------------------------------------------------


def test_heartbeat_carries_the_newest_processed_stamp():
    msg = heartbeat_to_msg(1700000000.25, "controller")
    assert isinstance(msg, Header)
    assert (msg.stamp.sec, msg.stamp.nanosec) == (1700000000, 250_000_000)
    assert msg.frame_id == "controller"
    default = heartbeat_to_msg(3.5)
    assert (default.stamp.sec, default.stamp.nanosec, default.frame_id) == (3, 500_000_000, "")
    carry = heartbeat_to_msg(2.9999999999)  # rounds to the next second, not nanosec = 1e9
    assert (carry.stamp.sec, carry.stamp.nanosec) == (3, 0)


# --- the bridge's byte-level publishing and the controller's byte-level reading ---------------


def test_state_stream_encoder_bytes_are_the_messages_rclpy_reads():
    """The CDR bytes the bridge publishes decode, with rclpy's own deserialiser, to the
    messages leg_state_to_msg / wrench_to_msg build (the recorded bags are read with the
    independent mcap decoder in the force logger's tests)."""
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from qddleg_core.records import LegState, WrenchSample
    from qddleg_msgs_py.conversions import (
        StateStreamEncoder,
        leg_state_from_cdr,
        leg_state_to_msg,
        vertical_force_from_cdr,
        wrench_to_msg,
    )

    encoder = StateStreamEncoder()
    rng = np.random.default_rng(3)
    for stamp in (0.0, 1.25, 12345.999999999, 7.0000000004):
        state = LegState(stamp, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
        data = encoder.state(state)
        assert deserialize_message(data, JointState) == leg_state_to_msg(state)
        back = leg_state_from_cdr(data)
        assert back.stamp_s == pytest.approx(stamp, abs=1e-9)
        np.testing.assert_array_equal(back.position, state.position)
        np.testing.assert_array_equal(back.velocity, state.velocity)
        np.testing.assert_array_equal(back.effort, state.effort)
        wrench = WrenchSample(stamp, rng.normal(size=3), rng.normal(size=3), "ground")
        wrench_bytes = encoder.wrench(wrench)
        assert deserialize_message(wrench_bytes, WrenchStamped) == wrench_to_msg(wrench)
        assert vertical_force_from_cdr(wrench_bytes) == (
            pytest.approx(stamp, abs=1e-9), wrench.force[2]
        )
    # another frame takes the slow path, same message
    other = WrenchSample(2.0, np.ones(3), np.zeros(3), "sensor")
    assert deserialize_message(encoder.wrench(other), WrenchStamped) == wrench_to_msg(other)


def test_leg_state_from_cdr_applies_the_contract_of_leg_state_from_msg():
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from qddleg_msgs_py.conversions import leg_state_from_cdr, leg_state_from_msg

    def raw(**fields) -> bytes:
        msg = JointState(**fields)
        msg.header.stamp.sec = 3
        return bytes(serialize_message(msg))

    shuffled = dict(name=["knee", "rail", "hip"], position=[3.0, 1.0, 2.0],
                    velocity=[6.0, 4.0, 5.0], effort=[9.0, 7.0, 8.0])
    state = leg_state_from_cdr(raw(**shuffled))
    reference = leg_state_from_msg(JointState(**shuffled))
    np.testing.assert_array_equal(state.position, reference.position)
    np.testing.assert_array_equal(state.effort, [7.0, 8.0, 9.0])
    no_effort = leg_state_from_cdr(raw(name=["rail", "hip", "knee"], position=[1.0] * 3,
                                       velocity=[0.0] * 3))
    np.testing.assert_array_equal(no_effort.effort, [0.0, 0.0, 0.0])
    for bad, reason in (
        (dict(name=["rail", "hip"], position=[1.0] * 2, velocity=[0.0] * 2), "lacks joint"),
        (dict(name=["rail", "hip", "knee"], position=[1.0] * 2, velocity=[0.0] * 3),
         "position has 2 values"),
        (dict(name=["rail", "hip", "knee"], position=[1.0, math.nan, 0.0], velocity=[0.0] * 3),
         "non-finite"),
    ):
        with pytest.raises(MessageError, match=reason):
            leg_state_from_cdr(raw(**bad))
    with pytest.raises(MessageError):
        leg_state_from_cdr(b"\x00\x01\x00\x00\x01")  # truncated
