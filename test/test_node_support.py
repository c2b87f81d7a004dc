"""node_support: the paced loop shared by the bridge and the controller, parameter checks."""

from __future__ import annotations

import time

from qddleg_ros.node_support import ParameterSpec, run_paced_loop


def test_paced_loop_keeps_absolute_deadlines_and_stops_on_request() -> None:
    stamps: list[float] = []
    started = time.monotonic()

    def step() -> None:
        stamps.append(time.monotonic())

    run_paced_loop(0.005, step, lambda: time.monotonic() - started < 0.2, False,
                   on_overrun=lambda: None, on_error=lambda error: True)
    # 0.2 s at 5 ms: ~40 steps; absolute deadlines do not drift with the step's own cost
    assert 30 <= len(stamps) <= 41
    assert abs((stamps[-1] - stamps[0]) - (len(stamps) - 1) * 0.005) < 0.02


def test_paced_loop_counts_overruns_and_hands_errors_over() -> None:
    overruns: list[int] = []
    errors: list[Exception] = []
    calls = {"n": 0}

    def step() -> None:
        calls["n"] += 1
        if calls["n"] == 2:
            time.sleep(0.03)  # more than five 2 ms periods late: one overrun, re-synchronised
        if calls["n"] == 4:
            raise RuntimeError("boom")

    run_paced_loop(0.002, step, lambda: calls["n"] < 6, False,
                   on_overrun=lambda: overruns.append(1),
                   on_error=lambda error: errors.append(error) or False)
    assert calls["n"] == 6  # the error did not end the loop (on_error returned False)
    assert len(overruns) == 1
    assert [str(e) for e in errors] == ["boom"]

    stopped = {"n": 0}

    def failing() -> None:
        stopped["n"] += 1
        raise RuntimeError("context gone")

    run_paced_loop(0.001, failing, lambda: True, False, on_overrun=lambda: None,
                   on_error=lambda error: True)
    assert stopped["n"] == 1  # on_error returned True: the loop ended


def test_parameter_spec_checks_ranges_types_and_choices() -> None:
    gain = ParameterSpec("kp", 1.0, "gain", 0.0, 10.0)
    assert gain.check(5.0) is None
    assert "below its minimum" in (gain.check(-1.0) or "")
    assert "finite" in (gain.check(float("nan")) or "")
    assert "number" in (gain.check("x") or "")
    mode = ParameterSpec("mode", "effort", "mode", choices=("effort", "impedance"))
    assert mode.check("impedance") is None and "not one of" in (mode.check("torque") or "")
    gains = ParameterSpec("kd", [0.5, 0.5], "gains", 0.0, 1.0)
    assert "above its maximum" in (gains.check([0.5, 2.0]) or "")


def test_abandoned_teardown_exits_with_the_nodes_code_and_leaves_the_stacks() -> None:
    import subprocess
    import sys

    for code in (0, 1):
        result = subprocess.run(
            [sys.executable, "-c",
             "import qddleg_ros.node_support as s; "
             f"s._abandon_teardown({code}); print('not here')"],
            capture_output=True, text=True, timeout=60,
        )
        assert result.returncode == code
        assert "exiting anyway" in result.stderr and "Thread" in result.stderr
        assert "not here" not in result.stdout


class _FailingExecutor:
    """An executor whose take fails the way rclpy's does while a signal shuts it down."""

    def __init__(self, on_failure=None) -> None:
        self.calls = 0
        self._on_failure = on_failure

    def spin_once(self, timeout_sec=None) -> None:
        self.calls += 1
        if self._on_failure is not None:
            self._on_failure()
        raise RuntimeError("Unable to convert call argument '0' to Python object")


class _Logger:
    def __init__(self) -> None:
        self.errors: list[str] = []

    def error(self, text: str, **_: object) -> None:
        self.errors.append(text)


def test_a_failure_inside_the_executor_during_a_shutdown_is_a_clean_stop(monkeypatch) -> None:
    """The take that fails while the signal thread shuts the context down (seen on the bridge
    as exit code 1 after a clean jump) ends the spin as a shutdown; the same failure with the
    context alive is logged and the node spins on."""
    import threading

    import pytest
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException

    from qddleg_ros import node_support

    context = Context()
    rclpy.init(context=context)
    # the spin checks the default context; here it is this test's own
    monkeypatch.setattr(rclpy, "ok", lambda context_=None: context.ok())
    try:
        logger = _Logger()
        node_support.spin_once_through_shutdown(_FailingExecutor(), 0.0, logger)
        assert len(logger.errors) == 1 and "Unable to convert" in logger.errors[0]
        assert context.ok()

        def shut_down_soon() -> None:
            threading.Timer(0.05, context.try_shutdown).start()

        started = time.monotonic()
        with pytest.raises(ExternalShutdownException):
            node_support.spin_once_through_shutdown(
                _FailingExecutor(shut_down_soon), 0.0, logger)
        assert time.monotonic() - started < node_support.SHUTDOWN_GRACE_S
        assert len(logger.errors) == 1  # a shutdown is no error
    finally:
        context.try_shutdown()


