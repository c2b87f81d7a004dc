"""The leg's robot description: its URDF and the frame transforms of its kinematic tree.

Pybullet-free (numpy and the leg description only): the simulated stand loads this URDF, the
bridges publish it on ``robot_description`` (std_msgs/String, latched: the ROS convention RViz
and Foxglove use) and ``qddleg viz`` sends :func:`frame_transforms` of each joint state, so a
viewer draws the leg where the joint states put it.

Kinematic tree (every joint axis along ``-y`` so that positive angles are counter-clockwise
seen with ``x`` to the right and ``z`` up, as in :mod:`qddleg_core.kinematics`; a rotation
about ``+y`` would take ``z`` to ``x``, i.e. clockwise in that view)::

    world (fixed base)
     `- rail (prismatic, +z)       -> carriage   position = hip height z (m)
         |- hip (revolute, -y)     -> thigh      zero angle: thigh along +x
         |   `- knee (revolute, -y) -> shank     zero angle: shank along the thigh
         |                                        foot sphere at the shank's distal end
         |- hip_rotor (revolute, -y)  -> hip_rotor    } reflected rotor inertia, geared 1:1
         `- knee_rotor (revolute, -y) -> knee_rotor   } to hip / knee by the stand

The world origin is at the foot centre's height when standing, so the rail position is the
hip height above the foot point exactly as in the optimiser's constraint
``p(q) + [0, z] = 0``; the ground plane lies one foot radius below. Only the foot has a
collision shape; the rail has an end stop at z = 0 so a collapsed leg rests on it instead of
passing through the ground.

Visual geometry (ignored by the physics, drawn by viewers): a vertical rail beside the leg, a
box for the carriage, a bar along each link, the foot sphere. The frame ``ground``
(:data:`GROUND_FRAME`, the wrench's frame) is world-fixed at the ground surface, one foot
radius below ``world``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from qddleg_core.kinematics import foot_position
from qddleg_core.leg import LegDescription, LinkSpec

JOINT_AXIS = "0 -1 0"
"""Every revolute axis: ``-y`` (counter-clockwise in the x-z view)."""

RAIL_LOWER_LIMIT_M = 0.0
"""The rail's end stop: the hip cannot go below the foot centre's standing height."""

MINIMUM_INERTIA_KG_M2 = 1e-7
"""Floor on principal inertias (pybullet needs positive inertia)."""

WORLD_FRAME = "world"
"""The fixed base: origin at the standing foot centre's height below the rail."""
GROUND_FRAME = "ground"
"""World-fixed, at the ground surface (one foot radius below ``world``), x forward, z up: the
frame of the ground reaction wrench."""
LINK_FRAMES = ("carriage", "thigh", "shank")
"""The moving links of the tree (rail, hip, knee children), one frame each."""
ROTOR_FRAMES = ("hip_rotor", "knee_rotor")
"""The rotor links (present when the model carries reflected inertia)."""

RAIL_VISUAL_HEIGHT_M = 1.5
"""Height of the drawn rail above the ground (visual only)."""
RAIL_VISUAL_OFFSET_Y_M = 0.06
"""The drawn rail stands this far behind the leg's plane (visual only)."""


@dataclass(frozen=True)
class StandGeometry:
    """Derived numbers of the generated model (what the URDF holds).

    Attributes:
        carriage_mass_kg: Carriage link mass (body mass minus the rotor links' masses).
        rotor_mass_kg: Mass of each rotor link (kg); 0 when rotors are left out.
        hip_rotor_inertia_kg_m2: Rotor-link inertia about the hip axis (the reflected inertia).
        knee_rotor_inertia_kg_m2: Rotor-link inertia about the knee axis (the reflected inertia).
        with_rotors: Whether the rotor links exist.
    """

    carriage_mass_kg: float
    rotor_mass_kg: float
    hip_rotor_inertia_kg_m2: float
    knee_rotor_inertia_kg_m2: float
    with_rotors: bool


def stand_geometry(leg: LegDescription, reflected_inertia: bool = True) -> StandGeometry:
    """The masses and rotor inertias the URDF of ``leg`` uses."""
    hip = leg.hip_actuator.reflected_inertia_kg_m2 if reflected_inertia else 0.0
    knee = leg.knee_actuator.reflected_inertia_kg_m2 if reflected_inertia else 0.0
    with_rotors = hip > 0.0 or knee > 0.0
    rotor_mass = min(0.01, 0.05 * leg.body_mass_kg) if with_rotors else 0.0
    return StandGeometry(
        carriage_mass_kg=leg.body_mass_kg - 2.0 * rotor_mass,
        rotor_mass_kg=rotor_mass,
        hip_rotor_inertia_kg_m2=max(hip, MINIMUM_INERTIA_KG_M2),
        knee_rotor_inertia_kg_m2=max(knee, MINIMUM_INERTIA_KG_M2),
        with_rotors=with_rotors,
    )


