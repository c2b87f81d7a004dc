"""Shared machinery of the ROS CLI verbs ``qddleg topic|param|node|service``.

The PyPI route has no ``ros2`` CLI (no ros2cli, no rosidl_runtime_py); these verbs stand in
for ``ros2 topic``, ``ros2 param``, ``ros2 node`` and ``ros2 service`` with the same arguments
and output. They work on any topic and node of the domain: message types come from the ROS
graph and are imported by name (:func:`message_class`), never from the project's contract.

Like ``ros2 ... --no-daemon`` every call is a fresh hidden node (``_qddleg_cli_<pid>``) that
waits ``--spin-time`` seconds for discovery before it reads the graph (there is no daemon
that already knows it). A verb that targets one node waits for it up to ``--timeout``.
"""

from __future__ import annotations

import argparse
import array
import importlib
import math
import os
import sys
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import yaml

from qddleg_ros.node_support import apply_local_ros_environment

DEFAULT_SPIN_TIME_S = 1.0
"""Discovery wait of a fresh CLI node (ros2's ``--spin-time`` without its daemon is 0.5 s); then
:meth:`CliNode.settle` waits on while the graph still changes (on a loaded two-core machine a
new participant sometimes needed longer to see every endpoint of a big node)."""

SETTLE_QUIET_S = 0.3
SETTLE_LIMIT_S = 3.0
"""After ``--spin-time`` the graph is read once it has not changed for 0.3 s (at most 3 s
more)."""

TOPIC_WAIT_S = 5.0
"""How long a verb on one topic (echo, info) waits for it to appear before it gives up."""

NODE_NAME_PREFIX = "_qddleg_cli"
"""Hidden node name (a leading underscore), as ros2cli's ``_ros2cli_<pid>``."""

DEFAULT_TRUNCATE_LENGTH = 128
"""``ros2 topic echo``'s default truncation of arrays, bytes and strings."""


class CliError(Exception):
    """A verb's failure: printed to stderr, exit code 1 (ros2cli returns the text likewise)."""


def non_negative_seconds(text: str) -> float:
    """argparse type: a finite number of seconds >= 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not math.isfinite(value) or value < 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number of seconds >= 0")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer > 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def add_node_arguments(parser: argparse.ArgumentParser) -> None:
    """``--spin-time`` and ``--use-sim-time``, as ros2cli's direct node takes them."""
    parser.add_argument(
        "--spin-time", type=non_negative_seconds, default=DEFAULT_SPIN_TIME_S,
        help="seconds to wait for discovery before reading the graph (default %(default)s)",
    )
    parser.add_argument(
        "-s", "--use-sim-time", action="store_true",
        help="enable ROS simulation time (the CLI node's clock follows /clock)",
    )


