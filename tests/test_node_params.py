"""Parameters of controller, sim, supervisor and driver (pendubot_common.params): declared with
descriptors, validated in the on-set callback; the docs tables and config/*.yaml agree with
the tables.

The node tests start each node as a real process and set values the way ``ros2 param set``
does (rclpy's AsyncParameterClient from this process): a good value takes effect, a bad one
(out of range, wrong type, read-only, configure-time while configured) is refused with the
reason and the old value stays.
"""
import math
import os
import subprocess
import threading
import time
import uuid
from pathlib import Path

import pytest
import yaml

from _driver_common import Proc, exe, start_virtual
from pendubot_model.paramspec import node_section

ROOT = Path(__file__).resolve().parents[1]
TABLES = {
    'controller': 'pendubot_control.parameters:PARAMETERS',
    'sim': 'pendubot_sim.sim_node:PARAMETERS',
    'supervisor': 'pendubot_control.supervisor_node:PARAMETERS',
    'driver': 'pendubot_driver.driver_node:PARAMETERS',
}
PLANT = 'block1996_energy'


def _table(node):
    pytest.importorskip('rclpy')
    from pendubot_common.params import load_table
    return load_table(TABLES[node])


# -- pure: the spec mechanism -------------------------------------------------------------
def test_spec_validation_reasons():
    from pendubot_common.params import ParamSpec, ParamTable

    t = ParamTable('demo', (
        ParamSpec('rate', 100.0, 'double', 'Hz', range=(0.0, 1000.0), lo_open=True),
        ParamSpec('mode', 'a', 'string', 'mode', choices=('a', 'b')),
        ParamSpec('plant', 'x', 'string', 'plant', read_only=True),
        ParamSpec('port', 'p', 'string', 'port', at_configure=True),
        ParamSpec('v', [1.0, 2.0], 'double_array', 'vec', length=(2,), range=(-5, 5)),
        ParamSpec('n', 3, 'integer', 'count', range=(1, 10),
                  validator=lambda n: 'must be odd' if n % 2 == 0 else None),
    ), check=lambda v: 'mode b needs rate > 10' if v['mode'] == 'b' and v['rate'] <= 10 else None)
    assert t.validate({'rate': 10}) is None                  # integer for a double
    assert t.checked({'rate': 10})['rate'] == 10.0
    assert 'outside (0.0, 1000.0]' in t.validate({'rate': 0.0})
    assert 'nan' in t.validate({'rate': math.nan})
    assert 'expected a number' in t.validate({'rate': 'fast'})
    assert 'one of a, b' in t.validate({'mode': 'c'})
    assert 'read-only' in t.validate({'plant': 'y'})
    assert t.validate({'plant': 'y'}, live=False) is None    # start-up values may set it
    assert t.validate({'port': 'q'}) is None
    assert 'applies at configure: deactivate and cleanup first' in t.validate(
        {'port': 'q'}, configured=True)
    assert 'needs 2 values' in t.validate({'v': [1.0]})
    assert 'v[1]' in t.validate({'v': [1.0, 6.0]})
    assert 'must be odd' in t.validate({'n': 4})
    assert 'expected an integer' in t.validate({'n': 3.0})
    assert 'mode b needs rate' in t.validate({'mode': 'b'}, {'rate': 5.0, 'mode': 'a'})
    assert t.validate({'mode': 'b'}, {'rate': 50.0, 'mode': 'a'}) is None
    assert 'unknown parameter' in t.validate({'nope': 1})
    with pytest.raises(ValueError):                           # a bad default fails at import
        ParamSpec('bad', 2.0, 'double', '', range=(0.0, 1.0))


@pytest.mark.parametrize('node', sorted(TABLES))
def test_docs_table_matches_spec(node):
    from pendubot_common.params import render_docs
    path = ROOT / 'docs' / f'{node}.md'
    text = path.read_text()
    assert f'<!-- params-table {TABLES[node]} -->' in text, f'{path}: no generated table'
    assert render_docs(text) == text, (
        f'{path} is stale: .venv/bin/python -m pendubot_common.params docs {path}')
    assert _table(node).markdown() in text


