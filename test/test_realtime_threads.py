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


def _middleware(pid: int) -> list[tuple[str, int, int]]:
    return [t for t in _threads(pid).values() if t[0].startswith("dds.")]


def test_middleware_threads_run_fifo_once_controller_and_bridge_are_connected(start_node):
    """Executor threads at SCHED_FIFO from the start; the middleware threads only once the
    node is connected both ways (raised through its own discovery, a restarted controller
    came up deaf in 4 of 21 restarts)."""
    controller = start_node(
        "controller", "--ros-args", "--params-file", str(config_path("controller.yaml")),
        "-p", f"leg_description:={config_path('leg_knee_extensor.yaml')}",
    )
    assert wait_for(lambda: "executor thread runs SCHED_FIFO 20" in controller.output()
                    or "cannot use SCHED_FIFO" in controller.output(), 30.0), controller.output()
    if "cannot use SCHED_FIFO" in controller.output():
        pytest.skip("SCHED_FIFO is not permitted here")
    assert wait_for(lambda: "controller: leg" in controller.output(), 30.0)
    alone = _middleware(controller.process.pid)
    assert len(alone) >= 4 and all(t[1] == os.SCHED_OTHER for t in alone), alone
    assert "middleware threads run" not in controller.output()

    bridge = start_node(
        "sim-bridge", "--ros-args", "-p", "backend:=fake", "-p", "timing:=realtime",
        "-p", "realtime_priority:=50",
    )
    assert wait_for(lambda: "stepping thread runs SCHED_FIFO 50" in bridge.output(), 30.0), (
        bridge.output())
    _check(controller, "middleware threads run SCHED_FIFO 20", 20, 20)
    threads = _check(bridge, "middleware threads run SCHED_FIFO 40", 40, 40)
    assert sum(1 for _, policy, priority in threads.values()
               if (policy, priority) == (os.SCHED_FIFO, 50)) == 1  # the stepping thread only
