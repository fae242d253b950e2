# Per-plant overlay on config/controller.yaml for quanser_mck (second --params-file;
# pure use: ControllerConfig.for_plant("quanser_mck")).
# energy_kd 6 (default 8): less PD damping on link 1, the rig has ~3x less inertia than Block's.
# energy_margin 0: the target is E_top itself; link 2 is caught on its first pass with it, in
# the pure loop and in the graph (`pendubot bench timing`, docs/controller.md).
# energy_stall_boost 0.3 (default 1.0): the actuator is 39x the gravity torque, and the default
# boost drives a stalled mismatched swing-up (theta2 +25 %) into a saturated whirl.
# Against Coulomb friction at the elbow (a limit cycle at the top that no linear balance law
# avoids): dither_amplitude 0.04 (N*m, at the default 40 rad/s), opt-in (docs/controller.md,
# "Balance: friction, disturbance, dither").
/**/controller:
  ros__parameters:
    energy_kp: 60.0
    energy_kd: 6.0
    energy_margin: 0.0
    energy_stall_boost: 0.3
