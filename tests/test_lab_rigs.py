"""Two rigs in one ROS domain (docs/lab.md): `pendubot up --namespace` twice, side by side.

One graph serves every assertion: both rigs swing up and balance, the graph tools reach
each by its namespace (a parameter of the one's controller, a setpoint sent to it), the
setpoint moves that rig and never the other, and each rig's bag holds only its own topics.
"""
import json
import math
import signal
import subprocess
import sys
import time

import pytest

from pendubot_bringup.paths import find_executable

try:
    find_executable('pendubot_control', 'controller')
except FileNotFoundError:
    pytest.skip('controller node not installed', allow_module_level=True)

PLANT = 'block1996_energy'
RIGS = ('rigA', 'rigB')
NEW_Q1 = math.pi - 0.2        # rad, rigA's setpoint after the command (up branch)


def _up(ns, record, env):
    cmd = [sys.executable, '-m', 'pendubot_tools.cli', 'up', '--headless', '--plant', PLANT,
           '--namespace', ns, '--record', str(record), '--duration', '0',
           '--startup-timeout', '90']
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _tool(args, env, timeout=60):
    p = subprocess.run([sys.executable, '-m', 'pendubot_tools.cli', *args], env=env,
                       capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def _summary(proc, timeout=60):
    out, err = proc.communicate(timeout=timeout)
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert lines, err[-3000:]
    return json.loads(lines[-1]), err


def _near(a, b, tol):
    return abs(math.remainder(a - b, 2 * math.pi)) < tol


def test_two_namespaced_rigs_in_one_domain(ros_env, tmp_path):
    from pendubot_bag.info import bag_info
    from pendubot_bringup.up import Monitor
    from pendubot_tools.rundata import read_run, rig_topics

    ups = {ns: _up(ns, tmp_path / ns, ros_env) for ns in RIGS}
    mons = {}
    try:
        # watching each rig from this process, as `up` does: a monitor in its namespace
        mons = {'rigA': Monitor(name='lab_test', namespace='rigA'),
                'rigB': Monitor(name='lab_test', namespace='rigB', init=False)}

        def spin(seconds, until):
            t_end = time.time() + seconds
            while time.time() < t_end:
                for m in mons.values():
                    m.spin_for(0.02)
                if until() or any(p.poll() is not None for p in ups.values()):
                    break
            return until()

        def logs():
            return {ns: p.poll() for ns, p in ups.items()}

        balanced = spin(120.0, lambda: all(m.stats.within_tol() for m in mons.values()))
        assert balanced, f'not both balanced: {[m.stats.summary(PLANT, "top") for m in mons.values()]} {logs()}'

        # each rig's parameters are its own: rigA's controller runs its plant's overlay
        from rclpy.parameter import parameter_value_to_python
        from rclpy.parameter_client import AsyncParameterClient
        a_mon = mons['rigA']
        client = AsyncParameterClient(a_mon.node, '/rigA/controller')
        assert client.wait_for_services(timeout_sec=20.0)
        future = client.get_parameters(['energy_margin', 'plant'])
        a_mon.spin_for(20.0, until=future.done)
        values = [parameter_value_to_python(v) for v in future.result().values]
        assert values == [0.003, PLANT], values

        from pendubot_msgs.msg import SupervisorStatus
        b_seen = []   # rigB's (position, setpoint, mode) from before the command on
        mons['rigB'].node.create_subscription(
            SupervisorStatus, 'supervisor/status',
            lambda m: b_seen.append((list(m.position), list(m.x_setpoint), m.mode)), 50)
        spin(5.0, lambda: len(b_seen) > 5)
        # a setpoint for rigA, sent by the graph tool with rigA's namespace
        rc, out, err = _tool(['service', 'call', '-n', 'rigA', 'controller/set_setpoint',
                              f'{{q1: {NEW_Q1}, branch: up}}'], ros_env)
        assert rc == 0 and 'success: True' in out, (rc, out, err)
        a, b = mons['rigA'].stats, mons['rigB'].stats
        # both balance, rigA at its new setpoint and rigB at the top (a rig that a loaded
        # machine made drop swings up and catches again: its setpoint stays)
        there = spin(90.0, lambda: a.x_setpoint and _near(a.x_setpoint[0], NEW_Q1, 1e-6)
                     and a.within_tol() and b.within_tol())
        assert there, (a.summary(PLANT, 'top'), b.summary(PLANT, 'top'), logs())
        # rigA's command never reached rigB: its setpoint stayed the top throughout
        assert len(b_seen) > 20, 'rigB fell silent'
        assert all(_near(sp[0], math.pi, 1e-9) for _, sp, _ in b_seen), \
            [b for b in b_seen if not _near(b[1][0], math.pi, 1e-9)][:3]
    finally:
        for m in reversed(list(mons.values())):
            m.close()
        for p in ups.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
    runs = {ns: _summary(p) for ns, p in ups.items()}
    for ns, (s, err) in runs.items():
        assert not s['dead'] and s['stop'] == 'interrupted', (ns, s, err[-3000:])
        assert s['namespace'] == f'/{ns}', s

    # each bag holds its own rig's topics and no other's
    for ns, (s, _) in runs.items():
        topics = {t['name'] for t in bag_info(s['bag'])['topics']}
        assert f'/{ns}/joint_states' in topics and f'/{ns}/supervisor/status' in topics, topics
        assert all(t.startswith(f'/{ns}/') for t in topics), topics
        joint, state = rig_topics(s['bag'])
        assert joint == f'/{ns}/joint_states'
        run = read_run(s['bag'], joint, state)
        assert len(run['t']) > 100 and 'balance' in set(run['mode'])
