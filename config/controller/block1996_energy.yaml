# Per-plant overlay on config/controller.yaml for block1996_energy (second --params-file;
# pure use: ControllerConfig.for_plant("block1996_energy")). A smaller energy margin: with
# the default 1 % link 2 passes over the top at ~4.6 rad/s on this rig (too fast to catch
# on most passes); 0.3 % gives ~2.5 rad/s. A stronger link-2 pump re-pumps faster after a
# missed pass. Chosen by the randomised-timing Monte Carlo of docs/controller.md.
# A stiffer hold of link 1 (energy_kp 80, default 60): the first swing lands in the catch
# region (median catch 0.51 s, was 1.26 s), and with start offsets up to 0.1 rad and 3 ms
# jitter 136 of 144 runs pass (98 with 60); docs/benchmarks.md, 2026-12-16 19:20 UTC.
controller:
  ros__parameters:
    energy_margin: 0.003
    energy_pump: 400.0
    energy_kp: 80.0
