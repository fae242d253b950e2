# Per-plant overlay on config/controller.yaml for kourtikakis2014 (second --params-file;
# pure use: ControllerConfig.for_plant("kourtikakis2014")).
# A softer energy swing-up (energy_kp, energy_kd, energy_pump): the 1.41 N*m limit is only
# 3.3x the gravity torque, so the default PD on link 1 and link-2 pump saturate and overshoot
# the first pass.
# energy_margin 0.03 (default 0.01): after a missed first pass link 2 comes over the top again
# within about a second; 1 % recovers less often, 4 % misses the start from rest at 500 and
# 1250 Hz (`pendubot bench timing`).
# energy_held_angle 0.4 (default 0.3): on a plant near singular (theta3 +25 %) link 1 answers
# link 2's swing by 0.3-0.4 rad at its apexes, so with 0.3 the pump left its link-2 regulation
# and the energy target stopped adapting there, with link 2's apexes 0.2-0.7 rad short of
# upright for seconds (figures: docs/controller.md, docs/benchmarks.md).
# model_adapt_threshold 0.01 (default 0.05): theta3^2 / (theta1 theta2) is 0.62 here, 0.97
# at theta3 +25 %, where det D = theta1 theta2 - theta3^2 moves 30 x as much as theta1: the
# fits after the first adoption refine theta by 1-3 %, which is 30-90 % of det D, and the
# default threshold would ignore them (figures: docs/controller.md "Online
# re-identification").
/**/controller:
  ros__parameters:
    energy_kp: 15.0
    energy_kd: 10.0
    energy_pump: 100.0
    energy_margin: 0.03
    energy_held_angle: 0.4
    model_adapt_threshold: 0.01
