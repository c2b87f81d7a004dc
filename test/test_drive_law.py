"""The one drive law, ActuatorSetpoint and DriveLaw's envelope clip, against a second
implementation of the envelope written here from its documented semantics
(:mod:`qddleg_core.actuator`):

* motoring (torque with the speed, or speed 0): ``min(peak, stall (1 - |w| / w0))``, >= 0;
* braking (torque opposing the speed): ``peak``;
* box: ``peak`` while ``|w| <= w0``, no motoring torque beyond.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from qddleg_core.actuator import TorqueSpeedEnvelope
from qddleg_core.backend import ActuatorSetpoint, DriveLaw, drive_law_nm

LINE = TorqueSpeedEnvelope(peak_torque_nm=3.0, stall_torque_nm=4.0, no_load_speed_rad_s=20.0)
BOX = TorqueSpeedEnvelope.box(2.0, 10.0)
# where the line meets the peak: 4 (1 - w / 20) = 3 at w = 5
EDGE_SPEEDS = [0.0, 5.0, 10.0, 20.0, np.nextafter(10.0, 11.0), np.nextafter(20.0, 21.0),
               np.nextafter(10.0, 0.0)]


def reference_limit(envelope_kind: str, peak: float, stall: float, w0: float, torque: float,
                    speed: float) -> float:
    """Largest |torque| for ``torque``'s sign at ``speed`` (the documented envelope)."""
    opposing = (torque > 0 and speed < 0) or (torque < 0 and speed > 0)
    if opposing:
        return peak
    if envelope_kind == "box":
        return peak if abs(speed) <= w0 else 0.0
    voltage_line = stall - stall * abs(speed) / w0
    return min(peak, max(voltage_line, 0.0))


def reference_clip(envelope: TorqueSpeedEnvelope, torque: float, speed: float) -> float:
    limit = reference_limit(envelope.kind, envelope.peak_torque_nm, envelope.stall_torque_nm,
                            envelope.no_load_speed_rad_s, torque, speed)
    if abs(torque) <= limit:
        return torque
    return limit if torque > 0 else -limit


def grid(envelope: TorqueSpeedEnvelope) -> tuple[np.ndarray, np.ndarray]:
    peak, w0 = envelope.peak_torque_nm, envelope.no_load_speed_rad_s
    torques = np.unique(np.concatenate([
        np.linspace(-2.5 * peak, 2.5 * peak, 41), [peak, -peak, 0.0, 1.5, -1.5],
        [np.nextafter(peak, 0.0), np.nextafter(-peak, 0.0), 1e-12, -1e-12],
    ]))
    edges = np.array(EDGE_SPEEDS)
    speeds = np.unique(np.concatenate([
        np.linspace(-2.0 * w0, 2.0 * w0, 81), edges, -edges, [1e-12, -1e-12],
    ]))
    return torques, speeds


# --- the law -------------------------------------------------------------------------------


def test_drive_law_is_feedforward_plus_stiffness_plus_damping():
    assert drive_law_nm(1.0, 2.0, 10.0, 0.5, 0.3, 0.8, 1.0) == pytest.approx(
        0.3 + 10.0 * 0.2 + 0.5 * 1.0, abs=1e-15
    )
    rng = np.random.default_rng(0)
    q_des, qd_des, kp, kd, ff, q, qd = rng.uniform(-5, 5, (7, 50))
    assert_allclose(drive_law_nm(q_des, qd_des, kp, kd, ff, q, qd),
                    ff + kp * q_des - kp * q + kd * qd_des - kd * qd, rtol=1e-12, atol=1e-12)