def run_verb(parser: argparse.ArgumentParser, argv: list[str]) -> int:
    """Parse ``argv`` (program name first) and run the chosen verb's ``func(args)``."""
    args = parser.parse_args(argv[1:])
    try:
        result = args.func(args)
    except CliError as error:
        print(str(error), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    return int(result or 0)


class CliNode:
    """A hidden rclpy node in its own context, with an executor, for one CLI call."""

    def __init__(self, spin_time_s: float = DEFAULT_SPIN_TIME_S, use_sim_time: bool = False,
                 name: str | None = None) -> None:
        apply_local_ros_environment()
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        self.context = Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(
            name or f"{NODE_NAME_PREFIX}_{os.getpid()}",
            context=self.context,
            start_parameter_services=False,
            parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)],
            automatically_declare_parameters_from_overrides=True,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.spin_for(spin_time_s)
        self.settle()

    def graph_snapshot(self) -> tuple[Any, ...]:
        """What the graph shows now: nodes, topics, services (compared by :meth:`settle`)."""
        node = self.node
        return (sorted(node.get_node_names_and_namespaces()),
                sorted((n, tuple(t)) for n, t in node.get_topic_names_and_types()),
                sorted((n, tuple(t)) for n, t in node.get_service_names_and_types()))

    def settle(self, quiet_s: float = SETTLE_QUIET_S, limit_s: float = SETTLE_LIMIT_S) -> None:
        """Spin on until the graph has not changed for ``quiet_s`` (at most ``limit_s``).

        A fresh participant learns the other nodes' endpoints over a while; reading the
        graph once after a fixed wait missed topics of big nodes on a loaded machine.
        """
        deadline = time.monotonic() + limit_s
        last = self.graph_snapshot()
        quiet_since = time.monotonic()
        while self.ok() and time.monotonic() < deadline:
            self.spin_once(0.05)
            now = self.graph_snapshot()
            if now != last:
                last, quiet_since = now, time.monotonic()
            elif time.monotonic() - quiet_since >= quiet_s:
                return

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        import rclpy

        self.executor.shutdown(timeout_sec=0.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def ok(self) -> bool:
        """Whether the context still runs (Ctrl-C shuts it down)."""
        return bool(self.context.ok())

    def spin_once(self, timeout_s: float = 0.1) -> None:
        """One executor step; a shutdown by a signal becomes KeyboardInterrupt."""
        from rclpy.executors import ExternalShutdownException

        try:
            self.executor.spin_once(timeout_sec=timeout_s)
        except ExternalShutdownException:
            raise KeyboardInterrupt from None

    def spin_for(self, seconds: float) -> None:
        """Spin for ``seconds`` (discovery, callbacks)."""
        deadline = time.monotonic() + seconds
        while self.ok() and time.monotonic() < deadline:
            self.spin_once(min(0.05, max(0.0, deadline - time.monotonic())))

    def spin_until(self, predicate: Callable[[], bool], timeout_s: float | None) -> bool:
        """Spin until ``predicate`` holds or ``timeout_s`` passes (None: forever)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while self.ok():
            if predicate():
                return True
            if deadline is not None and time.monotonic() >= deadline:
                return bool(predicate())
            self.spin_once(0.05)
        raise KeyboardInterrupt

    def spin_until_future(self, future: Any, timeout_s: float) -> Any:
        """The future's result, or a CliError when it does not complete in ``timeout_s``."""
        if not self.spin_until(future.done, timeout_s):
            raise CliError("no reply within the timeout")
        if future.exception() is not None:
            raise CliError(f"call failed: {future.exception()}")
        return future.result()

    # --- graph ------------------------------------------------------------------------

    def expand_topic(self, name: str) -> str:
        """``name`` resolved as ros2 does (a relative name in the CLI node's namespace ``/``)."""
        from rclpy.exceptions import InvalidTopicNameException
        from rclpy.expand_topic_name import expand_topic_name
        from rclpy.validate_full_topic_name import validate_full_topic_name

        try:
            expanded = str(expand_topic_name(name, self.node.get_name(),
                                             self.node.get_namespace()))
            validate_full_topic_name(expanded)
        except (ValueError, InvalidTopicNameException) as error:
            raise CliError(str(error)) from None
        return expanded

    def topic_types(self, name: str) -> list[str]:
        """The types the graph knows for topic ``name`` (empty: not published or subscribed)."""
        expanded = self.expand_topic(name)
        for topic, types in self.node.get_topic_names_and_types():
            if topic == expanded:
                return list(types)
        return []

    def wait_for_topic(self, topic: str, timeout_s: float | None) -> list[str]:
        """The topic's types once the graph shows it (empty after ``timeout_s``)."""
        self.spin_until(lambda: bool(self.topic_types(topic)), timeout_s)
        return self.topic_types(topic)

    def message_class_of(self, topic: str, wait: bool) -> type:
        """The message class of ``topic`` from the graph; ``wait``: until it appears."""
        types = self.wait_for_topic(topic, TOPIC_WAIT_S)
        if not types and wait:
            print(f"WARNING: topic [{topic}] does not appear to be published yet", flush=True)
            types = self.wait_for_topic(topic, None)
        if not types:
            raise CliError(f"Could not determine the type for the passed topic {topic}")
        if len(types) > 1:
            raise CliError(f"Cannot echo topic '{topic}', as it contains more than one type: "
                           f"[{', '.join(types)}]")
        return message_class(types[0])

    def node_names(self, include_hidden: bool = False) -> list[str]:
        """Full names of the nodes on the domain (hidden ones, ``_...``, only on request)."""
        found = []
        for name, namespace in self.node.get_node_names_and_namespaces():
            if not name or (name.startswith("_") and not include_hidden):
                continue
            found.append(namespace + ("" if namespace.endswith("/") else "/") + name)
        return found

    def wait_for_node(self, full_name: str, timeout_s: float,
                      include_hidden: bool = False) -> bool:
        """Whether node ``full_name`` shows up within ``timeout_s``."""
        return self.spin_until(lambda: full_name in self.node_names(include_hidden), timeout_s)


@contextmanager
def cli_node(args: argparse.Namespace) -> Iterator[CliNode]:
    """A :class:`CliNode` from the parsed ``--spin-time`` / ``--use-sim-time``."""
    node = CliNode(float(getattr(args, "spin_time", DEFAULT_SPIN_TIME_S)),
                   bool(getattr(args, "use_sim_time", False)))
    try:
        yield node
    finally:
        node.close()


def absolute_node_name(name: str) -> str:
    """``talker`` -> ``/talker`` (ros2's get_absolute_node_name)."""
    return name if name.startswith("/") else "/" + name


# --- message types and YAML ------------------------------------------------------------


def message_class(type_name: str) -> type:
    """Class of ``package/msg/Name`` (or ``package/Name``), as rosidl_runtime_py's get_message.

    Raises:
        CliError: The type's package is not installed or has no such message.
    """
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise CliError(f"The message type '{type_name}' is invalid")
    package, kind, name = parts
    try:
        cls = getattr(importlib.import_module(f"{package}.{kind}"), name)
    except (ImportError, AttributeError, ValueError):
        raise CliError(f"The message type '{type_name}' is invalid (its package is not "
                       "installed in this Python environment)") from None
    return cls  # type: ignore[no-any-return]


def _type_name(value_type: Any) -> str:
    from rosidl_parser import definition

    if isinstance(value_type, definition.BasicType):
        return str(value_type.typename)
    if isinstance(value_type, definition.AbstractString):
        return "string"
    if isinstance(value_type, definition.AbstractWString):
        return "wstring"
    if isinstance(value_type, definition.NamedType):
        return str(value_type.name)
    if isinstance(value_type, definition.NamespacedType):
        return "/".join(value_type.namespaced_name())
    return "unknown"


def _abbreviated_array(value: Any, field_type: Any) -> str:
    from rosidl_parser import definition

    name = _type_name(field_type.value_type)
    if isinstance(field_type, definition.Array):
        return f"<array type: {name}[{field_type.size}]>"
    if isinstance(field_type, definition.BoundedSequence):
        return f"<sequence type: {name}[{field_type.maximum_size}], length: {len(value)}>"
    if isinstance(field_type, definition.UnboundedSequence):
        return f"<sequence type: {name}, length: {len(value)}>"
    return "unknown"


def message_to_ordereddict(msg: Any, *, truncate_length: int | None = None,
                           no_arr: bool = False, no_str: bool = False) -> OrderedDict[str, Any]:
    """A message as an ordered mapping of its fields (rosidl_runtime_py's, same rules)."""
    result: OrderedDict[str, Any] = OrderedDict()
    for field_name, field_type in zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES,
                                      strict=True):
        result[field_name] = convert_value(
            getattr(msg, field_name, None), field_type=field_type,
            truncate_length=truncate_length, no_arr=no_arr, no_str=no_str,
        )
    return result


