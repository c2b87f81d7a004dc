"""The ``qddleg`` umbrella command: one subcommand per node and tool.

``qddleg <subcommand> [args...]`` imports the subcommand's module lazily (so ``qddleg design``
never loads rclpy) and hands it the remaining arguments, e.g.
``qddleg optimiser --ros-args --params-file config/optimiser.yaml``.

Every subcommand answers ``--help``: the tools through argparse, the nodes through
:func:`node_help` (called by :func:`qddleg_ros.node_support.run_node` before rclpy starts),
which lists the node's ROS parameters from the ``ParameterSpec`` lists it declares.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

from qddleg_ros.node_support import ParameterSpec, apply_local_ros_environment

SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "optimiser": (
        "qddleg_ros.optimiser_node:main",
        "jump optimiser service node (/qddleg/optimise)",
    ),
    "controller": (
        "qddleg_ros.controller_node:main",
        "joint controller node (/qddleg/jump, /qddleg/stop)",
    ),
    "sim-bridge": ("qddleg_ros.sim_bridge_node:main", "pybullet test-stand bridge node"),
    "hardware-bridge": (
        "qddleg_ros.hardware_bridge_node:main",
        "CAN motors + Net F/T bridge node",
    ),
    "force-logger": (
        "qddleg_ros.force_logger_node:main",
        "rosbag2 recorder and live jump metrics",
    ),
    "fake-netft": (
        "qddleg_ros.tools.fake_netft:main",
        "simulated ATI Net F/T sensor on 127.0.0.1",
    ),
    "bringup": ("qddleg_ros.tools.bringup:main", "start a set of nodes (e.g. 'bringup sim')"),
    "jump": ("qddleg_ros.tools.jump:main", "the main job: optimise, jump in simulation, report"),
    "hop": ("qddleg_ros.tools.hop:main", "hop N times at an apex on the simulated stand, fit "
            "the return map against the shot prediction"),
    "design": ("qddleg_ros.tools.design:main", "design studies (sweep, aor, gear-ratio, ...)"),
    "call": (
        "qddleg_ros.tools.call:main",
        "call a qddleg service (optimise, jump, stop, enable true|false, ...)",
    ),
    "report": ("qddleg_ros.tools.report:main", "figures and JSON summary from a rosbag2 bag"),
    "viz": ("qddleg_ros.viz_node:main", "live view: Foxglove WebSocket server (ws://127.0.0.1:8765)"),
    "topic": ("qddleg_ros.tools.topic:main", "ros2 topic: list, echo, hz, bw, info (any topic)"),
    "param": ("qddleg_ros.tools.param:main", "ros2 param: list, get, set, dump (any node)"),
    "node": ("qddleg_ros.tools.node:main", "ros2 node: list, info"),
    "service": ("qddleg_ros.tools.service:main", "ros2 service: list"),
}


NODES: dict[str, str] = {
    "optimiser": "optimiser",
    "controller": "controller",
    "sim-bridge": "sim_bridge",
    "hardware-bridge": "hardware_bridge",
    "force-logger": "force_logger",
    "viz": "viz",
}
"""Node subcommands and their ROS node names (also their ``ros2 run qddleg_ros`` names)."""


def node_parameters(subcommand: str) -> list[tuple[str, list[ParameterSpec]]]:
    """The ROS parameters a node subcommand declares, in titled groups (imports lazily)."""
    if subcommand == "optimiser":
        from qddleg_ros.optimiser_node import PARAMETER_SPECS

        return [("", list(PARAMETER_SPECS))]
    if subcommand == "controller":
        from qddleg_ros.controller_node import PARAMETER_SPECS as CONTROLLER_SPECS

        return [("", list(CONTROLLER_SPECS))]
    if subcommand == "force-logger":
        from qddleg_ros.force_logger_node import PARAMETERS

        return [("", list(PARAMETERS))]
    if subcommand == "viz":
        from qddleg_ros.viz_node import PARAMETERS as VIZ_PARAMETERS

        return [("", list(VIZ_PARAMETERS))]
    if subcommand in ("sim-bridge", "hardware-bridge"):
        from qddleg_ros.backends import BACKEND_FACTORIES, BACKEND_PARAMETERS
        from qddleg_ros.leg_bridge_node import common_parameters

        default = "pybullet" if subcommand == "sim-bridge" else "hardware"
        # as LegBridgeNode declares it before the others
        backend = ParameterSpec("backend", default, "what the bridge talks to",
                                choices=tuple(BACKEND_FACTORIES), read_only=True)
        groups = [("", [backend, *common_parameters(default)])]
        listed: dict[str, str] = {}  # parameter name -> the first backend listing it
        for kind, specs in BACKEND_PARAMETERS.items():
            shared = sorted({listed[s.name] for s in specs if s.name in listed})
            title = f"with backend:={kind}"
            if shared:  # e.g. hil: the hardware and pybullet parameters, listed once above
                title += f" (also every parameter of backend:={', '.join(shared)})"
            groups.append((title, [s for s in specs if s.name not in listed]))
            listed.update((s.name, kind) for s in specs if s.name not in listed)
        return groups
    raise KeyError(subcommand)


def _type_name(value: object) -> str:
    if isinstance(value, list):
        return (_type_name(value[0]) if value else "string") + "[]"
    return {bool: "bool", int: "int", float: "float"}.get(type(value), "string")


def _default_text(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value) if value == "" or " " in value else value
    if isinstance(value, list):
        return "[" + ", ".join(_default_text(v) for v in value) + "]"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _spec_line(spec: ParameterSpec, width: int) -> list[str]:
    notes = []
    if spec.minimum is not None or spec.maximum is not None:
        low = "" if spec.minimum is None else f"{spec.minimum:g}"
        high = "" if spec.maximum is None else f"{spec.maximum:g}"
        notes.append(f"range [{low}, {high}]")
    if spec.choices:
        notes.append("one of " + ", ".join(spec.choices))
    if spec.read_only:
        notes.append("read-only")
    head = f"  {spec.name:<{width}}  {_type_name(spec.default):<8} {_default_text(spec.default)}"
    text = spec.description + (f" ({'; '.join(notes)})" if notes else "")
    return [head, f"      {text}"]


def node_help(program: str) -> str:
    """``--help`` text of the node whose program name (argv[0]) is ``program``.

    Accepts ``qddleg-<subcommand>`` (how the ``qddleg`` CLI starts a node), the ``ros2 run``
    executable (``.../optimiser``) and the module file (``.../optimiser_node.py``).
    """
    stem = Path(program).name.removeprefix("qddleg-").removesuffix(".py").removesuffix("_node")
    subcommand = stem.replace("_", "-")
    if subcommand not in NODES:
        return (f"usage: {Path(program).name} [--ros-args [-p NAME:=VALUE]... "
                "[--params-file FILE]...]")
    node = NODES[subcommand]
    groups = node_parameters(subcommand)
    width = max(len(spec.name) for _, specs in groups for spec in specs)
    lines = [
        f"usage: qddleg {subcommand} [--ros-args [-p NAME:=VALUE]... [--params-file FILE]...]",
        f"       ros2 run qddleg_ros {node} [--ros-args ...]",
        "",
        f"{SUBCOMMANDS[subcommand][1]}; ROS node '{node}'.",
        "",
        "Set parameters at start-up after --ros-args:",
        "  -p NAME:=VALUE        one parameter (repeatable)",
        f"  --params-file FILE    YAML with top key '{node}' (or '/**') and ros__parameters;",
        f"                        config/{node}.yaml is the package's. A relative FILE is",
        "                        found in the current directory, else in the package's config/.",
        "While it runs, through its set_parameters service (ros2 param set) unless read-only.",
        "Invalid values are refused with the reason; the node keeps its last good values.",
    ]
    for title, specs in groups:
        lines += ["", f"parameters{' ' + title if title else ''} (name, type, default):"]
        for spec in specs:
            lines += _spec_line(spec, width)
    return "\n".join(lines)


def usage() -> str:
    """The help text listing every subcommand."""
    width = max(len(name) for name in SUBCOMMANDS)
    lines = ["usage: qddleg <subcommand> [args...]", "", "subcommands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in SUBCOMMANDS.items()]
    lines += ["", "Run 'qddleg <subcommand> --help' for its options (a node: its ROS parameters)."]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Dispatch to a subcommand; returns its exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"qddleg: unknown subcommand {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    apply_local_ros_environment()
    module_name, function_name = SUBCOMMANDS[name][0].split(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        print(f"qddleg {name}: not available ({error})", file=sys.stderr)
        return 2
    # Node mains take the argv that rclpy.init expects (program name first).
    result = getattr(module, function_name)([f"qddleg-{name}", *rest])
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
