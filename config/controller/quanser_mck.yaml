# Per-plant overlay on config/controller.yaml for quanser_mck (second --params-file;
# pure use: ControllerConfig.for_plant("quanser_mck")). Energy swing-up gains, a 1 %
# energy margin (link 2 goes slowly over the top instead of creeping toward it) and the
# seed-001 catch window, tuned in the graph-timing pure sim (200 Hz quantised samples,
# 1-3 ms transport each way, delay-compensated Kalman estimate) at 200, 500 and 1250 Hz.
controller:
  ros__parameters:
    energy_kp: 60.0
    energy_kd: 6.0
    energy_ke: 30.0
    energy_margin: 0.01
    catch_window: 'kourtikakis'
