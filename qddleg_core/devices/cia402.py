"""CiA 402 drives over CANopen (the ``canopen`` library on python-can) + a simulated drive.

The thesis's stand (section 5.1.3) ran two Elmo Gold Twitter amplifiers, CANopen with the
CiA 402 drive profile. This module is the second drive family of the hardware bridge beside
the MIT protocol of :mod:`.can_driver` (with :mod:`.can_driver` the only modules importing
python-can and canopen).

* :class:`Cia402Bus` -- the host (CANopen master): NMT, PDO mapping written by SDO at start
  (:data:`RPDO_LAYOUT`, :data:`TPDO_LAYOUT`), mode of operation cyclic synchronous torque (10;
  the host's :class:`~qddleg_core.backend.DriveLaw` torque sent as target torque 0x6071, per
  mille of the rated torque 0x6076) or cyclic synchronous position (8; target position 0x607A
  and torque offset 0x60B2, the drive's own position loop), one SYNC per control cycle with the
  interpolation time period 0x60C2 set to the cycle, the CiA 402 state machine walked one
  transition per cycle, heartbeat consumer, EMCY decoding, and the safety latch (below).
  A context manager: it owns the ``canopen.Network`` and releases it on exit.
* :class:`SimulatedCia402Drive` -- a drive written from CiA 301/402: a ``canopen.LocalNode``
  (SDO server, NMT slave, heartbeat producer, EMCY producer) with the standard objects of
  ``config/elmo_gold_cia402.eds``, the state machine (:func:`next_state`), PDOs as mapped by the
  master, and a rotor (``theta_rad``, ``omega_rad_s``, :meth:`~SimulatedCia402Drive.torque_nm`,
  :meth:`~SimulatedCia402Drive.step`: the same seam as :class:`.can_driver.SimulatedMitDrive`;
  with ``rotor=False`` a hardware-in-the-loop plant replaces the rotor).
* :class:`SimulatedCia402Bus` -- serves simulated drives on a (``virtual``) python-can bus
  from canopen's notifier thread; a SYNC integrates every rotor up to the present and makes
  each drive apply its RPDOs and send its TPDOs.

Safety (host): an EMCY (error code not 0x00xx), a drive in FAULT, a missing heartbeat
(``heartbeat_timeout_s``), a drive that left NMT OPERATIONAL, a TPDO older than
``pdo_timeout_s``, or more than ``max_missed_cycles`` consecutive SYNCs whose TPDOs had not all
arrived by the next SYNC (a SYNC overrun) latch a fault: every drive still in operation gets the
damping torque ``-kd qd`` (``fault_damping_kd``, joint side, through the DriveLaw and its
envelope clip) for ``fault_damping_duration_s``, then quick stop (controlword 0x0002) and zero
torque. Only :meth:`Cia402Bus.reset_fault` (the bridge's ``/qddleg/reset``) clears it: it sends
the fault reset edge to drives in FAULT and walks every drive back to operation enabled.
"""

from __future__ import annotations

import collections
import math
import struct
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import canopen
import numpy as np
from canopen.emcy import EmcyError

from qddleg_core.backend import ActuatorSetpoint, DriveLaw, drive_law_nm
from qddleg_core.devices.cia402_units import Cia402JointUnits, interpolation_time_period
from qddleg_core.devices.drive_readings import DriveReadings
from qddleg_core.errors import DeviceError
from qddleg_core.records import HealthStatus

# --- CiA 402 constants ----------------------------------------------------------------------
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION_CODE = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL_VALUE = 0x6064
VELOCITY_ACTUAL_VALUE = 0x606C
TARGET_TORQUE = 0x6071
MAX_TORQUE = 0x6072
MOTOR_RATED_TORQUE = 0x6076
TORQUE_ACTUAL_VALUE = 0x6077
TARGET_POSITION = 0x607A
TORQUE_OFFSET = 0x60B2
INTERPOLATION_TIME_PERIOD = 0x60C2
ERROR_CODE = 0x603F
SUPPORTED_DRIVE_MODES = 0x6502
ERROR_REGISTER = 0x1001
PRODUCER_HEARTBEAT_TIME = 0x1017

MODE_CSP = 8
MODE_CST = 10
MODES = {"cst": MODE_CST, "csp": MODE_CSP}

CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_FAULT_RESET = 0x0080

NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
READY_TO_SWITCH_ON = "READY TO SWITCH ON"
SWITCHED_ON = "SWITCHED ON"
OPERATION_ENABLED = "OPERATION ENABLED"
QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
FAULT = "FAULT"

STATUSWORD_MASKS: dict[str, tuple[int, int]] = {
    NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    SWITCH_ON_DISABLED: (0x4F, 0x40),
    READY_TO_SWITCH_ON: (0x6F, 0x21),
    SWITCHED_ON: (0x6F, 0x23),
    OPERATION_ENABLED: (0x6F, 0x27),
    QUICK_STOP_ACTIVE: (0x6F, 0x07),
    FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    FAULT: (0x4F, 0x08),
}
"""Statusword (0x6041) bit patterns of the states (CiA 402-2, as canopen's State402)."""

_STATUSWORD_BITS = {
    NOT_READY_TO_SWITCH_ON: 0x0000,
    SWITCH_ON_DISABLED: 0x0040,
    READY_TO_SWITCH_ON: 0x0021,
    SWITCHED_ON: 0x0033,  # + voltage enabled
    OPERATION_ENABLED: 0x0037,
    QUICK_STOP_ACTIVE: 0x0017,
    FAULT_REACTION_ACTIVE: 0x000F,
    FAULT: 0x0008,
}
STATUSWORD_REMOTE = 0x0200


def state_of(statusword: int) -> str:
    """The CiA 402 state a statusword shows (``"UNKNOWN"`` for none)."""
    for state, (mask, bits) in STATUSWORD_MASKS.items():
        if statusword & mask == bits:
            return state
    return "UNKNOWN"


def statusword_of(state: str) -> int:
    """The statusword a drive in ``state`` reports (remote bit set)."""
    return _STATUSWORD_BITS[state] | STATUSWORD_REMOTE


