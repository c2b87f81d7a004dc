"""An ament_python-style install into a temporary prefix puts every file where ROS looks."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = "qddleg_ros"


def console_script_names() -> list[str]:
    text = (REPO / "setup.py").read_text()
    return re.findall(r'^\s*"([\w-]+) = [\w.]+:main"', text, flags=re.M)


@pytest.fixture(scope="module")
def prefix(tmp_path_factory) -> Path:
    """Copy the sources (keeps the checkout clean) and install as colcon's ament_python does."""
    root = tmp_path_factory.mktemp("pkg")
    source = root / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.egg-info", ".venv", "build", "out")
    source.mkdir()
    for name in ("setup.py", "setup.cfg", "package.xml"):
        shutil.copy2(REPO / name, source / name)
    for name in ("qddleg_core", "qddleg_msgs_py", "qddleg_ros", "config", "resource"):
        shutil.copytree(REPO / name, source / name, ignore=ignore)
    install = root / "install"
    result = subprocess.run(
        [
            sys.executable,
            "setup.py",
            "-q",
            "build",
            "--build-base",
            str(root / "build"),
            "install",
            "--prefix",
            str(install),
            "--single-version-externally-managed",
            "--record",
            str(root / "record.txt"),
        ],
        cwd=source,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return install


def test_console_scripts_in_lib_package(prefix: Path) -> None:
    names = console_script_names()
    assert "optimiser" in names and "qddleg" in names
    for name in names:
        script = prefix / "lib" / PACKAGE / name
        assert script.is_file(), f"{script} missing (ros2 run {PACKAGE} {name})"
        assert os.access(script, os.X_OK)
    entry_points = next(prefix.glob("lib/python3*/site-packages/*.egg-info/entry_points.txt"))
    assert "optimiser = qddleg_ros.optimiser_node:main" in entry_points.read_text()
    # The installed scripts run from the install (the umbrella command lists the nodes).
    site = next(prefix.glob("lib/python3*/site-packages"))
    result = subprocess.run(
        [str(prefix / "lib" / PACKAGE / "qddleg"), "--help"],
        env=dict(os.environ, PYTHONPATH=str(site)),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert "optimiser" in result.stdout


def test_share_files_where_ament_looks(prefix: Path) -> None:
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    assert marker.is_file()
    assert (prefix / "share" / PACKAGE / "package.xml").is_file()
    installed = {p.name for p in (prefix / "share" / PACKAGE / "config").glob("*.yaml")}
    assert (prefix / "share" / PACKAGE / "config" / "elmo_gold_cia402.eds").exists()
    expected = {p.name for p in (REPO / "config").glob("*.yaml")}
    assert "optimiser.yaml" in installed and installed == expected


def test_installed_package_finds_its_config_through_ament(prefix: Path) -> None:
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    code = (
        "import qddleg_core.leg as leg, qddleg_ros.optimiser_node;"
        "from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig;"
        "print(leg.__file__); print(leg.config_path('optimiser.yaml'));"
        "print(KneeExtensorConfig.load().tau_max_nm)"
    )
    result = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        cwd=prefix,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    module_file, config_file, tau = result.stdout.split()
    assert module_file.startswith(str(site))
    assert config_file == str(prefix / "share" / PACKAGE / "config" / "optimiser.yaml")
    assert float(tau) == 9.7


def test_package_xml_format_3_with_exec_depends() -> None:
    root = ET.parse(REPO / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == PACKAGE
    assert root.find("export/build_type").text == "ament_python"
    exec_deps = {e.text for e in root.findall("exec_depend")}
    for dep in (
        "rclpy",
        "std_srvs",
        "sensor_msgs",
        "geometry_msgs",
        "trajectory_msgs",
        "diagnostic_msgs",
        "builtin_interfaces",
        "python3-numpy",
        "python3-scipy",
        "python3-yaml",
    ):
        assert dep in exec_deps, dep
