"""Shared pytest set-up.

Tests run against the packages as colcon installed them into .venv (``make test`` builds
first). Graph tests isolate themselves with the ``ros_env`` fixture: a DDS domain of their
own, discovery limited to localhost.
"""
import pytest

PROCESS_MARK = 'process'


def pytest_configure(config):
    config.addinivalue_line(
        'markers', f'{PROCESS_MARK}: starts processes (nodes, a ROS graph, a pty device, a '
        'compiler); `make test-fast` runs the others')


def pytest_collection_modifyitems(config, items):
    """A test that takes ``ros_env`` starts a ROS graph: it is a process test, as is one
    whose module or function says so with ``pytest.mark.process``."""
    for item in items:
        if 'ros_env' in item.fixturenames:
            item.add_marker(PROCESS_MARK)


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for one isolated ROS graph (``pendubot_bringup.graph.isolated_env``).

    Set in this process (for an in-test rclpy context) and returned as a dict for the
    subprocesses the test starts.
    """
    from pendubot_bringup.graph import isolated_env

    env = isolated_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'AMENT_PREFIX_PATH'):
        monkeypatch.setenv(key, env[key])
    return env
