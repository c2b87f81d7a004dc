"""``qddleg service list``: ``ros2 service list`` on the PyPI route.

``list [-t] [-c] [--include-hidden-services]`` -- the service names of the domain (``-t``
with their types). Calling the project's services: ``qddleg call`` (``ros2 service call`` on
a full ROS 2 install, where ``ros2 service ...`` also does what this does).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from qddleg_ros.tools._ros_cli import add_node_arguments, cli_node, run_verb


def run_list(args: argparse.Namespace) -> int:
    """``service list``."""
    from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

    with cli_node(args) as node:
        services = [(name, list(types))
                    for name, types in node.node.get_service_names_and_types()
                    if args.include_hidden_services or not topic_or_service_is_hidden(name)]
    if args.count_services:
        print(len(services))
        return 0
    for name, types in services:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def build_parser(prog: str) -> argparse.ArgumentParser:
    """The command-line options."""
    parser = argparse.ArgumentParser(
        prog=prog, description="Services on the domain, as 'ros2 service' (see the doc).")
    verbs = parser.add_subparsers(dest="verb", metavar="VERB", title="verbs")
    verbs.required = True
    listing = verbs.add_parser("list", help="Output a list of available services")
    add_node_arguments(listing)
    listing.add_argument("-t", "--show-types", action="store_true",
                         help="Additionally show the service type")
    listing.add_argument("-c", "--count-services", action="store_true",
                         help="Only display the number of services discovered")
    listing.add_argument("--include-hidden-services", action="store_true",
                         help="Consider hidden services as well")
    listing.set_defaults(func=run_list)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the verb; argv[0] is the program name."""
    argv = list(sys.argv if argv is None else argv)
    return run_verb(build_parser("qddleg service"), argv)


if __name__ == "__main__":
    sys.exit(main())
