"""``pendubot up``: start the node graph as separate processes, watch it, summarise the run.

    pendubot up [--plant NAME] [--target top|mid] [--duration S] [--headless]
                [--setpoints q1,q1,...] [--record DIR] [--domain-id N] [--namespace NS]

Starts the graph that ``graph_spec.rig_graph`` describes (as the launch files do): ``sim``
(or the driver), ``supervisor`` and ``controller`` (the same executables and ``--ros-args``
``ros2 run`` would use; parameters from config/<node>.yaml plus ``-p plant:=NAME`` etc.;
with ``--namespace`` all under /NS), optionally the bag recorder, runs the start-up
sequence (``Monitor.start_trial``: reset, arm, swing-up) and watches ``supervisor/status`` (the rig's summary: 20 a
second, not every joint sample) from a node of its own. At the end (duration, Ctrl-C, or a
dead child) it stops the children (SIGINT, then SIGTERM/SIGKILL after a grace period) and
prints a one-line JSON summary as its LAST line of stdout. Children's output goes to stderr (or DIR/logs with --record).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from typing import List, Optional

from pendubot_common import make_executor, spin_for
from pendubot_control.modes import MODE_IDS
from pendubot_bringup.hardware import add_device_args, cleanup_link
from pendubot_bringup.graph import Graph, ros_env, start_spec
from pendubot_bringup.graph_spec import bag_path, namespace_of, rig_graph

MODE_BALANCE = MODE_IDS['balance']
BALANCED_TOL = 0.2   # rad, "within 0.2 rad of the setpoint"
ARM_ATTEMPTS = 3     # arm calls before the trial (stale faults of start-up load)
HOLD_S = 1.0         # s in balance within BALANCED_TOL for a setpoint to count as held
RUN_SLICE = 0.2     # s spun per pass of the run loop: a stop or a dead child is seen within it


def _wrap(a: float) -> float:
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


def _sec(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class RunStats:
    """What the summary needs, fed from supervisor/status (the rig's summary) (pure)."""

    def __init__(self):
        self.t_first: Optional[float] = None   # stamp of the first joint sample
        self.t_last: Optional[float] = None
        self.q = None
        self.max_abs_u = 0.0
        self.samples = 0
        self.mode_id = None
        self.mode = ''
        self.x_setpoint = None
        self.balance_since: Optional[float] = None  # stamp of the latest entry into balance
        self._since: Optional[float] = None
        self.held: List[float] = []
        self._hold_key = None
        self._hold_start = None
        self.efforts = []  # (stamp, effort) for fault tests
        self.faults: List[str] = []  # supervisor fault reasons latched during the trial

    def plant(self, stamp: float, position, effort_max: float, samples: int):
        """The plant's newest sample: stamp and position, the largest |applied effort| since
        the previous report, the plant's sample count."""
        if self.t_first is None:
            self.t_first = stamp
            self._samples0 = samples
        self.t_last = stamp
        self.samples = samples - self._samples0 + 1
        if len(position) >= 2:
            self.q = [float(position[0]), float(position[1])]
        if math.isfinite(effort_max):
            self.max_abs_u = max(self.max_abs_u, abs(float(effort_max)))

    def joint_state(self, stamp: float, effort):
        """A joint sample (tests keep every applied effort)."""
        if len(effort) >= 1:
            self.efforts.append((stamp, float(effort[0])))

    def controller_state(self, stamp: float, mode_id: int, mode: str, x_setpoint,
                         since: Optional[float] = None):
        """The controller's mode and setpoint at stamp; ``since``: the stamp it entered the
        mode (default: stamp)."""
        if mode_id == MODE_BALANCE and (self.mode_id != MODE_BALANCE or since != self._since):
            self.balance_since = stamp if since is None or not math.isfinite(since) else since
        elif mode_id != MODE_BALANCE:
            self.balance_since = None
        self.mode_id, self.mode, self._since = mode_id, mode, since
        self.x_setpoint = [float(v) for v in x_setpoint]
        if self.within_tol():
            key = round(self.x_setpoint[0], 4)
            if key != self._hold_key:
                self._hold_key, self._hold_start = key, stamp
            elif stamp - self._hold_start >= HOLD_S and key not in self.held:
                self.held.append(key)
        else:
            self._hold_key = None

    def within_tol(self) -> bool:
        if self.mode_id != MODE_BALANCE or self.q is None or self.x_setpoint is None:
            return False
        return all(math.isfinite(self.q[i]) and abs(_wrap(self.q[i] - self.x_setpoint[i])) < BALANCED_TOL
                   for i in range(2))

    def summary(self, plant: str, target: str) -> dict:
        swing = None
        if self.balance_since is not None and self.t_first is not None:
            swing = round(self.balance_since - self.t_first, 4)
        dur = (self.t_last - self.t_first) if self.t_first is not None else 0.0
        return {
            'swingup_s': swing,
            'balanced': bool(self.within_tol()),
            'max_abs_u': round(self.max_abs_u, 5),
            'final_q': [round(v, 5) for v in self.q] if self.q else None,
            'setpoints_held': self.held,
            'plant': plant,
            'target': target,
            'duration_s': round(dur, 4),
            'mode': self.mode,
            'samples': self.samples,
            'faults': self.faults,
        }


class Monitor:
    """An rclpy node in this process feeding a RunStats from the summaries (and optionally
    keeping the supervisor status and, from joint_states, every effort sample, for tests).
    In a rig's ``namespace`` its topic and service names resolve under it, as the rig's
    nodes' do."""

    def __init__(self, name: str = 'pendubot_up', keep_efforts: bool = False, init: bool = True,
                 namespace: str = ''):
        import rclpy
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rclpy.signals import SignalHandlerOptions
        from pendubot_msgs.msg import SupervisorStatus
        from sensor_msgs.msg import JointState
        self.rclpy = rclpy
        from pendubot_common.spin import participant_scope
        with participant_scope():  # the nodes' transport and discovery (spin.run_node)
            if init:
                rclpy.init(args=None, signal_handler_options=SignalHandlerOptions.NO)
            self.node = Node(f'{name}_{os.getpid()}', namespace=namespace_of(namespace) or '/',
                             start_parameter_services=False)
        self._owns = init
        self.stats = RunStats()
        self.status = None
        self.statuses_seen = 0
        self.statuses = []
        self.keep = keep_efforts
        be = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.BEST_EFFORT)
        rel = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE)
        if keep_efforts:  # every sample, best effort: no reliable reader the sim must serve
            self.node.create_subscription(JointState, 'joint_states', self._js, be)
        self.node.create_subscription(SupervisorStatus, 'supervisor/status', self._ss, rel)
        self.executor = make_executor()
        self.executor.add_node(self.node)
        self._stop = False  # set by a signal: a plain flag (spin.run_node: why no lock)

    def request_stop(self, *_signal):
        """Ask the monitor to stop (a signal handler): the next spin raises KeyboardInterrupt
        between slices. A handler that raised at once could land inside rclpy's conversion
        of a message, where pybind11 turns it into a RuntimeError that names no signal."""
        self._stop = True

    def call(self, srv_type, name: str, request, timeout: float = 5.0):
        """Call a service of the graph; returns the response or raises RuntimeError."""
        client = self.node.create_client(srv_type, name)
        try:
            if not self.spin_for(timeout, until=client.service_is_ready):
                raise RuntimeError(f'service {name} not available')
            future = client.call_async(request)
            self.spin_for(timeout, until=future.done)
            if not future.done():
                raise RuntimeError(f'no answer from {name}')
            return future.result()
        finally:
            self.node.destroy_client(client)

    def wait_connected(self, timeout: float, subscribers: int, dead=lambda: False) -> bool:
        """Until every stream has delivered, joint_states has `subscribers` subscribers and
        the plant hears the controller and the supervisor (discovery of a new process takes
        seconds on a loaded machine)."""
        n = self.node

        def ready():
            st = self.status
            return (st is not None and st.samples > 0 and st.mode
                    and n.count_subscribers('joint_states') >= subscribers
                    and n.count_subscribers('effort_command') >= 1
                    and n.count_subscribers('supervisor/enable') >= 1) or dead()
        return self.spin_for(timeout, until=ready) and not dead()

    def wait_enabled(self, timeout: float, dead=lambda: False,
                        faults_before: Optional[int] = None) -> bool:
        """Until the supervisor reports itself armed with no active condition and the plant
        enabled (it may still be discovering the controller's topics after the monitor has
        seen them all). A swing-up started earlier runs its first commands into a closed
        gate. Only statuses from the second on after the call count (one
        may have been published before the caller's last request was served). With
        `faults_before` (the supervisor's faults_total when it was armed), returns False as
        soon as a fault latched after that: waiting cannot clear it."""
        first = self.statuses_seen + 1

        def fresh():
            return self.statuses_seen > first

        def enabled():
            s = self.status
            return fresh() and s.armed and s.torque_enabled and not s.fault \
                and not list(s.active_conditions)

        def new_fault():
            s = self.status
            return faults_before is not None and s is not None and s.fault \
                and s.faults_total > faults_before

        return self.spin_for(timeout, until=lambda: enabled() or new_fault() or dead()) \
            and enabled() and not dead()

    def arm(self, timeout: float, dead=lambda: False, log=lambda msg: None,
            attempts: int = ARM_ATTEMPTS) -> None:
        """Arm the supervisor and wait until it enables the plant. A stale_* fault that latches in
        between (a process descheduled for longer than stale_timeout under the start-up
        load, before the trial has begun and while the controller is idle) is cleared by
        arming again, up to `attempts` arm calls in all, as an operator would; any other
        fault, or one left after the last call, raises RuntimeError naming it."""
        from std_srvs.srv import SetBool
        for attempt in range(1, attempts + 1):
            faults_before = self.status.faults_total if self.status is not None else 0
            armed = self.call(SetBool, 'supervisor/arm', SetBool.Request(data=True))
            if not armed.success:
                raise RuntimeError(f'supervisor/arm refused: {armed.message}')
            if self.wait_enabled(timeout, dead=dead, faults_before=faults_before):
                return
            st = self.status
            if dead() or st is None or not st.fault or not st.fault_reason.startswith('stale_') \
                    or attempt == attempts:
                break
            log(f'arming again ({attempt + 1} of {attempts}): the supervisor latched '
                f'{st.fault_reason} before the trial started')
        st = self.status
        if st is None:
            why = 'no status'
        else:
            why = ', '.join(st.active_conditions) or 'no active condition'
            if st.fault_reason:
                why += f' ({st.fault_reason})'
        raise RuntimeError(f'supervisor not enabling the plant after arming: {why}')

    def start_trial(self, timeout: float, start_mode: str, subscribers: int = 1,
                    dead=lambda: False, log=lambda msg: None, reset_to=None,
                    arm_timeout: Optional[float] = None) -> None:
        """The start-up sequence of a trial, once the nodes run with the controller idle:
        wait until the graph is connected, reset the sim to ``reset_to`` (if given), arm
        (which clears what latched while the graph discovered itself, as an operator would
        before a run; ``arm_timeout``, default ``timeout``), restart the statistics, switch
        the controller to ``start_mode``. RuntimeError names the step that failed."""
        from pendubot_msgs.srv import ResetState, SetMode
        if not self.wait_connected(timeout, subscribers, dead=dead):
            raise RuntimeError(f'graph not connected within {timeout} s'
                               + (f' (dead: {dead()})' if dead() else ''))
        if reset_to is not None:
            reset = self.call(ResetState, 'sim/reset',
                              ResetState.Request(x=[float(v) for v in reset_to]))
            if not reset.success:
                raise RuntimeError(f'sim/reset refused: {reset.message}')
        self.arm(timeout if arm_timeout is None else arm_timeout, dead=dead, log=log)
        self.restart_stats()
        answer = self.call(SetMode, 'controller/set_mode', SetMode.Request(mode=start_mode))
        if not answer.success:
            raise RuntimeError(f'controller/set_mode {start_mode} refused: {answer.message}')

    def start(self, startup, timeout: float, dead=lambda: False, log=lambda msg: None) -> None:
        """``start_trial`` with a ``graph_spec.Startup``'s steps."""
        self.start_trial(timeout, startup.start_mode, subscribers=startup.subscribers,
                         dead=dead, log=log,
                         reset_to=None if startup.reset_to is None else list(startup.reset_to))

    def restart_stats(self):
        self.stats = RunStats()

    def _js(self, m):
        self.stats.joint_state(_sec(m.header.stamp), m.effort)

    def _ss(self, m):
        self.status = m
        if m.samples > 0 and math.isfinite(m.sample_stamp):
            self.stats.plant(m.sample_stamp, m.position, m.effort_applied_max, m.samples)
            if m.mode:
                self.stats.controller_state(m.sample_stamp, m.mode_id, m.mode, m.x_setpoint,
                                            since=m.mode_since)
        self.statuses_seen += 1
        if m.fault and m.fault_reason and self.stats.samples:
            if m.fault_reason not in self.stats.faults:
                self.stats.faults.append(m.fault_reason)
        if self.keep:
            self.statuses.append(m)

    def spin_for(self, seconds: float, until=None, slice_s: float = 0.01) -> bool:
        """Spin for up to ``seconds`` until ``until()``, checked every ``slice_s``;
        KeyboardInterrupt once a stop was requested."""
        def stop():
            return self._stop
        done = spin_for(self.executor, seconds,
                        lambda: stop() or (until is not None and until()), slice_s=slice_s)
        if stop():
            raise KeyboardInterrupt
        return done if until is not None else True

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        if self._owns:
            self.rclpy.try_shutdown()


