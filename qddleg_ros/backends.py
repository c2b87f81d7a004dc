"""Backend registry of the leg bridge node: which LegBackend each ``backend`` value builds.

Each backend has (1) the extra ROS parameters it needs, declared by the bridge node on top of
the common ones, and (2) a factory ``"module:function"`` with the signature
``create_backend(parameters: Mapping[str, Any], leg: LegDescription) -> LegBackend`` where
``parameters`` maps every declared parameter name of the node to its value. Modules are
imported lazily, so the hardware backend never loads pybullet and vice versa.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from qddleg_core.backend import LegBackend
from qddleg_core.leg import LegDescription
from qddleg_ros.node_support import ParameterSpec

# --- pybullet (owned by the simulation work) ----------------------------------------------
PYBULLET_PARAMETERS: list[ParameterSpec] = [
    ParameterSpec("lateral_friction", 1.0, "foot-ground Coulomb friction coefficient", 0.0, 10.0,
                  read_only=True),
    ParameterSpec("restitution", 0.0, "foot-ground coefficient of restitution", 0.0, 1.0,
                  read_only=True),
    ParameterSpec("contact_stiffness_n_per_m", 0.0,
                  "foot-ground contact stiffness (N/m); 0 = pybullet's rigid contact", 0.0, 1e9,
                  read_only=True),
    ParameterSpec("contact_damping_n_s_per_m", 0.0,
                  "foot-ground contact damping (N s/m), used with a stiffness > 0", 0.0, 1e7,
                  read_only=True),
    ParameterSpec("solver_iterations", 30, "pybullet constraint-solver iterations per step",
                  1, 1000, read_only=True),
    ParameterSpec("reflected_inertia", True,
                  "model each actuator's reflected rotor inertia GR^2 J (rotor links)",
                  read_only=True),
]
# --- fake (in-memory model for tests) -----------------------------------------------------
FAKE_PARAMETERS: list[ParameterSpec] = [
    ParameterSpec("fake_hold_rail", True,
                  "fake backend: hold the rail at the stand height (else free fall)",
                  read_only=True),
]
# --- hardware (owned by the hardware work) ------------------------------------------------
HARDWARE_PARAMETERS: list[ParameterSpec] = [
    # CAN bus and drives (qddleg_core.devices.can_driver; presets in config/mit_motors.yaml)
    ParameterSpec("can_interface", "socketcan",
                  "python-can interface: socketcan on the stand, virtual for simulated motors "
                  "(multicast interfaces are refused)", read_only=True),
    ParameterSpec("can_channel", "can0", "CAN channel (virtual: any name)", read_only=True),
    ParameterSpec("can_bitrate", 1000000, "CAN bit rate (bit/s; SocketCAN sets it in ip link)",
                  10000, 1000000, read_only=True),
    ParameterSpec("drive_families", ["mit", "mit"],
                  "drive family per joint (hip, knee): mit (MIT mini-cheetah protocol) or "
                  "cia402 (CANopen CiA 402, e.g. Elmo Gold); one family for both joints",
                  read_only=True),
    ParameterSpec("motor_models", ["thesis_bldc", "thesis_bldc"],
                  "MIT range preset per drive (hip, knee) from config/mit_motors.yaml",
                  read_only=True),
    ParameterSpec("motor_can_ids", [1, 2], "CAN id per drive (hip, knee)", 0, 2047,
                  read_only=True),
    ParameterSpec("motor_directions", [1.0, 1.0],
                  "+1/-1 per joint: sign between drive and joint rotation", -1.0, 1.0,
                  read_only=True),
    ParameterSpec("gear_ratios", [0.0, 0.0],
                  "external gear ratio per joint (motor turns per joint turn); 0 = the leg "
                  "description's gear ratio", 0.0, 1000.0, read_only=True),
    ParameterSpec("joint_zero_at_stand_pose", True,
                  "the drives read zero with the leg in its standing pose (else at "
                  "joint_zero_positions_rad)", read_only=True),
    ParameterSpec("joint_zero_positions_rad", [0.0, 0.0],
                  "zero offset: joint angle (rad) at which each drive reads zero",
                  -10.0, 10.0, read_only=True),
    ParameterSpec("motor_set_zero_on_start", False,
                  "send 'set zero' to the drives at start (the leg must be in the zero pose)",
                  read_only=True),
    ParameterSpec("motor_reply_timeout_s", 0.05,
                  "a drive silent this long trips the motor fault (s)", 0.002, 10.0,
                  read_only=True),
    ParameterSpec("motor_fault_damping_kd", 0.5,
                  "joint damping commanded to every drive after a motor fault (N m s/rad)",
                  0.0, 100.0, read_only=True),
    ParameterSpec("motor_reply_wait_s", 0.0,
                  "wait at most this long each cycle for the drives' replies to this cycle's "
                  "commands (s; 0 = never block, replies are read one cycle later)", 0.0, 0.001,
                  read_only=True),
    ParameterSpec("motor_fault_damping_duration_s", 1.0,
                  "damping time after a motor fault before zero torque (s)", 0.0, 3600.0,
                  read_only=True),
    # CiA 402 drives (drive_families cia402; qddleg_core.devices.cia402, docs/hardware.md)
    ParameterSpec("cia402_mode", "cst",
                  "cst: cyclic synchronous torque, the bridge's drive law on the host "
                  "(target torque); csp: cyclic synchronous position with the drive's own "
                  "gains (the setpoint's gains are not used)", choices=("cst", "csp"),
                  read_only=True),
    ParameterSpec("cia402_eds", "elmo_gold_cia402.eds",
                  "object dictionary of the drives (file in config/ or absolute path)",
                  read_only=True),
    ParameterSpec("cia402_encoders", ["RMB20-abs-12bit", "RMB20-abs-12bit"],
                  "encoder preset per drive (RMB20-abs-10bit..13bit, RMB20-inc-320..2048)",
                  read_only=True),
    ParameterSpec("cia402_counts_per_rev", [0, 0],
                  "encoder counts per motor revolution per drive; 0 = the preset's", 0,
                  1 << 30, read_only=True),
    ParameterSpec("cia402_rated_torque_nm", [0.0, 0.0],
                  "motor rated torque per drive (N m, written to 0x6076; the unit of the "
                  "per-mille torques); 0 = the motor's peak torque", 0.0, 1000.0,
                  read_only=True),
    ParameterSpec("cia402_max_torque_permille", [0, 0],
                  "torque limit 0x6072 per drive (per mille of rated); 0 = the motor's peak",
                  0, 32767, read_only=True),
    ParameterSpec("cia402_heartbeat_period_s", 0.01,
                  "producer heartbeat time written to each drive's 0x1017 (s)", 0.001, 65.0,
                  read_only=True),
    ParameterSpec("cia402_heartbeat_timeout_s", 0.1,
                  "heartbeat consumer: a drive silent this long trips the fault (s)", 0.002,
                  10.0, read_only=True),
    ParameterSpec("cia402_pdo_timeout_s", 0.05,
                  "a drive whose newest TPDO is older than this trips the fault (s)", 0.002,
                  10.0, read_only=True),
    ParameterSpec("cia402_max_missed_cycles", 20,
                  "SYNC overrun: this many consecutive cycles without every TPDO trip the "
                  "fault (0 = off)", 0, 100000, read_only=True),
    ParameterSpec("cia402_tpdo_wait_s", 0.0005,
                  "wait at most this long each cycle for the TPDOs answering this cycle's "
                  "SYNC (s)", 0.0, 0.001, read_only=True),
    ParameterSpec("sim_cia402_fault_after_s", [0.0, 0.0],
                  "fault injection: a simulated CiA 402 drive enters FAULT with an EMCY this "
                  "long after its first SYNC (s; 0 = never)", 0.0, 1e6, read_only=True),
    # simulated drives in the bridge's own process (python-can virtual bus)
    ParameterSpec("simulate_motors", False,
                  "serve simulated MIT drives on the virtual bus in this process",
                  read_only=True),
    ParameterSpec("sim_motor_thread", False,
                  "simulated drives answer from their own thread (asynchronous, like a real "
                  "bus) instead of being served synchronously within each bridge cycle",
                  read_only=True),
    ParameterSpec("sim_motor_reply_format", "cubemars",
                  "simulated drive reply: cubemars (8 bytes) or classic (6 bytes)",
                  choices=("cubemars", "classic"), read_only=True),
    ParameterSpec("sim_motor_viscous_nm_s_per_rad", 1e-6,
                  "simulated rotor viscous friction (N m s/rad, motor side)", 0.0, 1.0,
                  read_only=True),
    ParameterSpec("sim_motor_coulomb_nm", 0.002,
                  "simulated rotor Coulomb friction and stiction (N m, motor side; holds the "
                  "rotor against the half-LSB offset of a zero-torque command)", 0.0, 1.0,
                  read_only=True),
    ParameterSpec("sim_motor_silent_after_s", [0.0, 0.0],
                  "fault injection: a simulated drive stops replying this long after its "
                  "first frame (s; 0 = never)", 0.0, 1e6, read_only=True),
    ParameterSpec("sim_garbage_rate_hz", 0.0,
                  "fault injection: malformed/unknown frames per second on the simulated bus",
                  0.0, 10000.0, read_only=True),
    # ATI Net F/T (qddleg_core.devices.netft)
    ParameterSpec("netft_enabled", True, "read an ATI Net F/T (else the wrench is zero)",
                  read_only=True),
    ParameterSpec("netft_address", "127.0.0.1",
                  "sensor IP (ATI default 192.168.1.1; 127.0.0.1 for qddleg fake-netft)",
                  read_only=True),
    ParameterSpec("netft_port", 49152, "sensor RDT UDP port", 1, 65535, read_only=True),
    ParameterSpec("netft_local_address", "127.0.0.1",
                  "local address the RDT socket binds (the NIC facing the sensor)",
                  read_only=True),
    ParameterSpec("netft_counts_per_force", 1000000.0,
                  "counts per N (netftapi2.xml cfgcpf is per scfgfu: divide it by the N per "
                  "unit, e.g. cfgcpf / 4.448 for lbf)", 1.0, 1e12, read_only=True),
    ParameterSpec("netft_counts_per_torque", 1000000.0,
                  "counts per N m (netftapi2.xml cfgcpt is per scfgtu: with N-mm it is "
                  "1000 x cfgcpt, not cfgcpt)", 1.0, 1e12, read_only=True),
    ParameterSpec("netft_calibration", "parameters",
                  "parameters: convert with the counts above; check: read the box's "
                  "netftapi2.xml and refuse to start when counts, rate or calibration index "
                  "differ; sensor: take the box's counts (converted to N, N m)",
                  choices=("parameters", "check", "sensor"), read_only=True),
    ParameterSpec("netft_http_port", 80, "the box's HTTP port (calibration page)", 1, 65535,
                  read_only=True),
    ParameterSpec("netft_http_timeout_s", 1.0, "calibration page read timeout (s)", 0.01,
                  30.0, read_only=True),
    ParameterSpec("netft_calibration_index", -1,
                  "the calibration the box must use (cfgcalsel, 0-based; -1: not checked)",
                  -1, 15, read_only=True),
    ParameterSpec("netft_buffered", False,
                  "buffered RDT (0x0003: comrdtbsiz records per datagram) instead of realtime",
                  read_only=True),
    ParameterSpec("netft_sequence_window", 1000,
                  "rdt_sequence jumps beyond this many records are rejected until 3 "
                  "consecutive records confirm a restarted sequence", 1, 1000000,
                  read_only=True),
    ParameterSpec("netft_start_retry_max_s", 1.0,
                  "start request retried after netft_stale_timeout_s without records, the "
                  "delay doubling up to this (s)", 0.001, 60.0, read_only=True),
    ParameterSpec("netft_tare_samples", 1,
                  "a software tare averages this many records (1: the newest)", 1, 100000,
                  read_only=True),
    ParameterSpec("netft_rate_hz", 1000.0,
                  "RDT output rate configured on the sensor (Hz; set on its web page); the "
                  "measured rate is reported beside it", 1.0, 10000.0, read_only=True),
    ParameterSpec("netft_stale_timeout_s", 0.05,
                  "no record for this long flags the stream stale (s)", 0.001, 10.0,
                  read_only=True),
    ParameterSpec("netft_hardware_bias", False,
                  "tare with the sensor's 0x0042 bias request instead of a software bias",
                  read_only=True),
    ParameterSpec("netft_tare_on_start", False, "tare the sensor at the first sample",
                  read_only=True),
    ParameterSpec("netft_rpy_rad", [0.0, 0.0, 0.0],
                  "sensor axes in the ground frame (roll, pitch, yaw; rad)", -7.0, 7.0,
                  read_only=True),
    ParameterSpec("netft_origin_m", [0.0, 0.0, 0.0],
                  "sensor origin in the ground frame (m)", -10.0, 10.0, read_only=True),
    ParameterSpec("contact_on_n", 2.0,
                  "foot_contact diagnostic: the shared contact detector's on threshold, "
                  "as the controller's (N)", 0.0, 1e4, read_only=True),
    ParameterSpec("contact_off_n", 1.0,
                  "its off threshold (N), below contact_on_n", 0.0, 1e4, read_only=True),
    ParameterSpec("contact_samples", 2, "consecutive samples a change needs", 1, 1000,
                  read_only=True),
]

# --- hil (hardware-in-the-loop: the hardware backend with the pybullet stand behind its
# simulated drives and Net F/T; qddleg_core/simulation/hil.py) ----------------------------
HIL_PARAMETERS: list[ParameterSpec] = HARDWARE_PARAMETERS + PYBULLET_PARAMETERS + [
    ParameterSpec("rail_encoder", True,
                  "hil: a simulated rail encoder reports the carriage height (else the "
                  "hardware backend's kinematic estimate, not valid in flight)", read_only=True),
    ParameterSpec("rail_encoder_resolution_m", 1e-5,
                  "hil: resolution of the simulated rail encoder (m; 0 = exact)", 0.0, 0.01,
                  read_only=True),
]

BACKEND_PARAMETERS: dict[str, list[ParameterSpec]] = {
    "pybullet": PYBULLET_PARAMETERS,
    "fake": FAKE_PARAMETERS,
    "hardware": HARDWARE_PARAMETERS,
    "hil": HIL_PARAMETERS,
}

BACKEND_FACTORIES: dict[str, str] = {
    "pybullet": "qddleg_core.simulation.pybullet_backend:create_backend",
    "fake": "qddleg_core.fake_backend:create_backend",
    "hardware": "qddleg_core.devices.hardware_backend:create_backend",
    "hil": "qddleg_core.simulation.hil:create_backend",
}


def make_backend(kind: str, parameters: Mapping[str, Any], leg: LegDescription) -> LegBackend:
    """Build the backend ``kind`` from the node's parameter values and the leg description."""
    if kind not in BACKEND_FACTORIES:
        raise ValueError(f"unknown backend {kind!r}; known: {sorted(BACKEND_FACTORIES)}")
    module_name, function_name = BACKEND_FACTORIES[kind].split(":")
    module = importlib.import_module(module_name)
    backend: LegBackend = getattr(module, function_name)(parameters, leg)
    return backend
