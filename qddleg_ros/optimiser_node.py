"""The ``optimiser`` node: the jump optimisers as a ROS 2 service.

``model`` chooses the model: ``knee_extensor`` (thesis chapter 2, the box ``tau_max`` /
``omega_max``) or ``detailed_leg`` (link masses, rotor inertia, foot offset and the motor's
torque-speed line through the gear ratio of ``leg_description``: the plan the realistic
stand's controller accepts).

* Service ``/qddleg/optimise`` (std_srvs/srv/Trigger): solves with the current parameters;
  replies ``success=True`` and a JSON summary in ``message`` (keys ``h_max``, ``h_to``,
  ``v_to``, ``stance_time``, ``solve_time_ms``, ``iterations``, ``status``, ``warm_started``,
  ``cold_checked``, ``start``, ``target_apex_m``, ``joule_heat_proxy_nm2s`` ...; SI units), or
  ``success=False`` and the reason (nothing is published then).
* ``target_apex_m`` (m): 0 maximises the apex; a target > 0 plans a jump to that apex with the
  least Joule heat (``solve(target_apex_m=...)``, docs/optimiser.md "Jump to a height"). An
  infeasible target fails with a reason naming the highest feasible apex. It is an argument of
  the solve, not of the model: changing it never rebuilds the NLP.
* Topic ``/qddleg/jump_plan`` (trajectory_msgs/JointTrajectory, transient-local reliable): the
  latest plan (joints rail/hip/knee; see :mod:`qddleg_msgs_py.conversions`).
* Topic ``/qddleg/jump_plan_info`` (std_msgs/String JSON, latched alike): the plan's model,
  limits (the knee-extensor box, or per joint the motor line through the gear ratio), predicted
  apex, solver outcome and warm-start data, keyed by the plan's stamp. Published *before* the
  plan of every successful solve: a live subscriber then holds the info when the plan arrives
  and takes the plan once, described; a late joiner gets both latched samples in either order
  and :class:`~qddleg_msgs_py.conversions.PlanPairing` pairs them by stamp.
* Topic ``/diagnostics`` at 1 Hz.
* ``solver``: the warm-solve method (``ipopt``, the reference and default, ``fast``, ``sqp``,
  ``reduced_ipm``; docs/optimiser.md); changing it rebuilds the optimiser. Cold and target
  solves are the reference IPOPT's whatever the choice.
* Parameters: every :class:`~qddleg_core.optimisation.knee_extensor.KneeExtensorConfig` field,
  ``tau_max`` (N m) and ``omega_max`` (rad/s) being the effective, after-gear limits; invalid
  values are rejected with a reason and the node keeps its last good values. Changing a model
  field rebuilds the NLP at the next solve, which then starts cold; changing only the limits
  does not, and the solve warm-starts from the previous one if its limits are near
  (``warm_start_limit_ratio``), else starts cold.

The solve runs in its own callback group under a MultiThreadedExecutor, so parameter services
and diagnostics stay responsive during a solve.
"""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from collections.abc import Sequence
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from qddleg_core.errors import ConfigError
from qddleg_core.leg import LegDescription, load_leg_description, resolve_leg_path
from qddleg_core.optimisation._warm_start import start_name
from qddleg_core.optimisation.detailed_leg import (
    _HUGE,  # ActuatorLimits' documented stand-in for an inactive voltage line
    DETAILED_LEG_SOLVERS,
    ActuatorLimits,
    DetailedLegOptimiser,
)
from qddleg_core.optimisation.knee_extensor import (
    SERVICE_PARAMETERS,
    SOLVERS,
    KneeExtensorConfig,
    KneeExtensorOptimiser,
)
from qddleg_core.plan import JointLimits, JumpPlan
from qddleg_core.records import HealthStatus
from qddleg_msgs_py.conversions import MessageError, diagnostics_to_msg, jump_plan_to_msgs
from qddleg_msgs_py.names import (
    DIAGNOSTICS_TOPIC,
    JUMP_PLAN_INFO_TOPIC,
    JUMP_PLAN_TOPIC,
    OPTIMISE_SERVICE,
)
from qddleg_msgs_py.qos import PLAN_INFO_QOS, PLAN_QOS, STATUS_QOS
from qddleg_ros.node_support import ParameterSpec, declare_parameters, parameter_values, run_node

