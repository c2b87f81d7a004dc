"""``qddleg bringup sim|hardware|hil``: start the node set as processes (no launch system).

Each node runs as ``python -m qddleg_ros.cli <subcommand> --ros-args --params-file
config/<node>.yaml [-p name:=value ...]`` in its own process group, with
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``. Output lines are shown with a ``[node]`` prefix
(and optionally written to a log file). SIGINT/SIGTERM are forwarded to every node; on the way
out each group gets SIGINT, then SIGTERM after ``--stop-timeout`` seconds, then SIGKILL, so no
process is left behind.

Sets: ``sim`` = optimiser, sim-bridge, controller, force-logger; ``hardware`` = optimiser,
hardware-bridge, controller, force-logger; ``hil`` = the hardware set with the hardware bridge
on ``config/hardware_bridge_hil.yaml`` (hardware-in-the-loop: the real device code path
against the pybullet stand, docs/hardware.md). ``--viz`` adds the live view (``qddleg viz``)
to any set. ``--timing lockstep`` runs the bridge in lockstep (sim and hil) and the
controller with ``timing: lockstep`` (one answer per joint state) and ``use_sim_time``.
The controller owns every gain (they travel with its setpoints): the bridge gets none.

``--namespace leg1`` starts every node under ``/leg1`` (``-r __ns:=/leg1``): the contract's
relative names become ``/leg1/joint_states``, ``/leg1/qddleg/optimise`` ..., the nodes
``/leg1/controller`` ..., the bag's topics ``/leg1/...``, and ``/clock`` is remapped to
``/leg1/clock`` in every node (``qddleg_msgs_py.names.namespace_arguments``), so a second
stack under ``leg2`` runs beside it on the same domain, each on its own (lockstep) clock. The
package's parameter files name their node without a namespace (``controller:``), which ROS
reads as ``/controller``; for a namespaced set bringup hands each node a copy with its
sections renamed into the namespace (``/leg1/controller:``; ``/**`` sections stay as they are)
(:func:`namespaced_params_file`).
"""

from __future__ import annotations

import argparse
import hashlib
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from qddleg_core.leg import config_path
from qddleg_msgs_py.names import namespace_arguments, normalise_namespace
from qddleg_ros.node_support import (
    MIDDLEWARE_DEAF_EXIT_CODE,
    PARENT_PID_ENVIRONMENT,
    apply_local_ros_environment,
    resolve_params_file,
)

NODE_CONFIG = {
    "optimiser": "optimiser.yaml",
    "sim-bridge": "sim_bridge.yaml",
    "hardware-bridge": "hardware_bridge.yaml",
    "controller": "controller.yaml",
    "force-logger": "force_logger.yaml",
    "viz": "viz.yaml",
}
SETS = {
    "sim": ("optimiser", "sim-bridge", "controller", "force-logger"),
    "hardware": ("optimiser", "hardware-bridge", "controller", "force-logger"),
    "hil": ("optimiser", "hardware-bridge", "controller", "force-logger"),
}
SET_CONFIG = {"hil": {"hardware-bridge": "hardware_bridge_hil.yaml"}}
"""Parameter files a set uses instead of :data:`NODE_CONFIG` (``--params`` still wins)."""


def _format(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_format(v) for v in value) + "]"
    return str(value)


@dataclass
class NodeSpec:
    """One process of the set."""

    name: str
    subcommand: str
    params_file: Path | None
    overrides: dict[str, Any] = field(default_factory=dict)
    namespace: str = "/"

    def argv(self) -> list[str]:
        """The command line."""
        argv = [sys.executable, "-m", "qddleg_ros.cli", self.subcommand, "--ros-args"]
        argv += namespace_arguments(self.namespace)
        if self.params_file is not None:
            argv += ["--params-file", str(self.params_file)]
        for key, value in self.overrides.items():
            argv += ["-p", f"{key}:={_format(value)}"]
        return argv


def namespaced_params_file(path: Path, namespace: str) -> Path:
    """A copy of parameter file ``path`` whose node sections are in ``namespace``.

    Each top-level key that is a plain node name (``controller``, which ROS reads as
    ``/controller``) becomes ``/<namespace>/controller``; absolute and wildcard keys
    (``/**``) stay. The copy goes to ``<tmp>/qddleg-params/``, named by the source's content
    (the same file and namespace give the same copy). ``path`` itself in the root namespace.
    """
    import yaml

    ns = normalise_namespace(namespace)
    if ns == "/":
        return path
    text = path.read_text()
    data = yaml.safe_load(text)
    if not isinstance(data, dict):
        return path  # not a parameter file: the node reports it
    renamed = {
        (key if str(key).startswith("/") else f"{ns}/{key}"): value for key, value in data.items()
    }
    digest = hashlib.sha1(f"{ns}\n{text}".encode()).hexdigest()[:12]
    folder = Path(tempfile.gettempdir()) / "qddleg-params"
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{path.stem}-{ns.strip('/').replace('/', '_')}-{digest}.yaml"
    if not target.exists():
        partial = target.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(yaml.safe_dump(renamed, sort_keys=False))
        partial.replace(target)
    return target


