# Defaults of the chapter-2 design studies (`qddleg design sweep|aor|gear-ratio`).
# Every value can be overridden on the command line; see docs/design_chapter2.md.
design:
  sweep:
    # Thesis section 2.1.3 / Figure 2.2: 10 x 10 over 6.2-9.7 N m and 23-37 rad/s.
    tau_min_nm: 6.2
    tau_max_nm: 9.7
    tau_count: 10
    omega_min_rad_s: 23.0
    omega_max_rad_s: 37.0
    omega_count: 10
    rows_per_chain: 1        # grid rows per warm-start chain (fixes the results)
    workers: 0               # local worker processes; 0 = every core
    model: knee_extensor     # or detailed_leg (box limits on the realistic leg)
    solver: ipopt            # knee extensor's warm solver: ipopt | fast | sqp | reduced_ipm
  aor:
    # Thesis Figure 2.3: "a typical motor's speed-torque curve scaled by gear ratio of 23:1".
    motor: thesis_knee_bldc
    gear_ratio: 23.3594
    subdivisions: 8          # resampled points per node segment of each trajectory
    fraction_gear_ratios: [5, 10, 15, 20, 23.3594, 25, 30, 35, 40]
  gear_ratio:
    leg: leg.yaml            # the realistic stand (link masses, rotor inertia)
    gear_ratio_min: 5.0
    gear_ratio_max: 40.0
    gear_ratio_count: 15
    contact_stiffness_n_per_m: 2.0e4   # rubber foot on the force plate (assumed)
    reference_speed_m_s: 2.0           # fixed touch-down speed for the GR-only comparison
    height_fraction: 0.95              # selection: >= 95 % of the best jump, least impact