NODE_NAME = "optimiser"
LIMIT_PARAMETERS = ("tau_max", "omega_max")

_DEFAULTS = KneeExtensorConfig()

MODELS = ("knee_extensor", "detailed_leg")

PARAMETER_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec(
        "model",
        "knee_extensor",
        "knee_extensor: the thesis's model under the box tau_max / omega_max; detailed_leg: "
        "link masses, rotor inertia and the motor's torque-speed line through the gear ratio "
        "of leg_description (tau_max / omega_max unused)",
        choices=MODELS,
    ),
    ParameterSpec(
        "leg_description",
        "",
        "detailed_leg: the leg description YAML (a path, or a name in config/; '' = "
        "config/leg.yaml), the one the bridge and the controller use",
    ),
    ParameterSpec(
        "solver",
        "ipopt",
        "warm-solve method: ipopt (the reference IPOPT, default); fast (IPOPT, adaptive "
        "barrier); sqp (experimental SQP on the reduced 6-variable NLP); reduced_ipm (interior "
        "point on the reduced NLP, about 5x faster warm, the reference's optimum). Cold and "
        "target solves are the reference IPOPT's in all. detailed_leg: ipopt, fast and "
        "reduced_ipm as named (its reduced NLP eliminates the joints), sqp its fast IPOPT",
        choices=SOLVERS,
    ),
    ParameterSpec(
        "dense_torque_bound",
        False,
        "knee_extensor with solver ipopt or fast: also enforce the knee-torque bound at 3 points "
        "inside every node interval (worst excess between nodes 5.9e-5 of tau_max instead of "
        "8.7e-4; solves about 3x slower); refused with the reduced solvers and the detailed leg",
    ),
    ParameterSpec(
        "target_apex_m",
        0.0,
        "apex of the planned jump (m): 0 = maximise the apex; > 0 = jump to this apex with the "
        "least Joule heat (sum over joints of int tau^2 dt); fails, naming the highest feasible "
        "apex, if it cannot be reached",
        0.0,
        10.0,
    ),
    ParameterSpec(
        "body_mass_kg", _DEFAULTS.body_mass_kg, "lumped mass M on the rail (kg)", 1e-3, 100.0
    ),
    ParameterSpec(
        "link_length_m", _DEFAULTS.link_length_m, "thigh = shank length l (m)", 1e-3, 2.0
    ),
    ParameterSpec(
        "tau_max",
        _DEFAULTS.tau_max_nm,
        "effective (after-gear) joint torque limit |tau| <= tau_max (N m)",
        1e-3,
        1e4,
    ),
    ParameterSpec(
        "omega_max",
        _DEFAULTS.omega_max_rad_s,
        "effective (after-gear) joint speed limit |qdot| <= omega_max (rad/s)",
        1e-3,
        1e4,
    ),
    ParameterSpec("node_count", _DEFAULTS.node_count, "number of optimiser nodes N (-)", 5, 2000),
    ParameterSpec(
        "hip_position_min_rad",
        _DEFAULTS.hip_position_min_rad,
        "hip angle lower bound (rad)",
        -6.3,
        6.3,
    ),
    ParameterSpec(
        "hip_position_max_rad",
        _DEFAULTS.hip_position_max_rad,
        "hip angle upper bound (rad)",
        -6.3,
        6.3,
    ),
    ParameterSpec(
        "knee_position_min_rad",
        _DEFAULTS.knee_position_min_rad,
        "knee angle lower bound: take-off extension margin from the singularity (rad)",
        0.0,
        3.1416,
    ),
    ParameterSpec(
        "knee_position_max_rad",
        _DEFAULTS.knee_position_max_rad,
        "knee angle upper bound, below pi (rad)",
        0.0,
        3.1416,
    ),
    ParameterSpec(
        "crouch_min_height_m",
        _DEFAULTS.crouch_min_height_m,
        "deepest crouch: lowest hip height allowed (m)",
        0.0,
        4.0,
    ),
    ParameterSpec(
        "stance_time_min_s",
        _DEFAULTS.stance_time_min_s,
        "shortest push-off duration T_st (s)",
        1e-4,
        10.0,
    ),
    ParameterSpec(
        "stance_time_max_s",
        _DEFAULTS.stance_time_max_s,
        "longest push-off duration T_st (s)",
        1e-4,
        10.0,
    ),
    ParameterSpec("solver_tolerance", _DEFAULTS.solver_tolerance, "IPOPT tol (-)", 1e-14, 1e-2),
    ParameterSpec("max_iterations", _DEFAULTS.max_iterations, "IPOPT max_iter (-)", 1, 100000),
    ParameterSpec(
        "warm_start_limit_ratio",
        _DEFAULTS.warm_start_limit_ratio,
        "warm-start only from a solution whose limits are within this factor; 1 = cold unless "
        "the limits repeat (-)",
        1.0,
        1e6,
    ),
)


