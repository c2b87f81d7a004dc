"""``qddleg call <service> [true|false]``: call one of the qddleg services and print the reply.

The PyPI route has no ``ros2`` CLI; this stands in for ``ros2 service call`` on the contract's
std_srvs services: ``optimise``, ``jump``, ``hop``, ``stop``, ``reset``, ``tare``,
``record/start``, ``record/stop`` (Trigger) and ``enable true|false`` (SetBool). A full service
name (``/qddleg/optimise``) works too. ``--namespace leg1`` calls the stack started with
``qddleg bringup --namespace leg1`` (``/leg1/qddleg/optimise``). Exit code 0 when the service
replied success, 1 when it replied failure, 2 when it could not be reached or the arguments
are wrong.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from qddleg_msgs_py import names
from qddleg_ros.node_support import apply_local_ros_environment

TRIGGER_SERVICES = {
    "optimise": names.OPTIMISE_SERVICE,
    "jump": names.JUMP_SERVICE,
    "stop": names.STOP_SERVICE,
    "hop": names.HOP_SERVICE,
    "reset": names.RESET_SERVICE,
    "tare": names.TARE_SERVICE,
    "record/start": names.RECORD_START_SERVICE,
    "record/stop": names.RECORD_STOP_SERVICE,
}
SETBOOL_SERVICES = {"enable": names.ENABLE_SERVICE}


def resolve(service: str) -> tuple[str, str]:
    """``(contract service name, "trigger" | "setbool")`` for a short or full name (the
    contract's names are relative: ``qddleg/optimise``, resolved in the caller's namespace)."""
    short = service.removeprefix("/").removeprefix("qddleg/")
    if short in TRIGGER_SERVICES:
        return TRIGGER_SERVICES[short], "trigger"
    if short in SETBOOL_SERVICES:
        return SETBOOL_SERVICES[short], "setbool"
    known = sorted([*TRIGGER_SERVICES, *SETBOOL_SERVICES])
    raise ValueError(f"unknown service {service!r}; known: {known}")


def positive_seconds(text: str) -> float:
    """An argparse type: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number of seconds > 0")
    return value


def build_parser(prog: str) -> argparse.ArgumentParser:
    """The command-line options."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n")[0])
    parser.add_argument(
        "service", help="optimise, jump, stop, reset, tare, record/start, record/stop, enable"
    )
    parser.add_argument(
        "value", nargs="?", choices=("true", "false"), help="for enable: true or false"
    )
    parser.add_argument(
        "--namespace", default="",
        help="namespace of the stack to call (e.g. leg1, as given to bringup --namespace)",
    )
    parser.add_argument(
        "--timeout", type=positive_seconds, default=30.0,
        help="seconds (> 0) to wait for the service and its reply (default %(default)s)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Call the service; argv[0] is the program name."""
    argv = list(sys.argv if argv is None else argv)
    args = build_parser(argv[0] if argv else "qddleg call").parse_args(argv[1:])
    try:
        service_name, kind = resolve(args.service)
    except ValueError as error:
        print(f"qddleg call: {error}", file=sys.stderr)
        return 2
    try:
        namespace = names.normalise_namespace(args.namespace)
    except ValueError as error:
        print(f"qddleg call: {error}", file=sys.stderr)
        return 2
    service_name = names.namespaced(namespace, service_name)
    if kind == "setbool" and args.value is None:
        print(f"qddleg call: {args.service} needs true or false", file=sys.stderr)
        return 2
    apply_local_ros_environment()
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_srvs.srv import SetBool, Trigger

    rclpy.init(args=None)
    node = rclpy.create_node("qddleg_call")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        service_type = Trigger if kind == "trigger" else SetBool
        client = node.create_client(service_type, service_name)
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(f"qddleg call: {service_name} is not available", file=sys.stderr)
            return 2
        request = service_type.Request()
        if kind == "setbool":
            request.data = args.value == "true"
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=args.timeout)
        if not future.done() or future.result() is None:
            print(f"qddleg call: no reply from {service_name}", file=sys.stderr)
            return 2
        reply = future.result()
        print(f"{service_name}: success={reply.success} message={reply.message}")
        return 0 if reply.success else 1
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
