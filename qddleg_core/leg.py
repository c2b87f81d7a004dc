"""The one leg description shared by the optimiser, the studies, the simulation and the bridges.

Loaded from ``config/leg.yaml`` (realistic stand) or ``config/leg_knee_extensor.yaml``
(a stand built to the knee-extensor assumptions: light links, a box of actuator limits).
Motor presets live in ``config/motors.yaml``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from qddleg_core import GRAVITY_M_S2
from qddleg_core.actuator import JointActuator, MotorSpec
from qddleg_core.errors import ConfigError
from qddleg_core.kinematics import foot_jacobian
from qddleg_core.validation import (
    require_finite,
    require_keys,
    require_non_negative,
    require_ordered,
    require_positive,
)

FloatArray = NDArray[np.float64]

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
"""The source tree's config directory (installed copies live in share/qddleg_ros/config)."""


def config_path(name: str) -> Path:
    """Path of a config file by name, from the source tree or the ROS share directory."""
    local = CONFIG_DIR / name
    if local.exists():
        return local
    try:  # installed with ament: share/qddleg_ros/config
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("qddleg_ros")) / "config" / name
    except Exception:  # noqa: BLE001 - fall back to the source path for the error message
        return local


@dataclass(frozen=True)
class LinkSpec:
    """A rigid link of the planar leg.

    Attributes:
        length_m: Joint-to-joint length (m).
        mass_kg: Mass (kg).
        com_fraction: Centre of mass position along the link from its proximal joint (0..1).
        inertia_kg_m2: Inertia about the centre of mass, about the joint axis (kg m^2).
    """

    length_m: float
    mass_kg: float
    com_fraction: float = 0.5
    inertia_kg_m2: float = 0.0


@dataclass(frozen=True)
class JointLimits:
    """Position and speed limits of an actuated joint (rad, rad/s)."""

    position_min_rad: float
    position_max_rad: float
    velocity_max_rad_s: float


@dataclass(frozen=True)
class LegDescription:
    """Everything physical about the leg on its rail.

    Attributes:
        name: Description name.
        body_mass_kg: Carriage mass on the rail: body, motors, hip (kg).
        thigh: Thigh link.
        shank: Shank link (the foot sits at its distal end).
        foot_radius_m: Radius of the spherical foot used for contact (m).
        foot_offset_x_m: Horizontal foot offset from the hip in the standing pose (m).
        hip_limits: Hip joint limits.
        knee_limits: Knee joint limits.
        hip_actuator: Hip motor and gear.
        knee_actuator: Knee motor and gear.
        stand_height_m: Hip height above the ground when standing (m).
        landing_height_m: Hip height the controller retracts to for landing (m).
    """

    name: str
    body_mass_kg: float
    thigh: LinkSpec
    shank: LinkSpec
    foot_radius_m: float
    foot_offset_x_m: float
    hip_limits: JointLimits
    knee_limits: JointLimits
    hip_actuator: JointActuator
    knee_actuator: JointActuator
    stand_height_m: float
    landing_height_m: float

    @property
    def total_mass_kg(self) -> float:
        """Body plus links: the thesis's lumped mass M (kg)."""
        return self.body_mass_kg + self.thigh.mass_kg + self.shank.mass_kg

    def actuator(self, joint: str) -> JointActuator:
        """The actuator of ``"hip"`` or ``"knee"``."""
        if joint == "hip":
            return self.hip_actuator
        if joint == "knee":
            return self.knee_actuator
        raise KeyError(joint)

    def limits(self, joint: str) -> JointLimits:
        """The limits of ``"hip"`` or ``"knee"``."""
        if joint == "hip":
            return self.hip_limits
        if joint == "knee":
            return self.knee_limits
        raise KeyError(joint)

    def standing_torque_nm(self, q_hip_rad: float, q_knee_rad: float) -> FloatArray:
        """Joint torques (hip, knee) that hold the leg still at ``q`` with the foot on the
        ground and no lateral ground force.

        Static equilibrium of the links with the carriage on its rail: the ground carries the
        whole weight, ``F_grf = [0, M g]`` with ``M`` :attr:`total_mass_kg` (the rail takes no
        vertical force), and the links' own weight adds ``dV/dq`` (``V`` their potential
        energy)::

            tau = dV/dq - J(q)^T [0, M g]

        Without the ``dV/dq`` term (the massless-leg torque) the joint PD errors make up the
        links' weight and push the foot sideways.
        """
        g = GRAVITY_M_S2
        l1 = self.thigh.length_m
        c1 = self.thigh.com_fraction * l1
        c2 = self.shank.com_fraction * self.shank.length_m
        m1, m2 = self.thigh.mass_kg, self.shank.mass_kg
        cos1, cos12 = math.cos(q_hip_rad), math.cos(q_hip_rad + q_knee_rad)
        potential_gradient = np.array(
            [g * (m1 * c1 * cos1 + m2 * (l1 * cos1 + c2 * cos12)), g * m2 * c2 * cos12]
        )
        jacobian = foot_jacobian(q_hip_rad, q_knee_rad, l1, self.shank.length_m)
        result: FloatArray = potential_gradient - jacobian.T @ np.array(
            [0.0, self.total_mass_kg * g]
        )
        return result


def resolve_leg_path(value: str) -> Path:
    """A leg description path: '' -> config/leg.yaml; a bare name -> config/<name>."""
    if not value:
        return config_path("leg.yaml")
    path = Path(value)
    return path if path.exists() or path.is_absolute() else config_path(value)


