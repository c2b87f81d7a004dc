"""An in-memory :class:`~qddleg_core.backend.LegBackend` for tests that must not need pybullet.

Each actuated joint is a rigid inertia ``I = I_link_about_joint + GR^2 J_rotor`` driven by the
setpoint (the bridge's source, asked every step) through the drive law, integrated with
semi-implicit Euler at ``physics_rate_hz``; the joints are independent (no coupling, no
gravity) and stop at their position limits. The rail is held at the stand height
(``hold_rail``) or falls freely (no ground). The wrench is the total weight while the rail is
held, else zero.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from qddleg_core import GRAVITY_M_S2
from qddleg_core.backend import DriveLaw, SetpointSource
from qddleg_core.kinematics import inverse_kinematics
from qddleg_core.leg import LegDescription, LinkSpec
from qddleg_core.records import HealthStatus, LegState, WrenchSample


def _inertia_about_proximal_joint(link: LinkSpec) -> float:
    return link.inertia_kg_m2 + link.mass_kg * (link.com_fraction * link.length_m) ** 2


class FakeBackend:
    """Two independent rigid joint inertias and a held (or free) rail."""

    simulates_time = True

    def __init__(
        self, leg: LegDescription, physics_rate_hz: float = 4000.0, hold_rail: bool = True
    ) -> None:
        self.leg = leg
        self.dt_s = 1.0 / physics_rate_hz
        self.hold_rail = hold_rail
        hip_rotor = leg.hip_actuator.reflected_inertia_kg_m2
        knee_rotor = leg.knee_actuator.reflected_inertia_kg_m2
        self.inertia_kg_m2 = np.array(
            [
                _inertia_about_proximal_joint(leg.thigh) + hip_rotor,
                _inertia_about_proximal_joint(leg.shank) + knee_rotor,
            ]
        )
        self.drive = DriveLaw((leg.hip_actuator.envelope, leg.knee_actuator.envelope))
        self._limits = [leg.hip_limits, leg.knee_limits]
        self._steps = 0
        self._remainder_s = 0.0
        self.applied_torque_nm = np.zeros(2)
        self.reset()

    def reset(self) -> None:
        """Standing pose at the stand height, at rest; zero torque."""
        q_hip, q_knee = inverse_kinematics(
            self.leg.foot_offset_x_m,
            -self.leg.stand_height_m,
            self.leg.thigh.length_m,
            self.leg.shank.length_m,
        )
        self.position = np.array([self.leg.stand_height_m, q_hip, q_knee])
        self.velocity = np.zeros(3)
        self.applied_torque_nm = np.zeros(2)
        self.requested_torque_nm = np.zeros(2)

    def advance(self, duration_s: float, source: SetpointSource) -> None:
        """Integrate ``duration_s`` (whole physics steps; the remainder carries over), asking
        ``source`` for the setpoint every step and applying it through the drive law."""
        total = duration_s + self._remainder_s
        steps = int(math.floor(total / self.dt_s + 1e-9))
        self._remainder_s = total - steps * self.dt_s
        for _ in range(steps):
            q = self.position[1:]
            qd = self.velocity[1:]
            setpoint = source.setpoint_at(self.now_s())
            requested, applied = self.drive.torques_nm(setpoint, q.tolist(), qd.tolist())
            tau = np.array(applied)
            self.requested_torque_nm = np.array(requested)
            self.applied_torque_nm = tau
            self.velocity[1:] += tau / self.inertia_kg_m2 * self.dt_s
            self.position[1:] += self.velocity[1:] * self.dt_s
            for j, limits in enumerate(self._limits):
                low, high = limits.position_min_rad, limits.position_max_rad
                if self.position[1 + j] < low or self.position[1 + j] > high:
                    self.position[1 + j] = min(high, max(low, self.position[1 + j]))
                    self.velocity[1 + j] = 0.0
            if not self.hold_rail:
                self.velocity[0] -= GRAVITY_M_S2 * self.dt_s
                self.position[0] += self.velocity[0] * self.dt_s
            self._steps += 1

    def now_s(self) -> float:
        """Simulated time (s)."""
        return self._steps * self.dt_s

    def read(self) -> tuple[LegState, WrenchSample]:
        """Joint state and wrench now."""
        stamp = self.now_s()
        effort = np.array([0.0, *self.applied_torque_nm])
        state = LegState(stamp, self.position.copy(), self.velocity.copy(), effort)
        force_z = self.leg.total_mass_kg * GRAVITY_M_S2 if self.hold_rail else 0.0
        wrench = WrenchSample(stamp, np.array([0.0, 0.0, force_z]), np.zeros(3), "ground")
        return state, wrench

    def health(self) -> list[HealthStatus]:
        """One OK status with the step count."""
        return [
            HealthStatus(
                "qddleg backend: fake",
                HealthStatus.OK,
                "in-memory joints",
                (("steps", str(self._steps)), ("sim_time_s", f"{self.now_s():.4f}")),
            )
        ]

    def close(self) -> None:
        """Nothing to release."""


def create_backend(parameters: Mapping[str, Any], leg: LegDescription) -> FakeBackend:
    """Registry factory: ``physics_rate_hz`` and ``fake_hold_rail`` from the node parameters."""
    return FakeBackend(
        leg,
        physics_rate_hz=float(parameters.get("physics_rate_hz", 4000.0)),
        hold_rail=bool(parameters.get("fake_hold_rail", True)),
    )
