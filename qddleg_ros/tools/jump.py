"""``qddleg jump``: the main job -- optimise, jump on the simulated stand, land, stand, report.

Steps: bring up optimiser, sim bridge, controller and force logger as processes
(:mod:`qddleg_ros.tools.bringup`); start a bag; in realtime timing reset the stand; then for
each of ``--jumps`` jumps: bring the controller to the stand pose (enabling it where needed,
bounded by ``--stand-timeout``, with progress lines), call ``/qddleg/optimise`` (the plan
reaches the controller from the optimiser's own topic), call ``/qddleg/jump``, wait for
``stand`` again; close the bag; compare predicted (the service's reply) with achieved (apex
of the carriage, take-off velocity, stance time, peak ground force) per jump, write the figures
(``jump.png`` here, plus the report tool's figures from the bag) and, with ``--json``, the
summary. Output paths are checked before anything starts.

``--stand knee_extensor`` (default) uses ``config/leg_knee_extensor.yaml``, the stand built to
the plan's assumptions, with the thesis's limits (9.7 N m, 37 rad/s): every jump's apex and
take-off speed must be within 10 % of the plan (exit code 1 otherwise).

``--stand realistic`` uses ``config/leg.yaml``, whose motor line the thesis's box exceeds: the
optimiser service plans with its detailed-leg model (default: link masses, rotor inertia, the
motor's line), or with ``--realistic-planner box`` with the knee-extensor model under the
largest box inside the line. The tool never publishes a plan itself.

``--stand hil`` jumps the same knee-extensor plan on the hardware-in-the-loop stand: the
hardware bridge's device code path (MIT drives on the virtual CAN bus, the Net F/T over UDP)
against the pybullet leg (``qddleg bringup hil``, config/hardware_bridge_hil.yaml,
docs/hardware.md); the same 10 % target. ``--hil-drives cia402`` runs it through simulated
CiA 402 drives (CANopen, cyclic synchronous torque; config/hardware_bridge_hil_cia402.yaml)
instead of the MIT drives.

``--target-apex H`` sets the optimiser's ``target_apex_m`` parameter at bring-up: the service
plans a jump to the apex ``H`` (m) with the least Joule heat instead of the highest jump
(docs/optimiser.md "Jump to a height"); an infeasible target stops the tool with the service's
reason (it names the highest feasible apex).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qddleg_core import GRAVITY_M_S2
from qddleg_core.controller import plan_trajectory
from qddleg_core.leg import LegDescription, config_path, load_leg_description
from qddleg_core.plan import JumpPlan
from qddleg_core.trajectory import SetpointTrajectory, TrajectoryPlayer
from qddleg_msgs_py.names import normalise_namespace
from qddleg_ros.tools.bringup import ProcessSet, node_set

THESIS_TAU_MAX_NM = 9.7
THESIS_OMEGA_MAX_RAD_S = 37.0
STANDS = {"knee_extensor": "leg_knee_extensor.yaml", "realistic": "leg.yaml",
          "hil": "leg_knee_extensor.yaml"}
STAND_SETS = {"hil": "hil"}
"""The bringup set of a stand (default ``sim``): ``hil`` runs the hardware bridge's device code
path against the pybullet stand (config/hardware_bridge_hil.yaml)."""
HIL_DRIVE_CONFIGS = {"mit": "hardware_bridge_hil.yaml",
                     "cia402": "hardware_bridge_hil_cia402.yaml"}
"""``--hil-drives``: the hardware bridge's parameter file of the hil stand per drive family."""
KNEE_EXTENSOR_PLANS = ("knee_extensor", "hil")
"""Stands jumping the knee-extensor plan, held to the 10 % target."""
TOLERANCE = 0.10
STAND_RETRY_S = 3.0
"""Enabled but not standing for this long: ask to enable (move to the stand pose) again."""


class JumpError(RuntimeError):
    """The jump could not be run (a node failed, a timeout, a refusal)."""