def test_actuator_setpoint_torque_and_factories():
    setpoint = ActuatorSetpoint(np.array([0.5, -0.5]), np.array([1.0, 2.0]),
                                np.array([10.0, 20.0]), np.array([0.5, 0.25]),
                                np.array([0.1, -0.2]))
    tau = setpoint.torque_nm(np.array([0.4, -0.3]), np.array([0.0, 4.0]))
    assert_allclose(tau, [0.1 + 10 * 0.1 + 0.5 * 1.0, -0.2 + 20 * -0.2 + 0.25 * -2.0],
                    rtol=1e-14)
    # lists are accepted as the state
    assert_allclose(setpoint.torque_nm([0.4, -0.3], [0.0, 4.0]), tau, rtol=1e-15)

    state = (np.array([1.0, -2.0]), np.array([3.0, -4.0]))
    assert_array_equal(ActuatorSetpoint.zero_torque().torque_nm(*state), [0.0, 0.0])
    assert_allclose(ActuatorSetpoint.damping(0.5).torque_nm(*state), [-1.5, 2.0], rtol=1e-15)
    assert_allclose(ActuatorSetpoint.damping([0.5, 2.0]).torque_nm(*state), [-1.5, 8.0],
                    rtol=1e-15)
    assert_array_equal(ActuatorSetpoint.effort([1.25, -0.75]).torque_nm(*state), [1.25, -0.75])
    damping = ActuatorSetpoint.damping(0.5)
    assert_array_equal(damping.kp_nm_per_rad, [0.0, 0.0])
    assert_array_equal(damping.velocity_rad_s, [0.0, 0.0])
    assert_array_equal(damping.feedforward_nm, [0.0, 0.0])


def test_a_setpoint_is_a_constant_source():
    setpoint = ActuatorSetpoint.effort([1.0, 2.0])
    for t in (-1.0, 0.0, 3.5, 1e9):
        assert setpoint.setpoint_at(t) is setpoint


# --- the envelope --------------------------------------------------------------------------


@pytest.mark.parametrize("envelope", [LINE, BOX], ids=["line", "box"])
def test_scalar_and_array_envelope_limits_agree_with_the_reference(envelope):
    torques, speeds = grid(envelope)
    tau, speed = (a.ravel() for a in np.meshgrid(torques, speeds))
    reference = np.array([
        reference_limit(envelope.kind, envelope.peak_torque_nm, envelope.stall_torque_nm,
                        envelope.no_load_speed_rad_s, t, w)
        for t, w in zip(tau.tolist(), speed.tolist())
    ])
    scalar = np.array([envelope.torque_limit_nm(t, w)
                       for t, w in zip(tau.tolist(), speed.tolist())])
    array = envelope.max_torque_nm(speed, tau)
    assert_allclose(scalar, reference, rtol=1e-15, atol=1e-15)
    assert_array_equal(array, scalar)
    # scalar arguments of max_torque_nm give a float, the same value
    for t, w in itertools.islice(zip(tau.tolist(), speed.tolist()), 0, None, 97):
        value = envelope.max_torque_nm(w, t)
        assert isinstance(value, float) and value == envelope.torque_limit_nm(t, w)


@pytest.mark.parametrize("envelope", [LINE, BOX], ids=["line", "box"])
def test_clip_is_the_same_for_scalars_and_arrays_and_matches_the_reference(envelope):
    torques, speeds = grid(envelope)
    tau, speed = (a.ravel() for a in np.meshgrid(torques, speeds))
    reference = np.array([reference_clip(envelope, t, w)
                          for t, w in zip(tau.tolist(), speed.tolist())])
    scalar = np.array([envelope.clip(t, w) for t, w in zip(tau.tolist(), speed.tolist())])
    array = envelope.clip(tau, speed)
    assert_allclose(scalar, reference, rtol=1e-15, atol=1e-15)
    assert_array_equal(array, scalar)
    # an array of torques at one scalar speed, and 0-d inputs
    assert_array_equal(envelope.clip(torques, 4.0),
                       [envelope.clip(float(t), 4.0) for t in torques])
    assert envelope.clip(np.float64(100.0), np.float64(0.0)) == envelope.peak_torque_nm
    assert envelope.clip(np.array(100.0), np.array(0.0)) == envelope.peak_torque_nm
    assert envelope.clip(-100, 0) == -envelope.peak_torque_nm  # ints


