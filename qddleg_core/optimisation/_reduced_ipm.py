"""The reduced knee-extensor NLP in closed form (numpy) and a primal-dual interior-point solver
for its warm solves (``solver="reduced_ipm"``, issue 13).

**The model.** The reduced NLP of :mod:`._reduced_sqp` (6 scaled variables
``y = [z0, alpha_1..4, T_st] / scale``, the node rows written through the closed-form inverse
kinematics of the knee extensor) has a simple structure that this module evaluates with its
derivatives by hand, in a few vectorised numpy operations instead of CasADi calls (a CasADi
``Function`` call from Python costs 0.2-0.3 ms here, more than the arithmetic; compiling the
generated C took 5-33 s per optimiser):

* the Bezier integrals make the nodes' height ``z = z0 + T^2 (P a)``, speed ``zdot = T (V a)``
  and force ``F_z = B f``, with ``a = a0 + E alpha`` the acceleration coefficients
  ``F/M - g``, ``f`` the force coefficients ``[M g, alpha, 0]`` and ``P``, ``V``, ``B`` constant
  matrices (basis times integration matrices): affine in ``alpha`` and ``z0``, polynomial in
  ``T``;
* the rows are products of those with functions of ``z`` alone (``sin(q_knee/2) =
  sqrt(1 - (z/2l)^2)``), so their gradients and the Hessian of the Lagrangian follow by the
  product and chain rules. ``test_reduced_ipm.py`` checks them against CasADi's automatic
  differentiation of :class:`~._reduced_sqp.ReducedSqp`'s expressions.

**The solver** (:class:`ReducedInteriorPoint`) follows IPOPT's monotone barrier method on these
rows: slacks ``s > 0`` for every finite bound, the primal-dual Newton step condensed to the
6 x 6 system ``(H + J^T (Z/S) J) dy = ...`` (made positive definite by adding ``delta I``, as
IPOPT's inertia correction), the fraction-to-the-boundary rule (``tau = max(0.99, 1 - mu)``),
IPOPT's barrier update (``mu <- max(tol/10, min(0.2 mu, mu^1.5))`` once the barrier problem's
error is below ``10 mu``) and its warm start (``mu_init`` 1e-6, slacks and multipliers pushed to
1e-9). It is a local method without a line search: warm solves start at a neighbouring optimum,
where full Newton steps are taken; a run that does not converge within
:data:`IPM_MAX_ITERATIONS` fails, and the caller falls back to the reference IPOPT.
Why an interior point and not the SQP: the barrier keeps weakly active rows (the crouch bound
just after the start, 3e-7 m above its bound at the optimum) off their bounds as IPOPT does, so
the iteration stays on IPOPT's branch of the node-discretised optima, where the full-step SQP's
QP jumped to a neighbouring vertex (docs/optimiser.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from scipy.linalg import lapack

from qddleg_core import GRAVITY_M_S2, bezier
from qddleg_core.optimisation._reduced_sqp import ReducedSqp, reduced_bounds

IPM_MAX_ITERATIONS = 40
"""A warm interior-point run that has not converged after this many iterations fails."""

IPM_TOLERANCE = 1e-8
"""Convergence: the (IPOPT-scaled) KKT error at mu = 0, as the reference's ``tol``."""

IPM_WARM_MU = 1e-6
"""Initial barrier parameter of a warm solve (the reference warm IPOPT's ``mu_init``)."""

IPM_COLD_MU = 0.1
"""Initial barrier parameter of a run from a cold start (IPOPT's default ``mu_init``)."""

IPM_COLD_MAX_ITERATIONS = 100
"""A run from a cold start that has not converged after this many iterations fails (and the
reference IPOPT runs from that start instead). Measured over 4 x 4 thesis-grid points x 3 starts:
33 iterations median, 6 of 48 starts failed."""

IPM_PUSH = 1e-9
"""Slacks and multipliers of a warm start are pushed to at least this (IPOPT's warm pushes)."""

