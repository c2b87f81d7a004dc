# Joint controller, the supervisor (`qddleg controller --ros-args --params-file
# config/controller.yaml`). Gains are [hip, knee]; SI units. The controller owns every gain:
# they travel with its setpoints (the bridge has none). See docs/controller.md.
controller:
  ros__parameters:
    leg_description: leg_knee_extensor.yaml   # must be the bridge's leg description
    command_mode: impedance     # impedance: trajectories executed by the bridge | effort: the
                                # controller closes the PD per joint state (lockstep only)
    timing: realtime            # realtime | lockstep (bringup sets the bridge's timing here)
    heartbeat_rate_hz: 50.0     # realtime: keeps the bridge's hold alive (its timeout 0.25 s)
    executor: auto              # auto = events (rclpy.experimental.EventsExecutor)
    realtime_priority: 20       # SCHED_FIFO of the executor and middleware threads, below the
                                # bridge's (0 = normal scheduling; not permitted -> a warning):
                                # the supervisor is not queued behind the optimiser or other work
    state_timeout_s: 0.25       # no joint state for this long (while the controller runs on
                                # time): bridge lost -> damping, latched until enable
    auto_enable: true           # enable at the first joint state where enabling is allowed
    use_wrench: true            # contact from /qddleg/wrench (else kinematics)
    rail_is_measured: true      # simulation; bringup sets false for the hardware set
    kp: [30.0, 30.0]            # stance: idle, crouch, push-off, stand (N m/rad)
    kd: [0.5, 0.5]              # (N m s/rad)
    flight_kp: [5.0, 3.0]       # flight retraction: low, the unloaded leg's inertia is tiny
    flight_kd: [0.03, 0.02]
    landing_kp: [8.0, 8.0]      # landing: compliant
    landing_kd: [0.4, 0.4]
    damping_kd: [0.05, 0.05]    # stop / fault damping
    move_speed_rad_s: 2.0       # peak speed of the slow moves (idle, crouch)
    settle_time_s: 0.2
    retract_time_s: 0.08        # retraction to the landing pose after the plan's end
    trajectory_lead_s: 0.1      # the jump trajectory starts 0.1 s after the newest state: it
                                # is built (~10 ms) and delivered before (late ones start whole)
    contact_on_n: 2.0           # the shared contact detector (the force logger's too)
    contact_off_n: 1.0
    contact_samples: 2
    touchdown_clearance_m: 0.003
    plan_torque_tolerance: 0.005
    # hopping: /qddleg/hop (std_srvs/Trigger), `qddleg hop` (docs/controller.md "Hopping")
    hop_strategy: impedance     # impedance: the stability study's impedance-plus-thrust law
                                # (thesis ch. 3) | optimised: the plan's push-off every hop
    hop_count: 20               # hops (take-offs) per request; then land and stand
    hop_apex_m: 0.3             # commanded apex of the carriage (m)
    hop_height_m: 0.2           # hip height of the pose the hopping PD holds, every phase (m)
    hop_kp: [30.0, 30.0]        # hopping stance stiffness (N m/rad): the leg's spring
    hop_kd: [0.05, 0.05]        # hopping stance damping (N m s/rad)
    hop_thrust_n: 0.0           # decompression thrust (N, through J^T at the bottom pose);
                                # 0 = energy estimate; `qddleg hop` sets the shot stand's value
    hop_apex_gain_n_per_m: 300.0  # thrust += gain (apex - previous apex); 0 = the plain law
    hop_thrust_max_n: 60.0      # thrust bound (N)
    hop_thrust_adapt_n_per_m: 200.0  # hop_thrust_n 0: the estimate's trim += this * apex error
    hop_start_apex_m: 0.0       # first hop's aim (m; 0 = hop_apex_m): a perturbed start
    hop_kick_every: 0           # every this many hops the thrust +-hop_kick_thrust_n (0 = off)
    hop_kick_thrust_n: 10.0     # the kick (N): perturbations on both sides for the return map
