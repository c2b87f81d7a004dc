"""``qddleg topic list|echo|hz|bw|info``: ``ros2 topic`` on the PyPI route.

Same arguments and output as ``ros2 topic`` (Jazzy) for any topic of the domain:

* ``list [-t] [-c] [-v] [--include-hidden-topics]`` -- the topic names (``-t`` with types).
* ``echo TOPIC [TYPE] [--once] [--timeout S] [--no-arr] [--no-str] [-f | -l N] [--field F]``
  -- each message as YAML followed by ``---``; the type comes from the graph (or TYPE) and is
  imported by name; the QoS adapts to the publishers (reliable / transient local when all of
  them offer it: a latched topic's last message arrives, as with ros2's QoS adaptation).
* ``hz TOPIC... [--window N] [--wall-time] [--filter EXPR]`` -- every second
  ``average rate: R`` and ``min: ... max: ... std dev: ... window: N`` over the last N
  inter-arrival times (received on the CLI node's clock; ``-s`` for ``/clock``).
* ``bw TOPIC [--window N]`` -- bandwidth of the serialised messages over the last N.
* ``info TOPIC [-v]`` -- type, publisher and subscription counts (``-v``: every endpoint with
  its node and QoS).

On a full ROS 2 install ``ros2 topic ...`` does the same.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

from qddleg_ros.tools._ros_cli import (
    DEFAULT_TRUNCATE_LENGTH,
    TOPIC_WAIT_S,
    CliError,
    CliNode,
    adapted_qos,
    add_node_arguments,
    cli_node,
    message_class,
    message_to_yaml,
    non_negative_seconds,
    positive_int,
    run_verb,
)

DEFAULT_HZ_WINDOW = 10000
DEFAULT_BW_WINDOW = 100


# --- statistics (ROS-free) -------------------------------------------------------------


class RateStatistics:
    """``ros2 topic hz``'s statistics of one topic: the last ``window`` inter-arrival times.

    Receipt times are nanoseconds on one clock; a time that goes back (a ``/clock`` reset)
    starts over, as ros2's ROSTopicHz does.
    """

    def __init__(self, window: int) -> None:
        self.window = int(window)
        self.deltas_ns: list[int] = []
        self.first_ns = -1
        self.last_ns = 0
        self.last_reported_ns = 0
        self.lock = threading.Lock()

    def add(self, now_ns: int) -> None:
        """A message received at ``now_ns``."""
        with self.lock:
            if now_ns == 0:  # the clock is not running yet (sim time before /clock)
                self.deltas_ns.clear()
                return
            if self.first_ns < 0 or self.first_ns > now_ns:
                self.first_ns = now_ns
                self.last_ns = now_ns
                self.deltas_ns.clear()
                return
            self.deltas_ns.append(now_ns - self.last_ns)
            self.last_ns = now_ns
            if len(self.deltas_ns) > self.window:
                del self.deltas_ns[0]

    def report(self) -> tuple[float, float, float, float, int] | None:
        """``(rate_hz, min_s, max_s, std_dev_s, window)``; None without a new message."""
        with self.lock:
            if not self.deltas_ns or self.last_ns == self.last_reported_ns:
                return None
            n = len(self.deltas_ns)
            mean = sum(self.deltas_ns) / n
            std_dev = math.sqrt(sum((d - mean) ** 2 for d in self.deltas_ns) / n)
            self.last_reported_ns = self.last_ns
            rate = 1e9 / mean if mean > 0 else 0.0
            return (rate, min(self.deltas_ns) * 1e-9, max(self.deltas_ns) * 1e-9,
                    std_dev * 1e-9, n)


def format_rate(stats: tuple[float, float, float, float, int]) -> str:
    """ros2 topic hz's two lines for one topic."""
    rate, low, high, std_dev, window = stats
    return (f"average rate: {rate:.3f}\n\tmin: {low:.3f}s max: {high:.3f}s "
            f"std dev: {std_dev:.5f}s window: {window}")


