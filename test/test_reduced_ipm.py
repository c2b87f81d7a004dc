"""``solver="reduced_ipm"`` (issue 13): the reduced NLP in closed form and its interior point.

* the numpy evaluation (rows, gradient, Jacobian, Hessian of the Lagrangian) equals CasADi's
  automatic differentiation of the same reduced expressions (``ReducedSqp``, written
  independently as CasADi symbols) at random points and multipliers;
* over the thesis grid (the 10 x 10 of ``config/design.yaml``) the warm chain (serpentine, as the
  sweep and the benchmark) and a row-major chain (far jumps start cold) reach the reference
  IPOPT's optimum to 1e-6 m at every point, with every bound holding at the nodes (the torque
  bound at the plan's own torques), and no fallback;
* cold solves reach the reference's cold optimum from the same winning start (the interior point
  runs from each of the three starts, IPOPT where it fails; bit for bit the reference's when it
  fails everywhere);
* a failing interior-point run falls back to the reference IPOPT; a warm result below its start
  although the limits grew is caught by the cold check (issue 12's policy applies);
* issue 12's poisoned sequence (0.06 -> 9.7 N m ...) gives the cold optimum;
* the detailed leg's fast warm solve equals its reference along a grid row and for a target.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from qddleg_core.errors import ConfigError
from qddleg_core.optimisation import _reduced_ipm
from qddleg_core.optimisation._reduced_ipm import ReducedKneeExtensorModel
from qddleg_core.optimisation._reduced_sqp import ReducedSqp
from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig, KneeExtensorOptimiser

TAUS = np.linspace(6.2, 9.7, 10)
OMEGAS = np.linspace(23.0, 37.0, 10)


def _grid(serpentine: bool) -> list[tuple[float, float]]:
    points = []
    for i, tau in enumerate(TAUS):
        row = OMEGAS[::-1] if (serpentine and i % 2) else OMEGAS
        points += [(float(tau), float(omega)) for omega in row]
    return points


@pytest.fixture(scope="module")
def config() -> KneeExtensorConfig:
    return KneeExtensorConfig()


def test_numpy_derivatives_equal_casadi_automatic_differentiation(
    config: KneeExtensorConfig,
) -> None:
    full = KneeExtensorOptimiser(config)
    casadi_model = ReducedSqp(full)  # the same rows as CasADi symbols, derivatives by AD
    model = ReducedKneeExtensorModel(full)
    np.testing.assert_array_equal(model.lbg, casadi_model.lbg)
    np.testing.assert_array_equal(model.ubg, casadi_model.ubg)
    rng = np.random.default_rng(13)
    low, high = model.height_range_m
    checked = 0
    while checked < 20:
        y = np.array([0.8, 3.0, 20.0, -10.0, 20.0, 0.45]) + rng.normal(0.0, 0.4, 6)
        z = model.nodes(y)[0]
        if not np.all((z > low) & (z < high)):
            continue  # beyond the straight leg sin(q_knee/2) is floored (CasADi: fmax)
        checked += 1
        params = rng.uniform([2.0, 10.0], [12.0, 60.0])
        lam = rng.normal(0.0, 1.0, casadi_model.constraint_count)
        gradient, rows, jacobian, hessian = (
            np.asarray(v) for v in casadi_model._eval(y, params, lam)
        )
        evaluation, got_hessian = model.evaluate(y, params, lam)
        assert got_hessian is not None
        np.testing.assert_allclose(evaluation.gradient, gradient.reshape(-1), atol=1e-12)
        np.testing.assert_allclose(evaluation.rows, rows.reshape(-1), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(evaluation.jacobian, jacobian, rtol=1e-10, atol=1e-11)
        np.testing.assert_allclose(got_hessian, hessian, rtol=1e-9, atol=1e-9 * abs(hessian).max())
        h_max = np.asarray(casadi_model.nodes(y)[4]).reshape(-1)[0]
        assert -evaluation.objective == pytest.approx(h_max, abs=1e-13)
        for mine, theirs in zip(model.nodes(y), casadi_model.nodes(y)):
            np.testing.assert_allclose(mine, np.asarray(theirs).reshape(-1), atol=1e-11)


@pytest.mark.parametrize("serpentine", [True, False], ids=["serpentine", "row_major"])
def test_warm_chain_equals_the_reference_at_every_thesis_grid_point(
    config: KneeExtensorConfig, serpentine: bool
) -> None:
    fast = KneeExtensorOptimiser(config, solver="reduced_ipm")
    reference = KneeExtensorOptimiser(config)
    worst, warm_count = 0.0, 0
    for tau, omega in _grid(serpentine):
        got, expected = fast.solve(tau, omega), reference.solve(tau, omega)
        assert got.success and expected.success, (tau, omega, got.status)
        assert got.extras["fallback"] == 0.0, (tau, omega)
        warm_count += int(got.extras["warm_started"])
        worst = max(worst, abs(got.h_max_m - expected.h_max_m))
        assert abs(got.h_max_m - expected.h_max_m) <= 1e-6, (tau, omega)
        violations = fast.bound_violations(got)
        assert max(violations.values()) <= 1e-7 * max(tau, omega), violations
        assert np.max(np.abs(got.knee_torque_nm)) <= tau * (1.0 + 1e-8)
        assert np.max(np.abs(got.hip_torque_nm)) <= 1e-9
        assert got.h_max_m == pytest.approx(
            got.z_m[-1] + got.z_dot_m_s[-1] ** 2 / (2.0 * 9.81), abs=1e-12
        )
    print(f"\nreduced_ipm vs ipopt ({'serpentine' if serpentine else 'row-major'}): {worst:.2e} m")
    assert warm_count >= (99 if serpentine else 90)  # row-major: each new row starts cold


def test_cold_solves_reach_the_reference_cold_optimum(
    config: KneeExtensorConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The three deterministic starts run the interior point first (IPOPT from a start where it
    fails): the same optimum as the reference's three IPOPT runs, won by the same start. With
    the cold interior point failing everywhere the solves are the reference's, bit for bit."""
    from qddleg_core.optimisation import knee_extensor

    fast = KneeExtensorOptimiser(config, solver="reduced_ipm")
    reference = KneeExtensorOptimiser(config)
    points = _grid(False)[::11]
    expected = {}
    for tau, omega in points:
        fast.reset()
        reference.reset()
        got = fast.solve(tau, omega)
        expected[(tau, omega)] = reference.solve(tau, omega)
        assert got.success and got.extras["warm_started"] == 0.0
        assert got.h_max_m == pytest.approx(expected[(tau, omega)].h_max_m, abs=1e-6)
        assert got.extras["start"] == expected[(tau, omega)].extras["start"]
    assert fast._solver_warm_instance is None  # never needed here
    monkeypatch.setattr(knee_extensor, "IPM_COLD_MAX_ITERATIONS", 1)
    for tau, omega in points[::3]:
        fast.reset()
        got = fast.solve(tau, omega)
        assert got.h_max_m == expected[(tau, omega)].h_max_m
        assert got.iterations == expected[(tau, omega)].iterations + 3  # 3 failed 1-step runs


