"""Two rigs in one ROS domain (docs/lab.md), side by side: rigA as `pendubot up --namespace
rigA --record` starts it, rigB as `ros2 launch pendubot_bringup sim.launch.py
namespace:=rigB record:=... autostart:=true` starts it (the processes of
graph_spec.launch_processes, the one-shot start_trial among them, started by the test;
tests/test_stock_launch.py runs the launch files themselves with the stock `ros2 launch`).

One graph serves every assertion: both rigs swing up and balance, each rig's parameters
are its own, a setpoint sent to rigA by the graph tool with its namespace moves rigA and
never reaches rigB, and each rig's bag holds only its own topics.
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
MAX_REARMS = 4   # faults of a loaded machine that the test clears by arming again
NEW_Q1 = math.pi - 0.2        # rad, rigA's setpoint after the command (up branch)


def _tool(args, env, timeout=60):
    p = subprocess.run([sys.executable, '-m', 'pendubot_tools.cli', *args], env=env,
                       capture_output=True, text=True, timeout=timeout)
    return p.returncode, p.stdout, p.stderr


def _near(a, b, tol):
    return abs(math.remainder(a - b, 2 * math.pi)) < tol


def test_two_namespaced_rigs_in_one_domain(ros_env, tmp_path):
    from pendubot_bag.info import bag_info
    from pendubot_bringup.graph import Graph
    from pendubot_bringup.graph_spec import bag_path, launch_processes
    from pendubot_bringup.up import Monitor
    from pendubot_msgs.msg import SupervisorStatus
    from pendubot_tools.rundata import read_run, rig_topics
    from rclpy.parameter import parameter_value_to_python
    from rclpy.parameter_client import AsyncParameterClient

    # the lab's own params file, for every rig: no online re-identification (the file is
    # the rig), which keeps the two graphs' CPU down
    lab = tmp_path / 'lab.yaml'
    lab.write_text('/**/controller:\n  ros__parameters:\n    model_adapt: false\n')
    up_a = subprocess.Popen(
        [sys.executable, '-m', 'pendubot_tools.cli', 'up', '--headless', '--plant', PLANT,
         '--namespace', 'rigA', '--record', str(tmp_path / 'rigA'), '--duration', '0',
         '--startup-timeout', '90', '--params-file', str(lab)],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    launch_b = Graph(env=ros_env, log_dir=tmp_path / 'rigB-logs')
    for p in launch_processes({'plant': PLANT, 'target': 'top', 'namespace': 'rigB',
                               'autostart': 'true', 'record': str(tmp_path / 'rigB'),
                               'params_file': str(lab)}, rig=False, startup_timeout=90.0):
        launch_b.start(p.name, p.argv())
    mons = {}

    def logs():
        return {'rigA': up_a.poll(), 'rigB': launch_b.dead(),
                **{n: c.log_text()[-1500:] for n, c in launch_b.children.items()
                   if c.poll() not in (None, 0)}}
    try:
        # each rig watched from this process by a monitor in its namespace, as `up` does
        mons = {'rigA': Monitor(name='lab_test', namespace='rigA'),
                'rigB': Monitor(name='lab_test', namespace='rigB', init=False)}
        a, b = mons['rigA'].stats, mons['rigB'].stats
        rearmed = []

        def spin(seconds, until):
            t_end = time.time() + seconds
            while time.time() < t_end and not until():
                for ns, m in mons.items():
                    m.spin_for(0.02)
                    st = m.status
                    if st is not None and st.fault and len(rearmed) < MAX_REARMS:
                        # a process starved by a loaded machine latched a stale_* fault, or
                        # a late catch left the shoulder's bound (out_of_bounds): arm again,
                        # as an operator would (the controller swings up again); this test
                        # is of the namespaces, not of the catch
                        rearmed.append((ns, st.fault_reason))
                        try:
                            m.arm(20.0)
                        except RuntimeError:   # latched again at once: the next pass re-arms
                            pass
                if up_a.poll() is not None or [d for d in launch_b.dead() if d[0] != 'start_trial']:
                    break
            return until()

        assert spin(120.0, lambda: a.within_tol() and b.within_tol()), \
            (a.summary(PLANT, 'top'), b.summary(PLANT, 'top'), rearmed, logs())
        # the launch path's start-up sequence did its job and ended
        assert launch_b['start_trial'].poll() == 0, logs()

        # each rig's parameters are its own: rigA's controller runs its plant's overlay
        client = AsyncParameterClient(mons['rigA'].node, '/rigA/controller')
        assert client.wait_for_services(timeout_sec=20.0)
        future = client.get_parameters(['energy_margin', 'plant'])
        mons['rigA'].spin_for(20.0, until=future.done)
        assert [parameter_value_to_python(v) for v in future.result().values] == [0.003, PLANT]

        b_seen = []   # rigB's (position, setpoint) from before the command on
        mons['rigB'].node.create_subscription(
            SupervisorStatus, 'supervisor/status',
            lambda m: b_seen.append((list(m.position), list(m.x_setpoint))), 50)
        spin(5.0, lambda: len(b_seen) > 5)
        # a setpoint for rigA, sent by the graph tool with rigA's namespace
        rc, out, err = _tool(['service', 'call', '-n', 'rigA', 'controller/set_setpoint',
                              f'{{q1: {NEW_Q1}, branch: up}}'], ros_env)
        assert rc == 0 and 'success: True' in out, (rc, out, err)
        # both balance, rigA at its new setpoint and rigB at the top (a rig that a loaded
        # machine made drop swings up and catches again; its setpoint stays)
        there = spin(90.0, lambda: a.x_setpoint and _near(a.x_setpoint[0], NEW_Q1, 1e-6)
                     and a.within_tol() and b.within_tol())
        assert there, (a.summary(PLANT, 'top'), b.summary(PLANT, 'top'), rearmed, logs())
        # the controllers read the lab's file after config/ (a rig's identity the same way)
        future = client.get_parameters(['model_adapt'])
        mons['rigA'].spin_for(20.0, until=future.done)
        assert parameter_value_to_python(future.result().values[0]) is False
        # rigA's command never reached rigB: its setpoint stayed the top throughout
        assert len(b_seen) > 20, 'rigB fell silent'
        assert all(_near(sp[0], math.pi, 1e-9) for _, sp in b_seen), \
            [s for s in b_seen if not _near(s[1][0], math.pi, 1e-9)][:3]
        print(f'armed again after faults: {rearmed}')
    finally:
        for m in reversed(list(mons.values())):
            m.close()
        if up_a.poll() is None:
            up_a.send_signal(signal.SIGINT)
        launch_b.stop()
    out, err = up_a.communicate(timeout=60)
    summary = json.loads([ln for ln in out.splitlines() if ln.strip()][-1])
    assert not summary['dead'] and summary['stop'] == 'interrupted', (summary, err[-3000:])
    assert summary['namespace'] == '/rigA', summary

    # each bag holds its own rig's topics and no other's
    for ns, bag in (('rigA', summary['bag']), ('rigB', bag_path(str(tmp_path / 'rigB')))):
        topics = {t['name'] for t in bag_info(bag)['topics']}
        assert f'/{ns}/joint_states' in topics and f'/{ns}/supervisor/status' in topics, topics
        assert all(t.startswith(f'/{ns}/') for t in topics), topics
        joint, state = rig_topics(bag)
        assert joint == f'/{ns}/joint_states'
        run = read_run(bag, joint, state)
        assert len(run['t']) > 100 and 'balance' in set(run['mode'])
