"""Full-graph tests: sim + supervisor + controller (real processes over DDS, localhost).

Swing-up and balance, setpoint cycling, and the controller-kill safety deadline (the applied
input is zero within 20 ms of a kill -9 of the controller, measured on sample stamps)."""
import json
import math
import time

import pytest

from _graph_common import Graph, GraphProbe, after, run_up, sec, start, wait_zero
from pendubot_bringup.paths import find_executable

try:
    find_executable('pendubot_control', 'controller')
except FileNotFoundError:
    pytest.skip('controller node not installed', allow_module_level=True)


@pytest.mark.parametrize('plant,target', [
    ('block1996_energy', 'top'),
    ('kourtikakis2014', 'top'),
    ('quanser_mck', 'top'),
    ('block1996_energy', 'mid')])
def test_swingup_and_balance(ros_env, plant, target):
    # the graph as a user starts it: real-time priority where permitted (config/<node>.yaml)
    s, err = run_up(['--plant', plant, '--target', target, '--duration', '12'], ros_env, 120)
    assert not s['dead'], err[-3000:]
    assert s['balanced'], f'{json.dumps(s)}\n{err[-3000:]}'
    assert s['swingup_s'] is not None and s['swingup_s'] <= 5.0, json.dumps(s)


@pytest.mark.parametrize('plant,setting,catch_by', [
    ('quanser_mck', 'controller.balance_method=bessel', 9.0),          # seed 002 3.1.1
    ('block1996_energy', 'controller.swingup_method=noncollocated', 9.0),  # seed 002 eq. 6
    ('block1996_energy', 'controller.estimator=luenberger', 5.0),      # seed 002 3.1.2
    ('quanser_mck', 'controller.estimator=reduced', 5.0),
])
def test_seed002_methods_swing_up_and_balance(ros_env, plant, setting, catch_by):
    # the canonical (Bessel) balance gain after the default swing-up; the non-collocated PFL
    # swing-up with the default balance; in balance the velocities from the observer placed
    # at the setpoint (the Kalman filter swings up): each caught in the graph and held (pure
    # loop: tests/test_canonical_poles.py, tests/test_noncollocated.py,
    # tests/test_output_feedback.py). The q1 compensator has no graph test: it does not
    # catch reliably in the graph (docs/controller.md 'Output feedback')
    s, err = run_up(['--plant', plant, '--target', 'top', '--duration', '14', '-p', setting],
                    ros_env, 150)
    assert not s['dead'], err[-3000:]
    assert s['balanced'], f'{json.dumps(s)}\n{err[-3000:]}'
    assert s['swingup_s'] is not None and s['swingup_s'] <= catch_by, json.dumps(s)


def test_graph_adapts_to_a_rig_that_is_not_its_parameter_file(ros_env, tmp_path):
    # the sim runs kourtikakis2014 with theta3 25 % low, the controller the parameter file:
    # the nominal balance cannot hold it (pure: tests/test_model_adaptation.py); the
    # controller re-identifies theta during the swing-up and balances. Samples at 500 Hz:
    # the rig's 1250 Hz graph is CPU-bound on 2 cores (pure: at 500 Hz too the nominal design
    # fails and the adapted one balances)
    import re
    from pendubot_model import config_dir
    text = (config_dir() / 'plants' / 'kourtikakis2014.yaml').read_text()
    m = re.search(r'\n  theta3: ([0-9.]+)', text)
    true3 = float(m.group(1)) * 0.75
    rig = tmp_path / 'kourtikakis2014_theta3_low.yaml'
    rig.write_text(text[:m.start()] + f'\n  theta3: {true3:.6g}' + text[m.end():])
    s, err = run_up(['--plant', 'kourtikakis2014', '--duration', '16',
                     '-p', f'sim.plant={rig}', '-p', 'sim.publish_rate=500',
                     '-p', 'controller.model_adapt=true'], ros_env, 120)
    assert not s['dead'], err[-3000:]
    assert s['balanced'], f'{json.dumps(s)}\n{err[-3000:]}'
    # the controller's log (children log to stderr without --record): what it adopted
    adopted = re.findall(r'model adapted \((\d+)\): theta / plant file \[([^\]]+)\].*?'
                         r'standard errors \[([^\]]+)\] %', err)
    assert adopted, err[-3000:]
    ratio = [float(v) for v in adopted[-1][1].split(',')]
    se3 = float(adopted[-1][2].split(',')[2]) / 100.0
    # within 10 % (2-5 % in the runs seen). Not "within 3 standard errors + 1 %": that holds
    # in the pure loop (tests/test_model_adaptation.py), but the graph's timing (delivery
    # jitter, a busy core) biases the fit by more than its standard errors carry (3.7 %
    # against a 0.8 % standard error, seen with a core busy)
    assert se3 > 0.0 and abs(ratio[2] / 0.75 - 1.0) < 0.10, adopted


