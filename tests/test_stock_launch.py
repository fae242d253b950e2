"""The graph driven with the stock ROS 2 Jazzy tools, as a lab types them (the real ``ros2``
command, installed into .venv from ../shared/ros2-tools; skipped with the reason where it is
not installed):

- ``ros2 launch pendubot_bringup sim.launch.py`` and ``rig.launch.py device:=virtual``, each
  with ``namespace:=``, ``autostart:=true`` and ``record:=DIR``: every node runs under /NS,
  the rig swings up and balances (KEEP_S at the top), a Ctrl-C (SIGINT to ``ros2 launch``) stops every process of
  the launch cleanly, and the bag in DIR/bag is complete and holds the rig's joint_states;
- README.md's ``ros2 run`` lines ("On a ROS 2 Jazzy install"), run exactly as written from
  the repository root: the three nodes swing up and balance by themselves, and a Ctrl-C in
  each terminal stops each cleanly;
- the installed launch files, evaluated by ``launch`` without starting anything, give the
  processes and command lines ``pendubot up`` starts (graph_spec), also under an including
  launch file's namespace;
- ``ros2 launch ... --show-args`` of both files gives the arguments and defaults of
  docs/lab.md's table, and the README names the sim's arguments.
"""
import math
import os
import re
import shlex
import signal
import subprocess
import time
from pathlib import Path

import pytest

from _stock_tools import require_ros2

ROOT = Path(__file__).resolve().parent.parent
PLANT = 'block1996_energy'
NS = 'rig7'
BALANCE_S = 150.0   # s to wait for the rig to balance (a loaded 2-core machine: generous)
STOP_S = 30.0       # s a Ctrl-C may take to stop every process (the launch's own escalation
#                     to SIGTERM and SIGKILL takes 5 + 5 s; a clean stop takes about 1 s)
MAX_REARMS = 2      # faults of a loaded machine cleared by arming again, as an operator would
TOP = round(math.pi, 4)
KEEP_S = 5.0        # s of the rig's time in balance at the top (within up.BALANCED_TOL)


# -- processes -------------------------------------------------------------------------
def _stat(pid):
    """(ppid, start time, state) of a live process, None when it is gone."""
    try:
        text = Path(f'/proc/{pid}/stat').read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(')') + 2:].split()
    return int(fields[1]), int(fields[19]), fields[0]


def _cmdline(pid):
    try:
        return Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
    except (FileNotFoundError, ProcessLookupError):
        return []


def descendants(root):
    """{pid: (start time, argv)} of every live process below ``root``, from /proc."""
    kids = {}
    for entry in os.listdir('/proc'):
        if entry.isdigit():
            st = _stat(int(entry))
            if st is not None:
                kids.setdefault(st[0], []).append((int(entry), st[1]))
    out, todo = {}, [root]
    while todo:
        for pid, start in kids.get(todo.pop(), []):
            out[pid] = (start, [a.decode(errors='replace') for a in _cmdline(pid) if a])
            todo.append(pid)
    return out


def survivors(procs):
    """Those of ``descendants``' processes still alive (same pid and start time, no zombie)."""
    left = {}
    for pid, (start, argv) in procs.items():
        st = _stat(pid)
        if st is not None and st[1] == start and st[2] != 'Z':
            left[pid] = argv
    return left


def executables(procs):
    """The installed executables among the processes: {'sim', 'controller', ...}."""
    out = set()
    for _, argv in procs.values():
        for a in argv[:2]:
            if '/lib/pendubot_' in a:
                out.add(Path(a).name)
    return out


def ctrl_c(pid, popens, group):
    """A Ctrl-C: SIGINT to the process ``pid`` alone or (``group``) to its process group, as
    a terminal sends it; returns the exit codes of ``popens`` once all have exited, None for
    one that has not within STOP_S."""
    os.killpg(pid, signal.SIGINT) if group else os.kill(pid, signal.SIGINT)
    deadline = time.monotonic() + STOP_S
    codes = []
    for p in popens:
        try:
            codes.append(p.wait(timeout=max(0.1, deadline - time.monotonic())))
        except subprocess.TimeoutExpired:
            codes.append(None)
    return codes


def kill_all(popens):
    for p in popens:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait(timeout=30)


