"""The stock ROS 2 Jazzy ``ros2`` command for the tests (installed into .venv from
../shared/ros2-tools by tools/ros2-tools.sh, which ``make test`` runs).

``ros2(env, *args)`` runs one command; ``Daemon(env)`` runs the ros2 daemon of the test's
domain for listings (``--no-daemon`` commands spin briefly and may miss part of the graph),
and stops it after. Tests that need the tools call ``require_ros2()`` first: it skips with
the reason where they are not installed.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / 'shared' / 'ros2-tools'


def ros2_path() -> Path:
    return Path(sys.prefix) / 'bin' / 'ros2'


def require_ros2() -> Path:
    """The ``ros2`` executable, or skip the test saying why it is missing."""
    exe = ros2_path()
    if exe.is_file() and os.access(exe, os.X_OK):
        return exe
    if not SHARED.is_dir():
        pytest.skip(f'the stock ros2 tools are not available: {SHARED} is missing')
    pytest.skip(f'the stock ros2 tools are not installed in {sys.prefix}: run '
                'tools/ros2-tools.sh (make test does)')


def ros2(env, *args, timeout=60.0, check=False, input=None) -> subprocess.CompletedProcess:
    """``ros2 ARGS...`` in ``env``; its output as text."""
    r = subprocess.run([str(require_ros2()), *args], env=env, capture_output=True,
                       text=True, timeout=timeout, input=input)
    if check and r.returncode != 0:
        raise AssertionError(f'ros2 {" ".join(args)} exited {r.returncode}:\n'
                             f'{r.stdout}\n{r.stderr}')
    return r


class Daemon:
    """``with Daemon(env):`` the ros2 daemon of env's ROS_DOMAIN_ID, stopped after."""

    def __init__(self, env):
        self.env = env

    def __enter__(self):
        ros2(self.env, 'daemon', 'start', timeout=60.0, check=True)
        return self

    def __exit__(self, *exc):
        ros2(self.env, 'daemon', 'stop', timeout=60.0)
        return False
