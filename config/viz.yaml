# qddleg viz: the live view, a Foxglove WebSocket server (README "Live view", docs/viz.md).
viz:
  ros__parameters:
    address: 127.0.0.1          # bind address (127.0.0.1: this machine only)
    port: 8765                  # Foxglove's default: "Open connection" -> ws://127.0.0.1:8765
    leg_description: ""         # link lengths of the transforms; '' = leg.yaml (bringup passes --leg)
    transform_rate_hz: 60.0     # /tf and the ground-force arrow, per second of joint-state stamps
    stream_rate_hz: 250.0       # /joint_states, /qddleg/wrench, /qddleg/viz/tracking sent per second
    force_arrow_m_per_n: 0.005  # arrow length per newton: 100 N draws 0.5 m
    diagnostics_rate_hz: 1.0