def convert_value(value: Any, *, field_type: Any = None, truncate_length: int | None = None,
                   no_arr: bool = False, no_str: bool = False) -> Any:
    import numpy

    def item(v: Any) -> Any:
        return convert_value(v, truncate_length=truncate_length, no_arr=no_arr, no_str=no_str)

    if isinstance(value, bytes):
        text = "".join(chr(c) for c in value[:truncate_length])
        return text + "..." if truncate_length is not None and len(value) > truncate_length \
            else text
    if isinstance(value, str):
        if no_str:
            return f"<string length: <{len(value)}>>"
        if truncate_length is not None and len(value) > truncate_length:
            return value[:truncate_length] + "..."
        return value
    if isinstance(value, list | tuple | array.array | numpy.ndarray):
        kind = tuple if isinstance(value, tuple) else list
        if no_arr and field_type is not None:
            return _abbreviated_array(value, field_type)
        if truncate_length is not None and len(value) > truncate_length:
            return kind([item(v) for v in value[:truncate_length]] + ["..."])
        return kind([item(v) for v in value])
    if isinstance(value, dict):
        return {convert_value(k): item(v) for k, v in value.items()}
    if isinstance(value, numpy.number):
        return value.item()
    if isinstance(value, bool | float | int) or value is None:
        return value
    return message_to_ordereddict(value, truncate_length=truncate_length, no_arr=no_arr,
                                  no_str=no_str)


class _MessageDumper(yaml.Dumper):
    """yaml.Dumper writing ordered mappings in field order (not sorted), as ros2 echo does."""


def _represent_ordereddict(dumper: yaml.Dumper, data: OrderedDict[str, Any]) -> yaml.Node:
    items = [(dumper.represent_data(k), dumper.represent_data(v)) for k, v in data.items()]
    return yaml.nodes.MappingNode("tag:yaml.org,2002:map", items)


_MessageDumper.add_representer(OrderedDict, _represent_ordereddict)


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """A message as YAML text, as rosidl_runtime_py.message_to_yaml (``ros2 topic echo``)."""
    return str(yaml.dump(
        message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr,
                               no_str=no_str),
        Dumper=_MessageDumper, allow_unicode=True, width=sys.maxsize,
        default_flow_style=flow_style,
    ))


def adapted_qos(node: CliNode, topic: str, warn: Callable[[str], None] = print) -> Any:
    """ros2 topic echo's QoS: ``sensor_data`` made reliable / transient local when every
    publisher offers it (so a latched topic's last message arrives), else best effort /
    volatile, which match every publisher."""
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    profile = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
    infos = node.node.get_publishers_info_by_topic(node.expand_topic(topic))
    if not infos:
        return profile
    reliable = sum(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    transient = sum(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    if reliable == len(infos):
        profile.reliability = ReliabilityPolicy.RELIABLE
    elif reliable:
        warn("Some, but not all, publishers are offering QoSReliabilityPolicy.RELIABLE. "
             "Falling back to QoSReliabilityPolicy.BEST_EFFORT as it will connect to all "
             "publishers")
    if transient == len(infos):
        profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
    elif transient:
        warn("Some, but not all, publishers are offering QoSDurabilityPolicy.TRANSIENT_LOCAL. "
             "Falling back to QoSDurabilityPolicy.VOLATILE as it will connect to all "
             "publishers")
    return profile
