"""Optimiser client: set its parameters, call ``/qddleg/optimise``, return the plan.

Usage (``node`` is any rclpy node, in any context, not spinning in another executor)::

    from qddleg_msgs_py.client import optimise
    plan = optimise(node, tau_max=8.0, omega_max=30.0)

This module takes the node as an argument and never imports ``rclpy.node``.
"""

from __future__ import annotations

import json
import math
import time
from typing import Any

from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from std_msgs.msg import String
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from qddleg_core.plan import JumpPlan
from qddleg_msgs_py.conversions import MessageError, PlanPairing
from qddleg_msgs_py.names import JUMP_PLAN_INFO_TOPIC, JUMP_PLAN_TOPIC, OPTIMISE_SERVICE
from qddleg_msgs_py.qos import PLAN_INFO_QOS, PLAN_QOS

OPTIMISER_NODE = "optimiser"
"""The optimiser node's name, relative: resolved in the calling node's namespace."""
"""Fully qualified name of the optimiser node (its set_parameters service hangs under it)."""

INTEGER_PARAMETERS = ("node_count", "max_iterations")
"""Optimiser parameters of integer type (all other numeric ones are doubles)."""


class OptimiseError(RuntimeError):
    """The optimiser rejected a parameter, failed to solve, or did not answer in time."""


class _Spinner:
    """Spins one node in an executor of the node's own context (works for any context)."""

    def __init__(self, node: Any) -> None:
        self._node = node
        self._executor = SingleThreadedExecutor(context=node.context)
        self._executor.add_node(node)

    def spin_once(self, timeout_s: float) -> None:
        self._executor.spin_once(timeout_sec=timeout_s)

    def close(self) -> None:
        self._executor.remove_node(self._node)
        self._executor.shutdown(timeout_sec=0.0)


def _spin_future(spinner: _Spinner, future: Any, deadline: float, what: str) -> Any:
    while not future.done():
        remaining = deadline - time.monotonic()
        if remaining <= 0.0:
            raise OptimiseError(f"timed out waiting for {what}")
        spinner.spin_once(min(0.05, remaining))
    return future.result()


def _parameter(name: str, value: Any) -> Any:
    if name in INTEGER_PARAMETERS:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
    elif isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    return Parameter(name, value=value).to_parameter_msg()


def set_optimiser_parameters(
    node: Any, timeout_s: float = 10.0, optimiser_node: str = OPTIMISER_NODE, **values: Any
) -> None:
    """Set optimiser parameters through its ``set_parameters`` service.

    Raises:
        OptimiseError: a value was rejected (the reason is the node's) or the call timed out.
    """
    if not values:
        return
    deadline = time.monotonic() + timeout_s
    client = node.create_client(SetParameters, f"{optimiser_node}/set_parameters")
    spinner = _Spinner(node)
    try:
        if not client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
            raise OptimiseError(f"{optimiser_node}/set_parameters is not available")
        request = SetParameters.Request()
        request.parameters = [_parameter(name, value) for name, value in values.items()]
        response = _spin_future(spinner, client.call_async(request), deadline, "set_parameters")
        for name, result in zip(values, response.results):
            if not result.successful:
                raise OptimiseError(f"parameter {name} rejected: {result.reason}")
    finally:
        spinner.close()
        node.destroy_client(client)


def optimise(
    node: Any,
    timeout_s: float = 10.0,
    optimiser_node: str = OPTIMISER_NODE,
    **limits: Any,
) -> JumpPlan:
    """Set ``limits`` (e.g. ``tau_max=8.0, omega_max=30.0``), solve, return the published plan.

    Args:
        node: An rclpy node of the caller (spun here by an executor of its context).
        timeout_s: Overall time budget (s).
        optimiser_node: The optimiser's node name (relative: in the caller's namespace).
        **limits: Optimiser parameters to set first (ROS names: ``tau_max``, ``omega_max``,
            ``node_count`` ...).

    Returns:
        The plan received on ``/qddleg/jump_plan`` that matches the service's summary, paired
        with its ``/qddleg/jump_plan_info`` (model, limits, predicted apex, solver outcome,
        warm-start extras).

    Raises:
        OptimiseError: a parameter was rejected, the solve failed, or something timed out
            (also when the matching plan's info never arrived).
    """
    deadline = time.monotonic() + timeout_s
    set_optimiser_parameters(node, timeout_s=timeout_s, optimiser_node=optimiser_node, **limits)
    received: list[tuple[str, Any]] = []
    subscriptions = [
        node.create_subscription(
            JointTrajectory, JUMP_PLAN_TOPIC, lambda m: received.append(("plan", m)), PLAN_QOS
        ),
        node.create_subscription(
            String, JUMP_PLAN_INFO_TOPIC, lambda m: received.append(("info", m)), PLAN_INFO_QOS
        ),
    ]
    pairing = PlanPairing()
    client = node.create_client(Trigger, OPTIMISE_SERVICE)
    spinner = _Spinner(node)
    try:
        if not client.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
            raise OptimiseError(f"{OPTIMISE_SERVICE} is not available")
        response = _spin_future(
            spinner, client.call_async(Trigger.Request()), deadline, OPTIMISE_SERVICE
        )
        if not response.success:
            raise OptimiseError(f"optimiser failed: {response.message}")
        summary = json.loads(response.message)
        undescribed = False
        while True:
            for kind, msg in received:
                try:
                    update = pairing.add_plan(msg) if kind == "plan" else pairing.add_info(msg)
                except MessageError:
                    continue
                if update is None:
                    continue
                if plan_matches_reply(update.plan, summary):
                    return update.plan
                undescribed = undescribed or (
                    not update.described and _same_take_off(update.plan, summary)
                )
            received.clear()
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                what = "the info of the plan" if undescribed else "no plan matching the reply"
                raise OptimiseError(
                    f"{what} arrived on {JUMP_PLAN_INFO_TOPIC if undescribed else JUMP_PLAN_TOPIC}"
                )
            spinner.spin_once(min(0.05, remaining))
    finally:
        spinner.close()
        node.destroy_client(client)
        for subscription in subscriptions:
            node.destroy_subscription(subscription)


def _same_take_off(plan: JumpPlan, summary: dict[str, Any]) -> bool:
    for attribute, key in (
        ("h_to_m", "h_to"),
        ("v_to_m_s", "v_to"),
        ("stance_time_s", "stance_time"),
    ):
        expected = float(summary.get(key, math.nan))
        if not math.isclose(getattr(plan, attribute), expected, rel_tol=1e-9, abs_tol=2e-9):
            return False
    return True


def plan_matches_reply(plan: JumpPlan, summary: dict[str, Any]) -> bool:
    """Whether ``plan`` is the described plan the ``/qddleg/optimise`` reply ``summary``
    announces (not an older latched one, not one still waiting for its info): the same
    take-off, stance time, model and predicted apex."""
    if not plan.is_described or not _same_take_off(plan, summary):
        return False
    if "model" in summary and plan.model != summary["model"]:
        return False
    expected = float(summary.get("h_max", math.nan))
    return math.isclose(plan.h_max_m, expected, rel_tol=1e-9, abs_tol=2e-9)
