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
