"""The knee-extensor jump optimiser (thesis section 2.1.3, eq. 2.6-2.10), CasADi + IPOPT.

Model (section 2.1.1): a point mass M on a vertical rail driven by the vertical ground reaction
force, ``z'' = F_z / M - g``; massless thigh and shank of equal length ``l`` with the foot
directly below the hip.

NLP (eq. 2.7, 2.8), on ``N`` nodes ``t_k = T_st (k - 1) / (N - 1)``:

* decision vector ``x = [z0, alpha_1..alpha_4, T_st, q_1..q_N, qdot_1..qdot_N]`` with
  ``q_k = (q_hip, q_knee)`` and ``qdot_k`` likewise (node-major);
* GRF: 5th-order Bezier with coefficients ``[M g, alpha_1..alpha_4, 0]``;
* ``z_dot``: 6th-order Bezier = integral of ``F/M - g`` from ``z_dot(0) = 0`` (rest);
  ``z``: 7th-order Bezier = integral of ``z_dot`` from ``z0`` (the linear maps of
  :mod:`qddleg_core.bezier`);
* equalities at every node: ``FK(q_k) + [0, z_k] = 0`` (eq. 2.9) and
  ``J(q_k) qdot_k + [0, z_dot_k] = 0`` (eq. 2.10);
* inequalities at every node: joint angle box, ``|qdot| <= omega_max``, ``|tau| <= tau_max``
  with ``tau = -J(q)^T [0, F_z]`` (:mod:`qddleg_core.kinematics` sign), and the bounds the thesis
  leaves unstated (see ``docs/optimiser.md``): ``F_z >= 0`` (unilateral contact), the deepest
  crouch ``z >= crouch_min_height_m`` and the knee's extension margin
  ``q_knee >= knee_position_min_rad`` (enforced through the joint-angle box),
  ``T_st`` in ``[stance_time_min_s, stance_time_max_s]``, and an upward take-off
  ``z_dot(T_st) >= 0`` (eq. 2.6 is the apex only then);
* objective: maximise ``h_max = h_to + v_to^2 / 2g`` (eq. 2.6) with ``h_to = z(T_st)``,
  ``v_to = z_dot(T_st)``.

The NLP is built once per :class:`KneeExtensorConfig`; ``tau_max`` and ``omega_max`` are CasADi
parameters, so :meth:`KneeExtensorOptimiser.solve` re-solves with new limits without rebuilding,
warm-started from the previous solution (or a given :class:`~qddleg_core.plan.JumpPlan`) when
that was solved at nearby limits, else cold (:mod:`qddleg_core.optimisation._warm_start`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import yaml

from qddleg_core import GRAVITY_M_S2, bezier
from qddleg_core.errors import ConfigError
from qddleg_core.kinematics import foot_jacobian, knee_extensor_pose
from qddleg_core.optimisation._plan import plan_from_solution
from qddleg_core.optimisation._reduced_ipm import (
    IPM_COLD_MAX_ITERATIONS,
    IPM_COLD_MU,
    IPM_WARM_MU,
    ReducedInteriorPoint,
    ReducedKneeExtensorModel,
)
from qddleg_core.optimisation._reduced_sqp import ReducedSqp
from qddleg_core.optimisation._target_apex import solve_target_apex
from qddleg_core.optimisation._warm_start import (
    MONOTONE_TOLERANCE_M,
    WARM_IPOPT_OPTIONS,
    WARM_START_LIMIT_RATIO,
    SolveOutcome,
    WarmStart,
    limits_grew,
    limits_near,
    run_ipopt,
)
from qddleg_core.plan import JumpPlan
from qddleg_core.validation import require_finite, require_ordered, require_positive


def _single_threaded_blas() -> None:
    """Default CasADi's bundled OpenBLAS (loaded with the IPOPT plugin) to one thread.

    The NLP is small (206 variables at N = 50), so BLAS threads can only add spin-waiting on a
    busy 2-core machine. (Measured for numpy's OpenBLAS under SLSQP on this machine with other
    jobs running: 0.8 s with one thread vs 15-31 s with two; for IPOPT the difference was within
    the noise of the shared machine.) A value the user set is kept. Must run before the first
    ``nlpsol`` loads the plugin.
    """
    for variable in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        os.environ.setdefault(variable, "1")


FORCE_ORDER = 5
"""Order of the GRF Bezier polynomial (section 2.1.2)."""

DENSE_TORQUE_POINTS_PER_INTERVAL = 3
"""Extra points per node interval where the knee-torque bound is enforced too (through the
Bezier z and F_z and the knee-extensor geometry); with 3 the worst dense excess at N = 50 drops
from 0.08 % to below 1e-4 of tau_max (docs/optimiser.md)."""

SOLVERS: tuple[str, ...] = ("ipopt", "fast", "sqp", "reduced_ipm")
"""Solver choices, both IPOPT on the same NLP: ``ipopt`` (the default and the reference the
tests compare against) warm-starts with IPOPT's monotone barrier update, ``fast`` with the
adaptive one (:data:`FAST_WARM_OPTIONS`). Cold solves are the reference's in both (the adaptive
update was slower cold and ended at other node-discretisation optima); a failed fast warm solve
falls back to them (``extras["fallback"]``). ``fast`` is not the default: interleaved over the
thesis grid it needs 6 instead of 9 iterations but only 4-18 % less CPU (9.2 vs 9.6 and 7.9
vs 9.6 ms median in two runs, docs/optimiser.md). ``sqp`` warm-starts a full-step SQP (exact
Hessian, daqp QP) on the reduced 6-variable NLP (:mod:`._reduced_sqp`); its cold solves and its
target-apex solves are the reference IPOPT's, and a failed SQP run falls back to the reference
IPOPT warm solve (``extras["fallback"]``). ``reduced_ipm`` warm-starts a primal-dual interior
point method on the same reduced NLP, evaluated in closed form with numpy
(:mod:`._reduced_ipm`), with the reference's fallback, cold solves and target solves: it
reaches the reference's optimum to 1e-6 m over the thesis grid where the SQP did not, at about
a fifth of the reference's warm cost (docs/optimiser.md)."""

FAST_WARM_OPTIONS: dict[str, Any] = {"ipopt.mu_strategy": "adaptive"}
"""IPOPT options of the ``fast`` warm solve on top of the reference warm ones."""


def dense_unit_times(node_count: int, per_interval: int) -> np.ndarray:
    """Unit times strictly between the nodes: ``per_interval`` evenly spaced in each interval."""
    steps = np.arange(1, per_interval + 1) / (per_interval + 1)
    starts = np.arange(node_count - 1)[:, None]
    return ((starts + steps[None, :]) / (node_count - 1)).reshape(-1)


