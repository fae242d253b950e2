"""The graph description (pendubot_bringup.graph_spec) that `pendubot up` and the launch
files both start, and the launch files' layer over it (pure: no process, no rclpy)."""
import ast
from pathlib import Path

import pytest
import yaml

from pendubot_bringup import graph_spec as G
from pendubot_bringup.graph import config_dir
from pendubot_model.paramspec import node_section

ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'src' / 'pendubot_bringup' / 'launch'


def find(package, executable):
    return f'/prefix/lib/{package}/{executable}'


def ros_arg_pairs(argv, flag):
    return [argv[i + 1] for i, a in enumerate(argv) if a == flag]


def test_the_sim_graph_in_start_order_with_its_config_files():
    spec = G.rig_graph('block1996_energy')
    assert spec.names() == ['sim', 'supervisor', 'controller']
    for p in spec.processes:
        files = [Path(f) for f in p.params_files]
        assert files[0] == config_dir() / f'{p.name}.yaml'
        assert p.params['plant'] == 'block1996_energy' and p.namespace == ''
        argv = p.argv(find)
        assert argv[0] == find(*G.NODES[p.name]) and argv[1] == '--ros-args'
        assert '__ns:=' not in ' '.join(argv)
    # the plant's overlay after the node's file (later files win)
    assert [Path(f).name for f in spec['controller'].params_files] == \
        ['controller.yaml', 'block1996_energy.yaml']
    # the controller starts idle; the trial's start-up switches it to swing-up
    assert spec['controller'].params['start_mode'] == 'idle'
    assert spec['controller'].params['target'] == 'top'
    assert spec.startup == G.Startup('swingup', G.HANGING, 1, '')


def test_a_namespace_puts_every_node_under_it_and_only_there():
    spec = G.rig_graph('quanser_mck', namespace='rig1', record='/tmp/r/bag')
    assert spec.namespace == '/rig1'
    assert spec.names() == ['bag_recorder', 'sim', 'supervisor', 'controller']
    for p in spec.processes:
        argv = p.argv(find)
        if p.node:
            assert ros_arg_pairs(argv, '-r') == ['__ns:=/rig1'], argv
        else:
            assert '--ros-args' not in argv
    rec = spec['bag_recorder'].argv(find)
    assert rec[1:] == ['--namespace', '/rig1', '-a', '-o', '/tmp/r/bag']
    assert spec.startup.namespace == '/rig1' and spec.startup.subscribers == 2
    assert spec.startup.args() == ['--start-mode', 'swingup', '--subscribers', '2',
                                   '--reset-to', '0.0,0.0,0.0,0.0', '--namespace', '/rig1']


@pytest.mark.parametrize('node', sorted(G.NODES))
def test_the_config_files_apply_in_any_namespace(node):
    # rcl applies a section to a node when its key matches the node's full name: the
    # wildcard key matches /sim and /rig1/sim alike (a bare 'sim' key only /sim)
    data = yaml.safe_load((config_dir() / f'{node}.yaml').read_text())
    assert list(data) == [f'/**/{node}'], list(data)
    assert node_section(data, node)


def test_overlays_apply_in_any_namespace():
    for f in sorted((config_dir() / 'controller').glob('*.yaml')):
        assert list(yaml.safe_load(f.read_text())) == ['/**/controller'], f


@pytest.mark.parametrize('text,canonical', [
    ('', ''), ('/', ''), ('rig1', '/rig1'), ('/rig1/', '/rig1'), ('lab/rig_2', '/lab/rig_2')])
def test_namespace_forms(text, canonical):
    assert G.namespace_of(text) == canonical


@pytest.mark.parametrize('text', ['1rig', 'rig-1', 'a//b', 'rig 1', '~rig'])
def test_namespaces_ros_refuses_are_refused_with_a_reason(text):
    with pytest.raises(ValueError, match='namespace'):
        G.namespace_of(text)


def test_names_resolve_under_the_namespace():
    assert G.resolve('joint_states', 'rig1') == '/rig1/joint_states'
    assert G.resolve('controller/set_mode', '/rig1') == '/rig1/controller/set_mode'
    assert G.resolve('controller', '') == '/controller'
    assert G.resolve('/diagnostics', 'rig1') == '/diagnostics'


def test_overrides_win_and_start_mode_goes_to_the_start_up():
    spec = G.rig_graph('block1996_energy', 'mid', params={
        'sim': {'initial_state': [0.3, 0.0, 0.0, 0.0], 'thread_priority': 0},
        'controller': {'start_mode': 'balance', 'model_adapt': False}},
        setpoints=(3.0, 3.2), cycle_period=3.0)
    c = spec['controller'].params
    assert c['start_mode'] == 'idle' and c['model_adapt'] is False and c['target'] == 'mid'
    assert spec.startup.start_mode == 'balance'
    assert spec.startup.reset_to == (0.3, 0.0, 0.0, 0.0)
    assert spec['sim'].params['thread_priority'] == 0
    sup = spec['supervisor'].params
    assert sup['setpoints'] == [3.0, 3.2] and sup['cycle_period'] == 3.0
    argv = spec['supervisor'].argv(find)
    assert 'setpoints:=[3.0,3.2]' in ros_arg_pairs(argv, '-p')