def config_from_parameters(values: dict[str, Any]) -> KneeExtensorConfig:
    """Build the validated config from parameter values (raises ConfigError)."""
    model_fields = {k: v for k, v in values.items() if k not in SERVICE_PARAMETERS}
    return KneeExtensorConfig.from_mapping(model_fields, field_prefix=NODE_NAME)


def leg_from_parameters(values: dict[str, Any]) -> LegDescription:
    """The detailed model's leg description (raises ConfigError if it cannot be read)."""
    return load_leg_description(resolve_leg_path(str(values["leg_description"])))


def _validate_all(values: dict[str, Any]) -> str | None:
    try:
        config_from_parameters(values)
        if values["model"] == "detailed_leg":
            leg_from_parameters(values)
    except ConfigError as error:
        return str(error)
    if values["dense_torque_bound"] and (
        values["model"] == "detailed_leg" or values["solver"] in ("sqp", "reduced_ipm")
    ):
        return (
            "dense_torque_bound: only the knee extensor's full NLP has it (model knee_extensor, "
            f"solver ipopt or fast), not model {values['model']} with solver {values['solver']}"
        )
    return None


def _model_key(config: KneeExtensorConfig, values: dict[str, Any]) -> tuple[Any, ...]:
    """The model with the limits normalised: equal keys need no rebuild."""
    normalised = config.replace(tau_max=_DEFAULTS.tau_max_nm, omega_max=_DEFAULTS.omega_max_rad_s)
    solver = str(values["solver"])
    if values["model"] == "detailed_leg":
        return ("detailed_leg", str(values["leg_description"]), normalised, solver)
    return ("knee_extensor", normalised, solver, bool(values["dense_torque_bound"]))


def build_optimiser(
    config: KneeExtensorConfig, values: dict[str, Any]
) -> KneeExtensorOptimiser | DetailedLegOptimiser:
    """The optimiser of the ``model`` and ``solver`` parameters, built once (warm-started
    afterwards). The detailed leg has ``ipopt``, ``fast`` and ``reduced_ipm``; ``sqp`` (the
    knee extensor's experimental SQP) picks its ``fast``."""
    solver = str(values["solver"])
    if values["model"] == "detailed_leg":
        detailed_solver = solver if solver in DETAILED_LEG_SOLVERS else "fast"
        return DetailedLegOptimiser(leg_from_parameters(values), config, solver=detailed_solver)
    return KneeExtensorOptimiser(
        config, solver=solver, dense_torque_bound=bool(values["dense_torque_bound"])
    )


