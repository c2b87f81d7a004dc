"""``python -m qddleg_ros.tools.viz_figure BAG --out FILE.png``: the live view's panels drawn
from a recorded jump (Foxglove's app is not reachable offline, so the README shows this).

Draws what ``config/foxglove_layout.json`` shows during a jump, from a rosbag2 bag of the force
logger (``/joint_states``, ``/qddleg/wrench``, ``/qddleg/jump_plan`` + info,
``/qddleg/controller_state``) with the live view's own code: the leg in the side view of the 3D
panel at a few instants (links posed by
:func:`qddleg_core.robot_description.frame_transforms`, the ground-force arrow of
:func:`qddleg_core.live_view.ground_force_arrow` at the node's ``force_arrow_m_per_n``), and
the three plot panels (vertical force, joint torques, hip height, each beside the plan's at the
same time from the controller's push-off start: :class:`qddleg_core.live_view.PlanTracking`).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qddleg_core.leg import load_leg_description, resolve_leg_path
from qddleg_core.live_view import PlanTracking, RateLimiter, ground_force_arrow
from qddleg_core.records import LegState
from qddleg_core.robot_description import (
    RAIL_VISUAL_HEIGHT_M,
    foot_contact_point_m,
    frame_transforms,
)
from qddleg_msgs_py import names


def _push_starts(bag: Path) -> list[float]:
    """The controller's push-off starts (bridge clock) recorded in ``/qddleg/controller_state``."""
    from rosbags.highlevel import AnyReader

    topic = "/" + names.CONTROLLER_STATE_TOPIC.lstrip("/")
    starts: list[float] = []
    with AnyReader([bag]) as reader:
        wanted = [c for c in reader.connections if c.topic == topic]
        for connection, _, raw in reader.messages(connections=wanted):
            try:
                push = json.loads(reader.deserialize(raw, connection.msgtype).data).get(
                    "push_start")
            except (ValueError, AttributeError):
                continue
            if isinstance(push, (int, float)) and (not starts or push != starts[-1]):
                starts.append(float(push))
    return starts


def _rotate_x(rotation: tuple[float, float, float, float], length: float) -> np.ndarray:
    """``(length, 0, 0)`` rotated by the quaternion (x, z components: the side view)."""
    x, y, z, w = rotation
    # first column of the rotation matrix
    return length * np.array([1 - 2 * (y * y + z * z), 2 * (x * z - w * y)])


