"""CAN bus errors are counted as bus errors, not as malformed or unknown frames."""

from __future__ import annotations

import time

import can

from qddleg_core.devices import can_driver as cd
from qddleg_core.devices import mit_protocol as mit


class FailingBus(can.BusABC):
    """A bus whose receive fails once, then delivers an error frame, then nothing."""

    def __init__(self) -> None:
        super().__init__(channel="failing")
        self.calls = 0

    def _recv_internal(self, timeout):
        self.calls += 1
        if self.calls == 1:
            raise can.CanOperationError("controller in bus-off")
        if self.calls == 2:
            return can.Message(is_error_frame=True, arbitration_id=0x20000080), False
        return None, False

    def send(self, msg, timeout=None) -> None:
        pass


def test_error_frames_and_receive_errors_are_bus_errors() -> None:
    ranges = mit.load_mit_presets()["AK80-9"]
    joints = [cd.JointMotorConfig("hip", 1, ranges, 1.0, 0.0, 1.0)]
    bus = FailingBus()
    host = cd.MotorBus(bus, joints, reply_timeout_s=10.0)
    try:
        host.poll()  # the receive error ends this poll
        host.poll()  # the error frame
        assert host.bus_errors == 2
        assert host.malformed_frames == 0 and host.unknown_frames == 0
        health = host.health("motors")
        assert dict(health.values)["bus_errors"] == "2"
        host.enable()
        time.sleep(0.001)
        assert "2 bus errors" in host.health("motors").message
    finally:
        bus.shutdown()
