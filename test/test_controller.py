"""The supervisor of qddleg_core.controller and the setpoints it schedules, without ROS.

The closed-loop checks integrate an independent plant written here: the knee-extensor model
itself (carriage of mass M on the rail, massless leg, foot pinned while the ground pushes,
``M z'' = F_z - M g`` with ``F_grf = -J^-T tau``), plus small joint inertias for the leg in
flight. The plant is the drive: at every substep it asks the bridge's scheduler for the
setpoint and evaluates the MIT law itself (a second implementation of it, here), so what the
controller *commanded* is recorded before the actuator envelope cuts it. The reference is the
optimiser's own prediction h_max = h_to + v_to^2 / 2g.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import pytest

from qddleg_core import GRAVITY_M_S2
from qddleg_core.bridge_logic import SetpointScheduler
from qddleg_core.controller import (
    ControllerConfig,
    JumpController,
    Phase,
    check_plan,
    min_jerk,
    plan_trajectory,
)
from qddleg_core.kinematics import foot_jacobian, foot_position, inverse_kinematics
from qddleg_core.leg import config_path, load_leg_description
from qddleg_core.plan import JumpPlan
from qddleg_core.records import LegState, WrenchSample
from qddleg_core.trajectory import SetpointTrajectory, TrajectoryPlayer

DT_S = 1e-3


@pytest.fixture(scope="module")
def leg():
    """The knee-extensor stand with a point foot, as the plant below models it (the round
    foot's rolling is the pybullet stand's: see the tests at the end)."""
    import dataclasses

    return dataclasses.replace(
        load_leg_description(config_path("leg_knee_extensor.yaml")), foot_radius_m=0.0
    )


@pytest.fixture(scope="module")
def stand_leg():
    return load_leg_description(config_path("leg_knee_extensor.yaml"))


@pytest.fixture(scope="module")
def realistic_leg():
    return load_leg_description(config_path("leg.yaml"))


@pytest.fixture(scope="module")
def plan():
    optimisation = pytest.importorskip("qddleg_core.optimisation.knee_extensor")
    result = optimisation.KneeExtensorOptimiser(optimisation.KneeExtensorConfig()).solve(9.7, 37.0)
    assert result.success
    return result


def _replace(plan: JumpPlan, **changes) -> JumpPlan:
    values = {name: getattr(plan, name) for name in plan.__dataclass_fields__}
    values.update(changes)
    return JumpPlan(**values)


class KneeExtensorPlant:
    """Carriage on a rail with a massless leg; joint inertia only matters in flight.

    The drive is simulated here: each substep evaluates ``tau = ff + kp (q_des - q) +
    kd (qd_des - qd)`` from the source's setpoint (written out, not the project's law) and
    clips it to the envelope; both the requested and the applied torques are kept.
    """

    def __init__(self, leg, substeps: int = 4) -> None:
        self.leg = leg
        self.l1, self.l2 = leg.thigh.length_m, leg.shank.length_m
        self.mass = leg.total_mass_kg
        self.inertia = 2e-3
        self.substeps = substeps
        self.z = leg.stand_height_m
        self.z_dot = 0.0
        self.q = np.array(inverse_kinematics(0.0, -self.z, self.l1, self.l2))
        self.qd = np.zeros(2)
        self.contact = True
        self.t = 0.0
        self.force_z = self.mass * GRAVITY_M_S2
        self.requested: list[tuple[float, float, float]] = []
        self.max_abs_applied = np.zeros(2)
        self.envelopes = (leg.hip_actuator.envelope, leg.knee_actuator.envelope)

    def state(self) -> LegState:
        return LegState(
            self.t, np.array([self.z, *self.q]), np.array([self.z_dot, *self.qd]), np.zeros(3)
        )

    def wrench(self) -> WrenchSample:
        return WrenchSample(self.t, np.array([0.0, 0.0, self.force_z]), np.zeros(3))

    def _torque(self, source, t: float) -> np.ndarray:
        s = source.setpoint_at(t)
        tau = np.array(
            [
                s.feedforward_nm[j]
                + s.kp_nm_per_rad[j] * (s.position_rad[j] - self.q[j])
                + s.kd_nm_s_per_rad[j] * (s.velocity_rad_s[j] - self.qd[j])
                for j in (0, 1)
            ]
        )
        self.requested.append((t, float(tau[0]), float(tau[1])))
        applied = np.array(
            [float(env.clip(tau[i], self.qd[i])) for i, env in enumerate(self.envelopes)]
        )
        self.max_abs_applied = np.maximum(self.max_abs_applied, np.abs(applied))
        return applied

    def advance(self, source) -> None:
        h = DT_S / self.substeps
        for k in range(self.substeps):
            tau = self._torque(source, self.t + k * h)
            if self.contact:
                jacobian = foot_jacobian(self.q[0], self.q[1], self.l1, self.l2)
                force = -np.linalg.solve(jacobian.T, tau)  # ground force on the foot
                self.force_z = float(force[1])
                if self.force_z < 0.0:
                    self.contact = False
                    self.force_z = 0.0
                    continue
                self.z_dot += h * (self.force_z / self.mass - GRAVITY_M_S2)
                self.z += h * self.z_dot
                if self.z >= 0.9999 * (self.l1 + self.l2):  # straight leg: the foot lifts
                    self.z = 0.9999 * (self.l1 + self.l2)
                    self.contact = False
                    continue
                self.q = np.array(inverse_kinematics(0.0, -self.z, self.l1, self.l2))
                self.qd = np.linalg.solve(jacobian, np.array([0.0, -self.z_dot]))
            else:
                self.force_z = 0.0
                self.z_dot -= h * GRAVITY_M_S2
                self.z += h * self.z_dot
                self.qd = self.qd + h * tau / self.inertia
                self.q = self.q + h * self.qd
                _, foot_z = foot_position(self.q[0], self.q[1], self.l1, self.l2)
                if self.z + foot_z <= 0.0 and self.z_dot < 0.0:
                    # Touch-down: the massless foot stops, the carriage keeps its speed.
                    self.contact = True
                    self.z = float(-foot_z)
                    self.q = np.array(inverse_kinematics(0.0, -self.z, self.l1, self.l2))
                    jacobian = foot_jacobian(self.q[0], self.q[1], self.l1, self.l2)
                    self.qd = np.linalg.solve(jacobian, np.array([0.0, -self.z_dot]))
        self.t += DT_S


class Loop:
    """Controller -> (optionally delayed) messages -> the bridge's scheduler -> the plant.

    ``delay(t)`` gives the extra delivery delay (s) of a message sent at state time ``t``;
    delayed messages keep their order. The scheduler's monotonic clock is the plant's time.
    """

    def __init__(self, controller, plant, use_wrench: bool = True, delay=None) -> None:
        self.controller = controller
        self.plant = plant
        self.use_wrench = use_wrench
        self.delay = delay or (lambda t: 0.0)
        self.scheduler = SetpointScheduler()
        self.queue: deque[tuple[float, str, object]] = deque()
        self.sent: list[tuple[float, SetpointTrajectory]] = []
        self.log: dict[str, list] = {"t": [], "z": [], "phase": [], "q": []}

    def send(self, trajectory: SetpointTrajectory, t: float) -> None:
        due = max(t + self.delay(t), self.queue[-1][0] if self.queue else t)
        self.queue.append((due, "trajectory", trajectory))
        self.sent.append((t, trajectory))

    def step(self) -> None:
        plant, controller = self.plant, self.controller
        state = plant.state()
        if self.use_wrench:
            controller.add_wrench(plant.wrench())
        result = controller.step(state)
        if result.trajectory is not None:
            self.send(result.trajectory, state.stamp_s)
        if result.effort_nm is not None:
            self.send(SetpointTrajectory.effort(result.effort_nm), state.stamp_s)
        else:
            due = max(state.stamp_s + self.delay(state.stamp_s),
                      self.queue[-1][0] if self.queue else state.stamp_s)
            self.queue.append((due, "heartbeat", None))
        while self.queue and self.queue[0][0] <= plant.t + 1e-12:
            _, kind, payload = self.queue.popleft()
            if kind == "trajectory":
                self.scheduler.submit(payload, plant.t, plant.t)
            else:
                self.scheduler.heartbeat(plant.t)
        self.scheduler.update(plant.t, plant.t)
        self.log["t"].append(plant.t)
        self.log["z"].append(plant.z)
        self.log["phase"].append(result.phase)
        self.log["q"].append(plant.q.copy())
        plant.advance(self.scheduler)

    def run(self, seconds: float, jump: bool = True) -> None:
        requested = False
        for _ in range(int(seconds / DT_S)):
            if jump and not requested and self.controller.is_standing():
                ok, message = self.controller.request_jump()
                assert ok, message
                requested = True
            self.step()


def start(leg, plan, mode: str = "impedance", use_wrench: bool = True, delay=None) -> Loop:
    controller = JumpController(leg, ControllerConfig(command_mode=mode))
    loop = Loop(controller, KneeExtensorPlant(leg), use_wrench, delay)
    loop.step()
    assert controller.enable(True)[0]
    assert controller.load_plan(plan) is None
    return loop


# --- pure pieces ---------------------------------------------------------------------------


def test_min_jerk_boundaries_and_peak_speed():
    start_q, goal = np.array([0.0, 1.0]), np.array([1.0, -1.0])
    q0, v0 = min_jerk(start_q, goal, 2.0, 0.0)
    q1, v1 = min_jerk(start_q, goal, 2.0, 2.0)
    qm, vm = min_jerk(start_q, goal, 2.0, 1.0)
    np.testing.assert_allclose(q0, start_q)
    np.testing.assert_allclose(q1, goal)
    np.testing.assert_allclose(v0, 0.0, atol=1e-12)
    np.testing.assert_allclose(v1, 0.0, atol=1e-12)
    np.testing.assert_allclose(qm, (start_q + goal) / 2)
    # Analytic peak speed of a minimum-jerk move: 1.875 * distance / duration, at mid-time.
    np.testing.assert_allclose(vm, 1.875 * (goal - start_q) / 2.0)
    qa, _ = min_jerk(start_q, goal, 2.0, 0.7 - 1e-6)
    qb, _ = min_jerk(start_q, goal, 2.0, 0.7 + 1e-6)
    _, va = min_jerk(start_q, goal, 2.0, 0.7)
    np.testing.assert_allclose((qb - qa) / 2e-6, va, rtol=1e-6)


def test_plan_trajectory_carries_the_nodes_and_reproduces_a_cubic(plan):
    player = TrajectoryPlayer(plan_trajectory(plan, (30.0, 30.0), (0.5, 0.5)), 0.0)
    for k in (0, 7, plan.node_count - 2):
        setpoint = player.setpoint_at(float(plan.time_s[k]))
        np.testing.assert_allclose(
            setpoint.position_rad, [plan.hip_position_rad[k], plan.knee_position_rad[k]]
        )
        np.testing.assert_allclose(
            setpoint.velocity_rad_s, [plan.hip_velocity_rad_s[k], plan.knee_velocity_rad_s[k]]
        )
        np.testing.assert_allclose(
            setpoint.feedforward_nm, [plan.hip_torque_nm[k], plan.knee_torque_nm[k]]
        )
    t = np.linspace(0.0, 1.0, 5)
    cubic = _replace(
        plan, time_s=t, hip_position_rad=t**3, hip_velocity_rad_s=3 * t**2,
        knee_position_rad=t**3, knee_velocity_rad_s=3 * t**2, hip_torque_nm=t,
        knee_torque_nm=t, z_m=t, z_dot_m_s=t, force_z_n=t,
    )
    setpoint = TrajectoryPlayer(plan_trajectory(cubic, (1.0, 1.0), (0.1, 0.1)), 0.0).setpoint_at(
        0.37
    )
    # a cubic Hermite reproduces a cubic, and its derivative is the velocity setpoint
    np.testing.assert_allclose(setpoint.position_rad, [0.37**3] * 2, rtol=1e-12)
    np.testing.assert_allclose(setpoint.velocity_rad_s, [3 * 0.37**2] * 2, rtol=1e-12)
    np.testing.assert_allclose(setpoint.feedforward_nm, [0.37] * 2)


def test_check_plan_accepts_the_thesis_plan_and_refuses_bad_ones(plan, leg, realistic_leg):
    assert check_plan(plan, leg) is None
    too_strong = _replace(plan, knee_torque_nm=plan.knee_torque_nm * 1.05)
    assert "exceeds the actuator envelope" in check_plan(too_strong, leg)
    too_fast = _replace(plan, knee_velocity_rad_s=plan.knee_velocity_rad_s * 1.05)
    assert "speed" in check_plan(too_fast, leg)
    reason = check_plan(plan, realistic_leg)
    assert reason is not None and "knee torque" in reason
    assert "did not converge" in check_plan(
        _replace(plan, success=False, status="Infeasible"), leg
    )
    bad_z = _replace(plan, z_m=plan.z_m + 0.02)
    assert "does not match its joint angles" in check_plan(bad_z, leg)
    out = _replace(plan, knee_position_rad=plan.knee_position_rad + 0.5)
    assert "outside the joint limits" in check_plan(out, leg)
    nan = _replace(plan, hip_torque_nm=np.full(plan.node_count, math.nan))
    assert "non-finite" in check_plan(nan, leg)


@pytest.mark.parametrize("name", ["leg_knee_extensor.yaml", "leg.yaml"])
def test_standing_torque_holds_the_weight_with_no_lateral_ground_force(name):
    """Virtual work, independently: with the foot pinned, the joint torques and the ground
    force must balance the links' weight (finite differences of their potential energy)."""
    leg = load_leg_description(config_path(name))
    l1, l2 = leg.thigh.length_m, leg.shank.length_m
    for height in (0.10, leg.stand_height_m, 0.2):
        q = np.array(inverse_kinematics(0.0, -height, l1, l2))
        tau = leg.standing_torque_nm(*q)

        def links_potential(angles: np.ndarray) -> float:
            c1 = leg.thigh.com_fraction * l1
            c2 = leg.shank.com_fraction * l2
            z1 = c1 * math.sin(angles[0])
            z2 = l1 * math.sin(angles[0]) + c2 * math.sin(angles[0] + angles[1])
            return GRAVITY_M_S2 * (leg.thigh.mass_kg * z1 + leg.shank.mass_kg * z2)

        eps = 1e-6
        gradient = np.array(
            [
                (links_potential(q + eps * e) - links_potential(q - eps * e)) / (2 * eps)
                for e in np.eye(2)
            ]
        )
        jacobian = foot_jacobian(q[0], q[1], l1, l2)
        # tau = dV/dq - J^T F  ->  F = J^-T (dV/dq - tau)
        force = np.linalg.solve(jacobian.T, gradient - tau)
        np.testing.assert_allclose(force, [0.0, leg.total_mass_kg * GRAVITY_M_S2], atol=1e-6)


