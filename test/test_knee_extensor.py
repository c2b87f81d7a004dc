"""The knee-extensor jump optimiser (thesis 2.1.3) against independent references.

* z(t), z_dot(t) against scipy's solve_ivp of z'' = F/M - g with the optimised F(t);
* joint angles and speeds against inverse kinematics of z and z_dot;
* every bound at every node, and on a dense re-sampling of the Bezier between nodes
  (the worst violations are printed: ``pytest -s test/test_knee_extensor.py``);
* the hip torque is zero (section 2.1.4);
* h_max never decreases as tau_max or omega_max grows;
* a second implementation (scipy SLSQP) reaches the same optimum;
* warm starts never change the answer (issue 12): after a tiny-torque solve, at a new node
  count, after far-away limits or from a failed plan, a solve returns what a fresh cold solve
  (and SLSQP) returns; the take-off is upward;
* bad input is rejected naming the field; a solver failure returns success=False.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from qddleg_core import GRAVITY_M_S2, bezier
from qddleg_core.errors import ConfigError
from qddleg_core.kinematics import foot_jacobian, knee_extensor_pose
from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig, KneeExtensorOptimiser
from qddleg_core.plan import JumpPlan

CONFIG = Path(__file__).resolve().parent.parent / "config"

NODE_TOL = 1e-6  # IPOPT tol 1e-8 on a scaled problem; bounds hold to ~1e-7 in practice


@pytest.fixture(scope="module")
def config() -> KneeExtensorConfig:
    return KneeExtensorConfig.load(CONFIG / "optimiser.yaml")


@pytest.fixture(scope="module")
def optimiser(config: KneeExtensorConfig) -> KneeExtensorOptimiser:
    return KneeExtensorOptimiser(config)


@pytest.fixture(scope="module")
def plan(optimiser: KneeExtensorOptimiser) -> JumpPlan:
    optimiser.reset()
    result = optimiser.solve()
    assert result.success, result.status
    return result


def force_coefficients(plan: JumpPlan, config: KneeExtensorConfig) -> np.ndarray:
    alphas = [plan.extras[f"alpha_{i}"] for i in range(1, 5)]
    return np.array([config.body_mass_kg * GRAVITY_M_S2, *alphas, 0.0])


def test_config_file_is_the_thesis_model(config: KneeExtensorConfig) -> None:
    assert config.body_mass_kg == 0.66
    assert config.link_length_m == 0.12
    assert config.tau_max_nm == 9.7
    assert config.omega_max_rad_s == 37.0
    assert config == KneeExtensorConfig()
    assert KneeExtensorConfig.from_mapping(config.to_parameters()) == config


def test_plan_shape_and_take_off(plan: JumpPlan, config: KneeExtensorConfig) -> None:
    n = config.node_count
    assert plan.node_count == n and plan.success and plan.status == "Solve_Succeeded"
    assert plan.iterations > 0 and plan.solve_time_s > 0
    np.testing.assert_allclose(plan.time_s, np.linspace(0, plan.stance_time_s, n), atol=1e-15)
    assert plan.force_z_n[0] == pytest.approx(config.body_mass_kg * GRAVITY_M_S2, rel=1e-12)
    assert plan.force_z_n[-1] == pytest.approx(0.0, abs=1e-9)
    assert plan.z_dot_m_s[0] == pytest.approx(0.0, abs=1e-12)  # starts at rest
    assert plan.z_m[0] == pytest.approx(plan.extras["z0"], abs=1e-12)
    assert plan.h_to_m == pytest.approx(plan.z_m[-1]) and plan.v_to_m_s == pytest.approx(
        plan.z_dot_m_s[-1]
    )
    assert plan.h_max_m == pytest.approx(
        plan.h_to_m + plan.v_to_m_s**2 / (2 * GRAVITY_M_S2), rel=1e-12
    )
    assert plan.v_to_m_s > 1.0 and plan.h_max_m > plan.h_to_m
    print(
        f"\nh_max={plan.h_max_m:.4f} m h_to={plan.h_to_m:.4f} m v_to={plan.v_to_m_s:.4f} m/s "
        f"z0={plan.z_m[0]:.4f} m T_st={plan.stance_time_s * 1e3:.2f} ms "
        f"jump above start={plan.h_max_m - plan.z_m[0]:.4f} m"
    )


def test_height_and_speed_match_numerical_integration(
    plan: JumpPlan, config: KneeExtensorConfig
) -> None:
    coefficients = force_coefficients(plan, config)
    stance = plan.stance_time_s

    def dynamics(t: float, state: np.ndarray) -> list[float]:
        force = float(bezier.bernstein_basis(5, t / stance) @ coefficients)
        return [state[1], force / config.body_mass_kg - GRAVITY_M_S2]

    solution = solve_ivp(
        dynamics,
        (0.0, stance),
        [plan.z_m[0], 0.0],
        t_eval=plan.time_s,
        rtol=1e-12,
        atol=1e-13,
        method="DOP853",
    )
    assert solution.success
    np.testing.assert_allclose(plan.z_m, solution.y[0], atol=1e-9)
    np.testing.assert_allclose(plan.z_dot_m_s, solution.y[1], atol=1e-8)
    # And the node forces are the Bezier force.
    np.testing.assert_allclose(
        plan.force_z_n, bezier.bernstein_basis(5, plan.time_s / stance) @ coefficients, atol=1e-9
    )


def test_joints_satisfy_kinematic_equalities(plan: JumpPlan, config: KneeExtensorConfig) -> None:
    """Eq. 2.9 / 2.10: the node joint states are the IK of the Bezier z, z_dot."""
    length = config.link_length_m
    for k in range(plan.node_count):
        q_ref = knee_extensor_pose(float(plan.z_m[k]), length)
        assert plan.hip_position_rad[k] == pytest.approx(q_ref[0], abs=1e-6)
        assert plan.knee_position_rad[k] == pytest.approx(q_ref[1], abs=1e-6)
        jac = foot_jacobian(q_ref[0], q_ref[1], length, length)
        qd_ref = np.linalg.solve(jac, [0.0, -plan.z_dot_m_s[k]])
        assert plan.hip_velocity_rad_s[k] == pytest.approx(qd_ref[0], abs=1e-4)
        assert plan.knee_velocity_rad_s[k] == pytest.approx(qd_ref[1], abs=1e-4)
        tau_ref = -jac.T @ np.array([0.0, plan.force_z_n[k]])
        assert plan.knee_torque_nm[k] == pytest.approx(tau_ref[1], abs=1e-6)


def test_hip_torque_is_zero(plan: JumpPlan) -> None:
    """Section 2.1.4: with the foot below the hip the hip motor is passive."""
    assert np.max(np.abs(plan.hip_torque_nm)) < 1e-6
    assert np.max(np.abs(plan.knee_torque_nm)) > 1.0


def test_bounds_hold_at_nodes_and_between(
    plan: JumpPlan, optimiser: KneeExtensorOptimiser, config: KneeExtensorConfig
) -> None:
    at_nodes = optimiser.bound_violations(plan)
    dense = optimiser.bound_violations(plan, dense=True)
    print("\nworst bound violation at nodes:", {k: f"{v:.2e}" for k, v in at_nodes.items()})
    print("worst bound violation dense (2000 samples):", {k: f"{v:.2e}" for k, v in dense.items()})
    # Direct checks at the nodes (independent of bound_violations).
    assert np.all(plan.knee_position_rad >= config.knee_position_min_rad - NODE_TOL)
    assert np.all(plan.knee_position_rad <= config.knee_position_max_rad + NODE_TOL)
    assert np.all(plan.hip_position_rad >= config.hip_position_min_rad - NODE_TOL)
    assert np.all(plan.hip_position_rad <= config.hip_position_max_rad + NODE_TOL)
    assert np.all(np.abs(plan.knee_velocity_rad_s) <= config.omega_max_rad_s * (1 + NODE_TOL))
    assert np.all(np.abs(plan.knee_torque_nm) <= config.tau_max_nm * (1 + NODE_TOL))
    assert np.all(plan.force_z_n >= -NODE_TOL)
    assert np.all(plan.z_m >= config.crouch_min_height_m - NODE_TOL)
    for name, value in at_nodes.items():
        assert value <= NODE_TOL * 40, f"{name} violated by {value} at a node"
    # The optimum rides the torque and the speed limits (they are what limit the jump).
    assert np.max(np.abs(plan.knee_torque_nm)) == pytest.approx(config.tau_max_nm, rel=1e-5)
    assert np.max(np.abs(plan.knee_velocity_rad_s)) == pytest.approx(
        config.omega_max_rad_s, rel=1e-5
    )
    # Between nodes (only enforced at the nodes, as the thesis does): stays within 1 % of each
    # limit at N = 50; see docs/optimiser.md for the measured figures.
    assert dense["knee_torque"] <= 0.01 * config.tau_max_nm
    assert dense["knee_velocity"] <= 0.01 * config.omega_max_rad_s
    assert dense["force_z"] <= 0.01 * config.body_mass_kg * GRAVITY_M_S2
    assert dense["knee_position"] <= 0.01 and dense["hip_position"] <= 0.01
    assert dense["crouch"] <= 1e-3 and dense["extension"] <= 1e-3


def test_h_max_monotone_in_limits(config: KneeExtensorConfig) -> None:
    optimiser = KneeExtensorOptimiser(config)
    taus = np.linspace(6.2, 9.7, 5)
    omegas = np.linspace(23.0, 37.0, 5)
    by_tau = [optimiser.solve(tau, 37.0) for tau in taus]
    by_omega = [optimiser.solve(9.7, omega) for omega in omegas]
    for series in (by_tau, by_omega):
        assert all(p.success for p in series), [p.status for p in series]
        heights = np.array([p.h_max_m for p in series])
        assert np.all(np.diff(heights) >= -1e-7), heights
        assert heights[-1] > heights[0] + 0.05
    print("\nh_max vs tau_max:", dict(zip(taus.round(3), [round(p.h_max_m, 4) for p in by_tau])))
    print("h_max vs omega_max:", dict(zip(omegas, [round(p.h_max_m, 4) for p in by_omega])))


def test_second_implementation_agrees(config: KneeExtensorConfig) -> None:
    from qddleg_core.optimisation.slsqp_reference import SlsqpKneeExtensor

    reference = SlsqpKneeExtensor(config).solve(8.0, 30.0, warm=False)
    assert reference.success, reference.status
    ours = KneeExtensorOptimiser(config).solve(8.0, 30.0)
    assert ours.success
    assert ours.h_max_m == pytest.approx(reference.h_max_m, abs=1e-6)
    assert ours.stance_time_s == pytest.approx(reference.stance_time_s, rel=1e-3)
    np.testing.assert_allclose(ours.z_m, reference.z_m, atol=1e-5)


def test_warm_start_from_a_plan(plan: JumpPlan, config: KneeExtensorConfig) -> None:
    fresh = KneeExtensorOptimiser(config)
    warm = fresh.solve(warm_start=plan)
    assert warm.success
    assert warm.h_max_m == pytest.approx(plan.h_max_m, abs=1e-7)
    assert warm.iterations <= 15  # a cold start takes ~25
    # A plan without the extras cannot warm-start.
    bare = dataclasses.replace(plan, extras={})
    with pytest.raises(ValueError, match="extras"):
        fresh.solve(warm_start=bare)
    # A plan of another node count is re-sampled.
    other = KneeExtensorOptimiser(config.replace(node_count=20)).solve(warm_start=plan)
    assert other.success and other.node_count == 20
    assert other.h_max_m == pytest.approx(plan.h_max_m, abs=5e-3)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"body_mass_kg": float("nan")}, "body_mass_kg"),
        ({"body_mass_kg": -0.66}, "body_mass_kg"),
        ({"link_length_m": 0.0}, "link_length_m"),
        ({"node_count": 4}, "node_count"),
        ({"node_count": 7.5}, "node_count"),
        ({"knee_position_min_rad": 2.95}, "knee_position_min_rad"),
        ({"knee_position_min_rad": -0.1}, "knee_position_min_rad"),
        ({"knee_position_max_rad": 3.2}, "knee_position_max_rad"),
        ({"hip_position_min_rad": 0.5}, "hip_position_min_rad"),
        ({"stance_time_min_s": 2.0}, "stance_time_min_s"),
        ({"crouch_min_height_m": 0.3}, "crouch_min_height_m"),
        ({"tau_max": 0.05}, "tau_max_nm"),
        ({"omega_max": float("inf")}, "omega_max_rad_s"),
        ({"omega_max": 0.0}, "omega_max_rad_s"),
        ({"max_iterations": 0}, "max_iterations"),
        ({"warm_start_limit_ratio": 0.5}, "warm_start_limit_ratio"),
        ({"mass": 1.0}, "optimiser.mass"),
    ],
)
def test_bad_config_rejected_naming_the_field(changes: dict, field: str) -> None:
    with pytest.raises(ConfigError) as error:
        KneeExtensorConfig().replace(**changes) if "mass" not in changes else (
            KneeExtensorConfig.from_mapping(changes)
        )
    assert error.value.field == field


def test_bad_limits_rejected_before_solving(optimiser: KneeExtensorOptimiser) -> None:
    weight_torque = optimiser.config.holding_torque_nm(optimiser.config.knee_position_min_rad)
    for kwargs, field in (
        ({"tau_max_nm": weight_torque * 0.99}, "tau_max_nm"),
        ({"tau_max_nm": float("nan")}, "tau_max_nm"),
        ({"omega_max_rad_s": -3.0}, "omega_max_rad_s"),
    ):
        with pytest.raises(ConfigError) as error:
            optimiser.solve(**kwargs)
        assert error.value.field == field
        assert "tau" in str(error.value) or "omega" in str(error.value)


def test_load_rejects_bad_files(tmp_path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("optimiser:\n  ros__parameters:\n    body_mass_kg: -1.0\n")
    with pytest.raises(ConfigError) as error:
        KneeExtensorConfig.load(path)
    assert error.value.field == "body_mass_kg"
    path.write_text("optimiser: [unclosed\n")
    with pytest.raises(ConfigError):
        KneeExtensorConfig.load(path)


def test_solver_failure_is_reported_not_hidden(config: KneeExtensorConfig) -> None:
    failing = KneeExtensorOptimiser(config.replace(max_iterations=3))
    result = failing.solve()
    assert not result.success
    assert result.status == "Maximum_Iterations_Exceeded"
    assert math.isnan(result.h_max_m) and math.isnan(result.h_to_m) and math.isnan(result.v_to_m_s)
    assert not failing.has_previous_solution
    # Infeasible limits within validation: a speed limit too small to reach any take-off speed
    # while the torque can hold the weight only near full extension.
    tight = KneeExtensorOptimiser(config)
    holding = config.holding_torque_nm(config.knee_position_min_rad)
    starved = tight.solve(tau_max_nm=holding * 1.0001, omega_max_rad_s=1e-3)
    assert not starved.success  # measured: Infeasible_Problem_Detected
    assert starved.status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert math.isnan(starved.h_max_m)
    # The optimiser recovers (cold start) after failures.
    assert tight.solve().success


# --- warm starts (issue 12) ------------------------------------------------------------------


@pytest.fixture(scope="module")
def cold(config: KneeExtensorConfig):
    """A fresh optimiser's cold solve at (tau, omega[, node count]): the history-free reference."""
    cache: dict[tuple, JumpPlan] = {}

    def solve(tau: float, omega: float, node_count: int | None = None) -> JumpPlan:
        key = (tau, omega, node_count)
        if key not in cache:
            model = config if node_count is None else config.replace(node_count=node_count)
            cache[key] = KneeExtensorOptimiser(model).solve(tau, omega)
            assert cache[key].success, (key, cache[key].status)
        return cache[key]

    return solve


