"""Issue 13, "Jump to a height": the optimisers plan a jump to a requested apex.

References independent of the NLP:

* the apex: scipy's solve_ivp (DOP853) of ``z'' = F(t)/M - g`` from rest at ``z0``, with F(t)
  the plan's Bezier force ``[M g, alpha_1..4, 0]`` over ``stance_time_s`` evaluated by scipy's
  ``BPoly`` (not the project's Bezier code); for the detailed leg the integration gives the
  centre of mass, and the hip's apex follows from the take-off pose with the links' centre of
  mass written out here again;
* the Joule-heat proxy ``sum_j int tau_j^2 dt``: on the dense re-sampling of the plan (2000
  samples, Simpson), and against other plans reaching the same apex: the maximum-height plan
  under a lower speed limit whose maximum is the target (feasible at the full limits too), and
  the maximum-height plan itself (which overshoots);
* infeasible targets name the highest feasible apex, which equals the maximising solve's.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from scipy.integrate import simpson, solve_ivp
from scipy.interpolate import BPoly
from scipy.optimize import brentq

from qddleg_core import GRAVITY_M_S2
from qddleg_core.errors import ConfigError
from qddleg_core.leg import load_leg_description
from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser
from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig, KneeExtensorOptimiser
from qddleg_core.plan import JumpPlan

TAU_NM, OMEGA_RAD_S = 9.7, 37.0  # the thesis's limits
APEX_TOLERANCE_M = 1e-3
HIGHEST = re.compile(r"highest feasible apex (\d+\.\d+) m")


@pytest.fixture(scope="module")
def optimiser() -> KneeExtensorOptimiser:
    return KneeExtensorOptimiser(KneeExtensorConfig.load())


@pytest.fixture(scope="module")
def maximum(optimiser: KneeExtensorOptimiser) -> JumpPlan:
    optimiser.reset()
    plan = optimiser.solve(TAU_NM, OMEGA_RAD_S)
    assert plan.success, plan.status
    return plan


def integrate_com(plan: JumpPlan, total_mass_kg: float) -> tuple[float, float]:
    """Height and speed at take-off of ``z'' = F/M - g`` from rest at ``z0`` (solve_ivp)."""
    stance = plan.extras["stance_time_s"]
    alphas = [plan.extras[f"alpha_{i}"] for i in range(1, 5)]
    coefficients = np.array([total_mass_kg * GRAVITY_M_S2, *alphas, 0.0])
    force = BPoly(coefficients[:, None], [0.0, stance])
    result = solve_ivp(
        lambda t, y: [y[1], float(force(t)) / total_mass_kg - GRAVITY_M_S2],
        (0.0, stance),
        [plan.extras["z0"], 0.0],
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
    )
    assert result.success
    return float(result.y[0, -1]), float(result.y[1, -1])


def dense_joule_heat(optimiser: KneeExtensorOptimiser, plan: JumpPlan) -> float:
    """``sum_j int tau_j^2 dt`` on 2000 samples (torques by inverse kinematics), Simpson."""
    dense = optimiser.dense_trajectory(plan)
    return float(
        sum(simpson(dense[f"{j}_torque_nm"] ** 2, x=dense["time_s"]) for j in ("hip", "knee"))
    )


@pytest.mark.parametrize("target", [0.5, 0.6, 0.7])
def test_knee_extensor_jumps_to_the_target(
    optimiser: KneeExtensorOptimiser, maximum: JumpPlan, target: float
) -> None:
    plan = optimiser.solve(TAU_NM, OMEGA_RAD_S, target_apex_m=target)
    assert plan.success, plan.status
    assert plan.extras["target_apex_m"] == target
    assert plan.extras["highest_feasible_apex_m"] == pytest.approx(maximum.h_max_m, abs=1e-6)
    height, speed = integrate_com(plan, optimiser.config.body_mass_kg)
    apex = height + speed**2 / (2.0 * GRAVITY_M_S2)
    print(f"\ntarget {target} m: integrated apex error {apex - target:+.2e} m, "
          f"{plan.iterations} iterations, {plan.solve_time_s * 1e3:.0f} ms")
    assert apex == pytest.approx(target, abs=APEX_TOLERANCE_M)
    assert speed > 0.0 and height == pytest.approx(plan.h_to_m, abs=1e-6)
    for name, worst in optimiser.bound_violations(plan).items():
        assert worst <= 1e-6, name
    # The proxy the NLP minimised agrees with a dense evaluation, and beats the maximum's.
    heat = dense_joule_heat(optimiser, plan)
    assert plan.extras["joule_heat_proxy_nm2s"] == pytest.approx(heat, rel=0.01)
    assert heat < dense_joule_heat(optimiser, maximum)


def test_least_heat_beats_a_slower_maximum_of_the_same_apex(
    optimiser: KneeExtensorOptimiser, maximum: JumpPlan
) -> None:
    """The maximum-height plan at a lower speed limit whose maximum is 0.5 m reaches the same
    apex and is feasible at the full limits: the least-heat plan must not cost more."""
    target = 0.5
    reference = KneeExtensorOptimiser(optimiser.config)

    def apex_at(omega: float) -> float:
        reference.reset()
        return reference.solve(TAU_NM, omega).h_max_m - target

    omega = brentq(apex_at, 15.0, OMEGA_RAD_S, xtol=1e-6)
    reference.reset()
    slower = reference.solve(TAU_NM, omega)
    assert slower.h_max_m == pytest.approx(target, abs=1e-5)
    planned = optimiser.solve(TAU_NM, OMEGA_RAD_S, target_apex_m=target)
    assert planned.success
    heat, alternative = dense_joule_heat(optimiser, planned), dense_joule_heat(reference, slower)
    print(f"\n0.5 m: least heat {heat:.4f} vs slower maximum ({omega:.2f} rad/s) "
          f"{alternative:.4f} vs maximum {dense_joule_heat(optimiser, maximum):.4f} N^2 m^2 s")
    assert heat < alternative


def test_infeasible_and_invalid_targets(
    optimiser: KneeExtensorOptimiser, maximum: JumpPlan
) -> None:
    high = optimiser.solve(TAU_NM, OMEGA_RAD_S, target_apex_m=5.0)
    assert not high.success and math.isnan(high.h_max_m)
    found = HIGHEST.search(high.status)
    assert found, high.status
    assert float(found.group(1)) == pytest.approx(maximum.h_max_m, abs=1e-6)
    assert high.extras["highest_feasible_apex_m"] == pytest.approx(maximum.h_max_m, abs=1e-6)
    assert high.extras["target_infeasible"] == 1.0
    # Below the hip height of the extended leg the foot never leaves the ground: no jump.
    low = optimiser.solve(TAU_NM, OMEGA_RAD_S, target_apex_m=0.2)
    assert not low.success and "foot would not leave the ground" in low.status
    assert HIGHEST.search(low.status)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="target_apex_m"):
            optimiser.solve(TAU_NM, OMEGA_RAD_S, target_apex_m=bad)
    # 0 is "maximise"; target solves never become the start of a maximising solve.
    optimiser.solve(TAU_NM, OMEGA_RAD_S, target_apex_m=0.6)
    again = optimiser.solve(TAU_NM, OMEGA_RAD_S, target_apex_m=0.0)
    assert again.success and again.h_max_m == pytest.approx(maximum.h_max_m, abs=1e-6)
    assert "target_apex_m" not in again.extras


def test_detailed_leg_jumps_to_the_target() -> None:
    """config/leg.yaml (link masses, rotor inertia, the motor's line): the centre of mass
    integrated from the plan's force, the hip's apex with the take-off pose frozen."""
    leg = load_leg_description()
    optimiser = DetailedLegOptimiser(leg)
    maximum = optimiser.solve()
    assert maximum.success, maximum.status
    target = 0.5
    plan = optimiser.solve(target_apex_m=target)
    assert plan.success, plan.status
    com_height, com_speed = integrate_com(plan, optimiser.total_mass_kg)
    assert com_speed == pytest.approx(plan.extras["com_speed_to_m_s"], abs=1e-6)
    q1, q2 = plan.hip_position_rad[-1], plan.knee_position_rad[-1]
    l1 = leg.thigh.length_m
    a1, a2 = leg.thigh.com_fraction * l1, leg.shank.com_fraction * leg.shank.length_m
    links_com_offset = (
        leg.thigh.mass_kg * a1 * math.sin(q1)
        + leg.shank.mass_kg * (l1 * math.sin(q1) + a2 * math.sin(q1 + q2))
    ) / optimiser.total_mass_kg
    hip_height = com_height - links_com_offset
    apex = hip_height + com_speed**2 / (2.0 * GRAVITY_M_S2)
    print(f"\ndetailed leg, target {target} m: integrated apex error {apex - target:+.2e} m, "
          f"{plan.iterations} iterations, {plan.solve_time_s * 1e3:.0f} ms; heat "
          f"{plan.extras['joule_heat_proxy_nm2s']:.4f} vs maximum "
          f"{maximum.extras['joule_heat_proxy_nm2s']:.4f} N^2 m^2 s")
    assert apex == pytest.approx(target, abs=APEX_TOLERANCE_M)
    assert hip_height == pytest.approx(plan.h_to_m, abs=1e-6)
    assert plan.extras["joule_heat_proxy_nm2s"] < maximum.extras["joule_heat_proxy_nm2s"]
    high = optimiser.solve(target_apex_m=5.0)
    found = HIGHEST.search(high.status)
    assert not high.success and found, high.status
    assert float(found.group(1)) == pytest.approx(maximum.h_max_m, abs=1e-6)
    with pytest.raises(ConfigError, match="target_apex_m"):
        optimiser.solve(target_apex_m=-0.5)