def test_envelope_values_by_hand():
    # line: stall 4, peak 3, w0 20 -- the line meets the peak at 5 rad/s
    assert LINE.clip(10.0, 0.0) == 3.0
    assert LINE.clip(10.0, 5.0) == pytest.approx(3.0, abs=1e-15)
    assert LINE.clip(10.0, 10.0) == pytest.approx(2.0, abs=1e-15)
    assert LINE.clip(-10.0, -10.0) == pytest.approx(-2.0, abs=1e-15)
    assert LINE.clip(-10.0, 10.0) == -3.0  # braking: the peak
    assert LINE.clip(10.0, -15.0) == 3.0
    assert LINE.clip(10.0, 25.0) == 0.0  # no motoring torque beyond the no-load speed
    assert LINE.clip(-10.0, 25.0) == -3.0
    assert LINE.clip(1.0, 10.0) == 1.0  # inside: unchanged
    # box: peak 2 up to 10 rad/s included
    assert BOX.clip(5.0, 10.0) == 2.0 and BOX.clip(-5.0, -10.0) == -2.0
    assert BOX.clip(5.0, np.nextafter(10.0, 11.0)) == 0.0
    assert BOX.clip(-5.0, np.nextafter(10.0, 11.0)) == -2.0  # braking beyond is allowed
    assert BOX.clip(5.0, -30.0) == 2.0


# --- DriveLaw ------------------------------------------------------------------------------


def test_drive_law_requests_the_law_and_applies_the_clip_per_joint():
    law = DriveLaw((LINE, BOX))
    rng = np.random.default_rng(5)
    expected_clipped = 0
    for _ in range(400):
        q_des, qd_des, q = rng.uniform(-1, 1, (3, 2))
        kp, kd = rng.uniform(0, 20, 2), rng.uniform(0, 1, 2)
        ff = rng.uniform(-4, 4, 2)
        qd = rng.uniform(-25, 25, 2)
        setpoint = ActuatorSetpoint(q_des, qd_des, kp, kd, ff)
        requested, applied = law.torques_nm(setpoint, q.tolist(), qd.tolist())
        expected = ff + kp * (q_des - q) + kd * (qd_des - qd)
        assert_allclose(requested, expected, rtol=1e-13, atol=1e-13)
        reference = (reference_clip(LINE, requested[0], float(qd[0])),
                     reference_clip(BOX, requested[1], float(qd[1])))
        assert applied == pytest.approx(reference, abs=1e-15)
        assert law.requested_nm(setpoint, q, qd) == requested
        expected_clipped += applied != requested
    assert 50 < expected_clipped < 400  # the sample exercises both cases
    assert law.clipped_evaluations == expected_clipped


@pytest.mark.parametrize("hip, knee", [(LINE, BOX), (BOX, LINE)])
def test_drive_law_clips_each_joint_with_its_own_envelope_on_the_grid(hip, knee):
    law = DriveLaw((hip, knee))
    torques, speeds = grid(LINE)
    count = 0
    for tau, speed in itertools.product(torques.tolist(), speeds.tolist()):
        setpoint = ActuatorSetpoint.effort([tau, tau])
        requested, applied = law.torques_nm(setpoint, [0.0, 0.0], [speed, speed])
        assert requested == (tau, tau)
        assert applied == pytest.approx(
            (reference_clip(hip, tau, speed), reference_clip(knee, tau, speed)), abs=1e-15
        )
        count += applied != requested
    assert law.clipped_evaluations == count > 0


def test_clip_to_envelope_off_applies_the_request():
    law = DriveLaw((LINE, BOX), clip_to_envelope=False)
    setpoint = ActuatorSetpoint.effort([50.0, -50.0])
    requested, applied = law.torques_nm(setpoint, [0.0, 0.0], [30.0, 30.0])
    assert requested == applied == (50.0, -50.0)
    assert law.clipped_evaluations == 0


def test_drive_law_follows_a_new_setpoint_object_every_call():
    law = DriveLaw((LINE, LINE))
    first = ActuatorSetpoint.effort([1.0, 2.0])
    second = ActuatorSetpoint(np.array([1.0, 1.0]), np.zeros(2), np.array([2.0, 2.0]),
                              np.zeros(2), np.zeros(2))
    assert law.requested_nm(first, [0.0, 0.0], [0.0, 0.0]) == (1.0, 2.0)
    assert law.requested_nm(second, [0.5, 0.25], [0.0, 0.0]) == (1.0, 1.5)
    assert law.requested_nm(first, [0.5, 0.25], [0.0, 0.0]) == (1.0, 2.0)
    # the same object twice, a new state: the state is used
    assert law.requested_nm(second, [0.0, 0.0], [9.0, 9.0]) == (2.0, 2.0)


def test_drive_law_needs_two_envelopes():
    with pytest.raises(ValueError):
        DriveLaw((LINE,))
    with pytest.raises(ValueError):
        DriveLaw((LINE, LINE, LINE))
