"""The jump plan record: what the optimiser returns and the controller executes."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from qddleg_core import GRAVITY_M_S2

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class JointLimits:
    """The actuator limits an optimiser imposed on one joint (joint side, after the gear).

    A box (the knee-extensor model, or a ``box`` actuator) has no voltage line: its
    ``stall_torque_nm`` and ``no_load_speed_rad_s`` are None. The motor line of the detailed
    model is ``|tau + (stall / w0) omega| <= stall`` with ``|tau| <= peak`` and
    ``|omega| <= speed_limit``.

    Attributes:
        peak_torque_nm: ``|tau| <= peak`` (N m).
        speed_limit_rad_s: ``|omega| <= limit`` (rad/s).
        stall_torque_nm: Voltage-line torque intercept (N m), None for a box.
        no_load_speed_rad_s: Voltage-line speed intercept (rad/s), None for a box.
        gear_ratio: Gear ratio the motor curve was taken through, None when the limits are
            already effective ones (the knee-extensor box).
    """

    peak_torque_nm: float
    speed_limit_rad_s: float
    stall_torque_nm: float | None = None
    no_load_speed_rad_s: float | None = None
    gear_ratio: float | None = None

    @property
    def is_box(self) -> bool:
        """Whether there is no voltage line (only the peak torque and the speed limit)."""
        return self.stall_torque_nm is None


@dataclass(frozen=True, eq=False)
class JumpPlan:
    """A stance-phase jump trajectory on the time grid of the optimiser's nodes.

    Arrays all have the length of ``time_s`` (N nodes from 0 to ``stance_time_s``).
    Joint quantities follow :mod:`qddleg_core.kinematics` conventions; torques are the
    motor torques at the joints.

    Attributes:
        time_s: Node times from the start of push-off (s).
        z_m: Hip (carriage) height above the ground (m).
        z_dot_m_s: Hip vertical velocity (m/s).
        force_z_n: Vertical ground reaction force on the foot (N).
        hip_position_rad, hip_velocity_rad_s, hip_torque_nm: Hip joint trajectory.
        knee_position_rad, knee_velocity_rad_s, knee_torque_nm: Knee joint trajectory.
        h_to_m: Hip height at take-off (m).
        v_to_m_s: Hip vertical speed at take-off (m/s).
        h_max_m: Apex hip height implied by take-off, h_to + v_to^2 / 2g (m), eq. 2.6.
        stance_time_s: Push-off duration T_st (s).
        success: Whether the solver converged to a feasible point.
        status: Solver status string (IPOPT's return status, or a reason).
        iterations: Solver iterations.
        solve_time_s: Wall time of the solve (s).
        tau_max_nm: Knee torque limit the plan was solved with (N m).
        omega_max_rad_s: Knee speed limit the plan was solved with (rad/s).
        extras: Free-form scalar metadata (e.g. the Bezier coefficients and ``z0``: enough
            to warm-start another solve).
        model: The optimiser model that produced the plan (``knee_extensor`` |
            ``detailed_leg``); ``""`` when unknown (a plan received without its info).
        joint_limits: The limits solved with per actuated joint (``hip``, ``knee``); empty
            when unknown.
    """

    time_s: FloatArray
    z_m: FloatArray
    z_dot_m_s: FloatArray
    force_z_n: FloatArray
    hip_position_rad: FloatArray
    hip_velocity_rad_s: FloatArray
    hip_torque_nm: FloatArray
    knee_position_rad: FloatArray
    knee_velocity_rad_s: FloatArray
    knee_torque_nm: FloatArray
    h_to_m: float
    v_to_m_s: float
    h_max_m: float
    stance_time_s: float
    success: bool
    status: str
    iterations: int = 0
    solve_time_s: float = 0.0
    tau_max_nm: float = float("nan")
    omega_max_rad_s: float = float("nan")
    extras: dict[str, float] = field(default_factory=dict)
    model: str = ""
    joint_limits: Mapping[str, JointLimits] = field(default_factory=dict)

    @property
    def node_count(self) -> int:
        """Number of time nodes N."""
        return int(self.time_s.shape[0])

    @property
    def peak_force_n(self) -> float:
        """Largest vertical ground force of the plan (N)."""
        return float(np.max(self.force_z_n))

    @staticmethod
    def apex_height_m(take_off_height_m: float, take_off_speed_m_s: float) -> float:
        """Ballistic apex h_to + v_to^2 / 2g (eq. 2.6)."""
        return take_off_height_m + take_off_speed_m_s**2 / (2.0 * GRAVITY_M_S2)

    @property
    def take_off_apex_m(self) -> float:
        """The apex of the hip's own take-off, h_to + v_to^2 / 2g: the plan's ``h_max_m`` for
        the knee-extensor model, not for the detailed leg (whose apex is that of the centre of
        mass with the take-off configuration frozen)."""
        return self.apex_height_m(self.h_to_m, self.v_to_m_s)

    @property
    def is_described(self) -> bool:
        """Whether the plan knows its model (and so its limits and predicted apex)."""
        return bool(self.model)

    def summary(self) -> dict[str, float | int | str | bool]:
        """The service summary: SI scalars keyed as the `/qddleg/optimise` reply documents."""
        return {
            "h_max": self.h_max_m,
            "h_to": self.h_to_m,
            "v_to": self.v_to_m_s,
            "stance_time": self.stance_time_s,
            "peak_force": self.peak_force_n,
            "solve_time_ms": self.solve_time_s * 1e3,
            "iterations": self.iterations,
            "status": self.status,
            "success": self.success,
            "tau_max": self.tau_max_nm,
            "omega_max": self.omega_max_rad_s,
            "model": self.model,
        }


@dataclass(frozen=True)
class PlanInfo:
    """What a plan's points do not say: its model, limits, predicted apex and warm start.

    The record behind ``/qddleg/jump_plan_info`` (:mod:`qddleg_msgs_py.conversions`), paired
    with the plan by the plan's header stamp ``plan_stamp_ns``. ``h_to_m``, ``v_to_m_s``,
    ``stance_time_s`` and ``node_count`` repeat what the points give, so a consumer can check
    that the info describes the plan it has (:meth:`mismatch`).

    Attributes:
        plan_stamp_ns: The plan message's header stamp (ns), the pairing key.
        model: ``knee_extensor`` | ``detailed_leg``.
        predicted_apex_m: The optimiser's apex (``JumpPlan.h_max_m``, m).
        h_to_m, v_to_m_s, stance_time_s, node_count: As the plan's.
        tau_max_nm, omega_max_rad_s: The knee limits the plan records (N m, rad/s).
        joint_limits: Per actuated joint, the limits solved with.
        status, iterations, solve_time_s: The solver's outcome.
        extras: ``JumpPlan.extras`` (warm start: ``z0``, ``alpha_1..4``, ``stance_time_s``,
            ``node_count``; detailed leg also ``gear_ratio``, ``z_com0_m``, ...).
    """

    plan_stamp_ns: int
    model: str
    predicted_apex_m: float
    h_to_m: float
    v_to_m_s: float
    stance_time_s: float
    node_count: int
    tau_max_nm: float
    omega_max_rad_s: float
    joint_limits: Mapping[str, JointLimits]
    status: str
    iterations: int
    solve_time_s: float
    extras: Mapping[str, float]

    @staticmethod
    def of_plan(plan: JumpPlan, plan_stamp_ns: int) -> PlanInfo:
        """The info of ``plan`` published with the stamp ``plan_stamp_ns``."""
        return PlanInfo(
            plan_stamp_ns=int(plan_stamp_ns),
            model=plan.model,
            predicted_apex_m=float(plan.h_max_m),
            h_to_m=float(plan.h_to_m),
            v_to_m_s=float(plan.v_to_m_s),
            stance_time_s=float(plan.stance_time_s),
            node_count=plan.node_count,
            tau_max_nm=float(plan.tau_max_nm),
            omega_max_rad_s=float(plan.omega_max_rad_s),
            joint_limits=dict(plan.joint_limits),
            status=plan.status,
            iterations=int(plan.iterations),
            solve_time_s=float(plan.solve_time_s),
            extras={str(k): float(v) for k, v in plan.extras.items()},
        )

    def mismatch(self, plan: JumpPlan, tolerance: float = 1e-6) -> str | None:
        """Why this info does not describe ``plan`` (None if it does)."""
        if plan.node_count != self.node_count:
            return f"info describes {self.node_count} nodes, the plan has {plan.node_count}"
        for label, mine, theirs in (
            ("h_to_m", self.h_to_m, plan.h_to_m),
            ("v_to_m_s", self.v_to_m_s, plan.v_to_m_s),
            ("stance_time_s", self.stance_time_s, plan.stance_time_s),
        ):
            if not math.isclose(mine, theirs, rel_tol=tolerance, abs_tol=tolerance):
                return f"info {label} {mine:.9g} differs from the plan's {theirs:.9g}"
        return None

    def describe(self, plan: JumpPlan) -> JumpPlan:
        """``plan`` with this info's model, limits, apex, solver outcome and extras."""
        return dataclasses.replace(
            plan,
            h_max_m=self.predicted_apex_m,
            model=self.model,
            tau_max_nm=self.tau_max_nm,
            omega_max_rad_s=self.omega_max_rad_s,
            joint_limits=dict(self.joint_limits),
            status=self.status,
            iterations=self.iterations,
            solve_time_s=self.solve_time_s,
            extras=dict(self.extras),
        )
