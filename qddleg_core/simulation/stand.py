"""The test stand of thesis Figure 2.1 (c) in pybullet: the leg on a vertical rail, torque-driven.

:class:`SimulatedStand` is ROS-free. Each physics step (4 kHz by default, the thesis's control
rate) it reads the hip and knee states, asks its setpoint source (the bridge's trajectory
scheduler, or one fixed :class:`~qddleg_core.backend.ActuatorSetpoint`) for the setpoint at the
step's time, evaluates it with :class:`~qddleg_core.backend.DriveLaw` -- the drive law
``tau = tau_ff + kp (q_des - q) + kd (qd_des - qd)`` clipped to each joint's torque-speed
envelope at the current speed, the same law every backend applies -- and sends the torque with
``TORQUE_CONTROL`` (which lasts one step in pybullet).

pybullet facts this module works around (measured on this machine):

* every revolute/prismatic joint starts with a velocity motor: switched off (force 0);
* every link starts with linear/angular damping 0.04: set to 0;
* ``appliedJointMotorTorque`` reads 0 under torque control: the stand reports what it applied;
* URDF inertia tensors are ignored unless ``URDF_USE_INERTIA_FROM_FILE`` is passed;
* every multibody clamps each generalised velocity to +-100 (rad/s or m/s) after the
  unconstrained update, *before* the constraints act: raised to :data:`MAX_JOINT_SPEED` (on the
  knee-extensor stand that clamp turned a pinned hip into a perpetual lift of the carriage);
* with split impulse on (its default) a joint-limit overshoot deeper than 0.04 rad is never
  pushed back (the multibody solver drops the split position term): split impulse is off
  (it changes nothing else here: multibody contacts never split);
* ``getLinkState(s)`` without ``computeForwardKinematics`` returns the link poses of *before*
  the last step's position update (velocities are current).

Reflected rotor inertia: pybullet has no armature term. Each actuated joint gets a rotor link
on the carriage, spinning about the joint's axis with inertia ``GR^2 J_rotor`` (the reflected
inertia), tied to the joint by a ``JOINT_GEAR`` constraint of ratio 1 (rotor rate = joint rate).
Its kinetic energy is ``1/2 GR^2 J qd^2``: a pure diagonal armature term on that joint, solved
by the same constraint solver as the contacts (so it acts in stance as well as in flight).
Ratio 1 with the reflected inertia (instead of ratio GR with the bare rotor inertia) gives the
same dynamics with a better-conditioned constraint.

Ground force: the sum over the foot's contact points with normal force > 0 of the normal
force along the contact normal plus both friction terms -- the force the ground applies to the
foot, as an F/T sensor under the foot measures it -- in the world-fixed ``ground`` frame
(x forward, z up). The torque is taken about the ground frame's origin: the point on the ground
surface directly below the rail (x = y = 0).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from qddleg_core import GRAVITY_M_S2
from qddleg_core.backend import ActuatorSetpoint, DriveLaw, FloatArray, SetpointSource
from qddleg_core.errors import ConfigError
from qddleg_core.kinematics import inverse_kinematics
from qddleg_core.leg import LegDescription
from qddleg_core.records import LegState, WrenchSample
from qddleg_core.robot_description import leg_urdf, stand_geometry

MAX_JOINT_SPEED = 1.0e5
"""Clamp on every generalised velocity of the stand (rad/s, m/s): pybullet's 100 made energy.

A btMultiBody clamps each coordinate of its velocity to +-100 after the unconstrained update
and before the constraints (joint limits, rotor gears, contact) are solved. On the knee-extensor
stand (15 g links, no rotor inertia) one 0.25 ms step of 9.7 N m at the knee gives the knee
-134 rad/s while the hip sits on its 0 rad stop; the clamp cuts it to -100 along the knee
coordinate alone, and the hip stop's impulse applied to that inconsistent velocity leaves the
knee at rest and the carriage 0.042 m/s faster every step (167 m/s^2 with no ground force).
1e5 is 500x the largest joint speed of the limit tests at 4 kHz (about 200 rad/s, a free step
of the light knee-extensor links) and still 18x that step at the slowest physics rate (100 Hz);
it only keeps a diverging simulation finite.
"""


JointTorqueLaw = Callable[[tuple[float, float], tuple[float, float]], tuple[float, float]]
"""``(positions, velocities) -> torques`` of (hip, knee): what an external actuator applies."""


def _flush_c_streams() -> None:
    """Flush the C library's stdio buffers (pybullet prints with printf)."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def _quiet_output() -> Iterator[None]:
    """Silence C-level stdout and stderr (pybullet's build banner goes to stderr)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = (os.dup(1), os.dup(2))
    except (OSError, ValueError):  # no real file descriptors (e.g. captured): nothing to hide
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        _flush_c_streams()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        os.close(saved[0])
        os.close(saved[1])
        os.close(devnull)


def import_pybullet():  # noqa: ANN201 - module object
    """Import pybullet without letting its build-time banner reach the terminal."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    with _quiet_output():
        import pybullet

    return pybullet


