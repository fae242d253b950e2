"""Shared pytest set-up.

Tests run against the packages as colcon installed them into .venv (``make test`` builds
first). Graph tests isolate themselves with the ``ros_env`` fixture: a DDS domain of their
own, discovery limited to localhost.
"""
import os
import random

import pytest


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for one isolated ROS graph: a unique ROS_DOMAIN_ID on localhost.

    Set in this process (for an in-test rclpy context) and returned as a dict for the
    subprocesses the test starts.
    """
    domain = str(random.Random(os.getpid() ^ random.getrandbits(32)).randint(100, 230))
    monkeypatch.setenv('ROS_DOMAIN_ID', domain)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return dict(os.environ)
