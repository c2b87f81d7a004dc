"""Shared plumbing for the qddleg nodes: environment defaults, parameters, the main() pattern.

Every node module does::

    def main(args=None):
        run_node(OptimiserNode, args)

``run_node`` follows the Jazzy demo_nodes_py shutdown pattern (catch KeyboardInterrupt and
ExternalShutdownException, destroy the node, ``rclpy.try_shutdown()``).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

LOCAL_ROS_ENVIRONMENT = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
"""Set (unless the user already set them) by every process qddleg starts: Fast DDS's default
discovery multicasts beyond the machine; a user on a real robot network overrides this."""

PARENT_PID_ENVIRONMENT = "QDDLEG_PARENT_PID"
"""Set by :class:`qddleg_ros.tools.bringup.ProcessSet` for every node it starts: the node then
shuts down cleanly (the force logger closes its bag) when that process dies, even by SIGKILL.
Without it a killed ``qddleg jump`` or test run left its nodes running in their own sessions,
burning the two cores the next run needs."""


def launcher_pid(environ: dict[str, str] | None = None) -> int | None:
    """The pid in :data:`PARENT_PID_ENVIRONMENT`, or None when no launcher is named."""
    target = os.environ if environ is None else environ
    value = target.get(PARENT_PID_ENVIRONMENT, "")
    return int(value) if value.isdigit() else None


def stop_if_launcher_died(parent_pid: int | None) -> bool:
    """Send this process one SIGTERM when its launcher ``parent_pid`` is gone.

    Called by ``run_node``'s 0.2 s housekeeping timer, in the node's own executor thread: a
    node re-parented away from its launcher (which died, even by SIGKILL) takes rclpy's own
    SIGTERM path -- its signal handler shuts the context down from its own thread, the spin
    ends, ``run_node`` closes the node (the force logger its bag) -- exactly as on ``qddleg
    bringup``'s SIGTERM. Not the kernel's ``PR_SET_PDEATHSIG``: as SIGINT it came twice (once
    per exiting thread of the parent) and the second one broke the bag's close; as SIGUSR1 with
    a Python handler that shut rclpy down from inside whatever the main thread ran, a
    controller once stayed alive in CI and disturbed every later test. Not a watcher thread
    either: every Python thread competes for the GIL with the real-time threads. Returns
    whether the signal was sent.
    """
    if parent_pid is None or os.getppid() == parent_pid:
        return False
    import signal

    os.kill(os.getpid(), signal.SIGTERM)
    return True


SHARED_MEMORY_PORT_PREFIX = "/dev/shm/fastrtps_port"
"""Fast DDS's shared-memory port segments; a process listens on ``<prefix><port>`` in its
``dds.shm.<port>`` threads."""

MIDDLEWARE_DEAF_EXIT_CODE = 75
"""A node whose own shared-memory listening port was re-created under it exits with this code
(EX_TEMPFAIL): it would receive nothing again, and ``qddleg bringup`` starts it anew."""


def shared_memory_ports(
    pid: int | str = "self",
) -> tuple[set[int], dict[int, list[tuple[int, bool]]]]:
    """The Fast DDS shared-memory ports process ``pid`` listens on (its ``dds.shm.<port>``
    threads), and per port segment it maps, its mappings as (inode, deleted). Empty where
    ``/proc`` cannot be read."""
    listening: set[int] = set()
    mapped: dict[int, list[tuple[int, bool]]] = {}
    task_dir = f"/proc/{pid}/task"
    try:
        tasks = os.listdir(task_dir)
    except OSError:
        return listening, mapped
    for task in tasks:
        try:
            with open(f"{task_dir}/{task}/comm") as handle:
                name = handle.read().strip()
        except OSError:
            continue
        match = re.fullmatch(r"dds\.shm\.(\d+)", name)
        if match:
            listening.add(int(match.group(1)))
    try:
        with open(f"/proc/{pid}/maps") as handle:
            lines = [line for line in handle if SHARED_MEMORY_PORT_PREFIX in line]
    except OSError:
        return listening, mapped
    for line in lines:
        rest = line[line.index(SHARED_MEMORY_PORT_PREFIX) + len(SHARED_MEMORY_PORT_PREFIX):]
        digits = re.match(r"\d+", rest)
        if digits is None:
            continue
        inode = int(line.split()[4])
        mapped.setdefault(int(digits.group(0)), []).append(
            (inode, rest.rstrip().endswith("(deleted)")))
    return listening, mapped


def orphaned_shared_memory_ports(pid: int | str = "self") -> list[int]:
    """Shared-memory ports this process listens on whose segment is mapped only as deleted.

    Measured with Fast DDS 2.14 under ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``: a node
    restarted at once after a SIGKILL takes its predecessor's participant id and ports, and in
    3 of 36 restarts (4 of 21 with the middleware threads raised at start-up) another process
    re-created the port segment after the new node had opened it; the node then listened on
    the unlinked segment and received nothing -- no sample, no service request -- for as long
    as it ran, while its own publications went out.
    """
    listening, mapped = shared_memory_ports(pid)
    return sorted(port for port in listening
                  if port in mapped and all(deleted for _, deleted in mapped[port]))


class _DeafPortWatch:
    """Housekeeping: end the node (exit code :data:`MIDDLEWARE_DEAF_EXIT_CODE`) once its own
    shared-memory port has been orphaned (:func:`orphaned_shared_memory_ports`); checked every
    second for the first minute, then every 10 s."""

    def __init__(self) -> None:
        self.started_s = time.monotonic()
        self.next_check_s = self.started_s + 1.0
        self.orphaned: list[int] = []

    def check(self, logger: Any) -> bool:
        now = time.monotonic()
        if self.orphaned or now < self.next_check_s:
            return False
        self.next_check_s = now + (1.0 if now - self.started_s < 60.0 else 10.0)
        self.orphaned = orphaned_shared_memory_ports()
        if not self.orphaned:
            return False
        import signal

        logger.error(
            f"the middleware's shared-memory port(s) {self.orphaned} of this node were "
            "re-created by another process: it receives nothing any more; exiting with code "
            f"{MIDDLEWARE_DEAF_EXIT_CODE} to be started anew"
        )
        os.kill(os.getpid(), signal.SIGTERM)
        return True


STACK_DUMP_SIGNAL_NAME = "SIGUSR2"
"""``kill -USR2 <pid>`` makes a running node print every thread's Python stack to stderr and
go on (``faulthandler``): how a node that does not stop, or stops answering, is diagnosed."""


def dump_stacks_on_signal() -> bool:
    """Register :data:`STACK_DUMP_SIGNAL_NAME` with ``faulthandler``; False where it is absent."""
    import faulthandler
    import signal

    number = getattr(signal, STACK_DUMP_SIGNAL_NAME, None)
    if number is None or threading.current_thread() is not threading.main_thread():
        return False
    faulthandler.register(number, all_threads=True, chain=False)
    # and a crash (SIGSEGV, SIGABRT, ...) leaves every thread's Python stack in the log
    faulthandler.enable(file=sys.stderr, all_threads=True)
    return True


def apply_local_ros_environment(environ: dict[str, str] | None = None) -> dict[str, str]:
    """Apply :data:`LOCAL_ROS_ENVIRONMENT` defaults to ``environ`` (default ``os.environ``)."""
    target = os.environ if environ is None else environ
    for key, value in LOCAL_ROS_ENVIRONMENT.items():
        target.setdefault(key, value)
    return dict(target)


@dataclass(frozen=True)
class ParameterSpec:
    """A declared ROS parameter with its descriptor and validation.

    Attributes:
        name: Parameter name.
        default: Default value (its Python type fixes the ROS type: float, int, bool, str,
            or a list of float / str).
        description: What it is, with its unit.
        minimum: Lower bound for numbers (inclusive), or None.
        maximum: Upper bound for numbers (inclusive), or None.
        choices: Allowed values for strings, or None.
        read_only: Whether the parameter can change after start-up.
    """

    name: str
    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False

    def check(self, value: Any) -> str | None:
        """Return a reason the value is invalid, or None."""
        if isinstance(self.default, bool):
            return None if isinstance(value, bool) else f"{self.name} must be a bool"
        if isinstance(self.default, (int, float)):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                return f"{self.name} must be a number"
            if value != value or value in (float("inf"), float("-inf")):
                return f"{self.name} must be finite"
            if self.minimum is not None and value < self.minimum:
                return f"{self.name}={value} is below its minimum {self.minimum}"
            if self.maximum is not None and value > self.maximum:
                return f"{self.name}={value} is above its maximum {self.maximum}"
        if isinstance(self.default, list) and isinstance(value, (list, tuple)):
            for item in value:
                if isinstance(item, float) and (item != item or abs(item) == float("inf")):
                    return f"{self.name} must hold finite values"
                if isinstance(item, (int, float)) and not isinstance(item, bool):
                    if self.minimum is not None and item < self.minimum:
                        return f"{self.name} value {item} is below its minimum {self.minimum}"
                    if self.maximum is not None and item > self.maximum:
                        return f"{self.name} value {item} is above its maximum {self.maximum}"
        if self.choices is not None and value not in self.choices:
            return f"{self.name}={value!r} is not one of {list(self.choices)}"
        return None


def declare_parameters(
    node: Any,
    specs: Iterable[ParameterSpec],
    validate_all: Callable[[dict[str, Any]], str | None] | None = None,
) -> dict[str, Any]:
    """Declare ``specs`` on ``node`` with descriptors and install a validating callback.

    The callback rejects any change for which a spec's :meth:`ParameterSpec.check` or
    ``validate_all`` (given the would-be full set of values) returns a reason; rejected
    changes leave the node's last good values in place.

    Returns:
        The validated values after loading overrides (e.g. from ``--params-file``).

    Raises:
        ValueError: if start-up values (defaults overridden by a params file) are invalid.
    """
    from rcl_interfaces.msg import (
        FloatingPointRange,
        IntegerRange,
        ParameterDescriptor,
        SetParametersResult,
    )

    specs = list(specs)
    by_name = {spec.name: spec for spec in specs}
    for spec in specs:
        descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only)
        if isinstance(spec.default, float) and (
            spec.minimum is not None or spec.maximum is not None
        ):
            descriptor.floating_point_range = [
                FloatingPointRange(
                    from_value=float(spec.minimum if spec.minimum is not None else -1e300),
                    to_value=float(spec.maximum if spec.maximum is not None else 1e300),
                    step=0.0,
                )
            ]
        elif (
            isinstance(spec.default, int)
            and not isinstance(spec.default, bool)
            and (spec.minimum is not None or spec.maximum is not None)
        ):
            descriptor.integer_range = [
                IntegerRange(
                    from_value=int(spec.minimum if spec.minimum is not None else -(2**62)),
                    to_value=int(spec.maximum if spec.maximum is not None else 2**62),
                    step=1,
                )
            ]
        if spec.choices:
            descriptor.additional_constraints = f"one of {list(spec.choices)}"
        node.declare_parameter(spec.name, spec.default, descriptor)

    values = {spec.name: node.get_parameter(spec.name).value for spec in specs}
    for spec in specs:
        reason = spec.check(values[spec.name])
        if reason:
            raise ValueError(reason)
    if validate_all:
        reason = validate_all(values)
        if reason:
            raise ValueError(reason)

    def on_set(parameters: Sequence[Any]) -> Any:
        proposed = {spec.name: node.get_parameter(spec.name).value for spec in specs}
        for parameter in parameters:
            spec = by_name.get(parameter.name)
            if spec is None:
                continue
            reason = spec.check(parameter.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
            proposed[parameter.name] = parameter.value
        if validate_all:
            reason = validate_all(proposed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    return values


def parameter_values(node: Any, specs: Iterable[ParameterSpec]) -> dict[str, Any]:
    """Current values of the declared ``specs``."""
    return {spec.name: node.get_parameter(spec.name).value for spec in specs}


HELP_OPTIONS = ("-h", "--help")


def help_requested(args: Sequence[str]) -> bool:
    """Whether ``args`` (program name first) ask for help before any ``--ros-args``."""
    for token in list(args)[1:]:
        if token == "--ros-args":
            return False
        if token in HELP_OPTIONS:
            return True
    return False


def resolve_params_file(name: str | os.PathLike[str]) -> Path:
    """The parameter file ``name`` stands for: a path, else a file of the package's config/.

    A relative ``name`` is looked up in the current directory first, then in the package's
    ``config/`` folder (:func:`qddleg_core.leg.config_path`), where ``config/optimiser.yaml``
    and ``optimiser.yaml`` both name the package's ``config/optimiser.yaml``.

    Returns:
        The absolute path of the file.

    Raises:
        FileNotFoundError: with every place looked in.
    """
    from qddleg_core.leg import config_path

    path = Path(name).expanduser()
    candidates = [path.absolute()]
    if not path.is_absolute():
        candidates.append(config_path(str(path)))
        if len(path.parts) > 1 and path.parts[0] == "config":
            candidates.append(config_path(str(Path(*path.parts[1:]))))
    for candidate in candidates:
        if candidate.is_file():
            return candidate.absolute()
    looked = ", ".join(str(c) for c in dict.fromkeys(candidates))
    raise FileNotFoundError(f"parameter file {str(name)!r} not found (looked for {looked})")


def resolve_ros_arguments(args: Sequence[str]) -> list[str]:
    """``args`` with every ``--params-file FILE`` of a ``--ros-args`` section made absolute.

    rcl opens a relative ``FILE`` against the current directory only (and fails with an
    RCLError traceback); :func:`resolve_params_file` also finds the package's config files.

    Raises:
        FileNotFoundError: a parameter file that is nowhere (the message names it).
        ValueError: ``--params-file`` without a file.
    """
    out: list[str] = []
    in_ros_args = False
    tokens = iter(args)
    for token in tokens:
        out.append(token)
        if token == "--ros-args":
            in_ros_args = True
        elif token == "--":
            in_ros_args = False
        elif in_ros_args and token == "--params-file":
            value = next(tokens, None)
            if value is None or value == "--":
                raise ValueError("--params-file needs a file")
            out.append(str(resolve_params_file(value)))
    return out


def _rcl_message(error: BaseException) -> str:
    """rcl's error text without its C source locations."""
    text = re.sub(r", at /\S+:\d+", "", str(error))
    return text.removeprefix("failed to initialize rcl: ")


