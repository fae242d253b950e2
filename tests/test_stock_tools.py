"""The graph driven with the stock ROS 2 command line (ros2cli, installed into .venv from
../shared/ros2-tools), as a lab types it: `ros2 lifecycle` on the driver with the virtual
Arduino; on one balancing rig in a namespace, `ros2 param set/get/dump/load`, `ros2 topic
echo` of every message type of pendubot_msgs the graph publishes, a loop of `ros2 topic hz`,
`topic echo`, `param dump` and `node list` beside the loop, and `ros2 service call` of every
service docs/interfaces.md lists.

The ros2 daemon runs for every test (``Daemon``): the tools' listings and their "is the node
there" checks go through it (without it each command spins half a second and may miss part
of the graph; with none running, a command starts one).
"""
import math
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
import yaml

from _stock_tools import Daemon, require_ros2, ros2

pytestmark = pytest.mark.process

ROOT = Path(__file__).resolve().parents[1]
PLANT = 'block1996_energy'
NS = 'rig1'
SETPOINTS = (math.pi - 0.1, math.pi)   # the supervisor's list, stepped only on cycle_setpoint


def _out(r):
    return r.stdout + r.stderr


# -- the driver's lifecycle ---------------------------------------------------------------
def test_lifecycle_of_the_driver(ros_env):
    """configure, activate, deactivate, cleanup with `ros2 lifecycle set /driver`, each state
    read back with `ros2 lifecycle get`; a stand-in supervisor grants torque and a stand-in
    controller commands 0.3 N*m all along: the virtual Arduino applies it only while the
    driver is active, zero in every other state."""
    from _driver_common import Probe, device_time_base, start_driver, start_virtual

    require_ros2()
    link = f'/tmp/pendubot-vdev-{uuid.uuid4().hex[:8]}'
    procs, probe = [], None
    try:
        with Daemon(ros_env):
            va = start_virtual(ros_env, link, '--plant', PLANT)
            procs.append(va)
            drv = start_driver(ros_env, link)
            procs.append(drv)
            probe = Probe()
            probe.grant()
            probe.effort = 0.3   # N*m, under the grant's 1.0 limit

            def get():
                r = ros2(ros_env, 'lifecycle', 'get', '/driver', timeout=90)
                assert r.returncode == 0, _out(r)
                return r.stdout.split()[0]

            def set_(transition):
                r = ros2(ros_env, 'lifecycle', 'set', '/driver', transition, timeout=90)
                assert r.returncode == 0 and 'Transitioning successful' in r.stdout, \
                    (transition, _out(r), drv.log())
                return time.monotonic()

            def applied(t0, seconds=0.7):
                """out_mv of the device's STATUS lines from t0 + 0.1 s on (device time),
                over `seconds`."""
                time.sleep(seconds + 0.3)
                base = device_time_base(va)
                got = [s['out_mv'] for s in va.status_since(t0)
                       if base + s['t'] >= t0 + 0.1]
                assert len(got) >= 10, got
                return got

            deadline = time.monotonic() + 60   # until the daemon has seen the driver
            while True:
                r = ros2(ros_env, 'lifecycle', 'get', '/driver', timeout=90)
                if r.returncode == 0 or time.monotonic() > deadline:
                    break
                time.sleep(1.0)
            assert r.returncode == 0 and r.stdout.split()[0] == 'unconfigured', \
                (_out(r), drv.log())
            assert probe.standin_matched(), probe.standin.log()
            assert set(applied(time.monotonic())) == {0}

            t = set_('configure')
            assert get() == 'inactive'
            assert set(applied(t)) == {0}, 'torque while inactive'
            # inactive: joint_states stream, effort zero
            assert probe.wait(lambda: probe.last_js() is not None, 10), drv.log()
            assert probe.last_js().effort[0] == 0.0
            # the driver's service (docs/interfaces.md): re-zero at rest, while inactive
            docs = documented_services({'driver'})
            assert set(docs) == {'driver/rezero'}, docs
            r = service_call(lambda *a: ros2(ros_env, *a, timeout=90), '/driver/rezero',
                             docs['driver/rezero'], '{}')
            assert r['success'], r

            t = set_('activate')
            assert get() == 'active'
            mv = applied(t)
            # 0.3 N*m, every sample while active (a zero with a pause of the stand-in
            # beside it would be the stand-in's, not the driver's)
            assert all(v > 0 for v in mv), (mv, probe.standin_gaps(t))
            assert probe.wait(lambda: probe.last_js().effort[0] > 0.0, 5), probe.last_js()

            r = service_call(lambda *a: ros2(ros_env, *a, timeout=90), '/driver/rezero',
                             docs['driver/rezero'], '{}')
            assert not r['success'] and r['message'], r   # refused while active

            t = set_('deactivate')
            assert get() == 'inactive'
            assert set(applied(t)) == {0}, 'torque after deactivate'
            assert probe.wait(lambda: probe.last_js().effort[0] == 0.0, 5)

            t = set_('cleanup')
            assert get() == 'unconfigured'
            assert set(applied(t)) == {0}, 'torque after cleanup'
            assert drv.p.poll() is None and va.p.poll() is None, drv.log() + va.log()
    finally:
        if probe is not None:
            probe.close()
        for p in reversed(procs):
            p.stop()
        Path(link).unlink(missing_ok=True)