def _joint_limits(limits: ActuatorLimits, gear_ratio: float | None) -> JointLimits:
    """The detailed optimiser's NLP limits of one joint as the plan records them."""
    line = limits.stall_torque_nm < _HUGE
    return JointLimits(
        peak_torque_nm=float(limits.peak_torque_nm),
        speed_limit_rad_s=float(limits.speed_limit_rad_s),
        stall_torque_nm=float(limits.stall_torque_nm) if line else None,
        no_load_speed_rad_s=float(limits.no_load_speed_rad_s) if line else None,
        gear_ratio=gear_ratio,
    )


def describe_plan(
    plan: JumpPlan,
    model: str,
    optimiser: KneeExtensorOptimiser | DetailedLegOptimiser,
    config: KneeExtensorConfig,
) -> JumpPlan:
    """``plan`` with its model and the limits it was solved with (what the info carries).

    knee_extensor: the box ``tau_max`` / ``omega_max`` on both joints (effective limits, no
    gear ratio); detailed_leg: each joint's motor line through the gear ratio (the limits
    :meth:`DetailedLegOptimiser.limits_for` gives the solve).
    """
    if isinstance(optimiser, DetailedLegOptimiser):
        ratio, hip, knee = optimiser.limits_for()
        limits = {"hip": _joint_limits(hip, ratio), "knee": _joint_limits(knee, ratio)}
    else:
        box = JointLimits(config.tau_max_nm, config.omega_max_rad_s)
        limits = {"hip": box, "knee": box}
    return dataclasses.replace(plan, model=model, joint_limits=limits)


