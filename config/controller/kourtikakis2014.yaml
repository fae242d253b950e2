# Per-plant overlay on config/controller.yaml for kourtikakis2014 (second --params-file;
# pure use: ControllerConfig.for_plant("kourtikakis2014")). A softer energy swing-up: the
# 1.41 N*m limit is only 3.3x the gravity torque, so a stiffer PD on link 1 and the default
# link-2 pump saturate and overshoot the first pass. Chosen by the randomised-timing Monte
# Carlo of docs/controller.md (24 of 24 runs at 200/500/1250 Hz, from +-0.02 rad offsets,
# 0.5-3 ms transport + exponential jitter, 1 % dropped samples).
controller:
  ros__parameters:
    energy_kp: 15.0
    energy_kd: 10.0
    energy_pump: 100.0
