# Per-plant overlay on config/controller.yaml for quanser_mck (second --params-file;
# pure use: ControllerConfig.for_plant("quanser_mck")). Energy swing-up gains and the
# cost-to-go catch tuned in the pure sim (RK4, ZOH, 4000-count quantisation, Kalman
# estimator from positions) to reach the top within 5 s at 200, 500 and 1250 Hz.
controller:
  ros__parameters:
    energy_kp: 60.0
    energy_kd: 6.0
    energy_ke: 30.0
    catch_window: 'lqr'
    catch_level: 1.0
