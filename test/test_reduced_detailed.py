"""``DetailedLegOptimiser(solver="reduced_ipm")`` (issue 13): the detailed leg's NLP reduced to
its 6 trajectory variables (``_reduced_detailed``) and the interior point's warm solves on it.

* at the reference IPOPT's optimum of the full NLP (206 variables, joints as variables tied by
  equalities) the reduced model's joints, speeds, torques and apex are the full NLP's, and the
  full NLP's IPOPT multipliers mapped onto the reduced rows satisfy the reduced KKT
  stationarity: an independent check of the model, its derivatives and the multiplier map;
* rows, gradient, Jacobian and the Hessian of the Lagrangian equal central finite differences
  of the model's own values at a point off the optimum with random multipliers;
* warm chains over rows of the thesis grid (box limits) and along the gear ratio (the motor
  line, what the node solves) reach the reference's optimum to 1e-6 m, with no fallback;
* a failing interior-point run falls back to the reference's warm solve.
"""

from __future__ import annotations

import numpy as np
import pytest

from qddleg_core.leg import load_leg_description
from qddleg_core.optimisation._reduced_detailed import ROWS_PER_NODE, ReducedDetailedLegModel
from qddleg_core.optimisation._reduced_ipm import IpmResult
from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser
from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig

TAUS = np.linspace(6.2, 9.7, 10)
OMEGAS = np.linspace(23.0, 37.0, 10)


@pytest.fixture(scope="module")
def reference() -> DetailedLegOptimiser:
    return DetailedLegOptimiser(load_leg_description(), KneeExtensorConfig())


def _params(optimiser: DetailedLegOptimiser, **limits: float) -> np.ndarray:
    ratio, hip, knee = optimiser.limits_for(**limits)
    return np.array([ratio, *hip.parameters(), *knee.parameters()])


@pytest.mark.parametrize("limits", [{"tau_max_nm": 9.7, "omega_max_rad_s": 37.0}, {}],
                         ids=["box", "motor_line"])
def test_the_reduced_model_is_the_full_nlp_at_its_optimum(reference, limits) -> None:
    reference.reset()
    plan = reference.solve(**limits)
    assert plan.success
    start = reference._previous
    assert start is not None and start.lam_x is None  # the reference keeps no multipliers
    outcome = reference._run(start.x, _params(reference, **limits), warm=False)
    x, n = outcome.x, reference.node_count
    model = ReducedDetailedLegModel(reference)
    params = _params(reference, **limits)
    y = x[:6] / model.scale
    model.set_knee_guess(x[7 : 6 + 2 * n : 2] + 0.02)  # Newton must find them again
    q, qd = model.joints(y)
    assert np.max(np.abs(q.reshape(-1) - x[6 : 6 + 2 * n])) < 1e-9
    assert np.max(np.abs(qd.reshape(-1) - x[6 + 2 * n :])) < 1e-8
    assert model.h_max(y) == pytest.approx(outcome.h_max_m, abs=1e-10)
    assert outcome.h_max_m == pytest.approx(plan.h_max_m, abs=1e-7)
    evaluation, _ = model.evaluate(y, params, None)
    rows = evaluation.rows
    # the full NLP's torques at x (its own inverse dynamics through its joint variables)
    full = reference._outputs(x, params)
    hip_torque, knee_torque = (np.asarray(full[k]).reshape(-1) for k in (3, 4))
    np.testing.assert_allclose(rows[:n] * params[1], hip_torque, atol=1e-9)
    np.testing.assert_allclose(rows[3 * n : 4 * n] * params[5], knee_torque, atol=1e-9)
    assert np.all(rows >= model.lbg - 1e-7) and np.all(rows <= model.ubg + 1e-7)
    # The full NLP's multipliers on the reduced rows: grad f + J^T lam + lam_y = 0.
    row_lam, var_lam = model.lagrange_multipliers_of_full(outcome.lam_x, outcome.lam_g)
    assert row_lam.size == model.row_count and np.max(np.abs(row_lam)) > 1e-3  # rows active
    stationarity = evaluation.gradient + evaluation.jacobian.T @ row_lam + var_lam
    assert np.max(np.abs(stationarity)) < 1e-6 * max(1.0, np.max(np.abs(evaluation.gradient)))


