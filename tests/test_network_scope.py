"""A node process discovers only this host unless the user opts in to the network, and says
so loudly when they do (pendubot_common.spin.discovery_scope, called by run_node)."""
import subprocess

import pytest

from pendubot_common.spin import DISCOVERY_ENV, discovery_scope


def test_unset_becomes_localhost():
    env = {}
    assert discovery_scope(env) is None
    assert env[DISCOVERY_ENV] == 'LOCALHOST'


@pytest.mark.parametrize('value', ['LOCALHOST', 'localhost', 'OFF'])
def test_a_local_choice_is_kept_quietly(value):
    env = {DISCOVERY_ENV: value}
    assert discovery_scope(env) is None and env[DISCOVERY_ENV] == value


@pytest.mark.parametrize('value', ['SUBNET', 'SYSTEM_DEFAULT'])
def test_the_network_is_an_opt_in_with_a_warning(value):
    env = {DISCOVERY_ENV: value}
    why = discovery_scope(env)
    assert env[DISCOVERY_ENV] == value
    assert why and 'reachable from the network' in why and 'effort_command' in why
    assert 'SROS2' in why


@pytest.mark.process
def test_a_node_started_on_the_subnet_warns_before_anything_else(ros_env):
    from _graph_common import executable_or_skip
    exe = executable_or_skip('pendubot_control', 'controller')
    env = dict(ros_env, **{DISCOVERY_ENV: 'SUBNET'})
    # a plant that does not exist: the node refuses to start (exit 2) right after the warning
    r = subprocess.run([str(exe), '--ros-args', '-p', 'plant:=no_such_plant'], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert 'WARNING: ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: this node is reachable' in r.stderr
    env[DISCOVERY_ENV] = 'LOCALHOST'
    r = subprocess.run([str(exe), '--ros-args', '-p', 'plant:=no_such_plant'], env=env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'reachable from the network' not in r.stderr
