# Per-plant overlay on config/controller.yaml for kourtikakis2014 (second --params-file;
# pure use: ControllerConfig.for_plant("kourtikakis2014")). A softer energy swing-up: the
# 1.41 N*m limit is only 3.3x the gravity torque, so a stiffer PD on link 1 and the default
# link-2 pump saturate and overshoot the first pass. A 3 % energy margin: when the first pass
# is missed, link 2 then goes over the top again within about a second (recovery with the
# first catch blocked: 10 of 12 runs, median 1.10 s; with the default 1 %: 4 of 12; 4 % failed
# the deterministic start at 500 and 1250 Hz).
# Chosen by the randomised-timing Monte Carlo of docs/controller.md (`pendubot bench timing`).
controller:
  ros__parameters:
    energy_kp: 15.0
    energy_kd: 10.0
    energy_pump: 100.0
    energy_margin: 0.03
