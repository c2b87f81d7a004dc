# Hardware-in-the-loop stand with CiA 402 drives (issue 15): as config/hardware_bridge_hil.yaml
# (same leg, plant, Net F/T, rail encoder and plan) except drive_families [cia402, cia402]:
# the hardware bridge's CiA 402 code path -- Cia402Bus (CANopen master: NMT, SDO set-up of the
# PDO mapping, SYNC, the CiA 402 state machine, heartbeat/EMCY/PDO-timeout latch) on the
# python-can virtual bus, cyclic synchronous torque with the bridge's drive law on the host --
# against the pybullet leg. The simulated Elmo Gold drives (canopen LocalNodes with
# config/elmo_gold_cia402.eds, no rotor of their own) apply their target torque to the
# simulated joints every physics step through the gear ratio, direction and zero offset.
# docs/hardware.md, "HIL".
#   qddleg jump --stand hil --hil-drives cia402
#   qddleg bringup hil --params hardware-bridge=hardware_bridge_hil_cia402.yaml
#   qddleg hardware-bridge --ros-args --params-file config/hardware_bridge_hil_cia402.yaml
hardware_bridge:
  ros__parameters:
    # --- common bridge parameters (shared with sim_bridge) ---
    backend: hil                   # hardware backend + pybullet plant behind its devices
    leg_description: leg_knee_extensor.yaml   # the plant and the kinematics (as the sim stand)
    publish_rate_hz: 1000.0        # /joint_states + /qddleg/wrench
    physics_rate_hz: 4000.0        # the plant: drive laws and physics at 4 kHz
    timing: lockstep               # lockstep: plant time is the clock (CI); realtime: the wall
    lockstep_timeout_s: 1.0
    command_timeout_s: 0.25        # controller silent this long past its trajectories -> damping
    damping_kd: 0.5                # damping gain after a timeout (N m s/rad)
    damping_duration_s: 1.0        # then zero torque
    gui: false
    diagnostics_rate_hz: 1.0
    realtime_priority: 50          # realtime: SCHED_FIFO of the stepping thread, as the sim bridge
    # --- hardware backend parameters (added by the hardware work) ---
    # CAN bus and MIT drives (docs/hardware.md; presets and sources in config/mit_motors.yaml)
    can_interface: virtual         # python-can virtual bus (no vcan needed)
    can_channel: qddleg_sim_hil_cia402
    can_bitrate: 1000000
    drive_families: [cia402, cia402] # CANopen CiA 402 drives (Elmo Gold) on both joints
    motor_models: [thesis_bldc, thesis_bldc]   # hip, knee
    motor_can_ids: [1, 2]
    motor_directions: [1.0, 1.0]   # +1/-1: drive rotation vs joint angle (CCW positive)
    gear_ratios: [0.0, 0.0]        # external gearbox; 0 = leg description (23.3594:1)
    joint_zero_at_stand_pose: true # the drives were zeroed with the leg standing
    joint_zero_positions_rad: [0.0, 0.0]   # else: joint angles at which the drives read 0
    motor_set_zero_on_start: false # send "set zero" at start (leg held in the zero pose!)
    motor_reply_timeout_s: 0.05    # MIT only (cia402: cia402_*_timeout_s)
    motor_reply_wait_s: 0.0        # wait for this cycle's replies (s); 0 = never block
    motor_fault_damping_kd: 0.5    # after a motor fault: joint damping (N m s/rad) ...
    motor_fault_damping_duration_s: 1.0   # ... for this long, then zero torque
    # CiA 402 drives (docs/hardware.md)
    cia402_mode: cst               # cst: host drive law -> target torque; csp: drive's own gains
    cia402_eds: elmo_gold_cia402.eds   # object dictionary (config/ or absolute path)
    cia402_encoders: [RMB20-abs-12bit, RMB20-abs-12bit]   # RLS RMB20 presets (counts/rev)
    cia402_counts_per_rev: [0, 0]  # explicit counts per motor revolution; 0 = the preset's
    cia402_rated_torque_nm: [0.0, 0.0]   # 0x6076 (per-mille unit); 0 = the motor's peak torque
    cia402_max_torque_permille: [0, 0]   # 0x6072; 0 = the motor's peak torque
    cia402_heartbeat_period_s: 0.01      # 0x1017 producer heartbeat time written to the drives
    cia402_heartbeat_timeout_s: 0.1      # heartbeat consumer timeout -> fault
    cia402_pdo_timeout_s: 0.05           # newest TPDO older than this -> fault
    cia402_max_missed_cycles: 20         # consecutive SYNCs with TPDOs missing -> fault
    cia402_tpdo_wait_s: 0.0005           # wait for this cycle's TPDOs (s)
    sim_cia402_fault_after_s: [0.0, 0.0] # fault injection (simulated CiA 402 drives)
    simulate_motors: true          # simulated CiA 402 drives in this process, moved by the plant
    sim_motor_thread: false        # hil: the drives are served within each cycle
    sim_motor_reply_format: cubemars   # MIT only
    sim_motor_viscous_nm_s_per_rad: 1.0e-6   # unused in hil (no rotor of their own)
    sim_motor_coulomb_nm: 0.002
    sim_motor_silent_after_s: [0.0, 0.0]
    sim_garbage_rate_hz: 0.0
    # ATI Net F/T (UDP RDT, port 49152; docs/hardware.md)
    netft_enabled: true
    netft_address: 127.0.0.1       # hil: the simulated box's address and ports are its own
    netft_port: 49152              # (ephemeral, replaced at start)
    netft_local_address: 127.0.0.1
    netft_counts_per_force: 1000000.0    # counts per N: cfgcpf / (N per scfgfu unit)
    netft_counts_per_torque: 1000000.0   # counts per N m: 1000 x cfgcpt when scfgtu is N-mm
    netft_calibration: check       # read the simulated box's netftapi2.xml and compare
    netft_http_port: 80            # the box's calibration page http://<box>/netftapi2.xml
    netft_http_timeout_s: 1.0
    netft_calibration_index: -1    # cfgcalsel the box must use (-1: not checked)
    netft_buffered: false          # realtime RDT (0x0002); true: buffered (0x0003)
    netft_sequence_window: 1000    # larger rdt_sequence jumps need 3 records to resync
    netft_start_retry_max_s: 1.0   # start request retried with backoff up to this
    netft_tare_samples: 1          # software tare: mean of this many records
    netft_rate_hz: 1000.0          # RDT output rate set on the sensor's web page
    netft_stale_timeout_s: 0.05
    netft_hardware_bias: false     # tare with the sensor's 0x0042 request (else software)
    netft_tare_on_start: false
    netft_rpy_rad: [0.0, 0.0, 0.0] # sensor axes in the ground frame (upright, x forward)
    netft_origin_m: [0.0, 0.0, 0.0]     # sensor origin in the ground frame
    contact_on_n: 2.0              # foot_contact diagnostic: the shared contact detector,
    contact_off_n: 1.0             # with the controller's thresholds
    contact_samples: 2
    # pybullet plant (as config/sim_bridge.yaml)
    lateral_friction: 1.0
    restitution: 0.0
    contact_stiffness_n_per_m: 0.0
    contact_damping_n_s_per_m: 0.0
    solver_iterations: 30
    reflected_inertia: true
    # simulated rail encoder (a real stand could have one; the thesis's does not say)
    rail_encoder: true             # false: the hardware backend's kinematic estimate
    rail_encoder_resolution_m: 1.0e-5
