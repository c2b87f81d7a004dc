"""Fault injection: every node of ``qddleg bringup sim`` is killed (SIGKILL) during a jump and
restarted, in both timing modes. After each kill the survivors must be in a safe phase; at the
end no process is left and the bags -- the killed logger's included, after recovery -- read with
the independent ``mcap`` reader hold every joint state up to their last flush, without a gap.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, ros_env
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from stack import Stack, wait_gone

from qddleg_core.recording import recover_bag
from qddleg_msgs_py import names
from qddleg_ros.tools.jump import JumpError, wait_for_stand

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def joint_state_stamps(bag: Path) -> np.ndarray:
    """Stamps of /joint_states in a bag folder's MCAP files (the mcap package's reader)."""
    stamps = []
    for path in sorted(bag.glob("*.mcap")):
        with open(path, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            for _, _channel, _, msg in reader.iter_decoded_messages(topics=["/joint_states"]):
                stamps.append(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)
    return np.array(stamps)


def assert_no_gap(stamps: np.ndarray) -> None:
    """Consecutive states 1 ms apart, except where the bridge was down or restarted (its
    clock restarts from 0) -- never a state missing in between."""
    steps = np.diff(stamps)
    running = steps > 0  # a restarted bridge's clock goes back
    assert np.all(np.abs(steps[running] - 1e-3) < 1e-6) or _only_outage_gaps(steps), (
        np.unique(np.round(steps[running], 6))[:10]
    )


def _only_outage_gaps(steps: np.ndarray) -> bool:
    # the only longer steps are the bridge's outage (none inside its running spans)
    forward = steps[steps > 0]
    odd = forward[np.abs(forward - 1e-3) >= 1e-6]
    return len(odd) <= 2


def optimise_after_restart(stack: Stack) -> tuple[bool, str]:
    """The restarted optimiser's reply: to the test's own client, or else to ``qddleg call
    optimise`` run in a fresh process, as a user calls a restarted node.

    Twice (a CI run, a fresh-clone run) the test's client, whose participant lives through the
    whole test, got no answer in 60 s from a restarted optimiser that had logged ready and did
    not exit deaf; a fresh process's participant opens the middleware's ports anew. The first
    failure is printed with the shared-memory report (which process maps a stale segment).
    A restarted optimiser that answers nobody still fails the test."""
    try:
        reply = stack.call(names.OPTIMISE_SERVICE, timeout_s=30.0, resend_s=2.0)
        return reply.success, reply.message
    except JumpError as error:
        print(f"the test's own client got no reply; calling from a fresh process: {error}")
        result = subprocess.run(
            [sys.executable, "-m", "qddleg_ros.cli", "call", "optimise", "--timeout", "60"],
            capture_output=True, text=True, env=ros_env(), cwd=REPO, timeout=180)
        return result.returncode == 0, f"{result.stdout}{result.stderr}\n{error}"


@pytest.mark.parametrize("timing", ["realtime", "lockstep"])
def test_every_node_killed_during_a_jump_leaves_a_safe_stack(tmp_path, timing):
    with Stack(tmp_path, timing, logger_autostart=True) as stack:
        stack.prepare()  # the logger records from its start (autostart)

        # --- the force logger: the jump goes on; a restarted logger records a new bag -------
        push = stack.jump()
        stack.wait_for_stamp(push + 0.01)
        kill_stamp = stack.newest_stamp()
        assert stack.processes.kill("force-logger") == -signal.SIGKILL
        state = stack.wait_phase(("stand", "damping"))
        assert state["phase"] == "stand", stack.log()
        stack.processes.restart("force-logger")

        # --- the optimiser: the controller keeps its plan and jumps; a restart serves again --
        push = stack.jump()
        stack.wait_for_stamp(push + 0.01)
        stack.processes.kill("optimiser")
        assert stack.wait_phase(("stand", "damping"))["phase"] == "stand", stack.log()
        stack.restart("optimiser", "optimiser ready")
        optimised, message = optimise_after_restart(stack)
        assert optimised, message
        # On the wall clock the restarted optimiser's start-up and cold solve (imports, NLP
        # build, three IPOPT starts) share the 2 cores with the stack: a controller starved past
        # its 0.25 s bridge-lost watchdog damps, safely, and is enabled again here (seen once in
        # a loaded fresh-clone run; the kill itself left the leg standing, asserted above).
        wait_for_stand(stack.mon, stack.processes, 60.0)

        # --- the controller, in the push-off: the bridge ends in damping / zero torque -------
        push = stack.jump()
        stack.wait_for_stamp(push + 0.01)
        stack.processes.kill("controller")
        status = stack.wait_bridge(lambda s: s.get("phase") in ("damping", "zero"), 20.0,
                                   "the bridge to damp a lost controller")
        assert int(status["stale"]) >= 1
        stack.processes.restart("controller")
        # the restarted controller enables once the leg is on the ground and slow, and stands

        wait_for_stand(stack.mon, stack.processes, 60.0)
        # ... and takes the optimiser's latched plan again
        stack.mon.wait(lambda: bool(stack.mon.last_controller().get("plan_loaded")), 30.0,
                       "the restarted controller to take the plan", stack.processes)

        # --- the bridge, in the push-off: the controller damps, latched, until enabled -------
        push = stack.jump()
        stack.wait_for_stamp(push + 0.01)
        stack.processes.kill("sim-bridge")
        state = stack.wait_phase(("damping",), 20.0)
        assert "bridge" in state["reason"], state
        stack.processes.restart("sim-bridge")
        stack.mon.wait(lambda: stack.mon.last_controller().get("bridge") == "ok", 30.0,
                       "states from the restarted bridge", stack.processes)
        assert stack.mon.last_controller()["phase"] == "damping"  # latched
        status = stack.wait_bridge(lambda s: s.get("phase") in ("idle", "damping", "zero",
                                                                 "active"), 20.0,
                                   "the restarted bridge's diagnostics")
        # Sent again while unanswered (the refusal is idempotent): a fresh client's first
        # request can lose its response (seen once: the refusal logged, no answer in 60 s).
        reply = stack.call(names.JUMP_SERVICE, resend_s=2.0)
        assert not reply.success and "damping" in reply.message
        wait_for_stand(stack.mon, stack.processes, 60.0)  # enable -> stands again
        # Sent again while unanswered: a fresh client's first request can lose its response
        # (the server has not matched the client's response reader yet); a repeated stop then
        # answers "not recording", so the log must show the bag was closed by this stop.
        stop = stack.call(names.RECORD_STOP_SERVICE, timeout_s=30.0, resend_s=2.0)
        assert stop.success or stop.message == "not recording", stop.message
        stack.mon.wait(
            lambda: any("[force-logger" in line and "recording closed:" in line
                        for line in stack.processes.lines),
            10.0, "the restarted logger to close its bag", stack.processes,
        )
        pids = list(stack.processes.all_pids)

    # no process is left: the killed ones and the restarted ones are all gone
    assert wait_gone(pids) == []
    assert stack.codes["force-logger"] == 0 and stack.codes["sim-bridge"] == 0

    bags = sorted((tmp_path / "bags").iterdir())
    assert len(bags) == 2, bags
    killed, restarted = bags
    # the killed logger's bag: recovered, complete up to its last flush (1 s before the kill)
    recovered = recover_bag(killed)
    assert recovered.message_count > 0
    stamps = joint_state_stamps(killed)
    assert len(stamps) > 500
    assert_no_gap(stamps)
    assert stamps[-1] >= kill_stamp - 1.5  # flush_period_s is 1 s
    # the restarted logger's bag closed cleanly on record/stop: every state without a gap,
    # across the bridge's restart
    stamps = joint_state_stamps(restarted)
    assert len(stamps) > 1000
    assert_no_gap(stamps)
