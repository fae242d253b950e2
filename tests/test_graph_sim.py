"""Graph tests of the sim and the supervisor with a fake controller (real processes, DDS on
localhost, one ROS domain per test). Deadlines asserted are the spec's safety deadlines."""
import math
import signal
import time

import pytest

from _graph_common import Graph, GraphProbe, after, sec, start, wait_zero

from pendubot_model import load_plant
from std_srvs.srv import SetBool

TWO_PI = 2 * math.pi


@pytest.fixture
def graph(ros_env, tmp_path):
    g = Graph(env=ros_env, log_dir=tmp_path / 'logs')
    yield g
    g.stop()


@pytest.fixture
def tnode(ros_env):
    n = GraphProbe()
    yield n
    n.close()


def wait_samples(tnode, graph, n=20, timeout=30.0):
    ok = tnode.spin(timeout, until=lambda: len(tnode.js) >= n or graph.dead())
    logs = [(c.name, c.log_text()[-2000:]) for c in graph.children.values()]
    assert ok and not graph.dead(), f'no joint_states; logs: {logs}'


def test_sim_joint_states(graph, tnode):
    p = load_plant('quanser_mck')
    start(graph, 'sim', {'plant': 'quanser_mck', 'initial_state': [0.5, -0.2, 0.0, 0.0]})
    wait_samples(tnode, graph, 100)
    stamps = [s for s, *_ in tnode.js]
    d = [b - a for a, b in zip(stamps, stamps[1:])]
    assert min(d) > 0
    # on a loaded machine samples may be lost in transport, but stamps sit on the 1/rate grid
    k = [x / p.sample_period for x in d]
    assert all(abs(v - round(v)) < 1e-3 for v in k)
    for _, _, pos, vel, eff in tnode.js:
        assert vel == [] and eff == [0.0, 0.0]
        for q, cpr in zip(pos, p.counts_per_rev):
            c = q / (TWO_PI / cpr)
            assert abs(c - round(c)) < 1e-6
    # it is falling from q1 = 0.5: positions change
    assert tnode.js[-1][2] != tnode.js[0][2]


def test_sim_applies_command_then_times_out(graph, tnode):
    p = load_plant('block1996_energy')
    start(graph, 'sim', {'plant': 'block1996_energy', 'publish_velocity': True})
    wait_samples(tnode, graph)
    tnode.enable(effort_limit=1000.0)          # a supervisor's enable, from the test
    tnode.fake_state, tnode.fake = False, 100.0  # far above u_max: saturates
    n = len(tnode.js)
    tnode.spin(10.0, until=lambda: len(tnode.js) >= n + 150)
    eff = [e[0] for *_, e in tnode.js[-50:]]
    assert max(eff) == pytest.approx(p.u_max_nm)
    assert len(tnode.js[-1][3]) == 2  # publish_velocity
    tnode.fake = None
    t_stop = time.time()
    t0 = wait_zero(tnode, t_stop)
    assert t0 is not None, after(tnode.js, t_stop)
    # zero within the command timeout (+ one sample period, + 5 ms of transport slack)
    assert t0 - t_stop <= 0.012 + p.sample_period + 0.005


def test_a_command_without_the_supervisors_enable_moves_nothing(graph, tnode):
    # a stray node publishing effort_command (no supervisor, or one that has not enabled
    # the plant): the sim applies zero and says why; an enable that then lapses zeroes again
    p = load_plant('block1996_energy')
    start(graph, 'sim', {'plant': 'block1996_energy'})
    wait_samples(tnode, graph)
    tnode.fake_state, tnode.fake = False, 1.0
    t = time.time()
    tnode.spin(10.0, until=lambda: sum(1 for _, r, *_ in tnode.js if r > t) >= 100)
    assert all(e[0] == 0.0 for _, r, _, _, e in tnode.js if r > t)
    assert tnode.plant_status and not tnode.plant_status[-1].torque_enabled
    tnode.enable(effort_limit=5.0, lease=0.1)
    assert tnode.spin(10.0, until=lambda: tnode.js[-1][4][0] == pytest.approx(1.0))
    tnode.enable(None)                          # the supervisor falls silent
    t_quiet = time.time()
    t0 = wait_zero(tnode, t_quiet)
    assert t0 is not None, after(tnode.js, t_quiet)
    # within the lease (counted from the last enable, sent before t_quiet) + one sample
    assert t0 - t_quiet <= 0.1 + p.sample_period + 0.005, t0 - t_quiet


