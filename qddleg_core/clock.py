"""The project's clocks: one place for what "now" means.

* :func:`monotonic_s` -- every timeout and watchdog (never jumps, never goes back).
* :class:`SteadyWallClock` -- the stamps of a real stand: wall time when it started plus the
  monotonic time since, so stamps look like ROS wall-clock time (comparable with other
  machines' logs at start-up) but never jump when NTP or a user sets the system clock, and the
  bridge's trajectory schedule and timeouts stay monotonic.
"""

from __future__ import annotations

import time


def monotonic_s() -> float:
    """Monotonic seconds (``time.monotonic``): for timeouts and watchdogs."""
    return time.monotonic()


class SteadyWallClock:
    """Wall-aligned monotonic time: ``wall_at_start + (monotonic - monotonic_at_start)``."""

    def __init__(self) -> None:
        self._offset_s = time.time() - time.monotonic()

    def now_s(self) -> float:
        """Seconds since the epoch, advancing with the monotonic clock."""
        return time.monotonic() + self._offset_s

    def from_monotonic_s(self, monotonic: float) -> float:
        """A monotonic reading on this clock (e.g. a sensor sample's receive time)."""
        return monotonic + self._offset_s
