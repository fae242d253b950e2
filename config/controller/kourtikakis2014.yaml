# Per-plant overlay on config/controller.yaml for kourtikakis2014 (second --params-file;
# pure use: ControllerConfig.for_plant("kourtikakis2014")). Softer energy swing-up (the
# 1.41 N*m limit is only 3.3x the gravity torque) and the seed-001 catch window, tuned in
# the pure sim to reach the top within 5 s at 200, 500 and 1250 Hz.
controller:
  ros__parameters:
    energy_kp: 15.0
    energy_kd: 10.0
    energy_ke: 10.0
    catch_window: 'kourtikakis'