@dataclass(frozen=True)
class ContactParameters:
    """Foot-ground contact.

    Attributes:
        lateral_friction: Coulomb friction coefficient (foot and ground each get it).
        restitution: Coefficient of restitution (0 = plastic impact).
        contact_stiffness_n_per_m: Contact stiffness; 0 keeps pybullet's rigid (LCP) contact.
        contact_damping_n_s_per_m: Contact damping; used with a stiffness > 0.
    """

    lateral_friction: float = 1.0
    restitution: float = 0.0
    contact_stiffness_n_per_m: float = 0.0
    contact_damping_n_s_per_m: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "lateral_friction",
            "restitution",
            "contact_stiffness_n_per_m",
            "contact_damping_n_s_per_m",
        ):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ConfigError(f"contact.{name}", f"must be finite and >= 0, got {value}")
        if self.restitution > 1.0:
            raise ConfigError("contact.restitution", f"must be <= 1, got {self.restitution}")


@dataclass(frozen=True)
class StandConfig:
    """Simulation settings of the stand.

    Attributes:
        physics_rate_hz: Physics (and torque-law) rate (Hz); the thesis controls at 4 kHz.
        contact: Foot-ground contact parameters.
        reflected_inertia: Model each actuator's reflected rotor inertia ``GR^2 J``.
        clip_to_envelope: Clip torques to the actuator envelopes (off only for tests).
        gravity_m_s2: Gravitational acceleration (m/s^2), acting along -z.
        gui: Open pybullet's GUI (needs a display) instead of DIRECT.
        solver_iterations: Constraint-solver (Gauss-Seidel) iterations per step, pybullet's
            default 50. The rotor gear constraints converge against the foot contact by about
            0.87 per iteration; 30 keeps a push-off's energy within 0.052 % of the motors' work
            on the realistic leg (10: 0.575 %; converged 0.018 %) at 0.72-0.85x the speed of 10
            (docs/simulation.md).
    """

    physics_rate_hz: float = 4000.0
    contact: ContactParameters = ContactParameters()
    reflected_inertia: bool = True
    clip_to_envelope: bool = True
    gravity_m_s2: float = GRAVITY_M_S2
    gui: bool = False
    solver_iterations: int = 30

    def __post_init__(self) -> None:
        if not 1 <= self.solver_iterations <= 1000:
            raise ConfigError(
                "solver_iterations", f"must be in [1, 1000], got {self.solver_iterations}"
            )
        if not math.isfinite(self.physics_rate_hz) or not 100.0 <= self.physics_rate_hz <= 1e5:
            raise ConfigError(
                "physics_rate_hz", f"must be in [100, 1e5], got {self.physics_rate_hz}"
            )


