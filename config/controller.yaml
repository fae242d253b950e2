/**/controller:
  ros__parameters:
    plant: 'block1996_energy'
    rate: 500.0
    model_backend: 'python'   # the RK4 step; auto = compiled by numba where installed
    trigger: 'sample'
    fill_in: true
    state_rate: 25.0
    start_mode: 'swingup'
    target: 'top'
    setpoint_q1: .nan
    setpoint_branch: 'up'
    setpoint_margin: 0.35
    setpoint_slew: 0.0
    estimator: 'kalman'
    kalman_accel_noise: 1.0
    kalman_model_error: 0.3
    kalman_bias_noise: 0.0
    kalman_use_model: true
    velocity_noise: 0.0
    delay_compensation: true
    measurement_delay: 0.0
    input_delay: 0.002
    command_latency: 0.0
    max_prediction: 0.1
    prediction_step: 0.002
    model_adapt: true
    model_adapt_after: 1.0
    model_adapt_period: 1.0
    model_adapt_threshold: 0.05
    model_adapt_bound: 0.5
    model_adapt_friction: false
    model_adapt_balance: true
    adapted_model_error: 0.1
    swingup_method: 'energy'
    pfl_top_kp: 150.0
    pfl_top_kd: 21.7
    pfl_mid_kp: 32.0
    pfl_mid_kd: 4.85
    pfl_mid_amplitude: 1.4
    pfl_mid_frequency: 5.0
    kick_duration: 0.4
    kick_amplitude: 0.0
    pfl_aim: true
    pfl_energy_ke: 0.0
    energy_kp: 60.0
    energy_kd: 8.0
    energy_ke: 0.0
    energy_margin: 0.01
    energy_pump: 200.0
    energy_mid_pump: 150.0
    energy_pump_velocity: 1.0
    energy_brake: 0.5
    energy_adapt: 1.0
    energy_stall_boost: 1.0
    energy_whirl: 0.0
    energy_held_angle: 0.3
    trajectory_file: ''
    trajectory_time: 1.5
    trajectory_knots: 30
    trajectory_Q: [10.0, 10.0, 1.0, 1.0]
    trajectory_R: 100.0
    trajectory_model_error: 0.1
    trajectory_rho: 10.0
    noncollocated_kp: 100.0
    noncollocated_kd: 16.0
    noncollocated_amplitude: 0.4
    noncollocated_margin: 0.0
    noncollocated_ke: 2.0
    catch_window: 'lqr'
    catch_level: 6.0
    catch_angle: 0.6
    catch_velocity: 3.0
    catch_window_mid: 'kourtikakis'
    catch_q1: 0.1
    catch_q2: 0.2
    catch_rollout: 0.4
    catch_u_fraction: 0.9
    fall_q1: 1.0
    fall_q2: 1.0
    dither_amplitude: 0.0
    dither_frequency: 40.0
    dither_gate: 0.0
    friction_compensation: 1.0
    friction_compensation_velocity: 0.05
    disturbance_compensation: 0.0
    disturbance_limit: 0.1
    balance_method: 'lqrd'
    balance_bandwidth: .nan
    balance_Q: [1.0, 1.0, 0.5, 0.0]
    balance_R: .nan
    balance_sampling_ratio: 20.0
    balance_poles_real: [-7.5, -7.5, -8.5, -8.0]
    balance_poles_imag: [2.0, -2.0, 0.0, 0.0]
    balance_K: [0.0, 0.0, 0.0, 0.0]
    balance_K_convention: 'project'
    observer_pole_factor: 3.0
    observer_poles_real: [0.0, 0.0, 0.0, 0.0]
    observer_poles_imag: [0.0, 0.0, 0.0, 0.0]
    compensator_pole_factor: 2.0
    compensator_delay: 0.0035
    compensator_poles_real: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    compensator_poles_imag: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    suboptimal_Q: [8.0, 11.5, 5.0, 5.0]
    suboptimal_R: 2.5
    suboptimal_kE: 49.8
    suboptimal_variant: 'paper'
    suboptimal_linear_limit: .nan
    suboptimal_power_limit: 19.0
    excitation_type: 'step'
    excitation_amplitude: .nan
    excitation_frequency: 7.7
    chirp_f0: 0.2
    chirp_f1: 5.0
    chirp_duration: 20.0
    thread_priority: 60
