"""The knee-extensor NLP of :mod:`.knee_extensor` solved with scipy's SLSQP (a second reference).

Same decision vector, same Bezier maps, same constraints and objective (eq. 2.6-2.10 plus the
documented extra bounds, the upward take-off among them), written independently in numpy with
analytic Jacobians; no CasADi.
SLSQP works on the decision vector divided by fixed scales (z0 / 0.1 m, alpha / 4 M g,
T / 0.1 s, q / 1 rad, qdot / 10 rad/s), which leaves the problem unchanged.
Used by the tests (a second implementation must reach the same optimum) and by the benchmark.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import minimize

from qddleg_core import GRAVITY_M_S2, bezier
from qddleg_core.kinematics import foot_jacobian, knee_extensor_pose
from qddleg_core.optimisation._plan import plan_from_solution
from qddleg_core.optimisation.knee_extensor import (
    DENSE_TORQUE_POINTS_PER_INTERVAL,
    FORCE_ORDER,
    KneeExtensorConfig,
    dense_unit_times,
    validate_limits,
)
from qddleg_core.plan import JumpPlan


class SlsqpKneeExtensor:
    """Knee-extensor jump NLP with ``scipy.optimize.minimize(method="SLSQP")``.

    Args:
        config: The same validated config the CasADi optimiser takes.
        dense_torque_bound: Enforce the knee-torque bound between the nodes too, as
            ``KneeExtensorOptimiser(dense_torque_bound=True)``.
    """

    def __init__(
        self, config: KneeExtensorConfig | None = None, dense_torque_bound: bool = False
    ) -> None:
        self.config = config if config is not None else KneeExtensorConfig()
        self.dense_torque_bound = bool(dense_torque_bound)
        c = self.config
        n = c.node_count
        self.n = n
        s = np.linspace(0.0, 1.0, n)
        self._s = s
        b5 = bezier.bernstein_basis(FORCE_ORDER, s)
        b6 = bezier.bernstein_basis(FORCE_ORDER + 1, s)
        b7 = bezier.bernstein_basis(FORCE_ORDER + 2, s)
        i6 = bezier.integration_matrix(FORCE_ORDER, 1.0)
        i7 = bezier.integration_matrix(FORCE_ORDER + 1, 1.0)
        self._b5 = b5
        # The knee-torque bound between the nodes, as the CasADi NLP's ``tau_knee_dense``.
        dense = dense_unit_times(n, DENSE_TORQUE_POINTS_PER_INTERVAL)
        self._dense_b5 = bezier.bernstein_basis(FORCE_ORDER, dense)
        self._dense_pos_map = bezier.bernstein_basis(FORCE_ORDER + 2, dense) @ i7 @ i6
        self._vel_map = b6 @ i6  # zd = T * vel_map @ acc
        self._pos_map = b7 @ i7 @ i6  # z = z0 + T^2 * pos_map @ acc
        select = np.zeros((FORCE_ORDER + 1, 4))
        select[1:5, :] = np.eye(4)
        self._select = select
        self._force0 = np.zeros(FORCE_ORDER + 1)
        self._force0[0] = c.weight_n
        self.scale = np.concatenate(
            [[0.1], np.full(4, 4.0 * c.weight_n), [0.1], np.ones(2 * n), np.full(2 * n, 10.0)]
        )
        lower = np.full(6 + 4 * n, -np.inf)
        upper = np.full(6 + 4 * n, np.inf)
        lower[0], upper[0] = c.min_height_m, c.max_height_m
        lower[5], upper[5] = c.stance_time_min_s, c.stance_time_max_s
        lower[6 : 6 + 2 * n] = np.tile([c.hip_position_min_rad, c.knee_position_min_rad], n)
        upper[6 : 6 + 2 * n] = np.tile([c.hip_position_max_rad, c.knee_upper_rad], n)
        self.lower, self.upper = lower, upper
        self._previous: np.ndarray | None = None

    # --- model --------------------------------------------------------------------------

    def _split(self, x: np.ndarray):
        n = self.n
        z0, alpha, stance = x[0], x[1:5], x[5]
        q = x[6 : 6 + 2 * n].reshape(n, 2)
        qd = x[6 + 2 * n :].reshape(n, 2)
        return z0, alpha, stance, q, qd

    def _states(self, x: np.ndarray):
        c = self.config
        z0, alpha, stance, q, qd = self._split(x)
        force_c = self._force0 + self._select @ alpha
        acc = force_c / c.body_mass_kg - GRAVITY_M_S2
        z = z0 + stance**2 * (self._pos_map @ acc)
        zd = stance * (self._vel_map @ acc)
        fz = self._b5 @ force_c
        return z, zd, fz, acc, q, qd, stance

    def _state_jacobians(self, acc: np.ndarray, stance: float):
        """d(z, zd, F)/d(z0, alpha, T): three N x 6 blocks."""
        n, m = self.n, self.config.body_mass_kg
        dz = np.zeros((n, 6))
        dzd = np.zeros((n, 6))
        df = np.zeros((n, 6))
        dz[:, 0] = 1.0
        dz[:, 1:5] = stance**2 * (self._pos_map @ self._select) / m
        dz[:, 5] = 2.0 * stance * (self._pos_map @ acc)
        dzd[:, 1:5] = stance * (self._vel_map @ self._select) / m
        dzd[:, 5] = self._vel_map @ acc
        df[:, 1:5] = self._b5 @ self._select
        return dz, dzd, df

    def equality(self, x: np.ndarray) -> np.ndarray:
        """FK (eq. 2.9) and velocity (eq. 2.10) residuals, 4 N values."""
        length = self.config.link_length_m
        z, zd, _, _, q, qd, _ = self._states(x)
        q1, q2 = q[:, 0], q[:, 1]
        c1, s1, c12, s12 = np.cos(q1), np.sin(q1), np.cos(q1 + q2), np.sin(q1 + q2)
        fk_x = length * (c1 + c12)
        fk_z = length * (s1 + s12) + z
        vel_x = -length * (s1 + s12) * qd[:, 0] - length * s12 * qd[:, 1]
        vel_z = length * (c1 + c12) * qd[:, 0] + length * c12 * qd[:, 1] + zd
        return np.concatenate([fk_x, fk_z, vel_x, vel_z])

    def equality_jacobian(self, x: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`equality` (4 N x (6 + 4 N))."""
        n, length = self.n, self.config.link_length_m
        z, zd, _, acc, q, qd, stance = self._states(x)
        dz, dzd, _ = self._state_jacobians(acc, stance)
        q1, q2 = q[:, 0], q[:, 1]
        c1, s1, c12, s12 = np.cos(q1), np.sin(q1), np.cos(q1 + q2), np.sin(q1 + q2)
        w1, w2 = qd[:, 0], qd[:, 1]
        jac = np.zeros((4 * n, 6 + 4 * n))
        k = np.arange(n)
        iq1, iq2 = 6 + 2 * k, 7 + 2 * k
        iw1, iw2 = 6 + 2 * n + 2 * k, 7 + 2 * n + 2 * k
        # fk_x
        jac[k, iq1] = -length * (s1 + s12)
        jac[k, iq2] = -length * s12
        # fk_z
        jac[n + k, :6] = dz
        jac[n + k, iq1] = length * (c1 + c12)
        jac[n + k, iq2] = length * c12
        # vel_x = -l (s1 + s12) w1 - l s12 w2
        jac[2 * n + k, iq1] = -length * (c1 + c12) * w1 - length * c12 * w2
        jac[2 * n + k, iq2] = -length * c12 * w1 - length * c12 * w2
        jac[2 * n + k, iw1] = -length * (s1 + s12)
        jac[2 * n + k, iw2] = -length * s12
        # vel_z = l (c1 + c12) w1 + l c12 w2 + zd
        jac[3 * n + k, :6] = dzd
        jac[3 * n + k, iq1] = -length * (s1 + s12) * w1 - length * s12 * w2
        jac[3 * n + k, iq2] = -length * s12 * w1 - length * s12 * w2
        jac[3 * n + k, iw1] = length * (c1 + c12)
        jac[3 * n + k, iw2] = length * c12
        return jac

    def inequality(self, x: np.ndarray, tau_max: float, omega_max: float) -> np.ndarray:
        """Constraints as values >= 0: torque, speed (both signs), inner-node F_z >= 0, and an
        upward take-off ``z_dot(T_st) >= 0``."""
        length = self.config.link_length_m
        _, zd, fz, _, q, qd, _ = self._states(x)
        c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
        tau_hip = -length * (c1 + c12) * fz
        tau_knee = -length * c12 * fz
        scaled = np.concatenate(
            [tau_hip / tau_max, tau_knee / tau_max, qd[:, 0] / omega_max, qd[:, 1] / omega_max]
        )
        parts = [1.0 - scaled, 1.0 + scaled, fz[1:-1] / self.config.weight_n, zd[-1:]]
        if self.dense_torque_bound:
            parts.append(1.0 - self._dense_torque(x, tau_max)[0])
        return np.concatenate(parts)

    def _dense_torque(self, x: np.ndarray, tau_max: float) -> tuple[np.ndarray, np.ndarray]:
        """``(l F / tau_max)^2 (1 - (z / 2 l)^2)`` between the nodes and its Jacobian in
        ``(z0, alpha, T)`` (the squared knee torque over tau_max^2, foot below the hip)."""
        c = self.config
        length, mass = c.link_length_m, c.body_mass_kg
        z0, alpha, stance = x[0], x[1:5], x[5]
        force_c = self._force0 + self._select @ alpha
        acc = force_c / mass - GRAVITY_M_S2
        z = z0 + stance**2 * (self._dense_pos_map @ acc)
        fz = self._dense_b5 @ force_c
        dz = np.zeros((len(z), 6))
        dz[:, 0] = 1.0
        dz[:, 1:5] = stance**2 * (self._dense_pos_map @ self._select) / mass
        dz[:, 5] = 2.0 * stance * (self._dense_pos_map @ acc)
        df = np.zeros((len(z), 6))
        df[:, 1:5] = self._dense_b5 @ self._select
        lever = 1.0 - (z / (2.0 * length)) ** 2
        force_sq = (length * fz / tau_max) ** 2
        jac = (2.0 * length**2 * fz / tau_max**2 * lever)[:, None] * df - (
            force_sq * z / (2.0 * length**2)
        )[:, None] * dz
        return force_sq * lever, jac

    def inequality_jacobian(self, x: np.ndarray, tau_max: float, omega_max: float) -> np.ndarray:
        """Jacobian of :meth:`inequality`."""
        n, length = self.n, self.config.link_length_m
        _, _, fz, acc, q, _, stance = self._states(x)
        _, dzd, df = self._state_jacobians(acc, stance)
        q1, q2 = q[:, 0], q[:, 1]
        c1, s1, c12, s12 = np.cos(q1), np.sin(q1), np.cos(q1 + q2), np.sin(q1 + q2)
        k = np.arange(n)
        iq1, iq2 = 6 + 2 * k, 7 + 2 * k
        iw1, iw2 = 6 + 2 * n + 2 * k, 7 + 2 * n + 2 * k
        scaled = np.zeros((4 * n, 6 + 4 * n))
        # tau_hip = -l (c1 + c12) F
        scaled[k, :6] = (-length * (c1 + c12))[:, None] * df / tau_max
        scaled[k, iq1] = length * (s1 + s12) * fz / tau_max
        scaled[k, iq2] = length * s12 * fz / tau_max
        # tau_knee = -l c12 F
        scaled[n + k, :6] = (-length * c12)[:, None] * df / tau_max
        scaled[n + k, iq1] = length * s12 * fz / tau_max
        scaled[n + k, iq2] = length * s12 * fz / tau_max
        scaled[2 * n + k, iw1] = 1.0 / omega_max
        scaled[3 * n + k, iw2] = 1.0 / omega_max
        force_rows = df[1:-1] / self.config.weight_n
        force_jac = np.zeros((n - 2, 6 + 4 * n))
        force_jac[:, :6] = force_rows
        take_off_jac = np.zeros((1, 6 + 4 * n))
        take_off_jac[0, :6] = dzd[-1]
        blocks = [-scaled, scaled, force_jac, take_off_jac]
        if self.dense_torque_bound:
            dense = self._dense_torque(x, tau_max)[1]
            dense_jac = np.zeros((dense.shape[0], 6 + 4 * n))
            dense_jac[:, :6] = -dense
            blocks.append(dense_jac)
        return np.vstack(blocks)

    def objective(self, x: np.ndarray) -> float:
        """-h_max (eq. 2.6)."""
        z, zd, *_ = self._states(x)
        return float(-(z[-1] + zd[-1] ** 2 / (2.0 * GRAVITY_M_S2)))

    def objective_gradient(self, x: np.ndarray) -> np.ndarray:
        """Gradient of :meth:`objective`."""
        z, zd, _, acc, _, _, stance = self._states(x)
        dz, dzd, _ = self._state_jacobians(acc, stance)
        grad = np.zeros(6 + 4 * self.n)
        grad[:6] = -(dz[-1] + zd[-1] / GRAVITY_M_S2 * dzd[-1])
        return grad

    # --- guesses and solve ------------------------------------------------------------

    def initial_guess(self) -> np.ndarray:
        """The same cold start as :meth:`KneeExtensorOptimiser.initial_guess`."""
        c = self.config
        alpha = np.array([4.0, 4.0, 3.0, 2.0]) * c.weight_n
        z0 = c.min_height_m
        x = np.zeros(6 + 4 * self.n)
        x[0], x[1:5] = z0, alpha
        x[5] = 1.0
        z_unit, *_ = self._states(x)
        target = z0 + 0.7 * (c.max_height_m - z0)
        x[5] = float(
            np.clip(
                np.sqrt((target - z0) / (z_unit[-1] - z0)),
                c.stance_time_min_s,
                c.stance_time_max_s,
            )
        )
        z, zd, *_ = self._states(x)
        z = np.clip(z, c.min_height_m, c.max_height_m)
        for k in range(self.n):
            q = knee_extensor_pose(float(z[k]), c.link_length_m)
            jac = foot_jacobian(q[0], q[1], c.link_length_m, c.link_length_m)
            x[6 + 2 * k : 8 + 2 * k] = q
            x[6 + 2 * self.n + 2 * k : 8 + 2 * self.n + 2 * k] = np.linalg.solve(
                jac, [0.0, -zd[k]]
            )
        return x

    def solve(
        self,
        tau_max_nm: float | None = None,
        omega_max_rad_s: float | None = None,
        warm: bool = True,
        max_iterations: int = 500,
        tolerance: float = 1e-10,
    ) -> JumpPlan:
        """Maximise h_max with SLSQP; warm-starts from the previous success if ``warm``."""
        c = self.config
        tau, omega = validate_limits(
            c,
            c.tau_max_nm if tau_max_nm is None else tau_max_nm,
            c.omega_max_rad_s if omega_max_rad_s is None else omega_max_rad_s,
        )
        x0 = self._previous if (warm and self._previous is not None) else self.initial_guess()
        sc = self.scale
        start = time.perf_counter()
        result = minimize(
            lambda y: self.objective(y * sc),
            np.clip(x0, self.lower, self.upper) / sc,
            jac=lambda y: self.objective_gradient(y * sc) * sc,
            method="SLSQP",
            bounds=list(zip(self.lower / sc, self.upper / sc)),
            constraints=[
                {
                    "type": "eq",
                    "fun": lambda y: self.equality(y * sc),
                    "jac": lambda y: self.equality_jacobian(y * sc) * sc,
                },
                {
                    "type": "ineq",
                    "fun": lambda y: self.inequality(y * sc, tau, omega),
                    "jac": lambda y: self.inequality_jacobian(y * sc, tau, omega) * sc,
                },
            ],
            options={"maxiter": max_iterations, "ftol": tolerance},
        )
        elapsed = time.perf_counter() - start
        x = result.x * sc
        success = bool(result.success)
        if success:
            self._previous = x
        z, zd, fz, _, q, _, _ = self._states(x)
        length = c.link_length_m
        c1, c12 = np.cos(q[:, 0]), np.cos(q[:, 0] + q[:, 1])
        return plan_from_solution(
            x,
            self._s,
            z_m=z,
            z_dot_m_s=zd,
            force_z_n=fz,
            hip_torque_nm=-length * (c1 + c12) * fz,
            knee_torque_nm=-length * c12 * fz,
            h_max_m=float(z[-1] + zd[-1] ** 2 / (2 * GRAVITY_M_S2)),
            success=success,
            status=str(result.message),
            iterations=int(result.nit),
            solve_time_s=elapsed,
            tau_max_nm=tau,
            omega_max_rad_s=omega,
        )
