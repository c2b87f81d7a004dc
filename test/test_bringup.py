"""``qddleg bringup``: starts the node set as processes, leaves none behind on SIGINT/SIGTERM."""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
from conftest import REPO, ros_env

from qddleg_ros.tools.bringup import NodeSpec, node_set, parse_overrides

pytestmark = pytest.mark.ros


def test_node_set_overrides_follow_the_options():
    specs = {s.name: s for s in node_set("sim", "leg_knee_extensor.yaml", "impedance", "lockstep")}
    assert list(specs) == ["optimiser", "sim-bridge", "controller", "force-logger"]
    bridge, controller = specs["sim-bridge"], specs["controller"]
    assert bridge.overrides["timing"] == "lockstep"
    # the controller owns every gain: the bridge gets none, nor a command mode
    assert not {"command_mode", "hip_kp", "hip_kd", "knee_kp", "knee_kd"} & set(bridge.overrides)
    assert not {"bridge_kp", "bridge_kd"} & set(controller.overrides)
    assert controller.overrides["command_mode"] == "impedance"
    assert controller.overrides["timing"] == "lockstep" and controller.overrides["use_sim_time"]
    assert bridge.overrides["leg_description"] == controller.overrides["leg_description"]
    assert bridge.overrides["leg_description"].endswith("config/leg_knee_extensor.yaml")
    argv = controller.argv()
    assert argv[1:5] == ["-m", "qddleg_ros.cli", "controller", "--ros-args"]
    assert "timing:=lockstep" in argv
    hardware = {s.name: s for s in node_set("hardware", None, "impedance", "realtime")}
    assert hardware["controller"].overrides["rail_is_measured"] is False
    assert "rail_is_measured" not in controller.overrides
    assert parse_overrides(["controller:kp:=[1.0, 2.0]", "sim-bridge:gui:=false"]) == {
        "controller": {"kp": [1.0, 2.0]},
        "sim-bridge": {"gui": False},
    }
    with pytest.raises(ValueError):
        parse_overrides(["controller-kp=1"])
    assert NodeSpec("x", "controller", None, {"a": True}).argv()[-2:] == ["-p", "a:=true"]


def _run_set(
    tmp_path, sig: int, *extra: str, wait_for: tuple[str, ...] = (), expect_code: int = 0,
    ready: tuple[str, ...] = ("phase disabled -> idle",),
) -> tuple[str, list[int]]:
    log = tmp_path / "bringup.log"
    with open(log, "wb") as stream:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "qddleg_ros.cli",
                "bringup",
                "sim",
                "--leg",
                "leg_knee_extensor.yaml",
                "--timing",
                "lockstep",
                "--set",
                f"force-logger:output_dir:={tmp_path / 'bags'}",
                *extra,
            ],
            stdout=stream,
            stderr=subprocess.STDOUT,
            env=ros_env(),
            cwd=REPO,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + 60
            children: list[psutil.Process] = []
            expected = 4 - sum(1 for item in extra if item == "--skip")
            while time.monotonic() < deadline:
                children = psutil.Process(process.pid).children(recursive=True)
                text = log.read_text(errors="replace")
                if len(children) >= expected and all(
                    item in text for item in (*ready, *wait_for)
                ):
                    break
                time.sleep(0.2)
            pids = [child.pid for child in children]
            assert len(pids) >= expected, log.read_text(errors="replace")
            process.send_signal(sig)  # to the bringup process only: it must forward
            assert process.wait(30) == expect_code
        finally:
            if process.poll() is None:
                process.kill()
                process.wait(5)
    return log.read_text(errors="replace"), pids


def _alive(pids: list[int]) -> list[int]:
    alive = []
    for pid in pids:
        try:
            if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                alive.append(pid)
        except psutil.NoSuchProcess:
            pass
    return alive


def _describe(pids: list[int]) -> str:
    """Command line and kernel state of each process and its threads (why it is still here)."""
    lines = []
    for pid in pids:
        with contextlib.suppress(psutil.Error, OSError):
            process = psutil.Process(pid)
            lines.append(f"{pid} {process.status()}: {' '.join(process.cmdline())}")
            for task in Path(f"/proc/{pid}/task").iterdir():
                name = (task / "comm").read_text().strip()
                wchan = (task / "wchan").read_text().strip()
                lines.append(f"  thread {task.name} {name}: waits in {wchan or '-'}")
    return "\n".join(lines)