class SimulatedStand:
    """The leg on its rail in a private pybullet DIRECT (or GUI) client.

    Args:
        leg: The leg description (geometry, masses, actuators, stand pose).
        config: Simulation settings.
    """

    def __init__(self, leg: LegDescription, config: StandConfig | None = None) -> None:
        self.leg = leg
        self.config = config or StandConfig()
        self.dt_s = 1.0 / self.config.physics_rate_hz
        self.geometry = stand_geometry(leg, self.config.reflected_inertia)
        p = import_pybullet()
        self._p = p
        with _quiet_output():
            self.client = p.connect(p.GUI if self.config.gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet could not connect")
        cid = self.client
        p.setTimeStep(self.dt_s, physicsClientId=cid)
        p.setPhysicsEngineParameter(
            numSolverIterations=self.config.solver_iterations,
            useSplitImpulse=0,
            physicsClientId=cid,
        )
        p.setGravity(0.0, 0.0, -self.config.gravity_m_s2, physicsClientId=cid)
        with tempfile.NamedTemporaryFile("w", suffix=".urdf", delete=False) as stream:
            stream.write(leg_urdf(leg, self.config.reflected_inertia))
            urdf_path = stream.name
        try:
            self.body = p.loadURDF(
                urdf_path,
                useFixedBase=True,
                flags=p.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=cid,
            )
        finally:
            os.unlink(urdf_path)
        self.joint_index = {
            p.getJointInfo(self.body, i, physicsClientId=cid)[1].decode(): i
            for i in range(p.getNumJoints(self.body, physicsClientId=cid))
        }
        self.rail = self.joint_index["rail"]
        self.hip = self.joint_index["hip"]
        self.knee = self.joint_index["knee"]
        self.thigh_link, self.shank_link = self.hip, self.knee
        self._actuated = [self.hip, self.knee]
        self._state_joints = [self.rail, self.hip, self.knee]
        self._energy_links = sorted(self.joint_index.values())
        self._energy_inertia = []
        for link in self._energy_links:
            info = p.getDynamicsInfo(self.body, link, physicsClientId=cid)
            self._energy_inertia.append((float(info[0]), tuple(float(v) for v in info[2])))
        for index in self.joint_index.values():
            p.setJointMotorControl2(
                self.body, index, p.VELOCITY_CONTROL, force=0.0, physicsClientId=cid
            )
        for link in range(-1, p.getNumJoints(self.body, physicsClientId=cid)):
            p.changeDynamics(
                self.body, link, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid
            )
        p.changeDynamics(self.body, -1, maxJointVelocity=MAX_JOINT_SPEED, physicsClientId=cid)
        if self.geometry.with_rotors:
            for joint, rotor in (("hip", "hip_rotor"), ("knee", "knee_rotor")):
                constraint = p.createConstraint(
                    self.body,
                    self.joint_index[joint],
                    self.body,
                    self.joint_index[rotor],
                    p.JOINT_GEAR,
                    [0, 1, 0],
                    [0, 0, 0],
                    [0, 0, 0],
                    physicsClientId=cid,
                )
                # gearRatio -1 in pybullet's convention makes the rotor turn with the joint.
                p.changeConstraint(constraint, gearRatio=-1.0, maxForce=1e3, physicsClientId=cid)
        self.ground_z_m = -leg.foot_radius_m
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        self.ground = p.createMultiBody(
            0.0, plane, basePosition=[0.0, 0.0, self.ground_z_m], physicsClientId=cid
        )
        contact = self.config.contact
        for body, link in ((self.ground, -1), (self.body, self.shank_link)):
            kwargs: dict[str, float] = {
                "lateralFriction": contact.lateral_friction,
                "restitution": contact.restitution,
            }
            if contact.contact_stiffness_n_per_m > 0.0 and body == self.body:
                # on the foot only: pybullet puts the two bodies' stiffnesses in series
                kwargs["contactStiffness"] = contact.contact_stiffness_n_per_m
                kwargs["contactDamping"] = contact.contact_damping_n_s_per_m
            p.changeDynamics(body, link, physicsClientId=cid, **kwargs)
        self.drive = DriveLaw(
            (leg.hip_actuator.envelope, leg.knee_actuator.envelope),
            clip_to_envelope=self.config.clip_to_envelope,
        )
        self._setpoint = ActuatorSetpoint.zero_torque()
        self.applied_torque_nm = np.zeros(2)
        self.requested_torque_nm = np.zeros(2)
        self.step_count = 0
        self.time_s = 0.0
        self.reset()

    # --- setup ------------------------------------------------------------------------------

    def start_pose(self) -> tuple[float, float, float]:
        """``(z, q_hip, q_knee)`` standing at ``leg.stand_height_m``, foot on the ground."""
        z = self.leg.stand_height_m
        q_hip, q_knee = inverse_kinematics(
            self.leg.foot_offset_x_m, -z, self.leg.thigh.length_m, self.leg.shank.length_m
        )
        return z, q_hip, q_knee

    def reset(
        self,
        position: tuple[float, float, float] | None = None,
        velocity: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> None:
        """Put the leg in ``position`` (default :meth:`start_pose`) with ``velocity``.

        Simulated time keeps running (it never goes backwards); the setpoint becomes zero torque.
        """
        p, cid = self._p, self.client
        pose = position if position is not None else self.start_pose()
        for index, value, rate in zip(self._state_joints, pose, velocity):
            p.resetJointState(self.body, index, float(value), float(rate), physicsClientId=cid)
        if self.geometry.with_rotors:
            for joint, rotor in (("hip", "hip_rotor"), ("knee", "knee_rotor")):
                position_rad, rate_rad_s = p.getJointState(
                    self.body, self.joint_index[joint], physicsClientId=cid
                )[:2]
                p.resetJointState(
                    self.body,
                    self.joint_index[rotor],
                    position_rad,
                    rate_rad_s,
                    physicsClientId=cid,
                )
        self.set_setpoint(ActuatorSetpoint.zero_torque())
        self.applied_torque_nm = np.zeros(2)
        self.requested_torque_nm = np.zeros(2)

    def set_setpoint(self, setpoint: ActuatorSetpoint) -> None:
        """Use ``setpoint`` (a constant source) from the next physics step on."""
        self._setpoint = setpoint

    @property
    def clipped_steps(self) -> int:
        """Physics steps in which the envelope cut the requested torque."""
        return self.drive.clipped_evaluations

    # --- stepping ---------------------------------------------------------------------------

    def step(self, steps: int = 1, source: SetpointSource | None = None) -> None:
        """Advance ``steps`` physics steps; before each, ask ``source`` (default: the setpoint
        of :meth:`set_setpoint`) for the setpoint at the step's start time and apply it
        through the drive law (:class:`~qddleg_core.backend.DriveLaw`)."""
        p, cid, body = self._p, self.client, self.body
        source = source if source is not None else self._setpoint
        drive = self.drive
        actuated = self._actuated
        torque_mode = p.TORQUE_CONTROL
        requested: tuple[float, float] = (0.0, 0.0)
        applied: tuple[float, float] = (0.0, 0.0)
        for _ in range(steps):
            states = p.getJointStates(body, actuated, physicsClientId=cid)
            setpoint = source.setpoint_at(self.step_count * self.dt_s)
            requested, applied = drive.torques_nm(
                setpoint, (states[0][0], states[1][0]), (states[0][1], states[1][1])
            )
            p.setJointMotorControlArray(
                body, actuated, torque_mode, forces=applied, physicsClientId=cid
            )
            p.stepSimulation(physicsClientId=cid)
            self.step_count += 1
        if steps > 0:
            self.applied_torque_nm = np.array(applied)
            self.requested_torque_nm = np.array(requested)
        self.time_s = self.step_count * self.dt_s

    def step_torques(self, steps: int, joint_torques_nm: JointTorqueLaw) -> None:
        """Advance ``steps`` physics steps applying ``joint_torques_nm(positions, velocities)``
        (hip, knee; N m) evaluated at each step's start state, with no drive law or envelope
        of the stand's own: the caller is the actuator (hardware-in-the-loop drives,
        :mod:`qddleg_core.simulation.hil`)."""
        p, cid, body = self._p, self.client, self.body
        actuated = self._actuated
        torque_mode = p.TORQUE_CONTROL
        applied: tuple[float, float] = (0.0, 0.0)
        for _ in range(steps):
            states = p.getJointStates(body, actuated, physicsClientId=cid)
            applied = joint_torques_nm(
                (states[0][0], states[1][0]), (states[0][1], states[1][1])
            )
            p.setJointMotorControlArray(
                body, actuated, torque_mode, forces=applied, physicsClientId=cid
            )
            p.stepSimulation(physicsClientId=cid)
            self.step_count += 1
        if steps > 0:
            self.applied_torque_nm = np.array(applied)
            self.requested_torque_nm = np.array(applied)
        self.time_s = self.step_count * self.dt_s

    # --- measurements -----------------------------------------------------------------------

    def joint_positions_velocities(self) -> tuple[FloatArray, FloatArray]:
        """``([z, q_hip, q_knee], [z_dot, qd_hip, qd_knee])`` now."""
        states = self._p.getJointStates(self.body, self._state_joints, physicsClientId=self.client)
        return (
            np.array([s[0] for s in states], dtype=float),
            np.array([s[1] for s in states], dtype=float),
        )

    def state(self) -> LegState:
        """The joint state, effort = the torques applied in the last step (rail 0)."""
        position, velocity = self.joint_positions_velocities()
        effort = np.array([0.0, self.applied_torque_nm[0], self.applied_torque_nm[1]])
        return LegState(self.time_s, position, velocity, effort)

    def ground_force(self) -> tuple[FloatArray, FloatArray]:
        """Force (N) the ground applies to the foot; its torque (N m) about the ground origin."""
        points = self._p.getContactPoints(
            bodyA=self.body, bodyB=self.ground, linkIndexA=self.shank_link,
            physicsClientId=self.client,
        )
        fx = fy = fz = tx = ty = tz = 0.0
        oz = self.ground_z_m
        for point in points:
            normal_force = point[9]
            if normal_force <= 0.0:
                continue  # collision-margin points carry no force
            n, d1, d2 = point[7], point[11], point[13]
            f1, f2 = point[10], point[12]
            px, py, pz = point[6][0], point[6][1], point[6][2] - oz
            gx = normal_force * n[0] + f1 * d1[0] + f2 * d2[0]
            gy = normal_force * n[1] + f1 * d1[1] + f2 * d2[1]
            gz = normal_force * n[2] + f1 * d1[2] + f2 * d2[2]
            fx, fy, fz = fx + gx, fy + gy, fz + gz
            tx += py * gz - pz * gy
            ty += pz * gx - px * gz
            tz += px * gy - py * gx
        return np.array([fx, fy, fz]), np.array([tx, ty, tz])

    def mechanical_energy_j(self) -> float:
        """Kinetic plus gravitational potential energy (J) of everything that moves.

        Summed over the simulated links (carriage, thigh, shank and the rotor links) from
        pybullet's own masses, inertias and link velocities: ``1/2 m v.v + 1/2 w.I w + m g z``
        (COM velocity ``v``, angular velocity ``w`` in the link's inertial frame, potential
        zero at the world origin, the standing foot centre's height). The energy balance
        ``E(t) - E(0) = sum(tau qd dt)`` without contact or joint-limit losses is what the
        stand's tests check.
        """
        p, cid = self._p, self.client
        # computeForwardKinematics: the cached link poses are those before the last step's
        # position update (one step stale); the velocities are current either way.
        states = p.getLinkStates(
            self.body,
            self._energy_links,
            computeLinkVelocity=1,
            computeForwardKinematics=1,
            physicsClientId=cid,
        )
        g = self.config.gravity_m_s2
        energy = 0.0
        for state, (mass, inertia) in zip(states, self._energy_inertia):
            v, w = state[6], state[7]
            rotation = p.getMatrixFromQuaternion(state[1])
            local = [
                rotation[0] * w[0] + rotation[3] * w[1] + rotation[6] * w[2],
                rotation[1] * w[0] + rotation[4] * w[1] + rotation[7] * w[2],
                rotation[2] * w[0] + rotation[5] * w[1] + rotation[8] * w[2],
            ]
            energy += 0.5 * mass * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            energy += 0.5 * sum(i * c * c for i, c in zip(inertia, local))
            energy += mass * g * state[0][2]
        return energy

    def vertical_momentum_kg_m_s(self) -> float:
        """Vertical momentum (kg m/s) of everything that moves, from pybullet's link states."""
        states = self._p.getLinkStates(
            self.body, self._energy_links, computeLinkVelocity=1, physicsClientId=self.client
        )
        return sum(mass * state[6][2] for state, (mass, _) in zip(states, self._energy_inertia))

    def wrench(self) -> WrenchSample:
        """The ground reaction wrench in frame ``ground`` at the current time."""
        force, torque = self.ground_force()
        return WrenchSample(self.time_s, force, torque, "ground")

    def foot_position_world(self) -> FloatArray:
        """World position (m) of the foot centre (x, y, z)."""
        state = self._p.getLinkState(
            self.body, self.shank_link, computeForwardKinematics=True, physicsClientId=self.client
        )
        position = np.asarray(state[4])
        orientation = state[5]
        rotation = np.array(self._p.getMatrixFromQuaternion(orientation)).reshape(3, 3)
        return position + rotation @ np.array([self.leg.shank.length_m, 0.0, 0.0])

    def close(self) -> None:
        """Disconnect the private pybullet client."""
        if self.client >= 0:
            with contextlib.suppress(Exception):
                self._p.disconnect(physicsClientId=self.client)
            self.client = -1

    def __enter__(self) -> SimulatedStand:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
