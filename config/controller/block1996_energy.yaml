# Per-plant overlay on config/controller.yaml for block1996_energy (second --params-file;
# pure use: ControllerConfig.for_plant("block1996_energy")). The seed-001 catch window:
# with the graph's timing (200 Hz samples, 1-3 ms transport each way) the thesis's
# 0.10 / 0.20 rad window is hit only on lucky passes at 1250 Hz; 0.35 / 0.45 with the
# delay-compensated estimate catches on the first near-upright pass at 200/500/1250 Hz.
# kalman_accel_noise 10 (default 50): the balance input chatter from encoder quantisation
# through the velocity estimate into the gain drops about 4x (std of du 1.8 -> 0.4 V at
# 200 Hz in the graph-timed pure sim).
controller:
  ros__parameters:
    catch_window: 'kourtikakis'
    kalman_accel_noise: 10.0
