"""The detailed leg model of thesis Figure 2.1 (b) and its jump optimiser (CasADi + IPOPT).

Model: the carriage (hip) slides on a vertical rail; generalised coordinates
``Q = (z, q_hip, q_knee)`` with ``z`` the hip height. Masses: the carriage ``body_mass_kg`` at
the hip, thigh and shank with their masses, centre-of-mass positions and inertias
(:class:`~qddleg_core.leg.LegDescription`), and each motor's rotor reflected through the gear as
``GR^2 J_rotor`` on its joint (diagonal terms; the rotors sit on the carriage, which does not
rotate). The foot touches the ground at a horizontal offset ``foot_offset_x_m`` from the hip.

Stance formulation (the thesis's section 2.1.3 NLP, generalised):

* the vertical ground reaction force is the 5th-order Bezier ``[M g, alpha_1..alpha_4, 0]``
  (M the total mass); the rail carries only horizontal force, so the vertical linear momentum
  gives ``M z_com'' = F_z - M g`` *exactly*: the Bezier integrals give the centre-of-mass height
  ``z_com`` (the knee-extensor's point mass is this with massless links);
* the horizontal ground force is zero (the rail takes the horizontal load; a frictionless foot
  can execute the plan, a foot with friction too);
* decision vector ``[z_com0, alpha_1..4, T_st, q_1..q_N, qdot_1..qdot_N]`` as eq. 2.8, with the
  node equalities ``p_x(q) = x_off``, ``-p_z(q) + c_z(q) = z_com`` (hip height plus the links'
  centre-of-mass offset ``c_z``) and their time derivatives (eq. 2.9, 2.10 generalised);
* joint accelerations from the second derivative of those equalities, joint torques by inverse
  dynamics ``tau = [M(Q) Qdd + C(Q, Qd) + G(Q)]_joints - J(q)^T [0, F_z]`` (Lagrangian built
  symbolically once), so link inertia, gravity on the links and rotor inertia all load the
  motors;
* actuator limits per joint and node: the motor's torque-speed curve through the gear ratio,
  ``|tau| <= GR peak`` (current limit) and ``|tau + (stall / w0) omega| <= stall`` with the
  joint-side ``stall = GR stall_motor`` and ``w0 = w0_motor / GR`` (the motor's voltage line: in
  the motoring quadrant ``|tau| <= stall (1 - |omega| / w0)``, in braking it stays above the
  current limit), plus the joint's speed limit; or a box ``|tau| <= tau_max``,
  ``|omega| <= omega_max`` (the knee-extensor limits);
* objective: the apex of the hip with the take-off configuration frozen in flight,
  ``h_max = h_to + v_com,to^2 / 2 g`` (the centre of mass flies ballistically). With massless
  links it is eq. 2.6.

With zero link masses, zero rotor inertia and zero foot offset every equation above is the
knee-extensor NLP of :mod:`qddleg_core.optimisation.knee_extensor` (test_detailed_leg checks the
optimum). The gear ratio and all limits are CasADi parameters: the NLP is built once per leg.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from qddleg_core import GRAVITY_M_S2, bezier
from qddleg_core.errors import ConfigError
from qddleg_core.kinematics import inverse_kinematics
from qddleg_core.leg import LegDescription
from qddleg_core.optimisation._plan import plan_from_solution
from qddleg_core.optimisation._reduced_detailed import ReducedDetailedLegModel
from qddleg_core.optimisation._reduced_ipm import ReducedInteriorPoint
from qddleg_core.optimisation._target_apex import solve_target_apex
from qddleg_core.optimisation._warm_start import (
    WARM_IPOPT_OPTIONS,
    WARM_START_MAX_ITERATIONS,
    SolveOutcome,
    WarmStart,
    limits_grew,
    limits_near,
    run_ipopt,
)
from qddleg_core.optimisation.knee_extensor import (
    FORCE_ORDER,
    KneeExtensorConfig,
    trapezoid_weights,
    validate_target_apex,
)
from qddleg_core.plan import JumpPlan
from qddleg_core.validation import require_positive

DETAILED_LEG_SOLVERS: tuple[str, ...] = ("ipopt", "fast", "reduced_ipm")
"""``ipopt`` (the default and the reference): a warm solve starts from the previous optimum,
primal only, under the cold barrier settings (32 iterations median along a row of the thesis
grid); ``fast``: a second IPOPT instance warm-starts from the previous optimum with its
multipliers under :data:`~._warm_start.WARM_IPOPT_OPTIONS` (8 iterations, the same optimum to
1e-8 m; docs/optimiser.md); ``reduced_ipm``: the interior point of :mod:`._reduced_ipm` on the
6-variable reduced NLP of :mod:`._reduced_detailed` (joints eliminated through the leg's
branch), falling back to the reference's warm solve if it fails. Cold and target-apex solves
are the reference's in all."""

_HUGE = 1.0e9
"""Stand-in for an inactive limit (a voltage line in box mode): keeps the constraint scaled."""