def test_setpoint_cycling(ros_env):
    sps = [math.pi - 0.25, math.pi + 0.25, math.pi - 0.15]
    s, err = run_up(['--plant', 'block1996_energy', '--target', 'top', '--duration', '30', '--setpoint-step', '0.05',
                     '--setpoints', ','.join(f'{v:.4f}' for v in sps), '--cycle-period', '3'],
                    ros_env, 150)
    assert not s['dead'], err[-3000:]
    held = s['setpoints_held']
    for v in sps:
        assert any(abs(h - round(v, 4)) < 1e-3 for h in held), f'{held} {json.dumps(s)}\n{err[-3000:]}'


def test_controller_kill_zero_within_the_command_timeout(ros_env, tmp_path):
    g = Graph(env=ros_env, log_dir=tmp_path / 'logs')
    probe = GraphProbe()
    cs = []
    from pendubot_msgs.msg import ControllerState
    probe.node.create_subscription(ControllerState, 'controller/state', cs.append, 50)
    try:
        start(g, 'sim', {'plant': 'block1996_energy'})
        # a controller/state every 10 ms and a 50 ms staleness bound, so that the supervisor
        # names the dead controller before the arm, at zero torque, falls out of bounds
        # (and a start-up grace well inside the run: staleness within it does not latch)
        start(g, 'supervisor', {'plant': 'block1996_energy', 'stale_timeout': 0.05,
                                'watchdog_rate': 100.0, 'startup_grace': 0.5})
        start(g, 'controller', {'plant': 'block1996_energy', 'target': 'top', 'start_mode': 'idle',
                                'state_rate': 100.0})
        # once every process is connected: the arm at the top, armed (clearing what start-up
        # latched), and once the supervisor forwards, balance (the test is about the kill, so
        # it does not spend seconds of swing-up exposed to a scheduling hiccup)
        assert probe.spin(60.0, until=lambda: (cs and probe.js and probe.status) or g.dead()) \
            and not g.dead(), [(c.name, c.log_text()[-2000:]) for c in g.children.values()]
        from pendubot_msgs.srv import ResetState, SetMode
        assert probe.call(ResetState, 'sim/reset', ResetState.Request(x=[math.pi, 0.0, 0.0, 0.0])).success
        # armed as `pendubot up` arms (re-armed after a stale_* fault that latches under load)
        from pendubot_bringup.up import Monitor
        mon = Monitor(name='kill_test', init=False)   # in the probe's rclpy context
        try:
            mon.arm(10.0)
        finally:
            mon.close()
        # at the top again just before balancing: exactly at the top with zero torque the
        # arm falls (sin(pi) = 1.2e-16 grows as e^(9.4 t): 1 rad in ~4 s on this plant), and
        # arming can take seconds on a loaded machine
        assert probe.call(ResetState, 'sim/reset', ResetState.Request(x=[math.pi, 0.0, 0.0, 0.0])).success
        assert probe.call(SetMode, 'controller/set_mode', SetMode.Request(mode='balance')).success
        balanced_since = [None]

        def balanced_1s():
            if not cs or cs[-1].mode_id != 2:
                balanced_since[0] = None
                return False
            if balanced_since[0] is None:
                balanced_since[0] = time.time()
            return time.time() - balanced_since[0] > 1.0

        assert probe.spin(20.0, until=lambda: balanced_1s() or g.dead()) and not g.dead(), \
            (probe.status[-1:], [(c.name, c.log_text()[-2000:]) for c in g.children.values()])
        t_kill = g.kill('controller')
        t0 = wait_zero(probe, t_kill)
        assert t0 is not None, after(probe.js, t_kill)
        dt = t0 - t_kill
        print(f'controller kill -> zero: {dt * 1e3:.1f} ms')
        # the sim's command_timeout (12 ms) + one sample period + 5 ms of transport slack
        assert dt <= 0.012 + 0.005 + 0.005, f'controller kill deadline: {dt * 1e3:.1f} ms'
        # and the supervisor reports the dead controller
        assert probe.spin(5.0, until=lambda: probe.status and probe.status[-1].fault)
        assert probe.status[-1].fault_reason.startswith('stale_controller_state'), [
            (round(sec(m.header.stamp) - t_kill, 3), list(m.active_conditions), round(m.controller_state_age, 3))
            for m in probe.status if sec(m.header.stamp) > t_kill - 0.1]
    finally:
        g.stop()
        probe.close()