def test_sim_set_starts_prefixes_and_stops_on_sigint(tmp_path):
    prefixes = ("[optimiser", "[sim-bridge", "[controller", "[force-logger")
    text, pids = _run_set(tmp_path, signal.SIGINT, wait_for=prefixes + ("optimiser ready",))
    for prefix in prefixes:
        assert prefix in text
    assert "optimiser ready" in text and "backend pybullet, lockstep" in text
    assert "[bringup] stopped" in text
    assert _alive(pids) == []


def test_partial_set_stops_on_sigterm(tmp_path):
    text, pids = _run_set(
        tmp_path, signal.SIGTERM, "--skip", "optimiser", "--skip", "force-logger"
    )
    assert "[optimiser" not in text and "[controller" in text
    assert _alive(pids) == []


def test_params_files_are_found_from_another_directory(tmp_path, monkeypatch):
    """--params NODE=FILE: the current directory first, then the package's config/."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.yaml").write_text("controller:\n  ros__parameters: {}\n")
    specs = {s.name: s for s in node_set("sim", params_files={
        "optimiser": "config/optimiser.yaml", "controller": "mine.yaml"})}
    assert specs["optimiser"].params_file == REPO / "config" / "optimiser.yaml"
    assert specs["controller"].params_file == tmp_path / "mine.yaml"
    argv = specs["controller"].argv()
    assert argv[argv.index("--params-file") + 1] == str(tmp_path / "mine.yaml")  # absolute
    with pytest.raises(ValueError, match=r"optimiser: parameter file 'nope.yaml' not found"):
        node_set("sim", params_files={"optimiser": "nope.yaml"})


def test_nodes_stop_when_the_launcher_is_killed(tmp_path):
    """SIGKILL of ``qddleg bringup`` (no chance to forward anything): the nodes, each in its
    own session, still stop (each watches its parent and sends itself one SIGINT), and the
    force logger closes its bag cleanly (a kernel parent-death signal came twice, once per
    thread of the dying parent: as SIGINT the second one broke the close in 2 of 6 runs)."""
    _, pids = _run_set(
        tmp_path, signal.SIGKILL, "--skip", "optimiser", "--skip", "sim-bridge",
        ready=("recording to", "controller: leg"), expect_code=-signal.SIGKILL,
    )
    deadline = time.monotonic() + 20
    while _alive(pids) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _alive(pids) == [], _describe(_alive(pids))
    bags = [path.parent for path in (tmp_path / "bags").rglob("metadata.yaml")]
    assert len(bags) == 1  # rosbag2 writes metadata.yaml when the bag is closed


def test_repeated_interrupts_do_not_break_the_bag_close(tmp_path):
    """Ctrl-C pressed again and again while the force logger shuts down: the bag still gets
    its metadata (the close is not interrupted half-way) and the exit code is 0."""
    log = tmp_path / "logger.log"
    with open(log, "wb") as stream:
        process = subprocess.Popen(
            [sys.executable, "-m", "qddleg_ros.cli", "force-logger", "--ros-args",
             "--params-file", "config/force_logger.yaml",
             "-p", f"output_dir:={tmp_path / 'bags'}"],
            stdout=stream, stderr=subprocess.STDOUT, env=ros_env(), cwd=REPO,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + 30
        while "recording to" not in log.read_text(errors="replace"):
            assert time.monotonic() < deadline, log.read_text(errors="replace")
            time.sleep(0.1)
        time.sleep(1.5)  # a flushed chunk or two
        for _ in range(40):  # every 20 ms for 0.8 s: some land inside the close
            if process.poll() is not None:
                break
            process.send_signal(signal.SIGINT)
            time.sleep(0.02)
        assert process.wait(30) == 0, log.read_text(errors="replace")
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(5)
    bags = [path.parent for path in (tmp_path / "bags").rglob("metadata.yaml")]
    assert len(bags) == 1, log.read_text(errors="replace")
    assert "recording closed" in log.read_text(errors="replace")
