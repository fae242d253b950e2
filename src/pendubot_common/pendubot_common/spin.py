"""How every pendubot node process runs: init, spin, and a quiet, safe shutdown.

rclpy's own SIGINT handler shuts the context down while callbacks may still be running,
which turns every stop into a cascade of "context is invalid" tracebacks, and
EventsExecutor.spin() in rclpy 7.1 (Jazzy wheels) neither runs LifecycleNode timers nor
returns on a signal. So the process owns SIGINT/SIGTERM: a signal only sets a flag, the
executor spins in short slices until it is set, then the node's ``on_exit()`` (if it has
one: send zero torque, disable the device, ...) runs before the node is destroyed.
Every node process also gets the read-only parameter ``thread_priority`` (realtime.py),
discovers only this host unless the user opted in (``discovery_scope``), and talks over UDP
loopback rather than Fast DDS's shared memory unless the user chose the transports
(``transport_scope``).
"""
import contextlib
import os
import signal
import sys
import threading
from typing import Callable

EXECUTOR_ENV = 'PENDUBOT_EXECUTOR'  # 'events' (default) or 'single'
DISCOVERY_ENV = 'ROS_AUTOMATIC_DISCOVERY_RANGE'
_LOCAL_RANGES = ('LOCALHOST', 'OFF')


def discovery_scope(environ=os.environ):
    """Keep a node process on this host unless the user opted in to the network: an unset
    ROS_AUTOMATIC_DISCOVERY_RANGE (Jazzy's default is the subnet) becomes LOCALHOST, so that
    nobody on the LAN can publish effort_command to the plant, call supervisor/arm or set a
    parameter. Must run before rclpy.init. Returns the warning to print when the user chose
    a wider range (SUBNET, SYSTEM_DEFAULT), else None."""
    value = environ.get(DISCOVERY_ENV, '')
    if not value:
        environ[DISCOVERY_ENV] = 'LOCALHOST'
        return None
    if value.upper() in _LOCAL_RANGES:
        return None
    return (f'{DISCOVERY_ENV}={value}: this node is reachable from the network. Anyone who '
            'can reach this host on the ROS domain can publish effort_command, arm the '
            'supervisor and set parameters such as effort_limit. Use SROS2 enclaves and '
            'permissions, or an isolated domain, on a shared network (docs/interfaces.md, '
            '"Network exposure")')


TRANSPORTS_ENV = 'FASTDDS_BUILTIN_TRANSPORTS'
# a Fast DDS XML profile file (2.x reads FASTRTPS_, 3.x FASTDDS_): the user's own chooses
# its transports itself
PROFILE_ENVS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
LOOPBACK_PROFILE = os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                'fastdds_loopback.xml')


def transport_scope(environ=os.environ):
    """The node process's Fast DDS transports without shared memory. Must run after
    ``discovery_scope`` and before rclpy.init; returns what it chose ('loopback', 'udp'), or
    None where the user chose (an XML profile, FASTDDS_BUILTIN_TRANSPORTS, another rmw) or
    discovery is OFF.

    - LOCALHOST (the default): rmw_fastrtps would add a shared-memory and a UDP transport
      itself, so the participant comes from ``fastdds_loopback.xml`` instead (UDPv4 bound
      to 127.0.0.1, unicast discovery on the loopback: what LOCALHOST means), with
      ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT so that the rmw takes the profile as it is;
    - SUBNET / SYSTEM_DEFAULT (the user opened the rig to the network): Fast DDS's default
      transports but shared memory (FASTDDS_BUILTIN_TRANSPORTS=UDPv4).

    Why: the first message a participant sends to another participant's shared-memory port
    opens the port and checks that its listeners are alive; a listener that has not run
    since it last woke (a ``ros2`` command starting beside the graph) fails the check, and
    the sender sleeps healthy_check_timeout_ms / 3 = 333 ms (Fast DDS 2.14,
    SharedMemGlobal::Port::healthy_check) in whichever thread sent, holding the
    participant's send lock: the sim's publish, the receive thread that delivers
    joint_states. Over UDP nothing waits on the receiver (docs/interfaces.md, "Transport").
    Other processes keep their transports: two participants use shared memory only if
    both offer it."""
    rmw = environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if rmw not in ('rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp') or \
            environ.get(TRANSPORTS_ENV) or any(environ.get(k) for k in PROFILE_ENVS):
        return None
    scope = environ.get(DISCOVERY_ENV, '').upper()
    if scope == 'LOCALHOST':
        environ[DISCOVERY_ENV] = 'SYSTEM_DEFAULT'
        environ[PROFILE_ENVS[0]] = LOOPBACK_PROFILE
        return 'loopback'
    if scope in ('SUBNET', 'SYSTEM_DEFAULT'):
        environ[TRANSPORTS_ENV] = 'UDPv4'
        return 'udp'
    return None


@contextlib.contextmanager
def participant_scope(environ=os.environ):
    """``discovery_scope`` and ``transport_scope`` for the DDS participant made inside the
    block (rclpy.init and the first node), then the environment as it was: for a process
    that is not a node process of its own but talks to the graph (``pendubot up``'s monitor,
    a bag recorder or player), whose children must not inherit the choice.
    A participant with Fast DDS's defaults beside the graph's loopback ones discovered a
    new node up to 3 s late (the next periodic announcement). Yields the warning of
    ``discovery_scope`` (or None)."""
    keys = (DISCOVERY_ENV, TRANSPORTS_ENV) + PROFILE_ENVS
    before = {k: environ.get(k) for k in keys}
    exposed = discovery_scope(environ)
    transport_scope(environ)
    try:
        yield exposed
    finally:
        for k, v in before.items():
            if v is None:
                environ.pop(k, None)
            else:
                environ[k] = v


