"""The Foxglove layout of the live view, built with ``foxglove.layouts`` (the SDK's own layout
model): ``config/foxglove_layout.json`` is this module's output.

Panels: a 3D view from the side (the leg's URDF from ``/robot_description`` posed by ``/tf``,
the ground grid in frame ``ground``, the ground-force arrow of ``/qddleg/viz/ground_force``);
plots of the vertical ground force, the hip and knee torques and the hip height, each beside
the plan's (``/qddleg/viz/tracking``); the controller state and the last jump's metrics.

Regenerate after changing it: ``.venv/bin/python -m qddleg_ros.tools.viz_layout`` (a test
checks the shipped file is this output). In Foxglove: Layouts -> Import from file.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from pathlib import Path

from qddleg_msgs_py import names

LAYOUT_PATH = Path(__file__).resolve().parents[2] / "config" / "foxglove_layout.json"


def _root(name: str) -> str:
    """A topic as the view serves it in the root namespace."""
    return name if name.startswith("/") else "/" + name


def layout_json() -> str:
    """The layout as JSON text (indented, stable)."""
    import foxglove.layouts as fl

    tracking = _root(names.VIZ_TRACKING_CHANNEL)

    def series(field: str, label: str, color: str, dashed: bool = False) -> fl.PlotSeries:
        return fl.PlotSeries(value=f"{tracking}.{field}", label=label, color=color,
                             line_style="dashed" if dashed else "solid",
                             timestamp_method="receiveTime")

    def plot(title: str, paths: list[fl.PlotSeries], unit: str) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=paths, show_legend=True, legend_display="floating",
            time_window_mode="sliding", following_view_width=6.0, y_axis_label=unit))

    three_d = fl.ThreeDeePanel(title="Leg on its rail", config=fl.ThreeDeeConfig(
        follow_tf="world",
        fixed_frame="world",
        camera_state=fl.ThreeDeeCameraState(
            perspective=True, distance=2.2, phi=88.0, theta_offset=0.0,
            target_offset=(0.0, 0.0, 0.45), fovy=45.0),
        layers={
            "ground-grid": fl.BaseRendererGridLayerSettings(
                label="ground", frame_id="ground", size=2.0, divisions=20,
                color="#9e9e9e80"),
            "leg-urdf": fl.BaseRendererUrdfLayerSettings(
                label="leg (robot_description)", source_type="topic",
                topic=_root(names.ROBOT_DESCRIPTION_TOPIC), control_mode="transforms",
                display_mode="visual"),
        },
        topics={
            _root(names.VIZ_GROUND_FORCE_CHANNEL): fl.BaseRendererSceneUpdateTopicSettings(
                visible=True),
        },
        scene=fl.BaseRendererSceneSettings(
            transforms=fl.BaseRendererTransforms(show_label=False, axis_size=0.05)),
    ))
    force = plot("Vertical ground force vs plan", [
        series("force_z_n", "F_z measured", "#d62728"),
        series("plan_force_z_n", "F_z plan", "#000000", dashed=True),
    ], "N")
    torques = plot("Joint torques vs plan", [
        series("hip_torque_nm", "hip", "#1f77b4"),
        series("plan_hip_torque_nm", "hip plan", "#1f77b4", dashed=True),
        series("knee_torque_nm", "knee", "#ff7f0e"),
        series("plan_knee_torque_nm", "knee plan", "#ff7f0e", dashed=True),
    ], "N m")
    height = plot("Hip height vs plan", [
        series("height_m", "height", "#2ca02c"),
        series("plan_height_m", "height plan", "#000000", dashed=True),
    ], "m")
    def raw(title: str, path: str) -> fl.SplitItem:
        return fl.SplitItem(content=fl.RawMessagesPanel(
            title=title, config=fl.RawMessagesConfig(topic_path=path)))

    status = fl.SplitContainer(direction="row", items=[
        raw("Controller state", f"{_root(names.CONTROLLER_STATE_TOPIC)}.data"),
        raw("Last jump against its plan", f"{_root(names.JUMP_METRICS_TOPIC)}.status[0].values"),
    ])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1.1, content=three_d),
        fl.SplitItem(proportion=1.0, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=force),
            fl.SplitItem(content=torques),
            fl.SplitItem(content=height),
            fl.SplitItem(proportion=0.6, content=status),
        ])),
    ]))
    return json.dumps(json.loads(layout.to_json()), indent=2, sort_keys=True) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Write :data:`LAYOUT_PATH` (or the path given)."""
    args = list(sys.argv[1:] if argv is None else argv[1:])
    path = Path(args[0]) if args and args[0] not in ("-h", "--help") else LAYOUT_PATH
    if args and args[0] in ("-h", "--help"):
        print(f"usage: python -m qddleg_ros.tools.viz_layout [PATH]  (default {LAYOUT_PATH})")
        return 0
    path.write_text(layout_json())
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))
