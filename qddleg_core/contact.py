"""The one foot-contact detector: take-off and touch-down from the vertical ground force.

Every user -- the controller's phases, the live jump metrics of the force logger, ``qddleg
jump`` and ``qddleg report`` (through :mod:`qddleg_core.jump_metrics`) and the hardware
backend's ``foot_contact`` diagnostic -- feeds :class:`ContactDetector` the vertical ground
force ``F_z`` (frame ``ground``, z up) sample by sample, with the thresholds of one
:class:`ContactConfig` (the same defaults everywhere):

* hysteresis: the foot is *in contact* once ``F_z`` rises above ``contact_on_n`` and *in
  flight* once it falls below ``contact_off_n`` (< ``contact_on_n``), so noise around one
  threshold cannot chatter;
* a change needs ``contact_samples`` consecutive samples beyond the threshold (a single
  spike is not a landing), and its time is the linear interpolation of the first crossing
  between the two samples around it (so the event time does not depend on the sample count).

Without a force sensor the controller falls back to the kinematics (:func:`foot_on_ground`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qddleg_core.errors import ConfigError


@dataclass(frozen=True)
class ContactConfig:
    """Thresholds of the contact detector and of the jump metrics built on it.

    Defaults are sized for the test stands (0.66 kg moving mass, standing weight about 6.5 N):
    contact on at 2 N, off at 1 N, two samples; push-off above 10 N (1.5 x the weight).

    Attributes:
        contact_on_n: ``F_z`` above which the foot is in contact (N).
        contact_off_n: ``F_z`` below which the foot is in flight (N), < ``contact_on_n``.
        push_on_n: ``F_z`` whose last upward crossing marks the start of push-off (N; jump
            metrics).
        min_flight_s: Flights shorter than this are a bounce, merged into the stance (s; jump
            metrics).
        contact_samples: Consecutive samples beyond a threshold a change needs (>= 1).
    """

    contact_on_n: float = 2.0
    contact_off_n: float = 1.0
    push_on_n: float = 10.0
    min_flight_s: float = 0.01
    contact_samples: int = 2

    def __post_init__(self) -> None:
        for name in ("contact_on_n", "contact_off_n", "push_on_n", "min_flight_s"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(name, "must be finite")
        if self.contact_off_n >= self.contact_on_n:
            raise ConfigError("contact_off_n", "must be below contact_on_n (hysteresis)")
        if self.push_on_n < self.contact_on_n:
            raise ConfigError("push_on_n", "must be at least contact_on_n")
        if self.min_flight_s < 0.0:
            raise ConfigError("min_flight_s", "must be >= 0")
        try:
            samples_ok = (
                float(self.contact_samples).is_integer() and self.contact_samples >= 1
            )
        except (TypeError, ValueError, OverflowError):
            samples_ok = False
        if not samples_ok:
            raise ConfigError("contact_samples", "must be an integer >= 1")


@dataclass(frozen=True)
class ContactEvent:
    """A detected change: ``"take_off"`` or ``"touch_down"`` at ``time_s`` (interpolated)."""

    kind: str
    time_s: float


def crossing_time(t0: float, f0: float, t1: float, f1: float, level: float) -> float:
    """Time where the segment (t0, f0)-(t1, f1) crosses ``level`` (linear interpolation)."""
    if f1 == f0:
        return t1
    fraction = min(max((level - f0) / (f1 - f0), 0.0), 1.0)
    return t0 + fraction * (t1 - t0)


class ContactDetector:
    """Streaming contact state from ``F_z`` samples (see the module docstring).

    Args:
        config: Thresholds.
    """

    def __init__(self, config: ContactConfig | None = None) -> None:
        self.config = config or ContactConfig()
        self.in_contact: bool | None = None
        self.last_event: ContactEvent | None = None
        self._last: tuple[float, float] | None = None
        self._count = 0
        self._crossing_s = math.nan

    def reset(self) -> None:
        """Forget the state (the next sample decides it afresh)."""
        self.in_contact = None
        self.last_event = None
        self._last = None
        self._count = 0

    def update(self, stamp_s: float, force_z_n: float) -> ContactEvent | None:
        """Add a sample (time order; older, repeated or non-finite ones are ignored)."""
        if not (math.isfinite(stamp_s) and math.isfinite(force_z_n)):
            return None
        last = self._last
        if last is not None and stamp_s <= last[0]:
            return None
        self._last = (stamp_s, force_z_n)
        config = self.config
        if self.in_contact is None:
            self.in_contact = force_z_n > config.contact_off_n
            return None
        if self.in_contact:
            level, kind = config.contact_off_n, "take_off"
            beyond = force_z_n < level
        else:
            level, kind = config.contact_on_n, "touch_down"
            beyond = force_z_n > level
        if not beyond:
            self._count = 0
            return None
        self._count += 1
        if self._count == 1:
            assert last is not None
            self._crossing_s = crossing_time(last[0], last[1], stamp_s, force_z_n, level)
        if self._count < config.contact_samples:
            return None
        self._count = 0
        self.in_contact = not self.in_contact
        self.last_event = ContactEvent(kind, self._crossing_s)
        return self.last_event


def foot_on_ground(foot_height_m: float, clearance_m: float) -> bool:
    """Kinematic contact (no force sensor): the foot within ``clearance_m`` of the ground."""
    return foot_height_m < clearance_m