def test_a_late_command_is_refused_and_counted_and_the_next_on_time_one_acts(graph, tnode):
    # late answers (what a burst of samples gives for all but the newest) zero the torque
    # and are counted in plant/status, but latch nothing: no re-arming is needed
    start(graph, 'sim', {'plant': 'block1996_energy'})
    wait_samples(tnode, graph)
    tnode.enable(effort_limit=5.0)
    tnode.fake_state, tnode.fake = False, 0.5
    assert tnode.spin(10.0, until=lambda: tnode.js[-1][4][0] == pytest.approx(0.5))
    tnode.fake_lag = 0.1                       # older than max_command_age (0.05 s)
    t = time.time()
    assert tnode.spin(10.0, until=lambda: sum(1 for _, r, *_ in tnode.js if r > t) >= 40
                      and tnode.plant_status and tnode.plant_status[-1].commands_late > 10)
    later = [e[0] for _, r, _, _, e in tnode.js if r > t + 0.05]
    assert later and all(u == 0.0 for u in later), later
    st = tnode.plant_status[-1]
    assert st.fault == '' and st.torque_enabled and st.commands_refused == 0, st
    tnode.fake_lag = 0.0
    assert tnode.spin(10.0, until=lambda: tnode.js[-1][4][0] == pytest.approx(0.5))
    assert tnode.plant_status[-1].fault == ''


def test_sim_reset_and_nan_service(graph, tnode):
    from pendubot_msgs.srv import ResetState
    start(graph, 'sim')
    wait_samples(tnode, graph)
    r = tnode.call(ResetState, 'sim/reset', ResetState.Request(x=[math.pi, 0.0, 0.0, 0.0]))
    assert r.success
    n = len(tnode.js)
    # each state is waited for (a loaded probe lags the sim), and must then hold
    assert tnode.spin(5.0, until=lambda: abs(tnode.js[-1][2][0] - math.pi) < 0.2)
    tnode.spin(0.2)
    assert abs(tnode.js[-1][2][0] - math.pi) < 0.2
    assert tnode.call(SetBool, 'sim/inject_nan', SetBool.Request(data=True)).success
    assert tnode.spin(5.0, until=lambda: all(math.isnan(v) for v in tnode.js[-1][2]))
    tnode.spin(0.2)
    assert all(math.isnan(v) for v in tnode.js[-1][2])
    r = tnode.call(ResetState, 'sim/reset', ResetState.Request(x=[0.0, 0.0, 0.0, 0.0]))
    assert tnode.spin(5.0, until=lambda: all(math.isfinite(v) for v in tnode.js[-1][2]))
    assert len(tnode.js) > n


def _armed_enabled(graph, tnode, plant='block1996_energy', sim_params=None, sup_params=None):
    start(graph, 'sim', {'plant': plant, **(sim_params or {})})
    start(graph, 'supervisor', {'plant': plant, 'startup_grace': 0.5, **(sup_params or {})})
    wait_samples(tnode, graph)
    # arm once everything is connected: clears a fault latched while discovery still ran
    assert tnode.call(SetBool, 'supervisor/arm', SetBool.Request(data=True)).success
    tnode.fake = 0.5
    assert tnode.spin(30.0, until=lambda: tnode.js and tnode.js[-1][4][0] == pytest.approx(0.5)), \
        'the supervisor does not enable the plant'
    tnode.spin(1.0)  # past the supervisor's start-up grace


def test_a_command_without_the_token_of_the_enable_moves_nothing(graph, tnode):
    """With the real supervisor: the fake controller's commands act while they carry the
    enable's token; without it (a stray publisher) a command far over the limit neither
    acts nor latches a fault, and the plant counts it."""
    _armed_enabled(graph, tnode, sup_params={'require_controller_state': False})
    assert tnode.token != 0
    tnode.fake, tnode.fake_token = 50.0, 0
    assert tnode.spin(10.0, until=lambda: tnode.plant_status[-1].commands_foreign > 20)
    tnode.spin(0.2)
    assert all(e[0] == 0.0 for *_, e in tnode.js[-20:]), tnode.js[-1]
    assert not tnode.status[-1].fault and tnode.status[-1].torque_enabled, tnode.status[-1]
    tnode.fake, tnode.fake_token = 0.5, None
    assert tnode.spin(10.0, until=lambda: tnode.js[-1][4][0] == pytest.approx(0.5))


def test_nan_from_plant_zero_and_fault(graph, tnode):
    _armed_enabled(graph, tnode, sup_params={'require_controller_state': False})
    assert tnode.call(SetBool, 'sim/inject_nan', SetBool.Request(data=True)).success
    assert tnode.spin(30.0, until=lambda: tnode.status and tnode.status[-1].fault)
    st = tnode.status[-1]
    assert st.fault_reason.startswith('nonfinite_joint_states'), st.fault_reason
    tnode.spin(0.5)
    # the plant's gate zeroes the very sample that is NaN, and every one after it
    nan = [i for i, (_, _, pos, _, _) in enumerate(tnode.js) if any(math.isnan(v) for v in pos)]
    assert nan and all(e[0] == 0.0 for *_, e in tnode.js[nan[0]:])
    assert any(ps.fault.startswith('nonfinite_joint_states') for ps in tnode.plant_status)


