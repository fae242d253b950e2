"""Names of a rig in a namespace, as the graph tools take them (pure: no graph)."""
import numpy as np
import pytest

from pendubot_tools.rosnode import full_name, under
from pendubot_tools.rundata import read_run, rig_topics


def test_the_tools_resolve_relative_names_under_the_namespace():
    assert full_name('controller', 'rig1') == '/rig1/controller'
    assert full_name('supervisor/arm', '/rig1/') == '/rig1/supervisor/arm'
    assert full_name('/rig2/controller', 'rig1') == '/rig2/controller'
    assert full_name('controller') == '/controller'
    assert under('/rig1/joint_states', 'rig1') and not under('/rig10/joint_states', 'rig1')
    assert not under('/diagnostics', 'rig1') and under('/diagnostics', '')
    with pytest.raises(ValueError, match='namespace'):
        full_name('controller', 'rig-1')


def _two_rig_bag(path):
    """A bag as one recorder of the whole domain writes it: two rigs' joint_states."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from pendubot_bag.writer import BagWriter

    with BagWriter(str(path)) as w:
        for ns in ('/rigA', '/rigB'):
            w.add_topic(f'{ns}/joint_states', 'sensor_msgs/msg/JointState')
        for k in range(10):
            for ns, q1 in (('/rigA', 0.1), ('/rigB', 0.2)):
                m = JointState(name=['shoulder', 'elbow'], position=[q1, 0.0], effort=[0.0, 0.0])
                m.header.stamp.sec, m.header.stamp.nanosec = 1000, k * 5_000_000
                w.write(f'{ns}/joint_states', serialize_message(m), 1000 * 10**9 + k * 5_000_000)


def test_a_bag_of_several_rigs_needs_the_namespace(tmp_path):
    bag = tmp_path / 'lab'
    _two_rig_bag(bag)
    with pytest.raises(ValueError, match='several rigs.*/rigA, /rigB'):
        rig_topics(bag)
    joint, state = rig_topics(bag, 'rigB')
    assert (joint, state) == ('/rigB/joint_states', '/rigB/controller/state')
    run = read_run(bag, joint, state)
    assert len(run['t']) == 10 and np.all(run['q'][:, 0] == 0.2)


def test_plot_takes_the_namespace(tmp_path):
    from pendubot_tools import plot
    bag = tmp_path / 'lab'
    _two_rig_bag(bag)
    assert plot.main([str(bag), '-o', str(tmp_path / 'x.png')]) == 2
    assert plot.main([str(bag), '-n', 'rigA', '-o', str(tmp_path / 'a.png')]) == 0
    assert (tmp_path / 'a.png').is_file()


def test_a_namespaced_recorder_takes_only_its_rigs_topics(tmp_path):
    from pendubot_bag.recorder import BagRecorder
    from pendubot_bringup.graph_spec import record_args, rig_graph

    # what `pendubot up --namespace rig1 --record` starts the recorder with
    spec = rig_graph('block1996_energy', namespace='rig1', record=str(tmp_path / 'b'))
    assert spec['bag_recorder'].args == record_args(str(tmp_path / 'b'), '/rig1')
    rec = BagRecorder(str(tmp_path / 'all'), all_topics=True, namespace='/rig1')
    assert rec.wants('/rig1/joint_states') and rec.wants('/rig1/supervisor/status')
    assert not rec.wants('/rig10/joint_states') and not rec.wants('/rig2/joint_states')
    assert not rec.wants('/diagnostics') and not rec.wants('/rosout')
    rec = BagRecorder(str(tmp_path / 'named'), topics=['joint_states', '/diagnostics'],
                      namespace='rig1', exclude=['controller/state'])
    assert rec.wanted == ['/rig1/joint_states', '/diagnostics']
    assert rec.wants('/diagnostics') and not rec.wants('/joint_states')
    rec = BagRecorder(str(tmp_path / 'plain'), all_topics=True)
    assert rec.wants('/joint_states') and rec.wants('/rig1/joint_states')
