"""The detailed leg model: it reduces to the knee extensor, its dynamics agree with an
independent closed form and with energy conservation, its plans respect the geared motor curve,
and the foot's operational-space inertia matches an impulse computed from the KKT system."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qddleg_core import GRAVITY_M_S2
from qddleg_core.leg import config_path, load_leg_description
from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser, LegDynamics
from qddleg_core.optimisation.knee_extensor import KneeExtensorOptimiser
from qddleg_core.studies.gear_ratio import (
    contact_jacobian,
    impact,
    mass_matrix,
    operational_space_inertia,
    vertical_effective_mass_kg,
    with_gear_ratio,
)

replace = dataclasses.replace


@pytest.fixture(scope="module")
def realistic():
    return load_leg_description()


def _point_mass_leg():
    """The knee-extensor assumptions: massless links, no rotor inertia, foot below the hip."""
    leg = load_leg_description(config_path("leg_knee_extensor.yaml"))
    free = replace(
        leg.knee_limits, position_min_rad=0.01, position_max_rad=3.1, velocity_max_rad_s=1e3
    )
    return replace(
        leg,
        body_mass_kg=0.66,
        thigh=replace(leg.thigh, mass_kg=0.0, inertia_kg_m2=0.0),
        shank=replace(leg.shank, mass_kg=0.0, inertia_kg_m2=0.0),
        foot_offset_x_m=0.0,
        hip_limits=replace(leg.hip_limits, position_min_rad=-4.0, velocity_max_rad_s=1e3),
        knee_limits=free,
    )


def test_reduces_to_the_knee_extensor():
    leg = _point_mass_leg()
    assert leg.hip_actuator.motor.rotor_inertia_kg_m2 == 0.0
    detailed = DetailedLegOptimiser(leg)
    reference = KneeExtensorOptimiser()
    for tau, omega in ((9.7, 37.0), (6.2, 23.0), (8.0, 30.0)):
        reference.reset()
        expected = reference.solve(tau, omega)
        detailed.reset()
        got = detailed.solve(tau_max_nm=tau, omega_max_rad_s=omega)
        assert expected.success and got.success
        assert got.h_max_m == pytest.approx(expected.h_max_m, rel=1e-6)
        assert got.stance_time_s == pytest.approx(expected.stance_time_s, rel=1e-4)
        assert np.allclose(got.knee_torque_nm, expected.knee_torque_nm, atol=1e-3 * tau)
        assert np.allclose(got.z_m, expected.z_m, atol=1e-6)
        assert np.max(np.abs(got.hip_torque_nm)) < 1e-9


def test_a_tiny_torque_solve_does_not_poison_later_solves():
    """Issue 12 in the detailed model: after 0.08 N m the warm-started solves returned 0.240 m
    at 9.7 N m and at 1e4 N m (a fall at take-off); each must equal a cold solve."""
    detailed = DetailedLegOptimiser(_point_mass_leg())
    later = ((9.7, 37.0), (1e4, 1e4), (6.2, 23.0))
    cold = {}
    for tau, omega in later:
        detailed.reset()
        cold[tau, omega] = detailed.solve(tau_max_nm=tau, omega_max_rad_s=omega)
        assert cold[tau, omega].success
    detailed.reset()
    tiny = detailed.solve(tau_max_nm=0.08, omega_max_rad_s=37.0)
    assert tiny.success
    for tau, omega in later:
        plan = detailed.solve(tau_max_nm=tau, omega_max_rad_s=omega)
        assert plan.success, plan.status
        assert plan.h_max_m == pytest.approx(cold[tau, omega].h_max_m, abs=1e-6), (tau, omega)
    # The knee extensor, an independent build of the same NLP, agrees at the thesis point.
    assert cold[9.7, 37.0].h_max_m == pytest.approx(
        KneeExtensorOptimiser().solve(9.7, 37.0).h_max_m, rel=1e-6
    )
    assert tiny.extras["com_speed_to_m_s"] >= -1e-9  # the tiny jump takes off moving up


def test_mass_matrix_matches_the_closed_form(realistic):
    dynamics = LegDynamics(realistic)
    rng = np.random.default_rng(1)
    for _ in range(5):
        q1, q2, gr = rng.uniform(-2.5, -0.5), rng.uniform(0.2, 2.8), rng.uniform(1, 40)
        assert np.allclose(
            dynamics.mass_matrix_numeric(q1, q2, gr),
            mass_matrix(realistic, q1, q2, gr),
            rtol=1e-12,
            atol=1e-15,
        )
    # with everything on the carriage the rail sees the total mass
    assert mass_matrix(realistic, -1.5, 1.0, 1.0)[0, 0] == pytest.approx(realistic.total_mass_kg)


def test_inverse_dynamics_conserves_energy(realistic):
    """Qd . tau_gen = d/dt (T + V), with M-dot by finite differences of the closed form."""
    dynamics = LegDynamics(realistic)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = np.array([0.15, rng.uniform(-2.5, -0.5), rng.uniform(0.2, 2.8)])
        qd, qdd, gr = rng.normal(size=3), rng.normal(size=3) * 10, rng.uniform(1, 40)
        tau = np.asarray(dynamics.inverse_dynamics(q, qd, qdd, gr)).reshape(-1)
        h = 1e-6
        m_plus = mass_matrix(realistic, q[1] + h * qd[1], q[2] + h * qd[2], gr)
        m_minus = mass_matrix(realistic, q[1] - h * qd[1], q[2] - h * qd[2], gr)
        m_dot = (m_plus - m_minus) / (2 * h)
        m = mass_matrix(realistic, q[1], q[2], gr)
        l1 = realistic.thigh.length_m
        a1 = realistic.thigh.com_fraction * l1
        a2 = realistic.shank.com_fraction * realistic.shank.length_m
        com_z_dot = (
            realistic.body_mass_kg * qd[0]
            + realistic.thigh.mass_kg * (qd[0] + a1 * np.cos(q[1]) * qd[1])
            + realistic.shank.mass_kg
            * (qd[0] + l1 * np.cos(q[1]) * qd[1] + a2 * np.cos(q[1] + q[2]) * (qd[1] + qd[2]))
        )
        power = qd @ m @ qdd + 0.5 * qd @ m_dot @ qd + GRAVITY_M_S2 * com_z_dot
        assert qd @ tau == pytest.approx(power, rel=1e-6, abs=1e-9)


def test_realistic_plan_respects_the_geared_motor_curve(realistic):
    optimiser = DetailedLegOptimiser(realistic)
    for ratio in (10.0, 23.3594):
        plan = optimiser.solve(gear_ratio=ratio)
        assert plan.success, plan.status
        assert plan.extras["rail_residual_n"] < 1e-6  # vertical momentum holds exactly
        geared = with_gear_ratio(realistic, ratio)
        for joint, torque, speed in (
            ("knee", plan.knee_torque_nm, plan.knee_velocity_rad_s),
            ("hip", plan.hip_torque_nm, plan.hip_velocity_rad_s),
        ):
            envelope = geared.actuator(joint).envelope
            assert envelope.contains(torque, speed, tolerance_nm=1e-5).all(), joint
        # the line binds somewhere: the curve, not a box, limits the jump
        env = geared.knee_actuator.envelope
        slack = env.max_torque_nm(plan.knee_velocity_rad_s, plan.knee_torque_nm) - np.abs(
            plan.knee_torque_nm
        )
        assert slack.min() < 1e-4
    # link masses cost height against the massless model at the same box of limits
    massless = DetailedLegOptimiser(_point_mass_leg()).solve(tau_max_nm=9.7, omega_max_rad_s=37.0)
    heavy = optimiser.solve(tau_max_nm=9.7, omega_max_rad_s=37.0)
    assert heavy.success and heavy.h_max_m < massless.h_max_m


def test_operational_space_inertia_matches_the_kkt_impulse(realistic):
    rng = np.random.default_rng(4)
    for _ in range(4):
        q1, q2, gr = rng.uniform(-2.5, -0.8), rng.uniform(0.3, 2.5), rng.uniform(1, 40)
        m = mass_matrix(realistic, q1, q2, gr)
        jc = contact_jacobian(realistic, q1, q2)
        v_foot = rng.normal(size=2)
        # sticking plastic impact: M dQd = Jc^T P, Jc (Qd + dQd) = 0 with Jc Qd = v_foot
        kkt = np.block([[m, -jc.T], [jc, np.zeros((2, 2))]])
        solution = np.linalg.solve(kkt, np.concatenate([np.zeros(3), -v_foot]))
        impulse = solution[3:]
        lam = operational_space_inertia(realistic, q1, q2, gr)
        assert np.allclose(lam @ (-v_foot), impulse, rtol=1e-9, atol=1e-12)
        # vertical-only contact: one constraint row
        kkt1 = np.block([[m, -jc[1:].T], [jc[1:], np.zeros((1, 1))]])
        p_z = np.linalg.solve(kkt1, np.concatenate([np.zeros(3), [1.0]]))[3]
        assert vertical_effective_mass_kg(realistic, q1, q2, gr) == pytest.approx(p_z, rel=1e-9)


def test_impact_peak_grows_with_gear_ratio(realistic):
    ratios = [1.0, 5.0, 10.0, 23.3594, 40.0]
    impacts = [impact(realistic, r, 2.0, 2.0e4) for r in ratios]
    peaks = [i.peak_force_n for i in impacts]
    assert all(b > a for a, b in zip(peaks, peaks[1:]))
    for i in impacts:
        assert i.peak_force_n == pytest.approx(2.0 * np.sqrt(2.0e4 * i.effective_mass_kg))
        assert i.impulse_n_s == pytest.approx(2.0 * i.effective_mass_kg)
        assert i.effective_mass_kg < realistic.total_mass_kg
    # without rotor inertia the gear ratio does not change the impact
    motor = replace(realistic.knee_actuator.motor, rotor_inertia_kg_m2=0.0)
    bare = replace(
        realistic,
        hip_actuator=replace(realistic.hip_actuator, motor=motor),
        knee_actuator=replace(realistic.knee_actuator, motor=motor),
    )
    assert impact(bare, 5.0, 2.0, 2.0e4).peak_force_n == pytest.approx(
        impact(bare, 40.0, 2.0, 2.0e4).peak_force_n
    )