def next_state(state: str, controlword: int, previous_controlword: int,
               quick_stop_option_code: int = 2) -> str:
    """The CiA 402 state machine: the state after a controlword (transitions 2..16).

    A drive in FAULT leaves it only on the rising edge of the fault reset bit 7 (transition
    15); every other command is refused there. Quick stop option codes 1..4 end a quick stop in
    SWITCH ON DISABLED (transition 12 automatically), 5..8 stay in QUICK STOP ACTIVE (from which
    enable operation returns, transition 16).
    """
    if state in (FAULT, FAULT_REACTION_ACTIVE):
        if state == FAULT and controlword & 0x80 and not previous_controlword & 0x80:
            return SWITCH_ON_DISABLED
        return state
    if state == NOT_READY_TO_SWITCH_ON:
        return SWITCH_ON_DISABLED
    if controlword & 0x80:  # fault reset outside FAULT: no effect
        return state
    low = controlword & 0x0F
    disable_voltage = not low & 0x02
    quick_stop = low & 0x06 == 0x02
    if state == QUICK_STOP_ACTIVE:
        if disable_voltage:
            return SWITCH_ON_DISABLED  # 12
        if low == 0x0F and quick_stop_option_code >= 5:
            return OPERATION_ENABLED  # 16
        return QUICK_STOP_ACTIVE if quick_stop_option_code >= 5 else SWITCH_ON_DISABLED
    if disable_voltage:
        return SWITCH_ON_DISABLED  # 7, 9, 10
    if quick_stop:
        return QUICK_STOP_ACTIVE if state == OPERATION_ENABLED else SWITCH_ON_DISABLED  # 11/7/10
    if low & 0x07 == 0x06:  # shutdown
        return READY_TO_SWITCH_ON  # 2, 6, 8
    if low == 0x07:  # switch on / disable operation
        if state in (READY_TO_SWITCH_ON, OPERATION_ENABLED, SWITCHED_ON):
            return SWITCHED_ON  # 3, 5
        return state
    if low == 0x0F:  # enable operation (switch on + enable operation from READY: 3 + 4)
        if state in (READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED):
            return OPERATION_ENABLED
        return state
    return state


# --- PDO layout the host writes by SDO --------------------------------------------------------
@dataclass(frozen=True)
class PdoLayout:
    """One PDO: its number (1..4), COB-ID base and mapped objects ``(index, subindex, bits)``."""

    number: int
    cob_base: int
    entries: tuple[tuple[int, int, int], ...]
    transmission_type: int = 1  # synchronous, every SYNC

    def cob_id(self, node_id: int) -> int:
        """The PDO's COB-ID for a node (pre-defined connection set)."""
        return self.cob_base + node_id


RPDO_LAYOUT = (
    PdoLayout(1, 0x200, ((CONTROLWORD, 0, 16), (TARGET_TORQUE, 0, 16), (TORQUE_OFFSET, 0, 16))),
    PdoLayout(2, 0x300, ((TARGET_POSITION, 0, 32),)),
)
"""RPDO1: controlword, target torque, torque offset; RPDO2: target position."""
TPDO_LAYOUT = (
    PdoLayout(1, 0x180, ((STATUSWORD, 0, 16), (TORQUE_ACTUAL_VALUE, 0, 16),
                         (MODES_OF_OPERATION_DISPLAY, 0, 8))),
    PdoLayout(2, 0x280, ((POSITION_ACTUAL_VALUE, 0, 32), (VELOCITY_ACTUAL_VALUE, 0, 32))),
)
"""TPDO1: statusword, torque actual, mode display; TPDO2: position actual, velocity actual."""

_RPDO1 = struct.Struct("<Hhh")
_RPDO2 = struct.Struct("<i")
_TPDO1 = struct.Struct("<Hhb")
_TPDO2 = struct.Struct("<ii")
PDO_NOT_VALID = 0x80000000


def default_eds_path() -> Path:
    """``config/elmo_gold_cia402.eds`` (source tree or installed share directory)."""
    from qddleg_core.leg import config_path

    return config_path("elmo_gold_cia402.eds")


NOTIFIER_CYCLE_S = 0.01
"""Receive timeout of canopen's notifier thread (its default 1 s delays a stop by that long)."""


def open_network(bus: can.BusABC) -> canopen.Network:
    """A connected ``canopen.Network`` on an open python-can bus (canopen's notifier thread)."""
    network = canopen.Network(bus)
    network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
    network.connect()
    return network


def stop_notifier(network: canopen.Network) -> None:
    """Stop the network's notifier thread: frames are then fed by :func:`drain`."""
    if network.notifier is not None:
        network.notifier.stop(1.0)
        network.notifier = None


def drain(network: canopen.Network, timeout_s: float = 0.0) -> int:
    """Feed every frame waiting on the network's bus to canopen (``Network.notify``); with a
    timeout, wait that long for the first one. Returns the number of frames (-1: bus error)."""
    taken = 0
    bus = network.bus
    while bus is not None:
        try:
            message = bus.recv(timeout=timeout_s if not taken else 0.0)
        except (can.CanError, OSError, ValueError):
            return -1
        if message is None:
            break
        if not message.is_error_frame and not message.is_remote_frame:
            network.notify(message.arbitration_id, message.data, message.timestamp)
        taken += 1
    return taken


# --- host --------------------------------------------------------------------------------------
@dataclass
class Cia402Status:
    """Live state of one drive as the host sees it (joint side unless named otherwise)."""

    statusword: int = 0
    state: str = "UNKNOWN"
    mode_display: int = 0
    position_counts: int = 0
    velocity_counts_per_s: int = 0
    torque_permille: int = 0
    position_rad: float = 0.0
    velocity_rad_s: float = 0.0
    torque_nm: float = 0.0
    tpdos: int = 0
    last_tpdo_s: float = -math.inf
    fresh: int = 0  # TPDOs (bit 0: TPDO1, bit 1: TPDO2) received since the newest SYNC
    last_heartbeat_s: float = -math.inf
    nmt_state: int = -1
    operational_seen: bool = False
    emcys: int = 0
    emcy_code: int = 0
    emcy_register: int = 0
    emcy_text: str = ""
    last_latency_s: float = math.nan
    max_latency_s: float = 0.0
    torque_saturations: int = 0
    last_controlword: int = 0