def parse_setpoints(text: Optional[str]) -> List[float]:
    if not text:
        return []
    try:
        return [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'--setpoints: comma-separated numbers, got {text!r}') from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='pendubot up', description=__doc__.splitlines()[0])
    p.add_argument('--plant', default='block1996_energy')
    p.add_argument('--target', choices=('top', 'mid'), default='top')
    p.add_argument('--duration', type=float, default=20.0, help='run time, s (wall); 0 = until Ctrl-C')
    p.add_argument('--headless', action='store_true', help='no periodic status lines on stderr')
    p.add_argument('--setpoints', type=parse_setpoints, default=[],
                   help='q1 values to cycle through once balanced (supervisor)')
    p.add_argument('--cycle-period', type=float, default=4.0,
                   help='s each setpoint is held (with --setpoints)')
    p.add_argument('--setpoint-step', type=float, default=0.0, help='rad per step toward a setpoint; 0 = jump')
    p.add_argument('--record', metavar='DIR',
                   help="record all topics (with --namespace: the rig's) to DIR/bag; logs in DIR/logs")
    p.add_argument('--domain-id', type=int, help='ROS_DOMAIN_ID for the graph (and this monitor)')
    p.add_argument('--namespace', '-n', default='', metavar='NS',
                   help="the rig's namespace: every topic, service and parameter of its nodes "
                        'under /NS (several rigs in one ROS domain); /diagnostics, /clock, '
                        '/rosout stay global')
    p.add_argument('--startup-timeout', type=float, default=30.0, help='s to wait for the first joint sample')
    p.add_argument('--no-realtime', dest='realtime', action='store_false',
                   help='normal scheduling for every node (default: SCHED_FIFO, the '
                        'thread_priority of config/<node>.yaml, where the OS permits it)')
    p.add_argument('--realtime', dest='realtime', action='store_true', help=argparse.SUPPRESS)
    p.add_argument('--params-file', action='append', default=[], metavar='FILE',
                   help="a rig's own params file, given to every node after config/ "
                        '(repeatable; docs/lab.md)')
    p.add_argument('-p', '--param', action='append', default=[], metavar='NODE.NAME=VALUE',
                   help='extra parameter override, e.g. sim.publish_velocity=true (or ros2\'s '
                        'sim.publish_velocity:=true; repeatable)')
    p.add_argument('--view', nargs='?', type=int, const=True, metavar='PORT',
                   help="also serve the live view for Foxglove on ws://127.0.0.1:PORT "
                        "(`pendubot view`'s default port without PORT; docs/view.md)")
    add_device_args(p)
    return p