PARAMETER_ALIASES: dict[str, str] = {"tau_max": "tau_max_nm", "omega_max": "omega_max_rad_s"}
"""ROS parameter names that differ from the config field names (the node's ``tau_max`` and
``omega_max`` are the knee's effective, after-gear limits)."""


@dataclass(frozen=True)
class KneeExtensorConfig:
    """Model, limits and solver settings of the knee-extensor optimiser (validated).

    Attributes:
        body_mass_kg: Lumped mass M on the rail (kg).
        link_length_m: Thigh = shank length l (m).
        tau_max_nm: Effective (after-gear) joint torque limit, |tau| <= tau_max (N m).
        omega_max_rad_s: Effective joint speed limit, |qdot| <= omega_max (rad/s).
        node_count: Number of nodes N (>= 5).
        hip_position_min_rad: Hip angle lower bound (rad).
        hip_position_max_rad: Hip angle upper bound (rad).
        knee_position_min_rad: Knee angle lower bound (rad): the take-off extension margin from
            the straight-leg singularity at 0.
        knee_position_max_rad: Knee angle upper bound (rad), below pi.
        crouch_min_height_m: Lowest hip height allowed at any node: the deepest crouch (m).
        stance_time_min_s: Shortest push-off T_st (s).
        stance_time_max_s: Longest push-off T_st (s).
        solver_tolerance: IPOPT ``tol``.
        max_iterations: IPOPT ``max_iter``.
        warm_start_limit_ratio: A solution warm-starts a later solve only if both its limits are
            within this factor of the requested ones (>= 1; 1 warm-starts only a repeat of the
            same limits, so every result is the cold start's). See ``docs/optimiser.md``.
    """

    body_mass_kg: float = 0.66
    link_length_m: float = 0.12
    tau_max_nm: float = 9.7
    omega_max_rad_s: float = 37.0
    node_count: int = 50
    hip_position_min_rad: float = -math.pi
    hip_position_max_rad: float = 0.0
    knee_position_min_rad: float = 0.15
    knee_position_max_rad: float = 2.9
    crouch_min_height_m: float = 0.05
    stance_time_min_s: float = 0.01
    stance_time_max_s: float = 1.0
    solver_tolerance: float = 1e-8
    max_iterations: int = 300
    warm_start_limit_ratio: float = WARM_START_LIMIT_RATIO

    def __post_init__(self) -> None:
        validate_config(self)

    @property
    def weight_n(self) -> float:
        """Body weight M g (N)."""
        return self.body_mass_kg * GRAVITY_M_S2

    @property
    def max_height_m(self) -> float:
        """Highest hip height the knee range allows (m): the take-off extension limit."""
        return 2.0 * self.link_length_m * math.cos(self.knee_position_min_rad / 2.0)

    @property
    def min_height_m(self) -> float:
        """Lowest hip height the knee range and the crouch bound allow (m)."""
        folded = 2.0 * self.link_length_m * math.cos(self.knee_position_max_rad / 2.0)
        return max(folded, self.crouch_min_height_m)

    @property
    def knee_upper_rad(self) -> float:
        """Effective knee upper bound: the joint limit or the crouch-depth limit (rad)."""
        crouch = 2.0 * math.acos(min(1.0, self.crouch_min_height_m / (2.0 * self.link_length_m)))
        return min(self.knee_position_max_rad, crouch)

    def holding_torque_nm(self, knee_rad: float) -> float:
        """Knee torque that holds the weight at a knee angle (N m, magnitude)."""
        return self.weight_n * self.link_length_m * math.sin(knee_rad / 2.0)

    def replace(self, **changes: Any) -> KneeExtensorConfig:
        """A validated copy with some fields changed (ROS names ``tau_max`` etc. accepted)."""
        values = asdict(self)
        for key, value in changes.items():
            values[PARAMETER_ALIASES.get(key, key)] = value
        return KneeExtensorConfig.from_mapping(values)

    def to_parameters(self) -> dict[str, Any]:
        """The config as the optimiser node's ROS parameters (``tau_max``, ``omega_max`` ...)."""
        inverse = {v: k for k, v in PARAMETER_ALIASES.items()}
        return {inverse.get(k, k): v for k, v in asdict(self).items()}

    @classmethod
    def from_mapping(
        cls, data: Mapping[str, Any], field_prefix: str = "optimiser"
    ) -> KneeExtensorConfig:
        """Build from a mapping of field names (or ROS parameter names); unknown keys rejected.

        Raises:
            ConfigError: naming the field of a missing-typed, unknown or invalid value.
        """
        if not isinstance(data, Mapping):
            raise ConfigError(field_prefix, f"expected a mapping, got {type(data).__name__}")
        known = {f.name: f for f in fields(cls)}
        values: dict[str, Any] = {}
        for key, value in data.items():
            name = PARAMETER_ALIASES.get(str(key), str(key))
            if name not in known:
                raise ConfigError(f"{field_prefix}.{key}", "unknown field")
            if name in ("node_count", "max_iterations"):
                if (
                    isinstance(value, bool)
                    or not isinstance(value, (int, float))
                    or value != int(value)
                ):
                    raise ConfigError(name, f"expected an integer, got {value!r}")
                values[name] = int(value)
            else:
                values[name] = require_finite(name, value)
        return cls(**values)

    @classmethod
    def load(cls, path: Path | str | None = None) -> KneeExtensorConfig:
        """Load ``config/optimiser.yaml`` (``optimiser: ros__parameters: {...}``) or ``path``.

        A file holding the fields at top level, or under ``optimiser:`` without
        ``ros__parameters``, is accepted too.
        """
        if path is None:
            from qddleg_core.leg import config_path

            path = config_path("optimiser.yaml")
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
        except OSError as error:
            raise ConfigError(str(path), f"cannot read: {error}") from None
        except yaml.YAMLError as error:
            raise ConfigError(str(path), f"invalid YAML: {error}") from None
        if isinstance(data, Mapping) and "optimiser" in data:
            data = data["optimiser"]
        if isinstance(data, Mapping) and "ros__parameters" in data:
            data = data["ros__parameters"]
        if isinstance(data, Mapping):  # the node's choice of model is not a field of it
            data = {k: v for k, v in data.items() if k not in SERVICE_PARAMETERS}
        return cls.from_mapping(data or {})


SERVICE_PARAMETERS: tuple[str, ...] = (
    "model", "leg_description", "target_apex_m", "solver", "dense_torque_bound"
)
"""Parameters of the optimiser node in ``config/optimiser.yaml`` that choose the model (and
its leg), the solve's goal (``target_apex_m``, an argument of ``solve``) or the solver and its
formulation (``solver``, ``dense_torque_bound``: arguments of the optimiser) rather than
configure the NLP; :meth:`KneeExtensorConfig.load` skips them."""


