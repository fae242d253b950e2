"""The full device graph: virtual Arduino (or the emulated board: the firmware image on
simavr) + driver + supervisor + controller (real processes, real pty) swings up and balances
at the top, like the sim graph."""
import os
import sys
import time

import pytest

pytest.importorskip('serial')
pytest.importorskip('rclpy')

SRC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'src',
                   'pendubot_bringup')
try:
    import pendubot_bringup.hardware  # noqa: F401
except ImportError:
    sys.path.insert(0, SRC)

from pendubot_bringup.graph import Graph, ros_env as graph_env  # noqa: E402
from pendubot_bringup.hardware import cleanup_link, start_device_graph  # noqa: E402
from pendubot_bringup.paths import find_executable  # noqa: E402

import _emulated_common  # noqa: E402


@pytest.mark.parametrize('device,plant', [
    ('virtual', 'block1996_energy'),
    pytest.param('emulated', 'block1996_energy', marks=_emulated_common.needs_emulator),
    pytest.param('emulated', 'kourtikakis2014', marks=_emulated_common.needs_emulator),
])
def test_driver_graph_balances(ros_env, tmp_path, device, plant):
    try:
        find_executable('pendubot_control', 'supervisor')
        find_executable('pendubot_control', 'controller')
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    from pendubot_bringup.up import Monitor

    g = Graph(env=graph_env(base=ros_env), log_dir=tmp_path / 'logs')
    mon = None
    try:
        # operated as `pendubot up` operates a rig: the controller starts idle, the
        # supervisor is armed once the graph is connected (arming again if a process
        # stalled by the start-up load latched a stale_* fault), then the trial begins
        vdev_args = ()
        if device == 'emulated':   # built before: the graph waits 10 s for the board's pty
            vdev_args = ('--build', str(_emulated_common.build(tmp_path / 'emu')))
        start_device_graph(g, device, plant, 'top',
                           vdev_link=str(tmp_path / 'vdev'), vdev_args=vdev_args,
                           controller_params={'start_mode': 'idle'},
                           supervisor_params={'arm_on_start': False})
        mon = Monitor(name='driver_graph_test')
        said = []
        try:
            mon.start_trial(60.0, 'swingup', dead=g.dead, log=said.append, arm_timeout=20.0)
        except RuntimeError as exc:
            pytest.fail(f'{exc} {said}\n{_logs(g)}')
        balanced_for = 0.0
        t_end = time.time() + 40.0
        last = time.time()
        while time.time() < t_end:
            mon.spin_for(0.1)
            now = time.time()
            if mon.stats.within_tol():
                balanced_for += now - last
            else:
                balanced_for = 0.0
            last = now
            assert not g.dead(), _logs(g)
            if balanced_for >= 5.0:
                break
        s = mon.stats.summary(plant, 'top')
        assert balanced_for >= 5.0, f'not balanced at the top for 5 s: {s} {said}\n{_logs(g)}'
        assert s['swingup_s'] is not None and s['mode'] == 'balance', s
    finally:
        if mon is not None:
            mon.close()
        g.stop()
        cleanup_link(g)


def _logs(g):
    return '\n'.join(f'--- {n}\n{c.log_text()[-1500:]}' for n, c in g.children.items())