def _extra_params(items):
    import yaml
    out = {'sim': {}, 'supervisor': {}, 'controller': {}, 'driver': {}}
    for it in items:
        try:
            key, value = it.split('=', 1)
            key = key[:-1] if key.endswith(':') else key  # ros2's NAME:=VALUE form too
            node, name = key.split('.', 1)
            out[node][name] = yaml.safe_load(value)
        except (ValueError, KeyError):
            raise SystemExit(f'pendubot up: bad -p {it!r} (want NODE.NAME=VALUE, NODE in '
                             'sim/supervisor/controller/driver)') from None
    return out


def run(args, log=None) -> dict:
    """Run the graph per parsed args; returns the summary dict (with 'dead' and 'bag')."""
    log = log or (lambda msg: print(f'[up] {msg}', file=sys.stderr, flush=True))
    if args.domain_id is not None:
        os.environ['ROS_DOMAIN_ID'] = str(args.domain_id)
    env = ros_env(localhost=os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST') == 'LOCALHOST')
    log_dir = os.path.join(args.record, 'logs') if args.record else None
    extra = _extra_params(args.param)
    try:
        namespace = namespace_of(getattr(args, 'namespace', ''))
    except ValueError as exc:
        raise SystemExit(f'pendubot up: {exc}') from None
    from pendubot_common.realtime import HOW_TO_GRANT, PARAM, PRIORITIES, permitted
    why = permitted(max(PRIORITIES.values())) if getattr(args, 'realtime', True) else 'off'
    if why is not None:
        if why != 'off':
            log(f'real-time scheduling {why}: the nodes run at normal priority, where a busy '
                f'machine can delay the loop ({HOW_TO_GRANT})')
        for node in PRIORITIES:
            extra[node].setdefault(PARAM, 0)
    graph = Graph(env=env, log_dir=log_dir)
    bag = None
    stop_reason = 'duration'

    mon = Monitor(namespace=namespace)
    old_handlers = {s: signal.signal(s, mon.request_stop) for s in (signal.SIGINT, signal.SIGTERM)}
    dead = []
    try:
        if args.record:
            try:
                from pendubot_bringup.paths import find_executable
                find_executable('pendubot_bag', 'bag_recorder')
                bag = bag_path(args.record)
                os.makedirs(args.record, exist_ok=True)
            except FileNotFoundError as exc:
                log(f'not recording: {exc}')
                bag = None
        # The controller starts idle; the trial begins once every process has discovered
        # every other (so nothing of the run is lost to discovery): the sim is reset to
        # hanging down, the supervisor armed, the controller switched to swing-up.
        spec = rig_graph(args.plant, args.target, args.device, namespace, args.setpoints,
                         cycle_period=args.cycle_period, setpoint_step=args.setpoint_step,
                         record=bag, params=extra, vdev_link=args.vdev_link,
                         vdev_args=args.vdev_arg,
                         params_files=getattr(args, 'params_file', []),
                         view=None if args.view is None else (0 if args.view is True else args.view))
        start_spec(graph, spec)
        log(f'started {", ".join(f"{n} (pid {c.pid})" for n, c in graph.children.items())}'
            + (f' in {namespace}' if namespace else ''))
        mon.start(spec.startup, args.startup_timeout, dead=graph.dead, log=log)
        start_mode = spec.startup.start_mode
        log(f'trial started: {start_mode} toward {args.target}')
        t_end = time.time() + args.duration if args.duration > 0 else math.inf
        next_print = time.time() + 1.0
        while time.time() < t_end:
            # one slice per pass: each slice costs the executor's set-up, and a 10 ms
            # slicing was most of this process's CPU
            mon.spin_for(max(0.0, min(RUN_SLICE, t_end - time.time())), slice_s=RUN_SLICE)
            nd = graph.newly_dead()
            if nd:
                for n, rc in nd:
                    log(f'child {n} died (exit code {rc}); see {graph[n].log or "stderr"}')
                dead += nd
                stop_reason = 'dead child'
                break
            if not args.headless and time.time() >= next_print:
                next_print += 1.0
                s = mon.stats
                log(f't={s.t_last - s.t_first:6.2f} s  mode={s.mode or "-":9s} q={s.q}  '
                    f'sp={s.x_setpoint[:2] if s.x_setpoint else None}')
    except KeyboardInterrupt:
        stop_reason = 'interrupted'
    except RuntimeError as exc:
        stop_reason = str(exc)
        log(stop_reason)
    finally:
        summary = mon.stats.summary(args.plant, args.target)
        rcs = graph.stop()
        cleanup_link(graph)
        mon.close()
        for s, h in old_handlers.items():
            signal.signal(s, h)
    summary['namespace'] = namespace
    summary['stop'] = stop_reason
    summary['dead'] = [n for n, _ in dead]
    summary['exit_codes'] = rcs
    summary['bag'] = bag if bag and os.path.isdir(bag) else None
    return summary


def main(argv=None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    summary = run(args)
    print(json.dumps(summary), flush=True)
    return 1 if summary['dead'] or summary['stop'] not in ('duration', 'interrupted') else 0


if __name__ == '__main__':
    sys.exit(main())