# -- one balancing rig for the rest ---------------------------------------------------------
class Rig:
    """sim, supervisor and controller in namespace NS, as `pendubot up` starts and operates
    them (swing-up from hanging down, balance), watched from this process by a Monitor."""

    def __init__(self, env, log_dir):
        from pendubot_bringup.graph import Graph, start_sim_graph
        from pendubot_bringup.graph_spec import rig_graph
        from pendubot_bringup.up import Monitor
        self.env = env
        self.graph = Graph(env=env, log_dir=log_dir)
        start_sim_graph(self.graph, PLANT, setpoints=SETPOINTS, namespace=NS,
                        supervisor_params={'cycle_period': 0.0})
        self.mon = Monitor(name='stock_tools_test', namespace=NS)
        said = []
        try:
            self.mon.start(rig_graph(PLANT, namespace=NS).startup, 90.0,
                           dead=self.graph.dead, log=said.append)
        except RuntimeError as exc:
            raise AssertionError(f'{exc} {said}\n{self.logs()}') from None
        assert self.balanced_for(3.0, 60.0), self.why()

    def logs(self):
        return '\n'.join(f'--- {n}\n{c.log_text()[-1500:]}' for n, c in self.graph.children.items())

    def why(self):
        return f'{self.mon.stats.summary(PLANT, "top")} {self.mon.status}\n{self.logs()}'

    def spin(self, seconds, until=None):
        return self.mon.spin_for(seconds, until)

    def balanced_for(self, hold, timeout):
        """Spin until the arm has been within tolerance of the setpoint for `hold` s."""
        since = [None]

        def held():
            if not self.mon.stats.within_tol():
                since[0] = None
                return False
            since[0] = since[0] or time.monotonic()
            return time.monotonic() - since[0] >= hold
        return self.spin(timeout, until=lambda: held() or bool(self.graph.dead()))  \
            and not self.graph.dead()

    def daemon_lists(self, names, seconds):
        """Whether `ros2 node list` (the daemon's listing) shows every one of `names`
        within `seconds`."""
        deadline = time.monotonic() + seconds
        while True:
            listed = self.ros2('node', 'list', timeout=30.0).stdout.split()
            if all(n in listed for n in names):
                return True
            if time.monotonic() > deadline:
                return False
            self.spin(1.0)

    def faults_total(self):
        self.spin(0.5)
        return self.mon.status.faults_total

    def ros2(self, *args, timeout=90.0):
        """`ros2 ARGS` while the monitor keeps listening."""
        box = {}

        def run():
            try:
                box['r'] = ros2(self.env, *args, timeout=timeout)
            except Exception as exc:  # noqa: BLE001 - reported below
                box['e'] = exc
        th = threading.Thread(target=run, daemon=True)
        th.start()
        while th.is_alive():
            self.spin(0.05)
        if 'e' in box:
            raise AssertionError(f'ros2 {" ".join(args)}: {box["e"]!r}')
        return box['r']

    def for_a_while(self, seconds, expect, *args):
        """`ros2 ARGS` (a command that runs until stopped) until it has printed `expect`
        (at most 60 s: it starts slowly on a loaded machine), `seconds` more, then Ctrl-C;
        what it printed."""
        p = subprocess.Popen([str(require_ros2()), *args], env=self.env, text=True,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        out = []
        th = threading.Thread(target=lambda: out.extend(p.stdout), daemon=True)
        th.start()
        self.spin(60.0, until=lambda: expect in ''.join(out) or p.poll() is not None)
        self.spin(seconds)
        p.send_signal(signal.SIGINT)
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(5)
        th.join(5)
        return ''.join(out)

    def close(self):
        self.mon.close()
        self.graph.stop()


@pytest.fixture(scope='module')
def rig(tmp_path_factory):
    from pendubot_bringup.graph import isolated_env
    require_ros2()
    env = isolated_env()
    with pytest.MonkeyPatch.context() as mp:
        for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'AMENT_PREFIX_PATH'):
            mp.setenv(key, env[key])
        with Daemon(env):
            r = Rig(env, tmp_path_factory.mktemp('stock_tools') / 'logs')
            try:
                nodes = [f'/{NS}/{n}' for n in ('sim', 'supervisor', 'controller')]
                if not r.daemon_lists(nodes, 30.0):
                    # a daemon once listed only this process's node for a whole module run,
                    # while the graph ran and the monitor saw it; what a user does then
                    print('the ros2 daemon does not list the graph after 30 s: restarting it',
                          file=sys.stderr)
                    ros2(env, 'daemon', 'stop', timeout=60.0)
                    ros2(env, 'daemon', 'start', timeout=60.0, check=True)
                    assert r.daemon_lists(nodes, 60.0), (
                        f"the ros2 daemon does not list {nodes}, also after a restart")
                yield r
            finally:
                r.close()


