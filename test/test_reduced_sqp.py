"""The reduced 6-variable knee-extensor NLP and the experimental ``solver="sqp"`` (issue 13).

* the reduced model's node values (joints by closed form, knee speed and torque rows) equal the
  full model's (IK by :func:`knee_extensor_pose`, ``J^-1``, ``-J^T F``) at random decision
  vectors: an independent check of the derivation in ``_reduced_sqp``;
* the SQP's warm chain over the thesis grid stays within the bounds and near the reference
  IPOPT (measured: up to 5e-5 m below it, it can end in a neighbouring local optimum; so it is
  not the default, docs/optimiser.md);
* a failing SQP run falls back to the reference IPOPT.
"""

from __future__ import annotations

import numpy as np
import pytest

from qddleg_core.kinematics import foot_jacobian, knee_extensor_pose
from qddleg_core.optimisation import _reduced_sqp
from qddleg_core.optimisation._reduced_sqp import ReducedSqp
from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig, KneeExtensorOptimiser

THESIS_GRID = [
    (float(tau), float(omega))
    for tau in np.linspace(6.2, 9.7, 10)
    for omega in np.linspace(23.0, 37.0, 10)
]


def _serpentine(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    rows = [points[i : i + 10] for i in range(0, len(points), 10)]
    return [p for i, row in enumerate(rows) for p in (row[::-1] if i % 2 else row)]


@pytest.fixture(scope="module")
def config() -> KneeExtensorConfig:
    return KneeExtensorConfig()


def test_reduced_model_equals_the_full_model_at_random_points(config: KneeExtensorConfig) -> None:
    full = KneeExtensorOptimiser(config)
    reduced = ReducedSqp(full)
    rng = np.random.default_rng(13)
    length = config.link_length_m
    z_low, z_high = ReducedSqp.height_range(config)
    assert z_low == pytest.approx(config.min_height_m, abs=1e-12)
    assert z_high == pytest.approx(config.max_height_m, abs=1e-12)
    checked = 0
    while checked < 20:
        z0 = rng.uniform(config.min_height_m, 0.12)
        alpha = rng.uniform(0.5, 6.0, 4) * config.weight_n
        stance = rng.uniform(0.03, 0.15)
        x = full._complete_guess(z0, alpha, stance)  # joints by IK and J^-1 (kinematics)
        y = reduced.to_scaled(x)
        z = np.asarray(reduced.nodes(y)[0]).reshape(-1)
        if not np.all((z > config.min_height_m) & (z < config.max_height_m)):
            continue  # _complete_guess clips z into the range; compare inside it only
        checked += 1
        q, qd = reduced.joints(y, length)
        n = config.node_count
        np.testing.assert_allclose(q.reshape(-1), x[6 : 6 + 2 * n], atol=1e-10)
        np.testing.assert_allclose(qd.reshape(-1), x[6 + 2 * n :], rtol=1e-9, atol=1e-9)
        z_f, zd_f, fz_f, tau_hip, tau_knee, h_f = (
            np.asarray(v).reshape(-1) for v in full._trajectory(x)
        )
        z_r, zd_r, fz_r, tau_knee_r, h_r = (np.asarray(v).reshape(-1) for v in reduced.nodes(y))
        np.testing.assert_allclose(z_r, z_f, atol=1e-12)
        np.testing.assert_allclose(zd_r, zd_f, atol=1e-12)
        np.testing.assert_allclose(fz_r, fz_f, atol=1e-9)
        np.testing.assert_allclose(tau_knee_r, tau_knee, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(tau_hip, 0.0, atol=1e-9)  # foot below the hip
        assert h_r[0] == pytest.approx(h_f[0], abs=1e-12)
        for k in range(n):  # the torque directly from -J^T [0, F]
            jac = foot_jacobian(q[k, 0], q[k, 1], length, length)
            assert (-jac.T @ [0.0, fz_f[k]])[1] == pytest.approx(tau_knee_r[k], abs=1e-9)
            assert knee_extensor_pose(z_f[k], length)[1] == pytest.approx(q[k, 1], abs=1e-9)
        # The constraint rows: -qdot_knee / omega and -tau_knee / tau at limits (2, 3).
        _, g, _, _ = reduced._eval(y, [2.0, 3.0], np.zeros(reduced.constraint_count))
        g = np.asarray(g).reshape(-1)
        np.testing.assert_allclose(g[n - 1 : 2 * n - 1], -qd[:, 1] / 3.0, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(g[2 * n - 1 : 3 * n - 1], -tau_knee / 2.0, rtol=1e-9, atol=1e-9)


def test_sqp_warm_chain_over_the_thesis_grid_is_near_the_reference(
    config: KneeExtensorConfig,
) -> None:
    sqp = KneeExtensorOptimiser(config, solver="sqp")
    reference = KneeExtensorOptimiser(config)
    worst = 0.0
    for tau, omega in _serpentine(THESIS_GRID):
        got, expected = sqp.solve(tau, omega), reference.solve(tau, omega)
        assert got.success and expected.success, (tau, omega, got.status)
        assert got.hip_position_rad.shape == expected.hip_position_rad.shape
        violations = sqp.bound_violations(got)
        assert max(violations.values()) <= 1e-6 * max(tau, omega), violations
        worst = max(worst, abs(got.h_max_m - expected.h_max_m))
    print(f"\nsqp vs ipopt, warm over the thesis grid: max |dh_max| {worst:.2e} m")
    assert worst <= 1e-4
    for tau, omega in THESIS_GRID[::33]:  # cold solves are the reference's
        sqp.reset()
        reference.reset()
        assert sqp.solve(tau, omega).h_max_m == reference.solve(tau, omega).h_max_m


def test_a_failing_sqp_falls_back_to_ipopt(
    config: KneeExtensorConfig, monkeypatch: pytest.MonkeyPatch
) -> None:
    sqp = KneeExtensorOptimiser(config, solver="sqp")
    reference = KneeExtensorOptimiser(config)
    sqp.solve(9.7, 37.0)
    reference.solve(9.7, 37.0)
    monkeypatch.setattr(_reduced_sqp, "SQP_MAX_ITERATIONS", 1)
    plan = sqp.solve(9.3, 37.0)
    assert plan.success and plan.extras["fallback"] == 1.0
    assert plan.h_max_m == pytest.approx(reference.solve(9.3, 37.0).h_max_m, abs=1e-6)
    monkeypatch.undo()
    again = sqp.solve(9.7, 37.0)
    assert again.success and again.extras["fallback"] == 0.0


def test_target_apex_solves_with_sqp_are_the_reference_ipopts(config: KneeExtensorConfig) -> None:
    """Target solves are delegated to the reference IPOPT (the maximum-height solve before them
    may be an SQP one)."""
    sqp = KneeExtensorOptimiser(config, solver="sqp")
    reference = KneeExtensorOptimiser(config)
    for tau, omega, target in ((9.7, 37.0, 0.6), (9.3, 37.0, 0.6), (9.3, 35.0, 0.7)):
        got = sqp.solve(tau, omega, target_apex_m=target)
        expected = reference.solve(tau, omega, target_apex_m=target)
        assert got.success and expected.success
        assert got.h_max_m == pytest.approx(target, abs=1e-6)
        assert got.extras["joule_heat_proxy_nm2s"] == pytest.approx(
            expected.extras["joule_heat_proxy_nm2s"], rel=1e-6
        )
