"""Jump metrics on synthetic force profiles whose events and integrals are known analytically."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qddleg_core import GRAVITY_M_S2
from qddleg_core.errors import ConfigError
from qddleg_core.jump_metrics import ContactConfig, JumpTracker, PlanTargets, analyse, phases
from qddleg_core.plan import JumpPlan

WEIGHT_N = 6.5
PEAK_N = 40.0
PUSH_S = 0.12  # half-period T of the sine
GAP_S = 0.15  # zero-force part of the flight
RAMP_N_S = 2000.0  # touch-down force slope
T0_S = 0.3  # push-off starts (force leaves the standing weight)
H_TO_M = 0.2
DT_S = 1e-3


def profile(dt_s: float = DT_S):
    """Standing, half-sine push, zero-force flight, linear touch-down ramp, standing."""
    t = np.arange(0.0, 1.0, dt_s)
    tau_w = PUSH_S / math.pi * math.asin(WEIGHT_N / PEAK_N)  # sine equals the weight here
    force = np.full_like(t, WEIGHT_N)
    tau = t - T0_S + tau_w
    push = (tau >= tau_w) & (tau <= PUSH_S)
    force[push] = PEAK_N * np.sin(math.pi * tau[push] / PUSH_S)
    land_s = T0_S - tau_w + PUSH_S + GAP_S
    force[(tau > PUSH_S) & (t < land_s)] = 0.0
    landing = t >= land_s
    force[landing] = np.minimum(RAMP_N_S * (t[landing] - land_s), WEIGHT_N)
    cfg = ContactConfig()
    start = T0_S - tau_w  # sine phase zero
    push_s = start + PUSH_S / math.pi * math.asin(cfg.push_on_n / PEAK_N)
    takeoff_s = start + PUSH_S - PUSH_S / math.pi * math.asin(cfg.contact_off_n / PEAK_N)
    touchdown_s = land_s + cfg.contact_on_n / RAMP_N_S
    impulse = PEAK_N * PUSH_S / math.pi * (
        math.cos(math.pi * (push_s - start) / PUSH_S)
        - math.cos(math.pi * (takeoff_s - start) / PUSH_S)
    )
    flight = touchdown_s - takeoff_s
    v_to = GRAVITY_M_S2 * flight / 2.0
    rel = t - takeoff_s
    # the carriage rises at v_to up to take-off, then flies ballistically (C1 at take-off)
    flying = (rel > 0) & (t < touchdown_s)
    z = np.where(flying, H_TO_M + v_to * rel - 0.5 * GRAVITY_M_S2 * rel**2, H_TO_M + v_to * rel)
    zdot = np.where(flying, v_to - GRAVITY_M_S2 * rel, v_to)
    expected = {
        "push_s": push_s,
        "takeoff_s": takeoff_s,
        "touchdown_s": touchdown_s,
        "impulse": impulse,
        "flight": flight,
        "v_to": v_to,
    }
    return t, force, z, zdot, expected


def test_events_impulse_and_apex_match_the_analytic_profile():
    t, force, z, zdot, exp = profile()
    jumps = analyse(t, force, t, z, zdot)
    assert len(jumps) == 1
    jump = jumps[0]
    assert jump.push_start_s == pytest.approx(exp["push_s"], abs=2e-5)
    assert jump.takeoff_s == pytest.approx(exp["takeoff_s"], abs=2e-5)
    assert jump.touchdown_s == pytest.approx(exp["touchdown_s"], abs=1e-9)
    assert jump.stance_time_s == pytest.approx(exp["takeoff_s"] - exp["push_s"], abs=4e-5)
    assert jump.flight_time_s == pytest.approx(exp["flight"], abs=2e-5)
    assert jump.impulse_n_s == pytest.approx(exp["impulse"], rel=1e-3)
    assert jump.peak_force_n == pytest.approx(PEAK_N, rel=1e-3)
    rise = GRAVITY_M_S2 * exp["flight"] ** 2 / 8.0
    assert jump.apex_rise_from_flight_m == pytest.approx(rise, rel=1e-3)
    assert jump.takeoff_height_m == pytest.approx(H_TO_M, abs=1e-4)
    assert jump.takeoff_speed_m_s == pytest.approx(exp["v_to"], rel=1e-2)
    # a ballistic flight at v_to = g t_f / 2 rises v^2 / 2g = g t_f^2 / 8: both apexes agree
    assert jump.apex_measured_m == pytest.approx(jump.apex_from_flight_m, abs=2e-4)


def test_finer_sampling_converges_to_the_analytic_impulse():
    errors = []
    for dt in (2e-3, 5e-4):
        t, force, _, _, exp = profile(dt)
        (jump,) = analyse(t, force)
        errors.append(abs(jump.impulse_n_s - exp["impulse"]))
    assert errors[1] < errors[0] / 4  # trapezoidal rule: second order in the step


def test_hysteresis_ignores_noise_between_the_thresholds():
    cfg = ContactConfig(contact_on_n=2.0, contact_off_n=1.0)
    t = np.arange(0.0, 1.0, 1e-3)
    noisy = 1.5 + 0.45 * np.sign(np.sin(2 * math.pi * 50 * t))  # 1.05 .. 1.95 N
    force = np.concatenate([np.full(100, 0.0), noisy, np.full(100, 5.0)])
    flags = phases(np.arange(len(force)) * 1e-3, force, cfg)
    assert not flags[:1100].any()  # never leaves flight inside the band
    confirmed = 1100 + cfg.contact_samples - 1  # the change shows once confirmed
    assert not flags[:confirmed].any()
    assert flags[confirmed:].all()
    # the same band while in contact never takes off
    flags = phases(np.arange(len(force)) * 1e-3, np.concatenate([np.full(100, 5.0), noisy]), cfg)
    assert flags.all()


def test_a_short_bounce_is_merged_into_the_stance():
    t = np.arange(0.0, 0.5, 1e-3)
    force = np.full_like(t, 20.0)
    force[(t > 0.2) & (t < 0.205)] = 0.0  # 5 ms dip, below min_flight_s = 10 ms
    force[t > 0.3] = 0.0
    force[t > 0.45] = 20.0
    jumps = analyse(t, force)
    assert len(jumps) == 1
    k = int(np.argmax((t > 0.25) & (force < 1.0)))  # first sample below contact_off_n
    expected = t[k - 1] + (20.0 - 1.0) / 20.0 * (t[k] - t[k - 1])  # linear crossing
    assert jumps[0].takeoff_s == pytest.approx(expected, abs=1e-9)
    assert jumps[0].impulse_n_s == pytest.approx(20.0 * 0.3, rel=0.03)


def test_plan_comparison_reports_measured_minus_planned():
    t, force, z, zdot, exp = profile()
    grid = np.linspace(0.0, 0.1, 11)
    plan_force = np.full_like(grid, 30.0)
    zeros = np.zeros_like(grid)
    plan = JumpPlan(
        time_s=grid, z_m=zeros, z_dot_m_s=zeros, force_z_n=plan_force,
        hip_position_rad=zeros, hip_velocity_rad_s=zeros, hip_torque_nm=zeros,
        knee_position_rad=zeros, knee_velocity_rad_s=zeros, knee_torque_nm=zeros,
        h_to_m=0.2, v_to_m_s=1.2, h_max_m=0.27, stance_time_s=0.1, success=True, status="ok",
    )
    targets = PlanTargets.from_plan(plan)
    assert targets.impulse_n_s == pytest.approx(3.0)
    (jump,) = analyse(t, force, t, z, zdot, plan=plan)
    table = jump.comparison()
    assert table["peak_force_n"]["planned"] == 30.0
    assert table["peak_force_n"]["error"] == pytest.approx(jump.peak_force_n - 30.0)
    # joint states were recorded: the measured apex is compared, not the flight-time estimate
    assert math.isfinite(jump.apex_measured_m) and jump.apex_m == jump.apex_measured_m
    assert table["h_max_m"]["error"] == pytest.approx(jump.apex_measured_m - 0.27)
    assert table["stance_time_s"]["error_pct"] == pytest.approx(
        100 * (jump.stance_time_s - 0.1) / 0.1
    )
    keys = dict(jump.key_values())
    assert float(keys["error_impulse_n_s"]) == pytest.approx(jump.impulse_n_s - 3.0, rel=1e-5)


def test_live_tracker_emits_once_per_jump_and_ignores_bad_samples():
    t, force, _, _, _ = profile()
    tracker = JumpTracker()
    results = []
    for k, (ti, fi) in enumerate(zip(t, force)):
        if k == 500:
            assert tracker.add_wrench(ti, float("nan")) is None
            assert tracker.add_wrench(ti - 0.1, 100.0) is None  # out of order
        out = tracker.add_wrench(float(ti), float(fi))
        if out is not None:
            results.append(out)
    assert len(results) == 1 and results[0].index == 0


@pytest.mark.parametrize(
    "kwargs",
    [{"contact_on_n": 1.0, "contact_off_n": 2.0}, {"push_on_n": 1.0}, {"min_flight_s": -1}],
)
def test_invalid_thresholds_are_rejected(kwargs):
    with pytest.raises(ConfigError):
        ContactConfig(**kwargs)
