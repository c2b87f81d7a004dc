"""The knee extensor's reduced 6-variable NLP and a small local SQP for its warm solves.

For the knee extensor (massless equal links ``l``, foot directly below the hip, knee-behind
branch ``q_knee > 0``) the node equalities eq. 2.9 / 2.10 have the explicit solution

* ``q_knee = 2 acos(z / 2l)``, ``q_hip = -pi/2 - q_knee / 2`` (:func:`knee_extensor_pose`);
* ``qdot_knee = -zdot / (l sin(q_knee/2))``, ``qdot_hip = -qdot_knee / 2``
  (``J(q) qdot = [0, -zdot]``);
* ``tau_hip = 0``, ``tau_knee = -l sin(q_knee/2) F_z`` (``tau = -J^T [0, F_z]``),

with ``sin(q_knee/2) = sqrt(1 - (z/2l)^2)``. So every bound of the full NLP becomes an explicit
constraint on ``y = [z0, alpha_1..4, T_st]`` (scaled by :data:`VARIABLE_SCALE`): the joint
boxes a height range at every node, ``|qdot_knee| <= omega_max`` (the hip turns half as fast),
``tau_knee <= tau_max`` (with ``F_z >= 0``, the other side and the zero hip torque hold), the
unilateral contact and the upward take-off. The optimum is the full NLP's
(``docs/optimiser.md``, "The SQP solver").

:class:`ReducedSqp` solves it from a nearby start by a full-step SQP with the exact Hessian of
the Lagrangian and the active-set QP ``daqp``. The QP needs a positive definite Hessian; the
Lagrangian's is indefinite (the objective ``-v_to^2 / 2g`` is concave), but at a strict local
optimum it is positive definite on the null space of the active constraints, so
``B = H + rho J_A^T J_A`` (``A`` the constraints active in the previous QP) is positive definite
for a large enough ``rho`` and gives the same QP step as ``H`` once ``A`` is the right set
(``J_A d`` is fixed there): Newton's local quadratic convergence is kept. No globalisation: a
run that does not converge within a few iterations is reported as failed, and the caller falls
back to the reference IPOPT.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from qddleg_core import GRAVITY_M_S2, bezier

SQP_MAX_ITERATIONS = 15
"""A warm SQP run that has not converged after this many iterations fails (then IPOPT)."""

SQP_STEP_TOLERANCE = 1e-8
"""Convergence: the largest scaled step component."""

SQP_FEASIBILITY_TOLERANCE = 1e-9
"""Convergence: the largest (scaled) constraint violation."""


def reduced_bounds(
    config: Any, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``lbg, ubg, lbx, ubx`` of the reduced NLP (rows: ``z[1:]`` in the height range, the
    knee speed and torque rows, ``F_z >= 0`` inside, ``zdot(T_st) >= 0``; variables scaled)."""
    n = config.node_count
    z_low, z_high = ReducedSqp.height_range(config)
    lbg = np.concatenate(
        [np.full(n - 1, z_low), -np.ones(n), np.full(n, -np.inf), np.zeros(n - 2), [0.0]]
    )
    ubg = np.concatenate(
        [np.full(n - 1, z_high), np.ones(n), np.ones(n), np.full(n - 2, np.inf), [np.inf]]
    )
    lbx = np.array([z_low, -np.inf, -np.inf, -np.inf, -np.inf, config.stance_time_min_s])
    ubx = np.array([z_high, np.inf, np.inf, np.inf, np.inf, config.stance_time_max_s])
    return lbg, ubg, lbx / scale, ubx / scale


@dataclass(frozen=True, eq=False)
class SqpResult:
    """One SQP run: scaled solution, multipliers, status, iterations."""

    y: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    success: bool
    status: str
    iterations: int