def test_a_node_whose_launcher_died_sends_itself_one_sigterm() -> None:
    """The housekeeping check: nothing while the parent is the named launcher, nothing without
    a launcher, one SIGTERM (rclpy's own shutdown path) once the parent is someone else."""
    import os
    import subprocess
    import sys

    from qddleg_ros.node_support import launcher_pid, stop_if_launcher_died

    assert launcher_pid({"QDDLEG_PARENT_PID": "123"}) == 123
    assert launcher_pid({"QDDLEG_PARENT_PID": "x"}) is None and launcher_pid({}) is None
    assert stop_if_launcher_died(None) is False
    assert stop_if_launcher_died(os.getppid()) is False
    script = (
        "import os, signal, sys\n"
        "from qddleg_ros.node_support import stop_if_launcher_died\n"
        "signal.signal(signal.SIGTERM, lambda *_: sys.exit(42))\n"
        "stop_if_launcher_died(os.getppid() + 1)\n"
        "signal.pause()\n"
    )
    completed = subprocess.run([sys.executable, "-c", script], timeout=30)
    assert completed.returncode == 42


_ORPHAN_CHILD = r"""
import ctypes, mmap, os, sys, threading, time
port, phase_file = int(sys.argv[1]), sys.argv[2]
path = f"/dev/shm/fastrtps_port{port}"
ready = threading.Event()

def listener():
    # named as Fast DDS names its shared-memory listener threads
    ctypes.CDLL(None).prctl(15, f"dds.shm.{port}".encode(), 0, 0, 0)  # PR_SET_NAME
    ready.set()
    time.sleep(60)

threading.Thread(target=listener, daemon=True).start()
ready.wait()
with open(path, "wb") as handle:
    handle.truncate(4096)
fd = os.open(path, os.O_RDWR)
segment = mmap.mmap(fd, 4096)  # the listener's mapping
open(phase_file, "w").write("mapped")
while open(phase_file).read() != "recreate":
    time.sleep(0.01)
os.unlink(path)  # another process re-creates the segment: ours is now the deleted one
with open(path, "wb") as handle:
    handle.truncate(4096)
open(phase_file, "w").write("orphaned")
time.sleep(60)
"""


def test_an_orphaned_shared_memory_port_is_found_in_proc(tmp_path):
    """The check reads /proc as it is: a process with a dds.shm.<port> thread whose segment of
    that port is mapped only as deleted (the restarted controller that received nothing)."""
    import os
    import subprocess
    import sys

    from qddleg_ros.node_support import orphaned_shared_memory_ports

    port = 40000 + os.getpid() % 20000
    phase = tmp_path / "phase"
    phase.write_text("")
    child = subprocess.Popen([sys.executable, "-c", _ORPHAN_CHILD, str(port), str(phase)])
    try:
        deadline = time.monotonic() + 10.0
        while phase.read_text() != "mapped" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert orphaned_shared_memory_ports(child.pid) == []  # mapped and live: fine
        phase.write_text("recreate")
        while phase.read_text() != "orphaned" and time.monotonic() < deadline:
            time.sleep(0.01)
        assert orphaned_shared_memory_ports(child.pid) == [port]
        assert orphaned_shared_memory_ports() == []  # this process: no such port
    finally:
        child.kill()
        child.wait()
        with __import__("contextlib").suppress(FileNotFoundError):
            os.unlink(f"/dev/shm/fastrtps_port{port}")


