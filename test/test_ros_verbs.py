"""``qddleg topic|param|node|service``: the ros2 CLI verbs on the PyPI route (issue 17).

Against running nodes: a foreign rclpy talker the project did not write
(``test/foreign_talker.py``, started as a plain ``python`` process) and a project node (the
force logger). The one-shot verbs run in this process (each call its own rclpy context, as
each ``qddleg`` command is its own process); ``hz`` and one ``param set`` run as the real
``qddleg`` command, stopped with Ctrl-C like a user does.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import REPO, NodeProcess, ros_env

from qddleg_ros import cli
from qddleg_ros.tools.topic import BandwidthStatistics, RateStatistics, format_rate

TALKER_RATE_HZ = 20.0


def _stop(process: subprocess.Popen[bytes]) -> None:
    process.send_signal(signal.SIGINT)
    try:
        process.wait(10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(5)


@pytest.fixture
def talker(tmp_path: Path) -> Iterator[subprocess.Popen[bytes]]:
    """The foreign talker (plain rclpy), a ``python`` process of its own."""
    with open(tmp_path / "talker.log", "wb") as log:
        process = subprocess.Popen(
            [sys.executable, str(REPO / "test" / "foreign_talker.py"), "--ros-args", "-p",
             f"rate_hz:={TALKER_RATE_HZ}"],
            stdout=log, stderr=subprocess.STDOUT, env=ros_env(), cwd=tmp_path,
            start_new_session=True,
        )
        try:
            yield process
        finally:
            _stop(process)


@pytest.fixture
def logger(tmp_path: Path) -> Iterator[NodeProcess]:
    """A project node: the force logger, not recording."""
    node = NodeProcess("force-logger", "--ros-args", "-p", f"output_dir:={tmp_path}",
                       "-p", "autostart:=false", log_path=tmp_path / "logger.log")
    try:
        yield node
    finally:
        node.stop()


def qddleg(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """Run ``qddleg ARGV`` in this process: (exit code, stdout, stderr)."""
    capsys.readouterr()
    if "--help" not in argv and "--spin-time" not in argv:
        # the verbs wait for their topic or node themselves, and every listing is repeated
        # until complete (until): a short discovery wait keeps the module's time down
        argv = (*argv, "--spin-time", "0.2")
    if argv[0] == "param" and "--help" not in argv and "--timeout" not in argv:
        argv = (*argv, "--timeout", "20")  # a loaded machine: discovery may take seconds
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def until(capsys: pytest.CaptureFixture[str], check, *argv: str,
          timeout_s: float = 20.0) -> tuple[int, str, str]:
    """Repeat ``qddleg ARGV`` until ``check(out)`` (the nodes may still be starting)."""
    deadline = time.monotonic() + timeout_s
    while True:
        code, out, err = qddleg(capsys, *argv)
        if check(out) or time.monotonic() > deadline:
            return code, out, err


# --- ROS-free statistics against numpy -------------------------------------------------


def test_rate_statistics_match_numpy_over_the_window() -> None:
    rng = np.random.default_rng(3)
    arrivals_ns = np.cumsum(rng.uniform(0.03e9, 0.07e9, size=60)).astype(np.int64)
    stats = RateStatistics(window=25)
    for t in arrivals_ns:
        stats.add(int(t))
    deltas = np.diff(arrivals_ns)[-25:]
    rate, low, high, std_dev, window = stats.report()
    assert window == 25
    assert rate == pytest.approx(1e9 / deltas.mean(), rel=1e-12)
    assert (low, high) == pytest.approx((deltas.min() * 1e-9, deltas.max() * 1e-9))
    assert std_dev == pytest.approx(deltas.std() * 1e-9, rel=1e-9)  # population std, as ros2
    assert stats.report() is None  # nothing new since
    text = format_rate((rate, low, high, std_dev, window))
    assert re.fullmatch(r"average rate: \d+\.\d{3}\n\tmin: \d\.\d{3}s max: \d\.\d{3}s "
                        r"std dev: \d\.\d{5}s window: 25", text)


def test_rate_statistics_restart_when_the_clock_goes_back() -> None:
    stats = RateStatistics(window=100)
    for t in (10, 20, 30, 5, 15):
        stats.add(t * 10**8)
    assert stats.report()[4] == 1  # only 5 -> 15 after the reset


def test_bandwidth_statistics() -> None:
    stats = BandwidthStatistics(window=3)
    for k, size in enumerate((100, 200, 300, 400)):
        stats.add(k * 10**9, size)
    bytes_per_s, n, mean, low, high = stats.report(4 * 10**9)
    assert (n, low, high, mean) == (3, 200, 400, 300)
    assert bytes_per_s == pytest.approx(900 / 3.0)


# --- against running nodes ------------------------------------------------------------


def test_topic_list_info_echo_and_hz_of_a_foreign_talker(talker, capsys) -> None:
    code, out, _ = until(capsys, lambda o: "/chatter [std_msgs/msg/String]" in o,
                         "topic", "list", "-t")
    assert code == 0, out
    assert "/latched_state [sensor_msgs/msg/JointState]" in out.splitlines()
    assert "/chatter [std_msgs/msg/String]" in out.splitlines()
    code, out, _ = until(capsys, lambda o: "/chatter" in o.splitlines(), "topic", "list")
    assert "/chatter" in out.splitlines() and "[" not in out

    code, out, _ = qddleg(capsys, "topic", "info", "/chatter")
    assert code == 0
    assert out.splitlines()[:2] == ["Type: std_msgs/msg/String", "Publisher count: 1"]

    code, out, _ = qddleg(capsys, "topic", "echo", "/chatter", "--once")
    assert code == 0 and out.endswith("---\n")
    message = yaml.safe_load(out.split("---\n")[0])
    assert re.fullmatch(r"Hello World: \d+", message["data"])

    # transient local: the one message published at start-up still arrives
    code, out, _ = qddleg(capsys, "topic", "echo", "latched_state", "--once")
    assert code == 0
    state = yaml.safe_load(out.split("---\n")[0])
    assert state["name"] == ["a", "b"] and state["position"] == [0.5, -1.25]
    assert state["velocity"] == [] and state["effort"] == [3.0]
    assert state["header"] == {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": "base"}
    code, out, _ = qddleg(capsys, "topic", "echo", "latched_state", "--once", "--no-arr")
    assert "position: '<sequence type: double, length: 2>'" in out
    code, out, _ = qddleg(capsys, "topic", "echo", "latched_state", "--once", "--field",
                          "header.frame_id")
    assert out == "base\n---\n"

    code, _, err = qddleg(capsys, "topic", "info", "/no_such_topic", "--spin-time", "0")
    assert code == 1 and "Unknown topic '/no_such_topic'" in err

    # the last hz report spans 20 intervals of the talker's 50 ms timer
    assert _hz_reports()[-1] == pytest.approx(TALKER_RATE_HZ, rel=0.15)


def _hz_reports() -> list[float]:
    """``qddleg topic hz /chatter --window 20`` as a user runs it: three reports, Ctrl-C."""
    process = subprocess.Popen(
        [sys.executable, "-m", "qddleg_ros.cli", "topic", "hz", "/chatter", "--window", "20"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ros_env(), cwd=REPO,
    )
    reports: list[float] = []
    deadline = time.monotonic() + 30.0
    assert process.stdout is not None
    while len(reports) < 3 and time.monotonic() < deadline:
        line = process.stdout.readline()
        if line.startswith("average rate:"):
            reports.append(float(line.split(":")[1]))
            stats = process.stdout.readline()
            assert re.fullmatch(r"\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: \d+\.\d{5}s "
                                r"window: \d+\n", stats), stats
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=15)
    assert process.returncode == 0, err
    assert len(reports) == 3, err
    return reports


def test_param_get_set_dump_on_the_foreign_talker(talker, capsys) -> None:
    code, out, err = until(capsys, lambda o: "rate_hz" in o, "param", "list", "/talker")
    assert code == 0, err
    assert [line.strip() for line in out.splitlines()] == sorted(
        ["greeting", "joints", "rate_hz", "start_type_description_service", "use_sim_time"])
    code, out, _ = qddleg(capsys, "param", "get", "/talker", "rate_hz")
    assert (code, out) == (0, f"Double value is: {TALKER_RATE_HZ}\n")
    code, out, _ = qddleg(capsys, "param", "get", "talker", "joints", "--hide-type")
    assert out == "['a', 'b']\n"
    code, out, _ = qddleg(capsys, "param", "set", "/talker", "greeting", "Hi there")
    assert (code, out) == (0, "Set parameter successful\n")
    code, out, _ = qddleg(capsys, "param", "get", "/talker", "greeting")
    assert out == "String value is: Hi there\n"
    code, out, _ = until(capsys, lambda o: "Hi there" in o, "topic", "echo", "/chatter",
                         "--once")
    assert yaml.safe_load(out.split("---")[0])["data"].startswith("Hi there: ")
    # rclpy's own refusal of a wrong type
    code, _, err = qddleg(capsys, "param", "set", "/talker", "rate_hz", "fast")
    assert code == 1 and err.startswith("Setting parameter failed: ") and "type" in err

    code, out, _ = qddleg(capsys, "param", "dump", "/talker")
    dumped = yaml.safe_load(out)
    assert dumped == {"/talker": {"ros__parameters": {
        "greeting": "Hi there", "joints": ["a", "b"], "rate_hz": TALKER_RATE_HZ,
        "start_type_description_service": True, "use_sim_time": False}}}
    code, _, err = qddleg(capsys, "param", "get", "/nobody", "x", "--timeout", "0.5",
                          "--spin-time", "0")
    assert code == 1 and "Node not found" in err


def test_project_node_refusal_reason_and_the_graph(talker, logger, tmp_path, capsys) -> None:
    code, out, err = until(capsys, lambda o: "Double value is: 1.0" in o,
                           "param", "get", "/force_logger", "contact_off_n")
    assert (code, out) == (0, "Double value is: 1.0\n"), err
    # the real command: its exit code and the node's reason (the hysteresis check)
    result = subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", "param", "set", "/force_logger",
         "contact_off_n", "5.0", "--timeout", "20"],
        capture_output=True, text=True, env=ros_env(), cwd=REPO, timeout=60,
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert result.stderr.startswith("Setting parameter failed: ")
    assert "contact_off_n" in result.stderr and "below contact_on_n" in result.stderr
    code, out, _ = qddleg(capsys, "param", "get", "/force_logger", "contact_off_n")
    assert out == "Double value is: 1.0\n"  # kept its last good value
    code, out, _ = qddleg(capsys, "param", "set", "/force_logger", "contact_off_n", "0.5")
    assert (code, out) == (0, "Set parameter successful\n")
    code, out, _ = qddleg(capsys, "param", "dump", "force_logger")
    parameters = yaml.safe_load(out)["/force_logger"]["ros__parameters"]
    assert parameters["contact_off_n"] == 0.5 and parameters["autostart"] is False
    assert parameters["output_dir"] == str(tmp_path)
    code, out, err = until(capsys, lambda o: {"/force_logger:", "/talker:"} <= set(
        o.splitlines()), "param", "list")
    lines = out.splitlines()
    assert "/force_logger:" in lines and "/talker:" in lines, out + err
    assert "  contact_on_n" in lines

    code, out, _ = until(capsys, lambda o: {"/talker", "/force_logger"} <= set(o.split()),
                         "node", "list")
    assert code == 0 and out.splitlines() == sorted(out.splitlines())
    assert not any(line.startswith("/_") for line in out.splitlines())  # itself hidden
    code, out, _ = until(capsys, lambda o: "/chatter: std_msgs/msg/String" in o,
                         "node", "info", "/talker")
    assert code == 0
    sections = out.split("  Publishers:\n")[1].split("  Service Servers:\n")
    assert "    /chatter: std_msgs/msg/String" in sections[0].splitlines()
    assert "    /talker/set_parameters: rcl_interfaces/srv/SetParameters" in sections[1]
    code, out, _ = until(capsys, lambda o: "/qddleg/record/start" in o
                         and "/talker/get_parameters" in o, "service", "list", "-t")
    lines = out.splitlines()
    assert "/qddleg/record/start [std_srvs/srv/Trigger]" in lines
    assert "/talker/get_parameters [rcl_interfaces/srv/GetParameters]" in lines
    # a project topic echoed like any other: the force logger's diagnostics (1 Hz)
    code, out, _ = qddleg(capsys, "topic", "echo", "/diagnostics", "--once", "--timeout", "10")
    diagnostics = yaml.safe_load(out.split("---\n")[0])
    assert any("force_logger" in status["name"] for status in diagnostics["status"])


@pytest.mark.parametrize("verb", ["topic", "topic echo", "topic hz", "topic bw", "topic info",
                                  "topic list", "param", "param set", "param dump",
                                  "param list", "param get", "node", "node info",
                                  "node list", "service", "service list"])
def test_every_verb_answers_help(verb, capsys) -> None:
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*verb.split(), "--help"])
    assert exit_info.value.code == 0
    assert "usage: qddleg " + verb.split()[0] in capsys.readouterr().out