@pytest.fixture(scope="module")
def slsqp_thesis_point(config: KneeExtensorConfig) -> JumpPlan:
    from qddleg_core.optimisation.slsqp_reference import SlsqpKneeExtensor

    reference = SlsqpKneeExtensor(config).solve(9.7, 37.0, warm=False)
    assert reference.success, reference.status
    return reference


LATER_LIMITS = ((9.7, 37.0), (1e4, 1e4), (6.2, 23.0), (9.7, 37.0))
"""The issue's limits (N m, rad/s) solved after a tiny torque; the last is the thesis point."""


@pytest.mark.parametrize("tiny_nm", [0.06, 0.07, 0.08])
def test_a_tiny_torque_solve_does_not_poison_later_solves(
    config: KneeExtensorConfig, cold, slsqp_thesis_point: JumpPlan, tiny_nm: float
) -> None:
    """Issue 12: after 0.06-0.08 N m every later solve returned h_max ~ 0.239 m."""
    optimiser = KneeExtensorOptimiser(config)
    tiny = optimiser.solve(tiny_nm, 37.0)
    later = [(tau, omega, optimiser.solve(tau, omega)) for tau, omega in LATER_LIMITS]
    for tau, omega, plan in later:
        assert plan.success, plan.status
        assert plan.h_max_m == pytest.approx(cold(tau, omega).h_max_m, abs=1e-6), (tau, omega)
    assert later[-1][2].h_max_m == pytest.approx(slsqp_thesis_point.h_max_m, abs=1e-6)
    assert later[-1][2].h_max_m > 0.85
    # At 0.06 N m the leg holds its weight only within ~40 um of full extension and no upward
    # take-off exists (IPOPT: infeasible); from ~0.065 N m it can hop.
    if tiny.success:
        assert tiny.v_to_m_s >= -1e-9  # takes off moving up (the old optimum was a fall)
        assert tiny.h_max_m == pytest.approx(cold(tiny_nm, 37.0).h_max_m, abs=1e-6)