def validate_target_apex(target_apex_m: Any) -> float:
    """The requested apex as a float: 0 (or None) = maximise; otherwise finite and > 0 (m).

    Raises:
        ConfigError: a negative, non-finite or non-numeric target.
    """
    if target_apex_m is None:
        return 0.0
    value = require_finite("target_apex_m", target_apex_m)
    if value < 0.0:
        raise ConfigError(
            "target_apex_m", f"must be >= 0 (0 = maximise the apex), got {target_apex_m!r}"
        )
    return value


def trapezoid_weights(unit_time: np.ndarray) -> np.ndarray:
    """Trapezoid-rule weights of nodes on [0, 1] (sum 1): times T_st they integrate over time."""
    steps = np.diff(unit_time)
    weights = np.zeros_like(unit_time)
    weights[:-1] += steps / 2.0
    weights[1:] += steps / 2.0
    return weights


def validate_config(config: KneeExtensorConfig) -> None:
    """Raise :class:`ConfigError` naming the first invalid field of ``config``."""
    require_positive("body_mass_kg", config.body_mass_kg)
    require_positive("link_length_m", config.link_length_m)
    require_positive("tau_max_nm", config.tau_max_nm)
    require_positive("omega_max_rad_s", config.omega_max_rad_s)
    for name in ("node_count", "max_iterations"):
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, f"expected an integer, got {value!r}")
    if config.node_count < 5:
        raise ConfigError("node_count", f"must be >= 5, got {config.node_count}")
    if config.node_count > 2000:
        raise ConfigError("node_count", f"must be <= 2000, got {config.node_count}")
    if config.max_iterations < 1:
        raise ConfigError("max_iterations", f"must be >= 1, got {config.max_iterations}")
    require_positive("solver_tolerance", config.solver_tolerance)
    ratio = require_finite("warm_start_limit_ratio", config.warm_start_limit_ratio)
    if ratio < 1.0:
        raise ConfigError("warm_start_limit_ratio", f"must be >= 1, got {ratio!r}")
    for name in (
        "hip_position_min_rad",
        "hip_position_max_rad",
        "knee_position_min_rad",
        "knee_position_max_rad",
        "crouch_min_height_m",
        "stance_time_min_s",
        "stance_time_max_s",
    ):
        require_finite(name, getattr(config, name))
    require_ordered(
        "hip_position_min_rad", config.hip_position_min_rad, config.hip_position_max_rad
    )
    require_ordered(
        "knee_position_min_rad", config.knee_position_min_rad, config.knee_position_max_rad
    )
    if not 0.0 < config.knee_position_min_rad:
        raise ConfigError(
            "knee_position_min_rad",
            f"must be > 0 (the knee-behind branch, away from the straight-leg singularity), "
            f"got {config.knee_position_min_rad}",
        )
    if not config.knee_position_max_rad < math.pi:
        raise ConfigError(
            "knee_position_max_rad", f"must be < pi, got {config.knee_position_max_rad}"
        )
    require_positive("stance_time_min_s", config.stance_time_min_s)
    require_ordered("stance_time_min_s", config.stance_time_min_s, config.stance_time_max_s)
    require_positive("crouch_min_height_m", config.crouch_min_height_m)
    if not config.crouch_min_height_m < config.max_height_m:
        raise ConfigError(
            "crouch_min_height_m",
            f"{config.crouch_min_height_m} m leaves no stroke below the extension limit "
            f"{config.max_height_m:.4f} m",
        )
    # Foot below the hip: q_hip = -pi/2 - q_knee/2; the hip box must allow part of the stroke.
    hip_low = -math.pi / 2.0 - config.knee_upper_rad / 2.0
    hip_high = -math.pi / 2.0 - config.knee_position_min_rad / 2.0
    if config.hip_position_max_rad < hip_low or config.hip_position_min_rad > hip_high:
        raise ConfigError(
            "hip_position_min_rad",
            f"hip range [{config.hip_position_min_rad}, {config.hip_position_max_rad}] rad "
            f"excludes every foot-below-hip pose [{hip_low:.3f}, {hip_high:.3f}] rad",
        )
    validate_limits(config, config.tau_max_nm, config.omega_max_rad_s)


def validate_limits(
    config: KneeExtensorConfig, tau_max_nm: Any, omega_max_rad_s: Any
) -> tuple[float, float]:
    """Check actuator limits for ``config``; returns them as floats.

    Raises:
        ConfigError: ``tau_max_nm`` / ``omega_max_rad_s`` not finite and positive, or a torque
            limit that cannot hold the body's weight even in the most extended allowed pose.
    """
    tau = require_positive("tau_max_nm", tau_max_nm)
    omega = require_positive("omega_max_rad_s", omega_max_rad_s)
    needed = config.holding_torque_nm(config.knee_position_min_rad)
    if tau <= needed:
        raise ConfigError(
            "tau_max_nm",
            f"{tau} N m cannot lift the weight {config.weight_n:.3f} N: holding it needs "
            f"more than {needed:.4f} N m even at the most extended knee angle "
            f"{config.knee_position_min_rad} rad",
        )
    return tau, omega


