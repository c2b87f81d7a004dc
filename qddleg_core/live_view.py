"""What the live view (``qddleg viz``) draws, ROS- and Foxglove-free.

* :class:`RateLimiter` -- at most ``rate_hz`` samples per second of the stream's own stamps
  (the bridge's clock: in lockstep the simulated time), so a fast or a slow simulation is
  thinned alike.
* :func:`ground_force_arrow` -- the ground reaction force as an arrow: from the foot's point
  on the ground, along the force, its length proportional to the force.
* :class:`PlanTracking` -- the plan's height, vertical force and joint torques at the time
  since the controller's push-off start, beside the measured ones: the plot panels' "against
  the plan".

The leg's frame transforms are :func:`qddleg_core.robot_description.frame_transforms`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from qddleg_core.plan import JumpPlan
from qddleg_core.records import LegState


class RateLimiter:
    """Lets a sample through when its stamp is at least one period after the last one let
    through. A stamp that goes back (a reset, a restarted bridge) starts the count anew.

    Args:
        rate_hz: Samples per second of stamp time (> 0).
    """

    def __init__(self, rate_hz: float) -> None:
        self.period_s = 0.0
        self.set_rate(rate_hz)
        self._last_s = -math.inf

    def set_rate(self, rate_hz: float) -> None:
        """Change the rate (> 0, finite)."""
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"rate {rate_hz!r} Hz must be positive and finite")
        # a little slack: samples exactly one period apart (1 kHz stamps, 100 Hz) all pass
        self.period_s = (1.0 - 1e-6) / rate_hz

    def due(self, stamp_s: float) -> bool:
        """Whether the sample stamped ``stamp_s`` passes (and is counted as passed)."""
        if stamp_s < self._last_s or stamp_s - self._last_s >= self.period_s:
            self._last_s = stamp_s
            return True
        return False


@dataclass(frozen=True)
class Arrow:
    """An arrow in frame ``ground``: it starts at ``origin_m`` and points along ``+x`` of the
    rotation ``rotation_xyzw`` for ``length_m``.

    Attributes:
        origin_m: Tail (x, y, z; m).
        rotation_xyzw: Orientation (unit quaternion) taking ``+x`` to the arrow's direction.
        length_m: Total length (m).
        force_n: The force's magnitude (N).
    """

    origin_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]
    length_m: float
    force_n: float


def ground_force_arrow(
    force_n: tuple[float, float, float] | Any, contact_x_m: float, metres_per_newton: float,
    minimum_force_n: float = 0.5,
) -> Arrow | None:
    """The ground reaction force on the foot drawn at the foot's point on the ground.

    Args:
        force_n: The force the ground applies to the foot (x, y, z; N) in frame ``ground``.
        contact_x_m: The foot's x in frame ``ground`` (the arrow's tail, at z = 0).
        metres_per_newton: Arrow length per newton.
        minimum_force_n: Below this magnitude (flight, sensor noise) there is no arrow.

    Returns:
        The arrow, or None when the force is below ``minimum_force_n`` or not finite.
    """
    fx, fy, fz = (float(v) for v in force_n)
    magnitude = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not math.isfinite(magnitude) or magnitude < minimum_force_n:
        return None
    # the rotation taking +x to the unit force direction d: about the axis x cross d
    dx, dy, dz = fx / magnitude, fy / magnitude, fz / magnitude
    axis = (0.0, -dz, dy)  # (1, 0, 0) x (dx, dy, dz)
    norm = math.hypot(axis[1], axis[2])
    angle = math.atan2(norm, dx)
    if norm < 1e-12:
        rotation = (0.0, 0.0, 0.0, 1.0) if dx > 0.0 else (0.0, 0.0, 1.0, 0.0)
    else:
        s = math.sin(0.5 * angle) / norm
        rotation = (0.0, axis[1] * s, axis[2] * s, math.cos(0.5 * angle))
    return Arrow((float(contact_x_m), 0.0, 0.0), rotation, magnitude * metres_per_newton,
                 magnitude)


class PlanTracking:
    """The plan beside the measurement, on the time since the push-off start.

    Feed it the plan (:meth:`set_plan`) and the controller's push-off start on the bridge's
    clock (:meth:`set_push_start`); :meth:`sample` returns the measured values of a joint state
    and wrench and, during the plan's stance (``0 <= t - push_start <= stance_time``), the
    plan's values at that time, linearly interpolated between its nodes.
    """

    def __init__(self) -> None:
        self.plan: JumpPlan | None = None
        self.push_start_s = math.nan

    def set_plan(self, plan: JumpPlan | None) -> None:
        """The plan the controller executes (None: none)."""
        self.plan = plan

    def set_push_start(self, push_start_s: float | None) -> None:
        """The push-off start of the current or last jump on the bridge's clock (None: no
        jump yet)."""
        self.push_start_s = math.nan if push_start_s is None else float(push_start_s)

    def sample(self, state: LegState, force_z_n: float) -> dict[str, float]:
        """Measured values (``height_m``, ``force_z_n``, ``hip_torque_nm``,
        ``knee_torque_nm``) and, in the plan's stance, ``time_from_push_start_s`` and the
        plan's (``plan_height_m``, ``plan_force_z_n``, ``plan_hip_torque_nm``,
        ``plan_knee_torque_nm``)."""
        out = {
            "stamp_s": float(state.stamp_s),
            "height_m": float(state.position[0]),
            "force_z_n": float(force_z_n),
            "hip_torque_nm": float(state.effort[1]),
            "knee_torque_nm": float(state.effort[2]),
        }
        plan = self.plan
        if plan is None or not math.isfinite(self.push_start_s):
            return out
        t = float(state.stamp_s) - self.push_start_s
        if not 0.0 <= t <= float(plan.time_s[-1]):
            return out
        out["time_from_push_start_s"] = t
        for key, values in (
            ("plan_height_m", plan.z_m),
            ("plan_force_z_n", plan.force_z_n),
            ("plan_hip_torque_nm", plan.hip_torque_nm),
            ("plan_knee_torque_nm", plan.knee_torque_nm),
        ):
            out[key] = float(np.interp(t, plan.time_s, values))
        return out