class Monitor:
    """An in-process rclpy node that records the streams and calls the services."""

    def __init__(self, namespace: str | None = None) -> None:
        """``namespace``: the stack's (``qddleg bringup --namespace``); the contract's
        relative names resolve in it, as in the stack's own nodes."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        from qddleg_msgs_py import names, qos

        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.namespace = names.normalise_namespace(namespace)
        self.node = rclpy.create_node(
            "qddleg_jump", context=self.context, namespace=self.namespace,
            cli_args=["--ros-args", *names.namespace_arguments(self.namespace)],
        )
        self.lock = threading.Lock()
        self.states: list[tuple[float, list[float], list[float], list[float]]] = []
        self.wrenches: list[tuple[float, float, float]] = []
        self.controller: list[dict[str, Any]] = []
        self.plan: JumpPlan | None = None
        self._plans: Any = None  # PlanPairing, made on the first plan message
        self.bridge_status: dict[str, str] = {}
        self.recorder_status: dict[str, str] = {}
        self.recorder_status_count = 0
        self.scheduled: list[SetpointTrajectory] = []
        # raw bytes read with the CDR readers and the EventsExecutor: the monitor must keep up
        # with 2 kHz of streams on a loaded machine (message objects cost it a core's third)
        self.node.create_subscription(
            JointState, names.JOINT_STATES_TOPIC, self._on_state, qos.RECORDER_QOS, raw=True
        )
        self.node.create_subscription(
            WrenchStamped, names.WRENCH_TOPIC, self._on_wrench, qos.RECORDER_QOS, raw=True
        )
        self.node.create_subscription(
            String, names.CONTROLLER_STATE_TOPIC, self._on_controller, qos.STATUS_QOS
        )
        self.node.create_subscription(
            JointTrajectory, names.JUMP_PLAN_TOPIC, self._on_plan, qos.PLAN_QOS
        )
        self.node.create_subscription(
            String, names.JUMP_PLAN_INFO_TOPIC, self._on_plan_info, qos.PLAN_INFO_QOS
        )
        self.node.create_subscription(
            DiagnosticArray, names.DIAGNOSTICS_TOPIC, self._on_diagnostics, qos.STATUS_QOS
        )
        self.node.create_subscription(
            JointTrajectory, names.JOINT_TRAJECTORY_TOPIC, self._on_trajectory, qos.RECORDER_QOS
        )
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinning = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._spinning and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutdown races
                if not self.context.ok():
                    return

    def _on_state(self, data: bytes) -> None:
        from qddleg_msgs_py.conversions import MessageError, leg_state_from_cdr

        try:
            state = leg_state_from_cdr(data)
        except MessageError:
            return
        entry = (state.stamp_s, state.position.tolist(), state.velocity.tolist(),
                 state.effort.tolist())
        with self.lock:
            self.states.append(entry)

    def _on_wrench(self, data: bytes) -> None:
        from qddleg_core.recording.cdr import wrench_stamped_fields

        fields = wrench_stamped_fields(data)
        if fields is None:
            return
        stamp, (fx, _, fz, _, _, _) = fields
        with self.lock:
            self.wrenches.append((stamp, fx, fz))

    def _on_controller(self, msg: Any) -> None:
        try:
            data = json.loads(msg.data)
        except ValueError:
            return
        with self.lock:
            self.controller.append(data)

    def _pairing(self) -> Any:
        from qddleg_msgs_py.conversions import PlanPairing

        if self._plans is None:
            self._plans = PlanPairing()
        return self._plans

    def _on_plan(self, msg: Any) -> None:
        from qddleg_msgs_py.conversions import MessageError

        with self.lock:
            try:
                self.plan = self._pairing().add_plan(msg).plan
            except MessageError:
                return

    def _on_plan_info(self, msg: Any) -> None:
        from qddleg_msgs_py.conversions import MessageError

        with self.lock:
            try:
                update = self._pairing().add_info(msg)
            except MessageError:
                return
            if update is not None:
                self.plan = update.plan

    def _on_trajectory(self, msg: Any) -> None:
        from qddleg_msgs_py.conversions import MessageError, setpoint_trajectory_from_msg

        try:
            trajectory = setpoint_trajectory_from_msg(msg)
        except MessageError:
            return
        if not math.isnan(trajectory.start_s):  # scheduled ahead (the jumps)
            with self.lock:
                self.scheduled.append(trajectory)

    def commanded(self, time_s: float, late_s: float = 0.0) -> TrajectoryPlayer | None:
        """The scheduled trajectory running at ``time_s`` (bridge clock), if any, played as the
        bridge played it: a trajectory that arrived ``late_s`` after its start runs whole from
        its arrival (``bridge_logic``), so its points come ``late_s`` later."""
        with self.lock:
            candidates = [
                t for t in self.scheduled if t.start_s <= time_s <= t.start_s + t.duration_s
            ]
        if not candidates:
            return None
        return TrajectoryPlayer(candidates[-1], candidates[-1].start_s + late_s)

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.endswith(": commands") and "bridge" in status.name:
                with self.lock:
                    self.bridge_status = {kv.key: kv.value for kv in status.values}
            elif status.name == RECORDER_STATUS_NAME:
                with self.lock:
                    self.recorder_status = {kv.key: kv.value for kv in status.values}
                    self.recorder_status_count += 1

    def bridge_commands(self) -> dict[str, str]:
        """The newest ``commands`` diagnostics of the bridge (lateness, controller gaps)."""
        with self.lock:
            return dict(self.bridge_status)

    def controller_count(self) -> int:
        """How many controller states have been received."""
        with self.lock:
            return len(self.controller)

    def last_controller(self) -> dict[str, Any]:
        with self.lock:
            return dict(self.controller[-1]) if self.controller else {}

    def call(
        self,
        service: str,
        kind: str = "trigger",
        data: bool = True,
        timeout_s: float = 60.0,
        resend_s: float | None = None,
        processes: ProcessSet | None = None,
    ) -> Any:
        """Call a Trigger or SetBool service; returns the response.

        With ``resend_s`` an idempotent request is sent again while unanswered that long: a
        request sent while a restarted server's discovery was stale is lost, not queued. With
        ``processes`` (the nodes this tool started) the wait ends at once when one of them
        exited, and keeps polling them, so a deaf node is started anew meanwhile.
        """
        from std_srvs.srv import SetBool, Trigger

        def check_processes(what: str) -> None:
            exited = processes.exited() if processes is not None else {}
            if exited:
                raise JumpError(f"node(s) exited while waiting for {service} to {what}: {exited}")

        srv = Trigger if kind == "trigger" else SetBool
        client = self.node.create_client(srv, service)
        try:
            deadline = time.monotonic() + timeout_s
            while not client.wait_for_service(timeout_sec=0.25):
                check_processes("appear")
                if time.monotonic() > deadline:
                    raise JumpError(f"service {service} did not appear within {timeout_s} s")
            request = srv.Request()
            if kind != "trigger":
                request.data = data
            futures = [client.call_async(request)]
            sent = time.monotonic()
            deadline = sent + timeout_s
            while not any(future.done() for future in futures):
                now = time.monotonic()
                check_processes("answer")
                if now > deadline:
                    raise JumpError(f"service {service} did not answer within {timeout_s} s")
                if resend_s is not None and now - sent > resend_s:
                    futures.append(client.call_async(request))
                    sent = now
                time.sleep(0.01)
            time.sleep(0.05)  # a duplicate's answer may be on its way: prefer a success
            answers = [future.result() for future in futures if future.done()]
            return next((a for a in answers if getattr(a, "success", False)), answers[0])
        finally:
            self.node.destroy_client(client)

    def set_parameters(
        self, node_name: str, values: dict[str, float], timeout_s: float = 30.0
    ) -> None:
        """Set parameters of another node (rcl_interfaces/SetParameters)."""
        from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
        from rcl_interfaces.srv import SetParameters

        client = self.node.create_client(SetParameters, f"{node_name}/set_parameters")
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                raise JumpError(f"{client.srv_name} did not appear")
            request = SetParameters.Request()
            for name, value in values.items():
                request.parameters.append(
                    Parameter(
                        name=name,
                        value=ParameterValue(
                            type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)
                        ),
                    )
                )
            future = client.call_async(request)
            deadline = time.monotonic() + timeout_s
            while not future.done():
                if time.monotonic() > deadline:
                    raise JumpError(f"{client.srv_name} did not answer")
                time.sleep(0.01)
            for result in future.result().results:
                if not result.successful:
                    raise JumpError(f"{node_name} refused parameters: {result.reason}")
        finally:
            self.node.destroy_client(client)

    def wait(self, predicate: Any, timeout_s: float, what: str, processes: ProcessSet) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return
            exited = processes.exited()
            if exited:
                raise JumpError(f"node(s) exited while waiting for {what}: {exited}")
            time.sleep(0.02)
        raise JumpError(f"timed out after {timeout_s} s waiting for {what}")

    def close(self) -> None:
        """Stop spinning first, then tear down (the executor must not run on a destroyed
        node)."""
        self._spinning = False
        self._thread.join(timeout=2.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


def admissible_box(
    leg: LegDescription, speeds_rad_s: Sequence[float] | None = None
) -> tuple[float, float]:
    """The box of knee-extensor limits under the knee's envelope with the highest jump.

    Sweeps the speed limit; at each speed the torque limit is the envelope's motoring limit
    there (the box's corner on the line), shrunk by 1 %. The optimiser service then solves
    with the chosen box.
    """
    from qddleg_core.optimisation.knee_extensor import KneeExtensorConfig, KneeExtensorOptimiser

    envelope = leg.knee_actuator.envelope
    hip_envelope = leg.hip_actuator.envelope
    optimiser = KneeExtensorOptimiser(KneeExtensorConfig.load())
    top = min(envelope.no_load_speed_rad_s, leg.knee_limits.velocity_max_rad_s)
    speeds = speeds_rad_s or list(np.linspace(0.35, 0.8, 7) * top)
    best: tuple[float, float, float] | None = None
    for speed in speeds:
        torque = 0.99 * min(
            float(envelope.motoring_limit_nm(speed)), float(hip_envelope.motoring_limit_nm(speed))
        )
        if torque <= 0.5:
            continue
        plan = optimiser.solve(tau_max_nm=torque, omega_max_rad_s=float(speed))
        if plan.success and (best is None or plan.h_max_m > best[2]):
            best = (torque, float(speed), plan.h_max_m)
    if best is None:
        raise JumpError("no admissible knee-extensor plan found under the motor's line")
    return best[0], best[1]


def _arrays(monitor: Monitor) -> dict[str, np.ndarray]:
    with monitor.lock:
        states = list(monitor.states)
        wrenches = list(monitor.wrenches)
    if not states or not wrenches:
        raise JumpError("no joint states or wrenches were received")
    return {
        "t": np.array([s[0] for s in states]),
        "position": np.array([s[1] for s in states]),
        "velocity": np.array([s[2] for s in states]),
        "effort": np.array([s[3] if len(s[3]) == 3 else [0.0] * 3 for s in states]),
        "wrench_t": np.array([w[0] for w in wrenches]),
        "force_z": np.array([w[2] for w in wrenches]),
    }


def achieved_metrics(
    data: dict[str, np.ndarray],
    plan: JumpPlan,
    leg: LegDescription,
    push_starts_s: Sequence[float | None],
    commanded: Sequence[TrajectoryPlayer | None] = (),
) -> list[dict[str, Any]]:
    """Per jump: apex, take-off speed, stance time, peak force, tracking error, limits.

    The push-off tracking error is measured against what the controller commanded (its jump
    trajectory, ``commanded``), else against the plan's nodes.
    """
    from qddleg_core.jump_metrics import ContactConfig, analyse

    weight = leg.total_mass_kg * GRAVITY_M_S2
    config = ContactConfig(push_on_n=max(1.1 * weight, ContactConfig.contact_on_n))
    jumps = analyse(
        data["wrench_t"],
        data["force_z"],
        data["t"],
        data["position"][:, 0],
        data["velocity"][:, 0],
        plan,
        config,
    )
    if not jumps:
        raise JumpError("no complete jump (take-off and touch-down) in the streams")
    planned = TrajectoryPlayer(plan_trajectory(plan, (0.0, 0.0), (0.0, 0.0)), 0.0)
    t = data["t"]
    limits = [leg.hip_limits, leg.knee_limits]
    results = []
    for index, push in enumerate(push_starts_s):
        # the jump whose take-off follows this push-off start (a reset's collapse or a bounce
        # may add flights of their own to the streams)
        candidates = [
            jump
            for jump in jumps
            if push is None
            or push - 0.05 <= jump.takeoff_s <= push + 2.0 * plan.stance_time_s + 0.1
        ]
        if not candidates:
            raise JumpError(f"jump {index + 1}: no take-off after its push-off in the streams")
        jump = candidates[0] if push is not None else jumps[min(index, len(jumps) - 1)]
        result: dict[str, Any] = {
            "apex_m": jump.apex_measured_m,
            "apex_from_flight_time_m": jump.apex_from_flight_m,
            "take_off_velocity_m_s": jump.takeoff_speed_m_s,
            "take_off_height_m": jump.takeoff_height_m,
            "stance_time_s": jump.stance_time_s,
            "peak_ground_force_n": jump.peak_force_n,
            "flight_time_s": jump.flight_time_s,
            "take_off_s": jump.takeoff_s,
            "touch_down_s": jump.touchdown_s,
            "push_start_force_s": jump.push_start_s,
        }
        if push is not None and math.isfinite(push):
            result["push_start_s"] = push
            mask = (t >= push) & (t <= push + plan.stance_time_s)
            command = commanded[index] if index < len(commanded) else None
            if np.any(mask):
                if command is not None:
                    reference = np.array([command.setpoint_at(ti).position_rad for ti in t[mask]])
                    result["tracking_reference"] = "commanded"
                else:
                    reference = np.array(
                        [planned.setpoint_at(ti - push).position_rad for ti in t[mask]]
                    )
                    result["tracking_reference"] = "plan"
                error = data["position"][mask][:, 1:3] - reference
                result["tracking_rms_rad"] = [float(v) for v in np.sqrt(np.mean(error**2, axis=0))]
                result["tracking_max_rad"] = [float(v) for v in np.max(np.abs(error), axis=0)]
        # Limits over the jump (from 2 s before push-off to 1 s after touch-down): joint
        # ranges and speeds as measured; the torque actually applied is reported beside the
        # envelope's peak (the drive law clips every command to the envelope).
        start = (push if push is not None else jump.push_start_s) - 2.0
        window = (t >= start) & (t <= jump.touchdown_s + 1.0)
        q = data["position"][window][:, 1:3]
        qd = np.abs(data["velocity"][window][:, 1:3])
        effort = np.abs(data["effort"][window][:, 1:3])
        result["limits"] = {
            "max_applied_torque_nm": [float(v) for v in effort.max(axis=0)],
            "peak_torque_nm": [
                leg.hip_actuator.envelope.peak_torque_nm,
                leg.knee_actuator.envelope.peak_torque_nm,
            ],
            "min_position_rad": [float(v) for v in q.min(axis=0)],
            "max_position_rad": [float(v) for v in q.max(axis=0)],
            "position_range_rad": [[lim.position_min_rad, lim.position_max_rad] for lim in limits],
            "max_speed_rad_s": [float(v) for v in qd.max(axis=0)],
            "speed_limit_rad_s": [lim.velocity_max_rad_s for lim in limits],
        }
        ok = all(
            limits[i].position_min_rad - 0.02 <= q[:, i].min()
            and q[:, i].max() <= limits[i].position_max_rad + 0.02
            and qd[:, i].max() <= limits[i].velocity_max_rad_s
            for i in range(2)
        )
        result["limits"]["within_limits"] = bool(ok)
        after = t >= jump.touchdown_s + 0.5
        result["final_height_m"] = float(
            data["position"][after][-1, 0] if np.any(after) else data["position"][-1, 0]
        )
        results.append(result)
    return results


def write_figure(
    path: Path, data: dict[str, np.ndarray], plan: JumpPlan, push_s: float, title: str
) -> None:
    """Carriage height, ground force and knee torque against the plan."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = push_s if math.isfinite(push_s) else float(data["t"][0])
    figure, axes = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    axes[0].plot(data["t"] - t0, data["position"][:, 0], label="achieved")
    axes[0].plot(plan.time_s, plan.z_m, "--", label="plan (push-off)")
    axes[0].axhline(plan.h_max_m, color="gray", ls=":", label=f"plan h_max {plan.h_max_m:.3f} m")
    axes[0].set_ylabel("carriage (hip) height (m)")
    axes[0].legend(loc="upper right")
    axes[1].plot(data["wrench_t"] - t0, data["force_z"], label="achieved")
    axes[1].plot(plan.time_s, plan.force_z_n, "--", label="plan")
    axes[1].set_ylabel("vertical ground force (N)")
    axes[1].legend(loc="upper right")
    axes[2].plot(data["t"] - t0, data["effort"][:, 2], label="knee achieved")
    axes[2].plot(plan.time_s, plan.knee_torque_nm, "--", label="knee plan")
    axes[2].plot(data["t"] - t0, data["effort"][:, 1], label="hip achieved", alpha=0.7)
    axes[2].set_ylabel("joint torque (N m)")
    axes[2].set_xlabel("time from push-off start (s)")
    axes[2].legend(loc="lower right")
    for axis in axes:
        axis.grid(True, alpha=0.3)
    axes[0].set_xlim(-0.3, max(1.5, plan.stance_time_s + 1.2))
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def _gap(achieved: float, predicted: float) -> float:
    return (achieved - predicted) / predicted if predicted else math.nan


def write_summary(program: str, summary: dict[str, Any], json_path: str | None) -> bool:
    """Write ``summary`` as JSON to ``json_path`` (if given) and say where; False, with the
    reason on stderr, when it cannot be written (the tools then exit 2)."""
    if not json_path:
        return True
    try:
        Path(json_path).write_text(json.dumps(summary, indent=2))
    except OSError as error:
        print(f"{program}: cannot write {json_path}: {error}", file=sys.stderr)
        return False
    print(f"summary: {json_path}")
    return True


def check_output_paths(out: Path, json_path: str | None) -> str | None:
    """Why the output folder or the summary file cannot be written (None if they can).

    Checked before anything starts, so a bad path never costs a whole jump.
    """
    import tempfile

    if out.exists() and not out.is_dir():
        return f"--out {out} exists and is not a folder"
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out):
            pass
    except OSError as error:
        return f"--out {out} is not writable: {error.strerror or error}"
    if json_path:
        target = Path(json_path)
        if target.is_dir():
            return f"--json {target} is a folder"
        try:
            target.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=target.parent):
                pass
        except OSError as error:
            return f"--json {target}: its folder is not writable: {error.strerror or error}"
    return None


