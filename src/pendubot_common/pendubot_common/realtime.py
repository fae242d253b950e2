"""Real-time scheduling for a node process (``thread_priority``), as ros2_control's
controller manager does it: SCHED_FIFO at the given priority for every thread of the
process (the executor's and the middleware's), when the OS permits it; otherwise a warning
and normal scheduling. On a loaded machine this keeps the control path (driver or sim ->
controller -> supervisor) running ahead of builds, plots and test runners, which is what the
supervisor's 50 ms staleness cut-off needs.

Permission: root, CAP_SYS_NICE, or an ``rtprio`` limit >= the priority
(/etc/security/limits.conf: ``@realtime - rtprio 99``). The kernel's RT throttling
(sched_rt_runtime_us, 95 % by default) still leaves the rest of the machine some CPU, but a
process that busy-loops at RT priority starves every normal process on its core: do not give
a priority to a sim running faster than real time on a small machine.
"""
from __future__ import annotations

import os
from typing import Optional

PARAM = 'thread_priority'
# config/realtime.yaml, `pendubot up --realtime`: the plant (sim) first, then the safety and
# I/O path, the controller last
PRIORITIES = {'sim': 80, 'supervisor': 70, 'driver': 70, 'controller': 60}
DESCRIPTION = ('SCHED_FIFO priority 1-99 for every thread of this node process (0 = normal '
               'scheduling); needs root/CAP_SYS_NICE/rtprio, else a warning (docs/parameters.md)')


def set_fifo(priority: int, pid: int = 0) -> Optional[str]:
    """SCHED_FIFO at ``priority`` for every thread of process ``pid`` (0 = this one). Returns
    None on success, else the reason it was not applied (nothing changed then)."""
    if priority <= 0:
        return None
    if not hasattr(os, 'sched_setscheduler'):
        return 'SCHED_FIFO not available on this OS'
    task_dir = f'/proc/{pid or os.getpid()}/task'
    try:
        tids = [int(t) for t in os.listdir(task_dir)]
    except OSError:
        tids = [pid]
    param = os.sched_param(int(priority))
    done = []
    try:
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, param)
                done.append(tid)
            except ProcessLookupError:  # a thread that ended meanwhile
                continue
    except PermissionError as exc:
        for tid in done:  # all or nothing
            try:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
            except OSError:
                pass
        return f'not permitted ({exc.strerror}): needs root, CAP_SYS_NICE or an rtprio limit'
    return None


def apply_to_node(node) -> None:
    """Declare ``thread_priority`` on the node (integer 0-99, read-only; a value from the
    params file or ``-p`` is picked up) and apply it to this process; log the outcome."""
    from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType

    if not node.has_parameter(PARAM):
        node.declare_parameter(PARAM, 0, ParameterDescriptor(
            name=PARAM, type=ParameterType.PARAMETER_INTEGER, description=DESCRIPTION,
            read_only=True, integer_range=[IntegerRange(from_value=0, to_value=99, step=1)]))
    prio = int(node.get_parameter(PARAM).value)
    if prio <= 0:
        return
    why = set_fifo(prio)
    if why is None:
        node.get_logger().info(f'{PARAM} {prio}: SCHED_FIFO for all threads of pid {os.getpid()}')
    else:
        node.get_logger().warn(f'{PARAM} {prio}: {why}; running with normal scheduling')