def test_a_new_node_count_is_not_poisoned_by_the_last_plan(
    config: KneeExtensorConfig, cold
) -> None:
    """Issue 12: changing node_count did not clear it (the rebuilt NLP was warm-started from
    the last plan, re-sampled: 0.2408 m at N = 30)."""
    optimiser = KneeExtensorOptimiser(config)
    assert optimiser.solve(0.07, 37.0).success
    last = optimiser.solve(9.7, 37.0)
    rebuilt = KneeExtensorOptimiser(config.replace(node_count=30))
    plan = rebuilt.solve(9.7, 37.0, warm_start=last)
    assert plan.success and plan.node_count == 30
    assert plan.h_max_m == pytest.approx(cold(9.7, 37.0, node_count=30).h_max_m, abs=1e-6)
    # ... and a plan from limits 139x apart is not a start at all.
    tiny = KneeExtensorOptimiser(config).solve(0.07, 37.0)
    other = KneeExtensorOptimiser(config.replace(node_count=30)).solve(9.7, 37.0, warm_start=tiny)
    assert other.extras["warm_started"] == 0.0
    assert other.h_max_m == pytest.approx(cold(9.7, 37.0, node_count=30).h_max_m, abs=1e-6)


def test_far_away_limits_give_the_cold_result_bit_for_bit(
    config: KneeExtensorConfig, cold
) -> None:
    """The same limits give the same answer whatever was solved before (no state is kept but
    the previous solution, and a start from far-away limits is not used)."""
    optimiser = KneeExtensorOptimiser(config)
    for tau, omega in ((0.07, 37.0), (9.7, 37.0), (1e4, 1e4), (6.2, 23.0), (9.7, 37.0)):
        plan = optimiser.solve(tau, omega)
        reference = cold(tau, omega)
        assert plan.h_max_m == reference.h_max_m, (tau, omega)
        np.testing.assert_array_equal(plan.knee_torque_nm, reference.knee_torque_nm)
        assert plan.extras["warm_started"] == 0.0


