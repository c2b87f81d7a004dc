"""Physics of the pybullet stand against independent references (analytic, own Lagrangian)."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pybullet")

from qddleg_core import GRAVITY_M_S2  # noqa: E402
from qddleg_core.backend import ActuatorSetpoint  # noqa: E402
from qddleg_core.kinematics import foot_position  # noqa: E402
from qddleg_core.leg import config_path, load_leg_description  # noqa: E402
from qddleg_core.robot_description import leg_urdf  # noqa: E402
from qddleg_core.simulation.stand import (  # noqa: E402
    ContactParameters,
    SimulatedStand,
    StandConfig,
)

LEG = load_leg_description()
LEG_KE = load_leg_description(config_path("leg_knee_extensor.yaml"))


def effort(hip_nm: float, knee_nm: float) -> ActuatorSetpoint:
    zeros = np.zeros(2)
    return ActuatorSetpoint(zeros, zeros, zeros, zeros, np.array([hip_nm, knee_nm]))


def hold(q: np.ndarray, kp: float, kd: float, ff: np.ndarray | None = None) -> ActuatorSetpoint:
    return ActuatorSetpoint(
        np.asarray(q, dtype=float), np.zeros(2), np.full(2, kp), np.full(2, kd),
        np.zeros(2) if ff is None else ff,
    )


# --- an independent model of the stand: Lagrangian of carriage + 2 links + 2 rotors -------


def _bodies(leg, q):
    """COM positions (x, z) and their Jacobians w.r.t. (z, q1, q2), angular-rate Jacobians."""
    _, q1, q2 = q
    l1, c1 = leg.thigh.length_m, leg.thigh.com_fraction * leg.thigh.length_m
    c2 = leg.shank.com_fraction * leg.shank.length_m
    s1, k1 = math.sin(q1), math.cos(q1)
    s12, k12 = math.sin(q1 + q2), math.cos(q1 + q2)
    carriage = (np.array([[0, 0, 0], [1, 0, 0]], float), np.zeros(3))
    thigh = (np.array([[0, -c1 * s1, 0], [1, c1 * k1, 0]]), np.array([0, 1.0, 0]))
    shank = (
        np.array([[0, -l1 * s1 - c2 * s12, -c2 * s12], [1, l1 * k1 + c2 * k12, c2 * k12]]),
        np.array([0, 1.0, 1.0]),
    )
    return carriage, thigh, shank


def reference_mass_matrix(leg, q, rotors: bool) -> np.ndarray:
    (jc, _), (jt, wt), (js, ws) = _bodies(leg, q)
    M = leg.body_mass_kg * jc.T @ jc
    M += leg.thigh.mass_kg * jt.T @ jt + leg.thigh.inertia_kg_m2 * np.outer(wt, wt)
    M += leg.shank.mass_kg * js.T @ js + leg.shank.inertia_kg_m2 * np.outer(ws, ws)
    if rotors:
        M[1, 1] += leg.hip_actuator.reflected_inertia_kg_m2
        M[2, 2] += leg.knee_actuator.reflected_inertia_kg_m2
    return M


def reference_gravity_force(leg, q) -> np.ndarray:
    (jc, _), (jt, _), (js, _) = _bodies(leg, q)
    g = GRAVITY_M_S2
    return -g * (leg.body_mass_kg * jc[1] + leg.thigh.mass_kg * jt[1] + leg.shank.mass_kg * js[1])


def mechanical_energy_j(stand: SimulatedStand) -> float:
    """Kinetic + potential energy from pybullet's link states and the leg description.

    Rotors as the ideal armature ``1/2 GR^2 J qd^2`` of their joints. Link poses with forward
    kinematics (pybullet's cached poses are one step old).
    """
    p, leg = stand._p, stand.leg
    (z, q1, q2), (zd, qd1, qd2) = stand.joint_positions_velocities()
    energy = 0.5 * leg.body_mass_kg * zd**2 + leg.body_mass_kg * GRAVITY_M_S2 * z
    for link, spec in ((stand.thigh_link, leg.thigh), (stand.shank_link, leg.shank)):
        state = p.getLinkState(stand.body, link, computeLinkVelocity=1,
                               computeForwardKinematics=1, physicsClientId=stand.client)
        v = np.asarray(state[6])
        omega = np.asarray(state[7])
        energy += 0.5 * spec.mass_kg * v @ v + 0.5 * spec.inertia_kg_m2 * omega @ omega
        energy += spec.mass_kg * GRAVITY_M_S2 * state[0][2]
    energy += 0.5 * leg.hip_actuator.reflected_inertia_kg_m2 * qd1**2
    energy += 0.5 * leg.knee_actuator.reflected_inertia_kg_m2 * qd2**2
    return float(energy)


def vertical_momentum(stand: SimulatedStand) -> float:
    p, leg = stand._p, stand.leg
    _, (zd, _, _) = stand.joint_positions_velocities()
    momentum = leg.body_mass_kg * zd
    for link, spec in ((stand.thigh_link, leg.thigh), (stand.shank_link, leg.shank)):
        state = p.getLinkState(stand.body, link, computeLinkVelocity=1,
                               physicsClientId=stand.client)
        momentum += spec.mass_kg * state[6][2]
    return float(momentum)


def half_step_energy_j(stand: SimulatedStand) -> float:
    """The stand's energy with the potential taken half a step back: ``E - g dt P_z / 2``.

    pybullet integrates semi-implicit Euler (``v += a dt`` then ``q += v dt``), so its positions
    lead its velocities by half a step. Against the trapezoidal work ``sum tau (qd_k + qd_k+1) dt
    / 2`` the plain ``E = T + V`` then carries a boundary term ``g dt (P_z(t) - P_z(0)) / 2``
    (0.04 % of a push-off's energy at take-off) that is no error of the dynamics;
    ``V(z - vz dt / 2)`` removes it (``P_z``: vertical momentum).
    """
    gravity = stand.config.gravity_m_s2
    return stand.mechanical_energy_j() - 0.5 * stand.dt_s * gravity * vertical_momentum(stand)


def run_energy_balance(stand: SimulatedStand, steps: int, setpoint=None):
    """Step ``steps`` times; per step the energy gained beyond the motors' work (J).

    Returns ``(gain, work, positions)``: ``gain[k] = E*(k) - E*(0) - W(k)`` with ``E*`` from
    :func:`half_step_energy_j` and ``W`` the trapezoidal work of the applied joint torques;
    ``positions[k]`` = (z, q_hip, q_knee). ``setpoint(k)``, if given, is applied before step k.
    """
    e0 = half_step_energy_j(stand)
    qd = stand.joint_positions_velocities()[1][1:]
    work = 0.0
    gain, positions = np.empty(steps), np.empty((steps, 3))
    for k in range(steps):
        if setpoint is not None:
            stand.set_setpoint(setpoint(k))
        stand.step(1)
        q_now, qd_now = stand.joint_positions_velocities()
        work += float(stand.applied_torque_nm @ (0.5 * (qd + qd_now[1:]))) * stand.dt_s
        qd = qd_now[1:]
        gain[k] = half_step_energy_j(stand) - e0 - work
        positions[k] = q_now
    return gain, work, positions


@pytest.fixture(scope="module")
def stand():
    with SimulatedStand(LEG) as simulated:
        yield simulated


# --- model -------------------------------------------------------------------------------


def test_urdf_follows_the_kinematics_convention(stand):
    """The sim's foot equals kinematics.foot_position (hip at the rail position)."""
    for q1, q2 in ((-1.2, 1.6), (-2.4, 1.7), (-0.3, 0.4), (-math.pi / 2, 0.2)):
        stand.reset((0.5, q1, q2))
        x, z = foot_position(q1, q2, LEG.thigh.length_m, LEG.shank.length_m)
        foot = stand.foot_position_world()
        assert foot == pytest.approx([x, 0.0, 0.5 + z], abs=1e-6)  # pybullet: float32


def test_start_pose_stands_on_the_ground(stand):
    stand.reset()
    position, velocity = stand.joint_positions_velocities()
    assert position[0] == pytest.approx(LEG.stand_height_m)
    foot = stand.foot_position_world()
    assert foot[0] == pytest.approx(LEG.foot_offset_x_m, abs=1e-6)
    assert foot[2] - LEG.foot_radius_m == pytest.approx(stand.ground_z_m, abs=1e-6)
    assert np.all(velocity == 0.0)


def test_urdf_masses_add_up():
    text = leg_urdf(LEG)
    masses = [float(part.split('"')[0]) for part in text.split('<mass value="')[1:]]
    assert sum(masses) == pytest.approx(LEG.total_mass_kg, rel=1e-9)


# --- physics references --------------------------------------------------------------------


def test_free_fall_follows_g_t_squared(stand):
    stand.reset((1.0, -1.2, 1.6))
    steps = 800
    stand.step(steps)
    t = steps * stand.dt_s
    z, zd = stand.joint_positions_velocities()[0][0], stand.joint_positions_velocities()[1][0]
    # Semi-implicit Euler lags the exact parabola by g t dt / 2; allow g t dt.
    assert z == pytest.approx(1.0 - 0.5 * GRAVITY_M_S2 * t**2, abs=GRAVITY_M_S2 * t * stand.dt_s)
    assert zd == pytest.approx(-GRAVITY_M_S2 * t, rel=1e-6)


def test_standing_still_vertical_force_is_the_total_weight(stand):
    stand.reset()
    _, q_hip, q_knee = stand.start_pose()
    stand.set_setpoint(hold(np.array([q_hip, q_knee]), kp=30.0, kd=0.3))
    stand.step(4000)
    stand.step(1)
    force = stand.wrench().force
    velocity = stand.joint_positions_velocities()[1]
    assert np.max(np.abs(velocity)) < 1e-3
    assert force[2] == pytest.approx(LEG.total_mass_kg * GRAVITY_M_S2, rel=2e-3)


@pytest.mark.parametrize("rotors", [True, False])
def test_constant_torque_in_flight_matches_reflected_plus_link_inertia(rotors):
    """q'' = M^-1 (tau + G) from an own Lagrangian; rotor terms are GR^2 J on the diagonal."""
    q0 = np.array([1.0, -1.3, 1.4])
    tau = np.array([0.08, -0.05])
    with SimulatedStand(LEG, StandConfig(reflected_inertia=rotors)) as sim:
        sim.reset(tuple(q0))
        sim.set_setpoint(effort(*tau))
        steps = 4
        sim.step(steps)
        qdd = sim.joint_positions_velocities()[1] / (steps * sim.dt_s)
    M = reference_mass_matrix(LEG, q0, rotors)
    expected = np.linalg.solve(M, np.array([0.0, *tau]) + reference_gravity_force(LEG, q0))
    assert qdd == pytest.approx(expected, rel=5e-3, abs=1e-3)


def test_reflected_inertia_acts_single_joint():
    """Knee torque in zero g: q''_knee = (M^-1 tau)_knee, and about tau / (reflected + link)."""
    q0 = np.array([1.0, -1.3, 1.4])
    tau = 0.05
    results = {}
    for rotors in (True, False):
        with SimulatedStand(LEG, StandConfig(reflected_inertia=rotors, clip_to_envelope=False,
                                             gravity_m_s2=0.0)) as sim:
            sim.reset(tuple(q0))
            sim.set_setpoint(effort(0.0, tau))
            # the gear constraint is velocity-level: it lags ~1 % of one step's velocity
            # gain, so average over 8 steps
            sim.step(8)
            results[rotors] = sim.joint_positions_velocities()[1][2] / (8 * sim.dt_s)
        M = reference_mass_matrix(LEG, q0, rotors)
        assert results[rotors] == pytest.approx(np.linalg.solve(M, [0, 0, tau])[2], rel=5e-3)
    # The knee's own inertia about its axis plus GR^2 J: the diagonal element bounds it.
    reflected = LEG.knee_actuator.reflected_inertia_kg_m2
    link = LEG.shank.inertia_kg_m2 + LEG.shank.mass_kg * (0.5 * LEG.shank.length_m) ** 2
    assert results[True] < tau / (reflected + link) * 1.05
    assert results[True] < 0.2 * results[False]  # the rotor dominates: it really acts


def test_applied_torque_never_exceeds_the_envelope():
    with SimulatedStand(LEG) as sim:
        sim.reset((2.0, -1.3, 1.4))
        sim.set_setpoint(effort(50.0, -50.0))
        envelopes = [LEG.hip_actuator.envelope, LEG.knee_actuator.envelope]
        speeds = []
        for _ in range(400):
            speed = sim.joint_positions_velocities()[1][1:]
            sim.step(1)
            applied = sim.applied_torque_nm
            for j in (0, 1):
                assert envelopes[j].contains(applied[j], speed[j])
                assert applied[j] == pytest.approx(envelopes[j].clip(50.0 * (1 - 2 * j), speed[j]))
            speeds.append(abs(speed[0]))
        assert max(speeds) > 0.5 * LEG.hip_actuator.envelope.no_load_speed_rad_s * 0.5
        assert sim.clipped_steps > 0


def test_the_stand_asks_its_source_every_physics_step_at_the_step_time():
    """A trajectory is executed at the physics rate: the source is asked once per step, at
    the step's start, and its setpoint is what the drive law applies in that step."""
    asked: list[float] = []

    class Ramp:
        def setpoint_at(self, time_s: float) -> ActuatorSetpoint:
            asked.append(time_s)
            return effort(0.0, 0.1 + time_s)

    with SimulatedStand(LEG_KE) as sim:
        sim.step(3, Ramp())
        assert asked == pytest.approx([0.0, sim.dt_s, 2 * sim.dt_s], abs=1e-15)
        assert sim.applied_torque_nm[1] == pytest.approx(0.1 + 2 * sim.dt_s)
        assert sim.requested_torque_nm[1] == pytest.approx(0.1 + 2 * sim.dt_s)


def test_energy_bookkeeping_of_a_drop_without_damping():
    """In flight, E(t) - E(0) equals the motors' work sum(tau qd dt) (no damping anywhere)."""
    with SimulatedStand(LEG) as sim:
        sim.reset((0.6, -1.3, 1.4), (0.5, 0.0, 0.0))
        sim.set_setpoint(hold(np.array([-1.8, 2.0]), kp=1.0, kd=0.0))
        e0 = mechanical_energy_j(sim)
        work = 0.0
        for _ in range(800):
            qd_before = sim.joint_positions_velocities()[1][1:]
            sim.step(1)
            qd_after = sim.joint_positions_velocities()[1][1:]
            work += float(sim.applied_torque_nm @ (0.5 * (qd_before + qd_after))) * sim.dt_s
        gained = mechanical_energy_j(sim) - e0
        assert abs(work) > 0.01
        assert gained == pytest.approx(work, rel=0.02, abs=2e-4)
        # and without torques the energy of the falling leg is conserved
        sim.reset((0.6, -1.3, 1.4), (0.5, 2.0, -3.0))
        e0 = mechanical_energy_j(sim)
        sim.step(800)
        assert mechanical_energy_j(sim) == pytest.approx(e0, rel=2e-3)


@pytest.mark.parametrize("leg", [LEG, LEG_KE], ids=["realistic", "knee_extensor"])
def test_momentum_balance_contact_impulse(leg):
    """sum(F_z dt) - M g T equals the vertical momentum change through a landing."""
    with SimulatedStand(leg, StandConfig(contact=ContactParameters())) as sim:
        z0, q1, q2 = sim.start_pose()
        sim.reset((z0 + 0.02, q1, q2), (-0.3, 0.0, 0.0))
        sim.set_setpoint(hold(np.array([q1, q2]), kp=40.0, kd=0.4))
        p0 = vertical_momentum(sim)
        impulse = 0.0
        steps = 1200
        for _ in range(steps):
            sim.step(1)
            impulse += sim.wrench().force[2] * sim.dt_s
        change = vertical_momentum(sim) - p0
        weight = leg.total_mass_kg * GRAVITY_M_S2
        assert impulse > 0.5 * weight * steps * sim.dt_s  # it landed
        assert impulse - weight * steps * sim.dt_s == pytest.approx(change, rel=1e-3, abs=1e-5)


def test_contact_stiffness_gives_the_static_penetration_weight_over_k():
    stiffness = 2.0e4
    contact = ContactParameters(
        contact_stiffness_n_per_m=stiffness,
        contact_damping_n_s_per_m=2.0 * math.sqrt(stiffness * LEG.total_mass_kg),
    )
    with SimulatedStand(LEG, StandConfig(contact=contact)) as sim:
        _, q1, q2 = sim.start_pose()
        sim.set_setpoint(hold(np.array([q1, q2]), kp=30.0, kd=0.3))
        sim.step(6000)
        penetration = sim.ground_z_m + LEG.foot_radius_m - sim.foot_position_world()[2]
        weight = LEG.total_mass_kg * GRAVITY_M_S2
        assert sim.wrench().force[2] == pytest.approx(weight, rel=2e-3)
    assert penetration == pytest.approx(weight / stiffness, rel=0.05)


def test_pybullet_backend_steps_whole_physics_steps_and_carries_the_remainder():
    from qddleg_core.simulation.pybullet_backend import create_backend

    backend = create_backend({"physics_rate_hz": 4000.0, "reflected_inertia": False}, LEG)
    zero = ActuatorSetpoint.zero_torque()
    try:
        backend.advance(0.0011, zero)  # 4 steps, 0.1 ms carried
        assert backend.stand.step_count == 4
        backend.advance(0.0011, zero)  # 0.1 + 1.1 ms = 4 steps + 0.2 ms
        assert backend.stand.step_count == 8
        backend.advance(0.0003, zero)  # 0.5 ms: 2 steps
        assert backend.stand.step_count == 10
        assert backend.now_s() == pytest.approx(10 / 4000.0)
        state, wrench = backend.read()
        assert state.stamp_s == wrench.stamp_s == backend.now_s()
        assert wrench.frame_id == "ground"
        assert not backend.stand.geometry.with_rotors
        backend.reset()
        assert backend.read()[0].position[0] == pytest.approx(LEG.stand_height_m)
        assert backend.health()[0].level == 0
    finally:
        backend.close()


# --- energy balance: joint limits, rotor gears (issue 12, items 2 and 8) ---------------------


def test_stand_energy_equals_the_leg_description_energy():
    """mechanical_energy_j and vertical momentum (pybullet's masses, rotors' own speed) = own."""
    with SimulatedStand(LEG) as sim:
        sim.reset((0.7, -1.1, 1.5), (0.4, 3.0, -5.0))
        sim.set_setpoint(effort(0.2, -0.3))
        sim.step(40)  # in flight: the rotor links turn with their joints
        assert sim.mechanical_energy_j() == pytest.approx(mechanical_energy_j(sim), rel=2e-4)
        assert sim.vertical_momentum_kg_m_s() == pytest.approx(vertical_momentum(sim), rel=1e-9)


# (hip, knee) torque signs at peak torque: together they press every stop of both joints --
# hip upper (0 rad) and lower (-3.1 rad), knee lower (0.15 rad) and upper (2.9 rad) -- and
# (+, +) folds the leg up so the carriage falls onto the rail's end stop at z = 0. (0, -) is the
# issue's case: the extending knee pins the hip on its 0 rad stop.
LIMIT_PATTERNS = [(1, 1), (1, -1), (0, -1), (-1, 1), (-1, -1)]


@pytest.mark.parametrize("leg", [LEG, LEG_KE], ids=["realistic", "knee_extensor"])
def test_running_every_joint_into_its_limits_makes_no_energy(leg):
    """Peak torque into every stop, standing and in the air: no energy beyond the motors' work.

    A hard stop is inelastic, so E*(t) - E*(0) - W(t) may only fall, up to one Baumgarte push-back
    of a stop's one-step overshoot against the load: tau_peak * omega_max * dt. Before the fix the
    leg pinned on its hip stop lifted the carriage to 100 m/s on the knee-extensor stand (and
    with hip and knee at peak torque on the realistic one): gains of kilojoules. The joints end
    inside their ranges (an overshoot deeper than 0.04 rad used to stay beyond the stop).
    """
    peak = max(leg.hip_actuator.envelope.peak_torque_nm, leg.knee_actuator.envelope.peak_torque_nm)
    limits = [leg.hip_limits, leg.knee_limits]
    speed = max(lim.velocity_max_rad_s for lim in limits)
    reached = set()
    with SimulatedStand(leg) as sim:
        allowance = peak * speed * sim.dt_s
        for hip_sign, knee_sign in LIMIT_PATTERNS:
            for start in (None, (0.6, -1.2, 1.6)):  # standing, in the air
                sim.reset(start)
                sim.set_setpoint(effort(hip_sign * peak, knee_sign * peak))
                gain, work, positions = run_energy_balance(sim, int(0.4 / sim.dt_s))
                case = f"tau ({hip_sign:+d}, {knee_sign:+d}) x {peak:.2f} N m from {start}"
                made = gain.max()
                assert made <= allowance, f"{case}: {made:.4f} J made, W = {work:.3f} J"
                for j, lim in enumerate(limits):
                    q = positions[:, 1 + j]
                    reached |= {(j, "min")} if q.min() <= lim.position_min_rad + 1e-3 else set()
                    reached |= {(j, "max")} if q.max() >= lim.position_max_rad - 1e-3 else set()
                    inside = lim.position_min_rad - 0.01 <= q[-1] <= lim.position_max_rad + 0.01
                    assert inside, f"{case}: joint {j} ends at {q[-1]:.4f} rad"
                reached |= {("rail", "min")} if positions[:, 0].min() <= 1e-3 else set()
                assert positions[-1, 0] >= -0.01, f"{case}: carriage below its end stop"
    assert reached == {(0, "min"), (0, "max"), (1, "min"), (1, "max"), ("rail", "min")}


@pytest.mark.parametrize("name", ["realistic", "knee_extensor"])
def test_push_off_energy_balance_within_a_tenth_of_a_percent(name):
    """The optimiser's push-off, open loop (plan torque + the controller's PD): E* - W < 0.1 %.

    On the realistic leg the rotor links' gear constraints converge slowly against the foot
    contact; 10 solver iterations made 0.57 % more energy than the motors' work (the rotors ran
    up to 1 rad/s ahead of their joints). The knee-extensor stand has no rotors (control case).
    """
    pytest.importorskip("casadi")
    from qddleg_core.controller import ControllerConfig, plan_trajectory
    from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig, KneeExtensorOptimiser
    from qddleg_core.trajectory import TrajectoryPlayer

    config = KneeExtensorConfig.load()
    if name == "realistic":
        from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser

        leg, plan = LEG, DetailedLegOptimiser(LEG, config).solve()
    else:
        leg, plan = LEG_KE, KneeExtensorOptimiser(config).solve(9.7, 37.0)
    assert plan.success, plan.status
    gains = ControllerConfig()
    trajectory = TrajectoryPlayer(
        plan_trajectory(plan, gains.kp_nm_per_rad, gains.kd_nm_s_per_rad), 0.0
    )
    with SimulatedStand(leg) as sim:
        start = trajectory.setpoint_at(0.0)
        sim.reset((float(plan.z_m[0]), *map(float, start.position_rad)))
        per_ms = round(1e-3 / sim.dt_s)  # the setpoint sampled every 1 ms, held in between
        samples = {}

        def setpoint(k: int) -> ActuatorSetpoint:
            i = k // per_ms
            if i not in samples:
                samples[i] = trajectory.setpoint_at(i * per_ms * sim.dt_s)
            return samples[i]

        gain, work, positions = run_energy_balance(
            sim, int(trajectory.end_s / sim.dt_s), setpoint
        )
        assert sim.wrench().force[2] > 0.0  # still pushing: the window is the stance
    assert positions[-1, 0] > plan.z_m[0] + 0.03  # it really pushed off
    assert abs(gain[-1]) <= 1e-3 * work, f"{100 * gain[-1] / work:+.3f} % of W = {work:.3f} J"
