"""The ``qddleg`` umbrella command."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

from conftest import ros_env

from qddleg_ros.cli import SUBCOMMANDS

REPO = Path(__file__).resolve().parent.parent
EXPECTED = [
    "optimiser",
    "controller",
    "sim-bridge",
    "hardware-bridge",
    "force-logger",
    "bringup",
    "design",
    "report",
    "jump",
]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_help_lists_every_subcommand() -> None:
    result = run("--help")
    assert result.returncode == 0
    listed = [line.split()[0] for line in result.stdout.splitlines() if line.startswith("  ")]
    for name in EXPECTED:
        assert name in listed, name
    assert set(listed) == set(SUBCOMMANDS)


def test_qddleg_on_path_in_the_venv() -> None:
    script = Path(sys.executable).parent / "qddleg"
    assert script.exists()
    result = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "optimiser" in result.stdout


def test_unknown_subcommand_fails_with_usage() -> None:
    result = run("no-such-thing")
    assert result.returncode == 2
    assert "unknown subcommand" in result.stderr and "optimiser" in result.stderr


NODE_SUBCOMMANDS = ["optimiser", "controller", "sim-bridge", "hardware-bridge", "force-logger"]


def _run_in(cwd: Path, *args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", *args],
        cwd=cwd, capture_output=True, text=True, timeout=timeout_s, env=ros_env(),
    )


def test_every_subcommand_answers_help_without_starting_anything(tmp_path: Path) -> None:
    """`qddleg SUB --help` prints usage and exits 0; a node lists its ROS parameters."""
    processes = {
        name: subprocess.Popen(
            [sys.executable, "-m", "qddleg_ros.cli", name, "--help"], cwd=tmp_path,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ros_env(),
        )
        for name in SUBCOMMANDS
    }
    outputs = {}
    try:
        for name, process in processes.items():
            try:
                outputs[name] = process.communicate(timeout=30)[0]
            except subprocess.TimeoutExpired:
                outputs[name] = "still running after 30 s"
    finally:
        for process in processes.values():
            process.kill()
            process.wait()
    for name, process in processes.items():
        assert process.returncode == 0, (name, outputs[name])
        assert "usage" in outputs[name].lower(), (name, outputs[name])
        assert "[INFO]" not in outputs[name], (name, outputs[name])  # no node was started
    assert list(tmp_path.iterdir()) == []  # nothing created (the force logger made ./bags)
    from qddleg_ros.cli import node_parameters

    for name in NODE_SUBCOMMANDS:
        lines = outputs[name].splitlines()
        assert "-p NAME:=VALUE" in outputs[name] and "--params-file FILE" in outputs[name]
        for _, specs in node_parameters(name):
            for spec in specs:
                (row,) = [i for i, line in enumerate(lines) if line.startswith(f"  {spec.name} ")]
                assert spec.description in lines[row + 1], (name, spec.name)
    row = next(line for line in outputs["optimiser"].splitlines()
               if line.startswith("  tau_max "))
    assert row.split()[1:] == ["float", "9.7"]
    row = next(line for line in outputs["force-logger"].splitlines()
               if line.startswith("  output_dir "))
    assert row.split()[1:] == ["string", "bags"]
    row = next(line for line in outputs["sim-bridge"].splitlines()
               if line.startswith("  physics_rate_hz "))
    assert row.split()[1:] == ["float", "4000"]
    assert "with backend:=hardware" in outputs["sim-bridge"]


def test_relative_params_file_is_found_from_another_directory(tmp_path: Path) -> None:
    missing = _run_in(tmp_path, "optimiser", "--ros-args", "--params-file", "missing.yaml")
    assert missing.returncode == 2, missing.stderr
    assert "Traceback" not in missing.stderr
    (line,) = [x for x in missing.stderr.splitlines() if "missing.yaml" in x]
    assert "not found" in line and str(tmp_path / "missing.yaml") in line

    def started_with(cwd: Path) -> str:
        process = subprocess.Popen(
            [sys.executable, "-m", "qddleg_ros.cli", "optimiser", "--ros-args",
             "--params-file", "config/optimiser.yaml"],
            cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ros_env(),
        )
        assert process.stdout is not None
        try:
            for text in process.stdout:
                if "optimiser ready" in text or "Traceback" in text:
                    return text
            return ""
        finally:
            process.send_signal(signal.SIGINT)
            process.communicate(timeout=30)

    # nothing there: the package's config/optimiser.yaml
    assert "tau_max=9.7 N m" in started_with(tmp_path)
    # a config/optimiser.yaml in the current directory comes first
    (tmp_path / "config").mkdir()
    (tmp_path / "config" / "optimiser.yaml").write_text(
        "optimiser:\n  ros__parameters:\n    tau_max: 7.5\n")
    assert "tau_max=7.5 N m" in started_with(tmp_path)


def test_arguments_rcl_refuses_end_in_one_line_not_a_traceback(tmp_path: Path) -> None:
    (tmp_path / "broken.yaml").write_text("optimiser:\n  ros__parameters: [\n")
    for args in (["force-logger", "--ros-args", "-p", "output_dir:="],
                 ["optimiser", "--ros-args", "--params-file", "broken.yaml"]):
        result = _run_in(tmp_path, *args)
        assert result.returncode == 2, result.stderr
        assert "Traceback" not in result.stderr and "cannot start" in result.stderr, args
    assert list(tmp_path.iterdir()) == [tmp_path / "broken.yaml"]


def test_jump_refuses_unwritable_outputs_before_starting_anything(tmp_path: Path) -> None:
    """Issue 12, item 5: `--out` naming a file or an unwritable place, or a `--json` in an
    unwritable folder, was a traceback (the latter after the whole jump had run)."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cases = {
        ("--out", str(a_file)): "exists and is not a folder",
        ("--out", "/proc/x"): "is not writable",
        ("--out", str(tmp_path / "out"), "--json", "/proc/x/s.json"): "is not writable",
        ("--out", str(tmp_path / "out"), "--json", str(tmp_path)): "is a folder",
    }
    for args, reason in cases.items():
        result = _run_in(tmp_path, "jump", *args, timeout_s=30.0)
        assert result.returncode == 2, (args, result.stdout, result.stderr)
        assert reason in result.stderr, (args, result.stderr)
        assert "Traceback" not in result.stderr + result.stdout
        assert "[INFO]" not in result.stdout  # no node was started
