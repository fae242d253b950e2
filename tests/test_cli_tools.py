"""The `pendubot param/topic/service/run` tools against a real node in another process."""
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).parent
PENDUBOT = [sys.executable, '-m', 'pendubot_tools.cli']


def pendubot(env, *args, timeout=30):
    return subprocess.run(PENDUBOT + list(args), env=env, capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def param_node(ros_env):
    proc = subprocess.Popen([sys.executable, str(HERE / 'nodes' / 'param_node.py')], env=ros_env)
    try:
        yield proc
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_param_set_get_and_refusal_keeps_old_value(ros_env, param_node):
    assert pendubot(ros_env, 'param', 'get', '/param_node', 'gain').stdout.strip() == '1.5'
    ok = pendubot(ros_env, 'param', 'set', '/param_node', 'gain', '3')  # an int, sent as a double
    assert ok.returncode == 0, ok.stderr
    assert pendubot(ros_env, 'param', 'get', '/param_node', 'gain').stdout.strip() == '3.0'

    refused = pendubot(ros_env, 'param', 'set', '/param_node', 'gain', '-2')
    assert refused.returncode == 1
    assert 'gain must be >= 0' in refused.stderr
    assert pendubot(ros_env, 'param', 'get', '/param_node', 'gain').stdout.strip() == '3.0'

    short = pendubot(ros_env, 'param', 'set', '/param_node', 'weights', '[1, 2]')
    assert short.returncode == 1 and 'needs 4 values' in short.stderr
    dump = pendubot(ros_env, 'param', 'dump', '/param_node').stdout
    assert 'weights:' in dump and '- 1.0' in dump and 'gain: 3.0' in dump
    described = pendubot(ros_env, 'param', 'describe', '/param_node', 'gain').stdout
    assert 'double' in described and 'range: [-10.0, 10.0]' in described


def test_param_unknown_node_is_a_clear_error(ros_env):
    out = pendubot(ros_env, 'param', '--timeout', '0.5', 'get', '/nobody_here', 'gain')
    assert out.returncode == 2 and 'not found' in out.stderr


def test_topic_echo_hz_and_service_call(ros_env, param_node):
    echo = pendubot(ros_env, 'topic', 'echo', '/gain_echo', '--once', '--timeout', '10')
    assert echo.returncode == 0 and 'data: 1.5' in echo.stdout
    hz = pendubot(ros_env, 'topic', 'hz', '/gain_echo', '--window', '1.0', '--timeout', '10')
    rate = float(hz.stdout.split('average rate:')[1].split()[0])
    assert 10 < rate < 80  # published at 50 Hz; wide band: this is not a timing test
    call = pendubot(ros_env, 'service', 'call', '/toggle', 'std_srvs/srv/SetBool', '{data: true}')
    assert call.returncode == 0 and 'toggled to True' in call.stdout
    inferred = pendubot(ros_env, 'service', 'call', '/toggle', '{data: false}')
    assert inferred.returncode == 0 and 'toggled to False' in inferred.stdout
    bad = pendubot(ros_env, 'service', 'call', '/toggle', 'std_srvs/srv/SetBool', '{nope: 1}')
    assert bad.returncode == 2 and 'no field' in bad.stderr


def test_run_finds_installed_executables(ros_env):
    out = pendubot(ros_env, 'run', 'pendubot_bringup', 'no_such_exe')
    assert out.returncode == 2 and 'no executable' in out.stderr
    listing = pendubot(ros_env, 'run', 'pendubot_control')
    assert 'controller' in listing.stdout and 'supervisor' in listing.stdout


@pytest.mark.parametrize('args, words', [
    (['quality', '--no-ros', '--set', 'estimator=bogus'],
     ['estimator: must be one of fd3, kalman, measured', "'bogus'"]),
    (['robustness', '--set', 'balance_R=-1'], ['balance_R: -1.0 outside']),
    (['timing', '--set', 'rate=500', '--set', 'nope=1'], ["unknown parameter 'nope'"]),
    (['quality', '--no-ros', '--plants', 'block1996_energy', '--set', 'target=mid',
      '--set', 'setpoint_q1=1.5708'], ['setpoint q1', 'uncontrollable']),
    # refused toward mid only: checked at each target the command runs, not the rig's default
    (['quality', '--no-ros', '--plants', 'block1996_energy', '--set',
      'swingup_method=noncollocated'], ['toward the top only', '(target mid)'])])
def test_bench_refuses_a_bad_set_before_it_runs(args, words):
    # the controller's own checks (ControllerConfig, then PendubotController on each rig),
    # once, before any run: one line naming the key and the reason, exit 2, nothing run
    out = subprocess.run(PENDUBOT + ['bench', *args], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, (out.returncode, out.stdout[-2000:], out.stderr[-2000:])
    assert out.stdout == '', out.stdout[-2000:]
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f'pendubot bench {args[0]}: --set: '), lines
    for w in words:
        assert w in lines[0], (w, lines[0])


RIG_TOPICS = ('joint_states', 'effort_command', 'supervisor/enable', 'plant/status',
              'controller/state', 'supervisor/status', 'robot_description')
RIG_SERVICES = ('supervisor/arm', 'supervisor/cycle_setpoint', 'controller/set_mode',
                'controller/set_setpoint', 'sim/reset', 'sim/inject_nan')


def test_listings_wait_for_discovery_to_settle(ros_env, tmp_path):
    """Two namespaced rigs in one domain: `topic list` and `service list`, each a new
    participant, list every name of both rigs, as a long-lived node in the graph sees them
    (a listing after a fixed second missed whole rigs' topics)."""
    import rclpy
    from pendubot_bringup.graph import Graph, start_sim_graph

    rigs = ('rigA', 'rigB')
    topics = {f'/{ns}/{t}' for ns in rigs for t in RIG_TOPICS} | {'/diagnostics', '/rosout'}
    services = {f'/{ns}/{s}' for ns in rigs for s in RIG_SERVICES}
    graphs = [Graph(env=ros_env, log_dir=tmp_path / ns) for ns in rigs]
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node('listing_oracle', context=ctx, start_parameter_services=False)
    try:
        for g, ns in zip(graphs, rigs):
            start_sim_graph(g, 'block1996_energy', namespace=ns)
        # the graph is up: a node that has been in it all along sees every name
        end = time.time() + 90
        while time.time() < end and not (
                topics <= {n for n, _ in node.get_topic_names_and_types()}
                and services <= {n for n, _ in node.get_service_names_and_types()}):
            time.sleep(0.1)
        seen = {n for n, _ in node.get_topic_names_and_types()}
        assert topics <= seen, sorted(topics - seen)
        assert not any(g.dead() for g in graphs), [g.dead() for g in graphs]

        listed = pendubot(ros_env, 'topic', 'list', timeout=60)
        assert listed.returncode == 0, listed.stderr
        assert topics <= set(listed.stdout.split()), sorted(topics - set(listed.stdout.split()))
        only_a = pendubot(ros_env, 'topic', 'list', '--namespace', 'rigA', timeout=60)
        names = set(only_a.stdout.split())
        assert {t for t in topics if t.startswith('/rigA/')} <= names and all(
            n.startswith('/rigA/') for n in names), sorted(names)
        listed = pendubot(ros_env, 'service', 'list', timeout=60)
        assert listed.returncode == 0, listed.stderr
        assert services <= set(listed.stdout.split()), sorted(services - set(listed.stdout.split()))
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for g in graphs:
            g.stop()
