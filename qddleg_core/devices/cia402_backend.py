"""The hardware backend's ``cia402`` drive family: :class:`.cia402.Cia402Bus` (and simulated
CiA 402 drives) built from the bridge's parameters (``cia402_*``; see qddleg_ros/backends.py).

Imported by :func:`qddleg_core.devices.hardware_backend.create_backend` only when
``drive_families`` is ``cia402``, so an MIT stand never loads canopen.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from qddleg_core.clock import HostActivityClock
from qddleg_core.devices import cia402
from qddleg_core.devices.can_driver import open_bus
from qddleg_core.devices.cia402_units import Cia402JointUnits, encoder_counts_per_rev
from qddleg_core.errors import DeviceError
from qddleg_core.leg import LegDescription, config_path

JOINTS = ("hip", "knee")


def _two(values: Any, name: str) -> list[Any]:
    items = list(values) if values is not None else []
    if len(items) == 1:
        items *= 2
    if len(items) != 2:
        raise ValueError(f"{name} needs 2 values (hip, knee), got {len(items)}")
    return items


def eds_path(name: str) -> Path:
    """``cia402_eds``: an absolute path, or a file name in config/."""
    path = Path(name)
    return path if path.is_absolute() else config_path(name)


def joint_units(
    p: Mapping[str, Any], leg: LegDescription, node_ids: Sequence[int],
    directions: Sequence[float], gears: Sequence[float], zero_pose: Sequence[float],
) -> list[Cia402JointUnits]:
    """Per joint: node id, encoder counts, gear, rated/max torque, direction, zero offset."""
    presets = [str(v) for v in _two(p.get("cia402_encoders", ["RMB20-abs-12bit"]),
                                     "cia402_encoders")]
    counts = [int(v) for v in _two(p.get("cia402_counts_per_rev", [0, 0]),
                                   "cia402_counts_per_rev")]
    rated = [float(v) for v in _two(p.get("cia402_rated_torque_nm", [0.0, 0.0]),
                                    "cia402_rated_torque_nm")]
    max_permille = [int(v) for v in _two(p.get("cia402_max_torque_permille", [0, 0]),
                                         "cia402_max_torque_permille")]
    joints = []
    for i, name in enumerate(JOINTS):
        peak_nm = leg.actuator(name).motor.peak_torque_nm
        rated_nm = rated[i] if rated[i] > 0.0 else peak_nm  # 0: per mille of the peak torque
        cpr = encoder_counts_per_rev(presets[i], counts[i])
        limit = max_permille[i] if max_permille[i] > 0 else max(1, round(1000.0 * peak_nm
                                                                          / rated_nm))
        # the drive reads 0 counts at joint angle zero_pose[i]: n0 = -d q0 c GR / (2 pi)
        zero = round(-directions[i] * zero_pose[i] * cpr * gears[i] / (2.0 * math.pi))
        joints.append(Cia402JointUnits(
            joint=name, node_id=int(node_ids[i]), counts_per_motor_rev=cpr,
            gear_ratio=float(gears[i]), rated_torque_nm=rated_nm,
            direction=float(directions[i]), zero_offset_counts=zero,
            max_torque_permille=limit,
        ))
    return joints


HOST_STALL_STEP_S = 0.01
"""A host stall counts as at most this much time of the drives' silence (10 cycles at 1 kHz;
the heartbeat and TPDO timeouts are 0.1 and 0.05 s)."""


def create_drives(
    p: Mapping[str, Any], leg: LegDescription, node_ids: Sequence[int],
    directions: Sequence[float], gears: Sequence[float], zero_pose: Sequence[float],
    interface: str, channel: str, simulate: bool, simulated_rotors: bool = True,
    clock: Callable[[], float] | None = None,
) -> tuple[cia402.Cia402Bus, cia402.SimulatedCia402Bus | None]:
    """The configured :class:`~.cia402.Cia402Bus` (NMT operational, PDOs mapped) and, with
    ``simulate_motors``, the simulated drives serving it (``simulated_rotors=False``: drives
    without a rotor of their own, moved by a hardware-in-the-loop plant). ``clock``: of the
    host's timeouts (default: monotonic time in which a host stall counts as at most
    :data:`HOST_STALL_STEP_S`, :class:`~qddleg_core.clock.HostActivityClock`).

    Raises:
        ValueError: bad parameters, or drives that do not answer the set-up (the node
            reports it and does not start).
    """
    from qddleg_core.devices.hardware_backend import rotor_side_inertia_kg_m2

    joints = joint_units(p, leg, node_ids, directions, gears, zero_pose)
    mode = str(p.get("cia402_mode", "cst"))
    if mode not in cia402.MODES:
        raise ValueError(f"cia402_mode must be one of {sorted(cia402.MODES)}, got {mode!r}")
    path = eds_path(str(p.get("cia402_eds", "elmo_gold_cia402.eds")))
    if not path.exists():
        raise ValueError(f"cia402_eds: no object dictionary at {path}")
    cycle_period_s = 1.0 / float(p.get("publish_rate_hz", 1000.0))
    simulator = None
    if simulate:
        silent_after = [float(v) for v in _two(p.get("sim_motor_silent_after_s", [0.0, 0.0]),
                                               "sim_motor_silent_after_s")]
        fault_after = [float(v) for v in _two(p.get("sim_cia402_fault_after_s", [0.0, 0.0]),
                                              "sim_cia402_fault_after_s")]
        drives = []
        for i, joint in enumerate(joints):
            drive = cia402.SimulatedCia402Drive(
                node_id=joint.node_id,
                counts_per_motor_rev=joint.counts_per_motor_rev,
                eds_path=path,
                inertia_kg_m2=rotor_side_inertia_kg_m2(leg, joint.joint, joint.gear_ratio),
                viscous_nm_s_per_rad=float(p.get("sim_motor_viscous_nm_s_per_rad", 1e-6)),
                coulomb_nm=float(p.get("sim_motor_coulomb_nm", 0.002)),
                silent_after_s=silent_after[i],
                fault_after_s=fault_after[i],
                rotor=simulated_rotors,
            )
            drives.append(drive)  # rotor at 0 counts: the zero pose
        simulator = cia402.SimulatedCia402Bus(
            open_bus(interface, channel), drives,
            threaded=bool(p.get("sim_motor_thread", False))).start()
    try:
        network = cia402.open_network(
            open_bus(interface, channel, int(p.get("can_bitrate", 1_000_000))))
    except Exception:
        if simulator is not None:
            simulator.stop()
        raise
    motors = cia402.Cia402Bus(
        network, joints,
        cycle_period_s=cycle_period_s,
        mode=mode,
        eds_path=path,
        heartbeat_period_s=float(p.get("cia402_heartbeat_period_s", 0.01)),
        heartbeat_timeout_s=float(p.get("cia402_heartbeat_timeout_s", 0.1)),
        pdo_timeout_s=float(p.get("cia402_pdo_timeout_s", 0.05)),
        max_missed_cycles=int(p.get("cia402_max_missed_cycles", 20)),
        fault_damping_kd=float(p.get("motor_fault_damping_kd", 0.5)),
        fault_damping_duration_s=float(p.get("motor_fault_damping_duration_s", 1.0)),
        # the host's own stalls are not the drives' silence (qddleg_core.clock)
        clock=clock if clock is not None else HostActivityClock(HOST_STALL_STEP_S),
    )
    try:
        motors.configure()
    except (DeviceError, ValueError) as error:
        motors.close()
        if simulator is not None:
            simulator.stop()
        raise ValueError(f"CiA 402 drives not set up: {error}") from error
    return motors, simulator