def make_executor(kind: str = None):
    """The executor for a node process: rclpy's EventsExecutor (lower latency and a fraction
    of the CPU, ros-on-pypi.md) unless PENDUBOT_EXECUTOR=single or ``kind='single'``. Never a
    multi-threaded one: it costs tens of ms of latency here."""
    kind = kind or os.environ.get(EXECUTOR_ENV, 'events')
    from rclpy.executors import SingleThreadedExecutor
    if kind == 'single':
        return SingleThreadedExecutor()
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:  # older rclpy
        return SingleThreadedExecutor()
    return EventsExecutor()


SHUTDOWN_DEADLINE = 5.0  # s


def exit_deadline(code: int, what: str = 'node', seconds: float = SHUTDOWN_DEADLINE):
    """Arm a watchdog for the process's last step, the destruction of its node(s): if it
    has not exited ``seconds`` later, say so on stderr and ``os._exit(code)``. With these
    wheels ``Node.destroy_node()`` can spin for good inside the DDS participant's
    destruction (a bag player seen at 90 % CPU 13 min after its last message, in
    ``destroy_when_not_in_use``; rclpy #456, Fast-DDS #235 are the same class). Call it
    only once everything that matters (torque zeroed, bag closed, report printed) is done.
    Returns the timer (``cancel()`` it if the process goes on)."""
    def fire():
        try:
            sys.stdout.flush()
            print(f'{what}: node destruction did not finish within {seconds:g} s; exiting',
                  file=sys.stderr, flush=True)
        finally:
            os._exit(code)

    t = threading.Timer(seconds, fire)
    t.daemon = True
    t.start()
    return t


def destroy_under_deadline(node, code: int, what: str = 'node', shutdown: bool = True,
                           seconds: float = SHUTDOWN_DEADLINE) -> None:
    """The last step of a process: ``node.destroy_node()`` and (``shutdown``) rclpy's
    ``try_shutdown()``, under ``exit_deadline(code, what, seconds)``."""
    import rclpy

    watchdog = exit_deadline(code, what, seconds)
    try:
        node.destroy_node()
        if shutdown:
            rclpy.try_shutdown()
    finally:
        watchdog.cancel()


def run_node(factory: Callable, args=None, name: str = None, executor: str = None,
             slice_s: float = 0.1) -> int:
    """Create the node with ``factory()`` and spin it until SIGINT/SIGTERM; returns an exit
    code (2 when the node refused its configuration: the reason is printed, not a traceback).

    ``executor``: 'events' | 'single' | None (environment default). A node whose timers must
    run under a LifecycleNode should pass 'single' (see the module docstring).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    # a signal appends to a list, which takes no lock: a handler that waits for one (an
    # Event's set) is entered again by the next signal while it waits, and Ctrl-C twice
    # (SIGINT from the terminal and from ros2 launch, tests/test_ctrl_c.py: every ms) nested
    # it to the recursion limit, which then broke the interpreter's exit
    stop: list = []
    exposed = discovery_scope()
    if exposed:
        print(f'{name or "node"}: WARNING: {exposed}', file=sys.stderr, flush=True)
    transport_scope()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    previous = {s: signal.signal(s, lambda *_: stop.append(1)) for s in (signal.SIGINT, signal.SIGTERM)}
    node = None
    code = 0
    realtime = False
    try:
        try:
            node = factory()
        except (ValueError, FileNotFoundError, KeyError) as exc:
            print(f'{name or "node"}: {exc}', file=sys.stderr)
            return 2
        from .realtime import apply_to_node, freeze_startup_objects, to_normal
        realtime = apply_to_node(node)  # thread_priority: SCHED_FIFO when set and permitted
        freeze_startup_objects()
        ex = make_executor(executor)
        ex.add_node(node)
        never = rclpy.task.Future()
        while not stop and rclpy.ok():
            # a slice of spinning: one call handles every event in it, unlike spin_once
            ex.spin_until_future_complete(never, timeout_sec=slice_s)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if realtime:
            to_normal()  # a teardown that spins must not starve its core
        if node is not None:
            on_exit = getattr(node, 'on_exit', None)
            if on_exit is not None:
                try:
                    on_exit()
                except Exception as exc:  # noqa: BLE001 - shutdown must go on
                    print(f'{name or "node"}: on_exit: {exc}', file=sys.stderr)
            destroy_under_deadline(node, code, name or 'node')
        else:
            rclpy.try_shutdown()
        # a node process ends here: a second Ctrl-C (a terminal's, after ros2 launch's own)
        # must not turn into a KeyboardInterrupt while the interpreter exits
        for s in previous:
            signal.signal(s, signal.SIG_IGN)
    return code


def spin_for(executor, seconds: float, until: Callable = None, slice_s: float = 0.01) -> bool:
    """Spin ``executor`` for up to ``seconds``, in slices, until ``until()`` is true; returns
    whether it became true (True when no condition is given). For tools and tests that run
    a node in their own process: unlike ``rclpy.spin_once(node)`` it keeps one executor
    (rclpy.spin_once adds and removes the node from a global executor on every call)."""
    import time
    import rclpy
    never = rclpy.task.Future()
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        executor.spin_until_future_complete(never, timeout_sec=min(slice_s, max(0.0, end - time.monotonic())))
        if until is not None and until():
            return True
    return bool(until()) if until is not None else True