SHUTDOWN_GRACE_S = 1.0
"""How long :func:`spin_once_through_shutdown` waits for the context to go away after a
failure inside the executor before it calls the failure an error."""


def spin_once_through_shutdown(executor: Any, timeout_sec: float | None, logger: Any) -> None:
    """One ``spin_once``; a failure inside the executor around a signal is a shutdown.

    rclpy's SIGINT/SIGTERM handler shuts the context down from a deferred thread; a message
    take in flight in the executor can fail first (measured on the controller and on the sim
    bridge: ``RuntimeError: Unable to convert call argument '0' to Python object`` from
    ``take_message``, the context still valid for a moment), which ended the process with a
    traceback and exit code 1 (a ``qddleg jump`` then reported a failed node). After such a
    failure this waits up to :data:`SHUTDOWN_GRACE_S` for the context to go away and raises
    ``ExternalShutdownException``; if the context stays valid the failure is logged
    (throttled) and the node spins on (bad input never crashes a node).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        executor.spin_once(timeout_sec=timeout_sec)
    except (KeyboardInterrupt, ExternalShutdownException):
        raise
    except Exception as error:  # noqa: BLE001 - classified below
        deadline = time.monotonic() + SHUTDOWN_GRACE_S
        while rclpy.ok() and time.monotonic() < deadline:
            time.sleep(0.01)
        if not rclpy.ok():
            raise ExternalShutdownException() from None
        logger.error(f"executor: {error!r}", throttle_duration_sec=1.0)


def run_node(
    node_factory: Callable[[], Any],
    args: Sequence[str] | None = None,
    executor_factory: Callable[[], Any] | None = None,
    spin_timeout_s: float | None = None,
    exit_process: bool = True,
) -> int:
    """Init rclpy, build the node, spin until shutdown, clean up (Jazzy demo pattern).

    ``-h``/``--help`` (before ``--ros-args``) prints the node's usage and ROS parameters
    (:func:`qddleg_ros.cli.node_help`) without starting rclpy. Relative ``--params-file``
    paths are resolved by :func:`resolve_ros_arguments`; a missing file or arguments rcl
    refuses end in one line on stderr and exit code 2.

    Args:
        node_factory: Builds the node (called after ``rclpy.init``).
        args: Command-line arguments (``--ros-args ...``); default ``sys.argv``.
        executor_factory: Builds the executor; default a SingleThreadedExecutor. A
            MultiThreadedExecutor is needed for nodes with several callback groups.
        spin_timeout_s: The ``timeout_sec`` of each ``spin_once`` (the node always spins with
            :func:`spin_once_through_shutdown` in a loop; EventsExecutor needs a timeout, its
            ``spin()`` busy-waits).
        exit_process: After the teardown, end the process with the exit code at once
            (:func:`_end_process`: no interpreter finalisation); False returns the code (for a
            caller that goes on in the same process).

    Returns:
        Process exit code (0 on a clean shutdown or after help, 1 if the node could not start,
        2 for bad command-line arguments).
    """
    argv = list(args) if args is not None else list(sys.argv)
    if help_requested(argv):
        from qddleg_ros.cli import node_help

        print(node_help(argv[0] if argv else ""))
        return 0
    try:
        argv = resolve_ros_arguments(argv)
    except (FileNotFoundError, ValueError) as error:
        print(f"[qddleg] cannot start: {error}", file=sys.stderr)
        return 2
    apply_local_ros_environment()
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.exceptions import ParameterException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    try:
        rclpy.init(args=argv)
    except Exception as error:  # noqa: BLE001 - rclpy's RCLError: arguments rcl cannot parse
        print(f"[qddleg] cannot start: {_rcl_message(error)}", file=sys.stderr)
        return 2
    dump_stacks_on_signal()
    parent_pid = launcher_pid()
    node = None
    executor = None
    code = 0
    deaf_watch = _DeafPortWatch()
    try:
        node = node_factory()
        # A periodic housekeeping timer: a node waiting only on subscriptions sometimes misses
        # SIGTERM with these wheels (a timer wakes the wait set so shutdown is seen), and it
        # stops the node when its launcher has died. On the steady clock: with use_sim_time a
        # node's own clock stands still until a bridge publishes /clock.
        logger = node.get_logger()

        def housekeeping() -> None:
            if not stop_if_launcher_died(parent_pid):
                deaf_watch.check(logger)

        node.create_timer(0.2, housekeeping, clock=Clock(clock_type=ClockType.STEADY_TIME))
        executor = executor_factory() if executor_factory else SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            spin_once_through_shutdown(executor, spin_timeout_s, node.get_logger())
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as error:  # invalid start-up parameters/config
        print(f"[qddleg] cannot start: {error}", file=sys.stderr)
        code = 1
    except Exception:
        # SIGINT/SIGTERM may shut the context down while the executor builds its wait set;
        # rclpy then raises RCLError ("the given context is not valid") instead of
        # ExternalShutdownException: that is a shutdown, not a failure. Anything else is a
        # failure: its traceback printed here and exit code 1 (re-raised, it was lost in the
        # os._exit of the teardown below and the process exited 0 in silence).
        if rclpy.ok():
            traceback.print_exc()
            print("[qddleg] node failed: unexpected error (traceback above)", file=sys.stderr)
            code = 1
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if callable(close):
                # A second Ctrl-C (or SIGTERM) must not interrupt the close half-way (a bag
                # without its metadata); the teardown below is bounded anyway.
                _ignore_stop_signals()
                close()  # the node's own resources (bags, devices, threads) are released here
        normal_scheduling_for_all_threads()
        # rclpy's teardown below has been seen to hang, rarely, after a clean close() (one
        # force-logger exit in many hundreds of runs); bound it so the process still exits with
        # its code, and leave the stacks in the log for diagnosis.
        watchdog = threading.Timer(TEARDOWN_TIMEOUT_S, _abandon_teardown, args=(code,))
        watchdog.daemon = True
        watchdog.start()
        if executor is not None:
            # Executor first, then the node: an EventsExecutor destroyed (when this frame ends)
            # while its entities' callbacks are still registered aborts the process ("Destroying
            # callback manager with callbacks remaining": once, a force logger that had closed
            # its bag cleanly exited -6).
            try:
                if node is not None:
                    executor.remove_node(node)
                executor.shutdown(timeout_sec=1.0)
            except Exception as error:  # noqa: BLE001 - teardown goes on regardless
                print(f"[qddleg] executor shutdown: {error!r}", file=sys.stderr)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        watchdog.cancel()
        del executor  # destroyed here, after its nodes, not in arbitrary order at frame exit
        if deaf_watch.orphaned and code == 0:
            code = MIDDLEWARE_DEAF_EXIT_CODE
        if exit_process:
            _end_process(code)
    return code


def _end_process(code: int) -> None:
    """Leave now: the middleware's context destroyed (peers learn at once that this participant
    left), the streams flushed, then ``os._exit`` -- no interpreter finalisation. A sim bridge
    that had closed everything cleanly still exited -11 now and then (2 of 7 fault-injection
    runs, no Python stack: after faulthandler is disabled), i.e. in the finalisation's
    arbitrary order of C++ and module destructors."""
    import rclpy.utilities

    try:
        rclpy.utilities.get_default_context().destroy()
    except Exception as error:  # noqa: BLE001 - leaving anyway
        print(f"[qddleg] context destroy: {error!r}", file=sys.stderr)
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def _ignore_stop_signals() -> None:
    import signal

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)


TEARDOWN_TIMEOUT_S = 3.0
"""Wall time rclpy's node destruction and shutdown may take before the process exits anyway
(below `qddleg bringup`'s 5 s grace time before it escalates to SIGTERM)."""


def _abandon_teardown(code: int) -> None:
    import faulthandler

    print(
        f"[qddleg] rclpy teardown took over {TEARDOWN_TIMEOUT_S:g} s after a clean close; "
        "exiting anyway. Thread stacks:",
        file=sys.stderr,
        flush=True,
    )
    faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
    os._exit(code)


def set_realtime_priority(logger: Any, what: str, priority: int) -> bool:
    """Run the calling thread with SCHED_FIFO ``priority`` (Linux; pid 0 = this thread).

    ``priority <= 0`` leaves normal scheduling. Without the permission (CAP_SYS_NICE) it logs a
    warning and returns False; the thread keeps normal scheduling.
    """
    if priority <= 0:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as error:
        logger.warning(f"cannot use SCHED_FIFO {priority} for the {what}: {error}")
        return False
    logger.info(f"{what} runs SCHED_FIFO {priority}")
    return True


MIDDLEWARE_THREAD_PREFIX = "dds."
"""Fast DDS names its threads ``dds.shm.<port>``, ``dds.udp.<port>``, ``dds.ev.<n>``, ...: the
ones that receive a sample and hand it to the executor."""


def set_middleware_priority(logger: Any, priority: int) -> int:
    """Run this process's middleware threads (:data:`MIDDLEWARE_THREAD_PREFIX`) at SCHED_FIFO.

    A real-time executor thread is of no use when the middleware thread that delivers its
    samples runs at normal priority: with two CPU burners beside the stack, a controller whose
    executor ran on time saw no joint state for 0.25 s (a false "bridge lost"), and the
    bridge saw 0.5 s gaps in the controller's 50 Hz heartbeats. These threads only wait and
    hand samples over; they never spin. Returns how many threads were set (0 when not
    permitted: a warning, as :func:`set_realtime_priority`).
    """
    if priority <= 0:
        return 0
    count = 0
    for task in Path("/proc/self/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            if name.startswith(MIDDLEWARE_THREAD_PREFIX):
                os.sched_setscheduler(int(task.name), os.SCHED_FIFO, os.sched_param(priority))
                count += 1
        except (FileNotFoundError, ProcessLookupError):
            continue  # the thread ended meanwhile
        except (OSError, AttributeError) as error:
            logger.warning(f"cannot use SCHED_FIFO {priority} for the middleware: {error}")
            return 0
    logger.info(f"{count} middleware threads run SCHED_FIFO {priority}")
    return count


def normal_scheduling_for_all_threads() -> int:
    """Put every thread of this process back to SCHED_OTHER (the teardown runs unprioritised).

    With the bridge's executor and middleware threads at SCHED_FIFO, its ``destroy_node`` ended
    in a segmentation fault inside the middleware now and then (realtime fault-injection and
    delay tests; never in lockstep, where nothing runs SCHED_FIFO). Returns how many threads
    were changed."""
    count = 0
    for task in Path("/proc/self/task").iterdir():
        try:
            tid = int(task.name)
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                count += 1
        except (OSError, AttributeError, ValueError):
            continue  # ended meanwhile, or not permitted: the teardown goes on regardless
    return count


def run_paced_loop(
    period_s: float,
    step: Callable[[], None],
    running: Callable[[], bool],
    realtime: bool,
    on_overrun: Callable[[], None],
    on_error: Callable[[Exception], bool],
) -> None:
    """Call ``step`` once per period on absolute monotonic deadlines until ``running()`` fails.

    A late cycle runs at once (a real-time thread still yields 50 us so it cannot monopolise a
    core); more than five periods behind, ``on_overrun`` is called and the schedule restarts
    from now. An exception from ``step`` goes to ``on_error``, which returns True to end the
    loop (e.g. the ROS context went away at shutdown) or False to go on after one period.
    """
    deadline = time.monotonic()
    while running():
        deadline += period_s
        delay = deadline - time.monotonic()
        if delay > 0.0:
            time.sleep(delay)
        else:
            if realtime:
                time.sleep(5e-5)  # a real-time thread behind schedule still yields the CPU
            if delay < -5.0 * period_s:  # far behind: count it and re-synchronise
                on_overrun()
                deadline = time.monotonic()
        if not running():
            break
        try:
            step()
        except Exception as error:  # noqa: BLE001 - the loop must survive
            if on_error(error):
                break
            time.sleep(period_s)