def _param(rig, node, name):
    r = rig.ros2('param', 'get', node, name)
    assert r.returncode == 0, _out(r)
    return r.stdout.strip()


def test_param_set_refusals_keep_the_old_value(rig):
    """Refused sets come back with the node's reason (or rclpy's, for a wrong type), and
    every value stays as it was (the dumps before and after agree); a good one is taken."""
    ctl = f'/{NS}/controller'
    before = rig.ros2('param', 'dump', ctl).stdout
    assert 'balance_R:' in before, before
    for node, name, value, words in (
            (ctl, 'balance_R', '-1.0', ['balance_R: -1.0 outside [1e-09, 1000000000.0]']),
            (ctl, 'balance_R', 'fast', ['Wrong parameter type', 'DOUBLE', 'STRING']),
            (ctl, 'balance_Q', '[1.0, 2.0]', ['balance_Q: needs 4 values, got 2']),
            (ctl, 'plant', 'quanser_mck', ['read-only'])):
        r = rig.ros2('param', 'set', node, name, value)
        assert 'Setting parameter failed' in _out(r), (node, name, value, _out(r))
        for w in words:
            assert w in _out(r), (w, _out(r))
    assert rig.ros2('param', 'dump', ctl).stdout == before
    sim = f'/{NS}/sim'
    old = _param(rig, sim, 'command_timeout')
    r = rig.ros2('param', 'set', sim, 'command_timeout', '0.5')
    assert 'Setting parameter failed' in _out(r) and 'command_timeout' in _out(r), _out(r)
    assert _param(rig, sim, 'command_timeout') == old == 'Double value is: 0.012'
    # a good value is taken, and the arm balances on
    r = rig.ros2('param', 'set', ctl, 'balance_R', '0.5')
    assert 'Set parameter successful' in r.stdout, _out(r)
    assert _param(rig, ctl, 'balance_R') == 'Double value is: 0.5'
    assert rig.balanced_for(2.0, 20.0), rig.why()


def test_param_dump_and_load_change_nothing(rig, tmp_path):
    ctl = f'/{NS}/controller'
    faults = rig.faults_total()
    rig.mon.restart_stats()
    dump = rig.ros2('param', 'dump', ctl)
    assert dump.returncode == 0, _out(dump)
    values = yaml.safe_load(dump.stdout)[ctl]['ros__parameters']
    assert values['plant'] == PLANT and len(values['balance_Q']) == 4
    f = tmp_path / 'controller.yaml'
    f.write_text(dump.stdout)
    load = rig.ros2('param', 'load', ctl, str(f))
    assert load.returncode == 0, _out(load)
    # every value is set again but the read-only ones (refused, as rclpy refuses them) and
    # the unset doubles (.nan: rclpy's load_parameter_file sends them as the string 'nan')
    failed = set(re.findall(r'Set parameter (\S+) failed', load.stderr))
    read_only = set(re.findall(r'Set parameter (\S+) failed: Trying to set a read-only', load.stderr))
    nan = {k for k, v in values.items() if isinstance(v, float) and math.isnan(v)}
    assert failed - read_only <= nan, _out(load)
    assert {'plant', 'thread_priority'} <= read_only, _out(load)
    assert len(re.findall(r'Set parameter \S+ successful', load.stdout)) >= len(values) - len(failed)
    again = rig.ros2('param', 'dump', ctl)
    assert again.stdout == dump.stdout
    assert rig.balanced_for(2.0, 20.0), rig.why()
    assert not rig.mon.stats.faults and rig.faults_total() == faults, rig.why()


