# Lifecycle driver node `driver` (pendubot_driver/driver_node.py, docs/driver.md); every default.
# Generated: .venv/bin/python -m pendubot_common.params yaml pendubot_driver.driver_node:PARAMETERS
# port, plant and sample_rate are normally given on the command line (pendubot up --device).
/**/driver:
  ros__parameters:
    port: '/dev/ttyACM0'
    baud: 1000000
    sample_rate: 1000
    watchdog_timeout: 0.05
    counts_per_rev: [8192, 4096]
    joint_sign: [1, 1]
    zero_pose: [0.0, 0.0]
    kt: 0.141
    ka: 1.25
    v_limit: 10.0
    command_timeout: 0.012
    require_enable: true
    status_rate: 25.0
    plant: ''
    auto_activate: false
    auto_rezero: false
    rest_time: 1.0
    rest_tolerance: 2
    link_timeout: 0.25
    reconnect_period: 0.5
    handshake_timeout: 1.0
    reenable_after_trip: true
    ping_period: 1.0
    diagnostics_period: 1.0
    publish_robot_description: true
    thread_priority: 70           # SCHED_FIFO where permitted (docs/parameters.md); 0 = normal
