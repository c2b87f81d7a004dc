"""Topic, service and frame names, and the joint order, of the qddleg wire contract.

**Names are relative** (ROS 2's convention for a reusable stack): a node resolves them in its
own namespace, so ``joint_states`` is ``/joint_states`` for a node in ``/`` and
``/leg1/joint_states`` for one started with ``--ros-args -r __ns:=/leg1``
(``qddleg bringup sim --namespace leg1``). Two stacks under ``leg1`` and ``leg2`` share a
domain without crossing: topics, services, node names and the bags' topics are all their own.

The one absolute name is :data:`CLOCK_TOPIC`, ``/clock``: rclpy's ``TimeSource`` (behind
``use_sim_time``) subscribes to the absolute ``/clock``, whatever the node's namespace. A
lockstep stack's clock is its own bridge's, so a namespaced stack remaps it to
``/<namespace>/clock`` in every one of its nodes (:func:`namespace_arguments`): two lockstep
stacks on one domain each run on their own simulated time.
"""

from qddleg_core import ACTUATED_JOINT_NAMES, JOINT_NAMES

JOINT_STATES_TOPIC = "joint_states"
WRENCH_TOPIC = "qddleg/wrench"
JOINT_TRAJECTORY_TOPIC = "qddleg/joint_trajectory"
"""The drive command: trajectory_msgs/JointTrajectory of setpoints with gains (conversions)."""
CONTROLLER_HEARTBEAT_TOPIC = "qddleg/controller_heartbeat"
"""std_msgs/Header: the controller is alive and has processed the joint state of this stamp."""
JUMP_PLAN_TOPIC = "qddleg/jump_plan"
"""trajectory_msgs/JointTrajectory: the plan's nodes (rail, hip, knee); latched."""
JUMP_PLAN_INFO_TOPIC = "qddleg/jump_plan_info"
"""std_msgs/String (JSON): the plan's model, limits, predicted apex, solver outcome and warm
start, paired with the plan by its header stamp; latched (conversions.PlanPairing)."""
CONTROLLER_STATE_TOPIC = "qddleg/controller_state"
JUMP_METRICS_TOPIC = "qddleg/jump_metrics"
DIAGNOSTICS_TOPIC = "diagnostics"
CLOCK_TOPIC = "/clock"
"""Absolute, as rclpy's TimeSource subscribes to it; remapped per namespaced stack."""
ROBOT_DESCRIPTION_TOPIC = "robot_description"
"""std_msgs/String: the leg's URDF (qddleg_core.robot_description), latched by the bridges
(relative: ``/robot_description`` in the root namespace, the ROS convention)."""

VIZ_TRANSFORMS_CHANNEL = "tf"
"""Foxglove channel of ``qddleg viz`` (not a ROS topic): foxglove.FrameTransforms of the leg."""
VIZ_GROUND_FORCE_CHANNEL = "qddleg/viz/ground_force"
"""Foxglove channel of ``qddleg viz``: foxglove.SceneUpdate, the ground-force arrow."""
VIZ_TRACKING_CHANNEL = "qddleg/viz/tracking"
"""Foxglove channel of ``qddleg viz``: JSON, measured height, force and torques beside the
plan's at the same time from the push-off start."""

OPTIMISE_SERVICE = "qddleg/optimise"
JUMP_SERVICE = "qddleg/jump"
STOP_SERVICE = "qddleg/stop"
HOP_SERVICE = "qddleg/hop"
ENABLE_SERVICE = "qddleg/enable"
RESET_SERVICE = "qddleg/reset"
TARE_SERVICE = "qddleg/tare"
RECORD_START_SERVICE = "qddleg/record/start"
RECORD_STOP_SERVICE = "qddleg/record/stop"

GROUND_FRAME = "ground"
"""World-fixed frame of the ground reaction wrench: x forward, z up, origin under the hip."""



def normalise_namespace(namespace: str | None) -> str:
    """``leg1``, ``/leg1`` or ``/leg1/`` -> ``/leg1``; ``None``, ``""`` or ``/`` -> ``/``.

    Raises:
        ValueError: not a valid ROS namespace (tokens of letters, digits and ``_``, not
            starting with a digit).
    """
    tokens = [t for t in (namespace or "").split("/") if t]
    for token in tokens:
        if not (token.replace("_", "a").isalnum() and token.isascii()) or token[0].isdigit():
            raise ValueError(f"invalid namespace {namespace!r}: token {token!r} must be "
                             "letters, digits and '_', not starting with a digit")
    return "/" + "/".join(tokens)


def namespaced(namespace: str | None, name: str) -> str:
    """The absolute name ``name`` resolves to in ``namespace`` (``/leg1``, ``joint_states``
    -> ``/leg1/joint_states``; an absolute ``name`` stays as it is)."""
    if name.startswith("/"):
        return name
    ns = normalise_namespace(namespace)
    return (ns.rstrip("/") + "/" + name) if ns != "/" else "/" + name


def clock_topic(namespace: str | None) -> str:
    """The clock a stack in ``namespace`` runs on: ``/clock`` in ``/``, else
    ``/<namespace>/clock``."""
    ns = normalise_namespace(namespace)
    return CLOCK_TOPIC if ns == "/" else f"{ns}/clock"


def namespace_arguments(namespace: str | None) -> list[str]:
    """ROS arguments putting a node into ``namespace`` with the stack's own clock.

    ``["-r", "__ns:=/leg1", "-r", "/clock:=/leg1/clock"]`` (after ``--ros-args``); empty for
    the root namespace. The ``/clock`` remapping applies to the bridge's publisher and to the
    TimeSource subscription of every ``use_sim_time`` node alike.
    """
    ns = normalise_namespace(namespace)
    if ns == "/":
        return []
    return ["-r", f"__ns:={ns}", "-r", f"{CLOCK_TOPIC}:={clock_topic(ns)}"]


__all__ = [
    "ACTUATED_JOINT_NAMES",
    "JOINT_NAMES",
    "JOINT_STATES_TOPIC",
    "WRENCH_TOPIC",
    "JOINT_TRAJECTORY_TOPIC",
    "CONTROLLER_HEARTBEAT_TOPIC",
    "JUMP_PLAN_TOPIC",
    "JUMP_PLAN_INFO_TOPIC",
    "CONTROLLER_STATE_TOPIC",
    "JUMP_METRICS_TOPIC",
    "DIAGNOSTICS_TOPIC",
    "CLOCK_TOPIC",
    "ROBOT_DESCRIPTION_TOPIC",
    "VIZ_TRANSFORMS_CHANNEL",
    "VIZ_GROUND_FORCE_CHANNEL",
    "VIZ_TRACKING_CHANNEL",
    "OPTIMISE_SERVICE",
    "JUMP_SERVICE",
    "STOP_SERVICE",
    "HOP_SERVICE",
    "ENABLE_SERVICE",
    "RESET_SERVICE",
    "TARE_SERVICE",
    "RECORD_START_SERVICE",
    "RECORD_STOP_SERVICE",
    "GROUND_FRAME",
    "normalise_namespace",
    "namespaced",
    "clock_topic",
    "namespace_arguments",
]
