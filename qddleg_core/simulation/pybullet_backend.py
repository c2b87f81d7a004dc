"""The bridge's ``pybullet`` :class:`~qddleg_core.backend.LegBackend`: a SimulatedStand."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from qddleg_core.backend import SetpointSource
from qddleg_core.leg import LegDescription
from qddleg_core.records import HealthStatus, LegState, WrenchSample
from qddleg_core.simulation.stand import ContactParameters, SimulatedStand, StandConfig


class PybulletBackend:
    """Simulated time advances in whole physics steps; the setpoint law runs every step."""

    simulates_time = True

    def __init__(self, stand: SimulatedStand) -> None:
        self.stand = stand
        self._remainder_s = 0.0
        self.resets = 0

    def read(self) -> tuple[LegState, WrenchSample]:
        """Joint state (effort = applied torque) and the ground wrench now."""
        return self.stand.state(), self.stand.wrench()

    def advance(self, duration_s: float, source: SetpointSource) -> None:
        """Step the physics by ``duration_s`` (whole steps; the remainder carries over), asking
        ``source`` for the setpoint every physics step."""
        total = duration_s + self._remainder_s
        steps = int(math.floor(total / self.stand.dt_s + 1e-9))
        self._remainder_s = total - steps * self.stand.dt_s
        self.stand.step(steps, source)

    def now_s(self) -> float:
        """Simulated time (s)."""
        return self.stand.time_s

    def reset(self) -> None:
        """Back to the standing start pose at rest, zero torque (time keeps running)."""
        self.stand.reset()
        self.resets += 1

    def health(self) -> list[HealthStatus]:
        """Physics counters."""
        stand = self.stand
        return [
            HealthStatus(
                "qddleg backend: pybullet",
                HealthStatus.OK,
                f"simulating at {stand.config.physics_rate_hz:g} Hz",
                (
                    ("physics_steps", str(stand.step_count)),
                    ("sim_time_s", f"{stand.time_s:.4f}"),
                    ("envelope_clipped_steps", str(stand.clipped_steps)),
                    ("resets", str(self.resets)),
                ),
            )
        ]

    def close(self) -> None:
        """Disconnect pybullet."""
        self.stand.close()


def stand_config_from_parameters(parameters: Mapping[str, Any]) -> StandConfig:
    """Build the :class:`StandConfig` from bridge node parameter values."""
    contact = ContactParameters(
        lateral_friction=float(parameters.get("lateral_friction", 1.0)),
        restitution=float(parameters.get("restitution", 0.0)),
        contact_stiffness_n_per_m=float(parameters.get("contact_stiffness_n_per_m", 0.0)),
        contact_damping_n_s_per_m=float(parameters.get("contact_damping_n_s_per_m", 0.0)),
    )
    return StandConfig(
        physics_rate_hz=float(parameters.get("physics_rate_hz", 4000.0)),
        contact=contact,
        reflected_inertia=bool(parameters.get("reflected_inertia", True)),
        gui=bool(parameters.get("gui", False)),
        solver_iterations=int(parameters.get("solver_iterations", 30)),
    )


def create_backend(parameters: Mapping[str, Any], leg: LegDescription) -> PybulletBackend:
    """Registry factory (see :mod:`qddleg_ros.backends`)."""
    return PybulletBackend(SimulatedStand(leg, stand_config_from_parameters(parameters)))
