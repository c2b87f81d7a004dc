"""The jump tool's wait for the recorder, without ROS: a stand-in monitor fed statuses."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import pytest

from qddleg_ros.tools.jump import JumpError, Monitor, wait_for_recorder_streams


class _Monitor:
    """The attributes wait_for_recorder_streams reads, and Monitor's own wait."""

    wait = Monitor.wait

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.recorder_status: dict[str, str] = {}
        self.recorder_status_count = 0

    def receive(self, **status: str) -> None:
        with self.lock:
            self.recorder_status = status
            self.recorder_status_count += 1


class _Processes:
    specs = [SimpleNamespace(subcommand="force-logger")]

    def exited(self) -> dict[str, int]:
        return {}


def _later(action, delay_s: float = 0.1) -> threading.Timer:
    timer = threading.Timer(delay_s, action)
    timer.start()
    return timer


def test_the_wait_ends_on_a_fresh_status_with_both_streams_written() -> None:
    monitor = _Monitor()
    both = "/leg1/joint_states:9,/leg1/qddleg/wrench:3"
    monitor.receive(recording="True", written_per_topic=both)  # before the wait: not counted
    _later(lambda: monitor.receive(recording="True", written_per_topic=both), delay_s=0.2)
    started = time.monotonic()
    wait_for_recorder_streams(monitor, _Processes(), 5.0)
    assert time.monotonic() - started >= 0.15  # it waited for the fresh one
    assert monitor.recorder_status_count == 2


def test_the_wait_ends_when_the_logger_does_not_record() -> None:
    monitor = _Monitor()
    _later(lambda: monitor.receive(recording="False", written_per_topic=""))
    wait_for_recorder_streams(monitor, _Processes(), 5.0)


def test_a_timeout_says_what_the_recorder_reported() -> None:
    monitor = _Monitor()
    _later(lambda: monitor.receive(recording="True", written_per_topic="/joint_states:40"))
    with pytest.raises(JumpError) as raised:
        wait_for_recorder_streams(monitor, _Processes(), 0.5)
    assert "1 recorder statuses received meanwhile" in str(raised.value)
    assert "written_per_topic=/joint_states:40" in str(raised.value)  # the wrench is missing
    silent = _Monitor()
    with pytest.raises(JumpError, match="0 recorder statuses received meanwhile"):
        wait_for_recorder_streams(silent, _Processes(), 0.3)
