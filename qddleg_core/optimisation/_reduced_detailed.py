"""The detailed leg's jump NLP reduced to its 6 trajectory variables, for the interior point of
:mod:`._reduced_ipm` (``DetailedLegOptimiser(solver="reduced_ipm")``, issue 13).

**Why it reduces.** In the full NLP of :mod:`.detailed_leg` the node joint angles and speeds
are decision variables tied to the centre-of-mass trajectory by equalities (foot at
``x = foot_offset_x_m``, ``hip height + c_z(q) = z_com``, and their time derivatives). On the
one branch the leg stands on (foot below the hip), those equalities fix the joints: for a knee
angle ``q_k`` the two-link reach ``r(q_k)`` and the foot's offset give the hip angle and hip
height in closed form (``q_h = atan2(-h, x_off) - atan2(l2 sin q_k, l1 + l2 cos q_k)``,
``h = sqrt(r^2 - x_off^2)``), so ``z_com = Phi(q_k)`` is a scalar function of the knee angle.
Per node the knee angle solves ``Phi(q_k) = z_com`` (Newton, from the previous iterate's
angle); speeds and accelerations follow by the chain rule (``q_k' = z' / Phi'``,
``q_k'' = (z'' - Phi'' q_k'^2) / Phi'``), the torques by the same inverse dynamics. Every row of
the full NLP is then a function of the node's ``v = (z_com, z_com', z_com'', F_z)``, and those
are affine in ``[z_com0, alpha]`` and polynomial in ``T_st`` (the Bezier integrals): the
reduced NLP has 6 variables ``y = [z_com0, alpha_1..4, T_st] / scale`` and the full NLP's
inequality rows, nothing else.

**Derivatives.** One CasADi function of a node (built once, mapped over the nodes: one call
per evaluation) gives the node's rows, their Jacobian in ``v`` and the Hessian in ``v`` of the
node's part of the Lagrangian, with ``d/dz = (1 / Phi') d/dq_k`` (the implicit function
theorem). numpy chains them to ``y``: ``H = sum_k G_k^T H_k G_k + w_z,k d2z_k + w_z',k d2z'_k``
with ``G_k`` the node's ``dv/dy``. ``test_reduced_detailed.py`` checks the rows, gradient,
Jacobian and Hessian against finite differences and the full NLP.

The cold solves, the target solves and the fallback of a failed warm run stay the reference
IPOPT's (:class:`~.detailed_leg.DetailedLegOptimiser`).
"""

from __future__ import annotations

import math
from typing import Any, cast

import casadi as ca
import numpy as np

from qddleg_core import GRAVITY_M_S2, bezier
from qddleg_core.optimisation._reduced_ipm import ReducedEvaluation

ROWS_PER_NODE = 9
"""Per node, in this order: hip torque / peak, (hip torque + slope omega) / stall, hip speed /
speed limit, the same three of the knee, hip angle, knee angle, (hip height - lowest) /
highest."""

NEWTON_STEPS = 4
"""Newton steps on ``Phi(q_k) = z_com`` per call of the unrolled solve (repeated until the
residual is below :data:`NEWTON_TOLERANCE_M`)."""

NEWTON_TOLERANCE_M = 1e-13

_FORCE_ORDER = 5

_R = ROWS_PER_NODE
_PACKED = {  # rows of the node function's packed output (per node, one column each)
    "rows": slice(0, _R),
    "rows_jac_v": slice(_R, 5 * _R),  # vec (column-major) of the R x 4 Jacobian in v
    "height": slice(5 * _R, 5 * _R + 1),
    "height_grad_v": slice(5 * _R + 1, 5 * _R + 5),
    "lagrangian_grad_v": slice(5 * _R + 5, 5 * _R + 9),
    "lagrangian_hess_v": slice(5 * _R + 9, 5 * _R + 25),  # vec of the 4 x 4 Hessian
    "q_hip": slice(5 * _R + 25, 5 * _R + 26),
    "qd_hip": slice(5 * _R + 26, 5 * _R + 27),
    "qd_knee": slice(5 * _R + 27, 5 * _R + 28),
    "q_knee": slice(5 * _R + 28, 5 * _R + 29),
    "residual": slice(5 * _R + 29, 5 * _R + 30),
}


