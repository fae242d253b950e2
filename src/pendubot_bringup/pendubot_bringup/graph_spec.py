"""The pendubot graph as data: which processes, with which parameter files, overrides and
namespace, in which order, and the start-up sequence of a trial. No rclpy, no launch.

``pendubot up`` (up.py, through ``start_spec`` on a ``graph.Graph``) and the launch files
(launch/sim.launch.py, launch/rig.launch.py) both start what ``rig_graph`` returns, so the
two cannot start different graphs.

    spec = rig_graph('block1996_energy', device='sim', namespace='rig1', record='runs/r1/bag')
    [p.name for p in spec.processes]   # ['bag_recorder', 'sim', 'supervisor', 'controller']
    spec.processes[1].argv()           # [.../lib/pendubot_sim/sim, '--ros-args', ...]
    spec.startup                       # Startup(start_mode='swingup', reset_to=(0, 0, 0, 0), ...)

Every node of a rig runs under its namespace (``-r __ns:=/NS``) with the node names and the
relative topic and service names it has alone (``/NS/joint_states``, ``/NS/sim/reset``, the
parameters of ``/NS/controller``); ``/diagnostics``, ``/clock`` and ``/rosout`` stay global.
The config files key each node as ``/**/NODE``, so they apply in any namespace.
"""
from __future__ import annotations

import re
import uuid
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from pendubot_bringup.graph import config_files, format_value, ros_arguments

# node name (= config/<name>.yaml stem) -> (package, executable)
NODES = {
    'sim': ('pendubot_sim', 'sim'),
    'driver': ('pendubot_driver', 'driver'),
    'supervisor': ('pendubot_control', 'supervisor'),
    'controller': ('pendubot_control', 'controller'),
}
DEFAULT_VDEV_LINK = '/tmp/pendubot-vdev'
# a --device that is no serial path: the process (package, executable) that stands in for
# the board on a pty, in front of the driver
BOARD_STANDINS = {
    'virtual': ('virtual_arduino', 'pendubot_sim'),   # the firmware's Python model
    'emulated': ('emulated_board', 'pendubot_sim'),   # the firmware image on simavr
}
HANGING = (0.0, 0.0, 0.0, 0.0)
START_MODE = 'swingup'   # what a trial switches the controller to (after it starts idle)

_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*\Z')


def namespace_of(text: Optional[str]) -> str:
    """A rig's namespace in canonical form: '' (none) or '/a' or '/a/b'. Accepts 'rig1',
    '/rig1', 'lab/rig1/'; ValueError for what ROS refuses as a namespace."""
    tokens = (text or '').strip().strip('/').split('/')
    if tokens == ['']:
        return ''
    bad = [t for t in tokens if not _TOKEN.match(t)]
    if bad:
        raise ValueError(f'namespace {text!r}: each part must be a letter or _ followed by '
                         f'letters, digits or _ (not {bad[0]!r})')
    return '/' + '/'.join(tokens)


def resolve(name: str, namespace: Optional[str] = '') -> str:
    """The full name of a topic, service or node: an absolute name stays as it is, a relative
    one goes under the namespace (``resolve('joint_states', 'rig1')`` = ``/rig1/joint_states``)."""
    if name.startswith('/'):
        return name
    return f'{namespace_of(namespace)}/{name}'


