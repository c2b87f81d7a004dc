"""Jump metrics from the ground-reaction force and the joint states, live or from a bag.

Contact detection is the project's one detector, :class:`qddleg_core.contact.ContactDetector`
(vertical ground force ``F_z`` on the foot, frame ``ground``, z up; hysteresis between
``contact_on_n`` and ``contact_off_n``, ``contact_samples`` consecutive samples, event times
interpolated at the threshold crossing), the same the controller's phases use. A flight
shorter than ``min_flight_s`` (a bounce of the force signal, not a jump) is merged back into
the stance.

For one jump:

* push-off start: the last upward crossing of ``push_on_n`` before take-off (the force rising
  above the standing weight); the contact start if the force never crossed it;
* stance time ``T_st`` = take-off - push-off start (the plan's ``stance_time_s``);
* peak force: the largest ``F_z`` between push-off start and take-off;
* impulse: ``integral F_z dt`` over the same interval (trapezoidal rule), compared with the
  plan's ``integral F_z dt`` over its time grid;
* flight time ``t_f`` = touch-down - take-off; a ballistic flight rises ``g t_f^2 / 8``, so
  the apex implied by the flight is ``h_to + g t_f^2 / 8`` with ``h_to`` the rail position at
  take-off (compared with the plan's ``h_max``);
* take-off speed: the rail velocity at take-off (joint states), compared with ``v_to``;
  the measured apex is the largest rail position during the flight.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qddleg_core import GRAVITY_M_S2
from qddleg_core.contact import ContactConfig, ContactDetector, crossing_time
from qddleg_core.plan import JumpPlan

__all__ = [
    "ContactConfig",
    "JumpMetrics",
    "JumpTracker",
    "PlanTargets",
    "analyse",
    "phases",
]


@dataclass(frozen=True)
class PlanTargets:
    """The plan quantities a jump is compared with."""

    h_max_m: float
    v_to_m_s: float
    stance_time_s: float
    peak_force_n: float
    impulse_n_s: float

    @staticmethod
    def from_plan(plan: JumpPlan) -> PlanTargets:
        """Targets of a :class:`JumpPlan`."""
        return PlanTargets(
            h_max_m=float(plan.h_max_m),
            v_to_m_s=float(plan.v_to_m_s),
            stance_time_s=float(plan.stance_time_s),
            peak_force_n=float(plan.peak_force_n),
            impulse_n_s=float(np.trapezoid(plan.force_z_n, plan.time_s)),
        )


@dataclass(frozen=True)
class JumpMetrics:
    """Measured quantities of one jump (NaN where a stream was missing).

    Attributes:
        index: Jump number since the tracker started (0-based).
        push_start_s, takeoff_s, touchdown_s: Event times (s, stamps of the samples).
        stance_time_s: Take-off minus push-off start (s).
        flight_time_s: Touch-down minus take-off (s).
        peak_force_n: Largest F_z during push-off (N).
        impulse_n_s: Integral of F_z over push-off (N s).
        takeoff_height_m: Rail position (hip height) at take-off (m).
        takeoff_speed_m_s: Rail velocity at take-off (m/s).
        apex_rise_from_flight_m: g t_f^2 / 8 (m).
        apex_from_flight_m: takeoff_height_m + g t_f^2 / 8 (m).
        apex_measured_m: Largest rail position during the flight (m).
        plan: Targets of the plan current at take-off, or None.
    """

    index: int
    push_start_s: float
    takeoff_s: float
    touchdown_s: float
    stance_time_s: float
    flight_time_s: float
    peak_force_n: float
    impulse_n_s: float
    takeoff_height_m: float
    takeoff_speed_m_s: float
    apex_rise_from_flight_m: float
    apex_from_flight_m: float
    apex_measured_m: float
    plan: PlanTargets | None = None

    @property
    def apex_m(self) -> float:
        """The apex compared with the plan's h_max (m): the largest rail position measured in
        flight where joint states were recorded, else the flight-time estimate (which assumes
        landing at the take-off height and reads a few per cent low when the leg retracts)."""
        if math.isfinite(self.apex_measured_m):
            return self.apex_measured_m
        return self.apex_from_flight_m

    def comparison(self) -> dict[str, dict[str, float]]:
        """``{quantity: {measured, planned, error, error_pct}}`` for the planned quantities."""
        if self.plan is None:
            return {}
        pairs = {
            "h_max_m": (self.apex_m, self.plan.h_max_m),
            "v_to_m_s": (self.takeoff_speed_m_s, self.plan.v_to_m_s),
            "stance_time_s": (self.stance_time_s, self.plan.stance_time_s),
            "peak_force_n": (self.peak_force_n, self.plan.peak_force_n),
            "impulse_n_s": (self.impulse_n_s, self.plan.impulse_n_s),
        }
        result = {}
        for key, (measured, planned) in pairs.items():
            error = measured - planned
            percent = 100.0 * error / planned if planned else float("nan")
            result[key] = {
                "measured": measured,
                "planned": planned,
                "error": error,
                "error_pct": percent,
            }
        return result

    def as_dict(self) -> dict[str, object]:
        """JSON-ready mapping (measurements plus the plan comparison)."""
        data: dict[str, object] = {
            "index": self.index,
            "push_start_s": self.push_start_s,
            "takeoff_s": self.takeoff_s,
            "touchdown_s": self.touchdown_s,
            "stance_time_s": self.stance_time_s,
            "flight_time_s": self.flight_time_s,
            "peak_force_n": self.peak_force_n,
            "impulse_n_s": self.impulse_n_s,
            "takeoff_height_m": self.takeoff_height_m,
            "takeoff_speed_m_s": self.takeoff_speed_m_s,
            "apex_rise_from_flight_m": self.apex_rise_from_flight_m,
            "apex_from_flight_m": self.apex_from_flight_m,
            "apex_measured_m": self.apex_measured_m,
        }
        data["vs_plan"] = self.comparison()
        return data

    def key_values(self) -> list[tuple[str, str]]:
        """Flat ``(key, value)`` strings for diagnostic_msgs/KeyValue."""
        values = [
            (key, f"{value:.6g}" if isinstance(value, float) else str(value))
            for key, value in self.as_dict().items()
            if key != "vs_plan"
        ]
        for quantity, row in self.comparison().items():
            values.append((f"plan_{quantity}", f"{row['planned']:.6g}"))
            values.append((f"error_{quantity}", f"{row['error']:.6g}"))
            values.append((f"error_pct_{quantity}", f"{row['error_pct']:.3g}"))
        return values


class JumpTracker:
    """Streaming jump detector: feed wrench and joint-state samples, get one result per jump.

    Samples of each stream must arrive in time order; the two streams are independent.

    Args:
        config: Contact thresholds (the shared detector's) and the push-off threshold.
        history_s: Joint-state history kept (s).
        stance_samples: Force samples of the current stance kept for the push-off figures
            (the push-off's start is searched among them).
    """

    def __init__(
        self,
        config: ContactConfig | None = None,
        history_s: float = 2.0,
        stance_samples: int = 20000,
    ) -> None:
        self.config = config or ContactConfig()
        self.history_s = history_s
        self.plan: PlanTargets | None = None
        self.jumps: list[JumpMetrics] = []
        self.detector = ContactDetector(self.config)
        self._stance: deque[tuple[float, float]] = deque(maxlen=stance_samples)
        self._takeoff: tuple[float, float, float, float] | None = None
        self._states: deque[tuple[float, float, float]] = deque()
        self._last_s: float | None = None
        self._bounces: list[tuple[float, float]] = []

    def reconfigure(self, config: ContactConfig) -> None:
        """New thresholds from the next sample on (the contact state is kept)."""
        self.config = config
        self.detector.config = config

    @property
    def in_contact(self) -> bool | None:
        """The detector's contact state (None before the first sample)."""
        return self.detector.in_contact

    def set_plan(self, plan: JumpPlan | PlanTargets | None) -> None:
        """Plan the next jumps are compared with."""
        self.plan = PlanTargets.from_plan(plan) if isinstance(plan, JumpPlan) else plan

    def add_joint_state(
        self, stamp_s: float, rail_position_m: float, rail_velocity_m_s: float
    ) -> None:
        """Add a rail sample (position = hip height, velocity = its rate)."""
        self._states.append((stamp_s, rail_position_m, rail_velocity_m_s))
        keep_from = stamp_s - self.history_s
        if self._takeoff is not None:
            keep_from = min(keep_from, self._takeoff[0] - 0.1)
        while self._states and self._states[0][0] < keep_from:
            self._states.popleft()

    def add_wrench(self, stamp_s: float, force_z_n: float) -> JumpMetrics | None:
        """Add a vertical-force sample; returns the metrics when it completes a jump."""
        if not math.isfinite(force_z_n) or not math.isfinite(stamp_s):
            return None
        if self._last_s is not None and stamp_s <= self._last_s:
            return None  # out of order or repeated: ignored
        self._last_s = stamp_s
        was_in_contact = self.detector.in_contact
        event = self.detector.update(stamp_s, force_z_n)
        if was_in_contact is not False or self.detector.in_contact:
            self._stance.append((stamp_s, force_z_n))
        if event is None:
            return None
        if event.kind == "take_off":
            self._takeoff = (event.time_s, *self._push_figures(event.time_s))
            return None
        takeoff = self._takeoff
        self._takeoff = None
        if takeoff is not None and event.time_s - takeoff[0] < self.config.min_flight_s:
            self._bounces.append((takeoff[0], event.time_s))
            return None  # a bounce: the stance goes on (its samples were kept)
        result = self._finish(takeoff, event.time_s) if takeoff is not None else None
        self._stance.clear()
        self._bounces.clear()
        self._stance.append((event.time_s, self.config.contact_on_n))
        self._stance.append((stamp_s, force_z_n))
        return result

    def _push_figures(self, takeoff_s: float) -> tuple[float, float, float]:
        """``(push start, peak force, impulse)`` of the stance up to the take-off crossing.

        Push-off starts at the last upward crossing of ``push_on_n`` before the take-off (the
        stance's first sample if there is none); the impulse is the trapezoidal integral of
        ``F_z`` from there to the take-off crossing (where ``F_z`` is ``contact_off_n``). The
        force's recovery after a merged bounce is not a new push-off.
        """
        samples = np.array(self._stance) if self._stance else np.zeros((0, 2))
        samples = samples[samples[:, 0] < takeoff_s]
        if len(samples) == 0:
            return takeoff_s, math.nan, 0.0
        level = self.config.push_on_n
        t, f = samples[:, 0], samples[:, 1]
        upward = [
            k
            for k in np.nonzero((f[:-1] < level) & (f[1:] >= level))[0]
            if not any(t[k] <= end and t[k + 1] >= begin for begin, end in self._bounces)
        ]
        if upward:
            k = int(upward[-1])
            start_s = crossing_time(t[k], f[k], t[k + 1], f[k + 1], level)
            times = np.concatenate([[start_s], t[k + 1:], [takeoff_s]])
            values = np.concatenate([[level], f[k + 1:], [self.config.contact_off_n]])
        else:
            start_s = float(t[0])
            times = np.concatenate([t, [takeoff_s]])
            values = np.concatenate([f, [self.config.contact_off_n]])
        peak = float(np.max(values[:-1]))
        return float(start_s), peak, float(np.trapezoid(values, times))

    def _finish(
        self, takeoff: tuple[float, float, float, float], touchdown_s: float
    ) -> JumpMetrics:
        takeoff_s, push_start_s, peak_n, impulse_n_s = takeoff
        flight = touchdown_s - takeoff_s
        rise = GRAVITY_M_S2 * flight**2 / 8.0
        states = np.array(self._states) if self._states else np.zeros((0, 3))
        if states.shape[0] >= 1 and states[0, 0] <= takeoff_s <= states[-1, 0]:
            height = float(np.interp(takeoff_s, states[:, 0], states[:, 1]))
            speed = float(np.interp(takeoff_s, states[:, 0], states[:, 2]))
        else:
            height = speed = float("nan")
        in_flight = states[(states[:, 0] >= takeoff_s) & (states[:, 0] <= touchdown_s)]
        apex = float(np.max(in_flight[:, 1])) if len(in_flight) else float("nan")
        metrics = JumpMetrics(
            index=len(self.jumps),
            push_start_s=push_start_s,
            takeoff_s=takeoff_s,
            touchdown_s=touchdown_s,
            stance_time_s=takeoff_s - push_start_s,
            flight_time_s=flight,
            peak_force_n=peak_n,
            impulse_n_s=impulse_n_s,
            takeoff_height_m=height,
            takeoff_speed_m_s=speed,
            apex_rise_from_flight_m=rise,
            apex_from_flight_m=height + rise,
            apex_measured_m=apex,
            plan=self.plan,
        )
        self.jumps.append(metrics)
        return metrics


def phases(
    time_s: Sequence[float] | np.ndarray,
    force_z_n: Sequence[float] | np.ndarray,
    config: ContactConfig | None = None,
) -> np.ndarray:
    """Contact flag per force sample (True in contact) from the shared detector.

    A sample's flag is the detector's state after it (a change shows from the sample that
    confirms it, ``contact_samples`` samples after the crossing).
    """
    detector = ContactDetector(config or ContactConfig())
    flags = np.zeros(len(force_z_n), dtype=bool)
    for k, (t, value) in enumerate(zip(time_s, force_z_n)):
        detector.update(float(t), float(value))
        flags[k] = bool(detector.in_contact)
    return flags


def analyse(
    wrench_time_s: Sequence[float] | np.ndarray,
    force_z_n: Sequence[float] | np.ndarray,
    state_time_s: Sequence[float] | np.ndarray = (),
    rail_position_m: Sequence[float] | np.ndarray = (),
    rail_velocity_m_s: Sequence[float] | np.ndarray = (),
    plan: JumpPlan | PlanTargets | None = None,
    config: ContactConfig | None = None,
) -> list[JumpMetrics]:
    """Every complete jump (take-off followed by touch-down) in recorded streams.

    Runs the same :class:`JumpTracker` the live logger uses, interleaving the two streams by
    time.
    """
    tracker = JumpTracker(config=config or ContactConfig(), history_s=float("inf"))
    tracker.set_plan(plan)
    states = list(zip(state_time_s, rail_position_m, rail_velocity_m_s))
    j = 0
    for t, f in zip(wrench_time_s, force_z_n):
        while j < len(states) and states[j][0] <= t:
            tracker.add_joint_state(*(float(v) for v in states[j]))
            j += 1
        tracker.add_wrench(float(t), float(f))
    return tracker.jumps
