"""``qddleg report BAG --out DIR``: figures and a JSON summary of a recorded experiment.

Reads any rosbag2 bag (MCAP or sqlite3, from ``force_logger`` or ``ros2 bag record``) with
rosbags' ``AnyReader`` and the message definitions stored in it; uses ``/qddleg/wrench``
(geometry_msgs/WrenchStamped), ``/joint_states`` (sensor_msgs/JointState, joints rail, hip,
knee), ``/qddleg/joint_trajectory`` (the controller's setpoint trajectories) and
``/qddleg/jump_plan`` (both trajectory_msgs/JointTrajectory) with ``/qddleg/jump_plan_info``
(std_msgs/String JSON: the plan's model, limits and predicted apex, paired with the plan by its
stamp through :class:`qddleg_msgs_py.conversions.PlanPairing`, as the live nodes pair them),
whichever are present; a plan recorded without its info is reported with model unknown and the
apex of its take-off. Jump metrics come from :func:`qddleg_core.jump_metrics.analyse`. The
commanded torque drawn in ``joints.png`` is the drive law
(:func:`qddleg_core.backend.drive_law_nm`) of the setpoint in force at each recorded joint
state, at that state: what the bridge requested before the envelope clip, at the publish rate
(the measured effort is the applied, clipped torque).

A recording interrupted by kill -9, or a bag whose files were cut, is recovered first
(:func:`qddleg_core.recording.recover_bag`; ``--recover`` forces it; it also runs automatically
when the folder has an unfinished, missing, unlisted or cut file, or no ``metadata.yaml``).

Outputs in ``--out``: ``ground_force.png``, ``joints.png``, ``carriage_height.png``,
``plan_vs_measured.png``, ``summary.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qddleg_core.backend import drive_law_nm
from qddleg_core.jump_metrics import ContactConfig, JumpMetrics, analyse, phases
from qddleg_core.plan import JumpPlan, PlanInfo
from qddleg_core.recording import RecordingError, RecoveryResult, needs_recovery, recover_bag
from qddleg_core.trajectory import SetpointTrajectory, TrajectoryPlayer
from qddleg_msgs_py.conversions import (
    PlanPairing,
    plan_info_to_mapping,
    setpoint_trajectory_from_msg,
)
from qddleg_msgs_py.names import (
    JOINT_STATES_TOPIC,
    JOINT_TRAJECTORY_TOPIC,
    JUMP_PLAN_INFO_TOPIC,
    JUMP_PLAN_TOPIC,
    WRENCH_TOPIC,
    namespaced,
    normalise_namespace,
)

REPORT_TOPICS = (WRENCH_TOPIC, JOINT_STATES_TOPIC, JOINT_TRAJECTORY_TOPIC, JUMP_PLAN_TOPIC,
                 JUMP_PLAN_INFO_TOPIC)
"""The contract's relative names the report reads, in the bag under the recording stack's
namespace (``/joint_states``, or ``/leg1/joint_states`` from a stack under ``leg1``)."""


def stack_namespaces(topics: Any) -> list[str]:
    """Namespaces in which ``topics`` (a bag's topic names) hold a stack's wrench or joint
    states, sorted (``["/"]`` for a stack in the root namespace)."""
    found = set()
    for topic in topics:
        for name in (WRENCH_TOPIC, JOINT_STATES_TOPIC):
            if topic == "/" + name:
                found.add("/")
            elif topic.endswith("/" + name):
                found.add(topic[: -len(name) - 1])
    return sorted(found)


def choose_namespace(topics: Any, namespace: str | None) -> str:
    """The namespace to report on: ``namespace`` if given, else the bag's only stack's.

    Raises:
        ValueError: no namespace given and the bag holds several stacks.
    """
    if namespace is not None:
        return normalise_namespace(namespace)
    found = stack_namespaces(topics)
    if len(found) > 1:
        raise ValueError(f"the bag holds the topics of several stacks {found}: choose one "
                         "with --namespace")
    return found[0] if found else "/"


def _stamp(msg: Any) -> float:
    return float(msg.header.stamp.sec) + float(msg.header.stamp.nanosec) * 1e-9


@dataclass
class Streams:
    """Arrays read from a bag (times are header stamps, s)."""

    wrench_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    force: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    state_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    state_names: list[str] = field(default_factory=list)
    namespace: str = "/"
    """The recording stack's namespace whose topics were read."""
    position: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    effort: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    trajectories: list[tuple[float, SetpointTrajectory]] = field(default_factory=list)
    """(resolved start, trajectory) in recording order; a zero stamp (start on receipt)
    resolves to the stamp of the newest joint state recorded before it."""
    plans: list[tuple[float, JumpPlan]] = field(default_factory=list)
    """(stamp, plan) in recording order, each described by its info if the bag holds it."""
    plan_notes: list[str] = field(default_factory=list)
    """Why a plan is not described (no info recorded for it, info refused)."""
    counts: dict[str, int] = field(default_factory=dict)
    types: dict[str, str] = field(default_factory=dict)
    start_ns: int = 0
    duration_ns: int = 0
    rejected: int = 0


def plan_from_trajectory(msg: Any) -> JumpPlan:
    """A JumpPlan from a (rosbags or rclpy) JointTrajectory alone (undescribed)."""
    from qddleg_msgs_py.conversions import jump_plan_from_msg

    return jump_plan_from_msg(msg)


def plan_description(plan: JumpPlan) -> dict[str, Any]:
    """What the report says about a plan: the service summary plus model, predicted apex,
    the take-off apex, limits and warm-start extras (``described`` False: no info was
    recorded for it, so the model and limits are unknown)."""
    info = plan_info_to_mapping(PlanInfo.of_plan(plan, 0))
    return {
        **plan.summary(),
        "described": plan.is_described,
        "model": plan.model or None,
        "predicted_apex_m": plan.h_max_m,
        "take_off_apex_m": plan.take_off_apex_m,
        "limits": info["limits"],
        "extras": info["extras"],
    }


def read_streams(bag: Path, namespace: str | None = None) -> Streams:
    """Read the report topics of ``bag`` (folder or single storage file) of the stack in
    ``namespace`` (default: the bag's only stack, :func:`choose_namespace`)."""
    from rosbags.highlevel import AnyReader

    out = Streams()
    wrench_t: list[float] = []
    force: list[list[float]] = []
    state_t: list[float] = []
    rows: dict[str, list[list[float]]] = {"position": [], "velocity": [], "effort": []}
    with AnyReader([bag]) as reader:
        out.start_ns, out.duration_ns = int(reader.start_time), int(reader.duration)
        out.counts = {c.topic: 0 for c in reader.connections}
        out.types = {c.topic: c.msgtype for c in reader.connections}
        out.namespace = choose_namespace(out.types, namespace)
        wrench_topic, states_topic, trajectory_topic, plan_topic, info_topic = (
            namespaced(out.namespace, name) for name in REPORT_TOPICS)
        wanted = [
            c for c in reader.connections
            if c.topic in (wrench_topic, states_topic, trajectory_topic, plan_topic, info_topic)
        ]
        pairing = PlanPairing()
        for connection in reader.connections:
            out.counts[connection.topic] = connection.msgcount
        for connection, _, raw in reader.messages(connections=wanted):
            try:
                msg: Any = reader.deserialize(raw, connection.msgtype)
            except Exception:  # noqa: BLE001 - a foreign type under a known name
                out.rejected += 1
                continue
            topic, msgtype = connection.topic, connection.msgtype
            if topic == wrench_topic and msgtype == "geometry_msgs/msg/WrenchStamped":
                wrench_t.append(_stamp(msg))
                f = msg.wrench.force
                force.append([f.x, f.y, f.z])
            elif topic == states_topic and msgtype == "sensor_msgs/msg/JointState":
                names = list(msg.name)
                if not out.state_names:
                    out.state_names = names
                if names != out.state_names or any(
                    len(getattr(msg, k)) != len(names) for k in rows
                ):
                    out.rejected += 1
                    continue
                state_t.append(_stamp(msg))
                for key in rows:
                    rows[key].append([float(v) for v in getattr(msg, key)])
            elif topic == trajectory_topic and msgtype == "trajectory_msgs/msg/JointTrajectory":
                try:
                    trajectory = setpoint_trajectory_from_msg(msg)
                except ValueError:  # MessageError
                    out.rejected += 1  # the bridge rejected it too
                    continue
                start = trajectory.start_s
                if math.isnan(start):
                    start = state_t[-1] if state_t else _stamp(msg)
                out.trajectories.append((float(start), trajectory))
            elif topic == plan_topic and msgtype == "trajectory_msgs/msg/JointTrajectory":
                try:
                    update = pairing.add_plan(msg)
                except ValueError:  # MessageError
                    out.rejected += 1
                    continue
                out.plans.append((_stamp(msg), update.plan))
                out.plan_notes.append(update.note)
            elif topic == info_topic and msgtype == "std_msgs/msg/String":
                try:
                    described = pairing.add_info(msg)
                except ValueError:  # MessageError: malformed, or not this plan's
                    out.rejected += 1
                    continue
                if described is not None:  # describes the pairing's plan: the last one
                    out.plans[-1] = (out.plans[-1][0], described.plan)
                    out.plan_notes[-1] = ""
    order = np.argsort(wrench_t, kind="stable")
    out.wrench_t = np.asarray(wrench_t)[order]
    out.force = np.asarray(force, dtype=float).reshape(-1, 3)[order]
    order = np.argsort(state_t, kind="stable")
    out.state_t = np.asarray(state_t)[order]
    width = len(out.state_names)
    for key in rows:
        setattr(out, key, np.asarray(rows[key], dtype=float).reshape(-1, width)[order])
    return out


def _joint(streams: Streams, key: str, joint: str) -> np.ndarray | None:
    if joint not in streams.state_names:
        return None
    values: np.ndarray = getattr(streams, key)
    return values[:, streams.state_names.index(joint)]


def commanded_torque_nm(streams: Streams) -> np.ndarray:
    """The torque the bridge's drive law requested at each recorded joint state, shape (N, 2)
    for (hip, knee); NaN before the first trajectory or without hip/knee states.

    The setpoint in force at time t is that of the trajectory with the latest start <= t (a
    newer one replaces the running one from its start; later in the recording wins a tie),
    evaluated by the bridge's own :class:`TrajectoryPlayer`.
    """
    torque = np.full((len(streams.state_t), 2), np.nan)
    q = [_joint(streams, "position", joint) for joint in ("hip", "knee")]
    qd = [_joint(streams, "velocity", joint) for joint in ("hip", "knee")]
    if not streams.trajectories or any(v is None for v in (*q, *qd)):
        return torque
    order = sorted(range(len(streams.trajectories)),
                   key=lambda k: (streams.trajectories[k][0], k))
    starts = np.array([streams.trajectories[k][0] for k in order])
    players = [TrajectoryPlayer(streams.trajectories[k][1], streams.trajectories[k][0])
               for k in order]
    active = np.searchsorted(starts, streams.state_t, side="right") - 1
    for i, k in enumerate(active):
        if k < 0:
            continue
        s = players[k].setpoint_at(float(streams.state_t[i]))
        position = np.array([q[0][i], q[1][i]])  # type: ignore[index]
        velocity = np.array([qd[0][i], qd[1][i]])  # type: ignore[index]
        torque[i] = drive_law_nm(s.position_rad, s.velocity_rad_s, s.kp_nm_per_rad,
                                 s.kd_nm_s_per_rad, s.feedforward_nm, position, velocity)
    return torque


def jump_metrics(streams: Streams, config: ContactConfig) -> list[JumpMetrics]:
    """Jumps of the streams, compared with the last plan in the bag (if any)."""
    rail_z = _joint(streams, "position", "rail")
    rail_v = _joint(streams, "velocity", "rail")
    plan = streams.plans[-1][1] if streams.plans else None
    jumps = analyse(
        streams.wrench_t,
        streams.force[:, 2],
        streams.state_t if rail_z is not None else (),
        rail_z if rail_z is not None else (),
        rail_v if rail_v is not None else (),
        plan=plan,
        config=config,
    )
    return jumps


def _shade(axis: Any, t: np.ndarray, contact: np.ndarray, origin: float) -> None:
    """Shade flight phases (contact False) on ``axis``."""
    if len(t) == 0:
        return
    edges = np.flatnonzero(np.diff(contact.astype(int))) + 1
    bounds = np.concatenate([[0], edges, [len(t) - 1]])
    labelled = False
    for a, b in zip(bounds[:-1], bounds[1:]):
        if not contact[a]:
            axis.axvspan(t[a] - origin, t[b] - origin, color="tab:blue", alpha=0.12,
                         label=None if labelled else "flight")
            labelled = True


def _figures(streams: Streams, jumps: list[JumpMetrics], config: ContactConfig,
             out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    times = [a[0] for a in (streams.wrench_t, streams.state_t) if len(a)]
    origin = min(times) if times else 0.0
    contact = phases(streams.wrench_t, streams.force[:, 2], config)

    fig, axis = plt.subplots(figsize=(9, 4))
    if len(streams.wrench_t):
        axis.plot(streams.wrench_t - origin, streams.force[:, 2], label="F_z", lw=1)
        axis.plot(streams.wrench_t - origin, streams.force[:, 0], label="F_x", lw=0.8)
        _shade(axis, streams.wrench_t, contact, origin)
    for level, text in ((config.contact_on_n, "contact on"), (config.contact_off_n, "off")):
        axis.axhline(level, color="grey", ls=":", lw=0.8)
        axis.annotate(text, (0, level), fontsize=7, color="grey")
    for jump in jumps:
        axis.axvline(jump.push_start_s - origin, color="tab:green", ls="--", lw=0.8)
        axis.axvline(jump.takeoff_s - origin, color="tab:red", ls="--", lw=0.8)
        axis.axvline(jump.touchdown_s - origin, color="tab:purple", ls="--", lw=0.8)
    axis.set_xlabel("time (s)")
    axis.set_ylabel("ground reaction force (N)")
    axis.set_title("Ground force (dashed: push-off start, take-off, touch-down)")
    axis.legend(loc="upper right")
    axis.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "ground_force.png", dpi=110)
    plt.close(fig)
    written.append("ground_force.png")

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    commanded = commanded_torque_nm(streams)
    for index, joint in enumerate(("hip", "knee")):
        effort = _joint(streams, "effort", joint)
        speed = _joint(streams, "velocity", joint)
        if effort is not None:
            top.plot(streams.state_t - origin, effort, label=f"{joint} applied", lw=1)
        if np.any(np.isfinite(commanded[:, index])):
            top.plot(streams.state_t - origin, commanded[:, index], ls="--", lw=0.8,
                     label=f"{joint} commanded (before the clip)")
        if speed is not None:
            bottom.plot(streams.state_t - origin, speed, label=joint, lw=1)
    for axis, label in ((top, "joint torque (N m)"), (bottom, "joint speed (rad/s)")):
        _shade(axis, streams.wrench_t, contact, origin)
        axis.set_ylabel(label)
        axis.grid(alpha=0.3)
        if axis.get_legend_handles_labels()[0]:
            axis.legend(loc="upper right", fontsize=8)
    bottom.set_xlabel("time (s)")
    top.set_title("Joint torques and speeds")
    fig.tight_layout()
    fig.savefig(out / "joints.png", dpi=110)
    plt.close(fig)
    written.append("joints.png")

    fig, axis = plt.subplots(figsize=(9, 4))
    rail = _joint(streams, "position", "rail")
    if rail is not None:
        axis.plot(streams.state_t - origin, rail, label="hip height (rail)", lw=1)
    _shade(axis, streams.wrench_t, contact, origin)
    for jump in jumps:
        if math.isfinite(jump.apex_from_flight_m):
            axis.plot([jump.takeoff_s - origin, jump.touchdown_s - origin],
                      [jump.apex_from_flight_m] * 2, color="tab:red", ls="--", lw=0.8,
                      label="apex from flight time" if jump.index == 0 else None)
        if jump.plan is not None:
            axis.plot([jump.takeoff_s - origin, jump.touchdown_s - origin],
                      [jump.plan.h_max_m] * 2, color="tab:green", ls=":", lw=1,
                      label="planned h_max" if jump.index == 0 else None)
    axis.set_xlabel("time (s)")
    axis.set_ylabel("carriage height (m)")
    axis.set_title("Carriage height with phases (shaded: flight)")
    axis.grid(alpha=0.3)
    if axis.get_legend_handles_labels()[0]:
        axis.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "carriage_height.png", dpi=110)
    plt.close(fig)
    written.append("carriage_height.png")

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    plan = streams.plans[-1][1] if streams.plans else None
    for jump in jumps:
        mask = (streams.wrench_t >= jump.push_start_s - 0.02) & (
            streams.wrench_t <= jump.takeoff_s + 0.02)
        left.plot(streams.wrench_t[mask] - jump.push_start_s, streams.force[mask, 2], lw=1,
                  label=f"jump {jump.index} measured")
    if plan is not None:
        left.plot(plan.time_s, plan.force_z_n, "k--", lw=1.2, label="plan")
    left.set_xlabel("time from push-off start (s)")
    left.set_ylabel("F_z (N)")
    left.set_title("Ground force: plan vs measurement")
    left.grid(alpha=0.3)
    if left.get_legend_handles_labels()[0]:
        left.legend(fontsize=8)
    keys = ["h_max_m", "v_to_m_s", "stance_time_s", "peak_force_n", "impulse_n_s"]
    if jumps and jumps[-1].plan is not None:
        table = jumps[-1].comparison()
        ratios = [table[k]["measured"] / table[k]["planned"] if table[k]["planned"] else 0.0
                  for k in keys]
        right.bar(keys, ratios, color="tab:blue")
        right.axhline(1.0, color="k", lw=0.8)
        right.set_ylabel("measured / planned")
        right.tick_params(axis="x", rotation=30, labelsize=8)
    else:
        right.text(0.5, 0.5, "no plan or no complete jump in the bag", ha="center",
                   va="center", transform=right.transAxes)
    right.set_title("Last jump against its plan")
    fig.tight_layout()
    fig.savefig(out / "plan_vs_measured.png", dpi=110)
    plt.close(fig)
    written.append("plan_vs_measured.png")
    return written


