"""Benchmarks of the pybullet stand and the sim bridge (``python bench/bench_simulation.py``).

1. Headless physics at 4 kHz, 1 s of simulated time, as a multiple of real time:
   stepping alone, stepping with joint-state reads + torque commands (the stand's law), the
   same plus a contact read every step, and the bridge's pattern (advance 1 ms + read at 1 kHz).
   Wall-clock and CPU-time figures side by side (the machine is shared: wall time includes
   waiting for a core).
2. The bridge in real-time mode at 1 kHz (``qddleg sim-bridge`` in its own process):
   publishing period and jitter |period - 1 ms| (p50 / p99 / max) measured by a subscriber in
   this process, from arrival times, and from the header stamps the bridge wrote.
3. Solver iterations against accuracy and speed (``--iterations``, or ``iterations`` alone): the
   optimiser's push-off on both legs, open loop (the plan's trajectory with the controller's
   stance gains, evaluated every physics step as the bridge does), energy gained beyond the
   motors' work over the stance in % of that work (potential
   half a step back, as in test/test_simulation.py), the rotors' largest lead over their
   joints, and the bridge pattern's speed.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from qddleg_core.backend import ActuatorSetpoint  # noqa: E402
from qddleg_core.bridge_logic import SetpointScheduler  # noqa: E402
from qddleg_core.leg import load_leg_description  # noqa: E402
from qddleg_core.simulation.pybullet_backend import PybulletBackend  # noqa: E402
from qddleg_core.simulation.stand import SimulatedStand, StandConfig  # noqa: E402
from qddleg_core.trajectory import SetpointTrajectory, TrajectoryPlayer  # noqa: E402

RATE_HZ = 4000.0
SIM_SECONDS = 1.0


def _standing(stand: SimulatedStand) -> SetpointScheduler:
    """Reset, hold the start pose; returns the bridge's scheduler holding it (its source)."""
    stand.reset()
    _, q_hip, q_knee = stand.start_pose()
    stand.set_setpoint(
        ActuatorSetpoint(np.array([q_hip, q_knee]), np.zeros(2), np.full(2, 30.0),
                         np.full(2, 0.3), np.zeros(2))
    )
    scheduler = SetpointScheduler()
    scheduler.submit(
        SetpointTrajectory.hold((q_hip, q_knee), (30.0, 30.0), (0.3, 0.3)), stand.time_s, 0.0
    )
    return scheduler


def physics_speed() -> list[tuple[str, float, float]]:
    """x real time for 1 s of simulated stance at 4 kHz, per access pattern (best of 3)."""
    leg = load_leg_description()
    steps = int(SIM_SECONDS * RATE_HZ)
    results = []
    with SimulatedStand(leg, StandConfig(physics_rate_hz=RATE_HZ)) as stand:
        p, cid = stand._p, stand.client

        def step_only() -> None:
            for _ in range(steps):
                p.stepSimulation(physicsClientId=cid)

        def law() -> None:
            stand.step(steps)

        def law_contact() -> None:
            for _ in range(steps):
                stand.step(1)
                stand.wrench()

        backend = PybulletBackend(stand)

        def bridge_pattern() -> None:
            scheduler = _standing(stand)
            for k in range(int(SIM_SECONDS * 1000)):
                scheduler.update(backend.now_s(), k * 1e-3)
                backend.advance(1e-3, scheduler)
                backend.read()

        for label, run in (
            ("stepping alone", step_only),
            ("+ joint reads + torque (law)", law),
            ("+ contact read every step", law_contact),
            ("bridge: 1 kHz advance+read", bridge_pattern),
        ):
            best_wall = best_cpu = 0.0
            for _ in range(3):
                _standing(stand)
                started, started_cpu = time.perf_counter(), time.process_time()
                run()
                best_wall = max(best_wall, SIM_SECONDS / (time.perf_counter() - started))
                best_cpu = max(best_cpu, SIM_SECONDS / (time.process_time() - started_cpu))
            results.append((label, best_wall, best_cpu))
    return results