def _echo(rig, topic):
    """The message `ros2 topic echo --once` prints, parsed (less its report of a message
    lost before it, best effort as the topic is: "A message was lost!!!", tab-indented
    counts)."""
    r = rig.ros2('topic', 'echo', '--once', topic)
    assert r.returncode == 0, _out(r)
    lines = [ln for ln in r.stdout.split('\n---')[0].splitlines()
             if not ln.startswith(('A message was lost', '\t'))]
    return yaml.safe_load('\n'.join(lines))


def test_topic_echo_of_every_message_type(rig):
    from pendubot_msgs.msg import (ControllerState, EffortCommand, PlantStatus,
                                   SupervisorStatus, TorqueEnable)
    types = {'effort_command': EffortCommand, 'controller/state': ControllerState,
             'supervisor/status': SupervisorStatus, 'supervisor/enable': TorqueEnable,
             'plant/status': PlantStatus}
    listed = rig.ros2('topic', 'list', '-t')
    for rel, cls in types.items():
        name = cls.__name__
        assert f'/{NS}/{rel} [pendubot_msgs/msg/{name}]' in listed.stdout, listed.stdout
    got = {rel: _echo(rig, f'/{NS}/{rel}') for rel in types}
    for rel, cls in types.items():   # every field of the type, and nothing else
        assert set(got[rel]) == set(cls.get_fields_and_field_types()), (rel, got[rel])
    cmd, cs, ss = got['effort_command'], got['controller/state'], got['supervisor/status']
    en, ps = got['supervisor/enable'], got['plant/status']
    assert math.isfinite(cmd['effort']) and abs(cmd['effort']) <= en['effort_limit']
    assert cmd['token'] == en['command_token'] != 0
    assert cs['mode'] == 'balance' and cs['mode_id'] == ControllerState.MODE_BALANCE
    assert len(cs['x_setpoint']) == 4 and len(cs['model_theta']) == 5 and cs['step'] > 0
    assert ss['armed'] and ss['torque_enabled'] and not ss['fault'] and ss['mode'] == 'balance'
    assert ss['fault_reason'] == '' and ss['active_conditions'] == []
    assert en['enabled'] and en['balance'] and en['lease'] > 0 and en['arm_id'] >= 1
    assert ps['torque_enabled'] and ps['fault'] == '' and len(ps['position']) == 2
    assert ps['samples'] > 0 and ps['arm_id'] == en['arm_id']


def test_stock_tools_in_a_loop_beside_the_loop(rig):
    """`ros2 topic hz /joint_states`, `ros2 topic echo`, `ros2 param dump` and `ros2 node
    list` one after another for about 35 s: no fault, and the arm balanced at the end.
    (With the graph's processes on Fast DDS shared memory, pendubot_common.spin's
    transport_scope undone, the supervisor latched stale_joint_states at 0.20-0.22 s in
    such a loop and the arm fell.)"""
    faults = rig.faults_total()
    rig.mon.restart_stats()
    t_end = time.monotonic() + 35.0
    rounds = 0
    while time.monotonic() < t_end:
        hz = rig.for_a_while(3.0, 'average rate', 'topic', 'hz', f'/{NS}/joint_states')
        assert 'average rate' in hz, hz[-2000:]
        echo = rig.for_a_while(1.0, 'mode:', 'topic', 'echo', f'/{NS}/controller/state')
        assert 'mode:' in echo, echo[-2000:]
        dump = rig.ros2('param', 'dump', f'/{NS}/controller')
        assert dump.returncode == 0 and 'balance_Q' in dump.stdout, _out(dump)
        nodes = rig.ros2('node', 'list')
        assert {f'/{NS}/sim', f'/{NS}/controller', f'/{NS}/supervisor'} <= set(
            nodes.stdout.split()), _out(nodes)
        rounds += 1
    assert not rig.mon.stats.faults, (rounds, rig.why())
    assert rig.faults_total() == faults, rig.why()
    assert rig.mon.stats.within_tol() and rig.mon.stats.mode == 'balance', rig.why()


def documented_services(nodes):
    """{name: type} of docs/interfaces.md's services table, for the services of `nodes`."""
    text = (ROOT / 'docs' / 'interfaces.md').read_text().split('## Services', 1)[1]
    rows = re.findall(r'^\| `([a-z_/]+)` \| ([a-z_]+/[A-Za-z]+) \| ([a-z_]+) \|', text, re.M)
    return {name: srv for name, srv, node in rows if node in nodes}