def _node_deaf_at_first_starts(monkeypatch, marker, deaf_starts: int, afterwards: str) -> None:
    """Every node bringup starts is a script that counts its starts in ``marker``, exits
    MIDDLEWARE_DEAF_EXIT_CODE at the first ``deaf_starts`` and then runs ``afterwards``."""
    import sys

    from qddleg_ros.node_support import MIDDLEWARE_DEAF_EXIT_CODE
    from qddleg_ros.tools import bringup

    script = (
        "import pathlib, sys, time\n"
        f"p = pathlib.Path({str(marker)!r}); n = len(p.read_text()) if p.exists() else 0\n"
        "p.write_text('x' * (n + 1))\n"
        f"sys.exit({MIDDLEWARE_DEAF_EXIT_CODE}) if n < {deaf_starts} else {afterwards}\n"
    )
    monkeypatch.setattr(bringup.NodeSpec, "argv", lambda self: [sys.executable, "-c", script])


def test_bringup_starts_a_node_anew_that_exited_deaf(tmp_path, monkeypatch):
    """A node exiting MIDDLEWARE_DEAF_EXIT_CODE is started again and not reported as exited;
    any other exit is reported."""
    from qddleg_ros.tools import bringup

    marker = tmp_path / "starts"
    _node_deaf_at_first_starts(monkeypatch, marker, deaf_starts=1,
                               afterwards="(time.sleep(0.5), sys.exit(3))")
    processes = bringup.ProcessSet([bringup.NodeSpec("controller", "controller", None)],
                                   echo=None)
    processes.start()
    try:
        deadline = time.monotonic() + 20.0
        seen: dict[str, int] = {}
        while not seen and time.monotonic() < deadline:
            seen = processes.exited()
            time.sleep(0.05)
        assert seen == {"controller": 3}  # the second start's own exit, reported
        assert marker.read_text() == "xx"  # started twice
        assert processes.respawns == {"controller": 1}
        assert any("started anew" in line for line in processes.lines)
    finally:
        processes.stop()


def test_bringup_starts_a_deaf_node_anew_while_nobody_polls(tmp_path, monkeypatch):
    """The respawn does not wait for a poll of exited(): a tool blocked in a service call on
    the deaf node (which the CI once ran into for 60 s) gets the new node meanwhile."""
    from qddleg_ros.tools import bringup

    marker = tmp_path / "starts"
    _node_deaf_at_first_starts(monkeypatch, marker, deaf_starts=2, afterwards="time.sleep(30)")
    processes = bringup.ProcessSet([bringup.NodeSpec("optimiser", "optimiser", None)],
                                   echo=None)
    processes.start()
    try:
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not (
            marker.exists() and marker.read_text() == "xxx"
        ):
            time.sleep(0.05)  # no call of processes.exited() here
        assert marker.exists() and marker.read_text() == "xxx"  # started three times
        assert processes.respawns == {"optimiser": 2}
        assert processes.processes["optimiser"].poll() is None  # the third one runs
        assert processes.exited() == {}
    finally:
        processes.stop()
    assert processes.respawns == {"optimiser": 2}  # the stop's own exit is not respawned


def test_the_teardown_puts_every_thread_back_to_normal_scheduling():
    import os
    import threading

    import pytest

    from qddleg_ros.node_support import normal_scheduling_for_all_threads

    ready, done = threading.Event(), threading.Event()
    native: list[int] = []

    def worker() -> None:
        native.append(threading.get_native_id())
        ready.set()
        done.wait(10.0)

    thread = threading.Thread(target=worker, daemon=True)
    thread.start()
    ready.wait(5.0)
    try:
        os.sched_setscheduler(native[0], os.SCHED_FIFO, os.sched_param(1))
    except PermissionError:
        done.set()
        pytest.skip("SCHED_FIFO is not permitted here")
    try:
        assert normal_scheduling_for_all_threads() >= 1
        assert os.sched_getscheduler(native[0]) == os.SCHED_OTHER
    finally:
        done.set()
        thread.join(5.0)


def test_a_node_whose_constructor_fails_unexpectedly_exits_1_with_its_traceback() -> None:
    """An unexpected exception (not a ValueError of bad parameters) in the node's constructor:
    its traceback on stderr and exit code 1 (it was lost in the teardown's os._exit: 0)."""
    import subprocess
    import sys

    from conftest import ros_env

    result = subprocess.run(
        [sys.executable, "-c",
         "import sys, qddleg_ros.node_support as s\n"
         "def build():\n"
         "    raise RuntimeError('the wiring is broken')\n"
         "s.run_node(build, ['qddleg-test'])\n"
         "print('not here')\n"],
        capture_output=True, text=True, timeout=60, env=ros_env(),
    )
    assert result.returncode == 1, (result.returncode, result.stderr)
    assert "RuntimeError: the wiring is broken" in result.stderr, result.stderr
    assert "node failed: unexpected error" in result.stderr
    assert "not here" not in result.stdout