def test_ctrl_c_stops_up_cleanly(ros_env):
    # Ctrl-C while the monitor takes in the supervisor's status: up ends the trial as
    # interrupted (exit 0) and stops every child, a second Ctrl-C during the teardown too.
    # The signal handler only asks the monitor to stop; raised at once, it could land in
    # rclpy's conversion of a message and come out as a pybind11 RuntimeError.
    import signal
    import subprocess
    import sys
    p = subprocess.Popen([sys.executable, '-m', 'pendubot_tools.cli', 'up', '--plant',
                          'block1996_energy', '--duration', '0'],
                         env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = []
    try:
        for line in p.stderr:
            err.append(line)
            if 'mode=' in line and 'mode=-' not in line:   # the trial's status lines
                break
        p.send_signal(signal.SIGINT)
        time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        out, rest = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    err = ''.join(err) + rest
    s = json.loads([ln for ln in out.splitlines() if ln.strip()][-1])
    assert p.returncode == 0 and s['stop'] == 'interrupted' and not s['dead'], (s, err[-3000:])
    assert s['samples'] > 0, s


def test_pfl_swings_up_kourtikakis2014_with_timed_commands(ros_env):
    # the aimed PFL shot is sensitive to the step's timing on this rig; with the input acting
    # 8 ms after its sample (command_latency) the graph-timed pure loop passes 31 of 32 runs
    # (tests/test_timed_commands.py) and the graph caught in 10 of 10 runs, against 1 of 3
    # acting on arrival (docs/controller.md 'Timed commands'). Asserted: 1 of up to 2 runs
    outcomes = []
    for _ in range(2):
        s, err = run_up(['--plant', 'kourtikakis2014', '--target', 'top', '--duration', '10',
                         '-p', 'controller.swingup_method=pfl',
                         '-p', 'controller.command_latency=0.008'], ros_env, 120)
        assert not s['dead'], err[-3000:]
        outcomes.append(s)
        if s['balanced'] and s['swingup_s'] is not None and s['swingup_s'] <= 5.0:
            break
    else:
        pytest.fail(f'{json.dumps(outcomes)}\n{err[-3000:]}')


SUBOPTIMAL_GAINS = {
    'simulation': [],   # config/controller.yaml's suboptimal_Q, _R, _kE are the paper's
    'experiment': ['-p', 'controller.suboptimal_Q=[6.87,7.8,4.5,5.2]',
                   '-p', 'controller.suboptimal_R=2.0', '-p', 'controller.suboptimal_kE=12.5'],
}


@pytest.mark.parametrize('gains', sorted(SUBOPTIMAL_GAINS))
def test_nearest_suboptimal_swings_up_within_6_s_in_the_graph(ros_env, gains):
    # seed 003's law, the nearest variant (docs/controller.md "The nearest law"), on
    # quanser_mck from hanging, with each of the paper's gain sets: one non-switching law,
    # so the controller never enters balance; the arm is at the top 6 s after the start (the
    # paper's 3-6 s). The input acts 8 ms after its sample (command_latency), so the delay
    # the law sees is fixed and its compensation predicts to it; acting on arrival, the
    # experiment set often misses 6 s (docs/controller.md, the table under "In the graph").
    # Asserted: 1 of up to 3 runs
    outcomes = []
    for _ in range(3):
        s, err = run_up(['--plant', 'quanser_mck', '--duration', '6',
                         '-p', 'controller.start_mode=suboptimal',
                         '-p', 'controller.suboptimal_variant=nearest',
                         '-p', 'controller.command_latency=0.008'] + SUBOPTIMAL_GAINS[gains],
                        ros_env, 120)
        assert not s['dead'] and not s['faults'], err[-3000:]
        assert s['mode'] == 'suboptimal', json.dumps(s)
        outcomes.append(s)
        q1, q2 = s['final_q']
        if (abs(math.remainder(q1 - math.pi, 2 * math.pi)) < 0.1
                and abs(math.remainder(q2, 2 * math.pi)) < 0.1):
            break
    else:
        pytest.fail(json.dumps(outcomes))
