"""Process helpers for node graphs: spawn the installed node executables with the same
``--ros-args`` that ``ros2 run`` would get, watch them, tear them down.

Used by ``pendubot up``, the graph tests and the benchmarks. No rclpy here.

    with Graph(env=ros_env(domain_id=123), log_dir='runs/x/logs') as g:
        g.start_node('sim', 'pendubot_sim', 'sim', params_file=config_file('sim'),
                     params={'plant': 'quanser_mck'})
        ...
        g.dead()          # [(name, returncode)] of children that exited
    # leaving the block: SIGINT, then SIGTERM, then SIGKILL after grace periods
"""
from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

from pendubot_bringup.paths import find_executable


# -- where things are ------------------------------------------------------------------
def config_dir() -> Path:
    """The config directory: pendubot_model.params.config_dir() when it resolves, else the
    package share ``pendubot_bringup/config``."""
    try:
        from pendubot_model.params import config_dir as model_config_dir
        d = Path(model_config_dir())
        if d.is_dir():
            return d
    except (ImportError, FileNotFoundError):
        pass
    from pendubot_bringup.paths import prefixes
    for prefix in prefixes():
        d = prefix / 'share' / 'pendubot_bringup' / 'config'
        if d.is_dir():
            return d
    raise FileNotFoundError('no config directory (set PENDUBOT_CONFIG_DIR)')


def config_file(node: str) -> Optional[Path]:
    """config/<node>.yaml, or None when there is none."""
    p = config_dir() / f'{node}.yaml'
    return p if p.is_file() else None


def config_files(node: str, plant: Optional[str] = None) -> List[Path]:
    """The params files of a node, in the order ROS applies them (later ones win):
    config/<node>.yaml, then the plant's overlay config/<node>/<plant>.yaml if there is one."""
    files = [config_file(node)]
    if plant:
        overlay = config_dir() / node / f'{plant}.yaml'
        files.append(overlay if overlay.is_file() else None)
    return [f for f in files if f is not None]


# -- command lines ---------------------------------------------------------------------
def format_value(v) -> str:
    """A parameter value as ``-p name:=VALUE`` wants it (YAML; floats keep their dot)."""
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        if math.isnan(v):
            return '.nan'
        if math.isinf(v):
            return '.inf' if v > 0 else '-.inf'
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple)):
        return '[' + ','.join(format_value(x) for x in v) + ']'
    return str(v)


def node_command(package: str, executable: str, params_file=None,
                 params: Optional[Mapping] = None, remaps: Optional[Mapping] = None,
                 extra_ros_args: Sequence[str] = ()) -> List[str]:
    """argv of ``ros2 run PACKAGE EXECUTABLE --ros-args --params-file F -p k:=v ...``."""
    files = [params_file] if isinstance(params_file, (str, os.PathLike)) else list(params_file or [])
    return [str(find_executable(package, executable)), '--ros-args',
            *ros_arguments(files, params, remaps), *extra_ros_args]


def ros_arguments(params_files: Iterable = (), params: Optional[Mapping] = None,
                  remaps: Optional[Mapping] = None) -> List[str]:
    """What follows ``--ros-args``: ``--params-file F`` in order (later files win),
    ``-p name:=value``, ``-r from:=to`` (``__ns:=/NS`` puts the node in a namespace)."""
    out: List[str] = []
    for f in params_files:
        if f is not None:
            out += ['--params-file', str(f)]
    for k, v in (params or {}).items():
        out += ['-p', f'{k}:={format_value(v)}']
    for a, b in (remaps or {}).items():
        out += ['-r', f'{a}:={b}']
    return out


def ros_env(domain_id: Optional[int] = None, localhost: bool = True,
            base: Optional[Mapping] = None) -> Dict[str, str]:
    """Environment for a child graph: ROS_DOMAIN_ID, localhost discovery, the venv on
    AMENT_PREFIX_PATH, unbuffered output."""
    env = dict(os.environ if base is None else base)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(int(domain_id))
    if localhost:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes)
    env['PYTHONUNBUFFERED'] = '1'
    return env


def random_domain_id() -> int:
    """A ROS_DOMAIN_ID in 100..230 (clear of the default 0 and of each other's, by pid and
    time), so that concurrent graphs on one machine do not discover each other."""
    return random.Random(os.getpid() ^ time.time_ns()).randint(100, 230)


def isolated_env(base: Optional[Mapping] = None) -> Dict[str, str]:
    """``ros_env`` for a graph of its own: a random ROS_DOMAIN_ID, localhost discovery."""
    return ros_env(domain_id=random_domain_id(), base=base)


# -- processes -------------------------------------------------------------------------
class Child:
    def __init__(self, name: str, cmd: List[str], popen: subprocess.Popen, log: Optional[Path]):
        self.name, self.cmd, self.popen, self.log = name, cmd, popen, log
        self.started = time.time()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self):
        return self.popen.poll()

    def log_text(self) -> str:
        if self.log is None or not self.log.exists():
            return ''
        return self.log.read_text(errors='replace')

    def __repr__(self):
        return f'Child({self.name}, pid {self.pid}, rc {self.poll()})'


