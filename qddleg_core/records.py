"""Frozen records of what crosses the wire, ROS-free (conversions live in qddleg_msgs_py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LegState:
    """Joint state of the leg in :data:`qddleg_core.JOINT_NAMES` order (rail, hip, knee).

    Attributes:
        stamp_s: Time of the sample (s, ROS time).
        position: ``[z_m, q_hip_rad, q_knee_rad]``; the rail position is the hip height (m).
        velocity: ``[z_dot_m_s, q_hip_dot_rad_s, q_knee_dot_rad_s]``.
        effort: ``[0 (rail is passive), tau_hip_nm, tau_knee_nm]``: the torques applied.
    """

    stamp_s: float
    position: FloatArray
    velocity: FloatArray
    effort: FloatArray


@dataclass(frozen=True, eq=False)
class WrenchSample:
    """A force/torque measurement (N, N m) in ``frame_id``.

    The ground-reaction wrench is the force the ground applies to the foot, expressed in the
    world-fixed ``ground`` frame (``x`` forward, ``z`` up): standing still, ``force[2]`` is the
    leg's weight.
    """

    stamp_s: float
    force: FloatArray
    torque: FloatArray
    frame_id: str = "ground"


@dataclass(frozen=True)
class HealthStatus:
    """A node's health, published as diagnostic_msgs/DiagnosticStatus.

    Attributes:
        name: Status name (e.g. ``"qddleg sim_bridge: commands"``).
        level: 0 OK, 1 WARN, 2 ERROR, 3 STALE (diagnostic_msgs values).
        message: One-line summary.
        values: Key/value details.
        hardware_id: Device identifier, if any.
    """

    name: str
    level: int
    message: str
    values: tuple[tuple[str, str], ...] = ()
    hardware_id: str = ""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3
