"""ament_python package qddleg_ros: core numerics, wire contract and ROS 2 nodes."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = "qddleg_ros"

# ROS executables (``ros2 run qddleg_ros <name>``); each is also a ``qddleg`` subcommand.
NODE_SCRIPTS = [
    "optimiser = qddleg_ros.optimiser_node:main",
    "controller = qddleg_ros.controller_node:main",
    "sim_bridge = qddleg_ros.sim_bridge_node:main",
    "hardware_bridge = qddleg_ros.hardware_bridge_node:main",
    "force_logger = qddleg_ros.force_logger_node:main",
    "fake_netft = qddleg_ros.tools.fake_netft:main",
    "viz = qddleg_ros.viz_node:main",
    "qddleg = qddleg_ros.cli:main",
]

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(include=["qddleg_core*", "qddleg_msgs_py*", "qddleg_ros*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
        ("share/" + PACKAGE_NAME + "/config",
         sorted(glob("config/*.yaml")) + sorted(glob("config/*.eds"))
         + sorted(glob("config/*.json"))),
    ],
    package_data={"qddleg_core": ["py.typed"]},
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="qddleg maintainers",
    maintainer_email="qddleg@example.com",
    description="Design, optimise, simulate, run and log explosive jumps on a QDD robot leg.",
    license="Apache-2.0",
    entry_points={"console_scripts": NODE_SCRIPTS},
)