@pytest.mark.parametrize('node', sorted(TABLES))
def test_config_yaml_matches_defaults(node):
    table = _table(node)
    path = ROOT / 'config' / f'{node}.yaml'
    params = node_section(yaml.safe_load(path.read_text()), node)
    for name, value in params.items():
        if name == 'thread_priority':  # every node process has it (pendubot_common.realtime)
            assert type(value) is int and 0 <= value <= 99, f'{path}: {name}: {value!r}'
            continue
        assert name in table, f'{path}: unknown parameter {name}'
        default = table[name].default
        same = value == default or (isinstance(default, float) and math.isnan(default)
                                    and isinstance(value, float) and math.isnan(value))
        assert same and type(value) is type(default), (
            f'{path}: {name}: {value!r}, default {default!r}')
    missing = [s.name for s in table if s.default is not None and s.name not in params]
    assert not missing, f'{path} lacks {missing}'


def test_descriptor_fields():
    pytest.importorskip('rclpy')
    from pendubot_common.params import descriptor
    sim = _table('sim')
    d = descriptor(sim['command_timeout'])
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.0, 0.05)
    assert not d.read_only and '(0.0, 0.05]' in d.additional_constraints
    assert descriptor(sim['plant']).read_only
    d = descriptor(_table('driver')['sample_rate'])
    assert (d.integer_range[0].from_value, d.integer_range[0].to_value) == (50, 2000)
    assert 'applies at configure' in d.additional_constraints