@dataclass(frozen=True)
class Process:
    """One process of the graph: ``<prefix>/lib/PACKAGE/EXECUTABLE ARGS... [--ros-args ...]``.

    A node (``node`` true) gets ``--ros-args`` with its parameter files (in order, later
    ones win), its ``-p`` overrides and, in a namespace, ``-r __ns:=NS``; a plain process
    (the virtual Arduino, the bag recorder, the start-up sequence) only its ``args``.
    ``ready_path``: a file the process creates once it serves (the virtual Arduino's pty
    link), which a launcher may wait for before starting the next."""
    name: str
    package: str
    executable: str
    args: Tuple[str, ...] = ()
    params_files: Tuple[str, ...] = ()
    params: Mapping[str, Any] = field(default_factory=dict)
    namespace: str = ''
    node: bool = True
    ready_path: Optional[str] = None   # the process is up once this path exists

    def ros_args(self) -> List[str]:
        if not self.node:
            return []
        return ['--ros-args', *ros_arguments(self.params_files, self.params,
                                             {'__ns': self.namespace} if self.namespace else None)]

    def argv(self, find: Optional[Callable[[str, str], Any]] = None) -> List[str]:
        """The command line; ``find(package, executable)`` gives the executable's path
        (default: ``paths.find_executable``, what ``ros2 run`` runs)."""
        if find is None:
            from pendubot_bringup.paths import find_executable as find
        return [str(find(self.package, self.executable)), *self.args, *self.ros_args()]


@dataclass(frozen=True)
class Startup:
    """The start-up sequence of a trial (``up.Monitor.start_trial``), run once every node is
    up with the controller idle: wait until the graph is connected (``subscribers`` on
    joint_states: the controller, the recorder and the view when started), reset the sim to
    ``reset_to`` (None on a rig, which starts where the arm hangs), arm the supervisor,
    switch the controller to ``start_mode``."""
    start_mode: str = START_MODE
    reset_to: Optional[Tuple[float, ...]] = HANGING
    subscribers: int = 1
    namespace: str = ''

    def args(self) -> List[str]:
        """The same sequence as arguments of the one-shot ``start_trial`` executable."""
        out = ['--start-mode', self.start_mode, '--subscribers', str(self.subscribers)]
        if self.reset_to is not None:
            out += ['--reset-to', ','.join(format_value(float(v)) for v in self.reset_to)]
        if self.namespace:
            out += ['--namespace', self.namespace]
        return out


@dataclass(frozen=True)
class GraphSpec:
    processes: Tuple[Process, ...]   # in start order
    startup: Startup
    namespace: str = ''
    bag: Optional[str] = None        # the recorder's output folder, when recording

    def names(self) -> List[str]:
        return [p.name for p in self.processes]

    def __getitem__(self, name: str) -> Process:
        for p in self.processes:
            if p.name == name:
                return p
        raise KeyError(name)

    def startup_process(self, timeout: float = 60.0) -> Process:
        """The start-up sequence as a process of its own (what a launch file's ``autostart``
        starts; ``pendubot up`` runs the same sequence in its own monitor)."""
        return Process('start_trial', 'pendubot_bringup', 'start_trial',
                       args=(*self.startup.args(), '--timeout', format_value(float(timeout))),
                       node=False)


def record_args(bag: str, namespace: str = '') -> Tuple[str, ...]:
    """bag_recorder's arguments: every topic of the graph, or in a namespace every topic
    under it (the rig's own, not another rig's or the global /diagnostics)."""
    return (*(('--namespace', namespace) if namespace else ()), '-a', '-o', str(bag))


def default_sample_rate(plant: str) -> int:
    """The rig's rate for this plant set (1/sample_period) when the device accepts it, else
    1000 Hz: the driver then publishes joint_states at the rate the sim would."""
    try:
        from pendubot_driver.link import check_config
        from pendubot_model import load_plant
        p = load_plant(plant)
        rate = int(round(1.0 / p.sample_period))
        if check_config(rate, 50, p.counts_per_rev) is None:
            return rate
    except Exception:  # noqa: BLE001
        pass
    return 1000