def test_neighbours_still_warm_start_to_the_cold_optimum(
    config: KneeExtensorConfig, cold
) -> None:
    """Between thesis-grid neighbours (6-7 % apart) the warm start is used and changes nothing."""
    optimiser = KneeExtensorOptimiser(config)
    path = ((9.7, 37.0), (9.7, 35.444), (9.311, 35.444), (9.311, 37.0), (8.922, 37.0))
    plans = [optimiser.solve(tau, omega) for tau, omega in path]
    for (tau, omega), plan in zip(path, plans):
        assert plan.success
        assert plan.h_max_m == pytest.approx(cold(tau, omega).h_max_m, abs=1e-6)
    assert all(p.extras["warm_started"] == 1.0 for p in plans[1:])
    assert all(p.extras.get("cold_checked", 0.0) == 0.0 for p in plans[1:])
    assert max(p.iterations for p in plans[1:]) < min(cold(t, w).iterations for t, w in path)


def test_a_failed_plan_is_never_a_warm_start(config: KneeExtensorConfig, cold) -> None:
    # (The old code tried it: its NaN stance time made IPOPT fail, and the cold retry saved it.)
    failed = KneeExtensorOptimiser(config.replace(max_iterations=3)).solve()
    assert not failed.success and "alpha_1" in failed.extras
    optimiser = KneeExtensorOptimiser(config)
    plan = optimiser.solve(9.7, 37.0, warm_start=failed)
    assert plan.success and plan.extras["warm_started"] == 0.0
    assert plan.h_max_m == pytest.approx(cold(9.7, 37.0).h_max_m, abs=1e-6)
    # A failure keeps the previous success as the next start, and is never one itself.
    assert not optimiser.solve(9.7, 1e-3).success
    again = optimiser.solve(9.7, 37.0)
    assert again.extras["warm_started"] == 1.0 and again.iterations <= 2
    assert again.h_max_m == pytest.approx(plan.h_max_m, abs=1e-6)


