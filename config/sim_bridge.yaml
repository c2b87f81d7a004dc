# Leg bridge on the pybullet test stand (`qddleg sim-bridge --ros-args --params-file
# config/sim_bridge.yaml`). SI units. See docs/simulation.md for topics, timing and choices.
sim_bridge:
  ros__parameters:
    backend: pybullet              # pybullet | fake (in-memory, for tests) | hardware
    leg_description: leg_knee_extensor.yaml   # same record as the controller's (config/)
    publish_rate_hz: 1000.0        # /joint_states + /qddleg/wrench
    physics_rate_hz: 4000.0        # physics and torque law (thesis control rate)
    timing: realtime               # realtime | lockstep
    lockstep_timeout_s: 1.0        # lockstep: wall time waited for the controller; then it is lost
    command_timeout_s: 0.25        # controller silent this long past its trajectories -> damping
    damping_kd: 0.5                # damping gain after a timeout (N m s/rad)
    damping_duration_s: 1.0        # then zero torque
    gui: false                     # pybullet GUI for a person to watch (needs a display)
    diagnostics_rate_hz: 1.0
    realtime_priority: 50          # realtime: SCHED_FIFO priority of the stepping thread (0 = off;
                                   # without it p99 jitter is ~10 ms on the loaded 2-core machine);
                                   # the executor and middleware threads run at 40
    # pybullet backend
    lateral_friction: 1.0          # foot-ground Coulomb friction
    restitution: 0.0               # plastic impacts
    contact_stiffness_n_per_m: 0.0 # 0 = pybullet's rigid contact
    contact_damping_n_s_per_m: 0.0
    solver_iterations: 30          # pybullet default 50; 30 converges the rotor gears
    reflected_inertia: true        # rotor links carrying GR^2 J on each actuated joint