def rig_graph(plant: str, target: str = 'top', device: str = 'sim', namespace: str = '',
              setpoints: Sequence[float] = (), cycle_period: float = 4.0,
              setpoint_step: float = 0.0, record: Optional[str] = None,
              params: Optional[Mapping[str, Mapping[str, Any]]] = None,
              vdev_link: Optional[str] = None, vdev_args: Sequence[str] = (),
              params_files: Sequence[str] = (), view: Optional[int] = None,
              nodes: Optional[Sequence[str]] = None) -> GraphSpec:
    """The graph of one rig.

    plant: a plant set name or file (every node's ``plant``); target: the controller's
    equilibrium; device: 'sim' (the simulator), 'virtual' (the virtual Arduino on a pty +
    the driver), 'emulated' (the firmware image in simavr on a pty + the driver) or a
    serial device path (the driver on the board); namespace: the rig's
    (see module docstring); setpoints (with cycle_period, setpoint_step): q1 values the
    supervisor cycles through once balanced; record: a bag folder for the recorder;
    params: per-node overrides {'sim'|'driver'|'supervisor'|'controller': {name: value}}
    (the controller's ``start_mode`` is the trial's start mode: the node itself starts
    idle); vdev_link: the virtual or emulated board's pty link (default a unique /tmp
    path); vdev_args: more arguments of that process;
    params_files: a rig's own params files, given to every node after config/ (a rig's
    identity: its driver's port, joint_sign, zero_pose, ...; keys ``/NS/driver`` or
    ``/**/driver``); view: serve the live view for Foxglove (``pendubot_bringup view``) on
    this port (0: its default port; None: no view); nodes: only these of the graph's
    processes (tests that play one node themselves).

    Start order: the recorder (so that it hears the start), the plant (virtual Arduino or
    emulated board, then driver; or sim), supervisor, controller, the view."""
    ns = namespace_of(namespace)
    over = {name: dict((params or {}).get(name, {})) for name in NODES}
    start_mode = over['controller'].pop('start_mode', START_MODE)
    procs: List[Process] = []
    if record:
        procs.append(Process('bag_recorder', 'pendubot_bag', 'bag_recorder',
                             args=record_args(record, ns), node=False))

    def node(name: str, own: Mapping[str, Any]) -> Process:
        pkg, exe = NODES[name]
        files = [*config_files(name, plant), *params_files]
        return Process(name, pkg, exe, params_files=tuple(str(f) for f in files),
                       params={'plant': plant, **own, **over[name]}, namespace=ns)

    if device == 'sim':
        procs.append(node('sim', {}))
        reset_to = tuple(float(v) for v in over['sim'].get('initial_state', HANGING))
    else:
        if device in BOARD_STANDINS:
            exe, pkg = BOARD_STANDINS[device]
            port = vdev_link or f'{DEFAULT_VDEV_LINK}-{uuid.uuid4().hex[:6]}'
            procs.append(Process(exe, pkg, exe,
                                 args=('--plant', plant, '--link', port, *vdev_args),
                                 node=False, ready_path=port))
        else:
            port = device
        procs.append(node('driver', {'port': port, 'auto_activate': True,
                                     'sample_rate': default_sample_rate(plant)}))
        reset_to = None
    sup: Dict[str, Any] = {}
    if setpoints:
        sup = {'setpoints': [float(s) for s in setpoints], 'cycle_period': float(cycle_period),
               'setpoint_step': float(setpoint_step)}
    procs.append(node('supervisor', sup))
    procs.append(node('controller', {'target': target, 'start_mode': 'idle'}))
    if view is not None:
        procs.append(Process('view', 'pendubot_bringup', 'view', node=False,
                             args=(*(('--port', str(int(view))) if view else ()),
                                   *(('--namespace', ns) if ns else ()))))
    # joint_states subscribers of the whole graph, also where a test plays some of it
    subscribers = sum(1 for p in procs if p.name in ('controller', 'bag_recorder', 'view'))
    if nodes is not None:
        procs = [p for p in procs if p.name in nodes]
    startup = Startup(start_mode=start_mode, reset_to=reset_to, subscribers=subscribers,
                      namespace=ns)
    return GraphSpec(tuple(procs), startup, ns, str(record) if record else None)