def test_requests_and_refusals(leg, plan):
    controller = JumpController(leg)
    assert controller.enable(True) == (False, "no joint state received yet")
    plant = KneeExtensorPlant(leg)
    result = controller.step(plant.state())
    assert result.phase == Phase.DISABLED
    ok, reason = controller.request_jump()
    assert not ok and "no plan" in reason
    assert controller.load_plan(plan) is None
    ok, reason = controller.request_jump()
    assert not ok and "disabled" in reason
    controller.enable(True)
    result = controller.step(plant.state())
    assert result.phase == Phase.IDLE
    assert result.transitions[0].reason == "enable requested"
    # the move to the stand pose: stance gains, starts on receipt, ends at the stand pose
    move = result.trajectory
    assert move is not None and math.isnan(move.start_s)
    np.testing.assert_allclose(move.kp_nm_per_rad, 30.0)
    np.testing.assert_allclose(move.position_rad[0], plant.q)
    np.testing.assert_allclose(move.position_rad[-1], controller.stand_pose)
    ok, reason = controller.request_jump()  # the move to the stand pose is still running
    assert not ok and "not standing" in reason
    controller.stop()
    result = controller.step(plant.state())
    assert result.phase == Phase.DAMPING
    damping = result.trajectory
    assert damping is not None and damping.point_count == 1
    np.testing.assert_allclose(damping.kp_nm_per_rad, 0.0)
    np.testing.assert_allclose(
        damping.kd_nm_s_per_rad[0], controller.config.damping_kd_nm_s_per_rad
    )
    np.testing.assert_allclose(damping.feedforward_nm, 0.0)
    np.testing.assert_allclose(damping.velocity_rad_s, 0.0)
    ok, reason = controller.request_jump()
    assert not ok and "damping" in reason
    assert controller.fault("bridge lost", plant.t) is None  # already damping: latched
    controller.enable(True)
    assert controller.step(plant.state()).phase == Phase.IDLE
    fault = controller.fault("bridge lost", plant.t)
    assert fault is not None and controller.phase == Phase.DAMPING
    assert controller.last_reason == "bridge lost"
    controller.enable(True)
    controller.step(plant.state())
    plant.qd = np.array([0.0, 61.0])
    result = controller.step(plant.state())
    assert result.phase == Phase.DAMPING
    assert "knee speed" in controller.last_reason
    # the fault's damping goes out with the step that found it
    assert result.trajectory is not None
    np.testing.assert_allclose(result.trajectory.kp_nm_per_rad, 0.0)
    np.testing.assert_allclose(result.trajectory.kd_nm_s_per_rad[0], [0.05, 0.05])
    plant.qd = np.zeros(2)
    controller.enable(False)
    result = controller.step(plant.state())
    assert result.phase == Phase.DISABLED
    zero = result.trajectory
    assert zero is not None
    for name in ("kp_nm_per_rad", "kd_nm_s_per_rad", "feedforward_nm"):
        np.testing.assert_allclose(getattr(zero, name), 0.0)