def tool_env(ros_env, tmp_path):
    """The test's isolated ROS environment, with the tools' logs in the test's folder."""
    return dict(ros_env, ROS_LOG_DIR=str(tmp_path / 'ros-log'))


# -- watching the rig ------------------------------------------------------------------
def wait_balanced(mon, timeout, alive, start_done=lambda: True):
    """Spin the monitor until the rig has balanced at the top for KEEP_S of its samples'
    time; arm again (up to MAX_REARMS) after a fault latched once the trial began. Returns
    (whether it did, the faults it cleared)."""
    rearmed = []
    since = None   # sample stamp from which every status seen was in balance at the top
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end and alive():
        mon.spin_for(0.1)
        s = mon.stats
        if TOP in s.held and s.within_tol():
            since = s.t_last if since is None else since
            if s.t_last - since >= KEEP_S:
                return True, rearmed
        else:
            since = None
        st = mon.status
        if st is not None and st.fault and start_done() and len(rearmed) < MAX_REARMS:
            rearmed.append(st.fault_reason)
            try:
                mon.arm(20.0)
            except RuntimeError:
                pass
    return False, rearmed


def node_names(mon, wait_for, timeout=30.0):
    """The graph's (namespace, name) of nodes, once ``wait_for`` are all among them."""
    def names():
        return {(ns, n) for n, ns in mon.node.get_node_names_and_namespaces()}
    mon.spin_for(timeout, until=lambda: wait_for <= names())
    return names()


# -- ros2 launch -----------------------------------------------------------------------
@pytest.mark.parametrize('launch_file,args,plant_nodes', [
    ('sim.launch.py', [], {'sim'}),
    ('rig.launch.py', ['device:=virtual'], {'virtual_arduino', 'driver'}),
], ids=['sim', 'rig-virtual'])
def test_ros2_launch_balances_under_its_namespace_records_and_stops_on_ctrl_c(
        ros_env, tmp_path, launch_file, args, plant_nodes):
    from pendubot_bag import read_arrays, read_messages
    from pendubot_bag.reader import BagReader
    from pendubot_bringup.graph_spec import bag_path
    from pendubot_bringup.up import Monitor

    ros2 = require_ros2()
    record = tmp_path / 'rec'
    log_path = tmp_path / 'launch.log'
    cmd = [str(ros2), 'launch', 'pendubot_bringup', launch_file, f'namespace:={NS}',
           'autostart:=true', f'record:={record}', f'plant:={PLANT}', *args]
    with open(log_path, 'w') as log:
        launch = subprocess.Popen(cmd, env=tool_env(ros_env, tmp_path), stdout=log,
                                  stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                  start_new_session=True)
    mon = None

    def log_text():
        return log_path.read_text(errors='replace')

    try:
        mon = Monitor(name='stock_launch_test', namespace=NS)
        nodes = {'supervisor', 'controller', *({'sim', 'driver'} & plant_nodes)}
        names = node_names(mon, {(f'/{NS}', n) for n in nodes}, timeout=90.0)
        assert {(f'/{NS}', n) for n in nodes} <= names, (names, log_text()[-3000:])
        # none of the rig's nodes outside its namespace
        assert not {n for ns, n in names if ns == '/' and n in nodes}, names

        started = re.compile(r'\[start_trial-\d+\]: process has finished cleanly')
        balanced, rearmed = wait_balanced(
            mon, BALANCE_S, alive=lambda: launch.poll() is None,
            start_done=lambda: started.search(log_text()) is not None)
        stats = mon.stats
        assert balanced, \
            (stats.summary(PLANT, 'top'), rearmed, log_text()[-4000:])
        # autostart's one-shot start-up sequence did its job and ended (launch logs it a
        # moment after the process said so)
        mon.spin_for(30.0, until=lambda: started.search(log_text()) is not None)
        assert started.search(log_text()), log_text()[-3000:]
        if rearmed:
            print(f'armed again after faults: {rearmed}')
        mon.close()
        mon = None

        procs = descendants(launch.pid)
        assert executables(procs) == {'bag_recorder', 'supervisor', 'controller',
                                      *plant_nodes}, procs
        # the Ctrl-C: SIGINT to ros2 launch, which sends it on to each process
        codes = ctrl_c(launch.pid, [launch], group=False)
        left = survivors(procs)
    finally:
        if mon is not None:
            mon.close()
        kill_all([launch])
    text = log_text()
    assert codes == [0], (codes, text[-3000:])
    assert not left, (left, text[-3000:])
    assert 'process has died' not in text, text[-3000:]
    for name in ('bag_recorder', 'supervisor', 'controller', *plant_nodes):
        assert re.search(rf'\[{name}-\d+\]: process has finished cleanly', text), \
            (name, text[-3000:])

    # the bag: complete (the recorder closed it on the Ctrl-C) and the rig's own topics
    bag = bag_path(str(record))
    reader = BagReader(bag)
    assert reader.complete, bag
    topics = set(reader.topics())
    assert f'/{NS}/joint_states' in topics and f'/{NS}/supervisor/status' in topics, topics
    assert all(t.startswith(f'/{NS}/') for t in topics), topics
    js = read_arrays(bag, f'/{NS}/joint_states')
    assert len(js['t']) > 1000 and js['position'].shape[1] == 2
    modes = {m.mode for _, _, _, _, m in read_messages(bag, [f'/{NS}/supervisor/status'])}
    assert 'balance' in modes, modes


