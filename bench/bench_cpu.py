"""CPU of the realtime stack per process: ``qddleg bringup sim`` standing still, and jumping.

The set (optimiser, sim-bridge, controller, force-logger; realtime, 1 kHz states and wrench,
recording) is started as a user starts it; after a warm-up the CPU time of each node process
(user + system, all its threads, from /proc) is taken over a window of wall time:

* standing: the leg holds the stand pose (the controller enabled itself), the logger records;
* jumping: the same window with ``/qddleg/optimise`` + ``/qddleg/jump`` called every 4 s.

Figures are percent of one core; the budget of the issue is 100 % for the whole set. Each
scenario is measured ``--repeats`` times (the machine's other work moves the figures by a few
per cent) and the median is printed beside the minimum and maximum.

Run: ``.venv/bin/python bench/bench_cpu.py [--seconds 10] [--repeats 3] [--repo PATH]``
(``--repo`` measures another checkout with its own ``.venv``, e.g. an older commit in a git
worktree, for a before/after comparison in one run).
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
NODES = ("optimiser", "sim-bridge", "controller", "force-logger")


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process (all threads)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _node_pids(bringup: subprocess.Popen[bytes],
               nodes: tuple[str, ...] = NODES) -> dict[str, int]:
    """The node processes under a bringup process, by subcommand."""
    pids: dict[str, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if ppid != bringup.pid:
            continue
        words = [w.decode(errors="replace") for w in cmdline]
        for node in nodes:
            if node in words:
                pids[node] = int(entry.name)
    return pids


def _stop_bringup(bringup: subprocess.Popen[bytes]) -> None:
    """SIGINT to the bringup's process group, SIGKILL after 30 s."""
    os.killpg(bringup.pid, signal.SIGINT)
    try:
        bringup.wait(30)
    except subprocess.TimeoutExpired:
        os.killpg(bringup.pid, signal.SIGKILL)


def _caller(python: str, env: dict[str, str], stop: threading.Event, period_s: float) -> None:
    """Optimise and jump every ``period_s`` until ``stop``."""
    while not stop.is_set():
        for service in ("optimise", "jump"):
            subprocess.run([python, "-m", "qddleg_ros.cli", "call", service, "--timeout", "20"],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           timeout=60, check=False)
        stop.wait(period_s)


def measure(repo: Path, seconds: float, jumping: bool, out: Path) -> dict[str, float]:
    """Percent of one core per node over ``seconds`` (after a warm-up)."""
    python = str(repo / ".venv" / "bin" / "python")
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(101, 200))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out.mkdir(parents=True, exist_ok=True)
    bringup = subprocess.Popen(
        [python, "-m", "qddleg_ros.cli", "bringup", "sim", "--set",
         f"force-logger:output_dir:={out}"],
        cwd=repo, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    stop = threading.Event()
    caller = None
    try:
        time.sleep(12.0)  # discovery, the controller's enable, the first bag chunks
        pids = _node_pids(bringup)
        if jumping:
            caller = threading.Thread(target=_caller, args=(python, env, stop, 4.0), daemon=True)
            caller.start()
            time.sleep(2.0)
        return cpu_percent_over(pids, seconds)
    finally:
        stop.set()
        if caller is not None:
            caller.join(timeout=60)
        _stop_bringup(bringup)


def cpu_percent_over(pids: dict[str, int], seconds: float) -> dict[str, float]:
    """Each process's CPU over the next ``seconds`` (% of one core)."""
    before = {node: _cpu_s(pid) for node, pid in pids.items()}
    started = time.monotonic()
    time.sleep(seconds)
    elapsed = time.monotonic() - started
    after = {node: _cpu_s(pid) for node, pid in pids.items()}
    return {node: 100.0 * (after[node] - before[node]) / elapsed for node in pids}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--repo", type=Path, default=REPO, help="the checkout to measure")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    out = Path("/tmp") / f"qddleg-bench-cpu-{os.getpid()}"
    print(f"bench_cpu: {args.repo} ({args.repeats} x {args.seconds:g} s per scenario); "
          f"load average {os.getloadavg()[0]:.2f}")
    for scenario, jumping in (("standing", False), ("jumping", True)):
        runs = [measure(args.repo, args.seconds, jumping, out) for _ in range(args.repeats)]
        print(f"\n{scenario}: % of one core, median (min - max) of {len(runs)} runs")
        totals = [sum(run.values()) for run in runs]
        for node in NODES:
            values = [run.get(node, float("nan")) for run in runs]
            print(f"  {node:<13} {statistics.median(values):6.1f}  "
                  f"({min(values):.1f} - {max(values):.1f})")
        print(f"  {'total':<13} {statistics.median(totals):6.1f}  "
              f"({min(totals):.1f} - {max(totals):.1f})   budget 100.0")


if __name__ == "__main__":
    main()