def test_the_jump_goes_out_as_one_trajectory_ahead_of_time(leg, plan):
    loop = start(leg, plan)
    loop.run(2.0, jump=False)
    controller = loop.controller
    assert controller.is_standing()
    request_t = loop.plant.t
    assert controller.request_jump()[0]
    loop.step()
    sent_t, jump = loop.sent[-1]
    config = controller.config
    assert jump.start_s == pytest.approx(sent_t + config.trajectory_lead_s)
    # crouch from the stand pose; the push-off is the plan's nodes with the stance gains
    np.testing.assert_allclose(jump.position_rad[0], controller.stand_pose, atol=1e-12)
    offset = controller.push_start_s - jump.start_s
    nodes = np.isclose(
        jump.time_from_start_s[:, None], offset + plan.time_s[None, :], atol=1e-9
    ).any(axis=1)
    assert nodes.sum() == plan.node_count
    np.testing.assert_allclose(
        jump.feedforward_nm[nodes], np.column_stack([plan.hip_torque_nm, plan.knee_torque_nm])
    )
    np.testing.assert_allclose(jump.kp_nm_per_rad[nodes][:-1], 30.0)
    # from the plan's last node on: the flight gains, then the landing pose, no feed-forward
    last = np.nonzero(nodes)[0][-1]
    np.testing.assert_allclose(jump.kp_nm_per_rad[last:], [config.flight_kp_nm_per_rad] * (
        jump.point_count - last))
    np.testing.assert_allclose(jump.position_rad[-1], controller.landing_pose, atol=1e-12)
    np.testing.assert_allclose(jump.feedforward_nm[last + 1:], 0.0)
    assert jump.duration_s == pytest.approx(offset + plan.stance_time_s + config.retract_time_s)
    # what the controller commands stays inside the envelope at the planned speeds
    for j, envelope in enumerate((leg.hip_actuator.envelope, leg.knee_actuator.envelope)):
        assert np.all(
            envelope.contains(jump.feedforward_nm[:, j], jump.velocity_rad_s[:, j],
                              tolerance_nm=0.005 * envelope.peak_torque_nm + 1e-6)
        )
    assert controller.phase == Phase.CROUCH and request_t <= sent_t