def node_set(
    kind: str,
    leg_description: str | None = None,
    command_mode: str = "impedance",
    timing: str = "realtime",
    skip: Iterable[str] = (),
    extra: dict[str, dict[str, Any]] | None = None,
    params_files: dict[str, str] | None = None,
    namespace: str | None = None,
    viz: bool = False,
) -> list[NodeSpec]:
    """The :class:`NodeSpec` list of a set with the overrides the options imply.

    ``params_files`` replaces a node's parameter file (``{"hardware-bridge":
    "hardware_bridge_sim.yaml"}``: a path, or a name in config/; a relative path is found in
    the current directory, else in the package's config/, and handed on as an absolute path).
    ``namespace`` puts every node into it (see the module docstring; ValueError if invalid).
    ``viz`` adds the live view (``qddleg viz``, config/viz.yaml) with the set's leg.
    """
    ns = normalise_namespace(namespace)
    if kind not in SETS:
        raise ValueError(f"unknown set {kind!r}; known: {sorted(SETS)}")
    specs = []
    lockstep = timing == "lockstep"
    if leg_description and not Path(leg_description).exists():
        leg_description = str(config_path(leg_description))
    elif leg_description:
        leg_description = str(Path(leg_description).resolve())
    for subcommand in SETS[kind] + (("viz",) if viz else ()):
        if subcommand in skip:
            continue
        default = SET_CONFIG.get(kind, {}).get(subcommand, NODE_CONFIG[subcommand])
        chosen = (params_files or {}).get(subcommand, default)
        try:
            path = resolve_params_file(chosen)
        except FileNotFoundError as error:
            raise ValueError(f"{subcommand}: {error}") from None
        overrides: dict[str, Any] = {}
        if subcommand.endswith("bridge"):
            if subcommand == "sim-bridge" or kind == "hil":
                overrides["timing"] = timing
            if leg_description:
                overrides["leg_description"] = leg_description
        elif subcommand == "viz":
            if leg_description:
                overrides["leg_description"] = leg_description
        elif subcommand == "controller":
            overrides["command_mode"] = command_mode
            overrides["timing"] = timing
            if kind == "hardware":
                overrides["rail_is_measured"] = False  # the rail height comes from kinematics
            if lockstep:
                # Wall-time staleness must allow for a slow lockstep step (the optimiser solving
                # on the same two cores): the bridge waits for the controller anyway.
                overrides["state_timeout_s"] = 2.0
            if leg_description:
                overrides["leg_description"] = leg_description
        if lockstep and subcommand in ("controller", "force-logger"):
            overrides["use_sim_time"] = True
        overrides.update((extra or {}).get(subcommand, {}))
        specs.append(NodeSpec(subcommand, subcommand, namespaced_params_file(path, ns),
                              overrides, ns))
    return specs


