# Per-plant overlay on config/controller.yaml for quanser_mck (second --params-file;
# pure use: ControllerConfig.for_plant("quanser_mck")). Less PD damping on link 1 than the
# default (the rig has ~3x less inertia than Block's), and no energy margin: in the ROS graph
# the regulated energy settles ~1.5 % of E_top above the pure sim's (1.016 E_top with the
# default 1 % margin: link 2 passes the top too fast to catch), so the target is E_top itself.
controller:
  ros__parameters:
    energy_kp: 60.0
    energy_kd: 6.0
    energy_margin: 0.0