@dataclass(frozen=True)
class ActuatorLimits:
    """Joint-side actuator limits of one joint, as the NLP's parameters.

    Attributes:
        peak_torque_nm: ``|tau| <= peak`` (N m).
        stall_torque_nm: Voltage-line intercept (N m) (``_HUGE`` when inactive).
        no_load_speed_rad_s: Voltage-line speed intercept (rad/s) (``_HUGE`` when inactive).
        speed_limit_rad_s: ``|omega| <= limit`` (rad/s).
    """

    peak_torque_nm: float
    stall_torque_nm: float
    no_load_speed_rad_s: float
    speed_limit_rad_s: float

    @property
    def slope_nm_s(self) -> float:
        """Voltage-line slope ``stall / w0`` (N m s/rad)."""
        return self.stall_torque_nm / self.no_load_speed_rad_s

    def parameters(self) -> list[float]:
        """``[peak, stall, slope, speed_limit]``."""
        return [self.peak_torque_nm, self.stall_torque_nm, self.slope_nm_s, self.speed_limit_rad_s]


def box_limits(tau_max_nm: float, omega_max_rad_s: float) -> ActuatorLimits:
    """The knee-extensor box ``|tau| <= tau_max``, ``|omega| <= omega_max``."""
    tau = require_positive("tau_max_nm", tau_max_nm)
    omega = require_positive("omega_max_rad_s", omega_max_rad_s)
    return ActuatorLimits(tau, _HUGE, _HUGE, omega)


def motor_limits(leg: LegDescription, joint: str, gear_ratio: float) -> ActuatorLimits:
    """The joint's motor curve through ``gear_ratio`` (torque x GR, speed / GR).

    A ``box`` actuator (``envelope: box``) keeps its box: peak x GR up to no-load / GR.
    The joint's own velocity limit always applies.
    """
    actuator = dataclasses.replace(leg.actuator(joint), gear_ratio=gear_ratio)
    envelope = actuator.envelope
    speed_limit = leg.limits(joint).velocity_max_rad_s
    if envelope.kind == "box":
        return ActuatorLimits(
            envelope.peak_torque_nm, _HUGE, _HUGE, min(speed_limit, envelope.no_load_speed_rad_s)
        )
    return ActuatorLimits(
        envelope.peak_torque_nm,
        envelope.stall_torque_nm,
        envelope.no_load_speed_rad_s,
        speed_limit,
    )


def reflected_inertia_kg_m2(leg: LegDescription, joint: str, gear_ratio: float) -> float:
    """Rotor inertia of ``joint`` seen at the joint through ``gear_ratio`` (kg m^2)."""
    actuator = dataclasses.replace(leg.actuator(joint), gear_ratio=gear_ratio)
    return actuator.reflected_inertia_kg_m2


def _plan_limits(ratio: float, knee: ActuatorLimits) -> tuple[float, float, float]:
    """The limits a plan records: ``extras["gear_ratio"]``, ``tau_max_nm``, ``omega_max_rad_s``."""
    omega = (
        knee.speed_limit_rad_s
        if knee.stall_torque_nm >= _HUGE
        else min(knee.speed_limit_rad_s, knee.no_load_speed_rad_s)
    )
    return float(ratio), float(knee.peak_torque_nm), float(omega)


def _box_limits_grew(start: tuple[float, ...], requested: tuple[float, ...]) -> bool:
    """Whether the feasible set only grew: the same gear ratio and voltage lines, and no peak
    torque or speed limit below the start's. Layout of the NLP's parameters:
    ``[GR, hip peak, stall, slope, speed, knee peak, stall, slope, speed]``."""
    if len(start) != 9 or len(requested) != 9:
        return False
    fixed = (0, 2, 3, 6, 7)
    return all(start[i] == requested[i] for i in fixed) and limits_grew(start, requested)


