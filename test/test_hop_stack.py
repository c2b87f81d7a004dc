"""Hopping through the whole stack (lockstep): /qddleg/hop, /qddleg/stop mid-hop, hop again.

References: the controller's own phases on /qddleg/controller_state, the last drive command
it sent on /qddleg/joint_trajectory (damping: kp 0, kd the damping gain, no feed-forward), the
leg at rest afterwards, every node still running, and the hop count it was asked for.
"""

from __future__ import annotations

import numpy as np
import pytest
from stack import Stack
from trajectory_msgs.msg import JointTrajectory

from qddleg_msgs_py import names, qos
from qddleg_msgs_py.conversions import setpoint_trajectory_from_msg
from qddleg_ros.tools.jump import wait_for_stand

THRUST_N = 24.17  # the shot stand's thrust for 0.3 m (qddleg hop calibrates it)


@pytest.mark.slow
def test_stop_mid_hop_damps_then_hopping_completes(tmp_path):
    controller = {"hop_count": 3, "hop_thrust_n": THRUST_N}
    with Stack(tmp_path, "lockstep", controller=controller) as stack:
        sent = []

        def keep(msg):
            try:
                sent.append(setpoint_trajectory_from_msg(msg))
            except ValueError:
                pass

        stack.mon.node.create_subscription(
            JointTrajectory, names.JOINT_TRAJECTORY_TOPIC, keep, qos.RECORDER_QOS
        )
        wait_for_stand(stack.mon, stack.processes, 60.0)
        reply = stack.call(names.HOP_SERVICE)
        assert reply.success, reply.message
        stack.wait_phase(("hop_flight",), 30.0)
        again = stack.call(names.HOP_SERVICE)
        assert not again.success and "running" in again.message
        assert stack.call(names.STOP_SERVICE).success
        state = stack.wait_phase(("damping",), 30.0)
        assert state["reason"] == "stop requested"
        damping = sent[-1]
        np.testing.assert_array_equal(damping.kp_nm_per_rad[-1], [0.0, 0.0])
        np.testing.assert_array_equal(damping.kd_nm_s_per_rad[-1], [0.05, 0.05])
        np.testing.assert_array_equal(damping.feedforward_nm[-1], [0.0, 0.0])
        stamp = stack.newest_stamp()
        stack.wait_for_stamp(stamp + 2.0, 60.0)
        with stack.mon.lock:
            velocity = np.array(stack.mon.states[-1][2])
        assert np.max(np.abs(velocity)) < 0.05  # damped to rest on the ground
        assert not stack.processes.exited()
        assert not stack.call(names.HOP_SERVICE).success  # latched until enabled
        wait_for_stand(stack.mon, stack.processes, 60.0)  # enables and stands again
        assert stack.call(names.HOP_SERVICE).success
        state = stack.wait_phase(("stand", "damping"), 60.0)
        stack.mon.wait(lambda: stack.mon.last_controller().get("phase") == "stand"
                       and stack.mon.last_controller().get("hops") == 3, 60.0,
                       "three hops and the stand", stack.processes)
        final = stack.mon.last_controller()
        assert abs(final["hop_apex_last"] - 0.3) < 0.05 * 0.3
        assert not stack.processes.exited()