def _progress(message: str) -> None:
    print(f"qddleg jump: {message}", flush=True)


def wait_for_stand(monitor: Monitor, processes: ProcessSet, timeout_s: float) -> None:
    """Bring the controller to the stand pose, bounded, with progress output.

    Enables the controller when it is disabled or damping (the controller refuses while the
    leg is in the air or moving: it is asked again until it accepts), then waits until a
    controller state published after this call began reports ``standing``.
    """
    from qddleg_msgs_py import names

    deadline = time.monotonic() + timeout_s
    seen = monitor.controller_count()
    last_note = ""
    next_print = 0.0
    asked = time.monotonic()
    while time.monotonic() < deadline:
        exited = processes.exited()
        if exited:
            raise JumpError(f"node(s) exited while waiting for the stand pose: {exited}")
        fresh = monitor.controller_count() > seen
        state = monitor.last_controller()
        if fresh and state.get("standing"):
            return
        phase = state.get("phase")
        note = f"phase {phase}"
        # disabled or damping: enable; enabled but still not standing after a while (the stand
        # was reset under it, say): enable again, which moves to the stand pose from where the
        # leg is
        stuck = phase in ("idle", "stand") and time.monotonic() - asked > STAND_RETRY_S
        if fresh and (phase in ("disabled", "damping") or stuck):
            try:
                reply = monitor.call(
                    names.ENABLE_SERVICE, kind="setbool", data=True,
                    timeout_s=max(1.0, min(10.0, deadline - time.monotonic())), resend_s=2.0,
                    processes=processes,
                )
                note = f"enable: {reply.message}"
            except JumpError as error:
                # a restarted controller's service can stay unreachable for a while (its
                # killed predecessor's endpoints are still discovered): ask again, with a new
                # client, within the overall budget
                note = f"enable not answered yet ({error}); asking again"
            seen = monitor.controller_count()
            asked = time.monotonic()
        if note != last_note or time.monotonic() >= next_print:
            remaining = deadline - time.monotonic()
            _progress(f"waiting for the stand pose ({note}; {remaining:.0f} s left)")
            last_note, next_print = note, time.monotonic() + 5.0
        time.sleep(0.05)
    raise JumpError(f"the leg did not reach the stand pose within {timeout_s:g} s")