@pytest.mark.parametrize(("mode", "use_wrench"), [("impedance", True), ("effort", True),
                                                  ("impedance", False)])
def test_closed_loop_jump_reaches_the_plan_and_lands(leg, plan, mode, use_wrench):
    loop = start(leg, plan, mode, use_wrench)
    loop.run(3.4)
    controller, plant = loop.controller, loop.plant
    phases = [t.phase for t in controller.transitions]
    assert phases == [
        Phase.IDLE, Phase.CROUCH, Phase.PUSH_OFF, Phase.FLIGHT, Phase.LANDING, Phase.STAND,
    ], controller.transitions
    apex = float(np.max(loop.log["z"]))
    # The plant is the plan's own model: the apex is within 3 % of h_max (effort mode holds
    # each torque for a whole 1 ms control period: a little more impulse than planned).
    assert apex == pytest.approx(plan.h_max_m, rel=0.02 if mode == "impedance" else 0.03)
    # Push-off tracking against the plan (the controller's schedule), to a few centiradians.
    t = np.array(loop.log["t"])
    reference = TrajectoryPlayer(plan_trajectory(plan, (0, 0), (0, 0)), controller.push_start_s)
    push = (t >= controller.push_start_s) & (t <= controller.push_start_s + plan.stance_time_s)
    planned = np.array([reference.setpoint_at(ti).position_rad for ti in t[push]])
    assert np.max(np.abs(np.array(loop.log["q"])[push] - planned)) < 0.05
    # What was commanded in push-off: the plan's torque plus a PD correction of under 1 N m
    # (the drive's requested torque, before the envelope); applied never beyond the peak.
    requested = np.array(loop.plant.requested)
    in_push = (requested[:, 0] >= controller.push_start_s) & (
        requested[:, 0] < controller.push_start_s + plan.stance_time_s - DT_S
    )
    # (effort mode: the torque of the last joint state, held for the 1 ms control period)
    sample_t = requested[in_push, 0]
    if mode == "effort":
        sample_t = np.floor(sample_t / DT_S + 1e-9) * DT_S
    planned_torque = np.array([reference.setpoint_at(ti).feedforward_nm for ti in sample_t])
    assert np.max(np.abs(requested[in_push, 1:] - planned_torque)) < 1.0
    assert np.all(plant.max_abs_applied <= 9.7 + 1e-9)
    assert controller.phase == Phase.STAND
    assert plant.z == pytest.approx(leg.stand_height_m, abs=0.005)
    assert controller.is_standing()
    assert controller.request_jump()[0]  # a second jump may start from stand