class ReducedSqp:
    """The reduced NLP of a :class:`KneeExtensorOptimiser` and its warm SQP.

    Args:
        optimiser: The full optimiser (its config, node times and Bezier algebra).
    """

    def __init__(self, optimiser: Any) -> None:
        c = optimiser.config
        n = c.node_count
        length = c.link_length_m
        self.scale = np.array([0.1, c.weight_n, c.weight_n, c.weight_n, c.weight_n, 0.1])
        y = ca.SX.sym("y", 6)
        p = ca.SX.sym("p", 2)  # [tau_max, omega_max]
        x = ca.DM(self.scale) * y
        force_c, velocity_c, position_c = optimiser.trajectory_coefficients(x[0], x[1:5], x[5])
        s = optimiser._s
        z = ca.DM(bezier.bernstein_basis(7, s)) @ position_c
        zd = ca.DM(bezier.bernstein_basis(6, s)) @ velocity_c
        fz = ca.DM(bezier.bernstein_basis(5, s)) @ force_c
        # sin(q_knee / 2); the floor only keeps trial points beyond the straight leg finite.
        half_sin = ca.sqrt(ca.fmax(1.0 - (z / (2.0 * length)) ** 2, 1e-12))
        tau_max, omega_max = p[0], p[1]
        h_max = z[-1] + zd[-1] ** 2 / (2.0 * GRAVITY_M_S2)
        g = ca.vertcat(
            z[1:],  # z[0] = z0 is a variable bound
            zd / (omega_max * length * half_sin),  # -qdot_knee / omega_max
            length * half_sin * fz / tau_max,  # -tau_knee / tau_max
            fz[1 : n - 1] / c.weight_n,
            zd[n - 1],
        )
        self.constraint_count = int(g.shape[0])
        self.lbg, self.ubg, self.lbx, self.ubx = reduced_bounds(c, self.scale)
        lam = ca.SX.sym("lam", self.constraint_count)
        f = -h_max
        lagrangian = f + ca.dot(lam, g)
        hessian = ca.hessian(lagrangian, y)[0]
        self._eval = ca.Function(
            "reduced_eval",
            [y, p, lam],
            [ca.gradient(f, y), g, ca.jacobian(g, y), hessian],
        )
        self.nodes = ca.Function("reduced_nodes", [y], [z, zd, fz, -length * half_sin * fz, h_max])
        qp = {"h": ca.Sparsity.dense(6, 6), "a": ca.Sparsity.dense(self.constraint_count, 6)}
        self._qp = ca.conic(
            "reduced_qp", "daqp", qp, {"error_on_fail": False, "print_problem": False}
        )
        self._zeros_g = np.zeros(self.constraint_count)

    @staticmethod
    def height_range(config: Any) -> tuple[float, float]:
        """The hip heights the joint boxes allow with the foot below the hip (m).

        ``z = 2 l cos(q_knee/2)`` with the knee in its box (``knee_upper_rad`` includes the
        crouch) and ``q_hip = -pi/2 - q_knee/2`` in the hip box.
        """
        knee_low = max(
            config.knee_position_min_rad, -2.0 * (config.hip_position_max_rad + math.pi / 2)
        )
        knee_high = min(config.knee_upper_rad, -2.0 * (config.hip_position_min_rad + math.pi / 2))
        two_l = 2.0 * config.link_length_m
        return two_l * math.cos(knee_high / 2.0), two_l * math.cos(knee_low / 2.0)

    def to_scaled(self, x: np.ndarray) -> np.ndarray:
        """Scaled reduced variables of a (full or reduced) decision vector."""
        return np.asarray(x, dtype=float)[:6] / self.scale

    def joints(self, y: np.ndarray, length_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Node joint angles and speeds ``(N x 2, N x 2)`` of scaled ``y`` (closed form of
        :func:`~qddleg_core.kinematics.knee_extensor_pose` and ``J^-1 [0, -zdot]``)."""
        z, zd = (np.asarray(v).reshape(-1) for v in self.nodes(y)[:2])
        ratio = np.clip(z / (2.0 * length_m), -1.0, 1.0)
        knee = 2.0 * np.arccos(ratio)
        knee_speed = -zd / (length_m * np.sqrt(1.0 - ratio**2))
        q = np.column_stack([-math.pi / 2.0 - knee / 2.0, knee])
        qd = np.column_stack([-knee_speed / 2.0, knee_speed])
        return q, qd

    def solve(
        self,
        y0: np.ndarray,
        params: np.ndarray,
        lam_x0: np.ndarray | None = None,
        lam_g0: np.ndarray | None = None,
    ) -> SqpResult:
        """Full-step SQP from ``y0`` (scaled) with multipliers (zeros if unknown)."""
        y = np.clip(np.array(y0, dtype=float), self.lbx, self.ubx)
        lam_x = np.zeros(6) if lam_x0 is None else np.array(lam_x0, dtype=float)
        lam_g = self._zeros_g.copy() if lam_g0 is None else np.array(lam_g0, dtype=float)
        last_step = math.inf
        for iteration in range(SQP_MAX_ITERATIONS + 1):
            grad, g, jac, hess = self._eval(y, params, lam_g)
            grad, g = np.asarray(grad).reshape(-1), np.asarray(g).reshape(-1)
            jac, hess = np.asarray(jac), np.asarray(hess)
            violation = max(float(np.max(self.lbg - g)), float(np.max(g - self.ubg)), 0.0)
            if not (np.all(np.isfinite(hess)) and np.all(np.isfinite(jac)) and violation < 1e3):
                return SqpResult(y, lam_x, lam_g, False, "Non_Finite_Evaluation", iteration)
            # The QP step is Newton's (module doc): once it is this small and the point is
            # feasible, the KKT residual is of the step's order.
            if last_step <= SQP_STEP_TOLERANCE and violation <= SQP_FEASIBILITY_TOLERANCE:
                return SqpResult(y, lam_x, lam_g, True, "Solve_Succeeded", iteration)
            if iteration == SQP_MAX_ITERATIONS:
                break
            result = self._qp(
                h=self._convexify(hess, jac, lam_g, lam_x),
                g=grad,
                a=jac,
                lba=self.lbg - g,
                uba=self.ubg - g,
                lbx=self.lbx - y,
                ubx=self.ubx - y,
            )
            if not self._qp.stats().get("success", False):
                return SqpResult(y, lam_x, lam_g, False, "QP_Failed", iteration + 1)
            step = np.asarray(result["x"]).reshape(-1)
            lam_g = np.asarray(result["lam_a"]).reshape(-1)
            lam_x = np.asarray(result["lam_x"]).reshape(-1)
            y = np.clip(y + step, self.lbx, self.ubx)
            last_step = float(np.max(np.abs(step)))
        return SqpResult(y, lam_x, lam_g, False, "Maximum_Iterations_Exceeded", SQP_MAX_ITERATIONS)

    @staticmethod
    def _convexify(
        hess: np.ndarray, jac: np.ndarray, lam_g: np.ndarray, lam_x: np.ndarray
    ) -> np.ndarray:
        """``H + rho J_A^T J_A`` positive definite (module doc); eigenvalue clipping if no
        ``rho`` up to 1e8 suffices (no or wrong active set: away from the solution)."""
        active = jac[lam_g != 0.0]
        gram = active.T @ active
        bounds = np.diag((lam_x != 0.0).astype(float))
        gram = gram + bounds
        scale = max(1.0, float(np.max(np.abs(hess))))
        for rho in (0.0, 1e-2, 1.0, 1e2, 1e4, 1e6, 1e8):
            candidate = hess + (rho * scale) * gram
            try:
                np.linalg.cholesky(candidate)
            except np.linalg.LinAlgError:
                continue
            return candidate
        values, vectors = np.linalg.eigh(hess)
        floor = 1e-6 * scale
        clipped = np.maximum(np.abs(values), floor)
        return (vectors * clipped) @ vectors.T
