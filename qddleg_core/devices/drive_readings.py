"""What every drive family's host driver shares: the joint readings and the fault latch.

:class:`MotorBus` (MIT) and :class:`Cia402Bus` (CiA 402) keep one status record per joint with
``position_rad``, ``velocity_rad_s`` and ``torque_nm`` (the newest reply), and latch the first
fault reason with its time; :class:`DriveReadings` is that part, written once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Generic, Protocol, TypeVar

import numpy as np


class JointReading(Protocol):
    """A joint's newest reading from its drive (joint side, SI units)."""

    position_rad: float
    velocity_rad_s: float
    torque_nm: float


StatusT = TypeVar("StatusT", bound=JointReading)


class DriveReadings(Generic[StatusT]):
    """Joint readings in joint order and the first-fault latch (a base of the host drivers).

    Subclasses set ``status`` (one :class:`JointReading` per joint), ``fault`` (``None``) and
    ``fault_at_s`` (NaN) in their constructor.
    """

    status: Sequence[StatusT]
    fault: str | None
    fault_at_s: float

    def positions(self) -> np.ndarray:
        """Joint positions (rad) in joint order."""
        return np.array([status.position_rad for status in self.status])

    def velocities(self) -> np.ndarray:
        """Joint velocities (rad/s) in joint order."""
        return np.array([status.velocity_rad_s for status in self.status])

    def torques(self) -> np.ndarray:
        """Joint torques (N m) the drives report, in joint order."""
        return np.array([status.torque_nm for status in self.status])

    def _trip(self, reason: str, now: float) -> None:
        """Latch ``reason`` as the fault unless one is latched already (the first cause)."""
        if self.fault is None:
            self.fault = reason
            self.fault_at_s = now