def bag_path(record_dir: str) -> str:
    """Where a run recorded to ``record_dir`` keeps its bag (its logs go to record_dir/logs)."""
    return str(record_dir).rstrip('/') + '/bag'


@dataclass(frozen=True)
class LaunchArgument:
    name: str
    sim_default: Optional[str]   # None: not an argument of the sim's launch file
    rig_default: str
    description: str
    choices: Optional[Tuple[str, ...]] = None


LAUNCH_ARGUMENTS = (
    LaunchArgument('plant', 'block1996_energy', 'block1996_energy',
                   'plant set: a config/plants name or a plant file (every node)'),
    LaunchArgument('target', 'top', 'top', "the controller's equilibrium", ('top', 'mid')),
    LaunchArgument('device', None, '/dev/ttyACM0',
                   "the board's serial device, 'virtual' (the virtual Arduino on a pty) or "
                   "'emulated' (the firmware image in simavr on a pty)"),
    LaunchArgument('namespace', '', '',
                   "the rig's namespace: all its topics, services and parameters under /NS "
                   "('' = none); several rigs share a ROS domain this way"),
    LaunchArgument('autostart', 'true', 'false',
                   'once the graph is connected: reset (sim), arm, swing up, as pendubot up '
                   'does; false: the controller stays idle until armed and switched',
                   ('true', 'false')),
    LaunchArgument('record', '', '', "record the rig's topics to DIR/bag ('' = no bag)"),
    LaunchArgument('view', '', '',
                   "serve the live view for Foxglove on this port ('' = off, 0 = its default "
                   'port 8765; docs/view.md)'),
    LaunchArgument('params_file', '', '',
                   "the rig's own params file, after config/ for every node ('' = none)"),
)


def launch_arguments(rig: bool) -> List[Tuple[str, str, str, Optional[Tuple[str, ...]]]]:
    """(name, default, description, choices) of the sim's (rig false) or the rig's launch
    file's arguments."""
    return [(a.name, a.rig_default if rig else a.sim_default, a.description, a.choices)
            for a in LAUNCH_ARGUMENTS if rig or a.sim_default is not None]


def within(outer: Optional[str], namespace: Optional[str]) -> str:
    """``namespace`` under ``outer`` (the namespace an including launch file pushed, launch's
    ``ros_namespace``), as ROS composes them: a relative one goes under it, an absolute one
    (``/rig1``) stays as it is; in canonical form (``namespace_of``)."""
    text = str(namespace or '').strip()
    if not outer or text.startswith('/'):
        return namespace_of(text)
    return namespace_of(namespace_of(outer) + namespace_of(text))


def launch_processes(values: Mapping[str, str], rig: bool, startup_timeout: float = 60.0,
                     outer_namespace: Optional[str] = None) -> List[Process]:
    """What a launch file starts for its arguments' values (strings, as launch gives them):
    ``rig_graph``'s processes, then with autostart the start-up sequence's process; the rig's
    namespace is ``namespace`` under ``outer_namespace`` (``within``)."""
    def flag(name: str) -> bool:
        text = str(values.get(name, '')).strip().lower()
        if text not in ('true', 'false', '1', '0', 'yes', 'no'):
            raise ValueError(f'{name}:={values.get(name)!r}: want true or false')
        return text in ('true', '1', 'yes')

    device = str(values['device']) if rig else 'sim'
    record = str(values.get('record') or '')
    view = str(values.get('view') or '').strip()
    if view and not view.isdigit():
        raise ValueError(f'view:={view!r}: want a port number, or empty for no view')
    spec = rig_graph(str(values['plant']), str(values['target']), device,
                     within(outer_namespace, values.get('namespace')),
                     record=bag_path(record) if record else None,
                     params_files=[f for f in [str(values.get('params_file') or '')] if f],
                     view=int(view) if view else None)
    procs = list(spec.processes)
    if flag('autostart'):
        procs.append(spec.startup_process(startup_timeout))
    return procs