def test_reduced_derivatives_equal_finite_differences(reference) -> None:
    reference.reset()
    reference.solve(tau_max_nm=9.7, omega_max_rad_s=37.0)
    assert reference._previous is not None
    x, n = reference._previous.x, reference.node_count
    model = ReducedDetailedLegModel(reference)
    params = _params(reference, tau_max_nm=8.0, omega_max_rad_s=30.0)
    rng = np.random.default_rng(7)
    y = x[:6] / model.scale * (1.0 + 0.01 * rng.standard_normal(6))  # off the optimum
    model.set_knee_guess(x[7 : 6 + 2 * n : 2])
    lam = rng.standard_normal(model.row_count)
    evaluation, hessian = model.evaluate(y, params, lam)
    assert hessian is not None
    step = 1e-6
    jacobian = np.zeros((model.row_count, 6))
    gradient = np.zeros(6)
    hessian_fd = np.zeros((6, 6))
    for i in range(6):
        dy = np.zeros(6)
        dy[i] = step
        plus, _ = model.evaluate(y + dy, params, None)
        minus, _ = model.evaluate(y - dy, params, None)
        jacobian[:, i] = (plus.rows - minus.rows) / (2 * step)
        gradient[i] = (plus.objective - minus.objective) / (2 * step)
        hessian_fd[:, i] = ((plus.gradient + plus.jacobian.T @ lam)
                            - (minus.gradient + minus.jacobian.T @ lam)) / (2 * step)
    scale_j = np.max(np.abs(evaluation.jacobian))
    assert np.max(np.abs(jacobian - evaluation.jacobian)) < 1e-6 * scale_j
    assert np.max(np.abs(gradient - evaluation.gradient)) < 1e-6
    assert np.max(np.abs(hessian_fd - hessian)) < 1e-6 * np.max(np.abs(hessian))
    assert np.max(np.abs(hessian - hessian.T)) < 1e-9 * np.max(np.abs(hessian))
    assert model.row_count == ROWS_PER_NODE * n + (n - 2) + 1


def test_warm_chains_reach_the_reference_optimum(reference) -> None:
    """Four rows of the thesis grid (box limits; each row starts cold, as the sweep's chains),
    then the motor line along the gear ratio."""
    fast = DetailedLegOptimiser(load_leg_description(), KneeExtensorConfig(),
                                solver="reduced_ipm")
    worst, warm_iterations = 0.0, []
    for tau in TAUS[::3]:
        fast.reset()
        reference.reset()
        for omega in OMEGAS[::-1]:
            got = fast.solve(tau_max_nm=float(tau), omega_max_rad_s=float(omega))
            expected = reference.solve(tau_max_nm=float(tau), omega_max_rad_s=float(omega))
            assert got.success and expected.success, (tau, omega, got.status)
            assert got.extras["fallback"] == 0.0, (tau, omega)
            worst = max(worst, abs(got.h_max_m - expected.h_max_m))
            assert np.max(np.abs(got.knee_torque_nm)) <= tau * (1.0 + 1e-7)
            assert np.max(np.abs(got.knee_velocity_rad_s)) <= omega * (1.0 + 1e-7)
            if got.extras["warm_started"]:
                warm_iterations.append(got.iterations)
    print(f"\nreduced_ipm detailed leg: max |dh| {worst:.2e} m, warm iterations median "
          f"{np.median(warm_iterations):.0f}")
    assert worst <= 1e-6
    assert len(warm_iterations) == 4 * 9 and np.median(warm_iterations) <= 15
    base = load_leg_description().knee_actuator.gear_ratio
    fast.reset()
    reference.reset()
    for factor in (1.0, 0.95, 0.9, 1.05, 1.1):
        got = fast.solve(gear_ratio=base * factor)
        expected = reference.solve(gear_ratio=base * factor)
        assert got.success and expected.success
        assert got.extras["fallback"] == 0.0
        assert got.h_max_m == pytest.approx(expected.h_max_m, abs=1e-6), factor


def test_a_failing_interior_point_run_falls_back_to_the_reference(reference, monkeypatch) -> None:
    fast = DetailedLegOptimiser(load_leg_description(), KneeExtensorConfig(),
                                solver="reduced_ipm")
    fast.solve(tau_max_nm=9.7, omega_max_rad_s=37.0)
    assert fast._ipm is not None

    def failing(y0, params, multipliers0=None, **kwargs):
        return IpmResult(np.asarray(y0), np.zeros(0), np.zeros(0), False,
                         "Maximum_Iterations_Exceeded", 40)

    monkeypatch.setattr(fast._ipm, "solve", failing)
    got = fast.solve(tau_max_nm=9.7, omega_max_rad_s=35.0)
    reference.reset()
    reference.solve(tau_max_nm=9.7, omega_max_rad_s=37.0)
    expected = reference.solve(tau_max_nm=9.7, omega_max_rad_s=35.0)
    assert got.success and got.extras["fallback"] == 1.0
    assert got.h_max_m == pytest.approx(expected.h_max_m, abs=1e-7)
    assert got.iterations == 40 + expected.iterations