class KneeExtensorOptimiser:
    """The knee-extensor NLP, built once, solved many times (CasADi ``nlpsol`` + IPOPT).

    Args:
        config: Validated model, limits and solver settings.
        solver: ``"ipopt"`` (default, the reference), ``"fast"``, ``"sqp"`` (experimental:
            warm solves by an SQP on the reduced 6-variable NLP) or ``"reduced_ipm"`` (warm
            solves by an interior point on the reduced NLP), see :data:`SOLVERS`.
        dense_torque_bound: Also enforce the knee-torque bound at
            :data:`DENSE_TORQUE_POINTS_PER_INTERVAL` points between every two nodes (off by
            default: it makes solves 3-5 x slower, see ``docs/optimiser.md``).
    """

    def __init__(
        self,
        config: KneeExtensorConfig | None = None,
        solver: str = "ipopt",
        dense_torque_bound: bool = False,
    ) -> None:
        _single_threaded_blas()
        if solver not in SOLVERS:
            raise ConfigError("solver", f"must be one of {SOLVERS}, got {solver!r}")
        if dense_torque_bound and solver in ("sqp", "reduced_ipm"):
            raise ConfigError(
                "solver",
                f"{solver!r} solves the reduced NLP, which has no dense torque bound; use "
                "'ipopt' or 'fast' with dense_torque_bound",
            )
        self.solver = solver
        self.dense_torque_bound = bool(dense_torque_bound)
        self.config = config if config is not None else KneeExtensorConfig()
        c = self.config
        n = c.node_count
        self._s = np.linspace(0.0, 1.0, n)
        self._basis_force = bezier.bernstein_basis(FORCE_ORDER, self._s)
        self._basis_velocity = bezier.bernstein_basis(FORCE_ORDER + 1, self._s)
        self._basis_position = bezier.bernstein_basis(FORCE_ORDER + 2, self._s)
        dense_s = dense_unit_times(n, DENSE_TORQUE_POINTS_PER_INTERVAL)
        self._dense_basis_force = bezier.bernstein_basis(FORCE_ORDER, dense_s)
        self._dense_basis_position = bezier.bernstein_basis(FORCE_ORDER + 2, dense_s)
        self._previous: WarmStart | None = None
        self._previous_target: WarmStart | None = None  # h_max_m holds its target apex
        self.build_time_s = 0.0
        start = time.perf_counter()
        self._build()
        self.build_time_s = time.perf_counter() - start

    # --- layout -------------------------------------------------------------------------

    @property
    def variable_count(self) -> int:
        """Length of the decision vector: 6 + 4 N."""
        return 6 + 4 * self.config.node_count

    def _q_slice(self) -> slice:
        return slice(6, 6 + 2 * self.config.node_count)

    def _qd_slice(self) -> slice:
        n = self.config.node_count
        return slice(6 + 2 * n, 6 + 4 * n)

    # --- trajectory algebra (numpy and CasADi alike) ---------------------------------------

    def force_coefficients(self, alpha: Any) -> Any:
        """GRF Bezier coefficients ``[M g, alpha_1..alpha_4, 0]``."""
        w = self.config.weight_n
        if isinstance(alpha, (ca.SX, ca.MX)):
            return ca.vertcat(w, alpha, 0.0)
        return np.concatenate([[w], np.asarray(alpha, dtype=float).reshape(4), [0.0]])

    def trajectory_coefficients(
        self, z0: Any, alpha: Any, stance_time_s: Any
    ) -> tuple[Any, Any, Any]:
        """Force (order 5), velocity (order 6) and position (order 7) Bezier coefficients."""
        force = self.force_coefficients(alpha)
        acceleration = force / self.config.body_mass_kg - GRAVITY_M_S2
        velocity = bezier.integration_matrix(FORCE_ORDER, stance_time_s) @ acceleration
        position = bezier.integration_matrix(FORCE_ORDER + 1, stance_time_s) @ velocity + z0
        return force, velocity, position

    # --- build ----------------------------------------------------------------------------

    def _build(self) -> None:
        c = self.config
        n = c.node_count
        length = c.link_length_m
        x = ca.SX.sym("x", self.variable_count)
        p = ca.SX.sym("p", 2)  # [tau_max, omega_max]
        z0, alpha, stance = x[0], x[1:5], x[5]
        q = ca.reshape(x[self._q_slice()], 2, n)
        qd = ca.reshape(x[self._qd_slice()], 2, n)
        force_c, velocity_c, position_c = self.trajectory_coefficients(z0, alpha, stance)
        z = ca.DM(self._basis_position) @ position_c
        zd = ca.DM(self._basis_velocity) @ velocity_c
        fz = ca.DM(self._basis_force) @ force_c

        q1, q2 = q[0, :].T, q[1, :].T
        qd1, qd2 = qd[0, :].T, qd[1, :].T
        c1, s1 = ca.cos(q1), ca.sin(q1)
        c12, s12 = ca.cos(q1 + q2), ca.sin(q1 + q2)
        # Eq. 2.9: FK(q) + [0, z] = 0.
        fk_x = length * (c1 + c12)
        fk_z = length * (s1 + s12) + z
        # Eq. 2.10: J(q) qdot + [0, zdot] = 0, J = dFK/dq.
        vel_x = (-length * s1 - length * s12) * qd1 - length * s12 * qd2
        vel_z = (length * c1 + length * c12) * qd1 + length * c12 * qd2 + zd
        # tau = -J^T [0, F_z] (kinematics.joint_torques_from_ground_force).
        tau_hip = -(length * c1 + length * c12) * fz
        tau_knee = -(length * c12) * fz
        tau_max, omega_max = p[0], p[1]
        h_max = z[-1] + zd[-1] ** 2 / (2.0 * GRAVITY_M_S2)
        # Secondary objective of a target-apex solve: the copper-loss proxy sum_j int tau_j^2 dt
        # (trapezoid over the nodes times T_st); docs/optimiser.md, "Jump to a height".
        trapezoid = ca.DM(trapezoid_weights(self._s))
        joule_heat = stance * (ca.dot(trapezoid, tau_hip**2) + ca.dot(trapezoid, tau_knee**2))
        # Between the nodes: tau_knee = -l sin(q_knee / 2) F_z with cos(q_knee / 2) = z / 2l
        # (foot below the hip), squared so it is smooth: (l F_z / tau_max)^2 (1 - (z/2l)^2) <= 1.
        z_dense = ca.DM(self._dense_basis_position) @ position_c
        fz_dense = ca.DM(self._dense_basis_force) @ force_c
        tau_knee_dense_sq = (length * fz_dense / tau_max) ** 2 * (
            1.0 - (z_dense / (2.0 * length)) ** 2
        )

        inner = slice(1, n - 1)  # F(0) = M g and F(T) = 0 hold by construction
        groups = [
            ("fk_x", fk_x, 0.0, 0.0),
            ("fk_z", fk_z, 0.0, 0.0),
            ("vel_x", vel_x, 0.0, 0.0),
            ("vel_z", vel_z, 0.0, 0.0),
            ("tau_hip", tau_hip / tau_max, -1.0, 1.0),
            ("tau_knee", tau_knee / tau_max, -1.0, 1.0),
            ("omega_hip", qd1 / omega_max, -1.0, 1.0),
            ("omega_knee", qd2 / omega_max, -1.0, 1.0),
            ("force_z", fz[inner] / c.weight_n, 0.0, ca.inf),
            # Take off moving up: eq. 2.6 counts v_to^2, so without this bound a body falling
            # at take-off scores its falling speed as height (docs/optimiser.md, "Warm starts").
            ("take_off_speed", zd[n - 1 :], 0.0, ca.inf),
            # The apex: free when maximising, == target_apex_m in a target solve (its bounds
            # are set per solve, _constraint_bounds).
            ("apex", h_max, -ca.inf, ca.inf),
        ]
        if self.dense_torque_bound:
            groups.append(("tau_knee_dense", tau_knee_dense_sq, -ca.inf, 1.0))
        g_parts, lbg, ubg = [], [], []
        self._g_index: dict[str, slice] = {}
        offset = 0
        for name, expr, low, high in groups:
            size = int(expr.shape[0])
            g_parts.append(expr)
            lbg += [low] * size
            ubg += [high] * size
            self._g_index[name] = slice(offset, offset + size)
            offset += size
        g = ca.vertcat(*g_parts)
        self._lbg = np.array(lbg, dtype=float)
        self._ubg = np.array(ubg, dtype=float)

        lbx = np.full(self.variable_count, -np.inf)
        ubx = np.full(self.variable_count, np.inf)
        lbx[0], ubx[0] = c.min_height_m, c.max_height_m
        lbx[5], ubx[5] = c.stance_time_min_s, c.stance_time_max_s
        qs = self._q_slice()
        lbx[qs] = np.tile([c.hip_position_min_rad, c.knee_position_min_rad], n)
        ubx[qs] = np.tile([c.hip_position_max_rad, c.knee_upper_rad], n)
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
            "ipopt.tol": c.solver_tolerance,
            "ipopt.max_iter": c.max_iterations,
            "ipopt.nlp_scaling_method": "gradient-based",
        }
        self._problem, self._common_options = problem, common
        # reduced_ipm needs the IPOPT instances only as its fallbacks and for target solves:
        # built on first use (nearly all of the build time, which a sweep pays per chain set).
        lazy = self.solver == "reduced_ipm"
        self._solver_cold_instance: Any = (
            None if lazy else self._make_solver(self.solver, warm=False)
        )
        self._solver_warm_instance: Any = (
            None if lazy else self._make_solver(self.solver, warm=True)
        )
        self._sqp: ReducedSqp | None = ReducedSqp(self) if self.solver == "sqp" else None
        self._ipm: ReducedInteriorPoint | None = (
            ReducedInteriorPoint(ReducedKneeExtensorModel(self))
            if self.solver == "reduced_ipm"
            else None
        )
        # The reduced multipliers of the last SQP solution (its full x, lam_x, lam_g), or of the
        # last interior-point solution (its full x, the constraint multipliers, an empty array).
        self._reduced_multipliers: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._trajectory = ca.Function("trajectory", [x], [z, zd, fz, tau_hip, tau_knee, h_max])
        self._h_max = ca.Function("h_max", [x], [h_max])
        self._joule_heat = ca.Function("joule_heat", [x], [joule_heat])

    @property
    def _solver_cold(self) -> Any:
        """The cold IPOPT instance (built on first use for ``reduced_ipm``)."""
        if self._solver_cold_instance is None:
            self._solver_cold_instance = self._make_solver(self.solver, warm=False)
        return self._solver_cold_instance

    @property
    def _solver_warm(self) -> Any:
        """The warm IPOPT instance (built on first use for ``reduced_ipm``)."""
        if self._solver_warm_instance is None:
            self._solver_warm_instance = self._make_solver(self.solver, warm=True)
        return self._solver_warm_instance

    def _make_solver(self, solver: str, warm: bool) -> Any:
        """The cold or warm IPOPT instance of ``solver`` on the built NLP."""
        options = dict(self._common_options)
        if not warm:
            return ca.nlpsol(f"knee_extensor_{solver}_cold", "ipopt", self._problem, options)
        options.update(WARM_IPOPT_OPTIONS)
        if solver == "fast":
            options.update(FAST_WARM_OPTIONS)
        return ca.nlpsol(f"knee_extensor_{solver}_warm", "ipopt", self._problem, options)

    # --- initial guesses -------------------------------------------------------------------

    def initial_guess(self) -> np.ndarray:
        """A cold start: deepest crouch, a push of 2-4 M g reaching 70 % of the stroke.

        (Measured: IPOPT reaches the same optimum from pushes of 3-8 M g and 50-90 % of the
        stroke; a gentle guess of 1.5 M g over 0.15 s converges to a slow creep instead.)
        """
        return self._push_guess(0.0, (4.0, 4.0, 3.0, 2.0), 0.7)

    def cold_guesses(self) -> tuple[np.ndarray, ...]:
        """The deterministic cold starts, in the order of ``COLD_START_NAMES``.

        ``default`` is :meth:`initial_guess`; ``late_push`` a push rising to 6 M g late in the
        stroke, reaching 90 % of it; ``shallow_crouch`` starts a quarter of the stroke higher,
        with an early 6 M g push reaching 50 % of the stroke.
        """
        return (
            self.initial_guess(),
            self._push_guess(0.0, (3.0, 5.0, 6.0, 4.0), 0.9),
            self._push_guess(0.25, (6.0, 5.0, 3.0, 1.0), 0.5),
        )

    def _push_guess(
        self, crouch_fraction: float, alpha_weights: tuple[float, ...], stroke_fraction: float
    ) -> np.ndarray:
        """Start ``crouch_fraction`` of the stroke above the deepest crouch, push with GRF
        coefficients ``alpha_weights`` x M g, timed to cover ``stroke_fraction`` of the rest."""
        c = self.config
        z0 = c.min_height_m + crouch_fraction * (c.max_height_m - c.min_height_m)
        alpha = np.array(alpha_weights) * c.weight_n
        _, _, unit = self.trajectory_coefficients(0.0, alpha, 1.0)
        target = z0 + stroke_fraction * (c.max_height_m - z0)
        stance = float(np.sqrt((target - z0) / float(unit[-1])))
        stance = float(np.clip(stance, c.stance_time_min_s, c.stance_time_max_s))
        return self._complete_guess(z0, alpha, stance)

    def _complete_guess(self, z0: float, alpha: np.ndarray, stance: float) -> np.ndarray:
        """Decision vector whose joint entries follow the Bezier z, z_dot by IK."""
        c = self.config
        _, velocity_c, position_c = self.trajectory_coefficients(z0, alpha, stance)
        z = np.clip(self._basis_position @ position_c, c.min_height_m, c.max_height_m)
        zd = self._basis_velocity @ velocity_c
        x = np.zeros(self.variable_count)
        x[0], x[1:5], x[5] = z0, alpha, stance
        q = np.zeros((c.node_count, 2))
        qd = np.zeros((c.node_count, 2))
        for k in range(c.node_count):
            q[k] = knee_extensor_pose(float(z[k]), c.link_length_m)
            jac = foot_jacobian(q[k, 0], q[k, 1], c.link_length_m, c.link_length_m)
            qd[k] = np.linalg.solve(jac, [0.0, -zd[k]])
        x[self._q_slice()] = q.reshape(-1)
        x[self._qd_slice()] = qd.reshape(-1)
        return x

    def decision_vector_from_plan(self, plan: JumpPlan) -> np.ndarray:
        """The decision vector of a plan (its ``extras`` hold ``z0`` and ``alpha_1..4``).

        Plans of another node count are re-sampled through their Bezier coefficients.

        Raises:
            ValueError: if the plan lacks the extras.
        """
        try:
            z0 = float(plan.extras["z0"])
            alpha = np.array([float(plan.extras[f"alpha_{i}"]) for i in range(1, 5)])
        except KeyError as error:
            raise ValueError(f"plan extras lack {error.args[0]!r}; cannot warm-start") from None
        stance = float(plan.extras.get("stance_time_s", plan.stance_time_s))
        if plan.node_count != self.config.node_count:
            return self._complete_guess(z0, alpha, stance)
        x = np.zeros(self.variable_count)
        x[0], x[1:5], x[5] = z0, alpha, stance
        x[self._q_slice()] = np.column_stack(
            [plan.hip_position_rad, plan.knee_position_rad]
        ).reshape(-1)
        x[self._qd_slice()] = np.column_stack(
            [plan.hip_velocity_rad_s, plan.knee_velocity_rad_s]
        ).reshape(-1)
        return x

    # --- solve ----------------------------------------------------------------------------

    @property
    def has_previous_solution(self) -> bool:
        """Whether a successful solve is cached for warm-starting the next one."""
        return self._previous is not None

    def reset(self) -> None:
        """Forget the previous solution (the next solve starts cold)."""
        self._previous = None
        self._previous_target = None
        self._reduced_multipliers = None

    def solve(
        self,
        tau_max_nm: float | None = None,
        omega_max_rad_s: float | None = None,
        warm_start: JumpPlan | None = None,
        target_apex_m: float | None = None,
    ) -> JumpPlan:
        """Maximise h_max under the given limits (defaults: the config's), or jump to a target.

        ``target_apex_m`` None or 0 maximises. A target > 0 plans a jump whose apex equals it
        with the least Joule heat (:meth:`_solve_target`, docs/optimiser.md "Jump to a
        height"): the maximum at these limits is solved first (or reused), which tells
        feasibility and warm-starts the target solve.

        Starts from ``warm_start`` if given, else from the previous successful solution, else
        from :meth:`initial_guess` (cold). The policy (:mod:`._warm_start`): a start is used only
        if it is a success at nearby limits (each within a factor ``warm_start_limit_ratio``);
        a warm result that fails, takes more than 40 iterations (``WARM_START_MAX_ITERATIONS``) or
        falls below its start although the limits only grew is checked by a cold solve, and the
        better of the two is returned.

        Returns:
            A frozen JumpPlan; ``success=False`` with IPOPT's status if the solver failed
            (its scalars are NaN then). ``extras["warm_started"]`` is 1 if the returned optimum
            came from a warm start, ``extras["cold_checked"]`` 1 if a cold solve checked it,
            ``extras["start"]`` the index into ``COLD_START_NAMES`` of the cold start that won
            (-1: the warm start), ``extras["fallback"]`` 1 if the fast warm solve failed and the
            reference IPOPT (cold) was run, or the SQP run failed and the reference IPOPT warm
            solve was run.

        Raises:
            ConfigError: invalid limits (not finite/positive, or unable to lift the weight), or
                a negative or non-finite ``target_apex_m``.
            ValueError: ``warm_start`` lacks the extras a warm start needs.
        """
        c = self.config
        tau, omega = validate_limits(
            c,
            c.tau_max_nm if tau_max_nm is None else tau_max_nm,
            c.omega_max_rad_s if omega_max_rad_s is None else omega_max_rad_s,
        )
        target = validate_target_apex(target_apex_m)
        if target > 0.0:
            return self._solve_target(tau, omega, target, warm_start)
        params = np.array([tau, omega])
        start = time.perf_counter()
        warm = self._warm_start_for((tau, omega), warm_start)
        cold_checked, fallback, start_index = False, False, -1
        if warm is None:
            outcome, iterations, start_index = self._solve_cold(params)
        elif self._sqp is not None or self._ipm is not None:
            if self._sqp is not None:
                outcome = self._run_sqp(self._sqp, warm, params)
            else:
                assert self._ipm is not None
                outcome = self._run_ipm(self._ipm, warm, params)
            iterations = outcome.iterations
            if not outcome.success:  # the reference IPOPT warm solve (primal start)
                fallback = True
                outcome = self._run(self._solver_warm, warm.x, params, {})
                iterations += outcome.iterations
        else:
            outcome = self._run(self._solver_warm, warm.x, params, warm.multipliers())
            iterations = outcome.iterations
            # A failed fast warm solve falls back to the reference IPOPT: the cold check below
            # runs it (cold solves are the reference's).
            fallback = self.solver == "fast" and not outcome.success
        if warm is not None and outcome.needs_cold_check(
            warm, limits_grew(warm.limits, (tau, omega))
        ):
            cold, cold_iterations, cold_index = self._solve_cold(params)
            iterations += cold_iterations
            cold_checked = True
            if cold.at_least_as_good_as(outcome):
                outcome, start_index = cold, cold_index
        elapsed = time.perf_counter() - start
        if outcome.success:  # a failure keeps the previous success, and is never a start
            full = outcome.lam_x.size == self.variable_count  # else the SQP's reduced ones
            self._previous = WarmStart(
                outcome.x,
                outcome.lam_x if full else None,
                outcome.lam_g if full else None,
                (tau, omega),
                outcome.h_max_m,
            )
        return self._plan_from_solution(
            outcome.x,
            tau,
            omega,
            outcome.success,
            outcome.status,
            iterations,
            elapsed,
            {
                "warm_started": float(outcome.warm and outcome.success),
                "cold_checked": float(cold_checked),
                "start": float(start_index),
                "fallback": float(fallback),
            },
        )

    def _solve_target(
        self, tau: float, omega: float, target: float, warm_start: JumpPlan | None
    ) -> JumpPlan:
        """Jump to ``target`` (m) with the least Joule heat at limits ``tau``, ``omega``: the
        shared policy :func:`~._target_apex.solve_target_apex` (maximum first, reused at equal
        limits; infeasible targets fail naming the highest feasible apex). The target runs
        start, primal only under the cold barrier settings, from the previous target solution
        at these limits or the maximum's; the reference IPOPT runs them whatever ``solver``
        (measured at 9.7 N m / 37 rad/s: from the maximum 17-23 iterations for most targets,
        133-143 or a failure for some; cold 23-41, to the same optimum; docs/optimiser.md)."""
        params = np.array([tau, omega])

        def run_target(x0: np.ndarray, warm: bool) -> SolveOutcome:
            outcome = self._run(self._solver_cold, x0, params, {}, target)
            return dataclasses.replace(outcome, warm=warm)

        plan, kept = solve_target_apex(
            target,
            (tau, omega),
            fresh_maximum=warm_start is not None,
            solve_maximum=lambda: self.solve(tau, omega, warm_start),
            current_maximum=lambda: self._previous,
            previous_target=self._previous_target,
            lowest_apex_m=self.config.max_height_m,
            run_target=run_target,
            cold_guess=self.initial_guess,
            joule_heat=self._joule_heat_of,
            make_plan=lambda x, success, status, iterations, elapsed, extras: (
                self._plan_from_solution(
                    x, tau, omega, success, status, iterations, elapsed, extras
                )
            ),
        )
        if kept is not None:
            self._previous_target = kept
        return plan

    def _joule_heat_of(self, x: np.ndarray) -> float:
        """The Joule-heat proxy sum_j int tau_j^2 dt of a decision vector (N^2 m^2 s)."""
        return float(np.asarray(self._joule_heat(x)).reshape(-1)[0])

    def _constraint_bounds(self, target_apex_m: float) -> tuple[np.ndarray, np.ndarray]:
        """``lbg``, ``ubg``: the apex row free (maximise, target 0) or fixed at the target."""
        if target_apex_m <= 0.0:
            return self._lbg, self._ubg
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        lbg[self._g_index["apex"]] = target_apex_m
        ubg[self._g_index["apex"]] = target_apex_m
        return lbg, ubg

    def _solve_cold(self, params: np.ndarray) -> tuple[SolveOutcome, int, int]:
        """Cold solves from every :meth:`cold_guesses` start; the best result wins (a later start
        only if higher by more than ``MONOTONE_TOLERANCE_M``, so that solver noise does not pick
        the start). Returns it, the iterations of all runs and its start index."""
        best: SolveOutcome | None = None
        best_index, iterations = 0, 0
        for index, guess in enumerate(self.cold_guesses()):
            outcome = None
            if self._ipm is not None:  # reduced_ipm: its interior point first, IPOPT if it fails
                attempt = self._run_ipm_from(self._ipm, guess, params, None, warm=False)
                iterations += attempt.iterations
                outcome = attempt if attempt.success else None
            if outcome is None:
                outcome = self._run(self._solver_cold, guess, params, {})
                iterations += outcome.iterations
            if best is None or (
                outcome.success
                and (not best.success or outcome.h_max_m > best.h_max_m + MONOTONE_TOLERANCE_M)
            ):
                best, best_index = outcome, index
        assert best is not None
        return best, iterations, best_index

    def _warm_start_for(
        self, limits: tuple[float, float], warm_start: JumpPlan | None
    ) -> WarmStart | None:
        """The start of a solve at ``limits``, or None for a cold start (see :meth:`solve`)."""
        candidate: WarmStart | None = self._previous
        if warm_start is not None:
            x0 = self.decision_vector_from_plan(warm_start)  # raises on a plan without extras
            if not (warm_start.success and math.isfinite(warm_start.h_max_m)):
                return None
            if candidate is None or not candidate.is_solution(x0):
                limits_of_plan = (float(warm_start.tau_max_nm), float(warm_start.omega_max_rad_s))
                candidate = WarmStart(x0, None, None, limits_of_plan, float(warm_start.h_max_m))
        if candidate is None:
            return None
        if not limits_near(candidate.limits, limits, self.config.warm_start_limit_ratio):
            return None
        return candidate

    def _run(
        self,
        solver: Any,
        x0: np.ndarray,
        params: np.ndarray,
        multipliers: dict[str, np.ndarray],
        target_apex_m: float = 0.0,
    ) -> SolveOutcome:
        """One IPOPT run from ``x0`` (clipped into the bounds); a target > 0 fixes the apex and
        minimises the Joule-heat proxy instead of maximising the apex."""
        lbg, ubg = self._constraint_bounds(target_apex_m)
        return run_ipopt(
            solver,
            x0,
            params,
            (self._lbx, self._ubx, lbg, ubg),
            target_apex_m,
            lambda x: float(np.asarray(self._h_max(x)).reshape(-1)[0]),
            warm=solver is self._solver_warm_instance,
            multipliers=multipliers,
        )

    def _run_sqp(self, sqp: ReducedSqp, warm: WarmStart, params: np.ndarray) -> SolveOutcome:
        """One SQP run on the reduced NLP from ``warm`` (with the SQP's multipliers when
        ``warm`` is its last solution); the outcome's ``x`` is the full decision vector (joints
        by the closed-form inverse kinematics), its multipliers the reduced ones."""
        lam_x = lam_g = None
        known = self._reduced_multipliers
        if known is not None and warm.is_solution(known[0]) and known[1].size == 6:
            lam_x, lam_g = known[1], known[2]
        result = sqp.solve(sqp.to_scaled(warm.x), params, lam_x, lam_g)
        x = np.zeros(self.variable_count)
        x[:6] = result.y * sqp.scale
        q, qd = sqp.joints(result.y, self.config.link_length_m)
        x[self._q_slice()] = q.reshape(-1)
        x[self._qd_slice()] = qd.reshape(-1)
        h_max = math.nan
        if result.success:
            h_max = float(np.asarray(sqp.nodes(result.y)[4]).reshape(-1)[0])
            self._reduced_multipliers = (x, result.lam_x, result.lam_g)
        return SolveOutcome(
            x=x,
            lam_x=result.lam_x,
            lam_g=result.lam_g,
            success=result.success,
            status=result.status,
            iterations=result.iterations,
            h_max_m=h_max,
            warm=True,
        )

    def _run_ipm(
        self, ipm: ReducedInteriorPoint, warm: WarmStart, params: np.ndarray
    ) -> SolveOutcome:
        """One interior-point run on the reduced NLP from ``warm`` (with its own multipliers
        when ``warm`` is its last solution, else ``mu / s``); the outcome's ``x`` is the full
        decision vector (joints by the closed-form inverse kinematics)."""
        multipliers = None
        known = self._reduced_multipliers
        if known is not None and warm.is_solution(known[0]) and known[1].size != 6:
            multipliers = known[1]
        return self._run_ipm_from(ipm, warm.x, params, multipliers, warm=True)

    def _run_ipm_from(
        self,
        ipm: ReducedInteriorPoint,
        x0: np.ndarray,
        params: np.ndarray,
        multipliers: np.ndarray | None,
        warm: bool,
    ) -> SolveOutcome:
        """One interior-point run from the full decision vector ``x0``: warm (``mu_init``
        1e-6, :data:`~._reduced_ipm.IPM_MAX_ITERATIONS`) or from a cold start
        (:data:`~._reduced_ipm.IPM_COLD_MU`, :data:`~._reduced_ipm.IPM_COLD_MAX_ITERATIONS`)."""
        model = ipm.model
        assert isinstance(model, ReducedKneeExtensorModel)
        result = ipm.solve(
            np.asarray(x0[:6], dtype=float) / model.scale,
            params,
            multipliers,
            mu_init=IPM_WARM_MU if warm else IPM_COLD_MU,
            tolerance=self.config.solver_tolerance,
            max_iterations=None if warm else IPM_COLD_MAX_ITERATIONS,
        )
        x = np.array(x0, dtype=float)  # a failed run's iterate is not kept
        h_max = math.nan
        if result.success:
            x[:6] = result.y * model.scale
            q, qd = model.joints(result.y)
            x[self._q_slice()] = q.reshape(-1)
            x[self._qd_slice()] = qd.reshape(-1)
            h_max = float(model.nodes(result.y)[4][0])
            self._reduced_multipliers = (x, result.multipliers, np.zeros(0))
        return SolveOutcome(
            x=x,
            lam_x=result.multipliers,
            lam_g=np.zeros(0),
            success=result.success,
            status=result.status,
            iterations=result.iterations,
            h_max_m=h_max,
            warm=warm,
        )

    def _plan_from_solution(
        self,
        x_opt: np.ndarray,
        tau: float,
        omega: float,
        success: bool,
        status: str,
        iterations: int,
        elapsed_s: float,
        extras: Mapping[str, float] | None = None,
    ) -> JumpPlan:
        z, zd, fz, tau_hip, tau_knee, h_max = (
            np.asarray(v).reshape(-1) for v in self._trajectory(x_opt)
        )
        heat = self._joule_heat_of(x_opt) if success else math.nan
        extras = {**(extras or {}), "joule_heat_proxy_nm2s": heat}
        return plan_from_solution(
            x_opt,
            self._s,
            z_m=z,
            z_dot_m_s=zd,
            force_z_n=fz,
            hip_torque_nm=tau_hip,
            knee_torque_nm=tau_knee,
            h_max_m=float(h_max[0]),
            success=success,
            status=status,
            iterations=iterations,
            solve_time_s=elapsed_s,
            tau_max_nm=tau,
            omega_max_rad_s=omega,
            extras=extras,
        )

    # --- dense evaluation (for checks between nodes) ---------------------------------------

    def dense_trajectory(self, plan: JumpPlan, samples: int = 2000) -> dict[str, np.ndarray]:
        """Re-sample a plan's Bezier trajectory densely, joints by inverse kinematics.

        Returns:
            Arrays ``time_s, z_m, z_dot_m_s, force_z_n, hip/knee position, velocity, torque``.
        """
        c = self.config
        z0 = plan.extras["z0"]
        alpha = np.array([plan.extras[f"alpha_{i}"] for i in range(1, 5)])
        stance = plan.extras["stance_time_s"]
        force_c, velocity_c, position_c = self.trajectory_coefficients(z0, alpha, stance)
        s = np.linspace(0.0, 1.0, samples)
        z = bezier.evaluate(position_c, s)
        zd = bezier.evaluate(velocity_c, s)
        fz = bezier.evaluate(force_c, s)
        out = {
            name: np.zeros(samples)
            for name in (
                "hip_position_rad",
                "knee_position_rad",
                "hip_velocity_rad_s",
                "knee_velocity_rad_s",
                "hip_torque_nm",
                "knee_torque_nm",
            )
        }
        for k in range(samples):
            height = float(np.clip(z[k], 1e-9, 2.0 * c.link_length_m))
            q1, q2 = knee_extensor_pose(height, c.link_length_m)
            jac = foot_jacobian(q1, q2, c.link_length_m, c.link_length_m)
            qd = np.linalg.solve(jac, [0.0, -zd[k]])
            tau = -jac.T @ np.array([0.0, fz[k]])
            out["hip_position_rad"][k], out["knee_position_rad"][k] = q1, q2
            out["hip_velocity_rad_s"][k], out["knee_velocity_rad_s"][k] = qd
            out["hip_torque_nm"][k], out["knee_torque_nm"][k] = tau
        out.update({"time_s": s * stance, "z_m": z, "z_dot_m_s": zd, "force_z_n": fz})
        return out

    def bound_violations(self, plan: JumpPlan, dense: bool = False) -> dict[str, float]:
        """Worst violation (>= 0, in each bound's unit) of every bound, at the nodes or densely.

        Keys: ``hip_position``, ``knee_position``, ``hip_velocity``, ``knee_velocity``,
        ``hip_torque``, ``knee_torque`` (against the plan's limits), ``force_z`` (>= 0),
        ``crouch`` (z >= ``min_height_m``) and ``extension`` (z <= ``max_height_m``).
        """
        c = self.config
        data: Mapping[str, np.ndarray] = (
            self.dense_trajectory(plan)
            if dense
            else {
                "hip_position_rad": plan.hip_position_rad,
                "knee_position_rad": plan.knee_position_rad,
                "hip_velocity_rad_s": plan.hip_velocity_rad_s,
                "knee_velocity_rad_s": plan.knee_velocity_rad_s,
                "hip_torque_nm": plan.hip_torque_nm,
                "knee_torque_nm": plan.knee_torque_nm,
                "force_z_n": plan.force_z_n,
                "z_m": plan.z_m,
            }
        )

        def over(values: np.ndarray, low: float, high: float) -> float:
            return float(max(0.0, np.max(low - values), np.max(values - high)))

        tau, omega = plan.tau_max_nm, plan.omega_max_rad_s
        return {
            "hip_position": over(
                data["hip_position_rad"], c.hip_position_min_rad, c.hip_position_max_rad
            ),
            "knee_position": over(
                data["knee_position_rad"], c.knee_position_min_rad, c.knee_upper_rad
            ),
            "hip_velocity": over(data["hip_velocity_rad_s"], -omega, omega),
            "knee_velocity": over(data["knee_velocity_rad_s"], -omega, omega),
            "hip_torque": over(data["hip_torque_nm"], -tau, tau),
            "knee_torque": over(data["knee_torque_nm"], -tau, tau),
            "force_z": over(data["force_z_n"], 0.0, np.inf),
            "crouch": over(data["z_m"], c.min_height_m, np.inf),
            "extension": over(data["z_m"], -np.inf, c.max_height_m),
        }