def realtime_jitter(duration_s: float = 10.0, priority: int = 0) -> dict[str, np.ndarray]:
    """Start the bridge (real time, 1 kHz) in a child process; measure from a subscriber.

    With ``priority > 0`` the bridge's stepping thread and this subscriber run SCHED_FIFO
    ``priority`` (needs CAP_SYS_NICE; the subscriber falls back to normal scheduling).
    """
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(101, 200)))
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from qddleg_msgs_py import qos
    from qddleg_msgs_py.conversions import diagnostics_from_msg, time_from_msg

    child = subprocess.Popen(
        [sys.executable, "-m", "qddleg_ros.cli", "sim-bridge", "--ros-args",
         "-p", "timing:=realtime", "-p", "publish_rate_hz:=1000.0",
         "-p", f"realtime_priority:={priority}"],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        env=dict(os.environ), start_new_session=True,
    )
    arrivals: list[float] = []
    stamps: list[float] = []
    bridge_timing: dict[str, str] = {}
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError) as error:
            print(f"(subscriber keeps normal scheduling: {error})")
    rclpy.init()
    node = rclpy.create_node("bench_simulation_probe")
    try:
        def on_state(msg: JointState) -> None:
            arrivals.append(time.monotonic())
            stamps.append(time_from_msg(msg.header.stamp))

        def on_diagnostics(msg: DiagnosticArray) -> None:
            for status in diagnostics_from_msg(msg):
                if status.name.endswith(": timing"):
                    bridge_timing.update(dict(status.values))

        node.create_subscription(JointState, "/joint_states", on_state, qos.STATE_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics,
                                 qos.STATUS_QOS)
        deadline = time.monotonic() + 30.0
        while len(arrivals) < 500 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.01)
        arrivals.clear()
        stamps.clear()
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        if priority > 0:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        child.send_signal(2)
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait(5)
    arrival = np.diff(np.array(arrivals))
    stamp = np.diff(np.array(stamps))
    return {"arrival": arrival, "stamp": stamp, "count": np.array([len(arrivals)]),
            "bridge": bridge_timing}


def push_off_energy_balance(leg_name: str, iterations: int) -> tuple[float, float]:
    """The optimiser's push-off on ``leg_name``: (E* - E*0 - W) / W in %, max rotor lead."""
    from qddleg_core.controller import ControllerConfig, plan_trajectory
    from qddleg_core.leg import config_path
    from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig, KneeExtensorOptimiser

    config = KneeExtensorConfig.load()
    if leg_name == "realistic":
        from qddleg_core.optimisation.detailed_leg import DetailedLegOptimiser

        leg = load_leg_description()
        plan = DetailedLegOptimiser(leg, config).solve()
    else:
        leg = load_leg_description(config_path("leg_knee_extensor.yaml"))
        plan = KneeExtensorOptimiser(config).solve(9.7, 37.0)
    gains = ControllerConfig()
    setpoints = plan_trajectory(plan, gains.kp_nm_per_rad, gains.kd_nm_s_per_rad)
    with SimulatedStand(leg, StandConfig(physics_rate_hz=RATE_HZ,
                                         solver_iterations=iterations)) as stand:
        p, cid, dt = stand._p, stand.client, stand.dt_s
        start = TrajectoryPlayer(setpoints, 0.0).setpoint_at(0.0)
        stand.reset((float(plan.z_m[0]), *map(float, start.position_rad)))
        trajectory = TrajectoryPlayer(setpoints, stand.time_s)  # on the stand's clock
        rotors = [stand.joint_index[n] for n in ("hip_rotor", "knee_rotor")
                  if n in stand.joint_index]

        def energy() -> float:  # potential half a step back (semi-implicit Euler)
            return (stand.mechanical_energy_j()
                    - 0.5 * dt * stand.config.gravity_m_s2 * stand.vertical_momentum_kg_m_s())

        e0, work, lead = energy(), 0.0, 0.0
        qd = stand.joint_positions_velocities()[1][1:]
        for _ in range(int(setpoints.duration_s / dt)):
            stand.step(1, trajectory)  # the setpoint every physics step, as the bridge does
            qd_now = stand.joint_positions_velocities()[1][1:]
            work += float(stand.applied_torque_nm @ (0.5 * (qd + qd_now))) * dt
            qd = qd_now
            for rotor, joint_speed in zip(rotors, qd):
                rotor_speed = p.getJointState(stand.body, rotor, physicsClientId=cid)[1]
                lead = max(lead, abs(rotor_speed - joint_speed))
        return 100.0 * (energy() - e0 - work) / work, lead