def test_low_torque_optimum_takes_off_upwards_and_matches_slsqp(
    config: KneeExtensorConfig,
) -> None:
    """Without the upward take-off bound the cold solve found a fall at take-off (v_to < 0,
    its speed counted as height by eq. 2.6): 0.2408 m at 0.3 N m where SLSQP finds 0.2439 m."""
    from qddleg_core.optimisation.slsqp_reference import SlsqpKneeExtensor

    small = config.replace(node_count=20)
    reference = SlsqpKneeExtensor(small).solve(0.3, 37.0, warm=False)
    assert reference.success, reference.status
    ours = KneeExtensorOptimiser(small).solve(0.3, 37.0)
    assert ours.success
    assert ours.h_max_m == pytest.approx(reference.h_max_m, abs=1e-6)
    assert ours.v_to_m_s > 0.1


def test_low_torque_cold_solves_rise_with_the_torque(config: KneeExtensorConfig) -> None:
    optimiser = KneeExtensorOptimiser(config)
    taus = (0.1, 0.14, 0.18, 0.25, 0.3, 0.4, 0.6, 0.8, 1.0)
    plans = []
    for tau in taus:
        optimiser.reset()  # cold every time
        plans.append(optimiser.solve(tau, 37.0))
    assert all(p.success for p in plans), [p.status for p in plans]
    assert all(p.v_to_m_s >= -1e-9 for p in plans), [p.v_to_m_s for p in plans]
    heights = np.array([p.h_max_m for p in plans])
    assert np.all(np.diff(heights) >= -1e-7), dict(zip(taus, heights.round(6)))