class Graph:
    """A set of child processes, each in its own session (so a terminal's Ctrl-C reaches
    only the launcher, which forwards SIGINT). Output goes to ``log_dir/<name>.log`` when
    log_dir is given, else to this process's stderr."""

    def __init__(self, env: Optional[Mapping] = None, log_dir=None, grace: float = 5.0):
        self.env = dict(env) if env is not None else ros_env()
        self.log_dir = Path(log_dir) if log_dir is not None else None
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        self.grace = grace
        self.children: Dict[str, Child] = {}
        self.reported_dead = set()

    def start(self, name: str, cmd: List[str], env: Optional[Mapping] = None) -> Child:
        if name in self.children and self.children[name].poll() is None:
            raise RuntimeError(f'{name} is already running')
        log = None
        if self.log_dir is not None:
            log = self.log_dir / f'{name}.log'
            out = open(log, 'ab')
        else:
            out = sys.stderr
        popen = subprocess.Popen(cmd, env=dict(env or self.env), stdin=subprocess.DEVNULL,
                                 stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        if log is not None:
            out.close()
        child = Child(name, cmd, popen, log)
        self.children[name] = child
        return child

    def start_node(self, name: str, package: str, executable: str, params_file=None,
                   params: Optional[Mapping] = None, remaps: Optional[Mapping] = None,
                   extra_ros_args: Sequence[str] = (), env: Optional[Mapping] = None) -> Child:
        return self.start(name, node_command(package, executable, params_file, params, remaps,
                                             extra_ros_args), env)

    def __getitem__(self, name: str) -> Child:
        return self.children[name]

    def dead(self) -> List[Tuple[str, int]]:
        """Children that have exited: [(name, returncode)]."""
        return [(n, c.poll()) for n, c in self.children.items() if c.poll() is not None]

    def newly_dead(self) -> List[Tuple[str, int]]:
        out = [(n, rc) for n, rc in self.dead() if n not in self.reported_dead]
        self.reported_dead.update(n for n, _ in out)
        return out

    def signal(self, name: str, sig: int) -> None:
        c = self.children[name]
        if c.poll() is None:
            os.kill(c.pid, sig)

    def kill(self, name: str) -> float:
        """SIGKILL one child; returns the time.time() of the kill."""
        t = time.time()
        self.signal(name, signal.SIGKILL)
        self.children[name].popen.wait()
        return t

    def stop(self, names: Optional[Iterable[str]] = None, grace: Optional[float] = None) -> Dict[str, int]:
        """SIGINT, wait `grace`; SIGTERM, wait 2 s; SIGKILL. Returns {name: returncode}."""
        grace = self.grace if grace is None else grace
        kids = [self.children[n] for n in (names or list(self.children))]
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 5.0)):
            alive = [c for c in kids if c.poll() is None]
            if not alive:
                break
            for c in alive:
                try:
                    os.kill(c.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.time() + wait
            while time.time() < deadline and any(c.poll() is None for c in alive):
                time.sleep(0.02)
        return {c.name: c.poll() for c in kids}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False


# -- a graph description ---------------------------------------------------------------
def start_spec(graph: Graph, spec, timeout: float = 10.0) -> Graph:
    """Start the processes of a ``graph_spec.GraphSpec`` in its order, waiting for each
    one's ``ready_path`` (up to ``timeout`` s; RuntimeError with its log if it does not
    appear or the process exits)."""
    for p in spec.processes:
        child = graph.start(p.name, p.argv())
        if p.ready_path is None:
            continue
        deadline = time.time() + timeout
        while not os.path.exists(p.ready_path):
            if child.poll() is not None or time.time() > deadline:
                raise RuntimeError(f'{p.name} did not create {p.ready_path} '
                                   f'(exit code {child.poll()}); {child.log_text()[-500:]}')
            time.sleep(0.02)
    return graph


def start_sim_graph(graph: Graph, plant: str, target: str = 'top',
                    setpoints: Sequence[float] = (), sim_params: Optional[Mapping] = None,
                    controller_params: Optional[Mapping] = None,
                    supervisor_params: Optional[Mapping] = None,
                    nodes: Sequence[str] = ('sim', 'supervisor', 'controller'),
                    namespace: str = '') -> Graph:
    """Start sim, supervisor and controller as ``pendubot up`` does
    (``graph_spec.rig_graph``: config/<node>.yaml and the plant's overlay, plant everywhere,
    target for the controller, which starts idle, setpoints for the supervisor)."""
    from pendubot_bringup.graph_spec import rig_graph
    spec = rig_graph(plant, target, 'sim', namespace, setpoints, nodes=nodes, params={
        'sim': sim_params or {}, 'controller': controller_params or {},
        'supervisor': supervisor_params or {}})
    return start_spec(graph, spec)
