"""A whole node set for tests that inject faults: the processes of ``qddleg bringup`` and the
monitor of ``qddleg jump`` (streams, controller state, services), plus the helpers they need."""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from qddleg_core.contact import ContactConfig
from qddleg_core.jump_metrics import analyse
from qddleg_core.leg import config_path, load_leg_description
from qddleg_msgs_py import names
from qddleg_msgs_py.conversions import diagnostics_from_msg
from qddleg_ros.node_support import shared_memory_ports
from qddleg_ros.tools.bringup import ProcessSet, node_set
from qddleg_ros.tools.jump import (
    JumpError,
    Monitor,
    request_jump,
    wait_for_command_readers,
    wait_for_recorder_streams,
    wait_for_stand,
)

LEG_PATH = config_path("leg_knee_extensor.yaml")


class Stack:
    """``qddleg bringup sim`` as processes, watched by an in-process monitor node."""

    def __init__(self, out: Path, timing: str, skip: tuple[str, ...] = (),
                 logger_autostart: bool = False,
                 viz: dict[str, Any] | None = None,
                 controller: dict[str, Any] | None = None,
                 namespace: str | None = None) -> None:
        self.out = out
        self.namespace = namespace
        self.timing = timing
        self.leg = load_leg_description(LEG_PATH)
        extra = {
            "force-logger": {"autostart": logger_autostart,
                             "output_dir": str((out / "bags").resolve())},
            "optimiser": {"tau_max": 9.7, "omega_max": 37.0},
            "controller": dict(controller or {}),
        }
        if viz is not None:  # the live view too (qddleg bringup --viz) with these parameters
            extra["viz"] = viz
        specs = node_set("sim", str(LEG_PATH), "impedance", timing, skip=skip, extra=extra,
                         viz=viz is not None, namespace=namespace)
        out.mkdir(parents=True, exist_ok=True)
        self.processes = ProcessSet(specs, echo=None, log_path=out / "nodes.log")
        self.monitor: Monitor | None = None
        self.diagnostics: list[Any] = []

    def __enter__(self) -> Stack:
        self.processes.start()
        self.monitor = Monitor(self.namespace)
        from diagnostic_msgs.msg import DiagnosticArray

        from qddleg_msgs_py import qos

        self.monitor.node.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS_TOPIC, self.diagnostics.append, qos.STATUS_QOS
        )
        self.monitor.wait(lambda: bool(self.monitor.last_controller()), 60.0, "the controller",
                          self.processes)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.monitor is not None:
            self.monitor.close()
        self.codes = self.processes.stop()

    @property
    def mon(self) -> Monitor:
        assert self.monitor is not None
        return self.monitor

    def log(self) -> str:
        path = self.out / "nodes.log"
        return path.read_text(errors="replace")[-6000:] if path.exists() else ""

    def pid(self, name: str) -> int:
        return self.processes.processes[name].pid

    def call(self, service: str, **kwargs: Any) -> Any:
        """``Monitor.call``; a call that fails carries the nodes' log (why did it not answer?)."""
        kwargs.setdefault("processes", self.processes)
        try:
            return self.mon.call(service, **kwargs)
        except JumpError as error:
            raise JumpError(f"{error}\n--- nodes.log (tail) ---\n{self.log()}\n"
                            f"--- shared memory ---\n{self.shared_memory_report()}") from error

    def shared_memory_report(self) -> str:
        """Per process (the nodes, this one): the Fast DDS port segments it maps that are not
        the file now at that path (deleted or re-created since), and the ports it listens on.
        A writer mapping a stale segment sends into nothing; a listener on one hears nothing."""
        pids = {name: process.pid for name, process in self.processes.processes.items()
                if process.poll() is None}
        pids["test"] = os.getpid()
        current: dict[int, int] = {}
        for path in Path("/dev/shm").glob("fastrtps_port*"):
            with contextlib.suppress(OSError, ValueError):
                current[int(path.name[len("fastrtps_port"):])] = path.stat().st_ino
        lines = []
        for name, pid in pids.items():
            listening, mapped = shared_memory_ports(pid)
            stale = [port for port, maps in sorted(mapped.items())
                     if any(deleted or current.get(port) != inode for inode, deleted in maps)]
            lines.append(f"{name} (pid {pid}): listens on {sorted(listening)}, "
                         f"maps stale segments of ports {stale}")
        return "\n".join(lines)

    def restart(self, name: str, ready_text: str, timeout_s: float = 120.0) -> None:
        """Start the killed node ``name`` again and wait until it logs ``ready_text``.

        A SIGKILLed server's endpoints outlive it in discovery for a while: a client's
        ``wait_for_service`` then returns at once, and its request is not for the new node.
        Waiting for the new node's own ready line separates its start-up (imports, NLP build:
        seconds on a loaded machine) from its answer."""
        with self.processes._lock:
            start = len(self.processes.lines)
        self.processes.restart(name)
        prefix = f"[{name}"
        self.mon.wait(
            lambda: any(line.startswith(prefix) and ready_text in line
                        for line in self.processes.lines[start:]),
            timeout_s, f"the restarted {name} to log {ready_text!r}", self.processes,
        )

    def prepare(self) -> None:
        """Optimise (the plan reaches the controller) and stand."""
        if self.timing == "realtime":
            self.call(names.RESET_SERVICE, timeout_s=30.0)
            self.call(names.ENABLE_SERVICE, kind="setbool", data=True, timeout_s=10.0)
        reply = self.call(names.OPTIMISE_SERVICE, timeout_s=120.0)
        assert reply.success, reply.message
        self.mon.wait(lambda: bool(self.mon.last_controller().get("plan_loaded")), 30.0,
                      "the plan", self.processes)
        wait_for_stand(self.mon, self.processes, 60.0)
        # the recorder (if it records) holds states and wrenches, the controller's commands
        # reach every reader: a jump asked for before could be missing from the bag
        wait_for_command_readers(self.mon, self.processes, 30.0)
        wait_for_recorder_streams(self.mon, self.processes, 30.0)

    def jump(self) -> float:
        """Start a jump; returns its push-off start on the bridge's clock."""
        jumps = int(self.mon.last_controller().get("jumps", 0))
        request_jump(self.mon, self.processes, 30.0)
        self.mon.wait(
            lambda: int(self.mon.last_controller().get("jumps", 0)) > jumps
            and self.mon.last_controller().get("push_start") is not None,
            10.0, "the jump to start", self.processes,
        )
        return float(self.mon.last_controller()["push_start"])

    def newest_stamp(self) -> float:
        with self.mon.lock:
            return self.mon.states[-1][0] if self.mon.states else -1.0

    def wait_for_stamp(self, stamp_s: float, timeout_s: float = 20.0) -> None:
        self.mon.wait(lambda: self.newest_stamp() >= stamp_s, timeout_s,
                      f"the bridge's clock to reach {stamp_s:.3f} s", self.processes)

    def wait_phase(self, phases: tuple[str, ...], timeout_s: float = 30.0) -> dict[str, Any]:
        self.mon.wait(lambda: self.mon.last_controller().get("phase") in phases, timeout_s,
                      f"phase {phases}", self.processes)
        return self.mon.last_controller()

    def apex_after(self, push_start_s: float) -> float:
        """The highest rail position in the flight after this push-off (joint states)."""
        with self.mon.lock:
            states = [s for s in self.mon.states if push_start_s <= s[0] <= push_start_s + 1.5]
        return float(max(s[1][0] for s in states))

    def jumps_in_streams(self) -> list[Any]:
        with self.mon.lock:
            states = list(self.mon.states)
            wrenches = list(self.mon.wrenches)
        weight = self.leg.total_mass_kg * 9.81
        return analyse(
            np.array([w[0] for w in wrenches]), np.array([w[2] for w in wrenches]),
            np.array([s[0] for s in states]), np.array([s[1][0] for s in states]),
            np.array([s[2][0] for s in states]),
            config=ContactConfig(push_on_n=1.1 * weight),
        )

    def bridge_status(self, suffix: str = ": commands") -> dict[str, str]:
        for msg in reversed(self.diagnostics):
            for status in diagnostics_from_msg(msg):
                if "bridge" in status.name and status.name.endswith(suffix):
                    return dict(status.values)
        return {}

    def wait_bridge(self, predicate: Any, timeout_s: float, what: str) -> dict[str, str]:
        self.mon.wait(lambda: predicate(self.bridge_status()), timeout_s, what, self.processes)
        return self.bridge_status()


def gone(pids: list[int]) -> list[int]:
    """Of ``pids``, those still alive (zombies count as gone)."""
    alive = []
    for pid in pids:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            continue
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state != "Z":
            alive.append(pid)
    return alive


def wait_gone(pids: list[int], timeout_s: float = 10.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        alive = gone(pids)
        if not alive:
            return []
        time.sleep(0.1)
    return gone(pids)
