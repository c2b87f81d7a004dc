"""qddleg report on a hopping bag: per-hop apexes and the fitted return map.

Reference: a bag written here from ballistic flights whose apexes follow a known linear map
(slope 0.5, fixed point 0.3 m), recorded on the topics the force logger records.
"""

from __future__ import annotations

import json

import numpy as np
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState
from test_hopping import ballistic_streams, linear_hops
from test_recording import serialize

from qddleg_core.recording import BagRecorder, TopicSpec
from qddleg_msgs_py.conversions import time_to_msg
from qddleg_ros.tools import report

T0_NS = 1_700_000_000_000_000_000


def write_hopping_bag(tmp_path, apexes):
    t, force, z, v = ballistic_streams(list(apexes))
    recorder = BagRecorder(tmp_path / "bags", storage="mcap")
    recorder.add_topic(TopicSpec("/qddleg/wrench", "geometry_msgs/msg/WrenchStamped"))
    recorder.add_topic(TopicSpec("/joint_states", "sensor_msgs/msg/JointState"))
    bag = recorder.start()
    for k, ti in enumerate(t):
        stamp = time_to_msg(100.0 + float(ti))
        wrench = WrenchStamped()
        wrench.header.stamp = stamp
        wrench.header.frame_id = "ground"
        wrench.wrench.force.z = float(force[k])
        state = JointState(name=["rail", "hip", "knee"], position=[float(z[k]), -0.8, 1.6],
                           velocity=[float(v[k]), 0.0, 0.0], effort=[0.0, 0.0, 0.0])
        state.header.stamp = stamp
        ns = T0_NS + int(ti * 1e9) + 1
        recorder.write("/qddleg/wrench", ns, serialize(wrench, "geometry_msgs/msg/WrenchStamped"))
        recorder.write("/joint_states", ns, serialize(state, "sensor_msgs/msg/JointState"))
    recorder.stop()
    return bag


def test_report_prints_the_hops_and_the_fitted_map(tmp_path, capsys):
    apexes = linear_hops(0.5, 0.3, 0.24, 8, noise_m=0.0)
    bag = write_hopping_bag(tmp_path, apexes)
    out = tmp_path / "report"
    assert report.main(["qddleg-report", str(bag), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "hopping: 8 apexes" in printed
    assert "eigenvalue 0.500" in printed and "fixed point 0.3000 m" in printed
    summary = json.loads((out / "summary.json").read_text())
    np.testing.assert_allclose(summary["return_map"]["apexes_m"], apexes, atol=2e-6)
    assert abs(summary["return_map"]["fit"]["slope"] - 0.5) < 1e-3
    assert (out / "return_map.png").exists()
