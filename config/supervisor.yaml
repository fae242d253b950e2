# Supervisor node `supervisor` (pendubot_control/supervisor_node.py, docs/supervisor.md).
/**/supervisor:
  ros__parameters:
    plant: block1996_energy       # only for the default effort_limit
    effort_limit: 0.0             # N*m; 0 = plant u_max*input_gain*(1 + effort_margin)
    effort_margin: 0.05
    max_balance_error: 1.0        # rad, in balance mode
    stale_timeout: 0.15           # s, plant/status and controller/state (each at 25 Hz)
    max_command_age: 0.05         # s: the plant refuses a command answering an older sample
    require_controller_state: true
    startup_grace: 2.0            # s: staleness right after start blocks forwarding, no latch
    arm_on_start: true            # the demo; false = call supervisor/arm
    watchdog_rate: 25.0           # Hz: staleness checks and the enable heartbeat
    enable_lease: 0.1             # s: no enable for this long -> the plant applies zero
    status_rate: 25.0             # Hz; = watchdog_rate: sent on the watchdog tick
    # setpoints: [2.8, 3.4, 3.0]  # q1 values (rad, floats); unset = no cycling (`pendubot up --setpoints`)
    setpoint_branch: up
    cycle_period: 0.0             # s in balance per setpoint; 0 = only supervisor/cycle_setpoint
    setpoint_step: 0.0            # rad per step toward a new setpoint; 0 = jump
    setpoint_step_period: 0.5     # s
    thread_priority: 70           # SCHED_FIFO where permitted (docs/parameters.md); 0 = normal
