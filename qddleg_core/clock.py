"""The project's clocks: one place for what "now" means.

* :func:`monotonic_s` -- every timeout and watchdog (never jumps, never goes back).
* :class:`SteadyWallClock` -- the stamps of a real stand: wall time when it started plus the
  monotonic time since, so stamps look like ROS wall-clock time (comparable with other
  machines' logs at start-up) but never jump when NTP or a user sets the system clock, and the
  bridge's trajectory schedule and timeouts stay monotonic.
* :class:`HostActivityClock` -- a drive bus's timeouts: monotonic time without the host's own
  stalls.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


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


class HostActivityClock:
    """Monotonic time in which the host's own stalls count as at most ``max_step_s``.

    A drive bus's timeouts must measure the drives' silence, not the host's: a host that was
    descheduled for 200 ms has neither sent SYNCs nor read the replies waiting, and
    ``MotorBus`` already counts only unanswered frames for that reason. Read at least once per
    cycle, this clock advances as the monotonic clock does, except that a gap between two
    readings longer than ``max_step_s`` advances it by ``max_step_s`` only (a simulated
    Cia402 drive fleet pumped in the host's loop tripped "no heartbeat" after a loaded-machine
    stall). Thread-safe.
    """

    def __init__(self, max_step_s: float = 0.01, source: Callable[[], float] = time.monotonic):
        if not max_step_s > 0.0:
            raise ValueError(f"max_step_s must be > 0, got {max_step_s!r}")
        self.max_step_s = float(max_step_s)
        self._source = source
        self._lock = threading.Lock()
        self._last = source()
        self._stalled_s = 0.0

    @property
    def stalled_s(self) -> float:
        """Time (s) left out so far: the parts of the gaps beyond ``max_step_s``."""
        return self._stalled_s

    def __call__(self) -> float:
        with self._lock:
            now = self._source()
            step = now - self._last
            if step > self.max_step_s:
                self._stalled_s += step - self.max_step_s
            self._last = max(self._last, now)
            return now - self._stalled_s