class OptimiserNode(Node):
    """Serves ``/qddleg/optimise`` and publishes ``/qddleg/jump_plan`` with its info."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        values = declare_parameters(self, PARAMETER_SPECS, _validate_all)
        try:
            config = config_from_parameters(values)
            self._optimiser = build_optimiser(config, values)
        except ConfigError as error:
            raise ValueError(str(error)) from None
        self._lock = threading.Lock()
        self._model = _model_key(config, values)
        self._model_name = str(values["model"])
        self._solves = 0
        self._failures = 0
        self._last_summary: dict[str, Any] = {}
        self._last_error = ""
        self._solve_group = MutuallyExclusiveCallbackGroup()
        self._plan_publisher = self.create_publisher(JointTrajectory, JUMP_PLAN_TOPIC, PLAN_QOS)
        self._info_publisher = self.create_publisher(String, JUMP_PLAN_INFO_TOPIC, PLAN_INFO_QOS)
        self._diagnostics = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, STATUS_QOS)
        self.create_service(
            Trigger, OPTIMISE_SERVICE, self._on_optimise, callback_group=self._solve_group
        )
        self.create_timer(1.0, self._publish_diagnostics)
        limits = (
            f"tau_max={config.tau_max_nm} N m, omega_max={config.omega_max_rad_s} rad/s"
            if self._model_name == "knee_extensor"
            else f"the motor line of leg {values['leg_description'] or 'leg.yaml'}"
        )
        self.get_logger().info(
            f"optimiser ready: model {self._model_name}, solver {values['solver']}, "
            f"N={config.node_count}, {limits} "
            f"(NLP built in {self._optimiser.build_time_s * 1e3:.0f} ms)"
        )

    def solve_current(self) -> tuple[bool, str]:
        """Solve with the current parameters; returns (success, message) for the service."""
        values = parameter_values(self, PARAMETER_SPECS)
        try:
            config = config_from_parameters(values)
        except ConfigError as error:  # cannot happen after validation, but never crash
            return False, f"invalid parameters: {error}"
        target = float(values["target_apex_m"])
        with self._lock:
            model = _model_key(config, values)
            if model != self._model:
                # The new NLP starts cold: a plan of another model (re-sampled to another N,
                # say) is no better a start than the cold guess, and could hold the solve in
                # another local optimum (issue 12).
                self.get_logger().info("model parameters changed: rebuilding the NLP")
                try:
                    self._optimiser = build_optimiser(config, values)
                except ConfigError as error:
                    return False, f"invalid model: {error}"
                self._model = model
                self._model_name = str(values["model"])
            try:
                if isinstance(self._optimiser, DetailedLegOptimiser):
                    plan = self._optimiser.solve(target_apex_m=target)
                else:
                    plan = self._optimiser.solve(
                        config.tau_max_nm, config.omega_max_rad_s, target_apex_m=target
                    )
            except ConfigError as error:
                return False, f"invalid limits: {error}"
        self._solves += 1
        if not plan.success:
            self._failures += 1
            infeasible = bool(plan.extras.get("target_infeasible", 0.0))
            prefix = "target infeasible" if infeasible else "solver failed"
            self._last_error = f"{prefix}: {plan.status}"
            self.get_logger().warning(self._last_error)
            reply: dict[str, Any] = {
                "error": self._last_error,
                "status": plan.status,
                "iterations": plan.iterations,
                "target_apex_m": target,
            }
            if "highest_feasible_apex_m" in plan.extras:
                reply["highest_feasible_apex_m"] = plan.extras["highest_feasible_apex_m"]
            return False, json.dumps(reply)
        plan = describe_plan(plan, self._model_name, self._optimiser, config)
        try:
            plan_msg, info_msg = jump_plan_to_msgs(plan, self._now_s())
        except MessageError as error:  # a non-finite scalar of a "successful" solve
            self._failures += 1
            self._last_error = f"plan not publishable: {error}"
            self.get_logger().error(self._last_error)
            return False, json.dumps({"error": self._last_error, "status": plan.status})
        self._last_error = ""
        self._info_publisher.publish(info_msg)  # first: see the module docstring
        self._plan_publisher.publish(plan_msg)
        summary = plan.summary()
        summary["model"] = self._model_name
        for key in ("warm_started", "cold_checked"):  # how this optimum was found (issue 12)
            summary[key] = bool(plan.extras.get(key, 0.0))
        summary["target_apex_m"] = target  # 0: maximised
        summary["joule_heat_proxy_nm2s"] = plan.extras.get("joule_heat_proxy_nm2s")
        if "highest_feasible_apex_m" in plan.extras:
            summary["highest_feasible_apex_m"] = plan.extras["highest_feasible_apex_m"]
        summary["start"] = start_name(plan.extras.get("start"))  # which start won (issue 13)
        self._last_summary = summary
        return True, json.dumps(summary)

    def _on_optimise(
        self, request: Trigger.Request, response: Trigger.Response
    ) -> Trigger.Response:
        del request
        try:
            response.success, response.message = self.solve_current()
        except Exception as error:  # noqa: BLE001 - a service must always answer
            self._failures += 1
            self._last_error = f"internal error: {error!r}"
            self.get_logger().error(self._last_error)
            response.success, response.message = False, self._last_error
        return response

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _publish_diagnostics(self) -> None:
        level = HealthStatus.OK
        message = "ready"
        if self._last_error:  # the last solve failed
            level, message = HealthStatus.WARN, self._last_error
        values = [("solves", str(self._solves)), ("failures", str(self._failures))]
        for key in ("h_max", "solve_time_ms", "status"):
            if key in self._last_summary:
                values.append((key, str(self._last_summary[key])))
        status = HealthStatus(f"qddleg {NODE_NAME}", level, message, tuple(values))
        self._diagnostics.publish(diagnostics_to_msg([status], time.time()))


def main(args: Sequence[str] | None = None) -> int:
    """Run the optimiser node (``qddleg optimiser --ros-args --params-file ...``)."""
    return run_node(OptimiserNode, args, executor_factory=lambda: MultiThreadedExecutor(2))


if __name__ == "__main__":
    raise SystemExit(main())
