"""A terminal's Ctrl-C reaches a launched process twice: from the terminal (the whole
foreground process group gets SIGINT) and from ``ros2 launch``, which sends its own SIGINT
to each process on the first. A process must then exit cleanly (code 0) whenever the second
one comes, also while the interpreter exits. Here: SIGINT, then SIGINT every millisecond
until the process has exited.
"""
import os
import signal
import subprocess
import time

import pytest

import _emulated_common
from _graph_common import executable_or_skip as _exe

STOP_S = 30.0   # s a stop may take


def stop_under_repeated_sigint(proc):
    """SIGINT, then SIGINT every ms until ``proc`` exits; its exit code (None: not within
    STOP_S)."""
    deadline = time.monotonic() + STOP_S
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            proc.send_signal(signal.SIGINT)
        except ProcessLookupError:
            break
        time.sleep(0.001)
    try:
        return proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return None


def start_then_stop(cmd, log, ready, env=None):
    """Start ``cmd`` (output to ``log``), wait until ``ready(log text)``, stop it under
    repeated SIGINT; its exit code."""
    with open(log, 'w') as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60.0
        while not ready(log.read_text()) and proc.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ready(log.read_text()), log.read_text()
        return stop_under_repeated_sigint(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.process
@pytest.mark.parametrize('board', ['virtual_arduino', pytest.param(
    'emulated_board', marks=_emulated_common.needs_emulator)])
def test_a_board_stand_in_exits_cleanly_under_a_second_sigint(tmp_path, board):
    link, log = tmp_path / 'vdev', tmp_path / 'vdev.log'
    more = []
    if board == 'emulated_board':
        more = ['--build', str(_emulated_common.build(tmp_path / 'emu'))]
    code = start_then_stop([_exe('pendubot_sim', board), '--plant', 'block1996_energy',
                            '--link', str(link), *more], log, lambda text: link.exists())
    assert code == 0, (code, log.read_text()[-2000:])
    assert not link.exists() and not link.is_symlink()   # it took its link with it


def test_the_bag_recorder_exits_cleanly_under_a_second_sigint(ros_env, tmp_path):
    from pendubot_bag.reader import BagReader
    log = tmp_path / 'rec.log'
    code = start_then_stop([_exe('pendubot_bag', 'bag_recorder'), '-a', '-o',
                            str(tmp_path / 'bag')], log, lambda text: 'recording to' in text,
                           env=ros_env)
    assert code == 0, (code, log.read_text()[-2000:])
    assert BagReader(str(tmp_path / 'bag')).complete
    assert os.path.isfile(tmp_path / 'bag' / 'metadata.yaml')


@pytest.mark.parametrize('package,name', [('pendubot_sim', 'sim'),
                                          ('pendubot_control', 'controller'),
                                          ('pendubot_control', 'supervisor')])
def test_a_node_exits_cleanly_under_a_second_sigint(ros_env, tmp_path, package, name):
    """run_node's teardown, then the interpreter's exit, with SIGINT arriving all along."""
    log = tmp_path / f'{name}.log'
    code = start_then_stop([_exe(package, name), '--ros-args', '-p', 'thread_priority:=0'],
                           log, lambda text: '[INFO]' in text, env=ros_env)
    assert code == 0, (code, log.read_text()[-2000:])