class LegDynamics:
    """Symbolic (CasADi) rigid-body model of the leg on its rail, ``Q = (z, q_hip, q_knee)``.

    Built by the Lagrangian: ``T = 1/2 sum(m v^2 + I w^2) + 1/2 GR^2 (J_h qd_h^2 + J_k qd_k^2)``,
    ``V = g sum(m y)``; the gear ratio is a symbolic input.
    """

    def __init__(self, leg: LegDescription) -> None:
        self.leg = leg
        l1, l2 = leg.thigh.length_m, leg.shank.length_m
        a1, a2 = leg.thigh.com_fraction * l1, leg.shank.com_fraction * l2
        m_b, m1, m2 = leg.body_mass_kg, leg.thigh.mass_kg, leg.shank.mass_kg
        i1, i2 = leg.thigh.inertia_kg_m2, leg.shank.inertia_kg_m2
        j_h = (
            leg.hip_actuator.motor.rotor_inertia_kg_m2
            * leg.hip_actuator.motor.internal_gear_ratio**2
        )
        j_k = (
            leg.knee_actuator.motor.rotor_inertia_kg_m2
            * leg.knee_actuator.motor.internal_gear_ratio**2
        )
        self.total_mass_kg = m_b + m1 + m2

        Q = ca.SX.sym("Q", 3)
        Qd = ca.SX.sym("Qd", 3)
        Qdd = ca.SX.sym("Qdd", 3)
        gr = ca.SX.sym("gr")
        z, q1, q2 = Q[0], Q[1], Q[2]
        thigh = ca.vertcat(a1 * ca.cos(q1), z + a1 * ca.sin(q1))
        knee = ca.vertcat(l1 * ca.cos(q1), z + l1 * ca.sin(q1))
        shank = knee + a2 * ca.vertcat(ca.cos(q1 + q2), ca.sin(q1 + q2))
        v_thigh = ca.jtimes(thigh, Q, Qd)
        v_shank = ca.jtimes(shank, Q, Qd)
        kinetic = 0.5 * (
            m_b * Qd[0] ** 2
            + m1 * ca.dot(v_thigh, v_thigh)
            + m2 * ca.dot(v_shank, v_shank)
            + i1 * Qd[1] ** 2
            + i2 * (Qd[1] + Qd[2]) ** 2
            + gr**2 * (j_h * Qd[1] ** 2 + j_k * Qd[2] ** 2)
        )
        potential = GRAVITY_M_S2 * (m_b * z + m1 * thigh[1] + m2 * shank[1])
        momentum = ca.gradient(kinetic, Qd)
        generalised = (
            ca.jtimes(momentum, Q, Qd)
            + ca.jtimes(momentum, Qd, Qdd)
            - ca.gradient(kinetic, Q)
            + ca.gradient(potential, Q)
        )
        mass_matrix = ca.hessian(kinetic, Qd)[0]
        self.inverse_dynamics = ca.Function("inverse_dynamics", [Q, Qd, Qdd, gr], [generalised])
        self.mass_matrix = ca.Function("mass_matrix", [Q, gr], [mass_matrix])
        # Links' centre-of-mass height relative to the hip, mass-weighted over the total mass.
        q = ca.SX.sym("q", 2)
        com_offset = (
            m1 * a1 * ca.sin(q[0]) + m2 * (l1 * ca.sin(q[0]) + a2 * ca.sin(q[0] + q[1]))
        ) / self.total_mass_kg
        foot = ca.vertcat(
            l1 * ca.cos(q[0]) + l2 * ca.cos(q[0] + q[1]),
            l1 * ca.sin(q[0]) + l2 * ca.sin(q[0] + q[1]),
        )
        self.com_offset = ca.Function("com_offset", [q], [com_offset])
        self.foot = ca.Function("foot", [q], [foot])

    def mass_matrix_numeric(self, q_hip: float, q_knee: float, gear_ratio: float) -> np.ndarray:
        """The 3x3 mass matrix M(Q) (kg, kg m, kg m^2) at a pose."""
        return np.asarray(self.mass_matrix([0.0, q_hip, q_knee], gear_ratio))


