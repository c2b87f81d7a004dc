"""Force-logger throughput: 1 kHz JointState + WrenchStamped + heartbeats, 10 Hz trajectories.

The streams of the recorded contract at their worst: joint states and wrenches at 1 kHz as the
bridge publishes them, controller heartbeats at 1 kHz (lockstep: one per state; 50 Hz in
realtime) and a 20-point JointTrajectory with gain channels at 10 Hz (far more than a
controller sends). A sender process publishes them for ``--duration`` seconds (default 60) to a
``force_logger`` process; the benchmark then stops the logger with SIGTERM and counts what the
bag holds. Prints messages sent vs recorded per topic, the logger's CPU share (of one core)
and the bag's bytes per second.

    .venv/bin/python bench/bench_force_logger.py --duration 10 [--storage sqlite3]
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
TOPICS = ("/joint_states", "/qddleg/wrench", "/qddleg/controller_heartbeat",
          "/qddleg/joint_trajectory")
TRAJECTORY_EVERY = 100
"""One trajectory per this many states (10 Hz at 1 kHz)."""


def sender(duration_s: float, rate_hz: float, depth: int = 0) -> int:
    """Publish the streams (trajectories every :data:`TRAJECTORY_EVERY` states); print the
    counts sent."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header
    from trajectory_msgs.msg import JointTrajectory

    from qddleg_core.trajectory import SetpointTrajectory
    from qddleg_msgs_py import conversions, qos

    rclpy.init()
    node = rclpy.create_node("bench_force_logger_sender")
    state_qos, command_qos = qos.STATE_QOS, qos.COMMAND_QOS
    if depth:  # diagnosis: a deeper writer history than the contract's
        state_qos = QoSProfile(depth=depth, reliability=state_qos.reliability,
                               durability=state_qos.durability, history=state_qos.history)
        command_qos = state_qos
    pubs = {
        "/joint_states": node.create_publisher(JointState, "/joint_states", state_qos),
        "/qddleg/wrench": node.create_publisher(WrenchStamped, "/qddleg/wrench", state_qos),
        "/qddleg/controller_heartbeat": node.create_publisher(
            Header, "/qddleg/controller_heartbeat", command_qos),
        "/qddleg/joint_trajectory": node.create_publisher(
            JointTrajectory, "/qddleg/joint_trajectory", command_qos),
    }
    times = [0.002 * i for i in range(20)]
    trajectory = conversions.setpoint_trajectory_to_msg(SetpointTrajectory.from_points(
        times, [(0.3, 1.2 + t) for t in times], [(0.0, 1.0)] * 20, [(0.5, -0.7)] * 20,
        (30.0, 30.0), (0.5, 0.5),
    ))
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not all(
        p.get_subscription_count() for p in pubs.values()
    ):
        rclpy.spin_once(node, timeout_sec=0.05)
    sent = dict.fromkeys(TOPICS, 0)
    period = 1.0 / rate_hz
    start = time.perf_counter()
    k = 0
    max_late = 0.0
    while True:
        target = start + k * period
        now = time.perf_counter()
        if target - start >= duration_s:
            break
        if target > now:
            time.sleep(target - now)
        else:
            max_late = max(max_late, now - target)
        stamp = node.get_clock().now().to_msg()
        state = JointState(name=["rail", "hip", "knee"], position=[0.2, 0.3, 1.2 + 1e-6 * k],
                           velocity=[0.0, 0.1, -0.1], effort=[0.0, 0.5, -0.7])
        state.header.stamp = stamp
        wrench = WrenchStamped()
        wrench.header.stamp = stamp
        wrench.header.frame_id = "ground"
        wrench.wrench.force.z = 6.5
        heartbeat = Header(stamp=stamp)
        pubs["/joint_states"].publish(state)
        pubs["/qddleg/wrench"].publish(wrench)
        pubs["/qddleg/controller_heartbeat"].publish(heartbeat)
        for topic in TOPICS[:3]:
            sent[topic] += 1
        if k % TRAJECTORY_EVERY == 0:
            trajectory.header.stamp = stamp
            pubs["/qddleg/joint_trajectory"].publish(trajectory)
            sent["/qddleg/joint_trajectory"] += 1
        k += 1
    elapsed = time.perf_counter() - start
    late_ms = 1e3 * max_late
    # reliable writers: wait until the logger acknowledged what is still in their history
    acked = all(p.wait_for_all_acked(Duration(seconds=60)) for p in pubs.values())
    print("SENT", " ".join(f"{t}={n}" for t, n in sent.items()), f"elapsed={elapsed:.3f}",
          f"late_ms={late_ms:.1f}", f"acked={int(acked)}", flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def _cpu_s(pid: int) -> float:
    import psutil

    times = psutil.Process(pid).cpu_times()
    return float(times.user + times.system)


def run(duration_s: float, storage: str, rate_hz: float, depth: int = 0) -> dict[str, object]:
    """Run one benchmark; returns the figures."""
    from rosbags.highlevel import AnyReader

    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(101, 200)))
    env["PYTHONUNBUFFERED"] = "1"
    out_dir = Path(tempfile.mkdtemp(prefix="bench_force_logger_"))
    log = open(out_dir / "logger.log", "wb")  # noqa: SIM115 - closed below
    logger = subprocess.Popen(
        [sys.executable, "-m", "qddleg_ros.cli", "force-logger", "--ros-args",
         "-p", f"output_dir:={out_dir}", "-p", f"storage:={storage}",
         "-p", f"topics:=[{','.join(TOPICS)}]"],
        stdout=log, stderr=subprocess.STDOUT, env=env, cwd=REPO, start_new_session=True,
    )
    try:
        time.sleep(2.0)
        cpu0, wall0 = _cpu_s(logger.pid), time.monotonic()
        result = subprocess.run(
            [sys.executable, __file__, "--sender", "--duration", str(duration_s),
             "--rate", str(rate_hz), "--sender-depth", str(depth)],
            capture_output=True, text=True, env=env, cwd=REPO, timeout=duration_s + 120,
        )
        # the logger may still be working through its DDS queues: wait until it is idle
        quiet = 0
        drain_deadline = time.monotonic() + 60
        while quiet < 2 and time.monotonic() < drain_deadline:
            before = _cpu_s(logger.pid)
            time.sleep(0.5)
            quiet = quiet + 1 if _cpu_s(logger.pid) - before < 0.05 else 0
        cpu1, wall1 = _cpu_s(logger.pid), time.monotonic() - 1.0
        line = next((x for x in result.stdout.splitlines() if x.startswith("SENT")), "")
        if not line:
            raise RuntimeError(f"sender failed: {result.stdout}\n{result.stderr}")
        fields = dict(item.split("=") for item in line.split()[1:])
        elapsed = float(fields.pop("elapsed"))
        late_ms = float(fields.pop("late_ms"))
        fields.pop("acked")
        sent = {topic: int(fields[topic]) for topic in TOPICS}
    finally:
        logger.send_signal(signal.SIGTERM)
        try:
            logger.wait(60)
        except subprocess.TimeoutExpired:
            logger.kill()
            logger.wait(5)
        log.close()
    bag = next(p for p in out_dir.iterdir() if p.is_dir())
    recorded = dict.fromkeys(TOPICS, 0)
    with AnyReader([bag]) as reader:
        for connection in reader.connections:
            recorded[connection.topic] = recorded.get(connection.topic, 0) + connection.msgcount
    size = sum(p.stat().st_size for p in bag.iterdir() if p.is_file())
    return {
        "storage": storage,
        "duration_s": elapsed,
        "sent": sent,
        "recorded": recorded,
        "logger_cpu_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "bytes_per_s": size / elapsed,
        "bag": str(bag),
        "logger_exit": logger.returncode,
        "sender_max_late_ms": late_ms,
        "load_average": os.getloadavg(),
    }