def test_stale_joint_states_latch(graph, tnode):
    # only the plant/status path: the fake controller lives in this (normal-priority) test
    # process, and a hiccup of it would latch stale_controller_state first
    _armed_enabled(graph, tnode, sup_params={'require_controller_state': False})
    graph.signal('sim', signal.SIGSTOP)     # the source the supervisor watches goes quiet
    time.sleep(0.4)
    graph.signal('sim', signal.SIGCONT)
    assert tnode.spin(10.0, until=lambda: tnode.status and tnode.status[-1].fault)
    assert tnode.status[-1].fault_reason.startswith('stale_joint_states'), tnode.status[-1].fault_reason
    t = time.time()
    tnode.spin(10.0, until=lambda: sum(1 for _, r, *_ in tnode.js if r > t) >= 100)
    later = [e[0] for s, r, _, _, e in tnode.js if r > t]
    assert later and all(u == 0.0 for u in later)   # latched: the fake controller is ignored
    # re-arming clears the fault and the plant applies commands again
    assert tnode.call(SetBool, 'supervisor/arm', SetBool.Request(data=True)).success
    assert tnode.spin(5.0, until=lambda: tnode.js[-1][4][0] == pytest.approx(0.5))


def test_stale_controller_latch(graph, tnode):
    _armed_enabled(graph, tnode)
    tnode.fake = None                       # the controller goes quiet
    assert tnode.spin(10.0, until=lambda: tnode.status and tnode.status[-1].fault)
    assert tnode.status[-1].fault_reason.startswith('stale_controller_state')


def test_supervisor_kill_zero(graph, tnode):
    p = load_plant('block1996_energy')
    _armed_enabled(graph, tnode)
    tnode.spin(0.5)
    t_kill = graph.kill('supervisor')
    t0 = wait_zero(tnode, t_kill)
    assert t0 is not None, after(tnode.js, t_kill)
    dt = t0 - t_kill
    print(f'supervisor kill -> zero: {dt * 1e3:.1f} ms')
    # the plant's enable lapses: within the lease (0.1 s) + one sample + transport slack
    assert dt <= 0.1 + p.sample_period + 0.005, dt


def test_up_arms_again_after_a_stale_fault_before_the_trial(graph, tnode):
    """`pendubot up` arms the supervisor before the trial; a stale_* fault that latches then
    (a process stalled by the start-up load) is cleared by arming again, and one that stays
    is reported by name."""
    from pendubot_bringup.up import Monitor
    start(graph, 'sim', {'plant': 'block1996_energy'})
    start(graph, 'supervisor', {'plant': 'block1996_energy', 'startup_grace': 0.5,
                                'require_controller_state': False})
    wait_samples(tnode, graph)
    tnode.spin(1.0)  # past the supervisor's start-up grace
    mon = Monitor(name='arm_test', init=False)   # in the probe's rclpy context
    said = []
    try:
        # the supervisor hears the plant, and is past its start-up grace for it
        assert mon.spin_for(20.0, until=lambda: mon.status is not None and mon.status.samples > 0)
        mon.spin_for(0.6)
        graph.signal('sim', signal.SIGSTOP)      # plant/status stops: stale at every arm
        mon.spin_for(0.3)                        # (past the supervisor's stale_timeout)
        with pytest.raises(RuntimeError, match=r'after arming: .*\(stale_joint_states'):
            mon.arm(10.0, log=said.append, attempts=2)
        assert len(said) == 1 and 'latched stale_joint_states' in said[0], said

        def resume(msg):                         # the stalled process comes back
            said.append(msg)
            graph.signal('sim', signal.SIGCONT)
            mon.spin_for(0.5)
        mon.arm(10.0, log=resume)
        assert len(said) == 2, said
        st = mon.status
        assert st.armed and not st.fault and not list(st.active_conditions), st
    finally:
        graph.signal('sim', signal.SIGCONT)
        mon.close()


def test_a_timed_command_acts_at_its_stamp_plus_act_delay(graph, tnode):
    # a controller answering every 5 ms sample at once with act_delay 8 ms: each command
    # acts from the first sample at or after stamp + 8 ms, two samples on, never earlier
    # (acting on arrival it would show one sample on); the effort names the sample answered
    from sensor_msgs.msg import JointState
    from pendubot_common import qos
    Ts = load_plant('block1996_energy').sample_period
    start(graph, 'sim', {'plant': 'block1996_energy'})
    wait_samples(tnode, graph)
    tnode.enable(effort_limit=5.0)

    def effort_for(stamp):
        return 0.01 * (1 + round(stamp / Ts) % 9)

    def answer(m):
        c = tnode.EffortCommand()
        c.header.stamp = m.header.stamp
        c.effort = effort_for(sec(m.header.stamp))
        c.act_delay = 0.008
        c.token = tnode.token
        tnode.eff_pub.publish(c)

    tnode.node.create_subscription(JointState, 'joint_states', answer, qos.SENSOR)
    n = len(tnode.js)
    assert tnode.spin(20.0, until=lambda: len(tnode.js) >= n + 400)
    shown = [(s, e[0]) for s, _, _, _, e in tnode.js[n + 20:]]
    on_time = sum(1 for s, u in shown if u == pytest.approx(effort_for(s - 2 * Ts), abs=1e-9))
    early = [(s, u) for s, u in shown if u == pytest.approx(effort_for(s - Ts), abs=1e-9)
             or u == pytest.approx(effort_for(s), abs=1e-9)]
    assert not early, early[:10]
    assert on_time >= 0.9 * len(shown), (on_time, len(shown), shown[:20])
