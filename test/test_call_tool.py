"""`qddleg call`: the stand-in for `ros2 service call` on the contract's services."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import CONFIG, REPO, ros_env

from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig, KneeExtensorOptimiser
from qddleg_ros.tools.call import resolve


def test_short_and_full_names_resolve_to_the_contract() -> None:
    assert resolve("optimise") == ("qddleg/optimise", "trigger")
    assert resolve("/qddleg/record/start") == ("qddleg/record/start", "trigger")
    assert resolve("qddleg/record/start") == ("qddleg/record/start", "trigger")
    assert resolve("enable") == ("qddleg/enable", "setbool")
    with pytest.raises(ValueError, match="unknown service"):
        resolve("launch_rocket")


def _call(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", "call", *args],
        capture_output=True, text=True, env=ros_env(), cwd=REPO, timeout=timeout_s,
    )


def test_call_optimise_against_a_running_node(start_node) -> None:
    node = start_node("optimiser", "--ros-args", "--params-file", str(CONFIG / "optimiser.yaml"))
    result = _call("optimise", "--timeout", "30")
    assert result.returncode == 0, result.stderr + node.output()
    reply = json.loads(result.stdout.split("message=", 1)[1])
    reference = KneeExtensorOptimiser(KneeExtensorConfig.load(CONFIG / "optimiser.yaml")).solve()
    assert reply["status"] == "Solve_Succeeded"
    assert reply["h_max"] == pytest.approx(reference.h_max_m, abs=1e-6)
    assert node.alive()


def test_call_reports_unreachable_services_and_bad_arguments() -> None:
    assert _call("stop", "--timeout", "0.5").returncode == 2
    missing_value = _call("enable")
    assert missing_value.returncode == 2 and "true or false" in missing_value.stderr


@pytest.mark.parametrize("value", ["-5", "nan", "inf", "0"])
def test_timeout_must_be_a_finite_number_of_seconds_above_zero(value) -> None:
    result = _call("stop", "--timeout", value, timeout_s=30.0)
    assert result.returncode == 2
    assert "usage:" in result.stderr and "argument --timeout" in result.stderr
    assert "must be a finite number of seconds > 0" in result.stderr