def test_the_rig_graph_drives_the_board_and_resets_nothing():
    spec = G.rig_graph('kourtikakis2014', device='/dev/ttyACM1', namespace='rig2',
                       params_files=['/labs/rig2.yaml'])
    assert spec.names() == ['driver', 'supervisor', 'controller']
    d = spec['driver']
    assert d.params['port'] == '/dev/ttyACM1' and d.params['auto_activate'] is True
    assert d.params['sample_rate'] == G.default_sample_rate('kourtikakis2014')
    assert spec.startup.reset_to is None
    assert '--reset-to' not in spec.startup.args()
    # the rig's own file comes after config/ for every node
    for p in spec.processes:
        assert p.params_files[-1] == '/labs/rig2.yaml'


@pytest.mark.parametrize('device,board', [('virtual', 'virtual_arduino'),
                                          ('emulated', 'emulated_board')])
def test_the_board_stand_in_comes_up_before_the_driver_on_its_link(device, board):
    spec = G.rig_graph('block1996_energy', device=device, vdev_link='/tmp/x-vdev')
    assert spec.names() == [board, 'driver', 'supervisor', 'controller']
    v = spec[board]
    assert not v.node and v.ready_path == '/tmp/x-vdev'
    assert v.argv(find)[1:] == ['--plant', 'block1996_energy', '--link', '/tmp/x-vdev']
    assert spec['driver'].params['port'] == '/tmp/x-vdev'


def test_nodes_selects_from_the_graph():
    assert G.rig_graph('block1996_energy', nodes=('sim', 'supervisor')).names() == \
        ['sim', 'supervisor']


# -- the launch files ------------------------------------------------------------------
def test_launch_arguments_of_the_sim_and_the_rig():
    sim = {n: (d, c) for n, d, _, c in G.launch_arguments(rig=False)}
    rig = {n: (d, c) for n, d, _, c in G.launch_arguments(rig=True)}
    for name in ('plant', 'target', 'namespace', 'autostart', 'record'):
        assert name in sim and name in rig
    assert 'device' not in sim and rig['device'][0] == '/dev/ttyACM0'
    assert sim['autostart'][0] == 'true' and rig['autostart'][0] == 'false'
    assert sim['target'][1] == ('top', 'mid')


def test_launch_processes_are_ups_graph_plus_the_start_up_sequence():
    values = {'plant': 'quanser_mck', 'target': 'top', 'namespace': 'rig1',
              'autostart': 'true', 'record': '/tmp/runs/rig1', 'params_file': ''}
    procs = G.launch_processes(values, rig=False)
    spec = G.rig_graph('quanser_mck', 'top', 'sim', 'rig1', record='/tmp/runs/rig1/bag')
    assert [p.argv(find) for p in procs[:-1]] == [p.argv(find) for p in spec.processes]
    start = procs[-1]
    assert start.name == 'start_trial' and start.package == 'pendubot_bringup'
    assert start.argv(find)[1:-2] == spec.startup.args()
    # without autostart the controller stays idle: nothing switches it
    values['autostart'] = 'false'
    assert [p.name for p in G.launch_processes(values, rig=False)] == spec.names()
    values['autostart'] = 'maybe'
    with pytest.raises(ValueError, match='autostart'):
        G.launch_processes(values, rig=False)


def test_a_launch_files_namespace_goes_under_an_including_files():
    assert G.within(None, 'rig1') == G.within('', '/rig1') == '/rig1'
    assert G.within('/lab', 'rig1') == G.within('lab/', 'rig1/') == '/lab/rig1'
    assert G.within('/lab', '/rig1') == '/rig1'     # absolute: stays
    assert G.within('/lab', '') == '/lab' and G.within(None, '') == ''
    values = {'plant': 'quanser_mck', 'target': 'top', 'namespace': 'rig1', 'autostart': 'false'}
    procs = G.launch_processes(values, rig=False, outer_namespace='/lab')
    assert procs[0].namespace == '/lab/rig1'
    with pytest.raises(ValueError, match='namespace'):
        G.within('/lab', 'rig-1')