def rate_table(rows: list[tuple[str, tuple[float, float, float, float, int]]]) -> str:
    """ros2 topic hz's table for several topics."""
    header = ["topic", "rate", "min_delta", "max_delta", "std_dev", "window"]
    cells = [[topic, f"{s[0]:.3f}", f"{s[1]:.3f}", f"{s[2]:.3f}", f"{s[3]:.5f}", str(s[4])]
             for topic, s in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) for i, h in enumerate(header)]
    lines = ["   ".join(h.center(w) for h, w in zip(header, widths, strict=True)),
             "=" * (sum(widths) + 3 * (len(header) - 1))]
    lines += ["   ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(lines) + "\n"


class BandwidthStatistics:
    """``ros2 topic bw``: sizes and receipt times of the last ``window`` messages."""

    def __init__(self, window: int) -> None:
        self.window = int(window)
        self.samples: list[tuple[int, int]] = []  # (receipt ns, bytes)
        self.lock = threading.Lock()

    def add(self, now_ns: int, size_bytes: int) -> None:
        """A message of ``size_bytes`` received at ``now_ns``."""
        with self.lock:
            self.samples.append((now_ns, size_bytes))
            if len(self.samples) > self.window:
                del self.samples[0]

    def report(self, now_ns: int) -> tuple[float, int, float, int, int] | None:
        """``(bytes_per_s, n, mean, min, max)``; None below two messages or on a time reset."""
        with self.lock:
            if len(self.samples) < 2:
                return None
            start_ns = self.samples[0][0]
            if now_ns <= start_ns:
                print("WARNING: time is reset!", file=sys.stderr)
                self.samples.clear()
                return None
            sizes = [s for _, s in self.samples]
            total = sum(sizes)
            return (total / ((now_ns - start_ns) * 1e-9), len(sizes), total / len(sizes),
                    min(sizes), max(sizes))


def format_bandwidth(stats: tuple[float, int, float, int, int]) -> str:
    """ros2 topic bw's two lines (B, KB or MB by the rate, 1000-based)."""
    rate, n, mean, low, high = stats
    if rate < 1000:
        scale, unit, digits = 1.0, "B", 0
    elif rate < 1_000_000:
        scale, unit, digits = 1e3, "KB", 2
    else:
        scale, unit, digits = 1e6, "MB", 2

    def text(value: float) -> str:
        return f"{value / scale:.{digits}f} {unit}"

    return (f"{text(rate)}/s from {n} messages\n\tMessage size mean: {text(mean)} "
            f"min: {text(low)} max: {text(high)}")


# --- verbs -----------------------------------------------------------------------------


def _names_and_types(node: CliNode, include_hidden: bool) -> list[tuple[str, list[str]]]:
    from rclpy.topic_or_service_is_hidden import topic_or_service_is_hidden

    return [(name, list(types)) for name, types in node.node.get_topic_names_and_types()
            if include_hidden or not topic_or_service_is_hidden(name)]


def run_list(args: argparse.Namespace) -> int:
    """``topic list``."""
    with cli_node(args) as node:
        topics = _names_and_types(node, args.include_hidden_topics)
        counts = {name: (node.node.count_publishers(name), node.node.count_subscribers(name))
                  for name, _ in topics} if args.verbose else {}
    if args.count_topics:
        print(len(topics))
        return 0
    if args.verbose:
        for index, title in ((0, "Published"), (1, "Subscribed")):
            kind = "publisher" if index == 0 else "subscriber"
            lines = [f"{title} topics:"]
            for name, types in topics:
                count = counts[name][index]
                if count:
                    lines.append(f" * {name} [{', '.join(types)}] {count} {kind}"
                                 f"{'s' if count > 1 else ''}")
            print("\n".join(lines) + "\n")
        return 0
    for name, types in topics:
        print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0


def _field_path(text: str | None) -> list[str] | None:
    if text is None:
        return None
    path = [part for part in text.split(".") if part]
    if not path:
        raise CliError(f"Invalid field value '{text}'")
    return path


def _filter(expression: str | None) -> Callable[[Any], bool] | None:
    if not expression:
        return None
    code = compile(expression, "<filter>", "eval")
    return lambda m: bool(eval(code, {}, {"m": m}))  # noqa: S307 - the user's own expression


def run_echo(args: argparse.Namespace) -> int:
    """``topic echo``."""
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    field = _field_path(args.field)
    keep = _filter(args.filter_expr)
    truncate = None if args.full_length else args.truncate_length
    with cli_node(args) as node:
        if args.message_type is not None:
            msg_class = message_class(args.message_type)
        else:
            msg_class = node.message_class_of(args.topic_name, wait=False)
        profile = adapted_qos(node, args.topic_name)
        if args.qos_reliability is not None:
            profile.reliability = (ReliabilityPolicy.RELIABLE if args.qos_reliability ==
                                   "reliable" else ReliabilityPolicy.BEST_EFFORT)
        if args.qos_durability is not None:
            profile.durability = (DurabilityPolicy.TRANSIENT_LOCAL if args.qos_durability ==
                                  "transient_local" else DurabilityPolicy.VOLATILE)
        if args.qos_depth is not None:
            profile.depth = args.qos_depth
        printed = [0]

        def on_message(msg: Any) -> None:
            if args.once and printed[0]:
                return
            part = msg
            for name in field or ():
                try:
                    part = getattr(part, name)
                except AttributeError as error:
                    raise CliError(f"Invalid field '{'.'.join(field or ())}': {error}") from None
            if keep is not None and not keep(part):
                return
            if not hasattr(part, "get_fields_and_field_types"):
                print(part, end="\n---\n", flush=True)  # a selected primitive field, as ros2
            else:
                print(message_to_yaml(part, truncate_length=truncate, no_arr=args.no_arr,
                                      no_str=args.no_str, flow_style=args.flow_style),
                      end="---\n", flush=True)
            printed[0] += 1

        node.node.create_subscription(msg_class, args.topic_name, on_message, profile)
        done = node.spin_until(lambda: args.once and printed[0] > 0, args.timeout)
        if args.timeout is not None and not printed[0] and not done:
            return 0  # ros2 echo --timeout: quietly ends
    return 0


def _clock_now_ns(node: CliNode, wall_time: bool) -> Callable[[], int]:
    from rclpy.clock import Clock, ClockType

    clock = Clock(clock_type=ClockType.SYSTEM_TIME) if wall_time else node.node.get_clock()
    return lambda: int(clock.now().nanoseconds)


def _steady_timer(node: CliNode, period_s: float, callback: Callable[[], None]) -> Any:
    """A timer that ticks on the steady clock (it keeps printing when /clock stops)."""
    from rclpy.clock import Clock, ClockType

    return node.node.create_timer(period_s, callback,
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))


