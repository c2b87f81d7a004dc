"""The realtime jump does not depend on the controller's timing: the controller process is
paused (SIGSTOP/SIGCONT) for 50-250 ms from the push-off's start on, and the apex stays that of
the undelayed jump of the same run (the push-off runs in the bridge's loop)."""

from __future__ import annotations

import os
import signal
import time

import pytest
from stack import Stack, wait_gone

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_a_controller_paused_during_push_off_leaves_the_apex_unchanged(tmp_path):
    with Stack(tmp_path, "realtime", skip=("force-logger",)) as stack:
        stack.prepare()
        push = stack.jump()
        stack.wait_phase(("stand",))
        undelayed = stack.apex_after(push)
        assert undelayed > 0.75, stack.log()
        for pause_s in (0.05, 0.15, 0.25):
            from qddleg_ros.tools.jump import wait_for_stand

            wait_for_stand(stack.mon, stack.processes, 60.0)
            push = stack.jump()
            stack.wait_for_stamp(push - 0.002)
            controller = stack.pid("controller")
            os.kill(controller, signal.SIGSTOP)
            time.sleep(pause_s)
            os.kill(controller, signal.SIGCONT)
            stack.wait_phase(("stand", "damping"))
            assert stack.mon.last_controller()["phase"] == "stand", stack.log()
            apex = stack.apex_after(push)
            assert apex == pytest.approx(undelayed, rel=0.02), (pause_s, apex, undelayed)
            # the bridge saw the pause as a gap in the controller's messages
            gap_ms = float(stack.bridge_status().get("controller_gap_max_ms", "0"))
            assert gap_ms >= 0.8 * pause_s * 1e3
        pids = list(stack.processes.all_pids)
    assert wait_gone(pids) == []
    assert all(code == 0 for code in stack.codes.values()), stack.codes