def test_controller_delays_during_push_off_leave_the_apex_of_the_bridge_run_jump(leg, plan):
    """Messages delayed 50-250 ms from the push-off's start on: the push-off runs in the
    bridge's scheduler, so the apex does not move; the same delay when the controller closes
    the loop itself (effort mode) ruins the jump -- this check can fail."""
    reference = start(leg, plan)
    reference.run(3.4)
    undelayed = float(np.max(reference.log["z"]))
    push_start = reference.controller.push_start_s
    for delay_s in (0.05, 0.15, 0.25):
        def delay(t: float, d=delay_s) -> float:
            return d if push_start <= t <= push_start + 0.3 else 0.0

        delayed = start(leg, plan, delay=delay)
        delayed.run(3.4)
        assert delayed.controller.push_start_s == pytest.approx(push_start)
        assert float(np.max(delayed.log["z"])) == pytest.approx(undelayed, rel=1e-3)
        assert delayed.controller.phase == Phase.STAND
    effort = start(leg, plan, mode="effort")
    effort.run(3.4)
    effort_undelayed = float(np.max(effort.log["z"]))
    push_start = effort.controller.push_start_s

    def short_delay(t: float) -> float:
        return 0.05 if push_start <= t <= push_start + 0.3 else 0.0

    late = start(leg, plan, mode="effort", delay=short_delay)
    late.run(3.4)
    assert abs(float(np.max(late.log["z"])) / effort_undelayed - 1.0) > 0.1


