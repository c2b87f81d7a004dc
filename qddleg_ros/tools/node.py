"""``qddleg node list|info``: ``ros2 node`` on the PyPI route.

* ``list [-a] [-c]`` -- the full names of the nodes on the domain, sorted (``-a``: hidden ones
  too, e.g. the CLI's own ``_qddleg_cli_<pid>``; ``-c``: only their number).
* ``info NODE [--include-hidden]`` -- (waiting up to 5 s for it to appear) its subscribers,
  publishers, service servers and clients, action servers and clients, each ``name: type``,
  as ``ros2 node info`` prints them.

On a full ROS 2 install ``ros2 node ...`` does the same.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from qddleg_ros.tools._ros_cli import (
    TOPIC_WAIT_S,
    CliError,
    add_node_arguments,
    cli_node,
    run_verb,
)


def run_list(args: argparse.Namespace) -> int:
    """``node list``."""
    with cli_node(args) as node:
        names = sorted(node.node_names(args.all))
    if args.count_nodes:
        print(len(names))
    elif names:
        if len(set(names)) < len(names):
            print("WARNING: Be aware that there are nodes in the graph that share an exact "
                  "name, which can have unintended side effects.", file=sys.stderr)
        print(*names, sep="\n")
    return 0


def _print_section(title: str, names_and_types: list[tuple[str, list[str]]],
                   include_hidden: bool) -> None:
    from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

    print(f"  {title}:")
    shown = [(n, t) for n, t in sorted(names_and_types)
             if include_hidden or not topic_or_service_is_hidden(n)]
    print(*[f"    {name}: {', '.join(types)}" for name, types in shown], sep="\n")


def run_info(args: argparse.Namespace) -> int:
    """``node info``."""
    import rclpy.action

    with cli_node(args) as node:
        full_name = args.node_name
        if node.wait_for_node(full_name, TOPIC_WAIT_S, include_hidden=True):
            node.settle()  # its endpoints are discovered over a while too
        count = node.node_names(True).count(full_name)
        if count == 0:
            raise CliError(f"Unable to find node '{full_name}'")
        if count > 1:
            print(f'There are {count} nodes in the graph with the exact name "{full_name}". '
                  "You are seeing information about only one of them.", file=sys.stderr)
        namespace, _, name = full_name.rpartition("/")
        namespace = namespace or "/"
        graph: Any = node.node
        print(full_name)
        hidden = args.include_hidden
        _print_section("Subscribers",
                       graph.get_subscriber_names_and_types_by_node(name, namespace), hidden)
        _print_section("Publishers",
                       graph.get_publisher_names_and_types_by_node(name, namespace), hidden)
        _print_section("Service Servers",
                       graph.get_service_names_and_types_by_node(name, namespace), hidden)
        _print_section("Service Clients",
                       graph.get_client_names_and_types_by_node(name, namespace), hidden)
        _print_section("Action Servers", rclpy.action.get_action_server_names_and_types_by_node(
            graph, name, namespace), hidden)
        _print_section("Action Clients", rclpy.action.get_action_client_names_and_types_by_node(
            graph, name, namespace), hidden)
    return 0


def build_parser(prog: str) -> argparse.ArgumentParser:
    """The command-line options of every verb."""
    parser = argparse.ArgumentParser(
        prog=prog, description="Nodes on the domain, as 'ros2 node' (see the module doc).")
    verbs = parser.add_subparsers(dest="verb", metavar="VERB", title="verbs")
    verbs.required = True
    listing = verbs.add_parser("list", help="Output a list of available nodes")
    add_node_arguments(listing)
    listing.add_argument("-a", "--all", action="store_true",
                         help="Display all nodes even hidden ones")
    listing.add_argument("-c", "--count-nodes", action="store_true",
                         help="Only display the number of nodes discovered")
    listing.set_defaults(func=run_list)
    info = verbs.add_parser("info", help="Output information about a node")
    add_node_arguments(info)
    info.add_argument("node_name", help="Fully qualified node name to request information")
    info.add_argument("--include-hidden", action="store_true",
                      help="Display hidden topics, services, and actions as well")
    info.set_defaults(func=run_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one verb; argv[0] is the program name."""
    argv = list(sys.argv if argv is None else argv)
    return run_verb(build_parser("qddleg node"), argv)


if __name__ == "__main__":
    sys.exit(main())
