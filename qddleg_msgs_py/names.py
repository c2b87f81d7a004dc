"""Topic, service and frame names, and the joint order, of the qddleg wire contract."""

from qddleg_core import ACTUATED_JOINT_NAMES, JOINT_NAMES

JOINT_STATES_TOPIC = "/joint_states"
WRENCH_TOPIC = "/qddleg/wrench"
JOINT_TRAJECTORY_TOPIC = "/qddleg/joint_trajectory"
"""The drive command: trajectory_msgs/JointTrajectory of setpoints with gains (conversions)."""
CONTROLLER_HEARTBEAT_TOPIC = "/qddleg/controller_heartbeat"
"""std_msgs/Header: the controller is alive and has processed the joint state of this stamp."""
JUMP_PLAN_TOPIC = "/qddleg/jump_plan"
"""trajectory_msgs/JointTrajectory: the plan's nodes (rail, hip, knee); latched."""
JUMP_PLAN_INFO_TOPIC = "/qddleg/jump_plan_info"
"""std_msgs/String (JSON): the plan's model, limits, predicted apex, solver outcome and warm
start, paired with the plan by its header stamp; latched (conversions.PlanPairing)."""
CONTROLLER_STATE_TOPIC = "/qddleg/controller_state"
JUMP_METRICS_TOPIC = "/qddleg/jump_metrics"
DIAGNOSTICS_TOPIC = "/diagnostics"
CLOCK_TOPIC = "/clock"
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

OPTIMISE_SERVICE = "/qddleg/optimise"
JUMP_SERVICE = "/qddleg/jump"
STOP_SERVICE = "/qddleg/stop"
HOP_SERVICE = "/qddleg/hop"
ENABLE_SERVICE = "/qddleg/enable"
RESET_SERVICE = "/qddleg/reset"
TARE_SERVICE = "/qddleg/tare"
RECORD_START_SERVICE = "/qddleg/record/start"
RECORD_STOP_SERVICE = "/qddleg/record/stop"

GROUND_FRAME = "ground"
"""World-fixed frame of the ground reaction wrench: x forward, z up, origin under the hip."""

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
]