def test_gains_travel_with_the_setpoints(leg, plan):
    """The stance gains of the controller's config reach the drive through the trajectory:
    at one joint state the drive's torque changes by exactly the gain difference times the
    position error (the law evaluated here, independently)."""
    q_test = np.array([-2.3, 1.5])
    torques = {}
    for kp in (30.0, 45.0):
        controller = JumpController(leg, ControllerConfig(kp_nm_per_rad=(kp, kp)))
        loop = Loop(controller, KneeExtensorPlant(leg))
        loop.step()
        assert controller.enable(True)[0]
        loop.step()
        setpoint = loop.scheduler.setpoint_at(loop.plant.t)
        np.testing.assert_allclose(setpoint.kp_nm_per_rad, [kp, kp])
        torques[kp] = (
            setpoint.feedforward_nm
            + setpoint.kp_nm_per_rad * (setpoint.position_rad - q_test)
            + setpoint.kd_nm_s_per_rad * setpoint.velocity_rad_s
        )
        reference = setpoint.position_rad
    np.testing.assert_allclose(torques[45.0] - torques[30.0], 15.0 * (reference - q_test))


def test_enable_is_refused_in_the_air_and_accepted_after_landing(leg, plan):
    loop = start(leg, plan)
    loop.run(3.0)
    controller = loop.controller
    # jump again, stop in flight, try to enable
    assert controller.request_jump()[0]
    for _ in range(3000):
        loop.step()
        if controller.phase == Phase.FLIGHT and loop.plant.t > controller.push_start_s + 0.15:
            break
    assert controller.phase == Phase.FLIGHT and not loop.plant.contact
    controller.stop()
    loop.step()
    ok, reason = controller.enable(True)
    assert not ok and "off the ground" in reason
    assert controller.phase == Phase.DAMPING
    for _ in range(3000):  # land in damping, come to rest
        loop.step()
        if loop.plant.contact and np.max(np.abs(loop.plant.qd)) < 0.05 and abs(
            loop.plant.z_dot
        ) < 0.01:
            break
    ok, reason = controller.enable(True)
    assert ok, reason
    loop.step()
    assert controller.phase == Phase.IDLE


