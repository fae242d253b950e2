"""Real-time scheduling for a node process (``thread_priority``), as ros2_control's
controller manager does it: SCHED_FIFO at the given priority for every thread of the
process (the executor's and the middleware's) and its memory locked (mlockall), when the OS
permits it; otherwise a warning and normal scheduling. On a loaded machine this keeps the
loop (driver or sim -> controller -> plant, and the supervisor's enable) running ahead of
builds, viewers and test runners. The loop's nodes have it by default (config/<node>.yaml);
``thread_priority: 0`` (``pendubot up --no-realtime``) turns it off. A process drops back to
normal scheduling before it tears down (``to_normal``), so a teardown that spins cannot
starve its core.

Permission: root, CAP_SYS_NICE, or an ``rtprio`` limit >= the priority
(/etc/security/limits.conf: ``@realtime - rtprio 99``). The kernel's RT throttling
(sched_rt_runtime_us, 95 % by default) still leaves the rest of the machine some CPU, but a
process that busy-loops at RT priority starves every normal process on its core: do not give
a priority to a sim running faster than real time on a small machine.
"""
from __future__ import annotations

import os
from typing import Optional, Tuple

PARAM = 'thread_priority'
# config/<node>.yaml: the plant (sim) first, then the safety and I/O path, the controller last
PRIORITIES = {'sim': 80, 'supervisor': 70, 'driver': 70, 'controller': 60}
HOW_TO_GRANT = ('grant it with an rtprio limit (/etc/security/limits.conf: "@realtime - rtprio '
                '99" and "@realtime - memlock unlimited", then log in again), CAP_SYS_NICE, or '
                'in a container --cap-add=SYS_NICE --ulimit rtprio=99')


def permitted(priority: int = 99) -> Optional[str]:
    """None if this process may use SCHED_FIFO at ``priority``, else why not. Asks the OS
    by trying it on a short-lived thread (the only test that knows about containers, RT
    group scheduling and seccomp), so nothing of this process changes."""
    import threading
    if not hasattr(os, 'sched_setscheduler'):
        return 'SCHED_FIFO not available on this OS'
    out = []

    def probe():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
            out.append(None)
        except OSError as exc:
            out.append(f'not permitted ({exc.strerror})')

    t = threading.Thread(target=probe, daemon=True)
    t.start()
    t.join(5.0)
    return out[0] if out else 'no answer'


def lock_memory() -> Optional[str]:
    """mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop. None on success."""
    import ctypes
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(1 | 2) != 0:
            return f'mlockall: {os.strerror(ctypes.get_errno())}'
    except (OSError, AttributeError) as exc:
        return f'mlockall: {exc}'
    return None


def to_normal(pid: int = 0) -> None:
    """Every thread of process ``pid`` (0 = this one) back to SCHED_OTHER."""
    task_dir = f'/proc/{pid or os.getpid()}/task'
    try:
        tids = [int(t) for t in os.listdir(task_dir)]
    except OSError:
        return
    for tid in tids:
        try:
            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass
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
        return f'not permitted ({exc.strerror}): {HOW_TO_GRANT}'
    return None


def freeze_startup_objects() -> None:
    """Collect once, then move every object alive now (modules, the node, the model) to
    the garbage collector's permanent generation: a later full collection, which holds the
    GIL and so pauses every thread of the process, then traverses only what the loop has
    allocated since, not the tens of thousands of start-up objects. Call when start-up is
    done, before the loop runs."""
    import gc
    gc.collect()
    gc.freeze()


def enter(priority: int) -> Tuple[Optional[str], Optional[str]]:
    """SCHED_FIFO at ``priority`` for this process (``set_fifo``), then its memory locked
    (``lock_memory``): (why FIFO was not applied, why memory was not locked), None for
    done; memory is not locked without FIFO."""
    why = set_fifo(priority)
    return (why, None) if why is not None else (None, lock_memory())


def apply_to_node(node) -> bool:
    """Declare ``thread_priority`` on the node (integer 0-99, read-only; a value from the
    params file or ``-p`` is picked up) and apply it to this process; log the outcome.
    True if the process now runs SCHED_FIFO."""
    from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, ParameterType

    if not node.has_parameter(PARAM):
        node.declare_parameter(PARAM, 0, ParameterDescriptor(
            name=PARAM, type=ParameterType.PARAMETER_INTEGER, description=DESCRIPTION,
            read_only=True, integer_range=[IntegerRange(from_value=0, to_value=99, step=1)]))
    prio = int(node.get_parameter(PARAM).value)
    if prio <= 0:
        return False
    why, mem = enter(prio)
    if why is None:
        node.get_logger().info(f'{PARAM} {prio}: SCHED_FIFO for all threads of pid {os.getpid()}'
                               + (f' ({mem}: memory not locked)' if mem else ', memory locked'))
        return True
    node.get_logger().warn(f'{PARAM} {prio}: {why}; running with normal scheduling')
    return False
