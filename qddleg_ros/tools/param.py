"""``qddleg param list|get|set|dump``: ``ros2 param`` on the PyPI route.

Same arguments and output as ``ros2 param`` (Jazzy), through the parameter services every
rclpy/rclcpp node offers (``<node>/list_parameters``, ``get_parameters``,
``set_parameters``, ``describe_parameters``), so it works on any node of the domain:

* ``list [NODE] [--param-type] [--filter REGEX] [--param-prefixes P...]`` -- the parameter
  names (of every node, each under its full name, when NODE is left out).
* ``get NODE NAME [--hide-type]`` -- ``Double value is: 0.5`` (ros2's label by type).
* ``set NODE NAME VALUE`` -- VALUE is read as YAML (``true``, ``3``, ``0.5``, ``[1.0, 2.0]``,
  else a string), as ros2 does. ``Set parameter successful``, or ``Setting parameter failed:
  <the node's reason>`` on stderr with exit code 1 (ros2 prints the same, exits 0).
* ``dump NODE`` -- YAML with the node's full name and ``ros__parameters``, loadable with
  ``--params-file``.

NODE is a node name, absolute (``/leg1/controller``) or relative to ``/``. A node that is not
on the graph within ``--timeout`` seconds gives ``Node not found`` (exit code 1).

On a full ROS 2 install ``ros2 param ...`` does the same.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence
from typing import Any

import yaml

from qddleg_ros.tools._ros_cli import (
    CliError,
    CliNode,
    absolute_node_name,
    add_node_arguments,
    cli_node,
    non_negative_seconds,
    run_verb,
)

DEFAULT_TIMEOUT_S = 5.0
"""Wait for the node and for each service reply (ros2 waits 1 s for the node, 5 s for its
services)."""

PARAMETER_TYPE_NAMES = {
    1: "boolean", 2: "integer", 3: "double", 4: "string", 5: "byte array",
    6: "boolean array", 7: "integer array", 8: "double array", 9: "string array", 0: "not set",
}
"""rcl_interfaces/ParameterType -> ros2 param list --param-type's words."""


def value_label(value: Any) -> tuple[str, Any]:
    """ros2 param get's label and printed value of a ParameterValue message."""
    from rcl_interfaces.msg import ParameterType

    labels = {
        ParameterType.PARAMETER_BOOL: ("Boolean value is:", value.bool_value),
        ParameterType.PARAMETER_INTEGER: ("Integer value is:", value.integer_value),
        ParameterType.PARAMETER_DOUBLE: ("Double value is:", value.double_value),
        ParameterType.PARAMETER_STRING: ("String value is:", value.string_value),
        ParameterType.PARAMETER_BYTE_ARRAY: ("Byte values are:", list(value.byte_array_value)),
        ParameterType.PARAMETER_BOOL_ARRAY: ("Boolean values are:",
                                             list(value.bool_array_value)),
        ParameterType.PARAMETER_INTEGER_ARRAY: ("Integer values are:",
                                                list(value.integer_array_value)),
        ParameterType.PARAMETER_DOUBLE_ARRAY: ("Double values are:",
                                               list(value.double_array_value)),
        ParameterType.PARAMETER_STRING_ARRAY: ("String values are:",
                                               list(value.string_array_value)),
        ParameterType.PARAMETER_NOT_SET: ("Parameter not set.", None),
    }
    if value.type not in labels:
        raise CliError(f"Unknown parameter type '{value.type}'")
    return labels[value.type]


def _client(node: CliNode, node_name: str, timeout_s: float) -> Any:
    from rclpy.parameter_client import AsyncParameterClient

    full_name = absolute_node_name(node_name)
    if not node.wait_for_node(full_name, timeout_s):
        raise CliError("Node not found")
    client = AsyncParameterClient(node.node, full_name)
    if not node.spin_until(client.services_are_ready, timeout_s):
        raise CliError("Wait for service timed out waiting for parameter services for node "
                       f"{full_name}")
    return client


def _list_names(node: CliNode, client: Any, timeout_s: float, prefixes: list[str]) -> list[str]:
    reply = node.spin_until_future(client.list_parameters(prefixes=prefixes or None), timeout_s)
    return sorted(reply.result.names)


def run_list(args: argparse.Namespace) -> int:
    """``param list``."""
    regex = re.compile(args.filter) if args.filter else None
    with cli_node(args) as node:
        if args.node_name:
            targets = [absolute_node_name(args.node_name)]
            if not node.wait_for_node(targets[0], args.timeout, args.include_hidden_nodes):
                raise CliError("Node not found")
        else:
            targets = node.node_names(args.include_hidden_nodes)
        for full_name in sorted(targets):
            try:
                client = _client(node, full_name, args.timeout)
                names = _list_names(node, client, args.timeout, args.param_prefixes)
            except CliError as error:
                print(f"{full_name}: {error}", file=sys.stderr)
                continue
            if regex is not None:
                names = [n for n in names if regex.match(n)]
            if not args.node_name and names:
                print(f"{full_name}:")
            types: dict[str, str] = {}
            if args.param_type and names:
                reply = node.spin_until_future(client.describe_parameters(names), args.timeout)
                types = {d.name: PARAMETER_TYPE_NAMES.get(d.type, str(d.type))
                         for d in reply.descriptors}
            for name in names:
                print(f"  {name} (type: {types[name]})" if args.param_type else f"  {name}")
    return 0