def test_jump_refused_in_flight(leg, plan):
    loop = start(leg, plan)
    requested = False
    for _ in range(3000):
        if controller_phase(loop) == Phase.FLIGHT:
            break
        if not requested and loop.controller.is_standing():
            requested = loop.controller.request_jump()[0]
        loop.step()
    assert loop.controller.phase == Phase.FLIGHT
    ok, reason = loop.controller.request_jump()
    assert not ok and reason == "leg is in flight"
    assert loop.controller.load_plan(plan) is not None  # no plan swap mid-jump
    ok, reason = loop.controller.enable(True)
    assert not ok


def controller_phase(loop: Loop) -> Phase:
    return loop.controller.phase


def test_stop_during_push_off_damps_at_once(leg, plan):
    loop = start(leg, plan)
    requested = False
    for _ in range(3000):
        if loop.controller.phase == Phase.PUSH_OFF:
            break
        if not requested and loop.controller.is_standing():
            requested = loop.controller.request_jump()[0]
        loop.step()
    assert loop.controller.phase == Phase.PUSH_OFF
    loop.controller.stop()
    result = loop.controller.step(loop.plant.state())
    assert result.phase == Phase.DAMPING and result.transitions[0].reason == "stop requested"
    assert result.trajectory is not None and result.trajectory.point_count == 1
    np.testing.assert_allclose(result.trajectory.kp_nm_per_rad, 0.0)
    assert loop.controller.request_jump() == (
        False,
        "controller in damping (stop requested); enable it again first",
    )


def _pybullet_jump(leg, plan, mode: str):
    from qddleg_core.simulation.pybullet_backend import PybulletBackend
    from qddleg_core.simulation.stand import SimulatedStand

    controller = JumpController(leg, ControllerConfig(command_mode=mode))
    assert controller.load_plan(plan) is None
    scheduler = SetpointScheduler()
    apex, lateral = 0.0, []
    with SimulatedStand(leg) as stand:
        backend = PybulletBackend(stand)
        requested = False
        for k in range(3200):
            state, wrench = backend.read()
            controller.add_wrench(wrench)
            if controller.phase == Phase.DISABLED and k < 50:
                controller.enable(True)
            if not requested and controller.is_standing():
                requested = controller.request_jump()[0]
            result = controller.step(state)
            if result.trajectory is not None:
                scheduler.submit(result.trajectory, state.stamp_s, state.stamp_s)
            if result.effort_nm is not None:
                scheduler.submit(
                    SetpointTrajectory.effort(result.effort_nm), state.stamp_s, state.stamp_s
                )
            scheduler.heartbeat(state.stamp_s)
            scheduler.update(state.stamp_s, state.stamp_s)
            if controller.phase in (Phase.IDLE, Phase.STAND, Phase.CROUCH) and k > 100:
                lateral.append((float(wrench.force[0]), float(wrench.force[2])))
            backend.advance(DT_S, scheduler)
            apex = max(apex, float(state.position[0]))
        final = backend.read()[0]
    return controller, apex, final, np.array(lateral)


@pytest.mark.parametrize("mode", ["impedance", "effort"])
def test_closed_loop_on_the_pybullet_stand_within_five_percent(stand_leg, plan, mode):
    """The supervisor against the ROS-free SimulatedStand (link masses, round foot, 4 kHz)."""
    pytest.importorskip("pybullet")
    leg = stand_leg
    controller, apex, final, _ = _pybullet_jump(leg, plan, mode)
    assert [t.phase for t in controller.transitions][-1] == Phase.STAND
    assert apex == pytest.approx(plan.h_max_m, rel=0.05)
    assert final.position[0] == pytest.approx(leg.stand_height_m, abs=0.005)