def load_motor_presets(path: Path | None = None) -> dict[str, MotorSpec]:
    """Load every motor preset from ``config/motors.yaml`` (or ``path``)."""
    path = path or config_path("motors.yaml")
    data = _read_yaml(path)
    motors = require_keys("motors.yaml", data, ("motors",))["motors"]
    if not isinstance(motors, Mapping) or not motors:
        raise ConfigError("motors", "expected a non-empty mapping of presets")
    return {str(name): MotorSpec.from_mapping(str(name), spec) for name, spec in motors.items()}


def _read_yaml(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as stream:
            return yaml.safe_load(stream)
    except OSError as error:
        raise ConfigError(str(path), f"cannot read: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise ConfigError(str(path), f"invalid YAML: {error}") from None


def _link(field: str, data: Any) -> LinkSpec:
    require_keys(field, data, ("length_m", "mass_kg"))
    com = require_finite(f"{field}.com_fraction", data.get("com_fraction", 0.5))
    if not 0.0 <= com <= 1.0:
        raise ConfigError(f"{field}.com_fraction", f"must be within [0, 1], got {com}")
    return LinkSpec(
        length_m=require_positive(f"{field}.length_m", data["length_m"]),
        mass_kg=require_non_negative(f"{field}.mass_kg", data["mass_kg"]),
        com_fraction=com,
        inertia_kg_m2=require_non_negative(
            f"{field}.inertia_kg_m2", data.get("inertia_kg_m2", 0.0)
        ),
    )


def _limits(field: str, data: Any) -> JointLimits:
    require_keys(field, data, ("position_min_rad", "position_max_rad", "velocity_max_rad_s"))
    low = require_finite(f"{field}.position_min_rad", data["position_min_rad"])
    high = require_finite(f"{field}.position_max_rad", data["position_max_rad"])
    require_ordered(f"{field}.position", low, high)
    return JointLimits(
        low, high, require_positive(f"{field}.velocity_max_rad_s", data["velocity_max_rad_s"])
    )


def _actuator(field: str, data: Any, motors: Mapping[str, MotorSpec]) -> JointActuator:
    require_keys(field, data, ("motor", "gear_ratio"))
    name = str(data["motor"])
    if name not in motors:
        raise ConfigError(f"{field}.motor", f"unknown preset {name!r}; known: {sorted(motors)}")
    kind = str(data.get("envelope", "line"))
    if kind not in ("line", "box"):
        raise ConfigError(f"{field}.envelope", f"must be 'line' or 'box', got {kind!r}")
    efficiency = require_positive(f"{field}.efficiency", data.get("efficiency", 1.0))
    if efficiency > 1.0:
        raise ConfigError(f"{field}.efficiency", f"must be <= 1, got {efficiency}")
    return JointActuator(
        motor=motors[name],
        gear_ratio=require_positive(f"{field}.gear_ratio", data["gear_ratio"]),
        envelope_kind=kind,
        efficiency=efficiency,
    )


def leg_from_mapping(
    data: Any, motors: Mapping[str, MotorSpec], name: str = "leg"
) -> LegDescription:
    """Build and validate a :class:`LegDescription` from the ``leg:`` mapping of a YAML file."""
    keys = ("body_mass_kg", "thigh", "shank", "hip", "knee", "stand_height_m")
    require_keys("leg", data, keys)
    thigh = _link("leg.thigh", data["thigh"])
    shank = _link("leg.shank", data["shank"])
    for joint in ("hip", "knee"):
        require_keys(f"leg.{joint}", data[joint], ("limits", "actuator"))
    stand = require_positive("leg.stand_height_m", data["stand_height_m"])
    reach = thigh.length_m + shank.length_m
    if stand >= reach:
        raise ConfigError("leg.stand_height_m", f"must be below the leg's reach {reach} m")
    landing = require_positive("leg.landing_height_m", data.get("landing_height_m", stand))
    if landing >= reach:
        raise ConfigError("leg.landing_height_m", f"must be below the leg's reach {reach} m")
    return LegDescription(
        name=str(data.get("name", name)),
        body_mass_kg=require_positive("leg.body_mass_kg", data["body_mass_kg"]),
        thigh=thigh,
        shank=shank,
        foot_radius_m=require_positive("leg.foot_radius_m", data.get("foot_radius_m", 0.01)),
        foot_offset_x_m=require_finite("leg.foot_offset_x_m", data.get("foot_offset_x_m", 0.0)),
        hip_limits=_limits("leg.hip.limits", data["hip"]["limits"]),
        knee_limits=_limits("leg.knee.limits", data["knee"]["limits"]),
        hip_actuator=_actuator("leg.hip.actuator", data["hip"]["actuator"], motors),
        knee_actuator=_actuator("leg.knee.actuator", data["knee"]["actuator"], motors),
        stand_height_m=stand,
        landing_height_m=landing,
    )


def load_leg_description(
    path: Path | str | None = None, motors_path: Path | None = None
) -> LegDescription:
    """Load the leg description YAML (default ``config/leg.yaml``) and its motor presets."""
    path = Path(path) if path else config_path("leg.yaml")
    data = _read_yaml(path)
    leg = require_keys(str(path), data, ("leg",))["leg"]
    motors_file = motors_path or (path.parent / "motors.yaml")
    return leg_from_mapping(leg, load_motor_presets(motors_file), name=path.stem)
