"""Shared test fixtures: an isolated ROS environment per run, node processes, waiting helpers.

Every ROS process a test starts runs with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and a
``ROS_DOMAIN_ID`` chosen for this test run, so concurrent runs on one machine never cross-talk.
"""

from __future__ import annotations

import contextlib
import os
import random
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
CONFIG = REPO / "config"

# Per-run isolation: set before anything imports rclpy.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
os.environ.setdefault("MPLBACKEND", "Agg")
# One BLAS thread: on this shared 2-core machine OpenBLAS's spin-waiting threads made a
# scipy SLSQP solve 20-40x slower (0.8 s vs 15-31 s) while other test runs were active.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.pop("ROS_STATIC_PEERS", None)


def ros_env(**extra: str) -> dict[str, str]:
    """Environment for a child ROS process of this test run."""
    env = dict(os.environ)
    env.update(extra)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def wait_for(predicate: Callable[[], bool], timeout_s: float, period_s: float = 0.02) -> bool:
    """Poll ``predicate`` until true or ``timeout_s`` passes; returns its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return bool(predicate())


class NodeProcess:
    """A node started as a separate process (``python -m qddleg_ros.cli <subcommand> ...``)."""

    def __init__(self, subcommand: str, *args: str, log_path: Path) -> None:
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "qddleg_ros.cli", subcommand, *args],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=ros_env(),
            cwd=REPO,
            start_new_session=True,
        )

    def output(self) -> str:
        """Everything the process printed so far."""
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        """Whether the process still runs."""
        return self.process.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 10.0) -> int:
        """Signal the process and wait; kill it if it does not exit in time."""
        if self.alive():
            self.process.send_signal(sig)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(5)
        self._log.close()
        return int(self.process.returncode)


def run_node_processes() -> dict[int, str]:
    """The live qddleg processes of this test run (its ``ROS_DOMAIN_ID``): pid -> command."""
    domain = f"ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}".encode()
    found: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            command = (entry / "cmdline").read_bytes()
            if b"qddleg" not in command:
                continue
            if (entry / "stat").read_text().rsplit(")", 1)[1].split()[0] == "Z":
                continue  # exited, not yet reaped by its parent
            if domain not in (entry / "environ").read_bytes().split(b"\0"):
                continue
        except OSError:  # gone meanwhile, or not ours to read
            continue
        found[int(entry.name)] = command.replace(b"\0", b" ").decode(errors="replace").strip()
    return found


@pytest.fixture(autouse=True)
def no_node_left_behind() -> Iterator[None]:
    """A test that leaves a node of its own running fails itself, and the node is killed.

    One leftover node once disturbed every later test of a CI run: a lockstep controller that
    kept answering states, holding other tests' bridges and double-serving their services.
    Before the kill the node gets SIGUSR2 (``faulthandler``: its thread stacks go to its log).
    Processes that were running before the test (module fixtures, other runs) are left alone.
    """
    before = set(run_node_processes())
    yield
    deadline = time.monotonic() + 5.0
    left = {pid: cmd for pid, cmd in run_node_processes().items() if pid not in before}
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = {pid: cmd for pid, cmd in run_node_processes().items() if pid not in before}
    if not left:
        return
    for pid in left:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGUSR2)
    time.sleep(0.5)
    for pid in left:
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    pytest.fail(
        "node processes still running 5 s after the test (stacks sent to their logs, then "
        "killed): " + "; ".join(f"{pid}: {cmd}" for pid, cmd in left.items()),
        pytrace=False,
    )


@pytest.fixture
def start_node(tmp_path: Path) -> Iterator[Callable[..., NodeProcess]]:
    """Start node processes; all are stopped at teardown."""
    started: list[NodeProcess] = []

    def _start(subcommand: str, *args: str) -> NodeProcess:
        node = NodeProcess(
            subcommand, *args, log_path=tmp_path / f"{subcommand}-{len(started)}.log"
        )
        started.append(node)
        return node

    yield _start
    for node in reversed(started):
        node.stop()


@pytest.fixture
def ros_node() -> Iterator[object]:
    """An rclpy node in this test process, in its own context, for clients and probes."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node(
        f"test_probe_{os.getpid()}_{random.randint(0, 99999)}", context=context
    )
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)


def spin_until(node: object, predicate: Callable[[], bool], timeout_s: float) -> bool:
    """Spin ``node`` (in its context) until ``predicate`` is true or the timeout passes."""
    from rclpy.executors import SingleThreadedExecutor

    # An executor of the node's own context: rclpy.spin_once's global executor belongs to the
    # default context, which the ros_node fixture never initialises.
    executor = SingleThreadedExecutor(context=node.context)  # type: ignore[attr-defined]
    executor.add_node(node)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
            if predicate():
                return True
        return bool(predicate())
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0.0)