# --- issue 13: the fast solver, cold restarts, the torque bound between nodes ----------------

THESIS_GRID = [
    (float(tau), float(omega))
    for tau in np.linspace(6.2, 9.7, 10)
    for omega in np.linspace(23.0, 37.0, 10)
]


def _serpentine(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    rows = [points[i : i + 10] for i in range(0, len(points), 10)]
    return [p for i, row in enumerate(rows) for p in (row[::-1] if i % 2 else row)]


def test_fast_solver_equals_ipopt_over_the_thesis_grid(config: KneeExtensorConfig) -> None:
    """The fast solver's warm chain and cold solves give the reference IPOPT's optimum (1e-6 m)
    at every thesis-grid point."""
    fast = KneeExtensorOptimiser(config, solver="fast")
    reference = KneeExtensorOptimiser(config, solver="ipopt")
    cold_reference = {}
    for tau, omega in THESIS_GRID[::11]:  # the cold solves: the diagonal (cold is shared code)
        reference.reset()
        fast.reset()
        cold_reference[tau, omega] = reference.solve(tau, omega)
        cold_fast = fast.solve(tau, omega)
        assert cold_fast.h_max_m == pytest.approx(cold_reference[tau, omega].h_max_m, abs=1e-6)
    fast.reset()
    reference.reset()
    worst = 0.0
    for tau, omega in _serpentine(THESIS_GRID):
        got, expected = fast.solve(tau, omega), reference.solve(tau, omega)
        assert got.success and expected.success, (tau, omega, got.status)
        assert got.extras["fallback"] == 0.0
        worst = max(worst, abs(got.h_max_m - expected.h_max_m))
    print(f"\nfast vs ipopt, warm over the thesis grid: max |dh_max| {worst:.2e} m")
    assert worst <= 1e-6
    with pytest.raises(ConfigError, match="solver"):
        KneeExtensorOptimiser(config, solver="snopt")


def test_cold_solve_is_the_best_of_its_restarts(config: KneeExtensorConfig) -> None:
    """A cold solve returns at least what each deterministic start gives on its own, and says
    which start won."""
    from qddleg_core.optimisation._warm_start import COLD_START_NAMES, start_name

    optimiser = KneeExtensorOptimiser(config)
    guesses = optimiser.cold_guesses()
    assert len(guesses) == len(COLD_START_NAMES) >= 3
    for tau, omega in ((9.7, 37.0), (6.2, 23.0), (0.5, 37.0)):
        optimiser.reset()
        plan = optimiser.solve(tau, omega)
        assert plan.success and plan.extras["warm_started"] == 0.0
        singles = []
        for guess in guesses:
            outcome = optimiser._run(optimiser._solver_cold, guess, np.array([tau, omega]), {})
            singles.append(outcome.h_max_m if outcome.success else -math.inf)
        assert plan.h_max_m >= max(singles) - 1e-7, (tau, omega, singles)
        assert singles[int(plan.extras["start"])] == pytest.approx(plan.h_max_m, abs=1e-12)
        assert start_name(plan.extras["start"]) in COLD_START_NAMES
    warm = optimiser.solve(0.52, 37.0)
    assert warm.extras["warm_started"] == 1.0 and start_name(warm.extras["start"]) == "warm"


def test_dense_torque_bound_holds_between_nodes_on_the_thesis_grid(
    config: KneeExtensorConfig,
) -> None:
    """With ``dense_torque_bound`` the knee torque stays within 1e-4 of tau_max between the
    nodes at every thesis-grid point (node-only: up to 0.08-0.12 %), and the fast solver and
    the reference IPOPT agree on that formulation to 5e-5 m (measured 2.1e-5 m: with 3 bound
    points per interval the warm chains can follow different near-equal local optima, see
    docs/optimiser.md; node-only they agree to 2.4e-8 m)."""
    fast = KneeExtensorOptimiser(config, solver="fast", dense_torque_bound=True)
    reference = KneeExtensorOptimiser(config, solver="ipopt", dense_torque_bound=True)
    worst_dense, worst_diff = 0.0, 0.0
    for tau, omega in _serpentine(THESIS_GRID):
        plan = fast.solve(tau, omega)
        assert plan.success, (tau, omega, plan.status)
        excess = fast.bound_violations(plan, dense=True)["knee_torque"] / tau
        worst_dense = max(worst_dense, excess)
        worst_diff = max(worst_diff, abs(plan.h_max_m - reference.solve(tau, omega).h_max_m))
    print(
        f"\ndense knee-torque excess over the grid: {worst_dense:.2e} of tau_max; "
        f"fast vs ipopt {worst_diff:.2e} m"
    )
    assert worst_dense <= 1e-4
    assert worst_diff <= 5e-5


def test_restarts_catch_a_default_start_that_ends_in_a_worse_optimum(
    config: KneeExtensorConfig,
) -> None:
    """Constructed case: a default start that just holds the weight for 1 s (1 M g) converges to
    the long-push local optimum (0.8349 m at 9.7 N m / 37 rad/s, docs/optimiser.md); the other
    starts still find the jump (0.8669 m). (With the real default no thesis-grid or probed point
    was found where another start wins.)"""

    class GentleDefault(KneeExtensorOptimiser):
        def initial_guess(self) -> np.ndarray:
            weight = self.config.weight_n
            return self._complete_guess(self.config.min_height_m, np.full(4, weight), 1.0)

    optimiser = GentleDefault(config)
    params = np.array([9.7, 37.0])
    alone = optimiser._run(optimiser._solver_cold, optimiser.initial_guess(), params, {})
    plan = optimiser.solve(9.7, 37.0)
    assert plan.success and plan.extras["start"] != 0.0
    assert alone.success and alone.h_max_m < 0.84
    assert plan.h_max_m == pytest.approx(KneeExtensorOptimiser(config).solve().h_max_m, abs=1e-6)
