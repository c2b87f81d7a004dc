"""Actuator model: motor records, gear ratio, torque-speed envelope, Joule heat.

A joint actuator is a motor behind a gearbox of ratio ``GR`` (motor turns per joint turn).
Seen at the joint (thesis section 2.1.4, "scaling effect of gear ratio"): torque is
multiplied by ``GR`` and speed divided by ``GR``; rotor inertia is reflected as
``GR**2 * J_rotor``.

Envelope (at the joint, per sign of mechanical power):

* motoring (torque and speed of the same sign, or speed 0): the voltage line
  ``|tau| <= stall * (1 - |omega| / no_load_speed)`` capped by the current limit ``peak``;
* braking (torque opposing the speed): the current limit ``peak`` alone (the back-EMF helps).

``kind == "box"`` replaces the voltage line by a hard speed limit: ``|tau| <= peak`` while
``|omega| <= no_load_speed`` and no motoring torque beyond it. The knee-extensor optimiser's
limits (``tau_max``, ``omega_max``) are a box.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from qddleg_core.errors import ConfigError
from qddleg_core.validation import require_keys, require_non_negative, require_positive

MOTOR_FIELDS: tuple[str, ...] = (
    "peak_torque_nm",
    "stall_torque_nm",
    "no_load_speed_rad_s",
    "rotor_inertia_kg_m2",
    "torque_constant_nm_per_a",
    "phase_resistance_ohm",
    "mass_kg",
)


@dataclass(frozen=True)
class MotorSpec:
    """A motor as its data sheet gives it, at the rotor (before any external gearbox).

    Attributes:
        name: Preset name.
        peak_torque_nm: Current-limited peak torque (N m).
        stall_torque_nm: Voltage-line torque intercept at zero speed (N m) at the supply voltage.
        no_load_speed_rad_s: Voltage-line speed intercept at zero torque (rad/s).
        rotor_inertia_kg_m2: Rotor inertia (kg m^2).
        torque_constant_nm_per_a: Torque constant k_t (N m / A), q-axis current.
        phase_resistance_ohm: Phase-to-phase resistance / winding resistance used for Joule heat.
        mass_kg: Motor mass (kg).
        internal_gear_ratio: Gear ratio inside the motor module (1 for a bare motor). The
            torque and speed fields are already at that module's output.
        source: Where the numbers come from.
    """

    name: str
    peak_torque_nm: float
    stall_torque_nm: float
    no_load_speed_rad_s: float
    rotor_inertia_kg_m2: float
    torque_constant_nm_per_a: float
    phase_resistance_ohm: float
    mass_kg: float
    internal_gear_ratio: float = 1.0
    source: str = ""

    @staticmethod
    def from_mapping(name: str, data: Mapping[str, Any]) -> MotorSpec:
        """Build and validate a motor from a config mapping (every field of MOTOR_FIELDS)."""
        field = f"motors.{name}"
        require_keys(field, data, MOTOR_FIELDS)
        values = {
            key: (require_non_negative if key == "rotor_inertia_kg_m2" else require_positive)(
                f"{field}.{key}", data[key]
            )
            for key in MOTOR_FIELDS
        }
        internal = require_positive(
            f"{field}.internal_gear_ratio", data.get("internal_gear_ratio", 1.0)
        )
        return MotorSpec(
            name=name,
            internal_gear_ratio=internal,
            source=str(data.get("source", "")),
            **values,
        )


@dataclass(frozen=True)
class TorqueSpeedEnvelope:
    """Torque limit as a function of speed, at the joint.

    Attributes:
        peak_torque_nm: Current-limited torque (N m).
        stall_torque_nm: Voltage-line intercept (N m); ignored for ``kind == "box"``.
        no_load_speed_rad_s: Voltage-line speed intercept, or the box's speed limit (rad/s).
        kind: ``"line"`` (voltage line capped by peak) or ``"box"``.
    """

    peak_torque_nm: float
    stall_torque_nm: float
    no_load_speed_rad_s: float
    kind: str = "line"

    def __post_init__(self) -> None:
        if self.kind not in ("line", "box"):
            raise ConfigError("envelope.kind", f"must be 'line' or 'box', got {self.kind!r}")
        require_positive("envelope.peak_torque_nm", self.peak_torque_nm)
        require_positive("envelope.no_load_speed_rad_s", self.no_load_speed_rad_s)
        if self.kind == "line":
            require_positive("envelope.stall_torque_nm", self.stall_torque_nm)

    @staticmethod
    def box(torque_nm: float, speed_rad_s: float) -> TorqueSpeedEnvelope:
        """A box of limits ``|tau| <= torque_nm`` for ``|omega| <= speed_rad_s``."""
        return TorqueSpeedEnvelope(torque_nm, torque_nm, speed_rad_s, "box")

    def motoring_limit_nm(self, speed_rad_s: Any) -> Any:
        """Largest |torque| (N m) in the motoring quadrant at ``speed_rad_s`` (array-friendly)."""
        speed = np.abs(np.asarray(speed_rad_s, dtype=float))
        if self.kind == "box":
            limit = np.where(speed <= self.no_load_speed_rad_s, self.peak_torque_nm, 0.0)
        else:
            line = self.stall_torque_nm * (1.0 - speed / self.no_load_speed_rad_s)
            limit = np.clip(np.minimum(self.peak_torque_nm, line), 0.0, None)
        return limit if limit.ndim else float(limit)

    def max_torque_nm(self, speed_rad_s: Any, torque_sign: Any) -> Any:
        """Largest |torque| (N m) with sign ``torque_sign`` at ``speed_rad_s``.

        Braking (``torque_sign * speed < 0``) is limited by the peak torque only.
        """
        speed = np.asarray(speed_rad_s, dtype=float)
        braking = np.sign(torque_sign) * speed < 0.0
        limit = np.where(braking, self.peak_torque_nm, self.motoring_limit_nm(speed))
        return limit if limit.ndim else float(limit)

    def torque_limit_nm(self, torque_nm: float, speed_rad_s: float) -> float:
        """Largest |torque| (N m) for a torque of ``torque_nm``'s sign at ``speed_rad_s``.

        The scalar form of :meth:`max_torque_nm` (plain floats: it runs in every physics step
        of the drive law); the two agree everywhere (tested on a grid).
        """
        if torque_nm * speed_rad_s < 0.0:  # braking: the current limit alone
            return self.peak_torque_nm
        speed = abs(speed_rad_s)
        if self.kind == "box":
            return self.peak_torque_nm if speed <= self.no_load_speed_rad_s else 0.0
        line = self.stall_torque_nm * (1.0 - speed / self.no_load_speed_rad_s)
        return max(0.0, min(self.peak_torque_nm, line))

    def clip(self, torque_nm: Any, speed_rad_s: Any) -> Any:
        """Clip a requested torque to the envelope at the current speed (scalars or arrays)."""
        if isinstance(torque_nm, (int, float)) and isinstance(speed_rad_s, (int, float)):
            limit = self.torque_limit_nm(float(torque_nm), float(speed_rad_s))
            return max(-limit, min(limit, float(torque_nm)))
        torque = np.asarray(torque_nm, dtype=float)
        limit = self.max_torque_nm(speed_rad_s, torque)
        clipped = np.clip(torque, -limit, limit)
        return clipped if clipped.ndim else float(clipped)

    def contains(self, torque_nm: Any, speed_rad_s: Any, tolerance_nm: float = 1e-9) -> Any:
        """True where ``(torque, speed)`` lies inside the envelope."""
        torque = np.asarray(torque_nm, dtype=float)
        return np.abs(torque) <= self.max_torque_nm(speed_rad_s, torque) + tolerance_nm


@dataclass(frozen=True)
class JointActuator:
    """A motor behind an external gearbox, as the joint sees it.

    Attributes:
        motor: The motor (module) record.
        gear_ratio: External gear ratio (motor-module turns per joint turn), e.g. 23.36.
        envelope_kind: ``"line"`` for the motor's voltage line, ``"box"`` for a box of
            limits at (peak torque, no-load speed) seen at the joint.
        efficiency: Gearbox efficiency applied to torque (1 = ideal).
    """

    motor: MotorSpec
    gear_ratio: float
    envelope_kind: str = "line"
    efficiency: float = 1.0

    @property
    def envelope(self) -> TorqueSpeedEnvelope:
        """The motor's curve scaled by the gear ratio (torque x GR, speed / GR)."""
        scale = self.gear_ratio * self.efficiency
        return TorqueSpeedEnvelope(
            peak_torque_nm=self.motor.peak_torque_nm * scale,
            stall_torque_nm=self.motor.stall_torque_nm * scale,
            no_load_speed_rad_s=self.motor.no_load_speed_rad_s / self.gear_ratio,
            kind=self.envelope_kind,
        )

    @property
    def reflected_inertia_kg_m2(self) -> float:
        """Rotor inertia seen at the joint: (GR * internal GR)^2 * J_rotor (kg m^2)."""
        total_ratio = self.gear_ratio * self.motor.internal_gear_ratio
        return total_ratio**2 * self.motor.rotor_inertia_kg_m2

    def motor_current_a(self, joint_torque_nm: Any) -> Any:
        """Motor q-axis current (A) producing ``joint_torque_nm`` at the joint."""
        scale = self.gear_ratio * self.efficiency * self.motor.internal_gear_ratio
        return np.asarray(joint_torque_nm, dtype=float) / (
            scale * self.motor.torque_constant_nm_per_a
        )

    def joule_heat_j(self, time_s: Any, joint_torque_nm: Any) -> float:
        """Copper loss (J) over a torque profile: integral of R i^2 dt (trapezoidal)."""
        current = self.motor_current_a(joint_torque_nm)
        power = self.motor.phase_resistance_ohm * current**2
        return float(np.trapezoid(power, np.asarray(time_s, dtype=float)))
