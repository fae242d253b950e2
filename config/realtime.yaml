# Real-time scheduling for a rig run (opt-in): an extra --params-file for every node, or
# `pendubot up --realtime`. SCHED_FIFO priorities (pendubot_common.realtime; needs root,
# CAP_SYS_NICE or an rtprio limit, else each node warns and runs normally). The sim stands for
# the hardware and goes first; then the safety and I/O path; the controller last, so a
# controller that runs long cannot starve the plant or the supervisor.
sim:
  ros__parameters:
    thread_priority: 80
supervisor:
  ros__parameters:
    thread_priority: 70
driver:
  ros__parameters:
    thread_priority: 70
controller:
  ros__parameters:
    thread_priority: 60