COMMAND_READER_NODES = ("sim-bridge", "hardware-bridge", "force-logger")
"""The set's nodes that read the controller's drive commands (the bridge, the recorder)."""


def wait_for_command_readers(monitor: Monitor, processes: ProcessSet, timeout_s: float) -> None:
    """Wait until the controller's drive-command publisher has matched every reader of the set
    (its ``command_readers``): a recorder whose reader the controller matched only after the
    jump's one trajectory went out (volatile) had a bag without it (a loaded fresh-clone run).
    """
    expected = sum(1 for spec in processes.specs if spec.subcommand in COMMAND_READER_NODES)
    seen = monitor.controller_count()
    monitor.wait(
        lambda: monitor.controller_count() > seen
        and int(monitor.last_controller().get("command_readers") or 0) >= expected,
        timeout_s,
        f"the controller's drive commands to reach all {expected} readers (bridge, recorder)",
        processes,
    )


RECORDER_STATUS_NAME = "qddleg force_logger: recorder"
"""The force logger's recorder diagnostics (``written_per_topic``: messages written so far)."""
RECORDED_STREAMS = ("joint_states", "qddleg/wrench")
"""The streams a recording must hold before a jump is asked for (by their names' ends)."""


def wait_for_recorder_streams(monitor: Monitor, processes: ProcessSet, timeout_s: float) -> None:
    """With a force logger in the set that records: wait until its diagnostics show joint states
    and wrenches written (a logger whose readers matched the bridge's writers only late, under
    load, had a bag of the jump without a single state). Returns at once without a logger, or
    when the logger is not recording."""
    if not any(spec.subcommand == "force-logger" for spec in processes.specs):
        return

    def written(status: dict[str, str]) -> dict[str, int]:
        counts: dict[str, int] = {}
        for item in status.get("written_per_topic", "").split(","):
            topic, _, count = item.rpartition(":")
            if topic and count.isdigit():
                counts[topic] = int(count)
        return counts

    def ready() -> bool:
        with monitor.lock:
            status, fresh = dict(monitor.recorder_status), monitor.recorder_status_count > seen
        if not fresh:
            return False
        if status.get("recording") != "True":
            return True  # nothing recorded: nothing to wait for
        counts = written(status)
        return all(any(topic.endswith(stream) and count > 0 for topic, count in counts.items())
                   for stream in RECORDED_STREAMS)

    with monitor.lock:
        seen = monitor.recorder_status_count
    try:
        monitor.wait(ready, timeout_s, "the recorder to write joint states and wrenches",
                     processes)
    except JumpError as error:
        with monitor.lock:  # what was seen: no status at all, or one without the streams
            received, status = monitor.recorder_status_count - seen, monitor.recorder_status
        raise JumpError(f"{error} ({received} recorder statuses received meanwhile; the last: "
                        f"recording={status.get('recording')}, "
                        f"written_per_topic={status.get('written_per_topic')})") from error