def test_a_failing_interior_point_falls_back_to_ipopt(
    config: KneeExtensorConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    fast = KneeExtensorOptimiser(config, solver="reduced_ipm")
    reference = KneeExtensorOptimiser(config)
    fast.solve(9.7, 37.0)
    reference.solve(9.7, 37.0)
    monkeypatch.setattr(_reduced_ipm, "IPM_MAX_ITERATIONS", 1)
    plan = fast.solve(9.3, 37.0)
    assert plan.success and plan.extras["fallback"] == 1.0
    assert plan.h_max_m == pytest.approx(reference.solve(9.3, 37.0).h_max_m, abs=1e-6)
    monkeypatch.undo()
    again = fast.solve(9.7, 37.0)
    assert again.success and again.extras["fallback"] == 0.0


def test_a_warm_result_below_its_start_is_cold_checked(
    config: KneeExtensorConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The limits only grow, so the start stays feasible: an interior-point result below it is
    provably not the optimum, and the cold solve replaces it."""
    fast = KneeExtensorOptimiser(config, solver="reduced_ipm")
    start = fast.solve(9.3, 35.0)
    original = fast._run_ipm

    def worse(*args, **kwargs):  # pretend the run ended at a KKT point 2 cm below its start
        outcome = original(*args, **kwargs)
        return dataclasses.replace(outcome, h_max_m=start.h_max_m - 0.02)

    monkeypatch.setattr(fast, "_run_ipm", worse)
    plan = fast.solve(9.7, 37.0)
    assert plan.extras["cold_checked"] == 1.0 and plan.extras["warm_started"] == 0.0
    cold = KneeExtensorOptimiser(config).solve(9.7, 37.0)
    assert plan.h_max_m == pytest.approx(cold.h_max_m, abs=1e-6)


def test_issue_12_sequence_gives_the_cold_optimum(config: KneeExtensorConfig) -> None:
    fast = KneeExtensorOptimiser(config, solver="reduced_ipm")
    for tau, omega in ((0.07, 37.0), (9.7, 37.0), (1e4, 1e4), (9.7, 37.0), (9.3, 35.0)):
        got = fast.solve(tau, omega)
        expected = KneeExtensorOptimiser(config).solve(tau, omega)
        assert got.success == expected.success
        if expected.success:
            assert got.h_max_m == pytest.approx(expected.h_max_m, abs=1e-6), (tau, omega)


def test_target_apex_and_dense_bound_choices(config: KneeExtensorConfig) -> None:
    fast = KneeExtensorOptimiser(config, solver="reduced_ipm")
    reference = KneeExtensorOptimiser(config)
    got = fast.solve(9.3, 37.0, target_apex_m=0.7)
    expected = reference.solve(9.3, 37.0, target_apex_m=0.7)
    assert got.success and got.h_max_m == pytest.approx(0.7, abs=1e-6)
    assert got.extras["joule_heat_proxy_nm2s"] == pytest.approx(
        expected.extras["joule_heat_proxy_nm2s"], rel=1e-6
    )
    with pytest.raises(ConfigError, match="dense"):
        KneeExtensorOptimiser(config, solver="reduced_ipm", dense_torque_bound=True)
    with pytest.raises(ConfigError, match="solver"):
        KneeExtensorOptimiser(config, solver="newton")


def test_detailed_leg_fast_warm_solves_equal_the_reference(config: KneeExtensorConfig) -> None:
    from qddleg_core.leg import load_leg_description
    from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser

    leg = load_leg_description()
    fast = DetailedLegOptimiser(leg, config, solver="fast")
    reference = DetailedLegOptimiser(leg, config)
    fast_iterations, reference_iterations = [], []
    for omega in list(OMEGAS[::-1]) + list(OMEGAS[::3]):
        got = fast.solve(tau_max_nm=9.7, omega_max_rad_s=float(omega))
        expected = reference.solve(tau_max_nm=9.7, omega_max_rad_s=float(omega))
        assert got.success and expected.success
        assert got.h_max_m == pytest.approx(expected.h_max_m, abs=1e-6), omega
        assert np.max(np.abs(got.knee_torque_nm)) <= 9.7 * (1.0 + 1e-7)
        fast_iterations.append(got.iterations)
        reference_iterations.append(expected.iterations)
    print(
        f"\ndetailed leg warm iterations: fast {np.median(fast_iterations[1:]):.0f}, "
        f"reference {np.median(reference_iterations[1:]):.0f}"
    )
    assert np.median(fast_iterations[1:]) < np.median(reference_iterations[1:])
    # The motor line (the node's detailed_leg solve) and a target apex.
    got, expected = fast.solve(), reference.solve()
    assert got.h_max_m == pytest.approx(expected.h_max_m, abs=1e-6)
    got = fast.solve(target_apex_m=0.5)
    expected = reference.solve(target_apex_m=0.5)
    assert got.success and got.h_max_m == pytest.approx(0.5, abs=1e-6)
    assert got.extras["joule_heat_proxy_nm2s"] == pytest.approx(
        expected.extras["joule_heat_proxy_nm2s"], rel=1e-5
    )
    with pytest.raises(ConfigError, match="solver"):
        DetailedLegOptimiser(leg, config, solver="sqp")
