"""A node process talks over UDP, never Fast DDS's shared memory, and stays on this host
(pendubot_common.spin.transport_scope, called by run_node after discovery_scope).

Shared memory is what let a ``ros2`` command started beside the graph stop the loop for a
third of a second (the port health check's 333 ms sleep in the sending thread); the process
test below checks the node's own mappings and sockets, and that a participant with the
stock configuration (shared memory and UDP, as every ``ros2`` command has) still hears it.
"""
import os
import subprocess

import pytest

from pendubot_common.spin import (DISCOVERY_ENV, LOOPBACK_PROFILE, PROFILE_ENVS,
                                  TRANSPORTS_ENV, discovery_scope, participant_scope,
                                  transport_scope)


def test_localhost_becomes_the_loopback_profile():
    env = {}
    discovery_scope(env)
    assert transport_scope(env) == 'loopback'
    # the rmw adds shared memory itself for LOCALHOST: the profile is taken as it is instead
    assert env[DISCOVERY_ENV] == 'SYSTEM_DEFAULT'
    assert env[PROFILE_ENVS[0]] == LOOPBACK_PROFILE and os.path.isfile(LOOPBACK_PROFILE)
    text = open(LOOPBACK_PROFILE).read()
    assert '<useBuiltinTransports>false</useBuiltinTransports>' in text
    assert '<address>127.0.0.1</address>' in text and 'SHM' not in text


@pytest.mark.parametrize('scope', ['SUBNET', 'SYSTEM_DEFAULT'])
def test_an_open_network_keeps_its_scope_without_shared_memory(scope):
    env = {DISCOVERY_ENV: scope}
    assert transport_scope(env) == 'udp'
    assert env == {DISCOVERY_ENV: scope, TRANSPORTS_ENV: 'UDPv4'}


@pytest.mark.parametrize('choice', [
    {TRANSPORTS_ENV: 'SHM'},
    {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/lab/fastdds.xml'},
    {'FASTDDS_DEFAULT_PROFILES_FILE': '/etc/lab/fastdds.xml'},
    {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'},
    {DISCOVERY_ENV: 'OFF'},
])
def test_the_users_choice_is_left_alone(choice):
    env = {DISCOVERY_ENV: 'LOCALHOST', **choice}
    before = dict(env)
    assert transport_scope(env) is None
    assert env == before


def test_the_loopback_profile_announces_a_new_participant_for_two_seconds():
    """The graph's processes start together under load: 20 announcements 0.1 s apart (Fast
    DDS's default 5 let a peer miss them and find the node only 3 s later)."""
    import xml.etree.ElementTree as ET
    ns = {'d': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    ia = ET.parse(LOOPBACK_PROFILE).find('.//d:builtin/d:discovery_config/'
                                         'd:initialAnnouncements', ns)
    period = ia.find('d:period', ns)
    assert int(ia.find('d:count', ns).text) == 20
    assert int(period.find('d:sec', ns).text) + 1e-9 * int(period.find('d:nanosec', ns).text) \
        == 0.1


@pytest.mark.parametrize('before', [{}, {DISCOVERY_ENV: 'LOCALHOST', 'OTHER': '1'}])
def test_a_tools_participant_gets_the_graphs_scope_and_its_children_do_not(before):
    """pendubot up's monitor, the bag recorder and player: the scope holds
    while their participant is made, and the environment their children inherit is the
    one before."""
    env = dict(before)
    with participant_scope(env) as exposed:
        assert exposed is None
        assert env[DISCOVERY_ENV] == 'SYSTEM_DEFAULT' and env[PROFILE_ENVS[0]] == LOOPBACK_PROFILE
    assert env == before


def _udp_addresses(pid):
    """Local addresses of the UDP sockets process ``pid`` holds (from /proc)."""
    inodes = set()
    for fd in os.listdir(f'/proc/{pid}/fd'):
        try:
            link = os.readlink(f'/proc/{pid}/fd/{fd}')
        except OSError:
            continue
        if link.startswith('socket:['):
            inodes.add(link[8:-1])
    out = []
    for table in ('udp', 'udp6'):
        with open(f'/proc/{pid}/net/{table}') as fh:
            for line in fh.readlines()[1:]:
                f = line.split()
                if f[9] in inodes:
                    out.append(f[1])  # hex address:port
    return out


@pytest.mark.process
def test_a_node_uses_no_shared_memory_and_only_the_loopback(ros_env):
    from _graph_common import GraphProbe, executable_or_skip
    exe = executable_or_skip('pendubot_sim', 'sim')
    sim = subprocess.Popen([exe, '--ros-args', '-p', 'require_enable:=false',
                            '-p', 'thread_priority:=0'], env=ros_env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    probe = GraphProbe()  # this process: the rmw's LOCALHOST set-up, shared memory and UDP
    try:
        assert probe.spin(30.0, until=lambda: len(probe.js) >= 20), \
            'no joint_states from the sim'
        with open(f'/proc/{sim.pid}/maps') as fh:
            shm = sorted({ln.split()[-1] for ln in fh if '/dev/shm/fastrtps' in ln})
        assert shm == [], f'the sim maps Fast DDS shared memory: {shm}'
        addrs = _udp_addresses(sim.pid)
        assert addrs, 'the sim holds no UDP socket'
        # 0100007F = 127.0.0.1 (little-endian hex in /proc/net/udp)
        assert all(a.split(':')[0] == '0100007F' for a in addrs), addrs
    finally:
        probe.close()
        sim.terminate()
        try:
            sim.wait(20)
        except subprocess.TimeoutExpired:
            sim.kill()