def start_session(
    monitor: Monitor, processes: ProcessSet, timing: str, tool: str
) -> str | None:
    """The start of a ``jump`` or ``hop`` run on a stack this tool brought up: start recording
    (returns the bag's path, or None with the reason on stderr), wait for the controller, and
    on the wall clock put the stand back and enable. A realtime bridge simulates from its
    start, before the controller runs, so the leg may have collapsed: the reset puts it back
    (zero torque) and the controller moves to the stand pose from there (wait_for_stand
    retries if refused)."""
    from qddleg_msgs_py import names

    bag = None
    started = monitor.call(names.RECORD_START_SERVICE, timeout_s=60.0, processes=processes)
    if started.success:
        bag = str(started.message)
    else:
        print(f"{tool}: recording not started: {started.message}", file=sys.stderr)
    monitor.wait(lambda: bool(monitor.last_controller()), 60.0, "the controller", processes)
    if timing == "realtime":
        monitor.call(names.RESET_SERVICE, timeout_s=30.0, processes=processes)
        monitor.call(names.ENABLE_SERVICE, kind="setbool", data=True, timeout_s=10.0,
                     processes=processes)
    return bag


def request_jump(monitor: Monitor, processes: ProcessSet, timeout_s: float) -> str:
    """Call /qddleg/jump; while the answer is "not standing still yet", wait and ask again."""
    from qddleg_msgs_py import names

    deadline = time.monotonic() + timeout_s
    while True:
        reply = monitor.call(names.JUMP_SERVICE, resend_s=5.0, processes=processes)
        if reply.success:
            return str(reply.message)
        if "not standing" not in reply.message or time.monotonic() > deadline:
            raise JumpError(f"jump refused: {reply.message}")
        _progress(f"jump refused ({reply.message}); waiting for the stand pose")
        wait_for_stand(monitor, processes, max(1.0, deadline - time.monotonic()))


