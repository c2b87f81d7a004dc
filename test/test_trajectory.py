"""SetpointTrajectory validation and factories, and TrajectoryPlayer's one interpolation.

References: scipy's CubicHermiteSpline (positions, and its derivative for the velocity
setpoint), finite differences, numpy's linear interpolation and hand-computed values.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.interpolate import CubicHermiteSpline

from qddleg_core.errors import CommandError
from qddleg_core.trajectory import (
    GAIN_MAX_KD_NM_S_PER_RAD,
    GAIN_MAX_KP_NM_PER_RAD,
    LeadIn,
    SetpointTrajectory,
    TrajectoryPlayer,
)

TIGHT = {"rtol": 1e-12, "atol": 1e-12}


def random_points(rng: np.random.Generator, count: int, first_s: float = 0.0) -> dict:
    """Random point tables: increasing times (segments >= 0.05 s), values of order 1."""
    times = first_s + np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 0.4, count - 1))])
    return {
        "time_from_start_s": times,
        "position_rad": rng.uniform(-2.0, 2.0, (count, 2)),
        "velocity_rad_s": rng.uniform(-5.0, 5.0, (count, 2)),
        "feedforward_nm": rng.uniform(-3.0, 3.0, (count, 2)),
        "kp_nm_per_rad": rng.uniform(0.0, 50.0, (count, 2)),
        "kd_nm_s_per_rad": rng.uniform(0.0, 2.0, (count, 2)),
    }


def build(points: dict, start_s: float = math.nan, **flags: bool) -> SetpointTrajectory:
    return SetpointTrajectory(
        start_s,
        points["time_from_start_s"],
        points["position_rad"],
        points["velocity_rad_s"],
        points["feedforward_nm"],
        points["kp_nm_per_rad"],
        points["kd_nm_s_per_rad"],
        **flags,
    )


def evaluate(player: TrajectoryPlayer, times_s: np.ndarray) -> dict[str, np.ndarray]:
    """Every field of the player's setpoints at ``times_s``, as (len, 2) arrays."""
    setpoints = [player.setpoint_at(float(t)) for t in times_s]
    return {
        name: np.array([getattr(s, name) for s in setpoints])
        for name in (
            "position_rad",
            "velocity_rad_s",
            "feedforward_nm",
            "kp_nm_per_rad",
            "kd_nm_s_per_rad",
        )
    }