# -- ros2 run, node by node, as the README gives it ------------------------------------
def readme_ros2_run_lines():
    """The ``ros2 run`` lines of README.md's "On a ROS 2 Jazzy install" block."""
    text = (ROOT / 'README.md').read_text()
    section = text.split('## On a ROS 2 Jazzy install', 1)[1].split('\n## ', 1)[0]
    block = section.split('```sh', 1)[1].split('```', 1)[0]
    return [ln.split('#', 1)[0].strip() for ln in block.splitlines()
            if ln.strip().startswith('ros2 run ')]


def test_readme_ros2_run_nodes_swing_up_and_balance_and_stop_on_ctrl_c(ros_env, tmp_path):
    from pendubot_bringup.up import Monitor

    ros2 = require_ros2()
    lines = readme_ros2_run_lines()
    assert [shlex.split(ln)[2:4] for ln in lines] == [
        ['pendubot_sim', 'sim'], ['pendubot_control', 'controller'],
        ['pendubot_control', 'supervisor']], lines
    env = tool_env(ros_env, tmp_path)
    runs, logs = [], []
    mon = None
    try:
        for i, line in enumerate(lines):   # one terminal each, in the repository root
            logs.append(tmp_path / f'run{i}.log')
            with open(logs[-1], 'w') as log:
                runs.append(subprocess.Popen([str(ros2), *shlex.split(line)[1:]], cwd=ROOT,
                                             env=env, stdout=log, stderr=subprocess.STDOUT,
                                             stdin=subprocess.DEVNULL, start_new_session=True))

        def tails():
            return {p.read_text(errors='replace')[-1500:] for p in logs}

        mon = Monitor(name='stock_run_test')
        balanced, rearmed = wait_balanced(
            mon, BALANCE_S, alive=lambda: all(r.poll() is None for r in runs))
        stats = mon.stats
        assert balanced, \
            (stats.summary(PLANT, 'top'), rearmed, [r.poll() for r in runs], tails())
        if rearmed:
            print(f'armed again after faults: {rearmed}')
        mon.close()
        mon = None
        procs = {}
        for r in runs:
            procs.update(descendants(r.pid))
        assert executables(procs) == {'sim', 'controller', 'supervisor'}, procs
        codes = []
        for r in runs:
            codes += ctrl_c(r.pid, [r], group=True)
        left = survivors(procs)
    finally:
        if mon is not None:
            mon.close()
        kill_all(runs)
    assert codes == [0, 0, 0], (codes, tails())
    assert not left, left