def run_hz(args: argparse.Namespace) -> int:
    """``topic hz``."""
    from rclpy.qos import qos_profile_sensor_data

    keep = _filter(args.filter_expr)
    with cli_node(args) as node:
        now_ns = _clock_now_ns(node, args.use_wtime)
        statistics: dict[str, RateStatistics] = {}
        for topic in args.topic_name:
            msg_class = node.message_class_of(topic, wait=True)
            stats = statistics[topic] = RateStatistics(args.window_size)

            def on_message(msg: Any, stats: RateStatistics = stats) -> None:
                if keep is None or keep(msg):
                    stats.add(now_ns())

            # without a filter the bytes suffice (a 1 kHz JointState is not deserialised)
            node.node.create_subscription(msg_class, topic, on_message, qos_profile_sensor_data,
                                          raw=keep is None)
            if len(args.topic_name) > 1:
                print(f"Subscribed to [{topic}]", flush=True)

        def report() -> None:
            rows = [(t, r) for t, s in statistics.items() if (r := s.report()) is not None]
            if len(statistics) == 1 and rows:
                print(format_rate(rows[0][1]), flush=True)
            elif rows:
                print(rate_table(rows), flush=True)

        _steady_timer(node, 1.0, report)
        node.spin_until(lambda: False, None)
    return 0


def run_bw(args: argparse.Namespace) -> int:
    """``topic bw``."""
    from rclpy.qos import qos_profile_sensor_data

    with cli_node(args) as node:
        now_ns = _clock_now_ns(node, False)
        msg_class = node.message_class_of(args.topic, wait=True)
        stats = BandwidthStatistics(args.window)
        node.node.create_subscription(msg_class, args.topic,
                                      lambda data: stats.add(now_ns(), len(data)),
                                      qos_profile_sensor_data, raw=True)
        print(f"Subscribed to [{args.topic}]", flush=True)

        def report() -> None:
            result = stats.report(now_ns())
            if result is not None:
                print(format_bandwidth(result), flush=True)

        _steady_timer(node, 1.0, report)
        node.spin_until(lambda: False, None)
    return 0


def run_info(args: argparse.Namespace) -> int:
    """``topic info``."""
    with cli_node(args) as node:
        name = node.expand_topic(args.topic_name)
        types = node.wait_for_topic(name, TOPIC_WAIT_S)
        if not types:
            raise CliError(f"Unknown topic '{args.topic_name}'")
        end = "\n\n" if args.verbose else "\n"
        print(f"Type: {types[0] if len(types) == 1 else types}", end=end)
        print(f"Publisher count: {node.node.count_publishers(name)}", end=end)
        if args.verbose:
            for info in node.node.get_publishers_info_by_topic(name):
                print(info, end=end)
        print(f"Subscription count: {node.node.count_subscribers(name)}", end=end)
        if args.verbose:
            for info in node.node.get_subscriptions_info_by_topic(name):
                print(info, end=end)
    return 0