def segment_index(times: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Index of the point starting the segment each tau lies in (a point starts its own)."""
    return np.searchsorted(times, tau, side="right") - 1


def one_point(**overrides: object) -> dict:
    points = {
        "time_from_start_s": [0.0],
        "position_rad": [[0.1, 0.2]],
        "velocity_rad_s": [[0.0, 0.0]],
        "feedforward_nm": [[0.0, 0.0]],
        "kp_nm_per_rad": [[1.0, 1.0]],
        "kd_nm_s_per_rad": [[0.1, 0.1]],
    }
    points.update(overrides)
    return points


# --- validation ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "overrides",
    [
        {"position_rad": [[0.1, 0.2, 0.3]]},
        {"velocity_rad_s": [0.0, 0.0]},
        {"feedforward_nm": [[0.0, 0.0], [0.0, 0.0]]},
        {"kp_nm_per_rad": [[1.0]]},
        {"kd_nm_s_per_rad": np.zeros((1, 2, 1))},
        {"time_from_start_s": []},
        {"position_rad": [[math.nan, 0.0]]},
        {"velocity_rad_s": [[0.0, math.inf]]},
        {"feedforward_nm": [[-math.inf, 0.0]]},
        {"kp_nm_per_rad": [[math.nan, 1.0]]},
        {"kd_nm_s_per_rad": [[0.1, math.nan]]},
        {"time_from_start_s": [math.nan]},
        {"time_from_start_s": [math.inf]},
        {"time_from_start_s": [-1e-9]},
        {"kp_nm_per_rad": [[-1e-9, 1.0]]},
        {"kp_nm_per_rad": [[1.0, GAIN_MAX_KP_NM_PER_RAD * (1 + 1e-12)]]},
        {"kd_nm_s_per_rad": [[-1e-9, 0.0]]},
        {"kd_nm_s_per_rad": [[GAIN_MAX_KD_NM_S_PER_RAD + 1e-9, 0.0]]},
    ],
)
def test_bad_points_are_refused(overrides):
    with pytest.raises(CommandError):
        build(one_point(**overrides))


@pytest.mark.parametrize("times", [[0.0, 0.0], [0.0, 0.2, 0.1], [0.3, 0.3 - 1e-12], [-0.1, 0.2]])
def test_times_must_strictly_increase_from_zero_or_later(times):
    count = len(times)
    with pytest.raises(CommandError):
        SetpointTrajectory.from_points(times, np.zeros((count, 2)), np.zeros((count, 2)),
                                       np.zeros((count, 2)), (0.0, 0.0), (0.0, 0.0))


def test_valid_edges_are_accepted():
    trajectory = build(
        one_point(
            time_from_start_s=[0.0],
            kp_nm_per_rad=[[GAIN_MAX_KP_NM_PER_RAD, 0.0]],
            kd_nm_s_per_rad=[[0.0, GAIN_MAX_KD_NM_S_PER_RAD]],
        )
    )
    assert GAIN_MAX_KP_NM_PER_RAD == 1000.0 and GAIN_MAX_KD_NM_S_PER_RAD == 100.0
    assert trajectory.point_count == 1 and trajectory.duration_s == 0.0
    assert math.isnan(trajectory.start_s)
    assert build(one_point(), start_s=-3.5).start_s == -3.5


@pytest.mark.parametrize("start", [math.inf, -math.inf])
def test_infinite_start_is_refused(start):
    with pytest.raises(CommandError):
        build(one_point(), start_s=start)


def test_stiffness_without_positions_is_refused_damping_is_not():
    with pytest.raises(CommandError, match="kp"):
        build(one_point(kp_nm_per_rad=[[0.0, 1e-6]]), has_position=False)
    trajectory = build(
        one_point(kp_nm_per_rad=[[0.0, 0.0]], kd_nm_s_per_rad=[[0.3, 0.4]]), has_position=False
    )
    assert not trajectory.has_position and not trajectory.holds_position


def test_tables_are_copies_of_the_inputs():
    points = random_points(np.random.default_rng(1), 3)
    reference = {key: np.array(value) for key, value in points.items()}
    trajectory = build(points)
    for value in points.values():
        value *= 0.0
    for key, value in reference.items():
        assert_array_equal(getattr(trajectory, key), value)


# --- factories and composition -------------------------------------------------------------


def test_from_points_broadcasts_one_gain_pair_to_every_point():
    trajectory = SetpointTrajectory.from_points(
        [0.0, 0.1, 0.3], [[0, 1], [2, 3], [4, 5]], [[0, 0], [1, 1], [0, 0]],
        [[0.5, 0.5], [0, 0], [0, 0]], (10.0, 20.0), (0.5, 0.7), start_s=2.0,
    )
    assert trajectory.start_s == 2.0
    assert_array_equal(trajectory.time_from_start_s, [0.0, 0.1, 0.3])
    assert_array_equal(trajectory.kp_nm_per_rad, [[10.0, 20.0]] * 3)
    assert_array_equal(trajectory.kd_nm_s_per_rad, [[0.5, 0.7]] * 3)
    assert_array_equal(trajectory.position_rad, [[0, 1], [2, 3], [4, 5]])
    assert trajectory.has_position and trajectory.has_velocity and trajectory.holds_position
    assert trajectory.point_count == 3 and trajectory.duration_s == pytest.approx(0.3)
    # per-point gains pass through as given
    per_point = SetpointTrajectory.from_points(
        [0.0, 1.0], np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)),
        [[1, 2], [3, 4]], [[0, 0], [5, 6]],
    )
    assert_array_equal(per_point.kp_nm_per_rad, [[1, 2], [3, 4]])
    assert_array_equal(per_point.kd_nm_s_per_rad, [[0, 0], [5, 6]])
    assert math.isnan(per_point.start_s)


def test_hold_zero_torque_damping_effort_factories():
    hold = SetpointTrajectory.hold((0.3, -1.2), (40.0, 30.0), (1.0, 0.8), (0.2, -0.1), 5.0)
    assert hold.start_s == 5.0 and hold.point_count == 1
    assert_array_equal(hold.time_from_start_s, [0.0])
    assert_array_equal(hold.position_rad, [[0.3, -1.2]])
    assert_array_equal(hold.velocity_rad_s, [[0.0, 0.0]])
    assert_array_equal(hold.feedforward_nm, [[0.2, -0.1]])
    assert_array_equal(hold.kp_nm_per_rad, [[40.0, 30.0]])
    assert_array_equal(hold.kd_nm_s_per_rad, [[1.0, 0.8]])
    assert hold.holds_position
    assert_array_equal(SetpointTrajectory.hold((0, 0), (1, 1), (0, 0)).feedforward_nm, [[0, 0]])

    zero = SetpointTrajectory.zero_torque(1.5)
    assert zero.start_s == 1.5 and zero.point_count == 1 and not zero.holds_position
    for name in ("position_rad", "velocity_rad_s", "feedforward_nm", "kp_nm_per_rad",
                 "kd_nm_s_per_rad"):
        assert_array_equal(getattr(zero, name), np.zeros((1, 2)))
    assert math.isnan(SetpointTrajectory.zero_torque().start_s)

    for kd, expected in ((0.7, [[0.7, 0.7]]), ((0.2, 0.9), [[0.2, 0.9]])):
        damping = SetpointTrajectory.damping(kd)
        assert_array_equal(damping.kd_nm_s_per_rad, expected)
        assert_array_equal(damping.kp_nm_per_rad, np.zeros((1, 2)))
        assert_array_equal(damping.feedforward_nm, np.zeros((1, 2)))
        assert_array_equal(damping.velocity_rad_s, np.zeros((1, 2)))
        assert not damping.holds_position
    with pytest.raises(CommandError):
        SetpointTrajectory.damping(-1.0)

    effort = SetpointTrajectory.effort((1.5, -2.5), start_s=0.25)
    assert effort.start_s == 0.25
    assert_array_equal(effort.feedforward_nm, [[1.5, -2.5]])
    assert_array_equal(effort.kp_nm_per_rad, np.zeros((1, 2)))
    assert_array_equal(effort.kd_nm_s_per_rad, np.zeros((1, 2)))
    assert not effort.has_position and not effort.has_velocity
    with pytest.raises(CommandError):
        SetpointTrajectory.effort((math.nan, 0.0))


def test_then_appends_the_other_points_after_a_gap():
    rng = np.random.default_rng(2)
    first = build(random_points(rng, 3), start_s=4.0)
    second = build(random_points(rng, 2, first_s=0.0), start_s=99.0)
    joined = first.then(second, 0.25)
    assert joined.start_s == 4.0  # the other's start is not used
    expected_times = np.concatenate(
        [first.time_from_start_s, second.time_from_start_s + first.duration_s + 0.25]
    )
    assert_allclose(joined.time_from_start_s, expected_times, **TIGHT)
    for name in ("position_rad", "velocity_rad_s", "feedforward_nm", "kp_nm_per_rad",
                 "kd_nm_s_per_rad"):
        assert_array_equal(getattr(joined, name),
                           np.vstack([getattr(first, name), getattr(second, name)]))
    assert joined.has_position and joined.has_velocity
    # a gap of 0 is fine when the other's first point is later than 0, not otherwise
    later = build(random_points(rng, 2, first_s=0.1))
    assert joined.then(later, 0.0).point_count == 7
    with pytest.raises(CommandError):
        first.then(second, 0.0)
    # flags combine: no positions / no velocities anywhere once one part lacks them
    effort = SetpointTrajectory.effort((1.0, 1.0))
    combined = SetpointTrajectory.zero_torque().then(effort, 0.1)
    assert not combined.has_position and not combined.has_velocity
    with pytest.raises(CommandError, match="kp"):
        SetpointTrajectory.hold((0, 0), (1, 1), (0, 0)).then(effort, 0.1)


def test_with_start_and_same_points():
    rng = np.random.default_rng(3)
    points = random_points(rng, 4)
    original = build(points)
    moved = original.with_start(12.5)
    assert moved.start_s == 12.5 and math.isnan(original.start_s)
    assert moved.same_points(original) and original.same_points(moved)
    assert original.same_points(build(points, start_s=1.0))
    for key in points:
        changed = {k: np.array(v, dtype=float) for k, v in points.items()}
        changed[key][-1] = changed[key][-1] + 0.01
        assert not original.same_points(build(changed)), key
    assert not original.same_points(build(points, has_velocity=False))
    shorter = {k: np.asarray(v)[:3] for k, v in points.items()}
    assert not original.same_points(build(shorter))
    effort = SetpointTrajectory.effort((0.0, 0.0))
    assert not SetpointTrajectory.zero_torque().same_points(effort)  # same numbers, flags differ


def test_holds_position_is_any_stiffness():
    points = random_points(np.random.default_rng(4), 3)
    points["kp_nm_per_rad"] = np.zeros((3, 2))
    assert not build(points).holds_position
    points["kp_nm_per_rad"][2, 1] = 1e-3
    assert build(points).holds_position


# --- the player ----------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_positions_are_the_cubic_hermite_spline_and_velocity_its_derivative(seed):
    rng = np.random.default_rng(seed)
    count = int(rng.integers(2, 9))
    points = random_points(rng, count)
    start = float(rng.uniform(-5.0, 50.0))
    player = TrajectoryPlayer(build(points), start)
    times = points["time_from_start_s"]
    assert player.start_s == start
    assert player.end_s == pytest.approx(start + times[-1], abs=1e-12)
    tau = np.concatenate([np.linspace(0.0, times[-1], 401)[:-1], times[:-1]])
    values = evaluate(player, start + tau)
    # the player receives start + tau; compare at the tau it actually sees
    seen = (start + tau) - start
    for j in (0, 1):
        spline = CubicHermiteSpline(times, points["position_rad"][:, j],
                                    points["velocity_rad_s"][:, j])
        assert_allclose(values["position_rad"][:, j], spline(seen), rtol=1e-10, atol=1e-10)
        assert_allclose(values["velocity_rad_s"][:, j], spline.derivative()(seen),
                        rtol=1e-9, atol=1e-9)
        # feed-forward: linear between points
        assert_allclose(values["feedforward_nm"][:, j],
                        np.interp(seen, times, points["feedforward_nm"][:, j]),
                        rtol=1e-10, atol=1e-10)
    # exact at the points (position, velocity and torque of the point)
    at_points = evaluate(player, start + times[:-1])
    assert_allclose(at_points["position_rad"], points["position_rad"][:-1], atol=1e-12)
    assert_allclose(at_points["velocity_rad_s"], points["velocity_rad_s"][:-1], atol=1e-9)
    assert_allclose(at_points["feedforward_nm"], points["feedforward_nm"][:-1], atol=1e-12)
    # gains: the values of the segment's first point
    index = segment_index(times, seen)
    assert_array_equal(values["kp_nm_per_rad"], points["kp_nm_per_rad"][index])
    assert_array_equal(values["kd_nm_s_per_rad"], points["kd_nm_s_per_rad"][index])


@pytest.mark.parametrize("seed", range(3))
def test_velocity_setpoint_matches_finite_differences_of_the_position(seed):
    rng = np.random.default_rng(100 + seed)
    points = random_points(rng, 6)
    times = points["time_from_start_s"]
    player = TrajectoryPlayer(build(points), 0.0)
    h = 1e-6
    tau = rng.uniform(0.0, times[-1], 200)
    tau = tau[np.min(np.abs(tau[:, None] - times[None, :]), axis=1) > 10 * h]
    ahead = evaluate(player, tau + h)["position_rad"]
    behind = evaluate(player, tau - h)["position_rad"]
    velocity = evaluate(player, tau)["velocity_rad_s"]
    assert_allclose((ahead - behind) / (2 * h), velocity, rtol=1e-6, atol=1e-6)
    # C1 at interior points: the one-sided slopes (second order) are the point's velocity
    step = 1e-5

    def q(t: float) -> np.ndarray:
        return player.setpoint_at(t).position_rad

    for k in range(1, len(times) - 1):
        t = times[k]
        left = (3 * q(t) - 4 * q(t - step) + q(t - 2 * step)) / (2 * step)
        right = (-3 * q(t) + 4 * q(t + step) - q(t + 2 * step)) / (2 * step)
        assert_allclose(left, points["velocity_rad_s"][k], atol=1e-4)
        assert_allclose(right, points["velocity_rad_s"][k], atol=1e-4)


def test_hermite_against_hand_computed_values():
    # one segment of 2 s: p(0)=1, p(2)=3, slopes 0.5 and -1 (hip); knee a straight line
    trajectory = SetpointTrajectory.from_points(
        [0.0, 2.0], [[1.0, 0.0], [3.0, 4.0]], [[0.5, 2.0], [-1.0, 2.0]], [[0, 0], [0, 0]],
        (1.0, 1.0), (0.0, 0.0),
    )
    setpoint = TrajectoryPlayer(trajectory, 10.0).setpoint_at(11.0)
    # cubic a + b t + c t^2 + d t^3 with p(0)=1, p'(0)=0.5, p(2)=3, p'(2)=-1:
    # c = (3 (p1-p0)/h - 2 v0 - v1)/h = 1.5, d = (v0 + v1 - 2 (p1-p0)/h)/h^2 = -0.625
    # (check: p(2) = 1 + 1 + 6 - 5 = 3, p'(2) = 0.5 + 6 - 7.5 = -1); at t = 1:
    assert setpoint.position_rad[0] == pytest.approx(1 + 0.5 + 1.5 - 0.625, abs=1e-14)
    assert setpoint.velocity_rad_s[0] == pytest.approx(0.5 + 3.0 - 3 * 0.625, abs=1e-14)
    assert setpoint.position_rad[1] == pytest.approx(2.0, abs=1e-14)
    assert setpoint.velocity_rad_s[1] == pytest.approx(2.0, abs=1e-14)


def test_without_velocities_positions_are_linear_with_their_slope_as_velocity():
    rng = np.random.default_rng(7)
    points = random_points(rng, 5)
    times = points["time_from_start_s"]
    player = TrajectoryPlayer(build(points, has_velocity=False), 1.0)
    tau = np.concatenate([np.linspace(0.0, times[-1], 301)[:-1], times[:-1]])
    values = evaluate(player, 1.0 + tau)
    seen = (1.0 + tau) - 1.0
    index = segment_index(times, seen)
    slopes = np.diff(points["position_rad"], axis=0) / np.diff(times)[:, None]
    for j in (0, 1):
        assert_allclose(values["position_rad"][:, j],
                        np.interp(seen, times, points["position_rad"][:, j]),
                        rtol=1e-10, atol=1e-10)
        assert_allclose(values["feedforward_nm"][:, j],
                        np.interp(seen, times, points["feedforward_nm"][:, j]),
                        rtol=1e-10, atol=1e-10)
    assert_allclose(values["velocity_rad_s"], slopes[index], rtol=1e-12, atol=1e-12)
    assert_array_equal(values["kp_nm_per_rad"], points["kp_nm_per_rad"][index])


def test_effort_only_trajectory_has_no_position_or_velocity_setpoint():
    rng = np.random.default_rng(8)
    points = random_points(rng, 4)
    points["kp_nm_per_rad"] = np.zeros((4, 2))
    times = points["time_from_start_s"]
    player = TrajectoryPlayer(build(points, has_position=False, has_velocity=False), 0.0)
    tau = np.linspace(0.0, times[-1] + 0.5, 200)
    values = evaluate(player, tau)
    assert_array_equal(values["position_rad"], np.zeros((200, 2)))
    assert_array_equal(values["velocity_rad_s"], np.zeros((200, 2)))
    for j in (0, 1):
        assert_allclose(values["feedforward_nm"][:, j],
                        np.interp(tau, times, points["feedforward_nm"][:, j]), atol=1e-12)
    index = np.minimum(segment_index(times, tau), len(times) - 1)
    assert_array_equal(values["kd_nm_s_per_rad"], points["kd_nm_s_per_rad"][index])


def test_gains_switch_exactly_at_a_point():
    trajectory = SetpointTrajectory.from_points(
        [0.0, 0.5, 1.0], np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)),
        [[10, 11], [20, 21], [30, 31]], [[1, 2], [3, 4], [5, 6]],
    )
    player = TrajectoryPlayer(trajectory, 2.0)
    before = player.setpoint_at(np.nextafter(2.5, -math.inf))
    at = player.setpoint_at(2.5)
    assert_array_equal(before.kp_nm_per_rad, [10, 11])
    assert_array_equal(before.kd_nm_s_per_rad, [1, 2])
    assert_array_equal(at.kp_nm_per_rad, [20, 21])
    assert_array_equal(at.kd_nm_s_per_rad, [3, 4])
    assert_array_equal(player.setpoint_at(np.nextafter(3.0, -math.inf)).kp_nm_per_rad, [20, 21])
    assert_array_equal(player.setpoint_at(3.0).kp_nm_per_rad, [30, 31])


def test_after_the_last_point_the_last_point_is_held():
    rng = np.random.default_rng(9)
    points = random_points(rng, 4)
    times = points["time_from_start_s"]
    player = TrajectoryPlayer(build(points), 3.0)
    for t in (3.0 + times[-1], 3.0 + times[-1] + 1e-9, 3.0 + times[-1] + 0.3, 1e6):
        setpoint = player.setpoint_at(t)
        assert_array_equal(setpoint.position_rad, points["position_rad"][-1])
        assert_array_equal(setpoint.velocity_rad_s, [0.0, 0.0])
        assert_array_equal(setpoint.feedforward_nm, points["feedforward_nm"][-1])
        assert_array_equal(setpoint.kp_nm_per_rad, points["kp_nm_per_rad"][-1])
        assert_array_equal(setpoint.kd_nm_s_per_rad, points["kd_nm_s_per_rad"][-1])
    # a one-point trajectory is a hold from its start on
    hold = TrajectoryPlayer(SetpointTrajectory.hold((0.4, 0.5), (9, 8), (1, 2), (3, 4)), 7.0)
    assert player.end_s == pytest.approx(3.0 + times[-1], abs=1e-12) and hold.end_s == 7.0
    setpoint = hold.setpoint_at(7.5)
    assert_array_equal(setpoint.position_rad, [0.4, 0.5])
    assert_array_equal(setpoint.feedforward_nm, [3, 4])
    assert_array_equal(setpoint.kp_nm_per_rad, [9, 8])
    # an effort-only trajectory holds its last torque
    effort = TrajectoryPlayer(SetpointTrajectory.effort((1.0, -2.0)), 0.0).setpoint_at(5.0)
    assert_array_equal(effort.feedforward_nm, [1.0, -2.0])
    assert_array_equal(effort.position_rad, [0.0, 0.0])
    assert_array_equal(effort.kp_nm_per_rad, [0.0, 0.0])


@pytest.mark.parametrize("seed", range(4))
def test_lead_in_is_the_hermite_from_the_given_setpoint(seed):
    rng = np.random.default_rng(200 + seed)
    points = random_points(rng, 4, first_s=float(rng.uniform(0.05, 0.5)))
    times = points["time_from_start_s"]
    lead = LeadIn(
        tuple(rng.uniform(-1, 1, 2).tolist()),
        tuple(rng.uniform(-3, 3, 2).tolist()),
        tuple(rng.uniform(-2, 2, 2).tolist()),
    )
    start = float(rng.uniform(0.0, 10.0))
    player = TrajectoryPlayer(build(points), start, lead)
    tau = np.concatenate([np.linspace(0.0, times[-1], 401)[:-1], times[:-1]])
    seen = (start + tau) - start
    values = evaluate(player, start + tau)
    knots = np.concatenate([[0.0], times])
    for j in (0, 1):
        # the lead-in is one more Hermite segment in front: the whole is one C1 spline
        spline = CubicHermiteSpline(
            knots,
            np.concatenate([[lead.position_rad[j]], points["position_rad"][:, j]]),
            np.concatenate([[lead.velocity_rad_s[j]], points["velocity_rad_s"][:, j]]),
        )
        assert_allclose(values["position_rad"][:, j], spline(seen), rtol=1e-10, atol=1e-10)
        assert_allclose(values["velocity_rad_s"][:, j], spline.derivative()(seen),
                        rtol=1e-9, atol=1e-9)
        ramp = np.concatenate([[lead.feedforward_nm[j]], points["feedforward_nm"][:, j]])
        assert_allclose(values["feedforward_nm"][:, j], np.interp(seen, knots, ramp),
                        rtol=1e-10, atol=1e-10)
    # the lead-in runs with the first point's gains
    index = np.maximum(segment_index(times, seen), 0)
    assert_array_equal(values["kp_nm_per_rad"], points["kp_nm_per_rad"][index])
    assert_array_equal(values["kd_nm_s_per_rad"], points["kd_nm_s_per_rad"][index])
    # before the start: the lead-in's own setpoint
    early = player.setpoint_at(start - 1.0)
    assert_allclose(early.position_rad, lead.position_rad, atol=1e-14)
    assert_allclose(early.velocity_rad_s, lead.velocity_rad_s, atol=1e-14)
    assert_allclose(early.feedforward_nm, lead.feedforward_nm, atol=1e-14)
    assert_array_equal(early.kp_nm_per_rad, points["kp_nm_per_rad"][0])


def test_lead_in_without_velocities_ends_at_rest_then_goes_linear():
    lead = LeadIn((0.0, 1.0), (2.0, 0.0), (0.0, 0.0))
    trajectory = build(
        {
            "time_from_start_s": [0.5, 1.5],
            "position_rad": [[1.0, 0.0], [2.0, -1.0]],
            "velocity_rad_s": [[9.0, 9.0], [9.0, 9.0]],  # ignored: has_velocity=False
            "feedforward_nm": [[0.0, 0.0], [0.0, 0.0]],
            "kp_nm_per_rad": [[5.0, 5.0], [5.0, 5.0]],
            "kd_nm_s_per_rad": [[0.0, 0.0], [0.0, 0.0]],
        },
        has_velocity=False,
    )
    player = TrajectoryPlayer(trajectory, 0.0, lead)
    tau = np.linspace(0.0, 0.5, 51)[:-1]
    values = evaluate(player, tau)
    for j in (0, 1):
        spline = CubicHermiteSpline([0.0, 0.5], [lead.position_rad[j], [1.0, 0.0][j]],
                                    [lead.velocity_rad_s[j], 0.0])
        assert_allclose(values["position_rad"][:, j], spline(tau), atol=1e-12)
        assert_allclose(values["velocity_rad_s"][:, j], spline.derivative()(tau), atol=1e-11)
    linear = player.setpoint_at(1.0)
    assert_allclose(linear.position_rad, [1.5, -0.5], atol=1e-14)
    assert_allclose(linear.velocity_rad_s, [1.0, -1.0], atol=1e-14)


def test_lead_in_of_an_effort_trajectory_ramps_the_torque_only():
    lead = LeadIn((0.3, 0.4), (1.0, 1.0), (2.0, -2.0))
    trajectory = build(
        {
            "time_from_start_s": [0.2],
            "position_rad": [[0.0, 0.0]],
            "velocity_rad_s": [[0.0, 0.0]],
            "feedforward_nm": [[1.0, 1.0]],
            "kp_nm_per_rad": [[0.0, 0.0]],
            "kd_nm_s_per_rad": [[0.0, 0.0]],
        },
        has_position=False,
        has_velocity=False,
    )
    setpoint = TrajectoryPlayer(trajectory, 1.0, lead).setpoint_at(1.05)
    assert_allclose(setpoint.feedforward_nm, [2.0 - 0.25, -2.0 + 0.75], atol=1e-14)
    assert_array_equal(setpoint.position_rad, [0.0, 0.0])
    assert_array_equal(setpoint.velocity_rad_s, [0.0, 0.0])


def test_a_lead_in_is_not_used_when_the_first_point_is_at_zero():
    points = random_points(np.random.default_rng(10), 3)
    lead = LeadIn((5.0, 5.0), (5.0, 5.0), (5.0, 5.0))
    with_lead = TrajectoryPlayer(build(points), 2.0, lead)
    without = TrajectoryPlayer(build(points), 2.0)
    for t in (1.0, 2.0, 2.03, 2.0 + points["time_from_start_s"][1]):
        a, b = with_lead.setpoint_at(t), without.setpoint_at(t)
        assert_array_equal(a.position_rad, b.position_rad)
        assert_array_equal(a.feedforward_nm, b.feedforward_nm)
    assert_array_equal(with_lead.setpoint_at(2.0).position_rad, points["position_rad"][0])


def test_without_a_lead_in_the_first_point_is_held_until_its_time():
    points = random_points(np.random.default_rng(11), 3, first_s=0.4)
    player = TrajectoryPlayer(build(points), 1.0)
    for t in (0.0, 1.0, 1.2, np.nextafter(1.4, -math.inf)):
        setpoint = player.setpoint_at(t)
        assert_array_equal(setpoint.position_rad, points["position_rad"][0])
        assert_array_equal(setpoint.feedforward_nm, points["feedforward_nm"][0])
        assert_array_equal(setpoint.kp_nm_per_rad, points["kp_nm_per_rad"][0])
        assert_array_equal(setpoint.kd_nm_s_per_rad, points["kd_nm_s_per_rad"][0])


def test_the_hold_before_the_first_point_commands_zero_velocity():
    points = random_points(np.random.default_rng(12), 3, first_s=0.4)
    points["velocity_rad_s"][0] = [1.5, -2.0]
    player = TrajectoryPlayer(build(points), 1.0)
    assert_array_equal(player.setpoint_at(1.2).velocity_rad_s, [0.0, 0.0])