class DetailedLegOptimiser:
    """Jump NLP of the detailed leg, built once per leg; gear ratio and limits are parameters.

    Args:
        leg: The leg (link masses and inertias, foot offset, actuators, joint limits).
        config: Node count, joint-angle box, crouch depth, stance-time range and IPOPT settings
            (the knee-extensor's config; its mass, link length and limits are not used: those
            come from ``leg``). Joint-angle bounds are intersected with the leg's joint limits.
        solver: ``ipopt`` (default, the reference), ``fast`` (warm solves with multipliers)
            or ``reduced_ipm`` (warm solves on the reduced NLP), see
            :data:`DETAILED_LEG_SOLVERS`.
    """

    def __init__(
        self,
        leg: LegDescription,
        config: KneeExtensorConfig | None = None,
        solver: str = "ipopt",
    ) -> None:
        if solver not in DETAILED_LEG_SOLVERS:
            raise ConfigError("solver", f"must be one of {DETAILED_LEG_SOLVERS}, got {solver!r}")
        self.solver = solver
        self.leg = leg
        self.config = config if config is not None else KneeExtensorConfig()
        self.dynamics = LegDynamics(leg)
        c = self.config
        self.node_count = c.node_count
        self.total_mass_kg = self.dynamics.total_mass_kg
        self.weight_n = self.total_mass_kg * GRAVITY_M_S2
        self.offset_x_m = leg.foot_offset_x_m
        self.hip_bounds = (
            max(c.hip_position_min_rad, leg.hip_limits.position_min_rad),
            min(c.hip_position_max_rad, leg.hip_limits.position_max_rad),
        )
        self.knee_bounds = (
            max(c.knee_position_min_rad, leg.knee_limits.position_min_rad),
            min(c.knee_position_max_rad, leg.knee_limits.position_max_rad),
        )
        if (
            not self.hip_bounds[0] < self.hip_bounds[1]
            or not self.knee_bounds[0] < self.knee_bounds[1]
        ):
            raise ConfigError("detailed_leg.bounds", "config and leg joint ranges do not overlap")
        self.max_height_m = self._hip_height_at_knee(self.knee_bounds[0])
        self.min_height_m = max(
            self._hip_height_at_knee(self.knee_bounds[1]), c.crouch_min_height_m
        )
        if not self.min_height_m < self.max_height_m:
            raise ConfigError("detailed_leg.crouch_min_height_m", "leaves no stroke")
        self._s = np.linspace(0.0, 1.0, c.node_count)
        self._basis = [bezier.bernstein_basis(FORCE_ORDER + k, self._s) for k in range(3)]
        self._previous: WarmStart | None = None
        self._previous_target: WarmStart | None = None  # h_max_m holds its target apex
        start = time.perf_counter()
        self._build()
        self.build_time_s = time.perf_counter() - start

    # --- geometry -------------------------------------------------------------------------

    def _hip_height_at_knee(self, q_knee: float) -> float:
        l1, l2 = self.leg.thigh.length_m, self.leg.shank.length_m
        reach_sq = l1**2 + l2**2 + 2.0 * l1 * l2 * math.cos(q_knee)
        if reach_sq <= self.offset_x_m**2:
            return 0.0
        return math.sqrt(reach_sq - self.offset_x_m**2)

    @property
    def variable_count(self) -> int:
        """6 + 4 N, as the knee extensor's."""
        return 6 + 4 * self.node_count

    def _trajectory_coefficients(self, z0: Any, alpha: Any, stance: Any) -> tuple[Any, Any, Any]:
        w = self.weight_n
        force: Any
        if isinstance(alpha, (ca.SX, ca.MX)):
            force = ca.vertcat(w, alpha, 0.0)
        else:
            force = np.concatenate([[w], np.asarray(alpha, dtype=float).reshape(4), [0.0]])
        acceleration = force / self.total_mass_kg - GRAVITY_M_S2
        velocity = bezier.integration_matrix(FORCE_ORDER, stance) @ acceleration
        position = bezier.integration_matrix(FORCE_ORDER + 1, stance) @ velocity + z0
        return force, velocity, position

    # --- build ----------------------------------------------------------------------------

    def _build(self) -> None:
        n = self.node_count
        dyn = self.dynamics
        x = ca.SX.sym("x", self.variable_count)
        p = ca.SX.sym("p", 9)  # [GR, hip: peak stall slope speed, knee: peak stall slope speed]
        gr = p[0]
        z0, alpha, stance = x[0], x[1:5], x[5]
        qs = ca.reshape(x[6 : 6 + 2 * n], 2, n)
        qds = ca.reshape(x[6 + 2 * n :], 2, n)
        force_c, velocity_c, position_c = self._trajectory_coefficients(z0, alpha, stance)
        acceleration_c = (force_c / self.total_mass_kg) - GRAVITY_M_S2
        zc = ca.DM(self._basis[2]) @ position_c
        zcd = ca.DM(self._basis[1]) @ velocity_c
        fz = ca.DM(self._basis[0]) @ force_c
        zcdd = ca.DM(self._basis[0]) @ acceleration_c

        # Per-node constraint functions built once on symbols, mapped over the nodes.
        q = ca.SX.sym("q", 2)
        qd = ca.SX.sym("qd", 2)
        foot = dyn.foot(q)
        hip_height = -foot[1]
        com_height = hip_height + dyn.com_offset(q)  # relative to the foot: z_com
        position_residual = ca.vertcat(foot[0] - self.offset_x_m, com_height)
        jac = ca.jacobian(position_residual, q)
        velocity_residual = jac @ qd
        bias = ca.jtimes(velocity_residual, q, qd)  # d/dt(A) qd
        zdd_c = ca.SX.sym("zdd_c")
        fz_s = ca.SX.sym("fz")
        qdd = ca.solve(jac, ca.vertcat(0.0, zdd_c) - bias)
        hip_velocity = -ca.jtimes(foot[1], q, qd)
        hip_acceleration = -(
            ca.jtimes(foot[1], q, qdd) + ca.jtimes(ca.jtimes(foot[1], q, qd), q, qd)
        )
        big_q = ca.vertcat(hip_height, q)
        big_qd = ca.vertcat(hip_velocity, qd)
        big_qdd = ca.vertcat(hip_acceleration, qdd)
        generalised = dyn.inverse_dynamics(big_q, big_qd, big_qdd, gr)
        foot_jac = ca.jacobian(foot, q)
        tau = generalised[1:3] - foot_jac.T @ ca.vertcat(0.0, fz_s)
        rail_residual = generalised[0] - fz_s  # vertical momentum: zero by construction
        node = ca.Function(
            "node",
            [q, qd, zdd_c, fz_s, gr],
            [position_residual, velocity_residual, tau, hip_height, hip_velocity, rail_residual],
        )
        mapped = node.map(n)
        pos_r, vel_r, tau_n, h_n, hd_n, rail_n = mapped(qs, qds, zcdd.T, fz.T, gr)
        pos_r = pos_r - ca.vertcat(ca.DM.zeros(1, n), zc.T)
        vel_r = vel_r - ca.vertcat(ca.DM.zeros(1, n), zcd.T)

        groups: list[tuple[Any, float, float]] = [
            (pos_r[0, :].T, 0.0, 0.0),
            (pos_r[1, :].T, 0.0, 0.0),
            (vel_r[0, :].T, 0.0, 0.0),
            (vel_r[1, :].T, 0.0, 0.0),
        ]
        for j, offset in ((0, 1), (1, 5)):
            peak, stall, slope, speed = p[offset], p[offset + 1], p[offset + 2], p[offset + 3]
            torque = tau_n[j, :].T
            omega = qds[j, :].T
            groups.append((torque / peak, -1.0, 1.0))
            groups.append(((torque + slope * omega) / stall, -1.0, 1.0))
            groups.append((omega / speed, -1.0, 1.0))
        groups.append((fz[1 : n - 1] / self.weight_n, 0.0, ca.inf))
        groups.append(((h_n.T - self.min_height_m) / self.max_height_m, 0.0, ca.inf))
        # Take off moving up (the apex formula below holds only then; see knee_extensor).
        groups.append((zcd[n - 1 :], 0.0, ca.inf))
        com_speed_to = zcd[-1]
        h_max = h_n[-1] + com_speed_to**2 / (2.0 * GRAVITY_M_S2)
        # The apex, last row: free when maximising, == target_apex_m in a target solve.
        groups.append((h_max, -ca.inf, ca.inf))
        g = ca.vertcat(*[expr for expr, _, _ in groups])
        self._lbg = np.concatenate([np.full(int(e.shape[0]), lo) for e, lo, _ in groups])
        self._ubg = np.concatenate([np.full(int(e.shape[0]), hi) for e, _, hi in groups])
        # Secondary objective of a target solve: sum_j int tau_j^2 dt, trapezoid times T_st.
        trapezoid = ca.DM(trapezoid_weights(self._s))
        joule_heat = stance * (
            ca.dot(trapezoid, tau_n[0, :].T ** 2) + ca.dot(trapezoid, tau_n[1, :].T ** 2)
        )
        lbx = np.full(self.variable_count, -np.inf)
        ubx = np.full(self.variable_count, np.inf)
        lbx[0], ubx[0] = -self.max_height_m, 2.0 * self.max_height_m
        lbx[5], ubx[5] = self.config.stance_time_min_s, self.config.stance_time_max_s
        lbx[6 : 6 + 2 * n] = np.tile([self.hip_bounds[0], self.knee_bounds[0]], n)
        ubx[6 : 6 + 2 * n] = np.tile([self.hip_bounds[1], self.knee_bounds[1]], n)
        self._lbx, self._ubx = lbx, ubx
        # heat_weight 0: maximise h_max (the default); 1: least Joule heat (a target solve).
        heat_weight = ca.SX.sym("heat_weight")
        objective = (1.0 - heat_weight) * (-h_max) + heat_weight * joule_heat
        problem = {"x": x, "p": ca.vertcat(p, heat_weight), "f": objective, "g": g}
        common: dict[str, Any] = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.tol": self.config.solver_tolerance,
            "ipopt.max_iter": self.config.max_iterations,
            "ipopt.nlp_scaling_method": "gradient-based",
        }
        self._solver = ca.nlpsol("detailed_leg", "ipopt", problem, common)
        self._solver_warm: Any = None
        self._ipm: ReducedInteriorPoint | None = None
        self._reduced_multipliers: tuple[np.ndarray, np.ndarray] | None = None
        if self.solver == "reduced_ipm":
            self._ipm = ReducedInteriorPoint(ReducedDetailedLegModel(self))
        if self.solver == "fast":
            warm_options = {**common, **WARM_IPOPT_OPTIONS}
            self._solver_warm = ca.nlpsol("detailed_leg_warm", "ipopt", problem, warm_options)
        self._outputs = ca.Function(
            "outputs",
            [x, p],
            [h_n.T, hd_n.T, fz, tau_n[0, :].T, tau_n[1, :].T, h_max, zcd, rail_n.T],
        )
        self._joule_heat = ca.Function("joule_heat", [x, p], [joule_heat])
        self._node = node
        self._residual = ca.Function("residual", [q], [position_residual, jac])

    # --- guesses --------------------------------------------------------------------------

    def _pose_for(
        self, com_height_m: float, guess: tuple[float, float] | None
    ) -> tuple[float, float]:
        """Joint angles with the foot at the offset and the centre of mass at ``com_height_m``."""
        l1, l2 = self.leg.thigh.length_m, self.leg.shank.length_m
        if guess is None:
            height = float(np.clip(com_height_m, self.min_height_m, self.max_height_m))
            guess = inverse_kinematics(self.offset_x_m, -height, l1, l2)
        q = np.array(guess, dtype=float)
        for _ in range(20):
            residual, jac = (np.asarray(v) for v in self._residual(q))
            residual = residual.reshape(-1) - np.array([0.0, com_height_m])
            if np.max(np.abs(residual)) < 1e-12:
                break
            q = q - np.linalg.solve(jac, residual)
        return float(q[0]), float(q[1])

    def _complete_guess(self, z0: float, alpha: np.ndarray, stance: float) -> np.ndarray:
        n = self.node_count
        _, velocity_c, position_c = self._trajectory_coefficients(z0, alpha, stance)
        zc = self._basis[2] @ position_c
        zcd = self._basis[1] @ velocity_c
        x = np.zeros(self.variable_count)
        x[0], x[1:5], x[5] = z0, alpha, stance
        q = np.zeros((n, 2))
        qd = np.zeros((n, 2))
        previous: tuple[float, float] | None = None
        for k in range(n):
            previous = self._pose_for(float(zc[k]), previous)
            q[k] = previous
            _, jac = (np.asarray(v) for v in self._residual(q[k]))
            qd[k] = np.linalg.solve(jac, [0.0, zcd[k]])
        x[6 : 6 + 2 * n] = q.reshape(-1)
        x[6 + 2 * n :] = qd.reshape(-1)
        return x

    def initial_guess(self) -> np.ndarray:
        """Cold start as the knee extensor's: deepest crouch, a 2-4 M g push over 70 % stroke."""
        low, high = self.min_height_m, self.max_height_m
        q_low = self._pose_for_hip_height(low)
        z0 = low + float(np.asarray(self.dynamics.com_offset(q_low)).reshape(-1)[0])
        alpha = np.array([4.0, 4.0, 3.0, 2.0]) * self.weight_n
        _, _, unit = self._trajectory_coefficients(0.0, alpha, 1.0)
        stance = float(np.sqrt((0.7 * (high - low)) / float(unit[-1])))
        stance = float(
            np.clip(stance, self.config.stance_time_min_s, self.config.stance_time_max_s)
        )
        return self._complete_guess(z0, alpha, stance)

    def _pose_for_hip_height(self, height_m: float) -> tuple[float, float]:
        l1, l2 = self.leg.thigh.length_m, self.leg.shank.length_m
        return inverse_kinematics(self.offset_x_m, -height_m, l1, l2)

    def decision_vector_from_plan(self, plan: JumpPlan) -> np.ndarray:
        """Decision vector of a plan (``extras``: ``z0`` or ``z_com0``, ``alpha_1..4``)."""
        try:
            z0 = float(plan.extras.get("z_com0_m", plan.extras["z0"]))
            alpha = np.array([float(plan.extras[f"alpha_{i}"]) for i in range(1, 5)])
        except KeyError as error:
            raise ValueError(f"plan extras lack {error.args[0]!r}; cannot warm-start") from None
        stance = float(plan.extras.get("stance_time_s", plan.stance_time_s))
        if plan.node_count != self.node_count or not math.isfinite(stance):
            return self._complete_guess(z0, alpha, stance)
        n = self.node_count
        x = np.zeros(self.variable_count)
        x[0], x[1:5], x[5] = z0, alpha, stance
        x[6 : 6 + 2 * n] = np.column_stack(
            [plan.hip_position_rad, plan.knee_position_rad]
        ).reshape(-1)
        x[6 + 2 * n :] = np.column_stack(
            [plan.hip_velocity_rad_s, plan.knee_velocity_rad_s]
        ).reshape(-1)
        return x

    # --- solve ----------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the previous solution (the next solve without warm start starts cold)."""
        self._previous = None
        self._previous_target = None

    def limits_for(
        self,
        gear_ratio: float | None = None,
        tau_max_nm: float | None = None,
        omega_max_rad_s: float | None = None,
    ) -> tuple[float, ActuatorLimits, ActuatorLimits]:
        """The gear ratio and the hip/knee limits a solve uses.

        A box (``tau_max_nm`` and ``omega_max_rad_s`` both given) applies to both joints;
        otherwise each joint's motor curve through ``gear_ratio`` (default: the leg's knee GR).
        """
        ratio = require_positive(
            "gear_ratio", self.leg.knee_actuator.gear_ratio if gear_ratio is None else gear_ratio
        )
        if (tau_max_nm is None) != (omega_max_rad_s is None):
            raise ConfigError("limits", "give both tau_max_nm and omega_max_rad_s, or neither")
        if tau_max_nm is not None and omega_max_rad_s is not None:
            box = box_limits(tau_max_nm, omega_max_rad_s)
            return ratio, box, box
        return ratio, motor_limits(self.leg, "hip", ratio), motor_limits(self.leg, "knee", ratio)

    def solve(
        self,
        gear_ratio: float | None = None,
        warm_start: JumpPlan | None = None,
        tau_max_nm: float | None = None,
        omega_max_rad_s: float | None = None,
        target_apex_m: float | None = None,
    ) -> JumpPlan:
        """Maximise the jump under the motor curve through ``gear_ratio`` (or a box), or jump
        to ``target_apex_m`` (> 0; None or 0 maximises) with the least Joule heat (as
        :meth:`KneeExtensorOptimiser.solve`, apex = this model's ``h_max``; lowest target: the
        hip height at the knee's extension limit, ``max_height_m``).

        Args:
            gear_ratio: External gear ratio of both joints (default: the leg's); scales the
                motor curve and the reflected rotor inertia.
            warm_start: A plan to start from (else the previous success, else cold); used only
                if it is a success solved at nearby limits (``config.warm_start_limit_ratio``).
            tau_max_nm: With ``omega_max_rad_s``: a box of limits instead of the motor curve.
            omega_max_rad_s: See ``tau_max_nm``.
            target_apex_m: The apex to jump to (m); a target above the highest feasible apex
                or not above ``max_height_m`` gives ``success=False`` with the reason naming
                the highest feasible apex. Negative or non-finite: ConfigError.

        Returns:
            A :class:`JumpPlan` (``z_m`` hip height, ``z_dot_m_s`` hip speed, torques at the
            joints). ``extras``: ``gear_ratio``, ``z_com0_m``, ``alpha_1..4``, ``z0`` (= z_com0,
            for knee-extensor compatible warm starts), ``com_speed_to_m_s``, ``rail_residual_n``,
            ``warm_started`` and ``cold_checked`` (1 or 0).
        """
        ratio, hip, knee = self.limits_for(gear_ratio, tau_max_nm, omega_max_rad_s)
        target = validate_target_apex(target_apex_m)
        if target > 0.0:
            return self._solve_target(target, warm_start, gear_ratio, tau_max_nm, omega_max_rad_s)
        params = np.array([ratio, *hip.parameters(), *knee.parameters()])
        limits = tuple(float(v) for v in params)
        start = time.perf_counter()
        warm = self._warm_start_for(limits, _plan_limits(ratio, knee), warm_start)
        cold_checked = fallback = False
        if warm is None:
            outcome = self._run(self.initial_guess(), params, warm=False)
            iterations = outcome.iterations
        elif self._ipm is not None:
            outcome = self._run_ipm(self._ipm, warm, params)
            iterations = outcome.iterations
            if not outcome.success:  # the reference's warm solve (primal start)
                fallback = True
                outcome = self._run(warm.x, params, warm=True)
                iterations += outcome.iterations
            if outcome.needs_cold_check(warm, _box_limits_grew(warm.limits, limits)):
                cold = self._run(self.initial_guess(), params, warm=False)
                iterations += cold.iterations
                cold_checked = True
                if cold.at_least_as_good_as(outcome):
                    outcome = cold
        else:
            fast = self._solver_warm is not None
            outcome = self._run(
                warm.x, params, warm=True, multipliers=warm.multipliers() if fast else None
            )
            iterations = outcome.iterations
            # The reference's warm start is primal only, under the cold barrier settings: its
            # iteration count says nothing about the distance travelled, so only failure and the
            # monotonicity check trigger the cold comparison; the fast warm solve is checked
            # after more than WARM_START_MAX_ITERATIONS too (it wandered far).
            if outcome.needs_cold_check(
                warm,
                _box_limits_grew(warm.limits, limits),
                max_iterations=WARM_START_MAX_ITERATIONS if fast else None,
            ):
                cold = self._run(self.initial_guess(), params, warm=False)
                iterations += cold.iterations
                cold_checked = True
                if cold.at_least_as_good_as(outcome):
                    outcome = cold
        elapsed = time.perf_counter() - start
        if outcome.success:  # a failure keeps the previous success, and is never a start
            keep = (self._solver_warm is not None or self._ipm is not None) and (
                outcome.lam_x.size == outcome.x.size
            )
            self._previous = WarmStart(
                outcome.x,
                outcome.lam_x if keep else None,
                outcome.lam_g if keep else None,
                limits,
                outcome.h_max_m,
            )
        return self._plan(
            outcome.x,
            params,
            ratio,
            hip,
            knee,
            outcome.success,
            outcome.status,
            iterations,
            elapsed,
            {
                "warm_started": float(outcome.warm and outcome.success),
                "cold_checked": float(cold_checked),
                "fallback": float(fallback),
            },
        )

    def _run_ipm(
        self, ipm: ReducedInteriorPoint, warm: WarmStart, params: np.ndarray
    ) -> SolveOutcome:
        """One interior-point run on the reduced NLP from ``warm`` (with its own multipliers
        when ``warm`` is its last solution, else ``mu / s``); the outcome's ``x`` is the full
        decision vector (the joints of the reduced model's branch)."""
        model = ipm.model
        assert isinstance(model, ReducedDetailedLegModel)
        n = self.node_count
        multipliers = None
        known = self._reduced_multipliers
        if known is not None and warm.is_solution(known[0]):
            multipliers = known[1]
        elif warm.lam_x is not None and warm.lam_g is not None:  # an IPOPT solution's
            multipliers = ipm.multipliers_from_lagrange(
                *model.lagrange_multipliers_of_full(warm.lam_x, warm.lam_g)
            )
        model.set_knee_guess(warm.x[7 : 6 + 2 * n : 2])
        result = ipm.solve(
            np.asarray(warm.x[:6], dtype=float) / model.scale,
            params,
            multipliers,
            tolerance=self.config.solver_tolerance,
        )
        x = np.array(warm.x, dtype=float)  # a failed run's iterate is not kept
        h_max = math.nan
        success = result.success
        if success:
            x[:6] = result.y * model.scale
            q, qd = model.joints(result.y)
            x[6 : 6 + 2 * n] = q.reshape(-1)
            x[6 + 2 * n :] = qd.reshape(-1)
            h_max = model.h_max(result.y)
            # The joints must be the full NLP's (the leg's branch within its joint box).
            success = bool(np.all(x >= self._lbx - 1e-9) and np.all(x <= self._ubx + 1e-9))
            if success:
                self._reduced_multipliers = (x, result.multipliers)
        return SolveOutcome(
            x=x,
            lam_x=result.multipliers,
            lam_g=np.zeros(0),
            success=success,
            status=result.status if success or not result.success else "Joint_Box_Violated",
            iterations=result.iterations,
            h_max_m=h_max,
            warm=True,
        )

    def _solve_target(
        self,
        target: float,
        warm_start: JumpPlan | None,
        gear_ratio: float | None,
        tau_max_nm: float | None,
        omega_max_rad_s: float | None,
    ) -> JumpPlan:
        """Jump to ``target`` with the least Joule heat: the shared policy
        :func:`~._target_apex.solve_target_apex`, as :meth:`KneeExtensorOptimiser._solve_target`
        (the target runs start primal only, under the cold barrier settings)."""
        ratio, hip, knee = self.limits_for(gear_ratio, tau_max_nm, omega_max_rad_s)
        params = np.array([ratio, *hip.parameters(), *knee.parameters()])
        limits = tuple(float(v) for v in params)

        plan, kept = solve_target_apex(
            target,
            limits,
            fresh_maximum=warm_start is not None,
            solve_maximum=lambda: self.solve(gear_ratio, warm_start, tau_max_nm, omega_max_rad_s),
            current_maximum=lambda: self._previous,
            previous_target=self._previous_target,
            lowest_apex_m=self.max_height_m,
            run_target=lambda x0, warm: self._run(x0, params, warm=warm, target_apex_m=target),
            cold_guess=self.initial_guess,
            joule_heat=lambda x: self._joule_heat_of(x, params),
            make_plan=lambda x, success, status, iterations, elapsed, extras: self._plan(
                x, params, ratio, hip, knee, success, status, iterations, elapsed, extras
            ),
        )
        if kept is not None:
            self._previous_target = kept
        return plan

    def _joule_heat_of(self, x: np.ndarray, params: np.ndarray) -> float:
        """The Joule-heat proxy sum_j int tau_j^2 dt of a decision vector (N^2 m^2 s)."""
        return float(np.asarray(self._joule_heat(x, params)).reshape(-1)[0])

    def _warm_start_for(
        self,
        limits: tuple[float, ...],
        plan_limits: tuple[float, float, float],
        warm_start: JumpPlan | None,
    ) -> WarmStart | None:
        """The start of a solve at ``limits``, or None for a cold start (the policy of
        :mod:`._warm_start`: successes at nearby limits only)."""
        ratio = self.config.warm_start_limit_ratio
        previous = self._previous
        if warm_start is None:
            if previous is not None and limits_near(previous.limits, limits, ratio):
                return previous
            return None
        x0 = self.decision_vector_from_plan(warm_start)  # raises on a plan without extras
        if not (warm_start.success and math.isfinite(warm_start.h_max_m)):
            return None
        if previous is not None and previous.is_solution(x0):
            return previous if limits_near(previous.limits, limits, ratio) else None
        # A plan from elsewhere: compare the limits it records (gear ratio, knee torque, speed).
        recorded = (
            float(warm_start.extras.get("gear_ratio", math.nan)),
            float(warm_start.tau_max_nm),
            float(warm_start.omega_max_rad_s),
        )
        if not limits_near(recorded, plan_limits, ratio):
            return None
        return WarmStart(x0, None, None, recorded, float(warm_start.h_max_m))

    def _run(
        self,
        x0: np.ndarray,
        params: np.ndarray,
        warm: bool,
        target_apex_m: float = 0.0,
        multipliers: dict[str, np.ndarray] | None = None,
    ) -> SolveOutcome:
        """One IPOPT run from ``x0`` (clipped into the bounds); a target > 0 fixes the apex (the
        last constraint row) and minimises the Joule-heat proxy instead of maximising. With
        ``multipliers`` (not None, even empty) the warm instance of ``solver="fast"`` runs."""
        lbg, ubg = self._lbg, self._ubg
        if target_apex_m > 0.0:
            lbg, ubg = lbg.copy(), ubg.copy()
            lbg[-1] = ubg[-1] = target_apex_m
        solver = self._solver if multipliers is None else self._solver_warm
        return run_ipopt(
            solver,
            x0,
            params,
            (self._lbx, self._ubx, lbg, ubg),
            target_apex_m,
            lambda x: float(np.asarray(self._outputs(x, params)[5]).reshape(-1)[0]),
            warm=warm,
            multipliers=multipliers,
        )

    def _plan(
        self,
        x_opt: np.ndarray,
        params: np.ndarray,
        ratio: float,
        hip: ActuatorLimits,
        knee: ActuatorLimits,
        success: bool,
        status: str,
        iterations: int,
        elapsed: float,
        run_extras: dict[str, float] | None = None,
    ) -> JumpPlan:
        h, hd, fz, tau_h, tau_k, h_max, zcd, rail = (
            np.asarray(v).reshape(-1) for v in self._outputs(x_opt, params)
        )
        extras = {
            "gear_ratio": ratio,
            "z_com0_m": float(x_opt[0]),
            "com_speed_to_m_s": float(zcd[-1]),
            "rail_residual_n": float(np.max(np.abs(rail))),
            "foot_offset_x_m": self.offset_x_m,
            "hip_peak_torque_nm": hip.peak_torque_nm,
            "knee_peak_torque_nm": knee.peak_torque_nm,
            **(run_extras or {}),
            "joule_heat_proxy_nm2s": self._joule_heat_of(x_opt, params) if success else math.nan,
        }
        return plan_from_solution(
            x_opt,
            self._s,
            z_m=h,
            z_dot_m_s=hd,
            force_z_n=fz,
            hip_torque_nm=tau_h,
            knee_torque_nm=tau_k,
            h_max_m=float(h_max[0]),
            success=success,
            status=status,
            iterations=iterations,
            solve_time_s=elapsed,
            tau_max_nm=knee.peak_torque_nm,
            omega_max_rad_s=_plan_limits(ratio, knee)[2],
            extras=extras,
        )