class ReducedDetailedLegModel:
    """The detailed leg's reduced NLP (module doc), evaluated for :class:`ReducedInteriorPoint`.

    Args:
        optimiser: The full :class:`~.detailed_leg.DetailedLegOptimiser` (leg, dynamics,
            config, bounds).
    """

    def __init__(self, optimiser: Any) -> None:
        leg = optimiser.leg
        dyn = optimiser.dynamics
        n = optimiser.node_count
        self.node_count = n
        mass = optimiser.total_mass_kg
        weight = optimiser.weight_n
        self.weight_n = weight
        self.scale = np.array([0.1, weight, weight, weight, weight, 0.1])
        l1, l2 = leg.thigh.length_m, leg.shank.length_m
        x_off = optimiser.offset_x_m

        # --- the node function --------------------------------------------------------------
        knee = ca.SX.sym("q_knee")
        zd, zdd, fz = ca.SX.sym("zd"), ca.SX.sym("zdd"), ca.SX.sym("fz")
        gr = ca.SX.sym("gr")
        limits = ca.SX.sym("limits", 8)  # hip: peak stall slope speed, knee: the same
        lam = ca.SX.sym("lam", ROWS_PER_NODE)
        weight_h = ca.SX.sym("weight_h")
        reach_sq = l1**2 + l2**2 + 2.0 * l1 * l2 * ca.cos(knee)
        height = ca.sqrt(reach_sq - x_off**2)
        hip = ca.atan2(-height, x_off) - ca.atan2(l2 * ca.sin(knee), l1 + l2 * ca.cos(knee))
        q = ca.vertcat(hip, knee)
        com = height + dyn.com_offset(q)
        phi_1 = ca.jacobian(com, knee)
        phi_2 = ca.jacobian(phi_1, knee)
        knee_d = zd / phi_1
        knee_dd = (zdd - phi_2 * knee_d**2) / phi_1
        hip_1, height_1 = ca.jacobian(hip, knee), ca.jacobian(height, knee)
        hip_2, height_2 = ca.jacobian(hip_1, knee), ca.jacobian(height_1, knee)
        hip_d = hip_1 * knee_d
        big_q = ca.vertcat(height, hip, knee)
        big_qd = ca.vertcat(height_1 * knee_d, hip_d, knee_d)
        big_qdd = ca.vertcat(
            height_2 * knee_d**2 + height_1 * knee_dd,
            hip_2 * knee_d**2 + hip_1 * knee_dd,
            knee_dd,
        )
        generalised = dyn.inverse_dynamics(big_q, big_qd, big_qdd, gr)
        q_symbol = ca.SX.sym("q", 2)
        foot_jac = ca.Function(
            "foot_jacobian", [q_symbol], [ca.jacobian(dyn.foot(q_symbol), q_symbol)]
        )(q)
        tau = generalised[1:3] - foot_jac.T @ ca.vertcat(0.0, fz)
        omega = ca.vertcat(hip_d, knee_d)
        rows = []
        for j in range(2):
            peak, stall, slope, speed = (limits[4 * j + i] for i in range(4))
            rows += [tau[j] / peak, (tau[j] + slope * omega[j]) / stall, omega[j] / speed]
        rows += [hip, knee, (height - optimiser.min_height_m) / optimiser.max_height_m]
        row_vector = ca.vertcat(*rows)

        def grad_v(expr: Any) -> Any:
            """The row gradient of ``expr`` in ``v = (z, zd, zdd, fz)``: d/dz = d/dq_k / Phi'."""
            return ca.horzcat(
                ca.jacobian(expr, knee) / phi_1,
                ca.jacobian(expr, zd),
                ca.jacobian(expr, zdd),
                ca.jacobian(expr, fz),
            )

        lagrangian = ca.dot(lam, row_vector) + weight_h * height
        lagrangian_grad = grad_v(lagrangian)  # 1 x 4
        hessian = grad_v(lagrangian_grad.T)  # 4 x 4
        node = ca.Function(
            "reduced_node_at",
            [knee, zd, zdd, fz, gr, limits, lam, weight_h],
            [ca.vertcat(row_vector, ca.vec(grad_v(row_vector)), height, grad_v(height).T,
                        lagrangian_grad.T, ca.vec(hessian), hip, hip_d, knee_d)],
        )
        # The node's knee angle by Newton on Phi(q_k) = z from a guess (unrolled), then
        # everything at that angle: one call of the mapped function per evaluation.
        guess, target = ca.SX.sym("q_knee_guess"), ca.SX.sym("z")
        phi = ca.Function("phi", [knee], [com, phi_1])
        iterate = guess
        for _ in range(NEWTON_STEPS):
            value, slope_ = phi(iterate)
            iterate = iterate - (value - target) / slope_
        self.node_function = ca.Function(
            "reduced_node",
            [guess, target, zd, zdd, fz, gr, limits, lam, weight_h],
            [ca.densify(ca.vertcat(node(iterate, zd, zdd, fz, gr, limits, lam, weight_h),
                                   iterate, phi(iterate)[0] - target))],
            ["q_knee_guess", "z", "zd", "zdd", "fz", "gr", "limits", "lam", "weight_h"],
            ["packed"],  # _PACKED's slices, then q_knee and the Newton residual (m)
            {"cse": True},
        )
        # Mapped over the nodes, gear ratio and limits shared; called through a buffer (the
        # arrays below, bound once): a plain call's DM outputs cost more to convert than the
        # evaluation itself.
        self._node = self.node_function.map("reduced_nodes", "serial", n, [5, 6], [])
        self._inputs = [np.zeros(n) for _ in range(5)] + [
            np.zeros(1), np.zeros(8), np.zeros(ROWS_PER_NODE * n), np.zeros(n)
        ]
        self._packed = np.zeros(n * self.node_function.size1_out(0))
        buffer, self._trigger = self._node.buffer()
        self._buffer = cast(Any, buffer)  # casadi's stubs give set_arg a size; it takes a buffer
        for index, array in enumerate(self._inputs):
            self._buffer.set_arg(index, array.data)
        self._buffer.set_res(0, self._packed.data)

        # --- the node values as functions of y (the knee extensor's reduced model's maps) ---
        s = optimiser._s
        unit_velocity = bezier.integration_matrix(_FORCE_ORDER, 1.0)
        unit_position = bezier.integration_matrix(_FORCE_ORDER + 1, 1.0)
        position = bezier.bernstein_basis(_FORCE_ORDER + 2, s) @ unit_position @ unit_velocity
        velocity = bezier.bernstein_basis(_FORCE_ORDER + 1, s) @ unit_velocity
        force = bezier.bernstein_basis(_FORCE_ORDER, s)
        acceleration0 = np.full(_FORCE_ORDER + 1, -GRAVITY_M_S2)
        acceleration0[0] = weight / mass - GRAVITY_M_S2
        self._p_a0 = position @ acceleration0
        self._p_alpha = position[:, 1:5] * (weight / mass)
        self._v_a0 = velocity @ acceleration0
        self._v_alpha = velocity[:, 1:5] * (weight / mass)
        self._a0 = force @ acceleration0
        self._a_alpha = force[:, 1:5] * (weight / mass)
        self._f0 = force[:, 0] * weight
        self._f_alpha = force[:, 1:5] * weight
        # dv/dy per node (n x 4 x 6): the constant parts.
        self._grad_template = np.zeros((n, 4, 6))
        self._grad_template[:, 0, 0] = 0.1
        self._grad_template[:, 2, 1:5] = self._a_alpha
        self._grad_template[:, 3, 1:5] = self._f_alpha

        # --- bounds (the full NLP's inequality rows) ------------------------------------------
        per_node_lower = [-1.0] * 6 + [optimiser.hip_bounds[0], optimiser.knee_bounds[0], 0.0]
        per_node_upper = [1.0] * 6 + [optimiser.hip_bounds[1], optimiser.knee_bounds[1], math.inf]
        self.lbg = np.concatenate([np.repeat(per_node_lower, n), np.zeros(n - 2), [0.0]])
        self.ubg = np.concatenate([np.repeat(per_node_upper, n), np.full(n - 1, math.inf)])
        self.row_count = int(self.lbg.size)
        lbx = np.full(6, -math.inf)
        ubx = np.full(6, math.inf)
        lbx[0], ubx[0] = -optimiser.max_height_m, 2.0 * optimiser.max_height_m
        lbx[5] = optimiser.config.stance_time_min_s
        ubx[5] = optimiser.config.stance_time_max_s
        self.lbx, self.ubx = lbx / self.scale, ubx / self.scale
        self._knee_guess: np.ndarray | None = None

    def lagrange_multipliers_of_full(
        self, lam_x: np.ndarray, lam_g: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """This model's row and (scaled) variable multipliers from the full NLP's IPOPT
        multipliers (:class:`~.detailed_leg.DetailedLegOptimiser`'s row groups: 4 N node
        equalities, the 6 N actuator rows, N - 2 force rows, N height rows, the take-off and
        the apex row; the joints' box is on its variables). At a solution of both they are
        the same multipliers: the rows are the same functions on the equalities' manifold."""
        n = self.node_count
        actuator = lam_g[4 * n : 10 * n]
        force = lam_g[10 * n : 11 * n - 2]
        height = lam_g[11 * n - 2 : 12 * n - 2]
        take_off = lam_g[12 * n - 2 : 12 * n - 1]
        rows = np.concatenate([actuator, lam_x[6 : 6 + 2 * n : 2], lam_x[7 : 6 + 2 * n : 2],
                               height, force, take_off])
        return rows, lam_x[:6] * self.scale

    # --- node values ------------------------------------------------------------------

    def set_knee_guess(self, knee_rad: np.ndarray) -> None:
        """The nodes' knee angles to start the Newton solve from (the warm start's joints)."""
        self._knee_guess = np.array(knee_rad, dtype=float).reshape(-1)

    def node_values(self, y: np.ndarray) -> tuple[np.ndarray, ...]:
        """``z_com, z_com', z_com'', F_z`` at the nodes and ``u, v`` (``z = z0 + T^2 u``,
        ``z' = T v``) of scaled ``y``."""
        alpha = y[1:5]
        stance = 0.1 * y[5]
        u = self._p_a0 + self._p_alpha @ alpha
        v = self._v_a0 + self._v_alpha @ alpha
        z = 0.1 * y[0] + stance**2 * u
        zdd = self._a0 + self._a_alpha @ alpha
        return z, stance * v, zdd, self._f0 + self._f_alpha @ alpha, u, v

    def _node_outputs(
        self, y: np.ndarray, params: np.ndarray, row_multipliers: np.ndarray | None
    ) -> dict[str, np.ndarray] | None:
        """The packed node outputs (:data:`_PACKED`, each ``k x N``) and the node values
        ``z, zd, zdd, fz, u, v``; None if the knee angles do not converge (a height the leg
        cannot reach on its branch)."""
        if self._knee_guess is None:
            raise RuntimeError("set_knee_guess first")
        n = self.node_count
        z, zd, zdd, fz, u, v = self.node_values(y)
        guess, heights, speeds, accelerations, forces, ratio, limits, lam, weight_h = (
            self._inputs
        )
        np.copyto(heights, z)
        np.copyto(speeds, zd)
        np.copyto(accelerations, zdd)
        np.copyto(forces, fz)
        ratio[0] = params[0]
        np.copyto(limits, params[1:9])
        if row_multipliers is None:
            lam.fill(0.0)
        else:  # the rows are grouped by kind, the function's input by node
            np.copyto(lam.reshape(n, ROWS_PER_NODE),
                      row_multipliers[: ROWS_PER_NODE * n].reshape(ROWS_PER_NODE, n).T)
        weight_h.fill(0.0)
        weight_h[-1] = -1.0  # the objective -(h_N + zd_N^2 / 2g): its h part
        np.copyto(guess, self._knee_guess)
        for _ in range(4):  # NEWTON_STEPS more each time the residual is not yet small
            self._trigger()
            packed = self._packed.reshape(n, -1).T
            if not np.all(np.isfinite(packed)):
                return None
            knee = packed[_PACKED["q_knee"]][0]
            residual = packed[_PACKED["residual"]][0]
            if float(np.max(np.abs(residual))) <= NEWTON_TOLERANCE_M:
                self._knee_guess = knee.copy()
                outputs = {name: packed[rows].copy() for name, rows in _PACKED.items()}
                outputs.update(z=z, zd=zd, zdd=zdd, fz=fz, u=u, v=v)
                return outputs
            np.copyto(guess, knee)
        return None

    def joints(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Node joint angles and speeds ``(N x 2, N x 2)`` of scaled ``y`` (hip, knee)."""
        outputs = self._node_outputs(y, np.ones(9), None)
        if outputs is None:
            raise ValueError("the trajectory leaves the leg's reach")
        q = np.column_stack([outputs["q_hip"][0], outputs["q_knee"][0]])
        return q, np.column_stack([outputs["qd_hip"][0], outputs["qd_knee"][0]])

    def h_max(self, y: np.ndarray) -> float:
        """The objective's apex ``h_N + z_com'(T)^2 / 2g`` (m) of scaled ``y``."""
        outputs = self._node_outputs(y, np.ones(9), None)
        if outputs is None:
            return math.nan
        return float(outputs["height"][0, -1] + outputs["zd"][-1] ** 2 / (2.0 * GRAVITY_M_S2))

    # --- derivatives --------------------------------------------------------------------

    def evaluate(
        self, y: np.ndarray, params: np.ndarray, row_multipliers: np.ndarray | None
    ) -> tuple[ReducedEvaluation, np.ndarray | None]:
        """Objective ``-h_max``, rows, gradient, Jacobian and (with ``row_multipliers``) the
        Hessian of ``f + lam^T g`` at scaled ``y`` and the full NLP's ``params`` (gear ratio,
        then peak, stall, slope and speed of hip and knee). Off the leg's reach (no knee angle
        for a node's height) every value is NaN."""
        n = self.node_count
        outputs = self._node_outputs(y, params, row_multipliers)
        if outputs is None:
            nan_rows = np.full(self.row_count, math.nan)
            evaluation = ReducedEvaluation(math.nan, np.full(6, math.nan), nan_rows,
                                           np.full((self.row_count, 6), math.nan))
            return evaluation, (None if row_multipliers is None else np.full((6, 6), math.nan))
        zd, fz, u, v = outputs["zd"], outputs["fz"], outputs["u"], outputs["v"]
        stance = 0.1 * y[5]
        grad = self._grad_template.copy()  # n x 4 x 6: dv/dy
        grad[:, 0, 1:5] = stance**2 * self._p_alpha
        grad[:, 0, 5] = 0.2 * stance * u
        grad[:, 1, 1:5] = stance * self._v_alpha
        grad[:, 1, 5] = 0.1 * v
        # the packed Jacobian: vec(R x 4) per node column: [v, row, node] -> [node, row, v]
        jac_v = outputs["rows_jac_v"].reshape(4, ROWS_PER_NODE, n).transpose(2, 1, 0)
        node_jac = np.einsum("nrv,nvy->rny", jac_v, grad).reshape(ROWS_PER_NODE * n, 6)
        grad_zd_last = grad[-1, 1]
        jac = np.concatenate([node_jac, grad[1 : n - 1, 3] / self.weight_n, grad_zd_last[None]])
        all_rows = np.concatenate(
            [outputs["rows"].reshape(-1), fz[1 : n - 1] / self.weight_n, zd[-1:]]
        )
        height_last = float(outputs["height"][0, -1])
        dh_last = outputs["height_grad_v"][:, -1] @ grad[-1]
        h_max = height_last + zd[-1] ** 2 / (2.0 * GRAVITY_M_S2)
        gradient = -(dh_last + (zd[-1] / GRAVITY_M_S2) * grad_zd_last)
        evaluation = ReducedEvaluation(-h_max, gradient, all_rows, jac)
        if row_multipliers is None:
            return evaluation, None
        lam_take_off = float(row_multipliers[-1])
        hess_v = outputs["lagrangian_hess_v"].reshape(4, 4, n).transpose(2, 1, 0)  # n x 4 x 4
        hess = np.einsum("nvy,nvw,nwx->yx", grad, hess_v, grad)
        hess -= np.outer(grad_zd_last, grad_zd_last) * (1.0 / GRAVITY_M_S2)
        # Second derivatives of the node values: z_TT = 0.02 u, z_Talpha = 0.2 T P_alpha,
        # zd_Talpha = 0.1 V_alpha; weighted by the Lagrangian's first derivatives in z and zd.
        w_z = outputs["lagrangian_grad_v"][0]
        w_zd = outputs["lagrangian_grad_v"][1].copy()
        w_zd[-1] += lam_take_off - zd[-1] / GRAVITY_M_S2
        hess[5, 5] += 0.02 * float(w_z @ u)
        mixed = 0.2 * stance * (w_z @ self._p_alpha) + 0.1 * (w_zd @ self._v_alpha)
        hess[5, 1:5] += mixed
        hess[1:5, 5] += mixed
        return evaluation, hess