def bridge_speed(iterations: int) -> tuple[float, float]:
    """x real time (wall, CPU) of the bridge pattern in stance at ``iterations`` (best of 3)."""
    with SimulatedStand(load_leg_description(), StandConfig(physics_rate_hz=RATE_HZ,
                                                            solver_iterations=iterations)) as s:
        backend = PybulletBackend(s)
        best_wall = best_cpu = 0.0
        for _ in range(3):
            scheduler = _standing(s)
            started, started_cpu = time.perf_counter(), time.process_time()
            for k in range(int(SIM_SECONDS * 1000)):
                scheduler.update(backend.now_s(), k * 1e-3)
                backend.advance(1e-3, scheduler)
                backend.read()
            best_wall = max(best_wall, SIM_SECONDS / (time.perf_counter() - started))
            best_cpu = max(best_cpu, SIM_SECONDS / (time.process_time() - started_cpu))
    return best_wall, best_cpu


def solver_iterations_table(iterations: tuple[int, ...] = (10, 20, 30, 40, 50)) -> None:
    """Print push-off energy balance, rotor lead and bridge speed per solver iteration count."""
    print(f"\nsolver iterations: push-off energy gained beyond the motors' work (% of W), "
          f"default {StandConfig().solver_iterations}")
    print(f"{'iterations':>10} {'realistic %':>12} {'rotor lead rad/s':>17} "
          f"{'knee-ext. %':>12} {'bridge x real (wall/cpu)':>25}")
    for count in iterations:
        realistic, lead = push_off_energy_balance("realistic", count)
        knee_extensor, _ = push_off_energy_balance("knee_extensor", count)
        wall, cpu = bridge_speed(count)
        print(f"{count:>10} {realistic:>+12.3f} {lead:>17.3f} {knee_extensor:>+12.3f} "
              f"{wall:>16.1f} / {cpu:.1f}")


def main() -> None:
    if sys.argv[1:] in (["--iterations"], ["iterations"]):
        solver_iterations_table()
        return
    print("Headless pybullet stand, 4 kHz physics, 1 s simulated stance (best of 3)")
    print("(x real time = simulated s per wall-clock s; per CPU s of this process alongside)")
    print(f"{'pattern':<32} {'x real (wall)':>14} {'x real (cpu)':>13}")
    for label, wall, cpu in physics_speed():
        print(f"{label:<32} {wall:>14.1f} {cpu:>13.1f}")
    for priority in (0, 50):
        policy = "normal scheduling" if priority == 0 else f"SCHED_FIFO {priority}"
        print(f"\nsim-bridge real-time mode at 1 kHz ({policy}), /joint_states seen by a "
              "subscriber process")
        data = realtime_jitter(priority=priority)
        arrival = data["arrival"]
        print(f"messages received in 10 s: {int(data['count'][0])} (expected 10000)")
        print(f"{'':<22} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
        for label, values in (("arrival period", arrival),
                              ("arrival |period-1ms|", np.abs(arrival - 1e-3)),
                              ("stamp period (sim)", data["stamp"])):
            p50, p99, peak = (np.percentile(values, 50), np.percentile(values, 99), values.max())
            print(f"{label:<22} {p50 * 1e3:>8.3f} {p99 * 1e3:>8.3f} {peak * 1e3:>8.3f}")
        bridge = data["bridge"]
        if bridge:  # the bridge's own record of its last 5000 publish periods (diagnostics)
            print(f"{'bridge publish period':<22} {bridge['publish_period_p50_ms']:>8} "
                  f"{bridge['publish_period_p99_ms']:>8} {bridge['publish_period_max_ms']:>8}"
                  f"   (in the bridge process; overruns {bridge.get('overruns', '?')})")
    solver_iterations_table()
    print(f"\nload average while measuring: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")


if __name__ == "__main__":
    main()