def _bridge_figures(monitor: Monitor) -> dict[str, float]:
    """The bridge's command figures from its newest diagnostics (ms and counts)."""
    values = monitor.bridge_commands()
    figures: dict[str, float] = {}
    for key in ("late", "last_late_ms", "max_late_ms", "controller_gap_max_ms",
                "controller_gap_p99_ms", "stale", "rejected"):
        try:
            figures[key] = float(values[key])
        except (KeyError, ValueError):
            figures[key] = math.nan
    return figures


def obtain_plan(monitor: Monitor, processes: ProcessSet) -> dict[str, Any]:
    """Call the optimiser service, wait for the reply's plan with its info on the wire and for
    the controller to take it; returns the reply (raises JumpError on a failed solve or a
    refused plan). ``monitor.plan`` is then that plan."""
    from qddleg_msgs_py import names
    from qddleg_msgs_py.client import plan_matches_reply

    with monitor.lock:
        monitor.plan = None
    reply = monitor.call(names.OPTIMISE_SERVICE, timeout_s=120.0, resend_s=10.0,
                         processes=processes)
    if not reply.success:
        raise JumpError(f"optimisation failed: {reply.message}")
    planned: dict[str, Any] = json.loads(reply.message)
    monitor.wait(
        lambda: monitor.plan is not None and plan_matches_reply(monitor.plan, planned),
        30.0,
        "the plan of the reply, with its info",
        processes,
    )
    seen = monitor.controller_count()
    monitor.wait(
        lambda: monitor.controller_count() > seen
        and bool(
            monitor.last_controller().get("plan_loaded")
            or monitor.last_controller().get("plan_refusal")
        ),
        10.0,
        "the controller to take the plan",
        processes,
    )
    refusal = monitor.last_controller().get("plan_refusal", "")
    if refusal:
        raise JumpError(f"the controller refused the plan: {refusal}")
    return planned