def _clean(value: Any) -> Any:
    """JSON-safe copy (NaN/Inf become null)."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.generic):
        return _clean(value.item())
    return value


MIN_HOPS_FOR_MAP = 4
"""A bag with this many flights or more is a hopping run: its return map is fitted."""


def return_map(jumps: list[JumpMetrics], kick_every: int = 0) -> dict[str, Any] | None:
    """Per-hop apexes and the fitted apex-to-apex map (qddleg_core.hopping) of the flights,
    None for fewer than :data:`MIN_HOPS_FOR_MAP`."""
    from qddleg_core.errors import ConfigError
    from qddleg_core.hopping import fit_return_map, kicked_pairs

    if len(jumps) < MIN_HOPS_FOR_MAP:
        return None
    apexes = np.array([jump.apex_m for jump in jumps])
    result: dict[str, Any] = {"apexes_m": apexes.tolist(), "kick_every": kick_every}
    try:
        result["fit"] = fit_return_map(
            apexes, exclude=kicked_pairs(len(apexes), kick_every)
        ).as_dict()
    except ConfigError as error:
        result["fit"] = {"error": str(error)}
    return result


def report(bag: Path, out: Path, config: ContactConfig | None = None,
           namespace: str | None = None, kick_every: int = 0) -> dict[str, Any]:
    """Write the figures and ``summary.json`` of ``bag`` into ``out``; returns the summary.

    ``namespace``: the stack whose topics to read (default: the bag's only one)."""
    config = config or ContactConfig()
    out.mkdir(parents=True, exist_ok=True)
    streams = read_streams(bag, namespace)
    jumps = jump_metrics(streams, config)
    figures = _figures(streams, jumps, config, out)
    hopping = return_map(jumps, kick_every)
    if hopping is not None and "slope" in hopping["fit"]:
        from qddleg_core.hopping import fit_return_map, kicked_pairs
        from qddleg_ros.tools.hop import write_figure

        apexes = np.array(hopping["apexes_m"])
        fit = fit_return_map(apexes, exclude=kicked_pairs(len(apexes), kick_every))
        write_figure(out / "return_map.png", apexes, float(fit.fixed_point_m), fit, None,
                     f"{len(apexes)} hops from {bag.name}",
                     kicked_pairs(len(apexes), kick_every))
        figures.append("return_map.png")
    plan = streams.plans[-1][1] if streams.plans else None
    summary: dict[str, Any] = {
        "bag": str(bag),
        "namespace": streams.namespace,
        "start_time_ns": streams.start_ns,
        "duration_s": streams.duration_ns * 1e-9,
        "message_counts": streams.counts,
        "topic_types": streams.types,
        "samples": {"wrench": len(streams.wrench_t), "joint_states": len(streams.state_t)},
        "rejected_messages": streams.rejected,
        "contact_detector": {
            "contact_on_n": config.contact_on_n,
            "contact_off_n": config.contact_off_n,
            "push_on_n": config.push_on_n,
            "min_flight_s": config.min_flight_s,
        },
        "plan": plan_description(plan) if plan is not None else None,
        "plan_note": (streams.plan_notes[-1] or None) if streams.plans else None,
        "jumps": [jump.as_dict() for jump in jumps],
        "return_map": hopping,
        "figures": figures,
    }
    summary = _clean(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _limits_text(limits: dict[str, Any]) -> str:
    """One line on a plan's limits (``plan_description(...)["limits"]``)."""
    joints = limits.get("joints") or {}
    if not joints:
        return "limits unknown"
    parts = []
    for name, joint in joints.items():
        text = (f"{name} peak {joint['peak_torque_nm']:.4g} N m, "
                f"{joint['speed_limit_rad_s']:.4g} rad/s")
        if joint.get("stall_torque_nm") is not None:
            text += (f", line {joint['stall_torque_nm']:.4g} N m / "
                     f"{joint['no_load_speed_rad_s']:.4g} rad/s")
        if joint.get("gear_ratio") is not None:
            text += f", GR {joint['gear_ratio']:.4g}"
        parts.append(text)
    return "limits: " + "; ".join(parts)


def recovery_summary(result: RecoveryResult) -> str:
    """One line on what :func:`recover_bag` did."""
    if result.recovered_files:
        text = (f"recovered {result.messages_recovered} messages from "
                f"{', '.join(result.recovered_files)}")
        if result.truncated:
            text += " (data after the last complete chunk or page was lost)"
    else:
        text = "no damaged file"
    if result.dropped_files:
        text += f"; listed but missing, dropped: {', '.join(result.dropped_files)}"
    where = "metadata.yaml" if result.bag_dir.is_dir() else result.bag_dir.name
    return f"{text}; {where}: {result.message_count} messages in {len(result.files)} file(s)"


def main(argv: Sequence[str] | None = None) -> int:
    """``qddleg report BAG [--out DIR] [--recover]``; argv[0] is the program name."""
    argv = list(sys.argv if argv is None else argv)
    parser = argparse.ArgumentParser(prog=argv[0] if argv else "qddleg-report",
                                     description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("bag", type=Path, help="rosbag2 folder (or a single .mcap/.db3 file)")
    parser.add_argument("--out", type=Path, help="folder for the figures and summary.json")
    parser.add_argument("--recover", action="store_true",
                        help="salvage an interrupted recording (kill -9) or a bag with cut "
                        "files before reporting (every complete chunk of every file; "
                        "metadata.yaml rewritten to match)")
    parser.add_argument("--no-auto-recover", action="store_true",
                        help="do not recover automatically when the bag looks unfinished")
    parser.add_argument("--contact-on", type=float, default=ContactConfig.contact_on_n)
    parser.add_argument("--contact-off", type=float, default=ContactConfig.contact_off_n)
    parser.add_argument("--push-on", type=float, default=ContactConfig.push_on_n)
    parser.add_argument("--kick-every", type=int, default=0, metavar="HOPS",
                        help="hopping bag: the controller's hop_kick_every (those pairs are "
                        "left out of the return map's fit)")
    parser.add_argument("--namespace", default=None,
                        help="the stack whose topics to report (e.g. leg1; default: the bag's "
                             "only stack, /leg1/joint_states or /joint_states)")
    args = parser.parse_args(argv[1:])
    if not args.bag.exists():
        print(f"qddleg report: {args.bag} does not exist", file=sys.stderr)
        return 2
    if args.recover or (needs_recovery(args.bag) and not args.no_auto_recover):
        try:
            result = recover_bag(args.bag)
        except RecordingError as error:
            print(f"qddleg report: cannot recover {args.bag}: {error}", file=sys.stderr)
            return 1
        print(recovery_summary(result))
    if args.out is None:
        if not args.recover:
            parser.error("--out is required unless --recover is given alone")
        return 0
    try:
        config = ContactConfig(args.contact_on, args.contact_off, args.push_on)
        summary = report(args.bag, args.out, config, args.namespace,
                         kick_every=max(0, args.kick_every))
    except Exception as error:  # noqa: BLE001 - a CLI reports, it does not trace back
        hint = (f" ({args.bag} looks unfinished or damaged: try --recover)"
                if needs_recovery(args.bag) else "")
        print(f"qddleg report: {type(error).__name__}: {error}{hint}", file=sys.stderr)
        return 1
    print(f"{len(summary['jumps'])} jump(s); figures and summary.json in {args.out}")
    plan = summary["plan"]
    if plan is not None:
        print(f"plan: model {plan['model'] or 'unknown'}, predicted apex "
              f"{plan['predicted_apex_m']:.4f} m (take-off apex {plan['take_off_apex_m']:.4f} m), "
              f"{_limits_text(plan['limits'])}")
        if summary["plan_note"]:
            print(f"  {summary['plan_note']}")
    for jump in summary["jumps"]:
        print(f"  jump {jump['index']}: stance {jump['stance_time_s']:.4f} s, flight "
              f"{jump['flight_time_s']:.4f} s, peak {jump['peak_force_n']:.2f} N, impulse "
              f"{jump['impulse_n_s']:.4f} N s, apex {jump['apex_measured_m']:.4f} m measured "
              f"({jump['apex_from_flight_m']:.4f} m from the flight time)")
    hopping = summary.get("return_map")
    if hopping:
        apexes = ", ".join(f"{a:.4f}" for a in hopping["apexes_m"])
        print(f"hopping: {len(hopping['apexes_m'])} apexes (m): {apexes}")
        fit = hopping["fit"]
        if "slope" in fit:
            print(f"  return map x_n+1 = x* + lambda (x_n - x*): fixed point "
                  f"{fit['fixed_point_m']:.4f} m [{fit['fixed_point_interval_m'][0]:.4f}, "
                  f"{fit['fixed_point_interval_m'][1]:.4f}], eigenvalue {fit['slope']:.3f} "
                  f"[{fit['slope_interval'][0]:.3f}, {fit['slope_interval'][1]:.3f}] (95 %, "
                  f"{fit['pairs']} pairs): {fit['verdict']}")
        else:
            print(f"  return map: {fit['error']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