# -- what the launch files start --------------------------------------------------------
def launched(launch_file, arguments, outer_namespace=None):
    """[(name, argv)] of the processes the installed launch file starts for ``arguments``, as
    ``launch`` evaluates it (no process started); ``outer_namespace``: the namespace an
    including launch file pushed (what launch_ros's PushROSNamespace sets)."""
    require_ros2()
    from launch import LaunchContext
    from launch.actions import ExecuteProcess
    from launch.launch_description_sources import \
        get_launch_description_from_python_launch_file
    from launch.utilities import perform_substitutions
    from pendubot_bringup.paths import prefixes
    path = next(p / 'share' / 'pendubot_bringup' / 'launch' / launch_file for p in prefixes()
                if (p / 'share' / 'pendubot_bringup' / 'launch' / launch_file).is_file())
    context = LaunchContext()
    context.launch_configurations.update(arguments)
    if outer_namespace:
        context.launch_configurations['ros_namespace'] = outer_namespace
    out, todo = [], [get_launch_description_from_python_launch_file(str(path))]
    while todo:
        entity = todo.pop(0)
        if isinstance(entity, ExecuteProcess):
            out.append((perform_substitutions(context, entity.name),
                        [perform_substitutions(context, part) for part in entity.cmd]))
        else:
            todo[0:0] = list(entity.visit(context) or [])
    return out


@pytest.mark.parametrize('outer', [None, '/lab'])
@pytest.mark.parametrize('launch_file,device', [('sim.launch.py', 'sim'),
                                                ('rig.launch.py', '/dev/ttyUSB3')])
def test_the_launch_files_start_the_graph_pendubot_up_starts(launch_file, device, outer):
    from pendubot_bringup.graph_spec import bag_path, rig_graph
    args = {'namespace': NS, 'record': '/tmp/runs/r7', 'target': 'mid', 'autostart': 'true',
            **({} if device == 'sim' else {'device': device})}
    got = launched(launch_file, args, outer)
    ns = f'{outer or ""}/{NS}'
    # pendubot up --plant block1996_energy --target mid --namespace NS --record /tmp/runs/r7
    spec = rig_graph(PLANT, 'mid', device, ns, record=bag_path('/tmp/runs/r7'))
    assert [argv for _, argv in got[:-1]] == [p.argv() for p in spec.processes]
    assert [name for name, _ in got] == [*spec.names(), 'start_trial']
    assert got[-1][1][1:-2] == spec.startup.args()
    for name, argv in got[:-1]:
        assert (f'__ns:={ns}' in argv) == (name not in ('bag_recorder', 'virtual_arduino'))
    # an absolute namespace stays as it is, under an including file's too
    top = launched(launch_file, {**args, 'namespace': '/top'}, outer)
    assert {a for _, argv in top for a in argv if a.startswith('__ns:=')} == {'__ns:=/top'}
    assert top[0][1][1:3] == ['--namespace', '/top']   # the recorder's


# -- the launch arguments and the docs -------------------------------------------------
def show_args(env, launch_file):
    """{name: default} of ``ros2 launch pendubot_bringup FILE --show-args``."""
    ros2 = require_ros2()
    r = subprocess.run([str(ros2), 'launch', 'pendubot_bringup', launch_file, '--show-args'],
                       env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    found = re.findall(r"^\s+'(\w+)':\n(?:.*\n)*?\s+\(default: '(.*)'\)$", r.stdout, re.M)
    assert found, r.stdout
    return dict(found)


def lab_table():
    """docs/lab.md's launch argument table: {name: (sim default or None, rig default)}."""
    text = (ROOT / 'docs' / 'lab.md').read_text()
    table = text.split('\n| launch argument |', 1)[1].split('\n\n', 1)[0]
    rows = [ln for ln in table.splitlines() if ln.startswith('| `')]

    def default(cell):
        if cell.strip() == '—':
            return None
        value = re.search(r'`([^`]*)`', cell).group(1)
        return '' if value == "''" else value
    out = {}
    for row in rows:
        cells = [c.strip() for c in row.strip('|').split('|')]
        if len(cells) == 4:
            out[re.search(r'`(\w+)`', cells[0]).group(1)] = (default(cells[1]),
                                                             default(cells[2]))
    return out


def test_show_args_of_both_launch_files_agree_with_the_docs(ros_env, tmp_path):
    env = tool_env(ros_env, tmp_path)
    sim, rig = show_args(env, 'sim.launch.py'), show_args(env, 'rig.launch.py')
    table = lab_table()
    assert {n: d for n, (d, _) in table.items() if d is not None} == sim
    assert {n: d for n, (_, d) in table.items()} == rig
    # the README's launch line names the sim's arguments
    readme = (ROOT / 'README.md').read_text()
    line = next(ln for ln in readme.splitlines()
                if ln.startswith('ros2 launch pendubot_bringup sim.launch.py'))
    assert set(re.findall(r'(\w+):=', line)) == set(sim), line
