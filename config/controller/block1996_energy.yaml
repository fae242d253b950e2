# Per-plant overlay on config/controller.yaml for block1996_energy (second --params-file;
# pure use: ControllerConfig.for_plant("block1996_energy")).
# energy_margin 0.003 (default 0.01): with 1 % link 2 passes over the top at ~4.6 rad/s on
# this rig, too fast to catch on most passes; 0.3 % gives ~2.5 rad/s.
# energy_pump 400 (default 200): re-pumps faster after a missed pass.
# energy_kp 80 (default 60): link 1 held stiffer, so the first swing lands in the catch region
# (docs/benchmarks.md, `bench timing`).
# energy_brake 0.4 (default 0.5): on a rig whose model is off, a first swing that overshoots
# can leave link 2 whirling round while link 1 wanders, the energy swinging +-50 % about its
# target; braking from 40 % over gets it out. theta +-12.5/25 % at the top, 96 runs per
# point: 22 failed runs of 1920 instead of 54 (docs/benchmarks.md).
# energy_whirl 1.5 (default 0, off): the same whirl with the total energy at its target, link 1
# wandering saturated; the pump then works on link 2's excess. Not the default: on
# kourtikakis2014's near-singular theta3 +25 % it loses more runs than it saves (figures:
# docs/controller.md, docs/benchmarks.md).
/**/controller:
  ros__parameters:
    energy_margin: 0.003
    energy_pump: 400.0
    energy_kp: 80.0
    energy_brake: 0.4
    energy_whirl: 1.5
