# Knee-extensor jump optimiser (thesis section 2.1.3); `qddleg optimiser --ros-args
# --params-file config/optimiser.yaml`, and KneeExtensorConfig.load(). SI units.
# Bounds the thesis leaves unstated (crouch, extension margin, stance time) are explained in
# docs/optimiser.md.
optimiser:
  ros__parameters:
    model: knee_extensor        # knee_extensor (the box below) | detailed_leg (leg_description's
                                # link masses, rotor inertia and motor line)
    leg_description: ""         # detailed_leg: '' = config/leg.yaml (the bridge's and controller's)
    solver: ipopt               # ipopt (reference) | fast | sqp | reduced_ipm (warm solves on the
                                # reduced NLP, ~5x faster; docs/optimiser.md "Solver choice")
    dense_torque_bound: false   # true: the knee-torque bound also between the nodes (ipopt or
                                # fast, knee_extensor only; ~3x slower solves)
    target_apex_m: 0.0          # 0 = maximise the apex; > 0 = jump to this apex (m) with the
                                # least Joule heat (docs/optimiser.md "Jump to a height")
    body_mass_kg: 0.66          # lumped mass M on the rail (thesis 2.1.3)
    link_length_m: 0.12         # thigh = shank length l (thesis 2.1.3)
    tau_max: 9.7                # knee/hip effective (after-gear) torque limit, N m
    omega_max: 37.0             # knee/hip effective (after-gear) speed limit, rad/s
    node_count: 50              # N sampling nodes
    hip_position_min_rad: -3.141592653589793
    hip_position_max_rad: 0.0
    knee_position_min_rad: 0.15   # take-off extension margin from the straight-leg singularity
    knee_position_max_rad: 2.9    # folded-knee joint limit
    crouch_min_height_m: 0.05     # deepest crouch: lowest hip height allowed (m)
    stance_time_min_s: 0.01
    stance_time_max_s: 1.0
    solver_tolerance: 1.0e-8      # IPOPT tol
    max_iterations: 300           # IPOPT max_iter
    warm_start_limit_ratio: 1.25  # warm-start only from limits within this factor (1: cold)