def _multiply(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """The quaternion product ``a b`` (x, y, z, w)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def draw(bag: Path, out: Path, leg_name: str = "leg_knee_extensor.yaml",
         arrow_m_per_n: float = 0.005, stream_rate_hz: float = 250.0) -> dict[str, float]:
    """Write the figure; returns what it shows (push start, apex, peak force)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from qddleg_ros.tools.report import read_streams

    leg = load_leg_description(resolve_leg_path(leg_name))
    streams = read_streams(bag)
    if not streams.plans or streams.state_t.size == 0 or streams.wrench_t.size == 0:
        raise ValueError(f"{bag}: needs joint states, wrenches and a plan")
    starts = _push_starts(bag)
    if not starts:
        raise ValueError(f"{bag}: no push-off start in /qddleg/controller_state")
    push = starts[-1]
    plan = streams.plans[-1][1]
    index = [streams.state_names.index(j) for j in ("rail", "hip", "knee")]
    position = streams.position[:, index]
    effort = streams.effort[:, index]
    force_z = np.interp(streams.state_t, streams.wrench_t, streams.force[:, 2])
    tracking = PlanTracking()
    tracking.set_plan(plan)
    tracking.set_push_start(push)
    window = (streams.state_t >= push - 0.3) & (streams.state_t <= push + 1.2)
    limiter = RateLimiter(stream_rate_hz)  # what the node sends of the 1 kHz stream
    samples = [tracking.sample(LegState(t, position[k], np.zeros(3), effort[k]), force_z[k])
               for k, t in zip(np.flatnonzero(window), streams.state_t[window])
               if limiter.due(float(t))]
    t_rel = np.array([s["stamp_s"] for s in samples]) - push

    fig = plt.figure(figsize=(13, 7.5))
    grid = fig.add_gridspec(3, 2, width_ratios=[1.15, 1.0])
    scene = fig.add_subplot(grid[:, 0])
    apex_k = int(np.argmax(position[window][:, 0]))
    instants = [push - 0.05, push + 0.5 * plan.stance_time_s, push + plan.stance_time_s,
                float(streams.state_t[window][apex_k])]
    labels = ["crouched", "mid push-off", "take-off", "apex"]
    spacing = 0.45
    for n, (instant, label) in enumerate(zip(instants, labels)):
        k = int(np.searchsorted(streams.state_t, instant))
        k = min(k, streams.state_t.size - 1)
        rail, q_hip, q_knee = (float(v) for v in position[k])
        offset = n * spacing
        frames = {t.child: t for t in frame_transforms(leg, rail, q_hip, q_knee, rotors=False)}
        hip = np.array([offset, frames["carriage"].translation_m[2]])
        thigh_rotation = frames["thigh"].rotation_xyzw
        knee = hip + _rotate_x(thigh_rotation, frames["shank"].translation_m[0])
        shank_rotation = _multiply(thigh_rotation, frames["shank"].rotation_xyzw)
        foot = knee + _rotate_x(shank_rotation, leg.shank.length_m)
        points = [hip, knee, foot]
        xs, zs = zip(*points)
        scene.plot([offset + 0.06] * 2, [-leg.foot_radius_m,
                                         RAIL_VISUAL_HEIGHT_M - leg.foot_radius_m],
                   color="0.75", lw=4, zorder=1)
        scene.add_patch(plt.Rectangle((offset - 0.04, rail - 0.03), 0.08, 0.06,
                                      color="#3459b3", zorder=3))
        scene.plot(xs, zs, "-", color="#f29a1a", lw=5, solid_capstyle="round", zorder=4)
        scene.add_patch(plt.Circle(tuple(foot), leg.foot_radius_m, color="0.15", zorder=5))
        w = int(np.searchsorted(streams.wrench_t, streams.state_t[k]))
        w = min(w, streams.wrench_t.size - 1)
        arrow = ground_force_arrow(streams.force[w], foot_contact_point_m(
            leg, q_hip, q_knee)[0], arrow_m_per_n)
        if arrow is not None:
            direction = _rotate_x(arrow.rotation_xyzw, arrow.length_m)
            scene.annotate("", xy=(offset + arrow.origin_m[0] + direction[0],
                                   -leg.foot_radius_m + direction[1]),
                           xytext=(offset + arrow.origin_m[0], -leg.foot_radius_m),
                           arrowprops={"arrowstyle": "-|>", "color": "#d62728", "lw": 2.5},
                           zorder=6)
            scene.text(offset, -0.09, f"{arrow.force_n:.0f} N", ha="center",
                       color="#d62728", fontsize=9)
        scene.text(offset, 1.0, f"{label}\nt = {streams.state_t[k] - push:+.3f} s",
                   ha="center", fontsize=9)
    scene.axhline(-leg.foot_radius_m, color="0.4", lw=1)
    scene.set_xlim(-0.25, (len(instants) - 1) * spacing + 0.25)
    scene.set_ylim(-0.12, 1.1)
    scene.set_aspect("equal")
    scene.set_xlabel("x (m)  [each instant drawn 0.45 m further right]")
    scene.set_ylabel("z (m)")
    scene.set_title("3D panel, side view: URDF posed by /tf, ground-force arrow")

    def column(key: str) -> np.ndarray:
        return np.array([s.get(key, np.nan) for s in samples])

    push_off_window = (-0.03, plan.stance_time_s + 0.05)
    panels = [
        ("Vertical ground force vs plan", "N",
         [("force_z_n", "F_z measured", "#d62728", "-"),
          ("plan_force_z_n", "F_z plan", "k", "--")]),
        ("Joint torques vs plan", "N m",
         [("hip_torque_nm", "hip", "#1f77b4", "-"),
          ("plan_hip_torque_nm", "hip plan", "#1f77b4", "--"),
          ("knee_torque_nm", "knee", "#ff7f0e", "-"),
          ("plan_knee_torque_nm", "knee plan", "#ff7f0e", "--")]),
        ("Hip height vs plan", "m",
         [("height_m", "height", "#2ca02c", "-"),
          ("plan_height_m", "height plan", "k", "--")]),
    ]
    for row, (title, unit, series) in enumerate(panels):
        axis = fig.add_subplot(grid[row, 1])
        zoomed = row < 2  # force and torques: the push-off; the height: the whole jump
        for key, label, color, style in series:
            axis.plot(t_rel, column(key), style, color=color, lw=1.6 if style == "-" else 1.2,
                      label=label, marker="." if zoomed and style == "-" else None,
                      markersize=3)
        axis.axvspan(0.0, plan.stance_time_s, color="0.9", zorder=0)
        if zoomed:
            axis.set_xlim(*push_off_window)
            inside = (t_rel >= push_off_window[0]) & (t_rel <= push_off_window[1])
            shown = np.concatenate([column(key)[inside] for key, *_ in series])
            low, high = np.nanmin(shown), np.nanmax(shown)
            axis.set_ylim(low - 0.1 * (high - low), high + 0.15 * (high - low))
        scope = "the push-off" if zoomed else "the whole jump"
        axis.set_title(f"Plot panel: {title}, {scope} (/qddleg/viz/tracking)", fontsize=10)
        axis.set_ylabel(unit)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=8, loc="upper right")
    axis.set_xlabel("time from the controller's push-off start (s); grey: the plan's stance")
    fig.suptitle("qddleg viz: what the Foxglove layout shows during a jump (recorded jump "
                 f"{bag.name}, the states thinned to the view's {stream_rate_hz:g} Hz)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return {"push_start_s": push, "apex_m": float(position[window][:, 0].max()),
            "peak_force_n": float(np.nanmax(column("force_z_n")))}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m qddleg_ros.tools.viz_figure",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("bag", type=Path, help="rosbag2 folder of a recorded jump")
    parser.add_argument("--out", type=Path, default=Path("docs/figures/live_view.png"))
    parser.add_argument("--leg", default="leg_knee_extensor.yaml")
    parser.add_argument("--arrow-m-per-n", type=float, default=0.005)
    parser.add_argument("--stream-rate-hz", type=float, default=250.0,
                        help="the view's stream_rate_hz (the plots' sample rate)")
    args = parser.parse_args(list(sys.argv if argv is None else argv)[1:])
    try:
        shown = draw(args.bag, args.out, args.leg, args.arrow_m_per_n, args.stream_rate_hz)
    except (ValueError, OSError) as error:
        print(f"viz_figure: {error}", file=sys.stderr)
        return 1
    print(f"wrote {args.out}: " + ", ".join(f"{k} {v:.4g}" for k, v in shown.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
