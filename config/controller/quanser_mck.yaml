# Per-plant overlay on config/controller.yaml for quanser_mck (second --params-file;
# pure use: ControllerConfig.for_plant("quanser_mck")). Less PD damping on link 1 than the
# default (the rig has ~3x less inertia than Block's), and no energy margin: in the ROS graph
# the regulated energy settles ~1.5 % of E_top above the pure sim's (1.016 E_top with the
# default 1 % margin: link 2 passes the top too fast to catch), so the target is E_top itself.
# A gentler stall boost (0.3 against 1.0): the actuator is 39 x the gravity torque, and at
# the default rate a stalled swing-up (theta2 +25 %: E 10-30 % short with link 1 wandering)
# was boosted into a saturated whirl; with 0.3 every theta +-12.5/25 % point of
# `pendubot bench robustness` passes (2 runs each; before: theta2 +25 % 0/2, theta3 -12.5 %
# 1/2) and no other point changes.
controller:
  ros__parameters:
    energy_kp: 60.0
    energy_kd: 6.0
    energy_margin: 0.0
    energy_stall_boost: 0.3
