"""The real-time path's threads: which run SCHED_FIFO at which priority, read from /proc.

A real-time executor is of no use when the middleware thread that delivers its samples, or a
thread holding a lock the stepping thread needs, can be preempted by ordinary load (with two
CPU burners a controller saw no joint state for 0.25 s and latched "bridge lost")."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from conftest import wait_for

from qddleg_core.leg import config_path

pytestmark = pytest.mark.ros


def _threads(pid: int) -> dict[int, tuple[str, int, int]]:
    """tid -> (name, scheduling policy, priority)."""
    threads = {}
    for task in Path(f"/proc/{pid}/task").iterdir():
        tid = int(task.name)
        try:
            name = (task / "comm").read_text().strip()
            policy, param = os.sched_getscheduler(tid), os.sched_getparam(tid)
            threads[tid] = (name, policy, param.sched_priority)
        except (FileNotFoundError, ProcessLookupError):
            continue
    return threads


def _check(node, marker: str, main_priority: int, dds_priority: int) -> dict:
    assert wait_for(lambda: marker in node.output() or "cannot use SCHED_FIFO" in node.output(),
                    30.0), node.output()
    if "cannot use SCHED_FIFO" in node.output():
        pytest.skip("SCHED_FIFO is not permitted here")
    threads = _threads(node.process.pid)
    main = threads[node.process.pid]
    assert main[1:] == (os.SCHED_FIFO, main_priority), main
    middleware = {tid: t for tid, t in threads.items() if t[0].startswith("dds.")}
    assert len(middleware) >= 4, threads  # shm and udp receivers, events, async writer
    for entry in middleware.values():
        assert entry[1:] == (os.SCHED_FIFO, dds_priority), entry
    return threads


def test_controller_executor_and_middleware_threads_run_fifo(start_node):
    controller = start_node(
        "controller", "--ros-args", "--params-file", str(config_path("controller.yaml")),
        "-p", f"leg_description:={config_path('leg_knee_extensor.yaml')}",
    )
    _check(controller, "middleware threads run SCHED_FIFO 20", 20, 20)


def test_bridge_receives_commands_at_fifo_below_its_stepping_thread(start_node):
    bridge = start_node(
        "sim-bridge", "--ros-args", "-p", "backend:=fake", "-p", "timing:=realtime",
        "-p", "realtime_priority:=50",
    )
    assert wait_for(lambda: "stepping thread runs SCHED_FIFO 50" in bridge.output(), 30.0), (
        bridge.output())
    threads = _check(bridge, "middleware threads run SCHED_FIFO 40", 40, 40)
    assert sum(1 for _, policy, priority in threads.values()
               if (policy, priority) == (os.SCHED_FIFO, 50)) == 1  # the stepping thread only
