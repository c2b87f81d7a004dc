"""The realtime jump does not depend on the controller's timing: the controller process is
paused (SIGSTOP/SIGCONT) for 50-250 ms over the push-off's start, and the apex stays that of
the undelayed jump of the same run (the push-off runs in the bridge's loop).

The pause starts when this process sees the joint state of ``LEAD_S`` before the planned
push-off start (the monitor lags the bridge by its DDS delivery, about a millisecond, tens under
load) and lasts that much longer, so it covers the push-off's start for any lag below
``LEAD_S``. That the controller really was stopped is read from /proc, not inferred from the
bridge's gap statistics: the bridge's executor may deliver the messages sent just before the
pause late, which shortens the gap it measures (152 ms measured for a 280 ms pause in CI)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest
from stack import Stack, wait_gone

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LEAD_S = 0.03


def _state(pid: int) -> str:
    return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]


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
            stack.wait_for_stamp(push - LEAD_S)
            controller = stack.pid("controller")
            os.kill(controller, signal.SIGSTOP)
            time.sleep(LEAD_S + pause_s)
            stopped = _state(controller)
            os.kill(controller, signal.SIGCONT)
            assert stopped == "T", stopped  # it really was paused
            stack.wait_phase(("stand", "damping"))
            assert stack.mon.last_controller()["phase"] == "stand", stack.log()
            apex = stack.apex_after(push)
            assert apex == pytest.approx(undelayed, rel=0.02), (pause_s, apex, undelayed)
        # Standing, a stall longer than the controller's state timeout (0.25 s) is its own,
        # not a lost bridge: it keeps the stand (before, the states it missed were repaired
        # first by its reliable reader, no new one came for another 0.25 s, and it latched
        # damping).
        for pause_s in (0.3, 0.5):
            wait_for_stand(stack.mon, stack.processes, 60.0)
            controller = stack.pid("controller")
            os.kill(controller, signal.SIGSTOP)
            time.sleep(pause_s)
            os.kill(controller, signal.SIGCONT)
            stand = stack.newest_stamp()
            stack.wait_for_stamp(stand + 1.0)
            status = stack.mon.last_controller()
            assert status["phase"] == "stand" and status["standing"], (pause_s, status)
        pids = list(stack.processes.all_pids)
    assert wait_gone(pids) == []
    assert all(code == 0 for code in stack.codes.values()), stack.codes