@pytest.mark.parametrize("name", ["leg_knee_extensor.yaml", "leg.yaml"])
def test_stand_and_crouch_keep_the_ground_force_inside_the_friction_cone(name):
    """|F_x| <= 0.2 F_z while standing and crouching (a real floor's mu < 1 must hold it)."""
    pytest.importorskip("pybullet")
    leg = load_leg_description(config_path(name))
    if name == "leg.yaml":
        from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser
        from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig

        jump_plan = DetailedLegOptimiser(leg, KneeExtensorConfig.load()).solve()
    else:
        from qddleg_core.optimisation.knee_extensor import (
            KneeExtensorConfig,
            KneeExtensorOptimiser,
        )

        jump_plan = KneeExtensorOptimiser(KneeExtensorConfig.load()).solve(9.7, 37.0)
    controller, _, _, lateral = _pybullet_jump(leg, jump_plan, "impedance")
    loaded = lateral[lateral[:, 1] > 1.0]
    assert len(loaded) > 500
    ratio = np.abs(loaded[:, 0]) / loaded[:, 1]
    assert np.max(ratio) <= 0.2, f"worst |Fx|/Fz {np.max(ratio):.3f}"


def test_a_leg_fallen_with_the_foot_far_ahead_stands_up_and_holds_without_lateral_force(
    stand_leg,
):
    """After a fall (the foot 16 cm ahead of the hip, carriage on the ground) enabling stands
    the leg up in joint space and then re-anchors the hold where the foot ended."""
    pytest.importorskip("pybullet")
    from qddleg_core.simulation.pybullet_backend import PybulletBackend
    from qddleg_core.simulation.stand import SimulatedStand

    leg = stand_leg
    controller = JumpController(leg, ControllerConfig())
    scheduler = SetpointScheduler()
    with SimulatedStand(leg) as stand:
        stand.reset((0.0, -0.817, 1.634))
        backend = PybulletBackend(stand)
        for k in range(4000):
            state, wrench = backend.read()
            controller.add_wrench(wrench)
            if controller.phase == Phase.DISABLED and k > 200:
                controller.enable(True)
            result = controller.step(state)
            assert result.phase != Phase.DAMPING, controller.last_reason
            if result.trajectory is not None:
                scheduler.submit(result.trajectory, state.stamp_s, state.stamp_s)
            scheduler.heartbeat(state.stamp_s)
            scheduler.update(state.stamp_s, state.stamp_s)
            backend.advance(DT_S, scheduler)
        state, wrench = backend.read()
    assert controller.is_standing()
    assert state.position[0] == pytest.approx(leg.stand_height_m, abs=0.005)
    assert abs(wrench.force[0]) <= 0.2 * wrench.force[2]


def test_a_jump_trajectory_that_arrives_late_runs_whole_and_the_supervisor_waits_for_it(
    leg, plan
):
    """The jump trajectory delivered 180 ms after it was sent (80 ms after its start stamp):
    the bridge starts it late but whole, and the supervisor, whose plan clock then runs ahead,
    waits for the take-off it sees before it looks for a touch-down: same apex, no cut
    push-off."""
    reference = start(leg, plan)
    reference.run(3.6)
    undelayed = float(np.max(reference.log["z"]))
    loop = start(leg, plan)
    sent_jump = {"t": None}

    def delay(t: float) -> float:
        if sent_jump["t"] is None and loop.controller.phase == Phase.CROUCH:
            sent_jump["t"] = t
        return 0.18 if sent_jump["t"] == t else 0.0

    loop.delay = delay
    loop.run(3.6)
    assert loop.scheduler.late == 1
    assert loop.scheduler.max_late_s == pytest.approx(0.08, abs=2e-3)
    assert float(np.max(loop.log["z"])) == pytest.approx(undelayed, rel=1e-3)
    assert loop.controller.phase == Phase.STAND
    reasons = [t.reason for t in loop.controller.transitions]
    assert "touch-down: the foot is on the ground" in reasons