def _inertial(mass_kg: float, xyz: str, ixx: float, iyy: float, izz: float) -> str:
    return (
        f'    <inertial><origin xyz="{xyz}" rpy="0 0 0"/><mass value="{mass_kg:.12g}"/>'
        f'<inertia ixx="{ixx:.12g}" ixy="0" ixz="0" iyy="{iyy:.12g}" iyz="0" izz="{izz:.12g}"/>'
        "</inertial>\n"
    )


def _box_visual(xyz: tuple[float, float, float], size: tuple[float, float, float],
                material: str) -> str:
    centre = " ".join(f"{v:.12g}" for v in xyz)
    extent = " ".join(f"{v:.12g}" for v in size)
    return (f'    <visual><origin xyz="{centre}" rpy="0 0 0"/><geometry><box size="{extent}"/>'
            f'</geometry><material name="{material}"/></visual>\n')


def _link_inertial(link: LinkSpec) -> str:
    """A planar link: mass at its COM on the x axis, inertia about y as given (floored)."""
    iyy = max(link.inertia_kg_m2, MINIMUM_INERTIA_KG_M2)
    ixx = MINIMUM_INERTIA_KG_M2 * 10.0
    mass = max(link.mass_kg, 1e-6)
    return _inertial(mass, f"{link.com_fraction * link.length_m:.12g} 0 0", ixx, iyy, iyy)


def leg_urdf(leg: LegDescription, reflected_inertia: bool = True) -> str:
    """The URDF text of the stand (see the module docstring for the tree and conventions).

    Args:
        leg: The leg description.
        reflected_inertia: Add the rotor links carrying each joint's reflected inertia
            ``GR^2 J`` (geared 1:1 to their joint by the stand's gear constraints).
    """
    geometry = stand_geometry(leg, reflected_inertia)
    hip, knee = leg.hip_limits, leg.knee_limits
    big = 1e6
    parts = [
        '<?xml version="1.0"?>\n<robot name="qddleg_stand">\n',
        '  <material name="rail"><color rgba="0.55 0.55 0.6 1"/></material>\n'
        '  <material name="body"><color rgba="0.2 0.35 0.7 1"/></material>\n'
        '  <material name="link"><color rgba="0.95 0.6 0.1 1"/></material>\n'
        '  <material name="foot"><color rgba="0.15 0.15 0.15 1"/></material>\n',
        '  <link name="world">\n'
        + _inertial(0.0, "0 0 0", 0.0, 0.0, 0.0)
        + _box_visual(
            (0.0, RAIL_VISUAL_OFFSET_Y_M, RAIL_VISUAL_HEIGHT_M / 2.0 - leg.foot_radius_m),
            (0.02, 0.02, RAIL_VISUAL_HEIGHT_M), "rail")
        + "  </link>\n",
        '  <link name="carriage">\n'
        + _inertial(geometry.carriage_mass_kg, "0 0 0", 1e-4, 1e-4, 1e-4)
        + _box_visual((0.0, RAIL_VISUAL_OFFSET_Y_M / 2.0, 0.0),
                      (0.08, RAIL_VISUAL_OFFSET_Y_M, 0.06), "body")
        + "  </link>\n",
        '  <joint name="rail" type="prismatic"><parent link="world"/><child link="carriage"/>'
        '<origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>'
        f'<limit lower="{RAIL_LOWER_LIMIT_M}" upper="{big}" effort="0" velocity="{big}"/>'
        "</joint>\n",
        '  <link name="thigh">\n' + _link_inertial(leg.thigh)
        + _box_visual((leg.thigh.length_m / 2.0, 0.0, 0.0), (leg.thigh.length_m, 0.025, 0.025),
                      "link")
        + "  </link>\n",
        '  <joint name="hip" type="revolute"><parent link="carriage"/><child link="thigh"/>'
        f'<origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="{JOINT_AXIS}"/>'
        f'<limit lower="{hip.position_min_rad}" upper="{hip.position_max_rad}" effort="0" '
        f'velocity="{big}"/></joint>\n',
        '  <link name="shank">\n'
        + _link_inertial(leg.shank)
        + _box_visual((leg.shank.length_m / 2.0, 0.0, 0.0), (leg.shank.length_m, 0.018, 0.018),
                      "link")
        + f'    <collision><origin xyz="{leg.shank.length_m:.12g} 0 0" rpy="0 0 0"/>'
        f'<geometry><sphere radius="{leg.foot_radius_m:.12g}"/></geometry></collision>\n'
        + f'    <visual><origin xyz="{leg.shank.length_m:.12g} 0 0" rpy="0 0 0"/>'
        f'<geometry><sphere radius="{leg.foot_radius_m:.12g}"/></geometry>'
        '<material name="foot"/></visual>\n'
        + "  </link>\n",
        '  <joint name="knee" type="revolute"><parent link="thigh"/><child link="shank"/>'
        f'<origin xyz="{leg.thigh.length_m:.12g} 0 0" rpy="0 0 0"/><axis xyz="{JOINT_AXIS}"/>'
        f'<limit lower="{knee.position_min_rad}" upper="{knee.position_max_rad}" effort="0" '
        f'velocity="{big}"/></joint>\n',
    ]
    if geometry.with_rotors:
        for name, inertia in (
            ("hip_rotor", geometry.hip_rotor_inertia_kg_m2),
            ("knee_rotor", geometry.knee_rotor_inertia_kg_m2),
        ):
            parts.append(
                f'  <link name="{name}">\n'
                + _inertial(geometry.rotor_mass_kg, "0 0 0", inertia, inertia, inertia)
                + "  </link>\n"
                + f'  <joint name="{name}" type="continuous"><parent link="carriage"/>'
                f'<child link="{name}"/><origin xyz="0 0 0" rpy="0 0 0"/>'
                f'<axis xyz="{JOINT_AXIS}"/></joint>\n'
            )
    parts.append("</robot>\n")
    return "".join(parts)