def jump_once(
    monitor: Monitor, processes: ProcessSet, args: argparse.Namespace, index: int
) -> dict[str, Any]:
    """Plan, stand, jump, land, stand again; returns the times and the plan's reply."""

    wait_for_stand(monitor, processes, args.stand_timeout)
    jumps_before = int(monitor.last_controller().get("jumps", 0))
    planned = obtain_plan(monitor, processes)
    wait_for_stand(monitor, processes, args.stand_timeout)
    wait_for_command_readers(monitor, processes, 30.0)
    wait_for_recorder_streams(monitor, processes, 30.0)
    late_before = _bridge_figures(monitor)["late"]
    started = time.monotonic()
    message = request_jump(monitor, processes, args.stand_timeout)
    _progress(f"jump {index + 1}: {message}")
    monitor.wait(
        lambda: (
            monitor.last_controller().get("phase") in ("stand", "damping")
            and monitor.last_controller().get("jumps", 0) > jumps_before
        ),
        args.timeout,
        "the leg to land and stand",
        processes,
    )
    final = monitor.last_controller()
    if final.get("phase") == "damping":
        raise JumpError(f"controller went to damping: {final.get('reason')}")
    time.sleep(0.3)
    bridge = _bridge_figures(monitor)
    # The jump's trajectory is the only one scheduled ahead, so a late count that rose is its
    # own: the bridge then ran it whole from its arrival, last_late_ms after its start.
    late = bridge["late"] > late_before and math.isfinite(bridge["last_late_ms"])
    return {
        "planned": planned,
        "push_start_s": final.get("push_start"),
        "played_late_s": bridge["last_late_ms"] / 1e3 if late else 0.0,
        "wall_s": time.monotonic() - started,
        "bridge": bridge,
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Bring up, jump ``args.jumps`` times, record, compare; returns the summary."""
    out = Path(args.out)
    # The tool owns every node it talks to: run them on a domain of their own so that other ROS
    # work on this machine (same topic names) cannot cross-talk.
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    elif "ROS_DOMAIN_ID" not in os.environ:
        os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 100))
    leg_path = config_path(STANDS[args.stand])
    leg = load_leg_description(leg_path)
    optimiser: dict[str, Any] = {"tau_max": THESIS_TAU_MAX_NM, "omega_max": THESIS_OMEGA_MAX_RAD_S}
    if args.stand == "realistic":
        if args.realistic_planner == "detailed":
            optimiser = {"model": "detailed_leg", "leg_description": str(leg_path)}
        else:
            torque, speed = admissible_box(leg)
            optimiser = {"tau_max": torque, "omega_max": speed}
            _progress(
                f"knee-extensor plan inside the motor's line: box {torque:.2f} N m / "
                f"{speed:.1f} rad/s"
            )
    if args.target_apex is not None:
        optimiser["target_apex_m"] = args.target_apex
    extra = {
        "force-logger": {"autostart": False, "output_dir": str((out / "bags").resolve())},
        "optimiser": optimiser,
    }
    params_files = ({"hardware-bridge": HIL_DRIVE_CONFIGS[args.hil_drives]}
                    if args.stand == "hil" else None)
    specs = node_set(STAND_SETS.get(args.stand, "sim"), str(leg_path), args.command_mode,
                     args.timing, extra=extra, params_files=params_files,
                     namespace=args.namespace)
    log_path = out / "nodes.log"
    log_path.write_text("")
    echo = (lambda line: print(line, flush=True)) if args.verbose else None
    summary: dict[str, Any] = {
        "stand": args.stand,
        "hil_drives": args.hil_drives if args.stand == "hil" else None,
        "leg_description": str(leg_path),
        "command_mode": args.command_mode,
        "timing": args.timing,
        "planner": "detailed_leg" if optimiser.get("model") == "detailed_leg" else "knee_extensor",
        "target_apex_m": args.target_apex,
        "nodes_log": str(log_path),
        "ros_domain_id": int(os.environ["ROS_DOMAIN_ID"]),
        "namespace": normalise_namespace(args.namespace),
    }
    start_wall = time.monotonic()
    processes = ProcessSet(specs, echo=echo, log_path=log_path)
    monitor: Monitor | None = None
    bag = None
    runs: list[dict[str, Any]] = []
    try:
        processes.start()
        monitor = Monitor(args.namespace)
        from qddleg_msgs_py import names

        bag = start_session(monitor, processes, args.timing, "qddleg jump")
        for index in range(args.jumps):
            runs.append(jump_once(monitor, processes, args, index))
        if bag:
            stopped = monitor.call(names.RECORD_STOP_SERVICE, timeout_s=30.0, processes=processes)
            summary["bag_close"] = stopped.message
        data = _arrays(monitor)
        plan = monitor.plan
        assert plan is not None
    finally:
        if monitor is not None:
            monitor.close()
        codes = processes.stop()
        summary["node_exit_codes"] = codes
    summary["wall_time_s"] = time.monotonic() - start_wall
    planned = runs[-1]["planned"]
    predicted = {
        "model": plan.model,  # the plan received with its info, equal to the reply's
        "apex_m": float(plan.h_max_m),
        "take_off_velocity_m_s": float(planned["v_to"]),
        "take_off_height_m": float(planned["h_to"]),
        "stance_time_s": float(planned["stance_time"]),
        "peak_ground_force_n": float(plan.peak_force_n),
    }
    pushes = [r["push_start_s"] for r in runs]
    jumps = achieved_metrics(
        data,
        plan,
        leg,
        pushes,
        [monitor.commanded(r["push_start_s"], r["played_late_s"])
         if r["push_start_s"] is not None else None for r in runs],
    )
    summary["thesis_plan"] = planned
    summary["predicted"] = predicted
    summary["runs"] = []
    for run_info, achieved in zip(runs, jumps):
        achieved["bridge"] = run_info["bridge"]
        achieved["commanded_late_s"] = run_info["played_late_s"]  # the reference's shift
        achieved["jump_wall_time_s"] = run_info["wall_s"]
        summary["runs"].append(achieved)
    achieved = jumps[0]
    summary["achieved"] = achieved
    summary["gap"] = {
        key: _gap(achieved[key], predicted[key])
        for key in ("apex_m", "take_off_velocity_m_s", "stance_time_s", "peak_ground_force_n")
    }
    summary["bag"] = bag
    figures = out / "figures"
    figures.mkdir(exist_ok=True)
    write_figure(
        figures / "jump.png",
        data,
        plan,
        runs[0]["push_start_s"] if runs[0]["push_start_s"] is not None else math.nan,
        f"{args.stand} stand, {args.command_mode} mode, {args.timing}",
    )
    summary["figures"] = [str(figures / "jump.png")]
    if bag:
        try:
            from qddleg_ros.tools.report import report

            bag_summary = report(Path(bag), figures, namespace=args.namespace)
            listed = bag_summary.get("figures", [])
            summary["figures"] += (
                [str(figures / p) for p in listed] if isinstance(listed, list) else []
            )
        except Exception as error:  # noqa: BLE001 - the figures from the bag are an extra
            summary["report_error"] = f"{type(error).__name__}: {error}"
    within = all(
        abs(_gap(run["apex_m"], predicted["apex_m"])) <= TOLERANCE
        and abs(_gap(run["take_off_velocity_m_s"], predicted["take_off_velocity_m_s"]))
        <= TOLERANCE
        for run in summary["runs"]
    )
    summary["within_10_percent"] = bool(within)
    summary["lands_and_stands"] = bool(
        all(run["limits"]["within_limits"] for run in summary["runs"])
        and abs(data["position"][-1, 0] - leg.stand_height_m) < 0.01
    )
    return summary


def print_table(summary: dict[str, Any]) -> None:
    """Predicted against achieved (every jump when there were several)."""
    rows = [
        ("apex height of the carriage (m)", "apex_m"),
        ("take-off velocity (m/s)", "take_off_velocity_m_s"),
        ("stance time (s)", "stance_time_s"),
        ("peak ground force (N)", "peak_ground_force_n"),
    ]
    print(
        f"\n{summary['stand']} stand ({summary['planner']} plan), {summary['command_mode']} "
        f"mode, {summary['timing']}"
    )
    for index, achieved in enumerate(summary["runs"]):
        if len(summary["runs"]) > 1:
            print(f"jump {index + 1}")
        print(f"{'quantity':<34}{'predicted':>11}{'achieved':>11}{'gap':>9}")
        for label, key in rows:
            predicted = summary["predicted"][key]
            gap = _gap(achieved[key], predicted) if achieved[key] is not None else math.nan
            print(f"{label:<34}{predicted:>11.4f}{achieved[key]:>11.4f}{100 * gap:>8.1f}%")
        if "tracking_rms_rad" in achieved:
            rms = achieved["tracking_rms_rad"]
            print(f"push-off tracking error RMS (hip, knee): {rms[0]:.4f}, {rms[1]:.4f} rad")
        bridge = achieved.get("bridge", {})
        print(
            f"bridge: {bridge.get('late', 0):.0f} late trajectories (worst "
            f"{bridge.get('max_late_ms', 0):.1f} ms), worst controller gap "
            f"{bridge.get('controller_gap_max_ms', 0):.1f} ms; within limits: "
            f"{achieved['limits']['within_limits']}, stands again at "
            f"{achieved['final_height_m']:.3f} m"
        )
    print(f"bag: {summary.get('bag')}")


def _clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _positive(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def _count(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def _namespace(text: str) -> str:
    try:
        return normalise_namespace(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def build_parser() -> argparse.ArgumentParser:
    """The command-line options."""
    parser = argparse.ArgumentParser(prog="qddleg jump", description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="out/jump", help="folder for bag, figures, logs")
    parser.add_argument("--json", default=None, help="write the summary JSON here")
    parser.add_argument("--stand", choices=sorted(STANDS), default="knee_extensor")
    parser.add_argument(
        "--hil-drives",
        choices=sorted(HIL_DRIVE_CONFIGS),
        default="mit",
        help="hil stand: the simulated drive family behind the hardware bridge (mit: "
        "config/hardware_bridge_hil.yaml; cia402: config/hardware_bridge_hil_cia402.yaml)",
    )
    parser.add_argument(
        "--command-mode",
        choices=("impedance", "effort"),
        default="impedance",
        help="impedance: trajectories with gains, the PD closed in the bridge at its physics "
        "rate; effort: the controller closes the PD per joint state (lockstep only)",
    )
    parser.add_argument("--timing", choices=("lockstep", "realtime"), default="lockstep")
    parser.add_argument(
        "--namespace", type=_namespace, default="/",
        help="run the stack under this ROS namespace (e.g. leg1, as bringup --namespace): "
        "a second 'qddleg jump --namespace leg2' may run beside it on the same domain",
    )
    parser.add_argument(
        "--timeout", type=_positive, default=180.0, help="wall time for each jump (s)"
    )
    parser.add_argument(
        "--stand-timeout",
        type=_positive,
        default=60.0,
        help="wall time to wait for the stand pose before each jump (s)",
    )
    parser.add_argument(
        "--jumps", type=_count, default=1, help="jumps in a row without restarting anything"
    )
    parser.add_argument(
        "--realistic-planner",
        choices=("detailed", "box"),
        default="detailed",
        help="realistic stand: the optimiser service's detailed-leg model (link masses, rotor "
        "inertia, the motor's line), or its knee-extensor model under the largest box inside "
        "the line",
    )
    parser.add_argument(
        "--target-apex",
        type=_positive,
        default=None,
        metavar="METRES",
        help="plan a jump to this apex of the carriage (m) with the least Joule heat (the "
        "optimiser's target_apex_m) instead of the highest jump",
    )
    parser.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID for the nodes (default: $ROS_DOMAIN_ID, else random)",
    )
    parser.add_argument("--verbose", action="store_true", help="show the nodes' output")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the jump; exit 0 when it ran (and, on the knee-extensor stand, met the 10 %)."""
    args = build_parser().parse_args(list(sys.argv if argv is None else argv)[1:])
    if args.timing == "realtime" and args.command_mode == "effort":
        print(
            "qddleg jump: warning: effort mode closes the joint PD through DDS (several ms of "
            "latency in realtime); the stance gains are not stable with that delay -- use "
            "--command-mode impedance with --timing realtime (docs/controller.md)",
            file=sys.stderr,
        )
    problem = check_output_paths(Path(args.out), args.json)
    if problem:
        print(f"qddleg jump: {problem}", file=sys.stderr)
        return 2
    try:
        summary = run(args)
    except JumpError as error:
        print(
            f"qddleg jump: {error} (node output in {Path(args.out) / 'nodes.log'})",
            file=sys.stderr,
        )
        return 1
    summary = _clean(summary)
    print_table(summary)
    if not write_summary("qddleg jump", summary, args.json):
        return 2
    if args.stand in KNEE_EXTENSOR_PLANS and not (
        summary["within_10_percent"] and summary["lands_and_stands"]
    ):
        print(
            f"qddleg jump: the {args.stand} stand missed the 10 % target or a limit",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