def build_parser(prog: str) -> argparse.ArgumentParser:
    """The command-line options of every verb."""
    parser = argparse.ArgumentParser(
        prog=prog, description="Topics of the ROS graph, as 'ros2 topic' (see the module doc).")
    verbs = parser.add_subparsers(dest="verb", metavar="VERB", title="verbs")
    verbs.required = True

    listing = verbs.add_parser("list", help="Output a list of available topics")
    add_node_arguments(listing)
    listing.add_argument("-t", "--show-types", action="store_true",
                         help="Additionally show the topic type")
    listing.add_argument("-c", "--count-topics", action="store_true",
                         help="Only display the number of topics discovered")
    listing.add_argument("--include-hidden-topics", action="store_true",
                         help="Consider hidden topics as well")
    listing.add_argument("-v", "--verbose", action="store_true",
                         help="List full details about each topic")
    listing.set_defaults(func=run_list)

    echo = verbs.add_parser("echo", help="Output messages from a topic")
    add_node_arguments(echo)
    echo.add_argument("topic_name", help="Name of the ROS topic to listen to (e.g. '/chatter')")
    echo.add_argument("message_type", nargs="?",
                      help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    echo.add_argument("--once", action="store_true",
                      help="Print the first message received and then exit.")
    echo.add_argument("--timeout", metavar="N", type=non_negative_seconds, default=None,
                      help="Set a timeout in seconds for waiting")
    echo.add_argument("--field", default=None,
                      help="Echo a selected field of a message; '.' selects sub-fields "
                           "(e.g. 'header.stamp')")
    echo.add_argument("--full-length", "-f", action="store_true",
                      help="Output all elements for arrays, bytes and strings longer than "
                           "--truncate-length")
    echo.add_argument("--truncate-length", "-l", type=positive_int,
                      default=DEFAULT_TRUNCATE_LENGTH,
                      help="The length to truncate arrays, bytes and strings to "
                           "(default: %(default)s)")
    echo.add_argument("--no-arr", action="store_true", help="Don't print array fields of messages")
    echo.add_argument("--no-str", action="store_true",
                      help="Don't print string fields of messages")
    echo.add_argument("--flow-style", action="store_true", help="Print collections in flow style")
    echo.add_argument("--filter", dest="filter_expr",
                      help="Python expression to filter messages that are printed "
                           "(m is the message)")
    echo.add_argument("--qos-reliability", choices=("reliable", "best_effort"),
                      help="Override the adapted reliability")
    echo.add_argument("--qos-durability", choices=("volatile", "transient_local"),
                      help="Override the adapted durability")
    echo.add_argument("--qos-depth", type=positive_int, help="Queue size (default 5)")
    echo.set_defaults(func=run_echo)

    hz = verbs.add_parser("hz", help="Print the average publishing rate to screen")
    add_node_arguments(hz)
    hz.add_argument("topic_name", nargs="+",
                    help="Names of the ROS topics to listen to (e.g. '/chatter')")
    hz.add_argument("--window", "-w", dest="window_size", type=positive_int,
                    default=DEFAULT_HZ_WINDOW, metavar="WINDOW",
                    help="window size, in # of messages, for calculating rate "
                         "(default: %(default)s)")
    hz.add_argument("--filter", dest="filter_expr", default=None, metavar="EXPR",
                    help="only measure messages matching the specified Python expression")
    hz.add_argument("--wall-time", dest="use_wtime", action="store_true",
                    help="calculates rate using wall time which can be helpful when clock is "
                         "not published during simulation")
    hz.set_defaults(func=run_hz)

    bw = verbs.add_parser("bw", help="Display bandwidth used by topic")
    add_node_arguments(bw)
    bw.add_argument("topic", help="Topic name to monitor for bandwidth utilization")
    bw.add_argument("--window", "-w", type=positive_int, default=DEFAULT_BW_WINDOW,
                    metavar="WINDOW",
                    help="maximum window size, in # of messages, for calculating rate "
                         "(default: %(default)s)")
    bw.set_defaults(func=run_bw)

    info = verbs.add_parser("info", help="Print information about a topic")
    add_node_arguments(info)
    info.add_argument("topic_name", help="Name of the ROS topic to get info (e.g. '/chatter')")
    info.add_argument("--verbose", "-v", action="store_true",
                      help="Prints every publisher and subscription with its node, type, GID "
                           "and QoS profile")
    info.set_defaults(func=run_info)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one verb; argv[0] is the program name."""
    argv = list(sys.argv if argv is None else argv)
    return run_verb(build_parser("qddleg topic"), argv)


if __name__ == "__main__":
    sys.exit(main())
