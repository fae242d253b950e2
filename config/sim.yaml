# Simulator node `sim` (pendubot_sim/sim_node.py, docs/sim.md).
/**/sim:
  ros__parameters:
    plant: block1996_energy       # config/plants/<name>.yaml; read-only
    step_rate: 0.0                # Hz, RK4 step; 0 = smallest multiple of publish_rate >= 1 kHz
    publish_rate: 0.0             # Hz; 0 = 1/plant.sample_period (what the rig publishes)
    publish_velocity: false       # the rig publishes no velocity
    command_timeout: 0.012        # s: zero torque when no effort_command for this long
    require_enable: true          # apply commands only under the supervisor's enable
    initial_state: [0.0, 0.0, 0.0, 0.0]   # hanging down
    publish_clock: false
    real_time_factor: 1.0         # != 1 needs publish_clock: true
    max_catchup: 0.05             # s
    inject_nan_at: -1.0           # s of sim time; < 0 = no fault injection
    status_rate: 25.0             # Hz, plant/status
    diagnostics_period: 1.0       # s
    model_backend: python         # the RK4 step; auto = compiled by numba where installed
    publish_robot_description: true   # the URDF on robot_description (docs/description.md)
    thread_priority: 80           # SCHED_FIFO where permitted (docs/parameters.md); 0 = normal
