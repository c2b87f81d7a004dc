"""The in-memory fake backend against closed-form motion (no pybullet needed)."""

from __future__ import annotations

import numpy as np
import pytest

from qddleg_core import GRAVITY_M_S2
from qddleg_core.backend import ActuatorSetpoint
from qddleg_core.fake_backend import FakeBackend
from qddleg_core.leg import config_path, load_leg_description

LEG = load_leg_description(config_path("leg.yaml"))


def effort(hip_nm: float, knee_nm: float) -> ActuatorSetpoint:
    return ActuatorSetpoint.effort(np.array([hip_nm, knee_nm]))


def test_constant_torque_accelerates_each_joint_by_tau_over_its_inertia():
    backend = FakeBackend(LEG, physics_rate_hz=4000.0)
    tau = np.array([0.002, -0.003])
    q0 = backend.position[1:].copy()
    duration = 0.05
    backend.advance(duration, effort(*tau))
    # semi-implicit Euler of q'' = tau / I: qd = a t exactly, q = a t^2/2 + a t dt/2
    acceleration = tau / backend.inertia_kg_m2
    dt = backend.dt_s
    np.testing.assert_allclose(backend.velocity[1:], acceleration * duration, rtol=1e-9)
    expected = q0 + acceleration * (duration**2 / 2 + duration * dt / 2)
    np.testing.assert_allclose(backend.position[1:], expected, rtol=1e-9)
    np.testing.assert_allclose(backend.applied_torque_nm, tau)
    assert backend.now_s() == pytest.approx(duration)


def test_the_envelope_clips_what_the_law_requests():
    backend = FakeBackend(LEG)
    backend.advance(0.001, effort(100.0, -100.0))
    peak = LEG.knee_actuator.envelope.peak_torque_nm
    np.testing.assert_allclose(backend.requested_torque_nm, [100.0, -100.0])
    assert abs(backend.applied_torque_nm[1]) <= peak + 1e-12
    assert backend.applied_torque_nm[1] < 0.0
    assert backend.drive.clipped_evaluations > 0


def test_joints_stop_at_their_limits_and_a_free_rail_falls():
    backend = FakeBackend(LEG, hold_rail=False)
    backend.advance(1.0, effort(0.5, 0.5))
    assert backend.position[1] == pytest.approx(LEG.hip_limits.position_max_rad)
    assert backend.position[2] == pytest.approx(LEG.knee_limits.position_max_rad)
    assert backend.velocity[1] == 0.0 and backend.velocity[2] == 0.0
    # no ground: the rail falls freely, g t^2 / 2 (semi-implicit Euler: + g t dt / 2)
    fallen = LEG.stand_height_m - backend.position[0]
    assert fallen == pytest.approx(GRAVITY_M_S2 * (0.5 + 0.5 * backend.dt_s), rel=1e-9)
    _, wrench = backend.read()
    assert wrench.force[2] == 0.0
