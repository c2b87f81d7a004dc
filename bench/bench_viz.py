"""CPU of the live view: ``qddleg bringup sim --viz`` jumping, per process, with and without a
Foxglove client watching.

The set (optimiser, sim-bridge, controller, force-logger, viz; realtime, 1 kHz states and
wrench) is started as a user starts it; ``/qddleg/optimise`` + ``/qddleg/jump`` are called
every 4 s (as bench_cpu.py's "jumping"); after a warm-up the CPU time of each node process
(user + system, all threads, /proc) is taken over a window of wall time. Scenarios:

* ``no viz``: the set without the live view (the reference);
* ``viz, no client``: the view runs, nobody connected (it subscribes only to the latched
  topics);
* ``viz, client``: a Foxglove client (test/foxglove_client.py) subscribed to every channel
  the shipped layout shows and the raw streams (joint states, wrench, transforms, arrow,
  tracking, ...), at the default rates (transforms 60 Hz, streams 250 Hz);
* ``client, 1 kHz``: the same with ``stream_rate_hz`` 1000 (every state and wrench sent).

Figures are percent of one core, median (min - max) of ``--repeats`` runs.

Run: ``.venv/bin/python bench/bench_viz.py [--seconds 10] [--repeats 2]``
"""

from __future__ import annotations

import argparse
import os
import random
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "bench"))
sys.path.insert(0, str(REPO / "test"))

from bench_cpu import _caller, _node_pids, _stop_bringup, cpu_percent_over  # noqa: E402

NODES = ("optimiser", "sim-bridge", "controller", "force-logger", "viz")
CLIENT_TOPICS = ["/joint_states", "/qddleg/wrench", "/tf", "/qddleg/viz/ground_force",
                 "/qddleg/viz/tracking", "/robot_description", "/qddleg/controller_state",
                 "/qddleg/jump_metrics", "/qddleg/jump_plan", "/qddleg/jump_plan_info",
                 "/qddleg/joint_trajectory", "/diagnostics"]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])



def measure(seconds: float, viz: bool, client: bool, out: Path,
            stream_rate_hz: float | None = None) -> tuple[dict[str, float], int]:
    """Percent of one core per node over ``seconds``; and the messages the client got."""
    from foxglove_client import FoxgloveClient

    python = str(REPO / ".venv" / "bin" / "python")
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(101, 200))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    argv = [python, "-m", "qddleg_ros.cli", "bringup", "sim", "--set",
            f"force-logger:output_dir:={out}"]
    if viz:
        argv += ["--viz", "--set", f"viz:port:={port}"]
        if stream_rate_hz is not None:
            argv += ["--set", f"viz:stream_rate_hz:={stream_rate_hz}"]
    bringup = subprocess.Popen(argv, cwd=REPO, env=env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.STDOUT, start_new_session=True)
    stop = threading.Event()
    caller = None
    watcher = FoxgloveClient(port, CLIENT_TOPICS) if client else None
    try:
        if watcher is not None:
            watcher.__enter__()
        time.sleep(12.0)
        pids = _node_pids(bringup, NODES)
        caller = threading.Thread(target=_caller, args=(python, env, stop, 4.0), daemon=True)
        caller.start()
        time.sleep(2.0)
        got_before = sum(len(v) for v in watcher.received.messages.values()) if watcher else 0
        cpu = cpu_percent_over(pids, seconds)
        got = (sum(len(v) for v in watcher.received.messages.values()) - got_before
               if watcher else 0)
        return cpu, got
    finally:
        stop.set()
        if watcher is not None:
            watcher.__exit__()
        if caller is not None:
            caller.join(timeout=60)
        _stop_bringup(bringup)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    out = Path("/tmp") / f"qddleg-bench-viz-{os.getpid()}"
    print(f"bench_viz: {args.repeats} x {args.seconds:g} s per scenario, jumping every 4 s; "
          f"load average {os.getloadavg()[0]:.2f}")
    scenarios = (("no viz", False, False, None), ("viz, no client", True, False, None),
                 ("viz, client", True, True, None), ("client, 1 kHz", True, True, 1000.0))
    results = {}
    for label, viz, client, rate in scenarios:
        results[label] = [measure(args.seconds, viz, client, out, rate)
                          for _ in range(args.repeats)]
    width = 16
    print(f"\n% of one core, median (min - max) of {args.repeats} runs")
    print(f"  {'process':<13}" + "".join(f"{label:>{width + 10}}"
                                         for label, *_ in scenarios))
    for node in (*NODES, "total"):
        cells = []
        for label, *_ in scenarios:
            runs = [cpu for cpu, _ in results[label]]
            values = [sum(r.values()) if node == "total" else r.get(node, float("nan"))
                      for r in runs]
            if all(v != v for v in values):
                cells.append(f"{'-':>{width + 10}}")
                continue
            cell = (f"{statistics.median(values):.1f} ({min(values):.1f} - "
                    f"{max(values):.1f})")
            cells.append(f"{cell:>{width + 10}}")
        print(f"  {node:<13}" + "".join(cells))
    for label in ("viz, client", "client, 1 kHz"):
        rates = [got / args.seconds for _, got in results[label]]
        print(f"{label}: the client received {statistics.median(rates):.0f} messages/s "
              "(median)")


if __name__ == "__main__":
    main()