_HALF_SIN_FLOOR = 1e-12
"""``1 - (z/2l)^2`` is floored here (a trial point beyond the straight leg stays finite), as in
:class:`~._reduced_sqp.ReducedSqp`."""


@dataclass(frozen=True, eq=False)
class ReducedEvaluation:
    """The reduced NLP at one point: objective ``f = -h_max``, rows ``g`` and derivatives."""

    objective: float
    gradient: np.ndarray
    rows: np.ndarray
    jacobian: np.ndarray


class ReducedKneeExtensorModel:
    """The reduced 6-variable knee-extensor NLP evaluated in numpy (module doc).

    The rows and their bounds are those of :class:`~._reduced_sqp.ReducedSqp` (same order):
    ``z[1:]`` in the height range, ``zdot / (omega l sin(q_knee/2))`` in [-1, 1],
    ``l sin(q_knee/2) F_z / tau`` <= 1, ``F_z / (M g) >= 0`` at the inner nodes and
    ``zdot(T_st) >= 0``.

    Args:
        optimiser: The full :class:`~.knee_extensor.KneeExtensorOptimiser` (config, nodes).
    """

    def __init__(self, optimiser: Any) -> None:
        c = optimiser.config
        n = c.node_count
        self.node_count = n
        self.length_m = c.link_length_m
        self.weight_n = c.weight_n
        mass = c.body_mass_kg
        self.scale = np.array([0.1, c.weight_n, c.weight_n, c.weight_n, c.weight_n, 0.1])
        s = optimiser._s
        order = 5
        unit_velocity = bezier.integration_matrix(order, 1.0)  # 7 x 6
        unit_position = bezier.integration_matrix(order + 1, 1.0)  # 8 x 7
        position = bezier.bernstein_basis(order + 2, s) @ unit_position @ unit_velocity  # n x 6
        velocity = bezier.bernstein_basis(order + 1, s) @ unit_velocity  # n x 6
        force = bezier.bernstein_basis(order, s)  # n x 6
        acceleration0 = np.full(order + 1, -GRAVITY_M_S2)
        acceleration0[0] = c.weight_n / mass - GRAVITY_M_S2
        # In scaled alpha: a = a0 + E (w y_alpha), E = rows 1..4 / M; f = f0 + rows 1..4.
        self._p_a0 = position @ acceleration0
        self._p_alpha = position[:, 1:5] * (c.weight_n / mass)
        self._v_a0 = velocity @ acceleration0
        self._v_alpha = velocity[:, 1:5] * (c.weight_n / mass)
        self._f0 = force[:, 0] * c.weight_n
        self._f_alpha = force[:, 1:5] * c.weight_n
        # Constant parts of the node values' gradients (n x 6, scaled y).
        self._grad_z_template = np.zeros((n, 6))
        self._grad_z_template[:, 0] = 0.1
        self._grad_zero = np.zeros((n, 6))
        self._grad_fz = np.zeros((n, 6))
        self._grad_fz[:, 1:5] = self._f_alpha
        self._grad_force_rows = self._grad_fz[1 : n - 1] / c.weight_n
        self.height_range_m = ReducedSqp.height_range(c)
        self.lbg, self.ubg, self.lbx, self.ubx = reduced_bounds(c, self.scale)
        self.row_count = int(self.lbg.size)
        # Row groups (slices into the rows).
        self._g_height = slice(0, n - 1)
        self._g_speed = slice(n - 1, 2 * n - 1)
        self._g_torque = slice(2 * n - 1, 3 * n - 1)
        self._g_force = slice(3 * n - 1, 4 * n - 3)
        self._g_take_off = 4 * n - 3

    # --- node values ------------------------------------------------------------------

    def nodes(self, y: np.ndarray) -> tuple[np.ndarray, ...]:
        """``z, zdot, F_z, tau_knee, h_max`` at the nodes of scaled ``y`` (as ReducedSqp)."""
        z, zd, fz, u, v = self._node_values(y)
        del u, v
        half_sin = np.sqrt(np.maximum(1.0 - (z / (2.0 * self.length_m)) ** 2, _HALF_SIN_FLOOR))
        h_max = z[-1] + zd[-1] ** 2 / (2.0 * GRAVITY_M_S2)
        return z, zd, fz, -self.length_m * half_sin * fz, np.array([h_max])

    def _node_values(self, y: np.ndarray) -> tuple[np.ndarray, ...]:
        alpha = y[1:5]
        stance = 0.1 * y[5]
        u = self._p_a0 + self._p_alpha @ alpha  # z = z0 + T^2 u
        v = self._v_a0 + self._v_alpha @ alpha  # zdot = T v
        z = 0.1 * y[0] + stance**2 * u
        zd = stance * v
        fz = self._f0 + self._f_alpha @ alpha
        return z, zd, fz, u, v

    def joints(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Node joint angles and speeds ``(N x 2, N x 2)`` (closed form, as ReducedSqp)."""
        z, zd = self._node_values(y)[:2]
        ratio = np.clip(z / (2.0 * self.length_m), -1.0, 1.0)
        knee = 2.0 * np.arccos(ratio)
        knee_speed = -zd / (self.length_m * np.sqrt(1.0 - ratio**2))
        q = np.column_stack([-math.pi / 2.0 - knee / 2.0, knee])
        qd = np.column_stack([-knee_speed / 2.0, knee_speed])
        return q, qd

    # --- derivatives --------------------------------------------------------------------

    def evaluate(
        self, y: np.ndarray, params: np.ndarray, row_multipliers: np.ndarray | None
    ) -> tuple[ReducedEvaluation, np.ndarray | None]:
        """Objective, rows, gradient, Jacobian and (with ``row_multipliers`` ``lam``) the Hessian
        of ``f + lam^T g`` at scaled ``y`` and limits ``params = [tau_max, omega_max]``."""
        n, length = self.node_count, self.length_m
        inv_tau, inv_omega = 1.0 / float(params[0]), 1.0 / float(params[1])
        stance = 0.1 * y[5]
        z, zd, fz, u, v = self._node_values(y)
        # Gradients of the node values (n x 6) in scaled y: z = 0.1 y0 + T^2 u(alpha),
        # zdot = T v(alpha) and F_z = f(alpha), with T = 0.1 y5.
        grad_z = self._grad_z_template.copy()
        grad_z[:, 1:5] = stance**2 * self._p_alpha
        grad_z[:, 5] = 0.2 * stance * u
        grad_zd = self._grad_zero.copy()
        grad_zd[:, 1:5] = stance * self._v_alpha
        grad_zd[:, 5] = 0.1 * v
        # sin(q_knee / 2) = hs(z) = sqrt(1 - r^2), r = z / 2l, and the rows' factors of z:
        # speed row zd * b(z) / omega with b = 1 / (l hs), torque row fz * e(z) / tau, e = l hs.
        ratio = z * (0.5 / length)
        one_minus = np.maximum(1.0 - ratio * ratio, _HALF_SIN_FLOOR)
        hs = np.sqrt(one_minus)
        inv_hs = 1.0 / hs
        b = inv_hs * (1.0 / length)
        b_1 = ratio * inv_hs / one_minus * (0.5 / length**2)  # db/dz
        e = length * hs
        e_1 = -0.5 * ratio * inv_hs  # de/dz
        speed_a = b * inv_omega  # d row / d zd
        speed_z = zd * b_1 * inv_omega  # d row / d z
        torque_f = e * inv_tau  # d row / d fz
        torque_z = fz * e_1 * inv_tau  # d row / d z

        rows = np.concatenate(
            [z[1:], zd * speed_a, fz * torque_f, fz[1 : n - 1] / self.weight_n, zd[-1:]]
        )
        jac = np.concatenate(
            [
                grad_z[1:],
                speed_a[:, None] * grad_zd + speed_z[:, None] * grad_z,
                torque_f[:, None] * self._grad_fz + torque_z[:, None] * grad_z,
                self._grad_force_rows,
                grad_zd[-1:],
            ]
        )
        h_max = z[-1] + zd[-1] ** 2 / (2.0 * GRAVITY_M_S2)
        gradient = -(grad_z[-1] + (zd[-1] / GRAVITY_M_S2) * grad_zd[-1])
        evaluation = ReducedEvaluation(-h_max, gradient, rows, jac)
        if row_multipliers is None:
            return evaluation, None

        lam = row_multipliers
        lam_s = lam[self._g_speed]
        lam_t = lam[self._g_torque]
        # Second derivatives in z of the row factors.
        b_2 = (1.0 + 2.0 * ratio * ratio) * inv_hs / (one_minus * one_minus) * (0.25 / length**3)
        e_2 = -(0.25 / length) * inv_hs / one_minus
        # Weights (per node) of: hess(z_k), hess(zd_k), grad_z grad_z^T, and the symmetric
        # products grad_zd grad_z^T, grad_fz grad_z^T; rows and the objective -(z_N + zd_N^2/2g).
        w_z2 = lam_s * speed_z + lam_t * torque_z
        w_z2[1:] += lam[self._g_height]
        w_z2[-1] -= 1.0
        w_zd2 = lam_s * speed_a
        w_zd2[-1] += lam[self._g_take_off] - zd[-1] / GRAVITY_M_S2
        w_zz = lam_s * zd * b_2 * inv_omega + lam_t * fz * e_2 * inv_tau
        w_zdz = lam_s * b_1 * inv_omega
        w_fz = lam_t * e_1 * inv_tau
        cross = (w_zdz[:, None] * grad_zd + w_fz[:, None] * self._grad_fz).T @ grad_z
        hess = grad_z.T @ (w_zz[:, None] * grad_z) + cross + cross.T
        hess -= np.outer(grad_zd[-1], grad_zd[-1]) * (1.0 / GRAVITY_M_S2)
        # Second derivatives of the node values: z_TT = 0.02 u, z_Talpha = 0.2 T P_alpha,
        # zd_Talpha = 0.1 V_alpha (the others vanish).
        hess[5, 5] += 0.02 * float(w_z2 @ u)
        mixed = 0.2 * stance * (w_z2 @ self._p_alpha) + 0.1 * (w_zd2 @ self._v_alpha)
        hess[5, 1:5] += mixed
        hess[1:5, 5] += mixed
        return evaluation, hess


class ReducedModel(Protocol):
    """What :class:`ReducedInteriorPoint` needs of a reduced NLP: scaled variable bounds, row
    bounds and one evaluation of objective, rows and derivatives (with the Hessian of the
    Lagrangian when row multipliers are given). :class:`ReducedKneeExtensorModel` and
    :class:`~._reduced_detailed.ReducedDetailedLegModel` are two."""

    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    row_count: int
    scale: np.ndarray

    def evaluate(
        self, y: np.ndarray, params: np.ndarray, row_multipliers: np.ndarray | None
    ) -> tuple[ReducedEvaluation, np.ndarray | None]: ...


@dataclass(frozen=True, eq=False)
class IpmResult:
    """One interior-point run: scaled solution, slacks and multipliers, status, iterations."""

    y: np.ndarray
    slacks: np.ndarray
    multipliers: np.ndarray
    success: bool
    status: str
    iterations: int


class ReducedInteriorPoint:
    """Primal-dual interior-point method (module doc) on a :class:`ReducedModel`.

    The one-sided constraints ``c(y) >= 0`` are the finite sides of the rows' and the
    variables' bounds: ``g - lbg``, ``ubg - g``, ``y - lbx``, ``ubx - y``.
    """

    def __init__(self, model: ReducedModel) -> None:
        self.model = model
        lower_rows = np.flatnonzero(np.isfinite(model.lbg))
        upper_rows = np.flatnonzero(np.isfinite(model.ubg))
        lower_vars = np.flatnonzero(np.isfinite(model.lbx))
        upper_vars = np.flatnonzero(np.isfinite(model.ubx))
        self._lower_rows, self._upper_rows = lower_rows, upper_rows
        self._lower_vars, self._upper_vars = lower_vars, upper_vars
        self.constraint_count = (
            lower_rows.size + upper_rows.size + lower_vars.size + upper_vars.size
        )
        self._row_split = lower_rows.size + upper_rows.size
        # c = sign * [g; y][index] - offset, and its Jacobian sign * [J; I][index].
        rows = model.row_count
        self._index = np.concatenate(
            [lower_rows, upper_rows, rows + lower_vars, rows + upper_vars]
        )
        self._sign = np.concatenate(
            [
                np.ones(lower_rows.size),
                -np.ones(upper_rows.size),
                np.ones(lower_vars.size),
                -np.ones(upper_vars.size),
            ]
        )
        self._offset = np.concatenate(
            [
                model.lbg[lower_rows],
                -model.ubg[upper_rows],
                model.lbx[lower_vars],
                -model.ubx[upper_vars],
            ]
        )
        self._stacked_jacobian = np.zeros((rows + 6, 6))
        self._stacked_jacobian[rows:] = np.eye(6)
        self._stacked_values = np.zeros(rows + 6)

    def multipliers_from_lagrange(
        self, row_multipliers: np.ndarray, variable_multipliers: np.ndarray
    ) -> np.ndarray:
        """The multipliers ``z >= 0`` of ``c(y) >= 0`` from Lagrange multipliers of
        ``f + lam^T g + lam_y^T y`` (CasADi's sign: positive at an active upper bound, negative
        at a lower one), e.g. a full NLP's whose inequality rows are this model's rows."""
        lam, lam_y = row_multipliers, variable_multipliers
        return np.concatenate([
            np.maximum(-lam[self._lower_rows], 0.0),
            np.maximum(lam[self._upper_rows], 0.0),
            np.maximum(-lam_y[self._lower_vars], 0.0),
            np.maximum(lam_y[self._upper_vars], 0.0),
        ])

    def constraints(self, evaluation: ReducedEvaluation, y: np.ndarray) -> np.ndarray:
        """``c(y)`` of an evaluation at ``y``."""
        values = self._stacked_values
        values[: self.model.row_count] = evaluation.rows
        values[self.model.row_count :] = y
        return self._sign * values[self._index] - self._offset

    def _jacobian(self, evaluation: ReducedEvaluation) -> np.ndarray:
        stacked = self._stacked_jacobian
        stacked[: self.model.row_count] = evaluation.jacobian
        return self._sign[:, None] * stacked[self._index]

    def _row_multipliers(self, z: np.ndarray) -> np.ndarray:
        """The rows' multipliers ``lam`` of ``f + lam^T g`` for constraint multipliers ``z``
        of ``f - z^T c``: ``-z`` on a lower side, ``+z`` on an upper side."""
        lam = np.zeros(self.model.row_count)
        split = self._lower_rows.size
        lam[self._lower_rows] = -z[:split]
        lam[self._upper_rows] += z[split : self._row_split]
        return lam

    def solve(
        self,
        y0: np.ndarray,
        params: np.ndarray,
        multipliers0: np.ndarray | None = None,
        mu_init: float = IPM_WARM_MU,
        tolerance: float = IPM_TOLERANCE,
        max_iterations: int | None = None,
    ) -> IpmResult:
        """Warm interior-point run from scaled ``y0`` (multipliers ``z`` of ``c(y) >= 0`` if
        known; else ``mu / s``); at most ``max_iterations`` (default
        :data:`IPM_MAX_ITERATIONS`)."""
        if max_iterations is None:
            max_iterations = IPM_MAX_ITERATIONS
        m = self.model
        y = np.clip(np.array(y0, dtype=float), m.lbx, m.ubx)
        mu = mu_init
        known = multipliers0 is not None and multipliers0.shape == (self.constraint_count,)
        if known:  # the first evaluation gives the slacks too
            assert multipliers0 is not None
            z = np.maximum(np.array(multipliers0, dtype=float), IPM_PUSH)
            s = np.zeros(0)
        else:
            evaluation, _ = m.evaluate(y, params, None)
            s = np.maximum(self.constraints(evaluation, y), IPM_PUSH)
            z = np.clip(mu / s, IPM_PUSH, 1e3)
        status, delta = "Maximum_Iterations_Exceeded", 0.0
        for iteration in range(max_iterations + 1):
            evaluation, hess = m.evaluate(y, params, self._row_multipliers(z))
            assert hess is not None
            c = self.constraints(evaluation, y)
            if s.size == 0:
                s = np.maximum(c, IPM_PUSH)
            jac = self._jacobian(evaluation)
            if not (np.all(np.isfinite(c)) and np.all(np.isfinite(hess))):
                return IpmResult(y, s, z, False, "Non_Finite_Evaluation", iteration)
            dual = evaluation.gradient - jac.T @ z
            primal = c - s
            complementarity = s * z
            # IPOPT's scaled optimality error (s_d, s_c with s_max = 100).
            scale_d = max(100.0, float(np.sum(z)) / z.size) / 100.0
            feasibility = max(float(np.max(np.abs(dual))) / scale_d, float(np.max(np.abs(primal))))
            if max(feasibility, float(np.max(complementarity)) / scale_d) <= tolerance:
                return IpmResult(y, s, z, True, "Solve_Succeeded", iteration)
            if iteration == max_iterations:
                break
            # The barrier update (possibly several in one iteration, as IPOPT).
            while mu > tolerance / 10.0 and (
                max(feasibility, float(np.max(np.abs(complementarity - mu))) / scale_d)
                <= 10.0 * mu
            ):
                mu = max(tolerance / 10.0, min(0.2 * mu, mu**1.5))
            sigma = z / s
            rhs = -dual - jac.T @ (z - mu / s + sigma * primal)
            matrix = hess + jac.T @ (sigma[:, None] * jac)
            dy, delta = _solve_positive_definite(matrix, rhs, delta)
            if dy is None:
                return IpmResult(y, s, z, False, "Inertia_Correction_Failed", iteration)
            ds = jac @ dy + primal
            dz = -(z - mu / s) - sigma * ds
            tau = max(0.99, 1.0 - mu)
            alpha_primal = _fraction_to_boundary(s, ds, tau)
            alpha_dual = _fraction_to_boundary(z, dz, tau)
            y = y + alpha_primal * dy
            s = s + alpha_primal * ds
            z = z + alpha_dual * dz
            # IPOPT's safeguard: keep z within a factor 1e10 of mu / s.
            z = np.clip(z, mu / (1e10 * s), 1e10 * mu / s)
        return IpmResult(y, s, z, False, status, max_iterations)


def _fraction_to_boundary(value: np.ndarray, step: np.ndarray, tau: float) -> float:
    """The largest ``alpha`` in (0, 1] with ``value + alpha step >= (1 - tau) value``."""
    # value > 0: value + alpha step >= (1 - tau) value  <=>  alpha (-step / value) <= tau.
    ratio = float(np.max(-step / value))
    return 1.0 if ratio <= tau else tau / ratio


def _solve_positive_definite(
    matrix: np.ndarray, rhs: np.ndarray, last_delta: float
) -> tuple[np.ndarray | None, float]:
    """Solve ``(matrix + delta I) x = rhs`` with IPOPT's inertia correction: ``delta`` 0 if the
    matrix is positive definite, else from ``last_delta / 3`` (or 1e-4) growing 8-fold (100-fold
    the first time) until it is. Returns the solution (None if no delta up to 1e20 works) and
    the delta used."""
    identity = np.eye(matrix.shape[0])
    delta = 0.0
    for _ in range(60):
        _, solution, info = lapack.dposv(matrix + delta * identity, rhs)
        if info == 0:
            return solution, delta
        if delta == 0.0:
            delta = 1e-4 if last_delta == 0.0 else max(1e-20, last_delta / 3.0)
        else:
            delta *= 100.0 if last_delta == 0.0 else 8.0
        if delta > 1e20:
            break
    return None, delta