# -- real processes -----------------------------------------------------------------------
class ParamProbe:
    """An rclpy node in this process with an AsyncParameterClient per target node."""

    def __init__(self):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('param_test_probe', context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.clients = {}
        self.lock = threading.Lock()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.ex.spin()
        except Exception:  # noqa: BLE001 - shutdown
            pass

    def client(self, target):
        from rclpy.parameter_client import AsyncParameterClient
        if target not in self.clients:
            c = AsyncParameterClient(self.node, target)
            assert c.wait_for_services(timeout_sec=20.0), f'{target}: no parameter services'
            self._first_answer(c, target)
            self.clients[target] = c
        return self.clients[target]

    @staticmethod
    def _first_answer(client, target, tries=5, each=2.0):
        """A read until one is answered: a service is "available" once it reads the client's
        requests, and the reply of a request sent before its reply writer has matched the
        client's reader is dropped (rmw_fastrtps waits 100 ms for that match,
        ros2/rmw_fastrtps#390, #467), so the first request to a node just started can go
        unanswered. Reads change nothing, so resending one is safe; every call after it
        goes once, as before."""
        for _ in range(tries):
            fut = client.list_parameters([], 1)
            deadline = time.monotonic() + each
            while not fut.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if fut.done():
                return
        raise AssertionError(f'{target}: parameter service: no answer to {tries} reads')

    @staticmethod
    def _wait(fut, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not fut.done() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert fut.done(), 'parameter service: no answer'
        return fut.result()

    def set(self, target, name, value):
        """-> SetParametersResult of one parameter (what ros2 param set does)."""
        from rclpy.parameter import Parameter
        r = self._wait(self.client(target).set_parameters([Parameter(name, value=value)]))
        return r.results[0]

    def get(self, target, name):
        from rclpy.parameter import parameter_value_to_python
        r = self._wait(self.client(target).get_parameters([name]))
        v = parameter_value_to_python(r.values[0])
        return list(v) if hasattr(v, '__iter__') and not isinstance(v, str) else v

    def describe(self, target, name):
        return self._wait(self.client(target).describe_parameters([name])).descriptors[0]

    def wait(self, pred, timeout=10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred():
                return True
            time.sleep(0.02)
        return False

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


@pytest.fixture
def probe(ros_env):
    pytest.importorskip('rclpy')
    p = ParamProbe()
    yield p
    p.close()


@pytest.fixture
def procs():
    started = []
    yield started
    for p in reversed(started):
        p.stop()


def start_node(env, pkg, name, procs, *params):
    args = ['-p', f'plant:={PLANT}']
    for p in params:
        args += ['-p', p]
    proc = Proc([exe(pkg, name), '--ros-args', *args], env)
    procs.append(proc)
    return proc


def refused(probe, target, name, value, *words):
    """Set a bad value: refused with a reason naming the parameter and ``words``; the
    value is unchanged."""
    before = probe.get(target, name)
    r = probe.set(target, name, value)
    assert not r.successful, f'{target}.{name} = {value!r} accepted'
    # (rclpy's own type check, before the callback, does not name the parameter)
    assert name in r.reason or r.reason.startswith('Wrong parameter type'), r.reason
    for w in words:
        assert w in r.reason, f'{w!r} not in {r.reason!r}'
    assert probe.get(target, name) == before
    return r.reason


def accepted(probe, target, name, value, expect=None):
    r = probe.set(target, name, value)
    assert r.successful, r.reason
    got = probe.get(target, name)
    assert got == (value if expect is None else expect) and type(got) is type(
        value if expect is None else expect), got
    return got


def grant(probe, **fields):
    """Stand in for the supervisor: publish supervisor/enable (TorqueEnable, these fields)
    now and at 25 Hz from ``probe``'s node; returns the list of fields (clear it to stop)."""
    from pendubot_common import qos
    from pendubot_msgs.msg import TorqueEnable
    pub = probe.node.create_publisher(TorqueEnable, 'supervisor/enable', qos.ENABLE)
    state = [dict(enabled=True, lease=0.3, effort_limit=1.0, max_command_age=1.0, arm_id=1,
                  q1_setpoint=math.nan, max_balance_error=1.0, **fields)]

    def tick():
        if state:
            m = TorqueEnable(**state[0])
            m.header.stamp = probe.node.get_clock().now().to_msg()
            pub.publish(m)
    tick()
    probe.node.create_timer(0.04, tick)
    return state


def test_sim_params(ros_env, probe, procs):
    from pendubot_msgs.msg import EffortCommand, PlantStatus
    from sensor_msgs.msg import JointState

    # the model's step compiled where numba is installed (the same bits, pendubot_model): the
    # behaviour below runs on it
    sim = start_node(ros_env, 'pendubot_sim', 'sim', procs, 'model_backend:=auto')
    assert probe.get('sim', 'command_timeout') == 0.012, sim.log()
    d = probe.describe('sim', 'command_timeout')
    assert d.floating_point_range[0].to_value == 0.05 and d.description
    assert probe.describe('sim', 'step_rate').read_only

    refused(probe, 'sim', 'command_timeout', 0.5, 'out of range')      # descriptor range
    refused(probe, 'sim', 'command_timeout', 0.0, '(0.0, 0.05]')       # open lower bound
    refused(probe, 'sim', 'command_timeout', 'soon', 'type')
    refused(probe, 'sim', 'step_rate', 2000.0, 'read-only')
    refused(probe, 'sim', 'plant', 'quanser_mck', 'read-only')
    refused(probe, 'sim', 'require_enable', False, 'read-only')
    refused(probe, 'sim', 'inject_nan_at', math.nan)
    from pendubot_model.integrate import resolve_backend
    assert f'model {resolve_backend("auto")}' in sim.log(), sim.log()
    refused(probe, 'sim', 'model_backend', 'python', 'read-only')

    # behaviour: one command is applied for command_timeout of sim time, then zero (under an
    # enable from the test, standing in for the supervisor; each command stamped with the
    # newest sample, as the controller does)
    samples, status = [], []
    probe.node.create_subscription(
        JointState, 'joint_states',
        lambda m: samples.append((m.header.stamp, m.header.stamp.sec
                                  + 1e-9 * m.header.stamp.nanosec, m.effort[0])), 50)
    probe.node.create_subscription(PlantStatus, 'plant/status', status.append, 10)
    pub = probe.node.create_publisher(EffortCommand, 'effort_command', 10)
    grant(probe)
    assert probe.wait(lambda: len(samples) > 20 and pub.get_subscription_count() > 0
                      and status and status[-1].torque_enabled, 10), (status[-1:], sim.log())

    def applied_for():
        """Stamp span of the nonzero applied effort after one command."""
        n0 = len(samples)
        cmd = EffortCommand(effort=0.2)
        cmd.header.stamp = samples[-1][0]
        pub.publish(cmd)

        def ended():     # nonzero samples, then a zero one (waited for: the probe may lag)
            es = [e for _, _, e in samples[n0:]]
            return any(es) and es[-1] == 0.0
        probe.wait(ended, 5.0)
        on = [t for (_, t, e) in samples[n0:] if e != 0.0]
        assert on, ('command not applied', status[-1:])
        return on[-1] - on[0]

    short = applied_for()
    accepted(probe, 'sim', 'command_timeout', 0.05)
    long = applied_for()
    assert short < 0.025 and 0.035 < long < 0.07, (short, long)
    assert not any(m.fault for m in status), [m.fault for m in status if m.fault]
    # an integer for a double is taken as the double
    r = probe.set('sim', 'inject_nan_at', 100000)
    assert r.successful, r.reason
    assert probe.get('sim', 'inject_nan_at') == 100000.0
    assert sim.p.poll() is None, sim.log()


def test_supervisor_params(ros_env, probe, procs):
    """The supervisor's live limits take effect in what it publishes, the enable the plant
    checks every command and sample against (a refused set leaves the old value there too);
    and end to end, a command above a limit set live is a fault at the plant, which the
    supervisor reports."""
    from pendubot_common import qos
    from pendubot_model import load_plant
    from pendubot_msgs.msg import EffortCommand, PlantStatus, SupervisorStatus, TorqueEnable
    from sensor_msgs.msg import JointState

    sup = start_node(ros_env, 'pendubot_control', 'supervisor', procs,
                     'require_controller_state:=false')   # no controller in this test
    assert probe.get('supervisor', 'effort_limit') == 0.0, sup.log()
    refused(probe, 'supervisor', 'effort_limit', 'big', 'type')
    refused(probe, 'supervisor', 'stale_timeout', 0.0, '(0.0, 1.0]')
    refused(probe, 'supervisor', 'stale_timeout', 2.0, 'out of range')
    refused(probe, 'supervisor', 'setpoint_branch', 'down', 'read-only')
    refused(probe, 'supervisor', 'watchdog_rate', 100.0, 'read-only')

    enables, status = [], []
    probe.node.create_subscription(TorqueEnable, 'supervisor/enable', enables.append, qos.ENABLE)
    probe.node.create_subscription(SupervisorStatus, 'supervisor/status', status.append, 10)
    assert probe.wait(lambda: enables and status, 10), sup.log()

    def enable_after(change):
        """The first enable the supervisor built after ``change()`` returned. Its stamp says
        so (one host, one clock; the supervisor stamps each enable as it builds it, on the
        thread that also applies a set): an enable numbered after the last one seen before
        the change may have been built before the set took effect and still be in flight."""
        out = change()
        t = probe.node.get_clock().now().nanoseconds

        def after():
            return next((e for e in enables
                         if e.header.stamp.sec * 10**9 + e.header.stamp.nanosec > t), None)
        assert probe.wait(lambda: after() is not None, 2.0), 'no enable'
        return out, after()

    default_limit = load_plant(PLANT).u_max_nm * 1.05
    _, e = enable_after(lambda: None)
    assert e.effort_limit == pytest.approx(default_limit)            # 4.8 N*m * 1.05
    assert (e.max_command_age, e.max_balance_error, e.lease) == (0.05, 1.0, 0.1), e
    # each limit set live is in the next enable; a refused set leaves the old value there
    for name, field, good, bad, words in (
            ('effort_limit', 'effort_limit', 0.5, -1.0, ['out of range']),
            ('max_command_age', 'max_command_age', 0.03, 0.0, ['(0.0, 1.0]']),
            ('max_balance_error', 'max_balance_error', 0.5, math.pi, ['below pi']),
            ('max_balance_error', 'max_balance_error', 0.5, 4.0, ['out of range']),
            ('enable_lease', 'lease', 0.2, 0.05, ['two watchdog periods'])):
        _, e = enable_after(lambda: accepted(probe, 'supervisor', name, good))  # noqa: B023 (called here)
        assert getattr(e, field) == pytest.approx(good), (name, e)
        _, e = enable_after(lambda: refused(probe, 'supervisor', name, bad, *words))  # noqa: B023
        assert getattr(e, field) == pytest.approx(good), (name, e)
    _, e = enable_after(lambda: accepted(probe, 'supervisor', 'effort_limit', 2, expect=2.0))
    assert e.effort_limit == 2.0                                     # integer -> double
    _, e = enable_after(lambda: accepted(probe, 'supervisor', 'effort_limit', 0.0))
    assert e.effort_limit == pytest.approx(default_limit)            # 0: the default again

    # end to end with a sim: the supervisor enables it; a command of 1 N*m is fine under the
    # default limit and a fault at the plant under 0.5 set live, reported by the supervisor
    samples = []
    probe.node.create_subscription(JointState, 'joint_states',
                                   lambda m: samples.append(m.header.stamp), 50)
    pub = probe.node.create_publisher(EffortCommand, 'effort_command', qos.COMMAND)
    accepted(probe, 'supervisor', 'max_command_age', 1.0)   # the probe may lag the samples
    sim = start_node(ros_env, 'pendubot_sim', 'sim', procs)
    assert probe.wait(lambda: samples and pub.get_subscription_count() > 0
                      and status[-1].torque_enabled, 20), (status[-1], sim.log(), sup.log())

    plant = []
    probe.node.create_subscription(PlantStatus, 'plant/status', plant.append, qos.COMMAND)

    def fault_after(effort, token=None):
        """Send one command (with the newest enable's token unless ``token`` is given)."""
        n0 = len(status)
        cmd = EffortCommand(effort=effort)
        cmd.header.stamp = samples[-1]
        cmd.token = enables[-1].command_token if token is None else token
        pub.publish(cmd)
        probe.wait(lambda: any(s.fault for s in status[n0:]), 1.0)
        return next((s.fault_reason for s in status[n0:] if s.fault), None)

    assert enables[-1].command_token != 0
    assert fault_after(1.0) is None, status[-1]
    # a stray publisher: no token, or another one; far above the limit, and no fault
    assert fault_after(100.0, token=0) is None and fault_after(100.0, token=12345) is None
    assert probe.wait(lambda: plant and plant[-1].commands_foreign >= 2, 2.0), plant[-1:]
    assert status[-1].torque_enabled and not status[-1].fault
    _, e = enable_after(lambda: accepted(probe, 'supervisor', 'effort_limit', 0.5))
    assert e.enabled and e.effort_limit == 0.5, e
    reason = fault_after(1.0)
    assert reason and reason.startswith('effort_limit') and '0.5' in reason, reason
    assert sup.p.poll() is None and sim.p.poll() is None, sup.log() + sim.log()


def test_driver_params(ros_env, probe, procs):
    from lifecycle_msgs.srv import ChangeState, GetState
    link = f'/tmp/pendubot-vdev-{uuid.uuid4().hex[:8]}'
    try:
        va = start_virtual(ros_env, link, '--plant', PLANT)
        procs.append(va)
        drv = start_node(ros_env, 'pendubot_driver', 'driver', procs, f'port:={link}')
        cs = probe.node.create_client(ChangeState, 'driver/change_state')
        gs = probe.node.create_client(GetState, 'driver/get_state')
        assert cs.wait_for_service(timeout_sec=20.0), drv.log()

        def transition(label):
            req = ChangeState.Request()
            req.transition.label = label
            return probe._wait(cs.call_async(req)).success

        def state():
            return probe._wait(gs.call_async(GetState.Request())).current_state.label

        assert state() == 'unconfigured'
        # unconfigured: configure-time parameters are settable, and checked
        refused(probe, 'driver', 'sample_rate', 333, '1e6/rate')
        refused(probe, 'driver', 'sample_rate', 5000, 'out of range')
        refused(probe, 'driver', 'sample_rate', 500.0, 'type')
        refused(probe, 'driver', 'joint_sign', [1, 0], 'one of')
        refused(probe, 'driver', 'counts_per_rev', [4096], 'needs 2 values')
        refused(probe, 'driver', 'diagnostics_period', 0.5, 'read-only')
        accepted(probe, 'driver', 'sample_rate', 500)
        # ... and take effect at configure
        assert transition('configure'), drv.log()
        assert probe.wait(lambda: (va.last_status() or {}).get('rate') == 500, 5), va.last_status()
        # configured (inactive, then active): configure-time parameters are refused
        refused(probe, 'driver', 'port', '/dev/null', 'applies at configure: deactivate and cleanup first')
        assert transition('activate'), drv.log()
        refused(probe, 'driver', 'sample_rate', 1000, 'applies at configure')
        refused(probe, 'driver', 'watchdog_timeout', 0.1, 'applies at configure')
        # live ones still change, within their ranges
        refused(probe, 'driver', 'command_timeout', 0.1, 'out of range')
        accepted(probe, 'driver', 'command_timeout', 0.03)
        refused(probe, 'driver', 'v_limit', 12.0, 'out of range')
        accepted(probe, 'driver', 'v_limit', 5.0)
        # after deactivate + cleanup they are settable again
        assert transition('deactivate') and transition('cleanup')
        accepted(probe, 'driver', 'sample_rate', 1000)
        assert drv.p.poll() is None, drv.log()
    finally:
        if os.path.islink(link):
            os.unlink(link)


def test_controller_params(ros_env, probe, procs):
    """The controller's table goes through the same mechanism: descriptors, and refusals
    with the reason over the parameter service (the pure controller's checks included)."""
    ctl = start_node(ros_env, 'pendubot_control', 'controller', procs)
    assert probe.get('controller', 'rate') == 500.0, ctl.log()
    assert probe.describe('controller', 'plant').read_only
    d = probe.describe('controller', 'rate')
    assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (20.0, 2000.0)
    refused(probe, 'controller', 'rate', 1e6, 'out of range')
    refused(probe, 'controller', 'balance_Q', [1.0, 2.0], 'needs 4 values')
    refused(probe, 'controller', 'swingup_method', 'nope', 'one of pfl, energy, lyapunov')
    refused(probe, 'controller', 'balance_poles_imag', [1.0, 0.0, 0.0, 0.0], 'conjugate pairs')
    r = probe.set('controller', 'setpoint_q1', math.pi / 2)     # the pure controller's check
    assert not r.successful and 'uncontrollable' in r.reason, r.reason
    refused(probe, 'controller', 'plant', 'quanser_mck')
    refused(probe, 'controller', 'model_backend', 'numba', 'read-only')
    assert 'model python' in ctl.log(), ctl.log()                   # the default
    accepted(probe, 'controller', 'energy_kp', 61.0)
    accepted(probe, 'controller', 'energy_kd', 9, expect=9.0)          # integer -> double
    assert ctl.p.poll() is None, ctl.log()


def test_bad_start_value_exits_with_reason(ros_env, procs):
    """A refused -p value stops the node at start with the reason (exit 2, no traceback)."""
    p = subprocess.run([exe('pendubot_sim', 'sim'), '--ros-args', '-p', f'plant:={PLANT}',
                        '-p', 'command_timeout:=0.2'], env=ros_env, capture_output=True,
                       text=True, timeout=30)
    assert p.returncode == 2, p.stdout + p.stderr
    assert 'command_timeout' in p.stderr and 'Traceback' not in p.stderr, p.stderr
