"""Jump controller of the leg: the supervisor's phases and the setpoints it schedules, ROS-free.

The node :mod:`qddleg_ros.controller_node` is a thin shell around :class:`JumpController`: it
feeds joint states (and ground wrenches, into the shared contact detector) into
:meth:`JumpController.step` and publishes the :class:`~qddleg_core.trajectory.SetpointTrajectory`
it returns. The bridge executes those trajectories at its physics/drive rate
(:class:`qddleg_core.bridge_logic.SetpointScheduler`), so the push-off does not depend on the
controller's or DDS's timing: the controller is the supervisor.

Phases (:class:`Phase`)::

    disabled --enable--> idle --jump--> crouch --> push_off --> flight --> landing --> stand
        ^                 ^                                                           |
        |                 +----------------------- (jump again from stand) <---------+
        +-- enable(False) from anywhere;  stop / lost bridge / speed fault --> damping

What each phase sends (gains, setpoints and feed-forward travel with every point):

* ``disabled``: zero torque. ``damping``: ``tau = -kd_damping qd`` (latched until enabled).
* ``idle`` (on enable): a minimum-jerk move from the measured pose to the stand pose with the
  stance gains, then its hold; the feed-forward is the standing torque of the reference pose
  (:meth:`~qddleg_core.leg.LegDescription.standing_torque_nm`: the weight through the
  Jacobian plus the links' own weight, so the foot pushes straight down).
* ``crouch`` .. ``flight`` (on ``jump``): **one trajectory, sent ahead** (start stamped
  ``trajectory_lead_s`` after the newest state): the minimum-jerk crouch to the plan's first
  node, a ``settle_time_s`` hold, the plan's nodes (positions, velocities, torques, stance
  gains), then the retraction to the landing pose (``retract_time_s``, flight gains, no
  feed-forward) and its hold. The phases follow the trajectory's clock; ``flight`` starts at
  the plan's end.
* ``landing`` (touch-down seen by the contact detector, or without a wrench the kinematics,
  after ``min_flight_time_s``): a compliant hold of the stand pose (landing gains + standing
  torque), sent at once.
* ``stand`` (speeds below tolerance for ``settle_time_s``): the stand hold with stance gains.

Command modes (:class:`CommandMode`): ``impedance`` (default) sends the trajectories above;
``effort`` evaluates the same trajectory in the controller at every joint state and sends the
drive law's torque (the one :class:`~qddleg_core.backend.DriveLaw`, envelope-clipped) as a
one-point effort setpoint (kp = kd = 0): the PD loop then closes through DDS, which only
lockstep timing makes deterministic. ``disabled`` and ``damping`` send the same gain setpoints
in both modes.

Safety: a measured joint speed beyond the leg's ``velocity_max_rad_s`` is a fault (damping);
positions are clamped into the joint limits; enabling is refused unless the foot is on the
ground and the leg is slow; plans beyond the envelope are refused (:func:`check_plan`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from qddleg_core import GRAVITY_M_S2
from qddleg_core.backend import DriveLaw
from qddleg_core.contact import ContactConfig, ContactDetector, foot_on_ground
from qddleg_core.errors import ConfigError
from qddleg_core.kinematics import foot_jacobian, foot_position, inverse_kinematics
from qddleg_core.leg import LegDescription
from qddleg_core.plan import JumpPlan
from qddleg_core.records import LegState, WrenchSample
from qddleg_core.trajectory import SetpointTrajectory, TrajectoryPlayer

FloatArray = NDArray[np.float64]

ACTUATED = ("hip", "knee")


class Phase(StrEnum):
    """Controller phases (the value is what ``/qddleg/controller_state`` carries)."""

    DISABLED = "disabled"
    DAMPING = "damping"
    IDLE = "idle"
    CROUCH = "crouch"
    PUSH_OFF = "push_off"
    FLIGHT = "flight"
    LANDING = "landing"
    STAND = "stand"
    HOP_THRUST = "hop_thrust"
    HOP_FLIGHT = "hop_flight"
    HOP_COMPRESSION = "hop_compression"


HOPPING_PHASES = (Phase.HOP_THRUST, Phase.HOP_FLIGHT, Phase.HOP_COMPRESSION)
JUMPING_PHASES = (Phase.CROUCH, Phase.PUSH_OFF, Phase.FLIGHT, Phase.LANDING, *HOPPING_PHASES)
HOP_STRATEGIES = ("impedance", "optimised")


class CommandMode(StrEnum):
    """Who closes the joint loop: the bridge (``impedance``) or the controller (``effort``)."""

    EFFORT = "effort"
    IMPEDANCE = "impedance"


def _pair(name: str, value: Sequence[float] | float, minimum: float = 0.0) -> tuple[float, float]:
    values = [float(value)] * 2 if isinstance(value, (int, float)) else [float(v) for v in value]
    if len(values) != 2:
        raise ConfigError(name, f"expected two values (hip, knee), got {len(values)}")
    for item in values:
        if not math.isfinite(item) or item < minimum:
            raise ConfigError(name, f"values must be finite and >= {minimum}, got {values}")
    return values[0], values[1]


GAIN_FIELDS = (
    "kp_nm_per_rad",
    "kd_nm_s_per_rad",
    "flight_kp_nm_per_rad",
    "flight_kd_nm_s_per_rad",
    "landing_kp_nm_per_rad",
    "landing_kd_nm_s_per_rad",
    "damping_kd_nm_s_per_rad",
    "hop_kp_nm_per_rad",
    "hop_kd_nm_s_per_rad",
)


@dataclass(frozen=True)
class ControllerConfig:
    """Gains, thresholds and timing of :class:`JumpController` (SI units; pairs are hip, knee).

    Attributes:
        command_mode: ``"impedance"`` (trajectories for the bridge) or ``"effort"``.
        kp_nm_per_rad: Stance (idle, crouch, push-off, stand) stiffness.
        kd_nm_s_per_rad: Stance damping.
        flight_kp_nm_per_rad: Retraction stiffness in flight.
        flight_kd_nm_s_per_rad: Retraction damping in flight.
        landing_kp_nm_per_rad: Landing stiffness (low: compliant).
        landing_kd_nm_s_per_rad: Landing damping.
        damping_kd_nm_s_per_rad: Damping of the ``damping`` phase.
        move_speed_rad_s: Peak joint speed of the slow moves (idle, crouch).
        min_move_time_s: Shortest slow move.
        settle_time_s: Hold after the crouch before push-off, and settling time to ``stand``.
        retract_time_s: Retraction to the landing pose after the plan's end.
        trajectory_lead_s: How far after the newest state the jump trajectory starts (covers
            the delivery to the bridge; a later arrival starts late, counted by the bridge).
        trajectory_sample_s: Point spacing of the sampled moves (the bridge interpolates).
        stand_velocity_tolerance_rad_s: Joint speeds below which the leg counts as still.
        stand_position_tolerance_rad: Distance from the stand pose that still counts as standing.
        stand_foot_offset_tolerance_m: Enabling with the foot within this of its stand position
            stands up with the foot rolling where it is; farther (after a fall), in joint space
            to the nominal stand pose.
        enable_velocity_tolerance_rad_s: Joint speeds above which enabling is refused.
        enable_rail_speed_tolerance_m_s: Carriage speed above which enabling is refused.
        rail_is_measured: The rail position is measured (simulation): a foot at the ground by
            the kinematics may be enabled even unloaded (a leg just reset, motors off). False
            on a stand whose rail height is derived from the kinematics (the hardware
            bridge): only the force sensor tells the ground from the air.
        contact_on_n: Contact detector: force above which the foot is loaded (N).
        contact_off_n: Contact detector: force below which the foot is unloaded (N).
        contact_samples: Contact detector: consecutive samples a change needs.
        touchdown_clearance_m: Kinematic contact (no wrench): foot height below this.
        min_flight_time_s: Touch-down is not looked for earlier after the take-off.
        take_off_timeout_s: No take-off seen this long after the plan's end: the jump did not
            leave the ground (landing phase, then stand).
        max_flight_time_s: Flight longer than this is a fault (damping).
        plan_torque_tolerance: Relative tolerance of the plan's torques against the envelope.
        plan_speed_tolerance: Relative tolerance of the plan's speeds against the limits.
        plan_kinematic_tolerance_m: Allowed mismatch of the plan's z and q (forward kinematics).
        gravity_support: Whether stance phases add the standing torque.
        wrench_timeout_s: A wrench older than this (state time) is not used (kinematics then).
        hop_strategy: ``impedance`` (the stability study's impedance-plus-thrust law, thesis
            chapter 3) or ``optimised`` (the loaded plan's push-off every hop, from the stand).
        hop_count: Hops of one ``hop`` request (take-offs); then land and stand.
        hop_apex_m: Commanded apex of the carriage (m; the apex feedback's reference).
        hop_height_m: Hip height of the pose the hopping PD holds in every phase (m).
        hop_kp_nm_per_rad: Stance stiffness of the hopping law (compression and thrust).
        hop_kd_nm_s_per_rad: Stance damping of the hopping law.
        hop_thrust_n: Vertical thrust force of the decompression (N), through ``J^T`` at the
            bottom pose; 0: estimated from the energy the commanded apex needs.
        hop_apex_gain_n_per_m: Apex feedback: each hop's thrust is ``hop_thrust_n + gain
            (hop_apex_m - previous apex)`` (0: the plain chapter 3 law), plus the kicks.
        hop_thrust_max_n: Upper bound of the thrust force (N).
        hop_thrust_adapt_n_per_m: With ``hop_thrust_n`` 0: the energy estimate's trim grows by
            this times each apex's error (N per m per hop; integral action, so the apex
            converges to the command without a calibrated thrust).
        hop_start_apex_m: The apex the first hop (from the stand) aims at (m; 0: the
            commanded apex). Another value starts the run perturbed: its decay is what the
            fitted return map sees.
        hop_kick_every: Every this many hops the thrust gets an extra ``hop_kick_thrust_n``,
            with alternating sign (+, -, +, ...): perturbations on both sides of the orbit for
            the return map (0: none).
        hop_kick_thrust_n: The kick's thrust change (N).
    """

    command_mode: str = "impedance"
    kp_nm_per_rad: tuple[float, float] = (30.0, 30.0)
    kd_nm_s_per_rad: tuple[float, float] = (0.5, 0.5)
    flight_kp_nm_per_rad: tuple[float, float] = (5.0, 3.0)
    flight_kd_nm_s_per_rad: tuple[float, float] = (0.03, 0.02)
    landing_kp_nm_per_rad: tuple[float, float] = (8.0, 8.0)
    landing_kd_nm_s_per_rad: tuple[float, float] = (0.4, 0.4)
    damping_kd_nm_s_per_rad: tuple[float, float] = (0.05, 0.05)
    move_speed_rad_s: float = 2.0
    min_move_time_s: float = 0.3
    settle_time_s: float = 0.2
    retract_time_s: float = 0.08
    trajectory_lead_s: float = 0.1
    trajectory_sample_s: float = 0.01
    stand_velocity_tolerance_rad_s: float = 0.2
    stand_position_tolerance_rad: float = 0.1
    stand_foot_offset_tolerance_m: float = 0.03
    enable_velocity_tolerance_rad_s: float = 5.0
    enable_rail_speed_tolerance_m_s: float = 0.5
    rail_is_measured: bool = True
    contact_on_n: float = ContactConfig.contact_on_n
    contact_off_n: float = ContactConfig.contact_off_n
    contact_samples: int = ContactConfig.contact_samples
    touchdown_clearance_m: float = 0.003
    min_flight_time_s: float = 0.05
    take_off_timeout_s: float = 0.3
    max_flight_time_s: float = 3.0
    plan_torque_tolerance: float = 0.005
    plan_speed_tolerance: float = 0.005
    plan_kinematic_tolerance_m: float = 0.005
    gravity_support: bool = True
    wrench_timeout_s: float = 0.05
    hop_strategy: str = "impedance"
    hop_count: int = 20
    hop_apex_m: float = 0.3
    hop_height_m: float = 0.2
    hop_kp_nm_per_rad: tuple[float, float] = (30.0, 30.0)
    hop_kd_nm_s_per_rad: tuple[float, float] = (0.05, 0.05)
    hop_thrust_n: float = 0.0
    hop_apex_gain_n_per_m: float = 300.0
    hop_thrust_max_n: float = 60.0
    hop_thrust_adapt_n_per_m: float = 200.0
    hop_start_apex_m: float = 0.0
    hop_kick_every: int = 0
    hop_kick_thrust_n: float = 10.0

    def __post_init__(self) -> None:
        if self.command_mode not in ("effort", "impedance"):
            raise ConfigError(
                "command_mode", f"must be effort or impedance, got {self.command_mode!r}"
            )
        if self.hop_strategy not in HOP_STRATEGIES:
            raise ConfigError(
                "hop_strategy", f"must be one of {HOP_STRATEGIES}, got {self.hop_strategy!r}"
            )
        try:
            count_ok = float(self.hop_count).is_integer() and self.hop_count >= 1
        except (TypeError, ValueError, OverflowError):
            count_ok = False
        if not count_ok:
            raise ConfigError("hop_count", f"must be an integer >= 1, got {self.hop_count!r}")
        object.__setattr__(self, "hop_count", int(self.hop_count))
        try:
            kick_ok = float(self.hop_kick_every).is_integer() and self.hop_kick_every >= 0
        except (TypeError, ValueError, OverflowError):
            kick_ok = False
        if not kick_ok:
            raise ConfigError(
                "hop_kick_every", f"must be an integer >= 0, got {self.hop_kick_every!r}"
            )
        object.__setattr__(self, "hop_kick_every", int(self.hop_kick_every))
        for name in GAIN_FIELDS:
            object.__setattr__(self, name, _pair(name, getattr(self, name)))
        for name in (
            "move_speed_rad_s",
            "min_move_time_s",
            "retract_time_s",
            "trajectory_sample_s",
            "stand_velocity_tolerance_rad_s",
            "stand_position_tolerance_rad",
            "stand_foot_offset_tolerance_m",
            "enable_velocity_tolerance_rad_s",
            "enable_rail_speed_tolerance_m_s",
            "max_flight_time_s",
            "take_off_timeout_s",
            "wrench_timeout_s",
            "hop_apex_m",
            "hop_height_m",
            "hop_thrust_max_n",
        ):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value <= 0.0:
                raise ConfigError(name, f"must be > 0, got {value}")
        for name in (
            "settle_time_s",
            "trajectory_lead_s",
            "touchdown_clearance_m",
            "min_flight_time_s",
            "plan_torque_tolerance",
            "plan_speed_tolerance",
            "plan_kinematic_tolerance_m",
            "hop_thrust_n",
            "hop_apex_gain_n_per_m",
            "hop_start_apex_m",
            "hop_kick_thrust_n",
            "hop_thrust_adapt_n_per_m",
        ):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value < 0.0:
                raise ConfigError(name, f"must be >= 0, got {value}")
        self.contact()  # validates the detector's thresholds

    @property
    def mode(self) -> CommandMode:
        """The command mode as an enum."""
        return CommandMode(self.command_mode)

    def contact(self) -> ContactConfig:
        """The shared contact detector's thresholds."""
        return ContactConfig(
            contact_on_n=self.contact_on_n,
            contact_off_n=self.contact_off_n,
            push_on_n=max(ContactConfig.push_on_n, self.contact_on_n),
            contact_samples=int(self.contact_samples),
        )


# --- plan handling -----------------------------------------------------------------------


def check_plan(
    plan: JumpPlan, leg: LegDescription, config: ControllerConfig | None = None
) -> str | None:
    """Why ``plan`` cannot run on ``leg`` (None if it can).

    Checks every node: finite values and increasing times, joint positions within the leg's
    limits, speeds within the joint limit and the actuator's speed range, torques inside the
    actuator envelope at the node's speed (relative tolerance ``plan_torque_tolerance`` of the
    peak torque, speed tolerance ``plan_speed_tolerance``), and that the plan's hip height
    matches its joint angles through this leg's kinematics (same link lengths).
    """
    config = config or ControllerConfig()
    if not plan.success:
        return f"plan did not converge ({plan.status})"
    if plan.node_count < 2:
        return "plan has fewer than two nodes"
    arrays = {
        "time_s": plan.time_s,
        "z_m": plan.z_m,
        "hip_position_rad": plan.hip_position_rad,
        "knee_position_rad": plan.knee_position_rad,
        "hip_velocity_rad_s": plan.hip_velocity_rad_s,
        "knee_velocity_rad_s": plan.knee_velocity_rad_s,
        "hip_torque_nm": plan.hip_torque_nm,
        "knee_torque_nm": plan.knee_torque_nm,
    }
    for name, values in arrays.items():
        if np.shape(values) != (plan.node_count,):
            return f"plan {name} has shape {np.shape(values)}, expected ({plan.node_count},)"
        if not np.all(np.isfinite(values)):
            return f"plan {name} holds a non-finite value"
    if np.any(np.diff(plan.time_s) <= 0.0):
        return "plan times must increase"
    for joint in ACTUATED:
        position = np.asarray(getattr(plan, f"{joint}_position_rad"))
        velocity = np.asarray(getattr(plan, f"{joint}_velocity_rad_s"))
        torque = np.asarray(getattr(plan, f"{joint}_torque_nm"))
        limits = leg.limits(joint)
        tol_q = 1e-3
        k = int(
            np.argmax(
                np.maximum(limits.position_min_rad - position, position - limits.position_max_rad)
            )
        )
        if (
            position[k] < limits.position_min_rad - tol_q
            or position[k] > limits.position_max_rad + tol_q
        ):
            return (
                f"plan {joint} angle {position[k]:.3f} rad at node {k} is outside the joint "
                f"limits "
                f"[{limits.position_min_rad:.3f}, {limits.position_max_rad:.3f}] rad"
            )
        envelope = leg.actuator(joint).envelope
        speed_cap = min(limits.velocity_max_rad_s, envelope.no_load_speed_rad_s)
        speed_tol = config.plan_speed_tolerance * speed_cap + 1e-6
        k = int(np.argmax(np.abs(velocity)))
        if abs(velocity[k]) > speed_cap + speed_tol:
            return (
                f"plan {joint} speed {abs(velocity[k]):.2f} rad/s at node {k} exceeds the "
                f"actuator's {speed_cap:.2f} rad/s"
            )
        # Evaluate the envelope at the speed shrunk by the tolerance (a box's edge is sharp).
        shrunk = np.sign(velocity) * np.maximum(np.abs(velocity) - speed_tol, 0.0)
        limit = np.asarray(envelope.max_torque_nm(shrunk, torque), dtype=float)
        tolerance = config.plan_torque_tolerance * envelope.peak_torque_nm + 1e-6
        excess = np.abs(torque) - limit
        k = int(np.argmax(excess))
        if excess[k] > tolerance:
            return (
                f"plan {joint} torque {torque[k]:.2f} N m at {velocity[k]:.2f} rad/s (node {k}) "
                f"exceeds the actuator envelope ({limit[k]:.2f} N m there)"
            )
    _, foot_z = foot_position(
        plan.hip_position_rad, plan.knee_position_rad, leg.thigh.length_m, leg.shank.length_m
    )
    mismatch = np.abs(np.asarray(foot_z) + plan.z_m)
    k = int(np.argmax(mismatch))
    if mismatch[k] > config.plan_kinematic_tolerance_m:
        return (
            f"plan hip height {plan.z_m[k]:.3f} m does not match its joint angles on this leg "
            f"(foot at {-float(np.asarray(foot_z)[k]):.3f} m below the hip, node {k}): "
            "planned for other link lengths?"
        )
    return None


def plan_trajectory(
    plan: JumpPlan,
    kp_nm_per_rad: Sequence[float],
    kd_nm_s_per_rad: Sequence[float],
    last_kp_nm_per_rad: Sequence[float] | None = None,
    last_kd_nm_s_per_rad: Sequence[float] | None = None,
) -> SetpointTrajectory:
    """The plan's nodes as setpoints: positions, velocities, torques, with the given gains.

    The gains of the last node (those of whatever follows the plan) default to the plan's.
    The bridge interpolates the nodes by cubic Hermite (the plan's smooth Bezier motion is
    reproduced to the interpolation error; velocity its derivative).
    """
    count = plan.node_count
    kp = np.tile(np.asarray(kp_nm_per_rad, dtype=float), (count, 1))
    kd = np.tile(np.asarray(kd_nm_s_per_rad, dtype=float), (count, 1))
    if last_kp_nm_per_rad is not None:
        kp[-1] = last_kp_nm_per_rad
    if last_kd_nm_s_per_rad is not None:
        kd[-1] = last_kd_nm_s_per_rad
    time = np.asarray(plan.time_s, dtype=float) - float(plan.time_s[0])
    return SetpointTrajectory(
        math.nan,
        time,
        np.column_stack([plan.hip_position_rad, plan.knee_position_rad]),
        np.column_stack([plan.hip_velocity_rad_s, plan.knee_velocity_rad_s]),
        np.column_stack([plan.hip_torque_nm, plan.knee_torque_nm]),
        kp,
        kd,
    )


def min_jerk(
    start: FloatArray, goal: FloatArray, duration_s: float, t_s: float
) -> tuple[FloatArray, FloatArray]:
    """Minimum-jerk interpolation from ``start`` to ``goal``: position and velocity at ``t_s``."""
    if duration_s <= 0.0:
        return goal.copy(), np.zeros_like(goal)
    tau = min(max(t_s / duration_s, 0.0), 1.0)
    shape = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    rate = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / duration_s
    delta = goal - start
    return start + shape * delta, rate * delta


def min_jerk_acceleration(
    start: FloatArray, goal: FloatArray, duration_s: float, t_s: float
) -> FloatArray:
    """The acceleration of :func:`min_jerk` at ``t_s``."""
    if duration_s <= 0.0:
        return np.zeros_like(goal)
    tau = min(max(t_s / duration_s, 0.0), 1.0)
    return (60 * tau - 180 * tau**2 + 120 * tau**3) / duration_s**2 * (goal - start)


@dataclass(frozen=True, eq=False)
class StepResult:
    """What one control step decided.

    Attributes:
        phase: The phase after the step.
        trajectory: A new trajectory to send (None: nothing new).
        effort_nm: Effort mode in an active phase: the torque to send now (one-point effort
            setpoint), envelope-clipped by the drive law; else None.
        reference_rad: The schedule's position setpoint at this state (hip, knee).
        transitions: Phase changes in this step.
    """

    phase: Phase
    trajectory: SetpointTrajectory | None
    effort_nm: FloatArray | None
    reference_rad: FloatArray
    transitions: tuple[Transition, ...] = ()


@dataclass(frozen=True)
class Transition:
    """A phase change: when, from, to and why."""

    stamp_s: float
    previous: Phase
    phase: Phase
    reason: str


@dataclass
class ControllerCounters:
    """Counts reported in diagnostics."""

    steps: int = 0
    trajectories: int = 0
    clipped_steps: int = 0
    jumps: int = 0
    refused_plans: int = 0
    refused_jumps: int = 0
    refused_enables: int = 0
    faults: int = 0
    last_refusal: str = ""
    extras: dict[str, float] = field(default_factory=dict)


class JumpController:
    """The jump controller's phase machine and the setpoints it schedules (one per leg).

    Args:
        leg: The leg description (limits, envelopes, masses, kinematics).
        config: Gains, thresholds and the command mode.
    """

    def __init__(self, leg: LegDescription, config: ControllerConfig | None = None) -> None:
        self.leg = leg
        self.config = config or ControllerConfig()
        self.phase = Phase.DISABLED
        self.plan: JumpPlan | None = None
        self.plan_refusal = ""
        self.counters = ControllerCounters()
        self.transitions: list[Transition] = []
        self.last_reason = "start-up"
        l1, l2 = leg.thigh.length_m, leg.shank.length_m
        self.stand_pose = np.array(
            inverse_kinematics(leg.foot_offset_x_m, -leg.stand_height_m, l1, l2)
        )
        self.landing_pose = np.array(
            inverse_kinematics(leg.foot_offset_x_m, -leg.landing_height_m, l1, l2)
        )
        self.detector = ContactDetector(self.config.contact())
        self.drive = DriveLaw((leg.hip_actuator.envelope, leg.knee_actuator.envelope))
        self._low = np.array([leg.hip_limits.position_min_rad, leg.knee_limits.position_min_rad])
        self._high = np.array([leg.hip_limits.position_max_rad, leg.knee_limits.position_max_rad])
        self._speed_max = np.array(
            [leg.hip_limits.velocity_max_rad_s, leg.knee_limits.velocity_max_rad_s]
        )
        self._stand_target = self.stand_pose.copy()
        self._reanchor = False
        self._pending: list[Transition] = []
        self._pending_enable: bool | None = None
        self._pending_jump = False
        self._pending_stop = False
        self._outgoing: SetpointTrajectory | None = None
        self._player = TrajectoryPlayer(SetpointTrajectory.zero_torque(), 0.0)
        self._phase_start_s = 0.0
        self._push_start_s = math.inf
        self._take_off_s: float | None = None
        self._still_since_s: float | None = None
        self._last_state: LegState | None = None
        self._wrench_stamp_s = -math.inf
        self._pending_hop = False
        self.hops = 0
        """Take-offs of the current (or last) hopping run."""
        self.hop_apexes: list[tuple[float, float]] = []
        """``(stamp_s, apex_m)`` of every hop of the current (or last) run, as the controller
        saw it (the largest rail position of the flight)."""
        self.hop_thrusts_n: list[float] = []
        """The thrust force of every decompression of the current (or last) run (N)."""
        self._hops_left = 0
        self._thrust_trim_n = 0.0
        self._flight_apex_m = -math.inf
        self._apex_seen = False

    # --- configuration ------------------------------------------------------------------

    def reconfigure(self, config: ControllerConfig) -> None:
        """New gains and thresholds (the next trajectory uses them; the detector's thresholds
        change at once)."""
        self.config = config
        self.detector.config = config.contact()

    # --- inputs -------------------------------------------------------------------------

    def add_wrench(self, wrench: WrenchSample) -> None:
        """Feed the contact detector (every wrench sample, in time order)."""
        self.add_vertical_force(float(wrench.stamp_s), float(wrench.force[2]))

    def add_vertical_force(self, stamp_s: float, force_z_n: float) -> None:
        """Feed the contact detector one vertical ground force sample (N) at ``stamp_s``."""
        if math.isfinite(force_z_n) and math.isfinite(stamp_s):
            self.detector.update(stamp_s, force_z_n)
            self._wrench_stamp_s = max(self._wrench_stamp_s, stamp_s)

    def restart_clock(self) -> None:
        """The states' clock went backwards (a restarted bridge): forget the contact state."""
        self.detector.reset()
        self._wrench_stamp_s = -math.inf

    def foot_height_m(self, state: LegState) -> float:
        """Foot height above the ground from the kinematics: ``z + p_z(q)`` (m)."""
        _, foot_z = foot_position(
            state.position[1], state.position[2], self.leg.thigh.length_m, self.leg.shank.length_m
        )
        return float(state.position[0] + foot_z)

    def foot_in_contact(self, state: LegState) -> bool:
        """Ground contact: the contact detector while wrenches are fresh, else the kinematics."""
        fresh = abs(state.stamp_s - self._wrench_stamp_s) <= self.config.wrench_timeout_s
        if fresh and self.detector.in_contact is not None:
            return bool(self.detector.in_contact)
        return foot_on_ground(self.foot_height_m(state), self.config.touchdown_clearance_m)

    # --- requests (applied at the next step; safe to call from service callbacks) -------

    def load_plan(self, plan: JumpPlan) -> str | None:
        """Check and store a plan; returns the refusal reason, or None when accepted.

        A plan arriving during a jump is refused (the running plan stays).
        """
        reason: str | None
        if self.phase in JUMPING_PHASES:
            reason = f"plan not taken during a jump (phase {self.phase.value})"
        else:
            reason = check_plan(plan, self.leg, self.config)
        if reason:
            self.counters.refused_plans += 1
            self.counters.last_refusal = reason
            self.plan_refusal = reason
            return reason
        self.plan = plan
        self.plan_refusal = ""
        return None

    def describe_plan(self, plan: JumpPlan) -> bool:
        """Swap in ``plan`` if it is the loaded plan with its description added (the same
        nodes; the model, limits and predicted apex arrived after the points). Allowed in
        every phase: nothing executed changes. Returns whether it was swapped in."""
        loaded = self.plan
        if loaded is None or loaded.node_count != plan.node_count:
            return False
        for name in (
            "time_s", "z_m", "z_dot_m_s", "force_z_n", "hip_position_rad", "hip_velocity_rad_s",
            "hip_torque_nm", "knee_position_rad", "knee_velocity_rad_s", "knee_torque_nm",
        ):
            if not np.array_equal(getattr(loaded, name), getattr(plan, name)):
                return False
        self.plan = plan
        return True

    def enable_refusal(self) -> str | None:
        """Why enabling is refused now (None if the leg may be enabled)."""
        state = self._last_state
        if state is None:
            return "no joint state received yet"
        on_ground = self.foot_in_contact(state) or (
            self.config.rail_is_measured
            and foot_on_ground(self.foot_height_m(state), self.config.touchdown_clearance_m)
        )
        if not on_ground:
            return (
                "the foot is off the ground (leg in the air): enabling waits until it has "
                "landed"
            )
        qd = np.abs(np.asarray(state.velocity[1:3], dtype=float))
        k = int(np.argmax(qd))
        if qd[k] > self.config.enable_velocity_tolerance_rad_s:
            return (
                f"the {ACTUATED[k]} moves at {qd[k]:.2f} rad/s (enabling needs < "
                f"{self.config.enable_velocity_tolerance_rad_s:g} rad/s)"
            )
        rail = abs(float(state.velocity[0]))
        if rail > self.config.enable_rail_speed_tolerance_m_s:
            return (
                f"the carriage moves at {rail:.2f} m/s (enabling needs < "
                f"{self.config.enable_rail_speed_tolerance_m_s:g} m/s)"
            )
        return None

    def enable(self, on: bool) -> tuple[bool, str]:
        """Request enabling (-> idle: move from the measured pose to the stand pose and hold)
        or disabling (-> zero torque).

        Enabling is refused, with the reason, during a jump and unless the foot is on the
        ground and the leg is slow. Enabling an enabled, standing controller starts the move
        to the stand pose again from where the leg is (e.g. after the stand was reset).
        """
        if on:
            reason = self.enable_refusal()
            if reason is None and self.phase in JUMPING_PHASES:
                reason = f"a jump is running (phase {self.phase.value})"
            if reason:
                self.counters.refused_enables += 1
                self.counters.last_refusal = f"enable refused: {reason}"
                return False, reason
        self._pending_enable = bool(on)
        return True, "enabling: moving to the stand pose" if on else "disabled: zero torque"

    def stop(self) -> str:
        """Request damping at the next step (from any phase)."""
        self._pending_stop = True
        return "damping"

    def jump_refusal(self) -> str | None:
        """Why a jump cannot start now (None if it can)."""
        if self.plan is None:
            return "no plan loaded (call /qddleg/optimise first)"
        if self.phase == Phase.DISABLED:
            return "controller disabled (call /qddleg/enable)"
        if self.phase == Phase.DAMPING:
            return f"controller in damping ({self.last_reason}); enable it again first"
        if self.phase == Phase.FLIGHT:
            return "leg is in flight"
        if self.phase in JUMPING_PHASES:
            return f"a jump is running (phase {self.phase.value})"
        if self._pending_jump:
            return "a jump is already requested"
        if not self.is_standing():
            return "leg is not standing still yet (wait for the stand pose)"
        return None

    def hop_refusal(self) -> str | None:
        """Why hopping cannot start now (None if it can)."""
        config = self.config
        if config.hop_strategy == "optimised":
            reason = self.jump_refusal()
            return f"{reason} (hop_strategy optimised)" if reason else None
        if self.phase == Phase.DISABLED:
            return "controller disabled (call /qddleg/enable)"
        if self.phase == Phase.DAMPING:
            return f"controller in damping ({self.last_reason}); enable it again first"
        if self.phase in JUMPING_PHASES:
            return f"a jump is running (phase {self.phase.value})"
        if self._pending_hop or self._pending_jump:
            return "a jump is already requested"
        if self.hop_pose() is None:
            return (
                f"hop_height_m {config.hop_height_m:g} m is out of this leg's reach "
                f"({self.leg.thigh.length_m + self.leg.shank.length_m:g} m)"
            )
        if not self.is_standing():
            return "leg is not standing still yet (wait for the stand pose)"
        return None

    def request_hop(self) -> tuple[bool, str]:
        """Request ``hop_count`` hops with ``hop_strategy``; refused with a reason when not
        possible. ``stop`` ends it (damping) in any phase."""
        reason = self.hop_refusal()
        if reason:
            self.counters.refused_jumps += 1
            self.counters.last_refusal = reason
            return False, reason
        config = self.config
        if config.hop_strategy == "optimised":
            self._hops_left = config.hop_count
            self._reset_hop_record()
            self._pending_jump = True
            return True, f"hopping started: {config.hop_count} optimised push-offs"
        self._pending_hop = True
        return True, (
            f"hopping started: {config.hop_count} hops to {config.hop_apex_m:g} m "
            "(impedance-plus-thrust)"
        )

    def hop_pose(self) -> FloatArray | None:
        """The pose the hopping PD holds: the hip ``hop_height_m`` above the foot."""
        return self._pose_at(self.leg.foot_offset_x_m, self.config.hop_height_m)

    def hop_thrust_n(self, bottom_height_m: float) -> float:
        """The thrust force of the next decompression (N): ``hop_thrust_n`` (or, at 0, the
        estimate ``M g (apex - z_bottom) / (hop_height - z_bottom)``, the work that lifts the
        leg from the bottom to the apex done over the stroke to the nominal height, plus a trim
        integrating ``hop_thrust_adapt_n_per_m`` times each apex's error: the estimate ignores
        the spring's energy and the losses) plus the apex feedback on the previous apex, and the
        kick, clipped to ``[0, hop_thrust_max_n]``."""
        config = self.config
        base = config.hop_thrust_n
        if base <= 0.0:
            stroke = max(config.hop_height_m - bottom_height_m, 0.01)
            weight = self.leg.total_mass_kg * GRAVITY_M_S2
            base = weight * (config.hop_apex_m - bottom_height_m) / stroke + self._thrust_trim_n
        previous = self.hop_apexes[-1][1] if self.hop_apexes else config.hop_apex_m
        thrust = base + config.hop_apex_gain_n_per_m * (config.hop_apex_m - previous)
        thrust += self.hop_kick_n(self.hops)
        return float(min(max(thrust, 0.0), config.hop_thrust_max_n))

    def hop_kick_n(self, hops_done: int) -> float:
        """The kick added to the thrust of the hop after ``hops_done`` take-offs (N): every
        ``hop_kick_every`` hops ``+-hop_kick_thrust_n``, alternating, else 0."""
        every = self.config.hop_kick_every
        if every <= 0 or hops_done <= 0 or hops_done % every:
            return 0.0
        sign = 1.0 if (hops_done // every) % 2 else -1.0
        return sign * self.config.hop_kick_thrust_n

    @property
    def awaiting_apex(self) -> bool:
        """In a hop's flight, the apex not yet seen (the carriage still rising)."""
        return self.phase == Phase.HOP_FLIGHT and not self._apex_seen

    def forget_flight_apex(self) -> None:
        """The carriage was moved in flight (a test perturbation, the shooting of the return
        map): the flight's apex is the largest rail position from the next state on."""
        self._flight_apex_m = -math.inf

    def _reset_hop_record(self) -> None:
        self.hops = 0
        self.hop_apexes = []
        self.hop_thrusts_n = []
        self._thrust_trim_n = 0.0

    def _record_hop_apex(self, stamp_s: float) -> None:
        apex = self._flight_apex_m
        self.hop_apexes.append((stamp_s, apex))
        config = self.config
        if config.hop_thrust_n <= 0.0:  # the energy estimate's trim (integral action)
            self._thrust_trim_n += config.hop_thrust_adapt_n_per_m * (config.hop_apex_m - apex)

    def request_jump(self) -> tuple[bool, str]:
        """Request a jump with the loaded plan; refused with a reason when not possible."""
        reason = self.jump_refusal()
        if reason:
            self.counters.refused_jumps += 1
            self.counters.last_refusal = reason
            return False, reason
        self._pending_jump = True
        return True, "jump started: crouching"

    def fault(self, reason: str, stamp_s: float) -> SetpointTrajectory | None:
        """Go to damping now (lost bridge, bad speeds): latched until enabled again.

        Returns the damping trajectory to send (None if already disabled or damping).
        """
        if not self._fault(reason, stamp_s):
            return None
        return self._take_outgoing()

    def _fault(self, reason: str, stamp_s: float) -> bool:
        """Damping from inside a step (its result carries the trajectory); False if already
        disabled or damping."""
        if self.phase in (Phase.DISABLED, Phase.DAMPING):
            return False
        self.counters.faults += 1
        self._pending_jump = False
        self._pending_hop = False
        self._hops_left = 0
        self._set_phase(Phase.DAMPING, stamp_s, reason)
        return True

    def is_standing(self) -> bool:
        """Whether the leg holds the stand pose, still (a jump may start)."""
        state = self._last_state
        if state is None or self.phase not in (Phase.IDLE, Phase.STAND):
            return False
        if state.stamp_s < self._player.end_s:
            return False  # the move to the stand pose is still running
        q = state.position[1:3]
        qd = state.velocity[1:3]
        return bool(
            np.max(np.abs(qd)) <= self.config.stand_velocity_tolerance_rad_s
            and np.max(np.abs(q - self._stand_target)) <= self.config.stand_position_tolerance_rad
        )

    @property
    def push_start_s(self) -> float:
        """Start of the current (or last) push-off on the state clock (inf before a jump)."""
        return self._push_start_s

    @property
    def schedule(self) -> TrajectoryPlayer:
        """The trajectory the controller last scheduled, as the bridge plays it."""
        return self._player

    # --- the step -----------------------------------------------------------------------

    def step(self, state: LegState) -> StepResult:
        """One supervisor step at the state's time: requests, faults, phase logic."""
        now = float(state.stamp_s)
        self._last_state = state
        self.counters.steps += 1
        self._apply_requests(state)
        if self.phase not in (Phase.DISABLED, Phase.DAMPING):
            qd = np.abs(np.asarray(state.velocity[1:3], dtype=float))
            k = int(np.argmax(qd - self._speed_max))
            if qd[k] > self._speed_max[k]:
                self._fault(f"{ACTUATED[k]} speed {qd[k]:.1f} rad/s beyond its limit", now)
        self._advance_phase(state)
        reference = self._player.setpoint_at(now)
        effort = None
        if self.config.mode == CommandMode.EFFORT and self.phase not in (
            Phase.DISABLED,
            Phase.DAMPING,
        ):
            q = state.position[1:3].tolist()
            qd_list = state.velocity[1:3].tolist()
            requested, applied = self.drive.torques_nm(reference, q, qd_list)
            if applied != requested:
                self.counters.clipped_steps += 1
            effort = np.array(applied)
        transitions, self._pending = tuple(self._pending), []
        return StepResult(
            self.phase, self._take_outgoing(), effort, reference.position_rad, transitions
        )

    def _take_outgoing(self) -> SetpointTrajectory | None:
        outgoing, self._outgoing = self._outgoing, None
        if outgoing is None:
            return None
        if self.config.mode == CommandMode.EFFORT and self.phase not in (
            Phase.DISABLED,
            Phase.DAMPING,
        ):
            return None  # effort mode: the controller plays it and sends torques
        self.counters.trajectories += 1
        return outgoing

    def _schedule(self, trajectory: SetpointTrajectory, start_s: float, on_receipt: bool) -> None:
        """Play ``trajectory`` from ``start_s``; send it (NaN start if ``on_receipt``)."""
        clamped_position = np.clip(trajectory.position_rad, self._low, self._high)
        trajectory = SetpointTrajectory(
            math.nan if on_receipt else start_s,
            trajectory.time_from_start_s,
            clamped_position,
            trajectory.velocity_rad_s,
            trajectory.feedforward_nm,
            trajectory.kp_nm_per_rad,
            trajectory.kd_nm_s_per_rad,
            trajectory.has_position,
            trajectory.has_velocity,
        )
        self._player = TrajectoryPlayer(trajectory, start_s)
        self._outgoing = trajectory

    def _apply_requests(self, state: LegState) -> None:
        now = state.stamp_s
        if self._pending_stop:
            self._pending_stop = False
            self._pending_jump = False
            self._pending_hop = False
            self._hops_left = 0
            self._set_phase(Phase.DAMPING, now, "stop requested")
        if self._pending_enable is not None:
            on, self._pending_enable = self._pending_enable, None
            if not on:
                self._pending_jump = False
                self._pending_hop = False
                self._hops_left = 0
                self._set_phase(Phase.DISABLED, now, "disable requested")
            elif self.phase not in JUMPING_PHASES:
                q = np.asarray(state.position[1:3], dtype=float)
                self._schedule(self._stand_up(q), now, on_receipt=True)
                if self.phase == Phase.IDLE:
                    self._pending.append(Transition(now, Phase.IDLE, Phase.IDLE, "re-enabled"))
                self._set_phase(Phase.IDLE, now, "enable requested")
        if self._pending_jump:
            self._pending_jump = False
            if self.phase in (Phase.IDLE, Phase.STAND) and self.plan is not None:
                self.counters.jumps += 1
                if self._hops_left > 0:  # optimised hopping: one hop per push-off
                    self._hops_left -= 1
                    self.hops += 1
                start = now + self.config.trajectory_lead_s
                trajectory, push_offset = self._jump_trajectory(self.plan)
                self._schedule(trajectory, start, on_receipt=False)
                self._push_start_s = start + push_offset
                self._take_off_s = None
                self._set_phase(Phase.CROUCH, now, "jump requested")
        if self._pending_hop:
            self._pending_hop = False
            if self.phase in (Phase.IDLE, Phase.STAND) and self.hop_pose() is not None:
                self._reset_hop_record()
                self._hops_left = self.config.hop_count
                self.counters.jumps += 1
                self._hop_start(state)

    # --- trajectories -------------------------------------------------------------------

    def _standing_torque(self, positions: FloatArray) -> FloatArray:
        if not self.config.gravity_support:
            return np.zeros_like(positions)
        return np.array([self.leg.standing_torque_nm(q[0], q[1]) for q in positions])

    def _move(
        self,
        start: FloatArray,
        goal: FloatArray,
        kp: Sequence[float] | None = None,
        kd: Sequence[float] | None = None,
        feedforward: bool = True,
    ) -> SetpointTrajectory:
        """A sampled minimum-jerk move ``start`` -> ``goal`` (stance gains, standing torque)."""
        config = self.config
        distance = float(np.max(np.abs(goal - start)))
        duration = max(config.min_move_time_s, 1.875 * distance / config.move_speed_rad_s)
        return self._sampled_move(
            start,
            goal,
            duration,
            config.kp_nm_per_rad if kp is None else kp,
            config.kd_nm_s_per_rad if kd is None else kd,
            feedforward,
        )

    def _sampled_move(
        self,
        start: FloatArray,
        goal: FloatArray,
        duration_s: float,
        kp: Sequence[float],
        kd: Sequence[float],
        feedforward: bool,
    ) -> SetpointTrajectory:
        count = max(2, int(math.ceil(duration_s / self.config.trajectory_sample_s)) + 1)
        times = np.linspace(0.0, duration_s, count)
        samples = [min_jerk(start, goal, duration_s, t) for t in times]
        positions = np.array([sample[0] for sample in samples])
        velocities = np.array([sample[1] for sample in samples])
        torque = self._standing_torque(positions) if feedforward else np.zeros_like(positions)
        return SetpointTrajectory.from_points(times, positions, velocities, torque, kp, kd)

    def _jump_trajectory(self, plan: JumpPlan) -> tuple[SetpointTrajectory, float]:
        """Crouch, settle, push-off, retraction and hold in one trajectory; returns it and the
        push-off's start offset."""
        config = self.config
        push = self._rolling_plan(
            plan_trajectory(
                plan,
                config.kp_nm_per_rad,
                config.kd_nm_s_per_rad,
                config.flight_kp_nm_per_rad,
                config.flight_kd_nm_s_per_rad,
            ),
            plan,
            self._stand_target,
        )
        first, last = push.position_rad[0], push.position_rad[-1]
        crouch = self._ground_move(self._stand_target, float(plan.z_m[0]), first)
        retract = self._sampled_move(
            last,
            self.landing_pose,
            config.retract_time_s,
            config.flight_kp_nm_per_rad,
            config.flight_kd_nm_s_per_rad,
            feedforward=False,
        )
        # The retraction starts from rest at the plan's last pose (the plan's end velocity is
        # braked by the flight damping): its first point is its second sample.
        first_sample_s = float(retract.time_from_start_s[1])
        retract_tail = SetpointTrajectory(
            math.nan,
            retract.time_from_start_s[1:] - first_sample_s,
            retract.position_rad[1:],
            retract.velocity_rad_s[1:],
            retract.feedforward_nm[1:],
            retract.kp_nm_per_rad[1:],
            retract.kd_nm_s_per_rad[1:],
        )
        # Settle: the crouch's last point held (its gains) while the feed-forward ramps from
        # the standing torque to the plan's first torque.
        settle_s = max(config.settle_time_s, 1e-3)
        push_offset = crouch.duration_s + settle_s
        whole = crouch.then(push, settle_s).then(retract_tail, first_sample_s)
        return whole, push_offset

    def _land(self, state: LegState, reason: str) -> None:
        q = np.asarray(state.position[1:3], dtype=float)
        target = self._rolling_pose(q, self.leg.stand_height_m)
        self._stand_target = target if target is not None else self.stand_pose.copy()
        self._set_phase(Phase.LANDING, float(state.stamp_s), reason)

    def _rolling_plan(
        self, push: SetpointTrajectory, plan: JumpPlan, anchor: FloatArray
    ) -> SetpointTrajectory:
        """The plan's push-off on the round foot that rolls from where it stands.

        The plan's kinematics hold a point foot below the hip; the stand's foot is a sphere
        fixed to the shank, which rolls as the shank turns (:meth:`_rolling_pose`). Each node
        keeps the plan's hip height, hip speed and ground force: its joint angles are the
        rolling pose at that height, its joint speeds ``J_r^-1 [0, -z_dot]`` and its torques
        the plan's plus ``-(J(q_rolled) - J(q_plan))^T [0, F_z]`` (the same vertical force
        through the moved foot). Without this, the PD would pull the rolled foot back under
        the hip: a lateral force at the edge of the friction cone. Nodes that leave the
        workspace keep the plan's values.
        """
        l1, l2, r = self.leg.thigh.length_m, self.leg.shank.length_m, self.leg.foot_radius_m
        if r <= 0.0:
            return push
        position = push.position_rad.copy()
        velocity = push.velocity_rad_s.copy()
        torque = push.feedforward_nm.copy()
        for k in range(plan.node_count):
            q = self._rolling_pose(anchor, float(plan.z_m[k]))
            if q is None:
                continue
            jacobian = foot_jacobian(q[0], q[1], l1, l2)
            rolling = jacobian + np.array([[r, r], [0.0, 0.0]])
            try:
                qd = np.linalg.solve(rolling, np.array([0.0, -float(plan.z_dot_m_s[k])]))
            except np.linalg.LinAlgError:
                continue
            planned = foot_jacobian(position[k, 0], position[k, 1], l1, l2)
            force = np.array([0.0, float(plan.force_z_n[k])])
            torque[k] = torque[k] - (jacobian - planned).T @ force
            position[k], velocity[k] = q, qd
        return SetpointTrajectory(
            push.start_s,
            push.time_from_start_s,
            position,
            velocity,
            torque,
            push.kp_nm_per_rad,
            push.kd_nm_s_per_rad,
        )

    def _hold(self, kp: Sequence[float], kd: Sequence[float]) -> SetpointTrajectory:
        """Hold the stand target (the stand height with the foot where it is)."""
        target = self._stand_target
        return SetpointTrajectory.hold(target, kp, kd, self._standing_torque(target[None])[0])

    def _pose_at(self, foot_x_m: float, height_m: float) -> FloatArray | None:
        """Joint angles with the foot ``foot_x_m`` ahead of the hip, ``height_m`` below it."""
        try:
            return np.array(
                inverse_kinematics(
                    foot_x_m, -height_m, self.leg.thigh.length_m, self.leg.shank.length_m
                )
            )
        except ValueError:
            return None

    def _foot_x_m(self, q: FloatArray) -> float:
        x, _ = foot_position(q[0], q[1], self.leg.thigh.length_m, self.leg.shank.length_m)
        return float(x)

    def _rolling_pose(self, anchor: FloatArray, height_m: float) -> FloatArray | None:
        """Joint angles at hip height ``height_m`` with the round foot rolled, without
        slipping, from where it stands at the pose ``anchor``.

        The foot is a sphere of radius r fixed to the shank: turning the shank by d(theta)
        (theta = q_hip + q_knee) rolls its centre by ``-r d(theta)`` along the ground, so
        ``p_x(q) + r theta = p_x(anchor) + r theta_anchor`` and ``p_z(q) = -height``
        (Newton's method from the point-foot pose). None outside the workspace.
        """
        l1, l2, r = self.leg.thigh.length_m, self.leg.shank.length_m, self.leg.foot_radius_m
        x_anchor, _ = foot_position(anchor[0], anchor[1], l1, l2)
        rolled = float(x_anchor) + r * float(anchor[0] + anchor[1])
        q = self._pose_at(float(x_anchor), height_m)
        if q is None:
            return None
        for _ in range(20):
            x, z = foot_position(q[0], q[1], l1, l2)
            residual = np.array([float(x) + r * float(q[0] + q[1]) - rolled, float(z) + height_m])
            if np.max(np.abs(residual)) < 1e-12:
                break
            jacobian = foot_jacobian(q[0], q[1], l1, l2) + np.array([[r, r], [0.0, 0.0]])
            try:
                q = q - np.linalg.solve(jacobian, residual)
            except np.linalg.LinAlgError:
                return None
        return q if np.all(np.isfinite(q)) else None

    def _stand_up(self, q: FloatArray) -> SetpointTrajectory:
        """The move from ``q`` to the stand height, the foot kept where it stands."""
        offset = self._foot_x_m(q) - self.leg.foot_offset_x_m
        target = self._rolling_pose(q, self.leg.stand_height_m)
        if target is None or abs(offset) > self.config.stand_foot_offset_tolerance_m:
            # the foot lies far from its stand position (a collapse, a fall): stand up to the
            # nominal pose in joint space (the foot slides back under the hip); once still,
            # the hold is re-anchored where the foot ended (no lateral force left)
            self._stand_target = self.stand_pose.copy()
            self._reanchor = True
            return self._move(q, self._stand_target)
        self._reanchor = False
        self._stand_target = target
        return self._ground_move(q, self.leg.stand_height_m, self._stand_target)

    def _ground_move(
        self, start: FloatArray, height_m: float, goal: FloatArray
    ) -> SetpointTrajectory:
        """A minimum-jerk move of the hip height with the foot rolling where it stands.

        The references stay on the foot-on-the-ground manifold (:meth:`_rolling_pose`, and
        ``qd`` from its derivative), so a foot that friction holds sees no position error
        along the ground, hence no lateral force from the PD; with the standing torque as
        feed-forward the ground force points straight up. Falls back to a joint-space move
        to ``goal`` where the path leaves the workspace.
        """
        config = self.config
        l1, l2, r = self.leg.thigh.length_m, self.leg.shank.length_m, self.leg.foot_radius_m
        _, foot_z = foot_position(start[0], start[1], l1, l2)
        z0 = -float(foot_z)
        distance = float(np.max(np.abs(goal - start)))
        duration = max(config.min_move_time_s, 1.875 * distance / config.move_speed_rad_s)
        count = max(2, int(math.ceil(duration / config.trajectory_sample_s)) + 1)
        times = np.linspace(0.0, duration, count)
        z_start, z_goal = np.array([z0]), np.array([height_m])
        mass = self.leg.total_mass_kg
        positions, velocities, torques = [], [], []
        for t in times:
            z, z_dot = min_jerk(z_start, z_goal, duration, t)
            z_ddot = float(min_jerk_acceleration(z_start, z_goal, duration, t)[0])
            q = self._rolling_pose(start, float(z[0]))
            if q is None:
                return self._move(start, goal)
            jacobian = foot_jacobian(q[0], q[1], l1, l2)
            rolling = jacobian + np.array([[r, r], [0.0, 0.0]])
            try:
                qd = np.linalg.solve(rolling, np.array([0.0, -float(z_dot[0])]))
            except np.linalg.LinAlgError:
                return self._move(start, goal)
            if float(np.max(np.abs(qd))) > 2.0 * config.move_speed_rad_s:
                return self._move(start, goal)  # near a singular pose: no fast references
            positions.append(q)
            velocities.append(qd)
            torque = self._standing_torque(q[None])[0]
            if config.gravity_support:  # the carriage's acceleration: F_z = M (g + z'')
                torque = torque - jacobian.T @ np.array([0.0, mass * z_ddot])
            torques.append(torque)
        positions_array = np.array(positions)
        positions_array[0] = start  # the move starts at the setpoint (or pose) it leaves
        return SetpointTrajectory.from_points(
            times,
            positions_array,
            np.array(velocities),
            np.array(torques),
            config.kp_nm_per_rad,
            config.kd_nm_s_per_rad,
        )

    # --- phases -------------------------------------------------------------------------

    def _set_phase(self, phase: Phase, stamp_s: float, reason: str) -> None:
        if phase == self.phase:
            return
        transition = Transition(float(stamp_s), self.phase, phase, reason)
        self.transitions.append(transition)
        self._pending.append(transition)
        self.phase = phase
        self.last_reason = reason
        self._phase_start_s = float(stamp_s)
        self._still_since_s = None
        if phase == Phase.DAMPING:
            self._schedule(
                SetpointTrajectory.damping(self.config.damping_kd_nm_s_per_rad),
                stamp_s,
                on_receipt=True,
            )
        elif phase == Phase.DISABLED:
            self._schedule(SetpointTrajectory.zero_torque(), stamp_s, on_receipt=True)
        elif phase == Phase.LANDING:
            config = self.config
            self._schedule(
                self._hold(config.landing_kp_nm_per_rad, config.landing_kd_nm_s_per_rad),
                stamp_s,
                on_receipt=True,
            )
        elif phase == Phase.STAND:
            config = self.config
            self._schedule(
                self._hold(config.kp_nm_per_rad, config.kd_nm_s_per_rad),
                stamp_s,
                on_receipt=True,
            )

    def _hop_hold(self, stamp_s: float, kp: Sequence[float], kd: Sequence[float],
                  feedforward: FloatArray | None = None) -> None:
        pose = self.hop_pose()
        assert pose is not None  # checked when hopping was requested
        torque = np.zeros(2) if feedforward is None else feedforward
        self._schedule(SetpointTrajectory.hold(pose, kp, kd, torque), stamp_s, True)

    def _hop_thrust(self, state: LegState, reason: str) -> None:
        """Decompression: the hopping PD plus the thrust force through ``J^T`` at this pose."""
        now = float(state.stamp_s)
        thrust = self.hop_thrust_n(float(state.position[0]))
        self.hop_thrusts_n.append(thrust)
        q = np.asarray(state.position[1:3], dtype=float)
        jacobian = foot_jacobian(q[0], q[1], self.leg.thigh.length_m, self.leg.shank.length_m)
        feedforward = -jacobian.T @ np.array([0.0, thrust])
        self._set_phase(Phase.HOP_THRUST, now, reason)
        config = self.config
        self._hop_hold(now, config.hop_kp_nm_per_rad, config.hop_kd_nm_s_per_rad, feedforward)

    def hop_start_gain_scale(self, q: FloatArray, height_m: float) -> float:
        """The first hop's stance gains, as a fraction of ``hop_kp``: from rest at the stand
        height the hopping PD is a compressed spring (rest length ``hop_height_m``); its
        energy ``K_z (hop_height - z)^2 / 2`` (``K_z`` the vertical stiffness ``[J^-T K
        J^-1]_zz`` at the stand pose) is scaled to the ``M g (apex - z)`` the commanded apex
        needs, so the first apex lands near it instead of the full spring's kick."""
        config = self.config
        jacobian = foot_jacobian(q[0], q[1], self.leg.thigh.length_m, self.leg.shank.length_m)
        try:
            inverse = np.linalg.inv(jacobian)
        except np.linalg.LinAlgError:
            return 1.0
        stiffness = inverse.T @ np.diag(config.hop_kp_nm_per_rad) @ inverse
        stroke = config.hop_height_m - height_m
        spring_j = 0.5 * float(stiffness[1, 1]) * stroke * stroke
        target = config.hop_start_apex_m if config.hop_start_apex_m > 0.0 else config.hop_apex_m
        need_j = self.leg.total_mass_kg * GRAVITY_M_S2 * (target - height_m)
        if spring_j <= 0.0 or need_j <= 0.0:
            return 1.0
        return float(min(max(need_j / spring_j, 0.05), 1.0))

    def _hop_start(self, state: LegState) -> None:
        """The first hop from the stand: the hopping PD (gains scaled by
        :meth:`hop_start_gain_scale`), no thrust; then the hopping law."""
        now = float(state.stamp_s)
        config = self.config
        q = np.asarray(state.position[1:3], dtype=float)
        scale = self.hop_start_gain_scale(q, float(state.position[0]))
        self._set_phase(Phase.HOP_THRUST, now, "hopping requested: the spring from the stand")
        kp = [scale * k for k in config.hop_kp_nm_per_rad]
        kd = [scale * k for k in config.hop_kd_nm_s_per_rad]
        self._hop_hold(now, kp, kd)

    def _advance_hopping(self, state: LegState) -> None:
        """The impedance-plus-thrust hop: thrust -> flight (take-off) -> compression
        (touch-down) -> thrust (bottom: the carriage turns upwards)."""
        now = float(state.stamp_s)
        config = self.config
        in_contact = self.foot_in_contact(state)
        if self.phase == Phase.HOP_THRUST:
            if not in_contact:
                self.hops += 1
                self._hops_left -= 1
                self._take_off_s = now
                self._flight_apex_m = float(state.position[0])
                self._apex_seen = False
                self._set_phase(Phase.HOP_FLIGHT, now, f"hop {self.hops}: take-off")
                self._hop_hold(now, config.flight_kp_nm_per_rad, config.flight_kd_nm_s_per_rad)
            elif now - self._phase_start_s > config.take_off_timeout_s:
                self._hops_left = 0
                self._land(state, "no take-off: the thrust did not lift the leg")
        elif self.phase == Phase.HOP_FLIGHT:
            z = float(state.position[0])
            if not self._apex_seen:
                self._flight_apex_m = max(self._flight_apex_m, z)
                if float(state.velocity[0]) <= 0.0:
                    self._apex_seen = True
                    self._record_hop_apex(now)
            assert self._take_off_s is not None
            if now - self._take_off_s > config.max_flight_time_s:
                self._fault(f"no touch-down within {config.max_flight_time_s} s", now)
            elif now - self._take_off_s >= config.min_flight_time_s and in_contact:
                if not self._apex_seen:  # touched down still rising: the highest sample
                    self._apex_seen = True
                    self._record_hop_apex(now)
                if self._hops_left <= 0:
                    self._land(state, f"hopping done ({self.hops} hops): touch-down")
                else:
                    self._set_phase(Phase.HOP_COMPRESSION, now, "touch-down: compression")
                    self._hop_hold(now, config.hop_kp_nm_per_rad, config.hop_kd_nm_s_per_rad)
        elif self.phase == Phase.HOP_COMPRESSION:
            if float(state.velocity[0]) >= 0.0:
                self._hop_thrust(state, "bottom of the stance: thrust")
            elif now - self._phase_start_s > config.take_off_timeout_s:
                self._hops_left = 0
                self._land(state, "compression did not end")

    def _advance_phase(self, state: LegState) -> None:
        now = float(state.stamp_s)
        config = self.config
        if self.phase in HOPPING_PHASES:
            self._advance_hopping(state)
            return
        if self.phase == Phase.IDLE and self._reanchor and now >= self._player.end_s:
            qd = np.asarray(state.velocity[1:3], dtype=float)
            if float(np.max(np.abs(qd))) <= config.stand_velocity_tolerance_rad_s:
                q = np.asarray(state.position[1:3], dtype=float)
                target = self._rolling_pose(q, self.leg.stand_height_m)
                self._reanchor = False
                if target is not None:
                    self._stand_target = target
                    self._schedule(
                        self._ground_move(q, self.leg.stand_height_m, target), now, True
                    )
        if self.phase == Phase.CROUCH:
            if now >= self._push_start_s:
                self._set_phase(Phase.PUSH_OFF, now, "crouched at the plan's start pose")
        if self.phase == Phase.PUSH_OFF:
            assert self.plan is not None
            end = self._push_start_s + self.plan.stance_time_s
            if now >= end:
                self._set_phase(Phase.FLIGHT, end, "take-off: the plan's end reached")
        elif self.phase == Phase.FLIGHT:
            # A touch-down needs a take-off first: the foot seen off the ground. The bridge
            # may run the push-off later than planned (a trajectory that arrived late starts
            # late, whole), so the foot can still be pushing when the plan's clock says flight.
            in_contact = self.foot_in_contact(state)
            if self._take_off_s is None and not in_contact:
                self._take_off_s = now
            if now - self._phase_start_s > config.max_flight_time_s:
                self._fault(f"no touch-down within {config.max_flight_time_s} s", now)
            elif self._take_off_s is None:
                if now - self._phase_start_s > config.take_off_timeout_s:
                    self._land(state, "no take-off: the foot stayed on the ground")
            elif now - self._take_off_s >= config.min_flight_time_s and in_contact:
                self._land(state, "touch-down: the foot is on the ground")
        elif self.phase == Phase.LANDING:
            still = bool(
                np.max(np.abs(state.velocity[1:3])) <= config.stand_velocity_tolerance_rad_s
                and abs(state.velocity[0]) <= 0.05
            )
            if still:
                self._still_since_s = now if self._still_since_s is None else self._still_since_s
                if now - self._still_since_s >= config.settle_time_s:
                    self._set_phase(Phase.STAND, now, "settled after landing")
                    if self._hops_left > 0 and self.plan is not None:
                        self._pending_jump = True  # optimised hopping: the next push-off
            else:
                self._still_since_s = None