@dataclass(frozen=True)
class FrameTransform:
    """The pose of a child frame in its parent frame (a URDF joint's transform).

    Attributes:
        parent: Parent frame name.
        child: Child frame name.
        translation_m: Child origin in the parent frame (x, y, z; m).
        rotation_xyzw: Child orientation in the parent frame, a unit quaternion (x, y, z, w).
    """

    parent: str
    child: str
    translation_m: tuple[float, float, float]
    rotation_xyzw: tuple[float, float, float, float]


def _about_joint_axis(angle_rad: float) -> tuple[float, float, float, float]:
    """The quaternion of a rotation by ``angle_rad`` about :data:`JOINT_AXIS` (``-y``):
    counter-clockwise in the x-z view, as :mod:`qddleg_core.kinematics` counts angles."""
    half = 0.5 * angle_rad
    return (0.0, -math.sin(half), 0.0, math.cos(half))


IDENTITY = (0.0, 0.0, 0.0, 1.0)


def static_transforms(leg: LegDescription) -> list[FrameTransform]:
    """The world-fixed frames: ``ground`` one foot radius below ``world``."""
    return [FrameTransform(WORLD_FRAME, GROUND_FRAME, (0.0, 0.0, -leg.foot_radius_m), IDENTITY)]


def frame_transforms(
    leg: LegDescription, rail_m: float, q_hip_rad: float, q_knee_rad: float,
    rotors: bool = True,
) -> list[FrameTransform]:
    """The transforms of the URDF's moving joints at the joint positions given.

    ``world -> carriage`` (the rail: the hip height), ``carriage -> thigh`` (the hip angle),
    ``thigh -> shank`` (the knee, one thigh length along the thigh) and, with ``rotors``,
    ``carriage -> hip_rotor`` / ``carriage -> knee_rotor`` turning with their joints. Composed
    they put the foot (the shank's point one shank length along its x axis) at
    ``[0, rail] + p(q)`` of :func:`qddleg_core.kinematics.foot_position`.

    Raises:
        ValueError: a position that is not finite.
    """
    for name, value in (("rail", rail_m), ("hip", q_hip_rad), ("knee", q_knee_rad)):
        if not math.isfinite(value):
            raise ValueError(f"joint {name} position {value!r} is not finite")
    transforms = [
        FrameTransform(WORLD_FRAME, "carriage", (0.0, 0.0, float(rail_m)), IDENTITY),
        FrameTransform("carriage", "thigh", (0.0, 0.0, 0.0), _about_joint_axis(q_hip_rad)),
        FrameTransform("thigh", "shank", (leg.thigh.length_m, 0.0, 0.0),
                       _about_joint_axis(q_knee_rad)),
    ]
    if rotors:
        transforms += [
            FrameTransform("carriage", "hip_rotor", (0.0, 0.0, 0.0),
                           _about_joint_axis(q_hip_rad)),
            FrameTransform("carriage", "knee_rotor", (0.0, 0.0, 0.0),
                           _about_joint_axis(q_knee_rad)),
        ]
    return transforms


def foot_contact_point_m(
    leg: LegDescription, q_hip_rad: float, q_knee_rad: float
) -> tuple[float, float]:
    """The foot's point on the ground surface below its centre, in frame ``ground`` (x, z):
    ``x`` from :func:`qddleg_core.kinematics.foot_position`, ``z = 0``."""
    x_m, _ = foot_position(q_hip_rad, q_knee_rad, leg.thigh.length_m, leg.shank.length_m)
    return float(x_m), 0.0
