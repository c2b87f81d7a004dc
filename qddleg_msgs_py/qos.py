"""QoS profiles of the qddleg wire contract.

* State streams (``/joint_states``, ``/qddleg/wrench``, ``/clock``): reliable, volatile, depth
  1000 on the publishers. Reliable so a recorder sees every sample; depth 1000 (1 s at 1 kHz)
  because a publisher starved by load for a second sends its backlog in a burst and a shallower
  history overwrites unacknowledged samples (depth 5 and 100 both lost messages at 1 kHz under
  load on these machines; see docs/force_logger.md). A best-effort subscriber still matches.
* Commands (``/qddleg/joint_trajectory``, ``/qddleg/controller_heartbeat``): reliable,
  volatile, depth 1000 on the publishers, for the same reason (the recorder records them too).
  The bridge subscribes to trajectories with :data:`COMMAND_INPUT_QOS` (reliable, depth 100):
  every trajectory counts (a newer one replaces an older from its start time), so none may be
  overwritten unread.
* Control inputs: a controller's joint-state and wrench subscriptions and the bridge's
  heartbeat subscription use :data:`CONTROL_INPUT_QOS` (reliable, depth 10): the callbacks
  handle each sample quickly, a short backlog costs little, and a long backlog of stale samples
  is never queued up. In lockstep the controller must answer every state, so it is reliable.
* Realtime state inputs: the controller's joint-state and wrench subscriptions on the wall
  clock use :data:`REALTIME_STATE_INPUT_QOS` (best effort, depth 10; the sensor-data choice):
  the controller wants the newest sample, not every one. A reliable reader delivers in order:
  after this process stalled (measured with SIGSTOP, 0.28-0.5 s) the samples its full queue
  missed had to be repaired first, and no new state reached the controller for another
  0.25 s, which it took for a lost bridge. A best-effort reader matches the reliable writer
  and gets the next sample at once.
* The jump plan and its info (``/qddleg/jump_plan``, ``/qddleg/jump_plan_info``): reliable,
  transient-local, depth 1, so a late subscriber gets the current plan and its description
  (:data:`PLAN_INFO_QOS` is :data:`PLAN_QOS`: the pair is latched alike).
* The robot description (``robot_description``, the URDF): reliable, transient-local, depth
  1 (:data:`ROBOT_DESCRIPTION_QOS`, robot_state_publisher's profile): a viewer that starts
  later still gets it.
* Status topics (controller state, metrics, diagnostics): reliable, volatile, depth 10.
* Recorders subscribe with :data:`RECORDER_QOS` (reliable, depth 1000).
"""

from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

STATE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
COMMAND_INPUT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
CONTROL_INPUT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
REALTIME_STATE_INPUT_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=DurabilityPolicy.VOLATILE,
)
PLAN_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
PLAN_INFO_QOS = PLAN_QOS
"""The plan info is latched exactly as the plan (one profile: they cannot drift apart)."""
ROBOT_DESCRIPTION_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
STATUS_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
RECORDER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
