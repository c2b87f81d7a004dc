"""The leg bridge's trajectory scheduler and command watchdog, ROS-free (tested without ROS).

:class:`SetpointScheduler` is the bridge's :class:`~qddleg_core.backend.SetpointSource`: the
backend asks it for the setpoint at every physics step (simulation) or drive cycle (hardware).
It executes :class:`~qddleg_core.trajectory.SetpointTrajectory` records as
joint_trajectory_controller does, on the bridge's clock:

* a trajectory starts at its start time (a NaN start: when it is received); one that arrives
  after its start time is *late*: it starts on arrival, whole (its points shifted), and is
  counted, with its lateness;
* a newer trajectory replaces the running one from its own start time; until then the running
  one goes on (a newer one replaces one that has not started yet, too);
* after its last point the last point is held;
* before any trajectory (``idle``) the torque is zero.

Watchdog (on the monotonic clock, whatever the timing mode): a trajectory authorises motion
until its last point; the controller keeps a hold alive with messages (trajectories or
heartbeats). When the controller has been silent for ``command_timeout_s`` *and* the backend
clock is past the end of everything it sent, the scheduler goes to ``damping``
(``tau = -damping_kd qd``) for ``damping_duration_s``, then ``zero`` torque;
:meth:`SetpointScheduler.controller_lost` (the lockstep bridge, when its wait for the controller
times out) goes to ``damping`` at once. Only a new trajectory leaves ``damping``/``zero``
(a heartbeat does not). Rejected trajectories are counted and never applied.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from qddleg_core.backend import ActuatorSetpoint
from qddleg_core.errors import ConfigError
from qddleg_core.trajectory import LeadIn, SetpointTrajectory, TrajectoryPlayer

PHASES: tuple[str, ...] = ("idle", "active", "damping", "zero")


@dataclass(frozen=True)
class GateConfig:
    """Settings of the command watchdog.

    Attributes:
        command_timeout_s: Controller silence (monotonic s, since its last message) that
            counts as a lost controller once the end of its trajectories has also passed.
        damping_kd_nm_s_per_rad: Damping gain applied then (N m s / rad).
        damping_duration_s: How long the damping lasts before zero torque (monotonic s).
    """

    command_timeout_s: float = 0.25
    damping_kd_nm_s_per_rad: float = 0.5
    damping_duration_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("command_timeout_s", "damping_duration_s", "damping_kd_nm_s_per_rad"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ConfigError(name, f"must be finite and >= 0, got {value}")
        if self.command_timeout_s <= 0.0:
            raise ConfigError("command_timeout_s", "must be > 0")


class SetpointScheduler:
    """Trajectory execution and watchdog of the bridge (not thread-safe; the bridge locks).

    Args:
        config: Watchdog settings.
    """

    def __init__(self, config: GateConfig | None = None) -> None:
        self.config = config or GateConfig()
        self.accepted = 0
        self.rejected = 0
        self.heartbeats = 0
        self.late = 0
        self.replaced = 0
        self.stale_events = 0
        self.last_late_s = 0.0
        self.max_late_s = 0.0
        self.last_rejection = ""
        self.max_gap_s = 0.0
        self.max_gap_at_mono_s = math.nan
        self._gaps_s: collections.deque[float] = collections.deque(maxlen=5000)
        self._active: TrajectoryPlayer | None = None
        self._pending: tuple[SetpointTrajectory, float] | None = None
        self._fallback = ActuatorSetpoint.zero_torque()
        self._phase = "idle"
        self._message_mono_s: float | None = None
        self._stale_since_mono_s = 0.0
        self._measured_q = (0.0, 0.0)

    # --- inputs ---------------------------------------------------------------------------

    def reconfigure(self, config: GateConfig) -> None:
        """Use new watchdog settings from now on."""
        self.config = config

    def reject(self, reason: str) -> None:
        """Count a trajectory refused before it became a record (e.g. at the ROS edge)."""
        self.rejected += 1
        self.last_rejection = reason

    def _heard(self, monotonic_s: float) -> None:
        if self._message_mono_s is not None:
            gap = monotonic_s - self._message_mono_s
            self._gaps_s.append(gap)
            if gap > self.max_gap_s:
                self.max_gap_s = gap
                self.max_gap_at_mono_s = monotonic_s
        self._message_mono_s = monotonic_s

    def heartbeat(self, monotonic_s: float) -> None:
        """The controller is alive (keeps a hold alive; does not leave damping)."""
        self.heartbeats += 1
        self._heard(monotonic_s)

    def submit(
        self, trajectory: SetpointTrajectory, backend_s: float, monotonic_s: float
    ) -> float:
        """Accept a trajectory received at ``backend_s``; returns its lateness (s, 0 on time).

        A NaN start means "on receipt" (never late). A late trajectory starts on receipt.
        """
        self.accepted += 1
        self._heard(monotonic_s)
        start = trajectory.start_s
        lateness = 0.0
        if math.isnan(start):
            start = backend_s
        elif start < backend_s:
            lateness = backend_s - start
            self.late += 1
            self.last_late_s = lateness
            self.max_late_s = max(self.max_late_s, lateness)
            start = backend_s
        if self._pending is not None:
            self.replaced += 1
        self._pending = (trajectory, start)
        if self._phase in ("damping", "zero", "idle"):
            self._active = None  # what ran before the fault is not resumed
            self._phase = "active"
        return lateness

    def observe(self, position_rad: tuple[float, float]) -> None:
        """The newest measured joint positions (a lead-in starts there when nothing holds)."""
        self._measured_q = position_rad

    # --- the watchdog ---------------------------------------------------------------------

    def authorised_until_s(self) -> float:
        """Backend time until which the controller's trajectories run (-inf: none)."""
        end = -math.inf
        if self._active is not None:
            end = self._active.end_s
        if self._pending is not None:
            trajectory, start = self._pending
            end = max(end, start + trajectory.duration_s)
        return end

    def update(self, backend_s: float, monotonic_s: float) -> str:
        """Evaluate the watchdog once per bridge cycle; returns the phase."""
        config = self.config
        if self._phase == "active":
            silent = (
                self._message_mono_s is None
                or monotonic_s - self._message_mono_s > config.command_timeout_s
            )
            if silent and backend_s >= self.authorised_until_s():
                self._go_damping(monotonic_s)
        elif self._phase == "damping":
            if monotonic_s - self._stale_since_mono_s > config.damping_duration_s:
                self._phase = "zero"
                self._fallback = ActuatorSetpoint.zero_torque()
        return self._phase

    def controller_lost(self, monotonic_s: float) -> None:
        """Damping at once (the lockstep bridge stopped waiting for the controller)."""
        if self._phase == "active":
            self._go_damping(monotonic_s)

    def _go_damping(self, monotonic_s: float) -> None:
        self.stale_events += 1
        self._phase = "damping"
        self._stale_since_mono_s = monotonic_s
        self._active = None
        self._pending = None
        self._fallback = ActuatorSetpoint.damping(self.config.damping_kd_nm_s_per_rad)

    def phase(self) -> str:
        """``idle``, ``active``, ``damping`` or ``zero``."""
        return self._phase

    def silent_s(self, monotonic_s: float) -> float:
        """Monotonic time since the controller's last message (inf: never heard)."""
        if self._message_mono_s is None:
            return math.inf
        return monotonic_s - self._message_mono_s

    # --- the setpoint source --------------------------------------------------------------

    def setpoint_at(self, time_s: float) -> ActuatorSetpoint:
        """The setpoint at backend time ``time_s`` (the backend asks every physics step)."""
        pending = self._pending
        if pending is not None and time_s >= pending[1]:
            self._activate(pending[0], pending[1])
        active = self._active
        if active is None:
            return self._fallback
        return active.setpoint_at(time_s)

    def _activate(self, trajectory: SetpointTrajectory, start_s: float) -> None:
        lead: LeadIn | None = None
        if trajectory.time_from_start_s[0] > 0.0:
            # the lead-in starts from the setpoint in force: its position where it held one
            # (else the measured position, at rest), and its torque
            previous = self._active.setpoint_at(start_s) if self._active is not None else None
            torque = (0.0, 0.0)
            if previous is not None:
                torque = (float(previous.feedforward_nm[0]), float(previous.feedforward_nm[1]))
            if previous is not None and self._active is not None and (
                self._active.trajectory.holds_position
            ):
                lead = LeadIn(
                    (float(previous.position_rad[0]), float(previous.position_rad[1])),
                    (float(previous.velocity_rad_s[0]), float(previous.velocity_rad_s[1])),
                    torque,
                )
            else:
                lead = LeadIn(self._measured_q, (0.0, 0.0), torque)
        self._active = TrajectoryPlayer(trajectory, start_s, lead)
        self._pending = None

    def clear(self) -> None:
        """Forget every trajectory (after a reset): zero torque until the next one."""
        self._active = None
        self._pending = None
        self._fallback = ActuatorSetpoint.zero_torque()
        self._phase = "idle"

    # --- reporting ------------------------------------------------------------------------

    def counters(self) -> dict[str, int]:
        """Accepted, rejected, late, replaced, stale and heartbeat counts."""
        return {
            "accepted": self.accepted,
            "rejected": self.rejected,
            "late": self.late,
            "replaced": self.replaced,
            "stale": self.stale_events,
            "heartbeats": self.heartbeats,
        }

    def gap_percentile_s(self, fraction: float) -> float:
        """A percentile of the controller's message gaps (s; NaN before two messages)."""
        if not self._gaps_s:
            return math.nan
        return float(np.percentile(np.asarray(self._gaps_s), 100.0 * fraction))