def run_get(args: argparse.Namespace) -> int:
    """``param get``."""
    with cli_node(args) as node:
        client = _client(node, args.node_name, args.timeout)
        reply = node.spin_until_future(client.get_parameters([args.parameter_name]),
                                       args.timeout)
    if not reply.values:
        raise CliError("Parameter not set")
    label, value = value_label(reply.values[0])
    if args.hide_type:
        print(value)
    else:
        print(label, value) if value is not None else print(label)
    return 0


def run_set(args: argparse.Namespace) -> int:
    """``param set``: the node's refusal reason and exit code 1 when it refuses."""
    from rcl_interfaces.msg import Parameter
    from rclpy.parameter import get_parameter_value

    parameter = Parameter(name=args.parameter_name,
                          value=get_parameter_value(string_value=args.value))
    with cli_node(args) as node:
        client = _client(node, args.node_name, args.timeout)
        reply = node.spin_until_future(client.set_parameters([parameter]), args.timeout)
    result = reply.results[0]
    if result.successful:
        print("Set parameter successful" + (f": {result.reason}" if result.reason else ""))
        return 0
    print("Setting parameter failed" + (f": {result.reason}" if result.reason else ""),
          file=sys.stderr)
    return 1


def _insert(mapping: dict[str, Any], name: str, value: Any) -> None:
    head, dot, rest = name.partition(".")
    if dot:
        _insert(mapping.setdefault(head, {}), rest, value)
    else:
        mapping[name] = value


def run_dump(args: argparse.Namespace) -> int:
    """``param dump``: ros2's YAML (nested by the ``.`` in names, keys sorted)."""
    from rclpy.parameter import parameter_value_to_python

    full_name = absolute_node_name(args.node_name)
    with cli_node(args) as node:
        client = _client(node, full_name, args.timeout)
        names = _list_names(node, client, args.timeout, [])
        reply = node.spin_until_future(client.get_parameters(names), args.timeout)
    parameters: dict[str, Any] = {}
    for name, value in zip(names, reply.values, strict=True):
        _insert(parameters, name, parameter_value_to_python(value))
    print(yaml.dump({full_name: {"ros__parameters": parameters}}, default_flow_style=False))
    return 0


def build_parser(prog: str) -> argparse.ArgumentParser:
    """The command-line options of every verb."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description="Parameters of the nodes on the domain, as 'ros2 param' (see the doc).")
    verbs = parser.add_subparsers(dest="verb", metavar="VERB", title="verbs")
    verbs.required = True

    def verb(name: str, text: str, func: Any, node_required: bool = True) -> Any:
        sub = verbs.add_parser(name, help=text)
        add_node_arguments(sub)
        sub.add_argument("node_name", nargs=None if node_required else "?",
                         help="Name of the ROS node")
        sub.add_argument("--include-hidden-nodes", action="store_true",
                         help="Consider hidden nodes as well")
        sub.add_argument("--timeout", metavar="N", type=non_negative_seconds,
                         default=DEFAULT_TIMEOUT_S,
                         help="Wait for N seconds until the node and its parameter services "
                              "become available (default %(default)s sec)")
        sub.set_defaults(func=func)
        return sub

    listing = verb("list", "Output a list of available parameters", run_list, False)
    listing.add_argument("--filter", help="Only parameters matching this regex (re syntax)")
    listing.add_argument("--param-prefixes", nargs="+", default=[],
                         help="Only list parameters with the provided prefixes")
    listing.add_argument("--param-type", action="store_true",
                         help="Print parameter types with parameter names")
    get = verb("get", "Get parameter", run_get)
    get.add_argument("parameter_name", help="Name of the parameter")
    get.add_argument("--hide-type", action="store_true", help="Hide the type information")
    setter = verb("set", "Set parameter", run_set)
    setter.add_argument("parameter_name", help="Name of the parameter")
    setter.add_argument("value", help="Value of the parameter (YAML: true, 3, 0.5, [1, 2], text)")
    verb("dump", "Show all of the parameters of a node in a YAML file format", run_dump)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one verb; argv[0] is the program name."""
    argv = list(sys.argv if argv is None else argv)
    return run_verb(build_parser("qddleg param"), argv)


if __name__ == "__main__":
    sys.exit(main())