def test_the_view_is_the_last_process_in_the_rigs_namespace_and_a_subscriber():
    plain = G.rig_graph('block1996_energy', namespace='rig1')
    spec = G.rig_graph('block1996_energy', namespace='rig1', view=8766)
    assert spec.names() == plain.names() + ['view']
    view = spec['view']
    assert (view.package, view.executable) == ('pendubot_bringup', 'view')
    assert view.argv(find)[1:] == ['--port', '8766', '--namespace', '/rig1']
    assert spec.startup.subscribers == plain.startup.subscribers + 1
    assert G.rig_graph('block1996_energy', view=0)['view'].argv(find)[1:] == []
    values = {n: d for n, d, _, _ in G.launch_arguments(rig=False)}
    values['view'] = '8770'
    assert G.launch_processes(values, rig=False)[-2].argv(find)[1:] == ['--port', '8770']
    values['view'] = 'yes'
    with pytest.raises(ValueError, match='view'):
        G.launch_processes(values, rig=False)


@pytest.mark.parametrize('device,board', [('virtual', 'virtual_arduino'),
                                          ('emulated', 'emulated_board')])
def test_the_rig_launch_uses_the_device(device, board):
    values = {n: d for n, d, _, _ in G.launch_arguments(rig=True)}
    values['device'] = device
    names = [p.name for p in G.launch_processes(values, rig=True)]
    assert names == [board, 'driver', 'supervisor', 'controller']


def test_the_start_up_sequence_parses_its_own_arguments():
    from pendubot_bringup.start_trial import build_parser
    st = G.rig_graph('block1996_energy', namespace='rig1', record='/tmp/b').startup
    a = build_parser().parse_args(st.args())
    assert (a.namespace, a.start_mode, a.subscribers) == ('/rig1', 'swingup', 2)
    assert tuple(float(v) for v in a.reset_to.split(',')) == st.reset_to


def _imports(tree):
    out = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Import):
            out |= {a.name for a in n.names}
        elif isinstance(n, ast.ImportFrom):
            out.add(n.module)
    return out


@pytest.mark.parametrize('name,rig', [('sim.launch.py', False), ('rig.launch.py', True)])
def test_launch_files_are_a_thin_layer_over_the_description(name, rig):
    # `launch` is not installable from PyPI: the files are compiled and read, and all they
    # do is call the one layer that turns graph_spec into launch actions
    path = LAUNCH / name
    tree = ast.parse(path.read_text(), str(path))
    compile(tree, str(path), 'exec')
    assert _imports(tree) == {'pendubot_bringup.launch_actions'}
    gen = [n for n in tree.body if isinstance(n, ast.FunctionDef)]
    assert [f.name for f in gen] == ['generate_launch_description']
    call = gen[0].body[-1].value
    assert call.func.id == 'launch_description'
    assert [(k.arg, k.value.value) for k in call.keywords] == [('rig', rig)]


def test_the_launch_layer_starts_only_what_the_description_gives():
    path = ROOT / 'src' / 'pendubot_bringup' / 'pendubot_bringup' / 'launch_actions.py'
    tree = ast.parse(path.read_text())
    assert _imports(tree) <= {'__future__', 'pendubot_bringup', 'launch', 'launch.actions'}
    used = {n.attr for n in ast.walk(tree)
            if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
            and n.value.id == 'graph_spec'}
    assert used == {'launch_arguments', 'launch_processes'}
    # every process goes to launch with the command line `pendubot up` gives it
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, 'id', '') == 'ExecuteProcess']
    assert len(calls) == 1
    cmd = {k.arg: k.value for k in calls[0].keywords}['cmd']
    assert isinstance(cmd, ast.Call) and cmd.func.attr == 'argv' and not cmd.args


def test_setup_installs_both_launch_files_and_the_start_up_entry_point():
    text = (ROOT / 'src' / 'pendubot_bringup' / 'setup.py').read_text()
    assert "glob('launch/*.py')" in text
    assert 'start_trial = pendubot_bringup.start_trial:main' in text
    assert {p.name for p in LAUNCH.glob('*.py')} >= {'sim.launch.py', 'rig.launch.py'}


@pytest.mark.process
def test_pendubot_up_imports_neither_launch_nor_launch_ros():
    # the pip-only machine has neither: only the launch files (launch_actions) use launch
    import subprocess
    import sys
    code = ("import sys, pendubot_bringup.up, pendubot_bringup.start_trial, pendubot_tools.cli; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('launch', 'launch_ros')))")
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == '[]', (r.stdout, r.stderr)


def test_up_takes_overrides_in_its_own_form_and_in_ros2s():
    from pendubot_bringup.up import _extra_params
    out = _extra_params(['controller.fill_in=false', 'controller.rate:=250',
                         'sim.initial_state:=[0.1, 0, 0, 0]'])
    assert out['controller'] == {'fill_in': False, 'rate': 250}
    assert out['sim'] == {'initial_state': [0.1, 0, 0, 0]}
    for bad in ('fill_in=false', 'view.x=1', 'controller.rate'):
        with pytest.raises(SystemExit, match='want NODE.NAME=VALUE'):
            _extra_params([bad])
