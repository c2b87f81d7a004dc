# qddleg force_logger: rosbag2 recorder and live jump metrics (docs/force_logger.md).
force_logger:
  ros__parameters:
    topics:                     # relative: resolved in the logger's namespace
      - qddleg/wrench
      - joint_states
      - qddleg/joint_trajectory
      - qddleg/controller_heartbeat
      - qddleg/jump_plan
      - qddleg/jump_plan_info
      - qddleg/controller_state
      - diagnostics
    output_dir: bags            # a folder qddleg_<UTC time>Z/ is created in it per recording
    storage: mcap               # mcap | sqlite3
    split_size_mb: 0.0          # 0: no split by size
    split_duration_s: 0.0       # 0: no split by duration
    autostart: true             # false: wait for /qddleg/record/start
    queue_depth: 200000         # messages buffered for the writer thread (about 60 s at 3 kHz)
    subscription_depth: 10000   # per-topic history: 10 s at 1 kHz of executor lag
    flush_period_s: 1.0         # MCAP chunk close / sqlite3 commit period: kill -9 loses <= this
    graph_poll_s: 0.5           # poll for publishers of topics whose type is not known yet
    diagnostics_period_s: 1.0
    # contact detector (hysteresis) for the jump metrics; standing weight of config/leg.yaml ~ 6.5 N
    contact_on_n: 2.0
    contact_off_n: 1.0
    contact_samples: 2          # the controller's detector uses the same thresholds
    push_on_n: 10.0
    min_flight_s: 0.01