def main(argv: list[str] | None = None) -> int:
    """Benchmark entry (``bench/run_all.py`` calls it without arguments: 60 s, MCAP)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of streaming")
    parser.add_argument("--rate", type=float, default=1000.0, help="Hz per stream")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    parser.add_argument("--sender", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--sender-depth", type=int, default=0,
                        help="writer history depth of the sender (default: contract QoS, "
                        "1000)")
    args = parser.parse_args([] if argv is None else argv)
    if args.sender:
        return sender(args.duration, args.rate, args.sender_depth)
    figures = run(args.duration, args.storage, args.rate, args.sender_depth)
    print(f"force_logger, {figures['storage']}, {figures['duration_s']:.1f} s of streaming "
          f"at {args.rate:.0f} Hz (trajectories {args.rate / TRAJECTORY_EVERY:g} Hz), sender "
          "history depth "
          f"{args.sender_depth or 'of the contract QoS'}")
    print(f"{'topic':<30}{'sent':>10}{'recorded':>10}{'lost':>8}")
    sent, recorded = figures["sent"], figures["recorded"]
    assert isinstance(sent, dict) and isinstance(recorded, dict)
    for topic in TOPICS:
        print(f"{topic:<30}{sent[topic]:>10}{recorded.get(topic, 0):>10}"
              f"{sent[topic] - recorded.get(topic, 0):>8}")
    print(f"logger CPU share: {figures['logger_cpu_pct']:.1f} % of one core")
    print(f"bag size rate:    {figures['bytes_per_s'] / 1e3:.1f} kB/s")
    from qddleg_msgs_py import qos

    print(f"sender's worst lag behind its 1 kHz schedule: {figures['sender_max_late_ms']:.1f} ms "
          "(it then sends the backlog in a burst; bursts beyond the writers' "
          f"{qos.STATE_QOS.depth}-sample STATE_QOS history overwrite unacknowledged samples)")
    load = figures["load_average"]
    assert isinstance(load, tuple)
    print(f"machine load average (1/5/15 min) at the end: {load[0]:.1f} {load[1]:.1f} "
          f"{load[2]:.1f} on {os.cpu_count()} cores")
    print(f"bag: {figures['bag']} (logger exit code {figures['logger_exit']})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