class Cia402Bus(DriveReadings[Cia402Status]):
    """Commands CiA 402 drives cyclically over a connected ``canopen.Network``, never blocking
    in the cycle (see the module docstring for the protocol and the safety latch).

    Call :meth:`configure` once (SDO, NMT; blocking), :meth:`enable`, then per control cycle
    :meth:`poll` and :meth:`command` (which sends the RPDOs and then the SYNC); :meth:`shutdown`
    and :meth:`close` at the end (or use it as a context manager).

    Args:
        network: A connected canopen network (:func:`open_network`).
        joints: Units and node id per joint, in joint order.
        cycle_period_s: The control cycle (SYNC period; 0x60C2 is set to it).
        mode: ``"cst"`` (host torque law) or ``"csp"`` (the drive's position loop).
        eds_path: Object dictionary of the drives (default ``config/elmo_gold_cia402.eds``).
        heartbeat_period_s: Producer heartbeat time written to each drive's 0x1017.
        heartbeat_timeout_s: A drive whose heartbeat is older than this trips the fault.
        pdo_timeout_s: A drive whose newest TPDO is older than this trips the fault.
        max_missed_cycles: Consecutive SYNCs with TPDOs missing by the next SYNC that trip it.
        fault_damping_kd: Joint damping after a fault (N m s/rad) ...
        fault_damping_duration_s: ... for this long, then quick stop and zero torque.
        drive_law: The backend's DriveLaw (the damping torque goes through its clip).
        receive_in_loop: From the first cycle on, read the bus in :meth:`poll` (canopen's
            notifier thread stopped: no thread competes for the GIL with the loop) instead of
            in the notifier thread. SDO needs the notifier: use it before the first cycle.
        clock: Monotonic clock (s).
    """

    PROBLEM_HOLD_S = 2.0
    RESET_GRACE_S = 0.5
    SDO_TIMEOUT_S = 1.0
    LATENCY_SAMPLES = 1 << 16

    def __init__(
        self,
        network: canopen.Network,
        joints: Sequence[Cia402JointUnits],
        cycle_period_s: float = 0.001,
        mode: str = "cst",
        eds_path: str | Path | None = None,
        heartbeat_period_s: float = 0.01,
        heartbeat_timeout_s: float = 0.1,
        pdo_timeout_s: float = 0.05,
        max_missed_cycles: int = 20,
        fault_damping_kd: float = 0.5,
        fault_damping_duration_s: float = 1.0,
        drive_law: DriveLaw | None = None,
        receive_in_loop: bool = True,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"CiA 402 mode must be one of {sorted(MODES)}, got {mode!r}")
        self.network = network
        self.joints = list(joints)
        if len({joint.node_id for joint in self.joints}) != len(self.joints):
            raise ValueError("every CiA 402 drive needs its own node id")
        self.cycle_period_s = float(cycle_period_s)
        interpolation_time_period(self.cycle_period_s)  # raises for a period 0x60C2 cannot hold
        self.mode = mode
        self.eds_path = Path(eds_path) if eds_path is not None else default_eds_path()
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.heartbeat_timeout_s = float(heartbeat_timeout_s)
        self.pdo_timeout_s = float(pdo_timeout_s)
        self.max_missed_cycles = int(max_missed_cycles)
        self.fault_damping_kd = float(fault_damping_kd)
        self.fault_damping_duration_s = float(fault_damping_duration_s)
        self.drive_law = drive_law
        self.receive_in_loop = bool(receive_in_loop)
        self.bus_errors = 0
        self.clock = clock
        self.status = [Cia402Status(position_rad=joint.joint_position_rad(
            joint.zero_offset_counts)) for joint in self.joints]
        self.nodes: list[canopen.RemoteNode] = []
        self.enabled = False
        self.configured = False
        self.fault: str | None = None
        self.fault_at_s = math.nan
        self.syncs_sent = 0
        self.frames_sent = 0
        self.send_errors = 0
        self.missed_cycles = 0
        self.consecutive_missed = 0
        self.cycles = 0
        self.sync_sent_s = math.nan
        self.latencies_s: collections.deque[float] = collections.deque(
            maxlen=self.LATENCY_SAMPLES)
        self._reset_until_s = -math.inf
        # per joint: consecutive SYNCs whose TPDOs of that drive had not all arrived by the next
        self.consecutive_missed_by_joint = [0] * len(self.joints)
        self._condition = threading.Condition()
        self._tpdo_timeout_armed = False  # by the first SYNC after enable()
        self._problem_count = 0
        self._last_problem_s = -math.inf

    # --- context manager ----------------------------------------------------------------
    def __enter__(self) -> Cia402Bus:
        return self

    def __exit__(self, *exc_info: object) -> None:
        try:
            self.shutdown()
        finally:
            self.close()

    # --- start-up -----------------------------------------------------------------------
    def configure(self) -> None:
        """NMT pre-operational, SDO set-up (heartbeat, mode, 0x60C2, rated/max torque, PDO
        mapping), NMT start, subscriptions. Blocking (SDO round trips).

        Raises:
            DeviceError: a drive that does not answer or refuses an object (SDO abort).
        """
        value, index = interpolation_time_period(self.cycle_period_s)
        for joint in self.joints:
            node = canopen.RemoteNode(joint.node_id, str(self.eds_path))
            node.sdo.RESPONSE_TIMEOUT = self.SDO_TIMEOUT_S  # a loaded host answers late
            node.sdo.MAX_RETRIES = 3
            self.network.add_node(node)
            self.nodes.append(node)
            node.nmt.send_command(0x80)  # enter pre-operational
            try:
                sdo = node.sdo
                sdo[PRODUCER_HEARTBEAT_TIME].raw = max(1, round(self.heartbeat_period_s * 1e3))
                sdo[MODES_OF_OPERATION].raw = MODES[self.mode]
                sdo[INTERPOLATION_TIME_PERIOD][1].raw = value
                sdo[INTERPOLATION_TIME_PERIOD][2].raw = index
                sdo[MOTOR_RATED_TORQUE].raw = joint.rated_torque_mnm
                sdo[MAX_TORQUE].raw = joint.max_torque_permille
                sdo[TARGET_TORQUE].raw = 0
                sdo[TORQUE_OFFSET].raw = 0
                for layout in RPDO_LAYOUT:
                    self._write_pdo(node, 0x1400, 0x1600, layout)
                for layout in TPDO_LAYOUT:
                    self._write_pdo(node, 0x1800, 0x1A00, layout)
                counts = int(sdo[POSITION_ACTUAL_VALUE].raw)
            except (canopen.SdoAbortedError, canopen.SdoCommunicationError) as error:
                raise DeviceError(f"CiA 402 drive {joint.joint} (node {joint.node_id}) "
                                  f"set-up failed: {error}") from error
            status = self.status[len(self.nodes) - 1]
            self._take_position(status, joint, counts, 0)
        for index_, (joint, node) in enumerate(zip(self.joints, self.nodes)):
            status = self.status[index_]
            self.network.subscribe(0x180 + joint.node_id, self._tpdo1_callback(index_))
            self.network.subscribe(0x280 + joint.node_id, self._tpdo2_callback(index_))
            self.network.subscribe(0x700 + joint.node_id, self._heartbeat_callback(index_))
            node.emcy.add_callback(self._emcy_callback(index_))
            status.last_heartbeat_s = self.clock()  # the timeouts run from the start
            status.last_tpdo_s = status.last_heartbeat_s
            node.nmt.send_command(0x01)  # start remote node: operational
        self.configured = True

    @staticmethod
    def _write_pdo(node: canopen.RemoteNode, com_base: int, map_base: int,
                   layout: PdoLayout) -> None:
        com = node.sdo[com_base + layout.number - 1]
        mapping = node.sdo[map_base + layout.number - 1]
        cob_id = layout.cob_id(int(node.id or 0))
        com[1].raw = cob_id | PDO_NOT_VALID  # CiA 301: disable, map, enable
        com[2].raw = layout.transmission_type
        mapping[0].raw = 0
        for subindex, (index, sub, bits) in enumerate(layout.entries, start=1):
            mapping[subindex].raw = index << 16 | sub << 8 | bits
        mapping[0].raw = len(layout.entries)
        com[1].raw = cob_id

    def read_pdo_mapping(self, joint_index: int) -> dict[str, list[tuple[int, int, int]]]:
        """The drive's PDO mapping read back by SDO: ``{"rpdo1": [(index, sub, bits)], ...}``
        for the PDOs of :data:`RPDO_LAYOUT` / :data:`TPDO_LAYOUT`, plus COB-ID and type."""
        node = self.nodes[joint_index]
        result: dict[str, list[tuple[int, int, int]]] = {}
        for name, com_base, map_base, layouts in (("rpdo", 0x1400, 0x1600, RPDO_LAYOUT),
                                                  ("tpdo", 0x1800, 0x1A00, TPDO_LAYOUT)):
            for layout in layouts:
                mapping = node.sdo[map_base + layout.number - 1]
                com = node.sdo[com_base + layout.number - 1]
                count = int(mapping[0].raw)
                entries = []
                for sub in range(1, count + 1):
                    raw = int(mapping[sub].raw)
                    entries.append((raw >> 16, (raw >> 8) & 0xFF, raw & 0xFF))
                result[f"{name}{layout.number}"] = entries
                result[f"{name}{layout.number}_com"] = [(int(com[1].raw), int(com[2].raw), 0)]
        return result

    # --- receive callbacks (canopen's notifier thread) ------------------------------------
    def _take_position(self, status: Cia402Status, joint: Cia402JointUnits, counts: int,
                       velocity: int) -> None:
        status.position_counts = counts
        status.velocity_counts_per_s = velocity
        status.position_rad = joint.joint_position_rad(counts)
        status.velocity_rad_s = joint.joint_velocity_rad_s(velocity)

    def _arrived(self, status: Cia402Status, bit: int) -> None:
        now = self.clock()
        status.tpdos += 1
        status.last_tpdo_s = now
        status.fresh |= bit
        if status.fresh == 3 and math.isfinite(self.sync_sent_s):
            latency = now - self.sync_sent_s
            status.last_latency_s = latency
            status.max_latency_s = max(status.max_latency_s, latency)
            self.latencies_s.append(latency)
        self._condition.notify_all()

    def _tpdo1_callback(self, index: int) -> Callable[[int, bytearray, float], None]:
        status, joint = self.status[index], self.joints[index]

        def callback(can_id: int, data: bytearray, timestamp: float) -> None:
            del can_id, timestamp
            if len(data) < _TPDO1.size:
                return
            statusword, torque, mode = _TPDO1.unpack_from(data)
            with self._condition:
                status.statusword = statusword
                status.state = state_of(statusword)
                status.torque_permille = torque
                status.torque_nm = joint.joint_torque_nm(torque)
                status.mode_display = mode
                self._arrived(status, 1)

        return callback

    def _tpdo2_callback(self, index: int) -> Callable[[int, bytearray, float], None]:
        status, joint = self.status[index], self.joints[index]

        def callback(can_id: int, data: bytearray, timestamp: float) -> None:
            del can_id, timestamp
            if len(data) < _TPDO2.size:
                return
            counts, velocity = _TPDO2.unpack_from(data)
            with self._condition:
                self._take_position(status, joint, counts, velocity)
                self._arrived(status, 2)

        return callback

    def _heartbeat_callback(self, index: int) -> Callable[[int, bytearray, float], None]:
        status = self.status[index]

        def callback(can_id: int, data: bytearray, timestamp: float) -> None:
            del can_id, timestamp
            if data:
                status.nmt_state = data[0] & 0x7F
                status.operational_seen |= status.nmt_state == 5
                status.last_heartbeat_s = self.clock()

        return callback

    def _emcy_callback(self, index: int) -> Callable[[EmcyError], None]:
        status, joint = self.status[index], self.joints[index]

        def callback(error: EmcyError) -> None:
            status.emcys += 1
            status.emcy_code = error.code
            status.emcy_register = error.register
            if error.code & 0xFF00 == 0:  # error reset / no error
                status.emcy_text = "error reset"
                return
            status.emcy_text = (f"EMCY 0x{error.code:04X} ({error.get_desc() or 'unknown'}), "
                                f"error register 0x{error.register:02X}")
            self._trip(f"{joint.joint} drive (node {joint.node_id}) {status.emcy_text}",
                       self.clock())

        return callback

    # --- lifecycle ----------------------------------------------------------------------
    def enable(self, set_zero: bool = False) -> None:
        """Walk every drive to operation enabled over the next cycles (non-blocking).

        Raises:
            ValueError: ``set_zero`` (a CiA 402 drive is zeroed by its homing, not here).
        """
        if set_zero:
            raise ValueError("set zero is not supported on CiA 402 drives (use the drive's "
                             "homing or joint_zero_positions_rad)")
        if not self.enabled:
            # The TPDO timeout runs from the first SYNC sent after this (no TPDO is due
            # before it): a bridge that builds its node for a while before its first cycle,
            # heartbeats arriving meanwhile, tripped "no TPDO" at its first poll.
            self._tpdo_timeout_armed = False
        self.enabled = True

    def wait_enabled(self, timeout_s: float = 1.0, period_s: float | None = None) -> bool:
        """Cycle (zero torque) until every drive is in operation enabled (tests, tools; real
        or threaded simulated drives: nothing is pumped here)."""
        period = self.cycle_period_s if period_s is None else period_s
        deadline = self.clock() + timeout_s
        zeros = np.zeros(len(self.joints))
        while self.clock() < deadline:
            self.poll(wait_s=period)
            if all(s.state == OPERATION_ENABLED for s in self.status):
                return True
            self.command(zeros, zeros, zeros, zeros, zeros, host_torque_nm=zeros)
            time.sleep(period)
        return all(s.state == OPERATION_ENABLED for s in self.status)

    def reset_fault(self) -> None:
        """Clear the latched fault: fault reset to faulted drives, then enable them again."""
        self.fault = None
        self.fault_at_s = math.nan
        self.consecutive_missed = 0
        self.consecutive_missed_by_joint = [0] * len(self.joints)
        self._reset_until_s = self.clock() + self.RESET_GRACE_S
        for status in self.status:
            status.emcy_code = 0
            status.emcy_register = 0
        self.enabled = True

    def shutdown(self) -> None:
        """Disable every drive (controlword disable voltage, then NMT pre-operational)."""
        if not self.configured:
            return
        self.enabled = False
        for _ in range(2):
            for index, joint in enumerate(self.joints):
                self._send_rpdos(index, joint, CW_DISABLE_VOLTAGE, 0, 0, None)
            self._send_sync()
            time.sleep(self.cycle_period_s)
        for node in self.nodes:
            try:
                node.nmt.send_command(0x80)
            except (can.CanError, OSError, RuntimeError):
                self.send_errors += 1

    def close(self) -> None:
        """Release the network and its bus (safe to call twice)."""
        if self.network.bus is not None:
            self.network.disconnect()

    # --- cyclic -------------------------------------------------------------------------
    def poll(self, wait_s: float = 0.0) -> int:
        """Wait at most ``wait_s`` for every drive's TPDOs of the newest SYNC, then check the
        timeouts. Returns the number of drives whose TPDOs of the newest SYNC are in."""
        if self.receive_in_loop and self.configured:
            stop_notifier(self.network)
            deadline = time.monotonic() + wait_s
            while True:
                remaining = deadline - time.monotonic()
                waiting = wait_s > 0.0 and remaining > 0.0 and not all(
                    s.fresh == 3 for s in self.status)
                taken = drain(self.network, remaining if waiting else 0.0)
                if taken < 0:
                    self.bus_errors += 1
                    break
                if not waiting or taken == 0:
                    break
        elif wait_s > 0.0:
            deadline = time.monotonic() + wait_s
            with self._condition:
                while not all(s.fresh == 3 for s in self.status):
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        break
                    self._condition.wait(remaining)
        self._check_timeouts()
        return sum(1 for s in self.status if s.fresh == 3)

    def command(
        self,
        position_rad: Sequence[float] | np.ndarray,
        velocity_rad_s: Sequence[float] | np.ndarray,
        kp: Sequence[float] | np.ndarray,
        kd: Sequence[float] | np.ndarray,
        feedforward_nm: Sequence[float] | np.ndarray,
        host_torque_nm: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Send each drive's RPDOs (controlword from the state machine walk, target torque or
        target position) and then one SYNC.

        CST: the target torque is ``host_torque_nm`` (the backend's DriveLaw torque, clipped);
        without it the law at the newest state. CSP: target position ``position_rad`` and torque
        offset ``feedforward_nm`` (the drive's own gains; the setpoint's are not used). While a
        fault is latched: damping then quick stop, zero torque.
        """
        if not self.configured:
            return
        if self.receive_in_loop:
            stop_notifier(self.network)
        self.cycles += 1
        n = len(self.joints)
        q_des = np.asarray(position_rad, dtype=float).reshape(n)
        tau_ff = np.asarray(feedforward_nm, dtype=float).reshape(n)
        if host_torque_nm is None:
            torque = [float(drive_law_nm(q_des[i], np.asarray(velocity_rad_s, float)[i],
                                         np.asarray(kp, float)[i], np.asarray(kd, float)[i],
                                         tau_ff[i], s.position_rad, s.velocity_rad_s))
                      for i, s in enumerate(self.status)]
        else:
            torque = [float(v) for v in np.asarray(host_torque_nm, dtype=float).reshape(n)]
        now = self.clock()
        damping = False
        if self.fault is not None:
            damping = now - self.fault_at_s < self.fault_damping_duration_s
            torque = self._damping_torque_nm() if damping else [0.0] * n
            tau_ff = np.zeros(n)
        for index, joint in enumerate(self.joints):
            status = self.status[index]
            controlword = self._controlword(status, damping)
            operating = status.state == OPERATION_ENABLED and controlword == CW_ENABLE_OPERATION
            if self.mode == "csp" and self.fault is None:
                target_nm, offset_nm = 0.0, float(tau_ff[index])
                position = joint.position_counts(float(q_des[index])) if operating else (
                    status.position_counts)
            else:
                target_nm, offset_nm, position = torque[index], 0.0, status.position_counts
            if not operating:
                target_nm = offset_nm = 0.0
            if joint.torque_saturates(target_nm + offset_nm):
                status.torque_saturations += 1
            self._send_rpdos(index, joint, controlword, joint.torque_permille(target_nm),
                             joint.torque_permille(offset_nm), position)
        self._send_sync()

    def _damping_torque_nm(self) -> list[float]:
        velocities = [s.velocity_rad_s for s in self.status]
        if self.drive_law is not None and len(self.status) == 2:
            _, applied = self.drive_law.torques_nm(ActuatorSetpoint.damping(
                self.fault_damping_kd), [s.position_rad for s in self.status], velocities)
            return list(applied)
        return [float(drive_law_nm(0.0, 0.0, 0.0, self.fault_damping_kd, 0.0, 0.0, v))
                for v in velocities]

    def _controlword(self, status: Cia402Status, damping: bool) -> int:
        state = status.state
        if self.fault is not None:
            if damping and state == OPERATION_ENABLED:
                word = CW_ENABLE_OPERATION
            else:
                word = CW_QUICK_STOP
        elif not self.enabled:
            word = CW_DISABLE_VOLTAGE
        elif state == FAULT:
            # the rising edge of bit 7, only after an explicit reset (reset_fault)
            resetting = self.clock() < self._reset_until_s
            word = CW_FAULT_RESET if resetting and not status.last_controlword & 0x80 else (
                CW_DISABLE_VOLTAGE)
        elif state in (SWITCH_ON_DISABLED, NOT_READY_TO_SWITCH_ON):
            word = CW_SHUTDOWN
        elif state == READY_TO_SWITCH_ON:
            word = CW_SWITCH_ON
        elif state in (SWITCHED_ON, OPERATION_ENABLED):
            word = CW_ENABLE_OPERATION
        else:  # quick stop active, fault reaction, unknown
            word = CW_DISABLE_VOLTAGE
        status.last_controlword = word
        return word

    def _send_rpdos(self, index: int, joint: Cia402JointUnits, controlword: int,
                    torque_permille: int, offset_permille: int, position: int | None) -> None:
        del index
        self._send(0x200 + joint.node_id, _RPDO1.pack(controlword, torque_permille,
                                                      offset_permille))
        if position is not None and self.mode == "csp":
            self._send(0x300 + joint.node_id, _RPDO2.pack(position))

    def _send_sync(self) -> None:
        with self._condition:
            # counted once every drive has answered a SYNC (its first mapping takes a while)
            answering = all(s.tpdos for s in self.status)
            if answering and self.syncs_sent and not all(s.fresh == 3 for s in self.status):
                self.missed_cycles += 1
                self.consecutive_missed += 1
                self.consecutive_missed_by_joint = [
                    count + 1 if status.fresh != 3 else 0
                    for count, status in zip(self.consecutive_missed_by_joint, self.status)]
            elif self.consecutive_missed:
                self.consecutive_missed = 0
                self.consecutive_missed_by_joint = [0] * len(self.joints)
            for status in self.status:
                status.fresh = 0
            self.sync_sent_s = self.clock()
            if self.enabled and not self._tpdo_timeout_armed:
                self._tpdo_timeout_armed = True
                for status in self.status:
                    status.last_tpdo_s = max(status.last_tpdo_s, self.sync_sent_s)
        if self._send(0x80, b""):
            self.syncs_sent += 1

    def _send(self, cob_id: int, data: bytes) -> bool:
        try:
            self.network.send_message(cob_id, data)
        except (can.CanError, OSError, RuntimeError):
            self.send_errors += 1
            return False
        self.frames_sent += 1
        return True

    def _overrun_reason(self) -> str:
        """Name the drive(s) that overran: those late at every one of the consecutive SYNCs
        (a busy host can make another drive late at the last one too), else every late one."""
        counts = dict(zip((j.joint for j in self.joints), self.consecutive_missed_by_joint))
        overran = [name for name, count in counts.items() if count >= self.consecutive_missed]
        others = [f"{name} {count}" for name, count in counts.items()
                  if 0 < count < self.consecutive_missed]
        if not overran:  # drives late in turn: the bus as a whole overran
            return (f"SYNC overrun: TPDOs missing for {self.consecutive_missed} consecutive "
                    f"cycles, drives late in turn ({', '.join(others)})")
        also = f" (late at the last of them too: {', '.join(others)})" if others else ""
        return (f"SYNC overrun: TPDOs of {', '.join(overran)} missing for "
                f"{self.consecutive_missed} consecutive cycles{also}")

    def _check_timeouts(self) -> None:
        if not self.configured or not self.enabled or self.fault is not None:
            return
        now = self.clock()
        if self.max_missed_cycles > 0 and self.consecutive_missed > self.max_missed_cycles:
            self._trip(self._overrun_reason(), now)
            return
        resetting = now < self._reset_until_s
        for joint, status in zip(self.joints, self.status):
            name = f"{joint.joint} drive (node {joint.node_id})"
            if now - status.last_heartbeat_s > self.heartbeat_timeout_s:
                self._trip(f"{name}: no heartbeat for {now - status.last_heartbeat_s:.3f} s",
                           now)
            elif status.operational_seen and status.nmt_state != 5 and not resetting:
                self._trip(f"{name}: left NMT operational (state {status.nmt_state})", now)
            elif self._tpdo_timeout_armed and now - status.last_tpdo_s > self.pdo_timeout_s:
                self._trip(f"{name}: no TPDO for {now - status.last_tpdo_s:.3f} s", now)
            elif status.state in (FAULT, FAULT_REACTION_ACTIVE) and not resetting:
                self._trip(f"{name}: drive in {status.state}", now)
            if self.fault is not None:
                return

    # --- reporting (positions, velocities, torques: DriveReadings) ------------------------
    def latency_percentiles_s(self, *percentiles: float) -> list[float]:
        """SYNC -> last TPDO latency percentiles (s) over the samples kept."""
        if not self.latencies_s:
            return [math.nan for _ in percentiles]
        values = np.array(self.latencies_s)
        return [float(np.percentile(values, p)) for p in percentiles]

    def health(self, name: str) -> HealthStatus:
        """One diagnostic status for the CiA 402 drives."""
        now = self.clock()
        values: list[tuple[str, str]] = [
            ("protocol", f"CiA 402 ({self.mode})"),
            ("enabled", str(self.enabled)),
            ("fault", self.fault or ""),
            ("syncs_sent", str(self.syncs_sent)),
            ("frames_sent", str(self.frames_sent)),
            ("send_errors", str(self.send_errors)),
            ("missed_cycles", str(self.missed_cycles)),
            ("bus_errors", str(self.bus_errors)),
        ]
        for joint, status in zip(self.joints, self.status):
            prefix = f"{joint.joint}_"
            values += [
                (prefix + "node_id", str(joint.node_id)),
                (prefix + "state", status.state),
                (prefix + "statusword", f"0x{status.statusword:04X}"),
                (prefix + "mode_display", str(status.mode_display)),
                (prefix + "nmt_state", str(status.nmt_state)),
                (prefix + "tpdos", str(status.tpdos)),
                (prefix + "tpdo_age_s", f"{now - status.last_tpdo_s:.4f}"),
                (prefix + "heartbeat_age_s", f"{now - status.last_heartbeat_s:.4f}"),
                (prefix + "latency_s", f"{status.last_latency_s:.6f}"),
                (prefix + "max_latency_s", f"{status.max_latency_s:.6f}"),
                (prefix + "emcy", status.emcy_text),
                (prefix + "torque_saturations", str(status.torque_saturations)),
            ]
        if self.fault is not None:
            phase = ("damping" if now - self.fault_at_s < self.fault_damping_duration_s
                     else "quick stop, zero torque")
            return HealthStatus(name, HealthStatus.ERROR, f"drive fault ({phase}): {self.fault}",
                                tuple(values), "canopen")
        if not self.enabled or not all(s.state == OPERATION_ENABLED for s in self.status):
            states = ", ".join(s.state.lower() for s in self.status)
            return HealthStatus(name, HealthStatus.WARN, f"drives not in operation ({states})",
                                tuple(values), "canopen")
        problems = self.send_errors + self.missed_cycles + self.bus_errors
        if problems != self._problem_count:
            self._problem_count = problems
            self._last_problem_s = now
        if now - self._last_problem_s < self.PROBLEM_HOLD_S:
            return HealthStatus(name, HealthStatus.WARN,
                                f"missed cycles or send errors in the last "
                                f"{self.PROBLEM_HOLD_S:g} s ({self.missed_cycles} missed, "
                                f"{self.send_errors} send errors in all)",
                                tuple(values), "canopen")
        return HealthStatus(name, HealthStatus.OK, "drives in operation", tuple(values),
                            "canopen")


# --- simulated drive --------------------------------------------------------------------------
@dataclass(eq=False)
class SimulatedCia402Drive:
    """A CiA 402 drive with its rotor, written from CiA 301/402 (see the module docstring).

    In OPERATION ENABLED it applies, CST: ``tau = (target torque + torque offset) T_r / 1000``;
    CSP: ``tau = offset + kp (target - theta) - kd omega`` with its own gains
    (``csp_kp_nm_per_rad``, ``csp_kd_nm_s_per_rad``, motor side: what the drive's tool tuned);
    clamped to 0x6072. Otherwise no torque. The rotor obeys ``J domega/dt = tau - b omega -
    tau_c sign(omega) + load``.

    Attributes:
        node_id: CANopen node id.
        counts_per_motor_rev: Encoder resolution (counts per motor revolution).
        eds_path: Object dictionary (default ``config/elmo_gold_cia402.eds``).
        inertia_kg_m2: Rotor inertia plus any load reflected to the rotor.
        viscous_nm_s_per_rad: Viscous friction b.
        coulomb_nm: Coulomb friction tau_c.
        silent_after_s: Stop every transmission (heartbeat, PDOs) this long after the first
            SYNC (0: never).
        fault_after_s: Fault injection: enter FAULT with an EMCY this long after the first
            SYNC (0: never; once).
        rotor: Integrate its own rotor (default). False: a plant (hardware-in-the-loop,
            :mod:`qddleg_core.simulation.hil`) sets ``theta_rad`` and ``omega_rad_s`` every
            physics step and applies :meth:`torque_nm` to its joint; :meth:`step` then leaves
            them alone.
    """

    node_id: int
    counts_per_motor_rev: int = 4096
    eds_path: str | Path | None = None
    inertia_kg_m2: float = 5e-5
    viscous_nm_s_per_rad: float = 1e-5
    coulomb_nm: float = 0.0
    silent_after_s: float = 0.0
    fault_after_s: float = 0.0
    csp_kp_nm_per_rad: float = 0.05
    csp_kd_nm_s_per_rad: float = 0.001
    load_torque_nm: float = 0.0
    rotor: bool = True
    theta_rad: float = 0.0
    omega_rad_s: float = 0.0
    state: str = SWITCH_ON_DISABLED
    controlword: int = 0
    applied_controlword: int = 0
    silent: bool = False
    syncs: int = 0
    first_sync_s: float | None = None
    values: dict[int, int] = field(default_factory=dict)
    node: Any = None

    def __post_init__(self) -> None:
        path = Path(self.eds_path) if self.eds_path is not None else default_eds_path()
        self.node = canopen.LocalNode(self.node_id, str(path))
        self.values = {MODES_OF_OPERATION: 0, TARGET_TORQUE: 0, TORQUE_OFFSET: 0,
                       TARGET_POSITION: 0, MAX_TORQUE: 1000, MOTOR_RATED_TORQUE: 1000,
                       QUICK_STOP_OPTION_CODE: 2, ERROR_CODE: 0, ERROR_REGISTER: 0}
        self._rpdo: dict[int, tuple[struct.Struct, list[int]]] = {}
        self._pending: dict[int, bytes] = {}
        self._tpdo: list[tuple[int, struct.Struct, list[int]]] = []
        self._mapping_dirty = True
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)

    # --- plant seam (as SimulatedMitDrive) ------------------------------------------------
    @property
    def rated_torque_nm(self) -> float:
        """0x6076 in N m."""
        return self.values[MOTOR_RATED_TORQUE] / 1000.0

    def torque_nm(self) -> float:
        """The torque the drive applies now (motor side, N m)."""
        if self.state != OPERATION_ENABLED:
            return 0.0
        rated = self.rated_torque_nm
        limit = self.values[MAX_TORQUE] * rated / 1000.0
        offset = self.values[TORQUE_OFFSET] * rated / 1000.0
        if self.values[MODES_OF_OPERATION] == MODE_CST:
            tau = self.values[TARGET_TORQUE] * rated / 1000.0 + offset
        elif self.values[MODES_OF_OPERATION] == MODE_CSP:
            target = 2.0 * math.pi * self.values[TARGET_POSITION] / self.counts_per_motor_rev
            tau = offset + self.csp_kp_nm_per_rad * (target - self.theta_rad) - (
                self.csp_kd_nm_s_per_rad * self.omega_rad_s)
        else:
            tau = 0.0
        return min(max(tau, -limit), limit)

    def step(self, duration_s: float, max_step_s: float = 2e-4) -> None:
        """Integrate the rotor for ``duration_s`` (semi-implicit Euler, sub-stepped); behind a
        plant (``rotor=False``) the plant moves it instead."""
        if duration_s <= 0.0 or not self.rotor:
            return
        if self.values[MODES_OF_OPERATION] == MODE_CSP and self.state == OPERATION_ENABLED:
            if self.csp_kd_nm_s_per_rad > 0.0:
                max_step_s = min(max_step_s, 0.2 * self.inertia_kg_m2 / self.csp_kd_nm_s_per_rad)
            if self.csp_kp_nm_per_rad > 0.0:
                max_step_s = min(max_step_s,
                                 0.2 * math.sqrt(self.inertia_kg_m2 / self.csp_kp_nm_per_rad))
        max_step_s = max(max_step_s, 1e-6)
        steps = max(1, math.ceil(duration_s / max_step_s))
        dt = duration_s / steps
        for _ in range(steps):
            drive = self.torque_nm() + self.load_torque_nm
            if self.omega_rad_s == 0.0 and abs(drive) <= self.coulomb_nm:
                continue  # stiction holds the rotor
            friction = self.viscous_nm_s_per_rad * self.omega_rad_s
            friction += math.copysign(self.coulomb_nm, self.omega_rad_s if self.omega_rad_s
                                      else drive)
            new_omega = self.omega_rad_s + (drive - friction) / self.inertia_kg_m2 * dt
            if self.coulomb_nm > 0.0 and self.omega_rad_s * new_omega < 0.0:
                new_omega = 0.0
            self.omega_rad_s = new_omega
            self.theta_rad += self.omega_rad_s * dt

    # --- objects ------------------------------------------------------------------------
    def statusword(self) -> int:
        """The statusword of the present state."""
        return statusword_of(self.state)

    def position_counts(self) -> int:
        """0x6064."""
        return round(self.theta_rad * self.counts_per_motor_rev / (2.0 * math.pi))

    def velocity_counts_per_s(self) -> int:
        """0x606C."""
        return round(self.omega_rad_s * self.counts_per_motor_rev / (2.0 * math.pi))

    def torque_permille(self) -> int:
        """0x6077."""
        return round(self.torque_nm() / self.rated_torque_nm * 1000.0)

    def _live(self, index: int) -> int | None:
        if index == STATUSWORD:
            return self.statusword()
        if index == POSITION_ACTUAL_VALUE:
            return self.position_counts()
        if index == VELOCITY_ACTUAL_VALUE:
            return self.velocity_counts_per_s()
        if index == TORQUE_ACTUAL_VALUE:
            return self.torque_permille()
        if index == MODES_OF_OPERATION_DISPLAY:
            return self.values[MODES_OF_OPERATION]
        if index == CONTROLWORD:
            return self.controlword
        if index in self.values:
            return self.values[index]
        return None

    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        del subindex, od
        return self._live(index)

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        del subindex
        if 0x1400 <= index <= 0x1BFF:
            self._mapping_dirty = True
            return
        if index == CONTROLWORD:
            self.apply_controlword(int(od.decode_raw(data)))
        elif index in self.values:
            self.values[index] = int(od.decode_raw(data))

    def apply_controlword(self, controlword: int) -> None:
        """Act on a controlword (the state machine)."""
        self.controlword = controlword
        self.state = next_state(self.state, controlword, self.applied_controlword,
                                self.values[QUICK_STOP_OPTION_CODE])
        self.applied_controlword = controlword
        if self.state == SWITCH_ON_DISABLED and self.values[ERROR_CODE]:
            self.values[ERROR_CODE] = 0
            self.values[ERROR_REGISTER] = 0
            if self.node.has_network():
                self.node.emcy.reset()

    def inject_fault(self, code: int = 0x2310, register: int = 0x03) -> None:
        """Enter FAULT and send an EMCY (default 0x2310 continuous over-current; register
        bits 0 generic, 1 current)."""
        self.state = FAULT
        self.values[ERROR_CODE] = code
        self.values[ERROR_REGISTER] = register
        if self.node.has_network():
            self.node.emcy.send(code, register)

    def go_silent(self) -> None:
        """Stop transmitting anything (a drive that lost power or its CAN link)."""
        self.silent = True
        self.node.nmt.stop_heartbeat()

    # --- PDOs ---------------------------------------------------------------------------
    def _map(self, com_base: int, map_base: int) -> list[tuple[int, struct.Struct, list[int]]]:
        maps = []
        od = self.node.object_dictionary
        for number in range(4):
            try:
                cob_id = int(self.node.sdo[com_base + number][1].raw)
                count = int(self.node.sdo[map_base + number][0].raw)
                entries = [int(self.node.sdo[map_base + number][sub].raw)
                           for sub in range(1, count + 1)]
            except (KeyError, canopen.SdoAbortedError):
                continue
            if cob_id & PDO_NOT_VALID or not count:
                continue
            fmt, indices = "<", []
            for raw in entries:
                variable = od[raw >> 16]
                if not isinstance(variable, canopen.objectdictionary.ODVariable):
                    variable = variable[(raw >> 8) & 0xFF]
                fmt += variable.STRUCT_TYPES[variable.data_type].format.lstrip("<")
                indices.append(raw >> 16)
            maps.append((cob_id & 0x7FF, struct.Struct(fmt), indices))
        return maps

    def _refresh_mapping(self) -> None:
        network = self.node.network
        for cob_id in self._rpdo:
            network.unsubscribe(cob_id, self._on_rpdo)
        self._rpdo = {cob: (fmt, idx) for cob, fmt, idx in self._map(0x1400, 0x1600)}
        self._tpdo = self._map(0x1800, 0x1A00)
        for cob_id in self._rpdo:
            network.subscribe(cob_id, self._on_rpdo)
        self._mapping_dirty = False

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        del timestamp
        self._pending[can_id] = bytes(data)  # synchronous RPDO: applied at the next SYNC

    def on_sync(self, now_s: float) -> None:
        """Apply the RPDOs received since the last SYNC, then send the TPDOs."""
        if self.first_sync_s is None:
            self.first_sync_s = now_s
        if self.silent_after_s > 0.0 and now_s - self.first_sync_s >= self.silent_after_s:
            if not self.silent:
                self.go_silent()
        if self.fault_after_s > 0.0 and now_s - self.first_sync_s >= self.fault_after_s:
            self.fault_after_s = 0.0
            self.inject_fault()
        if self.silent or self.node.nmt.state != "OPERATIONAL":
            return
        if self._mapping_dirty:
            self._refresh_mapping()
        self.syncs += 1
        pending, self._pending = self._pending, {}
        for cob_id, data in pending.items():
            layout = self._rpdo.get(cob_id)
            if layout is None or len(data) < layout[0].size:
                continue
            for index, value in zip(layout[1], layout[0].unpack_from(data)):
                if index == CONTROLWORD:
                    self.apply_controlword(int(value))
                else:
                    self.values[index] = int(value)
        network = self.node.network
        for cob_id, fmt, indices in self._tpdo:
            live = [self._live(index) or 0 for index in indices]
            network.send_message(cob_id, fmt.pack(*live))


class SimulatedCia402Bus:
    """Serves simulated CiA 402 drives on a python-can bus.

    :meth:`start` boots the drives (boot-up message, pre-operational, heartbeat producer) and
    connects the network, served by canopen's notifier thread (SDO set-up, NMT). Each SYNC
    integrates every rotor up to the present wall time under :attr:`lock` and lets every drive
    apply its RPDOs and send its TPDOs. **Pumped** (``threaded=False``): the first
    :meth:`pump` stops the notifier, and from then on the caller serves the frames waiting
    synchronously (the bridge pumps right after sending its RPDOs and SYNC, so the drives
    answer within the cycle and no thread competes for the GIL); **threaded**: the notifier
    goes on serving, asynchronous like a real bus.
    """

    def __init__(self, bus: can.BusABC, drives: Sequence[SimulatedCia402Drive],
                 clock: Callable[[], float] = time.monotonic, threaded: bool = True) -> None:
        self.threaded = bool(threaded)
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = NOTIFIER_CYCLE_S
        self.drives = {drive.node_id: drive for drive in drives}
        self.clock = clock
        self.lock = threading.Lock()
        self._last_s = clock()
        for drive in drives:
            self.network.add_node(drive.node)
        self.network.subscribe(0x80, self._on_sync)

    def start(self) -> SimulatedCia402Bus:
        """Connect and boot every drive."""
        self.network.connect()
        self._last_s = self.clock()
        for drive in self.drives.values():
            self.network.send_message(0x700 + drive.node_id, b"\x00")  # boot-up
            drive.node.nmt.state = "PRE-OPERATIONAL"  # starts the heartbeat (0x1017)
        return self

    def stop(self) -> None:
        """Stop the heartbeats and release the network and its bus."""
        for drive in self.drives.values():
            drive.node.nmt.stop_heartbeat()
        if self.network.bus is not None:
            self.network.disconnect()

    def pump(self) -> int:
        """Pumped: serve every frame waiting (the first call stops the notifier); threaded:
        nothing to do. Returns the number of frames served."""
        if self.threaded:
            return 0
        stop_notifier(self.network)
        return max(0, drain(self.network))

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        del can_id, data, timestamp
        now = self.clock()
        with self.lock:
            for drive in self.drives.values():
                drive.step(now - self._last_s)
            self._last_s = now
            for drive in self.drives.values():
                drive.on_sync(now)
