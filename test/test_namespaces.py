"""Namespaces (issue 17): relative contract names, ``bringup --namespace``, two stacks on one
domain, each on its own clock, each bag holding only its own stack's messages."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import REPO, ros_env
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from stack import Stack

from qddleg_core.contact import ContactConfig
from qddleg_msgs_py import names
from qddleg_ros.tools.bringup import namespaced_params_file, node_set
from qddleg_ros.tools.report import choose_namespace, report


def test_contract_names_are_relative_but_the_clock() -> None:
    topics = [getattr(names, n) for n in names.__all__ if n.endswith(("_TOPIC", "_SERVICE"))]
    assert topics and all(not t.startswith("/") for t in topics if t != names.CLOCK_TOPIC)
    assert names.CLOCK_TOPIC == "/clock"  # rclpy's TimeSource subscribes to the absolute name
    assert names.namespaced("leg1", names.WRENCH_TOPIC) == "/leg1/qddleg/wrench"
    assert names.namespaced("/", names.JOINT_STATES_TOPIC) == "/joint_states"
    assert names.namespace_arguments("/leg1/") == ["-r", "__ns:=/leg1", "-r",
                                                    "/clock:=/leg1/clock"]
    assert names.namespace_arguments("") == [] and names.clock_topic(None) == "/clock"
    for bad in ("1leg", "leg-1", "le g"):
        with pytest.raises(ValueError, match="invalid namespace"):
            names.normalise_namespace(bad)


def test_a_namespaced_set_gets_its_parameter_files_renamed(tmp_path) -> None:
    source = tmp_path / "mine.yaml"
    source.write_text("controller:\n  ros__parameters:\n    kp: 1.0\n"
                      "/**:\n  ros__parameters:\n    use_sim_time: false\n")
    copy = namespaced_params_file(source, "leg1")
    assert yaml.safe_load(copy.read_text()) == {
        "/leg1/controller": {"ros__parameters": {"kp": 1.0}},
        "/**": {"ros__parameters": {"use_sim_time": False}}}
    assert namespaced_params_file(source, "/") == source
    specs = node_set("sim", timing="lockstep", namespace="leg2")
    for spec in specs:
        argv = spec.argv()
        assert argv[argv.index("--ros-args") + 1:][:4] == ["-r", "__ns:=/leg2", "-r",
                                                           "/clock:=/leg2/clock"]
        data = yaml.safe_load(spec.params_file.read_text())
        assert all(key.startswith("/leg2/") or key == "/**" for key in data)


def test_the_report_chooses_the_bags_stack() -> None:
    assert choose_namespace(["/joint_states", "/qddleg/wrench"], None) == "/"
    assert choose_namespace(["/leg1/joint_states", "/leg1/diagnostics"], None) == "/leg1"
    both = ["/leg1/joint_states", "/leg2/qddleg/wrench"]
    with pytest.raises(ValueError, match="several stacks"):
        choose_namespace(both, None)
    assert choose_namespace(both, "leg2") == "/leg2"


def test_call_resolves_in_the_namespace() -> None:
    result = subprocess.run(
        [sys.executable, "-m", "qddleg_ros.cli", "call", "stop", "--namespace", "leg9",
         "--timeout", "0.5"], capture_output=True, text=True, env=ros_env(), cwd=REPO,
        timeout=60)
    assert result.returncode == 2
    assert "/leg9/qddleg/stop is not available" in result.stderr


def _bag_topics(bag: Path) -> dict[str, list[float]]:
    """Topic -> header stamps (or [] for stamp-less types) from a bag's MCAP files."""
    out: dict[str, list[float]] = {}
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            for _, channel, _, msg in reader.iter_decoded_messages(log_time_order=False):
                stamps = out.setdefault(channel.topic, [])
                header = getattr(msg, "header", None)
                if header is not None:
                    stamps.append(header.stamp.sec + header.stamp.nanosec * 1e-9)
    return out


@pytest.mark.ros
@pytest.mark.slow
def test_two_namespaced_lockstep_stacks_jump_at_once_and_record_apart(tmp_path) -> None:
    legs = ("leg1", "leg2")
    stacks = {leg: Stack(tmp_path / leg, "lockstep", logger_autostart=True, namespace=leg)
              for leg in legs}
    entered: list[Stack] = []
    try:
        for leg in legs:
            entered.append(stacks[leg].__enter__())
        for leg in legs:
            stacks[leg].prepare()
        pushes = {leg: stacks[leg].jump() for leg in legs}  # both in flight together
        for leg in legs:
            stacks[leg].wait_for_stamp(pushes[leg] + 1.2, timeout_s=120.0)
            assert stacks[leg].wait_phase(("stand",), 60.0)["phase"] == "stand"
        # the CLI verbs see both stacks, their parameters in their own namespaces
        result = subprocess.run(
            [sys.executable, "-m", "qddleg_ros.cli", "param", "get", "/leg2/controller",
             "timing"], capture_output=True, text=True, env=ros_env(), cwd=REPO, timeout=60)
        assert result.stdout == "String value is: lockstep\n", result.stderr
        # qddleg call --namespace reaches leg1's force logger only: its bag closes now
        result = subprocess.run(
            [sys.executable, "-m", "qddleg_ros.cli", "call", "record/stop", "--namespace",
             "leg1"], capture_output=True, text=True, env=ros_env(), cwd=REPO, timeout=60)
        assert result.returncode == 0, result.stdout + result.stderr
        assert result.stdout.startswith("/leg1/qddleg/record/stop: success=True")
        apexes = {leg: stacks[leg].apex_after(pushes[leg]) for leg in legs}
    finally:
        for stack in reversed(entered):
            stack.__exit__(None, None, None)
    for leg in legs:
        assert all(code == 0 for code in stacks[leg].codes.values()), stacks[leg].log()
        (bag,) = [p for p in (tmp_path / leg / "bags").iterdir() if p.is_dir()]
        topics = _bag_topics(bag)
        assert topics, bag
        assert all(topic.startswith(f"/{leg}/") for topic in topics), sorted(topics)
        # one bridge's clock: 1 ms steps without a duplicate or a foreign stamp
        stamps = np.array(topics[f"/{leg}/joint_states"])
        assert len(stamps) > 1000
        assert np.allclose(np.diff(stamps), 1e-3, atol=1e-6), np.unique(np.diff(stamps))[:5]
        weight = stacks[leg].leg.total_mass_kg * 9.81  # Stack.jumps_in_streams' detector
        summary = report(bag, tmp_path / leg / "report", ContactConfig(push_on_n=1.1 * weight))
        assert summary["namespace"] == f"/{leg}"
        # the jump of this stack's push-off (a slow stand-up on a loaded machine may add
        # re-enables the detector also counts)
        (jump,) = [j for j in summary["jumps"]
                   if pushes[leg] < j["takeoff_s"] < pushes[leg] + 0.5]
        assert jump["apex_measured_m"] == pytest.approx(apexes[leg], abs=2e-3)