class ProcessSet:
    """Start, watch and stop a set of node processes (a context manager).

    Args:
        specs: The nodes.
        echo: Where prefixed output lines go (default stdout); None to discard.
        log_path: Also append prefixed lines to this file.
        stop_timeout_s: Grace time after SIGINT (and again after SIGTERM) before escalating.
    """

    def __init__(
        self,
        specs: Sequence[NodeSpec],
        echo: Callable[[str], None] | None = print,
        log_path: Path | None = None,
        stop_timeout_s: float = 5.0,
        cwd: Path | None = None,
    ) -> None:
        self.specs = list(specs)
        self.echo = echo
        self.stop_timeout_s = stop_timeout_s
        self.cwd = cwd
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self._threads: list[threading.Thread] = []
        self._log: IO[str] | None = open(log_path, "a", encoding="utf-8") if log_path else None  # noqa: SIM115
        self._lock = threading.Lock()
        self.lines: list[str] = []
        self.all_pids: list[int] = []
        self.killed: set[str] = set()
        self._launch_lock = threading.RLock()  # pump threads respawn deaf nodes
        self._stopping = False
        self.respawns: dict[str, int] = {}
        """Every process started, restarts included (all must be gone after :meth:`stop`)."""

    def start(self) -> None:
        """Start every node in its own process group."""
        for spec in self.specs:
            self._launch(spec)

    def _launch(self, spec: NodeSpec) -> None:
        env = apply_local_ros_environment(dict(os.environ))
        env["PYTHONUNBUFFERED"] = "1"
        # The node stops when this process dies (it runs in its own session, so a SIGKILL of
        # ours would otherwise leave it running): node_support.stop_if_launcher_died.
        env[PARENT_PID_ENVIRONMENT] = str(os.getpid())
        width = max(len(s.name) for s in self.specs)
        process = subprocess.Popen(
            spec.argv(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env=env,
            cwd=self.cwd,
            start_new_session=True,
        )
        self.processes[spec.name] = process
        self.all_pids.append(process.pid)
        thread = threading.Thread(
            target=self._pump, args=(f"[{spec.name:<{width}}] ", process, spec.name),
            daemon=True,
        )
        thread.start()
        self._threads.append(thread)

    def kill(self, name: str, sig: int = signal.SIGKILL, timeout_s: float = 10.0) -> int | None:
        """Send ``sig`` to one node's process group (fault injection); with SIGKILL wait for it
        and return its exit code."""
        process = self.processes[name]
        self.killed.add(name)
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            pass
        if sig == signal.SIGKILL:
            return process.wait(timeout_s)
        return None

    def restart(self, name: str) -> None:
        """Start the node ``name`` again (after it exited or was killed)."""
        process = self.processes[name]
        if process.poll() is None:
            raise RuntimeError(f"{name} is still running")
        with self._launch_lock:
            self.killed.discard(name)
            self._launch(next(spec for spec in self.specs if spec.name == name))

    def _pump(self, prefix: str, process: subprocess.Popen[bytes], name: str) -> None:
        assert process.stdout is not None
        for raw in iter(process.stdout.readline, b""):
            self._emit(prefix + raw.decode(errors="replace").rstrip())
        # The node's output ended: it exited. A deaf node is started anew here, at once, not
        # only when someone polls exited() (a client waiting on its service does not).
        try:
            process.wait(5.0)
        except subprocess.TimeoutExpired:
            return
        self._respawn_if_deaf(name, process)

    def _emit(self, line: str) -> None:
        with self._lock:
            self.lines.append(line)
            if self.echo is not None:
                self.echo(line)
            if self._log is not None:
                self._log.write(line + "\n")
                self._log.flush()

    MAX_DEAF_RESPAWNS = 5
    """A node that exits with ``MIDDLEWARE_DEAF_EXIT_CODE`` (its middleware port was orphaned:
    node_support.orphaned_shared_memory_ports) is started anew, at most this often."""

    def _respawn_deaf(self) -> None:
        for name, process in list(self.processes.items()):
            self._respawn_if_deaf(name, process)

    def _respawn_if_deaf(self, name: str, process: subprocess.Popen[bytes]) -> None:
        """Start ``name`` anew if ``process`` is its current process and exited deaf."""
        with self._launch_lock:
            if (self.processes.get(name) is not process or self._stopping
                    or process.poll() != MIDDLEWARE_DEAF_EXIT_CODE or name in self.killed
                    or self.respawns.get(name, 0) >= self.MAX_DEAF_RESPAWNS):
                return
            self.respawns[name] = self.respawns.get(name, 0) + 1
            self._emit(f"[bringup] {name} exited {MIDDLEWARE_DEAF_EXIT_CODE} (its middleware "
                       f"port was orphaned): started anew ({self.respawns[name]})")
            self._launch(next(spec for spec in self.specs if spec.name == name))

    def exited(self) -> dict[str, int]:
        """Nodes that have exited unexpectedly (not by :meth:`kill`), with their return codes.

        A node that exited with ``MIDDLEWARE_DEAF_EXIT_CODE`` is started anew first (up to
        :attr:`MAX_DEAF_RESPAWNS` times) and is not reported."""
        self._respawn_deaf()
        return {
            name: p.returncode
            for name, p in self.processes.items()
            if p.poll() is not None and name not in self.killed
        }

    def signal_all(self, sig: int) -> None:
        """Send ``sig`` to every running node's process group."""
        for process in self.processes.values():
            if process.poll() is None:
                try:
                    os.killpg(process.pid, sig)
                except ProcessLookupError:
                    pass

    def _wait_all(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        for process in self.processes.values():
            remaining = max(0.0, deadline - time.monotonic())
            try:
                process.wait(remaining)
            except subprocess.TimeoutExpired:
                return False
        return True

    def stop(self) -> dict[str, int]:
        """SIGINT, then SIGTERM, then SIGKILL every node's group; returns the exit codes."""
        with self._launch_lock:
            self._stopping = True
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.signal_all(sig)
            if self._wait_all(self.stop_timeout_s):
                break
        else:
            self.signal_all(signal.SIGKILL)
            self._wait_all(5.0)
        # Children of a node (none expected) share its group: make sure the groups are empty.
        for process in self.processes.values():
            try:
                os.killpg(process.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for thread in list(self._threads):
            thread.join(timeout=2.0)
        if self._log is not None:
            self._log.close()
            self._log = None
        return {
            name: int(p.returncode if p.returncode is not None else -9)
            for name, p in self.processes.items()
        }

    def __enter__(self) -> ProcessSet:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def parse_overrides(items: Sequence[str]) -> dict[str, dict[str, Any]]:
    """``node:name:=value`` strings to ``{node: {name: value}}`` (values parsed as YAML)."""
    import yaml

    extra: dict[str, dict[str, Any]] = {}
    for item in items:
        node, sep, rest = item.partition(":")
        name, sep2, value = rest.partition(":=")
        if not sep or not sep2 or not node or not name:
            raise ValueError(f"override {item!r} is not node:name:=value")
        extra.setdefault(node, {})[name] = yaml.safe_load(value)
    return extra


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    parser = argparse.ArgumentParser(prog="qddleg bringup", description=__doc__.split("\n")[0])
    parser.add_argument("set", choices=sorted(SETS), help="which node set")
    parser.add_argument(
        "--leg",
        default="leg_knee_extensor.yaml",
        help="leg description YAML (path or name in config/) for bridge and controller",
    )
    parser.add_argument(
        "--command-mode",
        choices=("impedance", "effort"),
        default="impedance",
        help="impedance: the controller sends trajectories with gains and the bridge closes the "
        "PD at its physics rate; effort: the controller closes it per joint state through "
        "DDS (deterministic in lockstep only)",
    )
    parser.add_argument("--timing", choices=("realtime", "lockstep"), default="realtime")
    parser.add_argument(
        "--skip", action="append", default=[], help="leave a node out (repeatable)"
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE:NAME:=VALUE",
        help="extra parameter override (repeatable)",
    )
    parser.add_argument(
        "--params",
        dest="params_files",
        action="append",
        default=[],
        metavar="NODE=FILE",
        help="use FILE (path or name in config/) as NODE's parameter file, e.g. "
        "hardware-bridge=hardware_bridge_sim.yaml for simulated drives and a fake F/T sensor",
    )
    parser.add_argument(
        "--viz", action="store_true",
        help="also start the live view (qddleg viz: Foxglove on ws://127.0.0.1:8765)",
    )
    parser.add_argument(
        "--namespace", default="",
        help="run the set under this ROS namespace (e.g. leg1: /leg1/joint_states, "
        "/leg1/controller, /leg1/clock); a second stack under another namespace runs beside it",
    )
    parser.add_argument("--log", type=Path, default=None, help="also write the output here")
    parser.add_argument(
        "--stop-timeout", type=float, default=5.0, help="grace time per signal (s)"
    )
    parser.add_argument(
        "--duration", type=float, default=0.0, help="stop after this many s (0: run)"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run a set until SIGINT/SIGTERM, ``--duration`` or a node exits."""
    args_list = list(sys.argv if argv is None else argv)[1:]
    args = build_parser().parse_args(args_list)
    mode = args.command_mode
    try:
        extra = parse_overrides(args.overrides)
        params_files = {}
        for item in args.params_files:
            node, sep, file_name = item.partition("=")
            if not sep or node not in NODE_CONFIG or not file_name:
                raise ValueError(
                    f"--params {item!r} is not NODE=FILE with NODE in {list(NODE_CONFIG)}"
                )
            params_files[node] = file_name
        specs = node_set(
            args.set, args.leg or None, mode, args.timing, args.skip, extra, params_files,
            args.namespace,
            viz=args.viz,
        )
    except ValueError as error:
        print(f"qddleg bringup: {error}", file=sys.stderr)
        return 2
    stop = threading.Event()
    received: list[int] = []

    def on_signal(signum: int, frame: object) -> None:
        received.append(signum)
        stop.set()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    processes = ProcessSet(
        specs,
        echo=lambda line: print(line, flush=True),
        log_path=args.log,
        stop_timeout_s=args.stop_timeout,
    )
    code = 0
    try:
        processes.start()
        print(f"[bringup] started {', '.join(s.name for s in specs)}", flush=True)
        deadline = time.monotonic() + args.duration if args.duration > 0 else None
        while not stop.is_set():
            exited = processes.exited()
            if exited:
                print(f"[bringup] node(s) exited: {exited}; stopping the set", flush=True)
                code = 1
                break
            if deadline is not None and time.monotonic() >= deadline:
                break
            stop.wait(0.1)
    finally:
        codes = processes.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        print(f"[bringup] stopped: {codes}", flush=True)
    return code


if __name__ == "__main__":
    raise SystemExit(main())
