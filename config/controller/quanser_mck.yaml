# Per-plant overlay on config/controller.yaml for quanser_mck (second --params-file;
# pure use: ControllerConfig.for_plant("quanser_mck")). Less PD damping on link 1 than the
# default (the rig has ~3x less inertia than Block's); the rest is the default swing-up and
# catch. Chosen by the randomised-timing Monte Carlo of docs/controller.md (24 of 24 runs at
# 200/500/1250 Hz).
controller:
  ros__parameters:
    energy_kp: 60.0
    energy_kd: 6.0