def service_call(run, name, srv, request):
    """`ros2 service call NAME pkg/srv/Type REQUEST` (by `run(*args)`): the response's
    fields, parsed from its repr."""
    pkg, typ = srv.split('/')
    r = run('service', 'call', name, f'{pkg}/srv/{typ}', request)
    assert r.returncode == 0 and 'response:' in r.stdout, _out(r)
    text = r.stdout.split('response:', 1)[1]
    fields = dict(re.findall(r"(\w+)=(True|False|'[^']*'|\"[^\"]*\"|[-0-9.e]+)", text))
    out = {k: (v == 'True' if v in ('True', 'False') else
               v[1:-1] if v[:1] in '\'"' else float(v)) for k, v in fields.items()}
    m = re.search(r'x_setpoint=array\(\[([^\]]*)\]', text)
    if m:
        out['x_setpoint'] = [float(v) for v in m.group(1).replace(',', ' ').split()]
    return out


def test_every_documented_service(rig):
    """`ros2 service call` of each service in docs/interfaces.md, the response's fields
    checked; the refusals too. Last in the file: it faults the rig on purpose."""
    docs = documented_services({'sim', 'supervisor', 'controller'})
    assert len(docs) >= 6, docs
    listed = set(rig.ros2('service', 'list').stdout.split())
    assert {f'/{NS}/{n}' for n in docs} <= listed, sorted(listed)
    called = set()

    def call(name, request):
        called.add(name)
        return service_call(rig.ros2, f'/{NS}/{name}', docs[name], request)

    r = call('controller/set_setpoint', '{q1: 3.0, branch: up}')
    assert r['success'] and r['message'] == 'ok', r
    # (as ros2 prints the array: 8 decimals)
    assert r['x_setpoint'] == pytest.approx([3.0, math.pi - 3.0, 0.0, 0.0], abs=1e-7), r
    assert math.isfinite(r['u_eq']) and r['u_eq'] != 0.0, r
    r = call('controller/set_setpoint', '{q1: 1.5708, branch: up}')
    assert not r['success'] and 'uncontrollable' in r['message'], r
    assert rig.balanced_for(2.0, 30.0), rig.why()
    assert rig.mon.stats.x_setpoint[0] == pytest.approx(3.0)

    r = call('supervisor/cycle_setpoint', '{}')
    assert r['success'] and 'setpoint' in r['message'], r
    assert rig.spin(10.0, until=lambda: rig.mon.stats.x_setpoint[0] in
                    [pytest.approx(v) for v in SETPOINTS]), rig.why()
    assert rig.balanced_for(2.0, 30.0), rig.why()

    r = call('controller/set_mode', '{mode: bogus}')
    assert not r['success'] and 'bogus' in r['message'], r
    r = call('controller/set_mode', '{mode: balance}')
    assert r['success'], r

    # a NaN sample: the supervisor faults and zeroes the torque; arming clears it
    faults = rig.faults_total()
    r = call('sim/inject_nan', '{data: true}')
    assert r['success'] and 'NaN' in r['message'], r
    assert rig.spin(10.0, until=lambda: rig.mon.status.fault), rig.why()
    st = _echo(rig, f'/{NS}/supervisor/status')
    assert st['fault'] and st['fault_reason'] and not st['torque_enabled'], st
    assert st['faults_total'] > faults
    r = call('sim/inject_nan', '{data: false}')
    assert r['success'] and 'cleared' in r['message'], r

    r = call('sim/reset', '{x: [.nan, 0.0, 0.0, 0.0]}')
    assert not r['success'] and 'finite' in r['message'], r
    r = call('supervisor/arm', '{data: false}')
    assert r['success'] and r['message'], r
    assert rig.spin(5.0, until=lambda: not rig.mon.status.armed), rig.why()
    # re-armed from hanging at rest, swinging up: a reset to the upright rest would fall
    # (from the last bits, within about 4 s) while the next `ros2 service call` starts
    r = call('sim/reset', '{x: [0.0, 0.0, 0.0, 0.0]}')
    assert r['success'] and 'reset' in r['message'], r
    r = call('controller/set_mode', '{mode: swingup}')
    assert r['success'], r
    r = call('supervisor/arm', '{data: true}')
    assert r['success'] and r['message'], r
    assert rig.spin(10.0, until=lambda: rig.mon.status.armed and not rig.mon.status.fault), \
        rig.why()
    # the controller dropped the NaN samples (its estimate never took them): it swings up
    # and balances again
    assert rig.balanced_for(2.0, 30.0), rig.why()
    assert called == set(docs), sorted(set(docs) - called)
