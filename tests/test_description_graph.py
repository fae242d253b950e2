"""robot_description on the running graph (real node processes): a subscriber with
transient-local QoS that joins after the plant node has started still receives the URDF of
that node's plant, once, and it parses; `publish_robot_description: false` publishes none
(docs/description.md)."""
import io

import pytest
import yourdfpy

from _graph_common import Graph, GraphProbe, config_files, start

from pendubot_model import load_plant
from pendubot_model.urdf import urdf

PLANT = 'quanser_mck'


@pytest.fixture
def rig(ros_env, tmp_path):
    """(the graph of node processes, the test-side probe node) in the test's own domain."""
    graph, probe = Graph(env=ros_env, log_dir=tmp_path / 'logs'), GraphProbe()
    yield graph, probe
    probe.close()
    graph.stop()


def late_descriptions(probe, seconds):
    """Subscribe now, transient-local as robot_state_publisher's users do; what arrives."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    got = []
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.node.create_subscription(String, 'robot_description', lambda m: got.append(m.data), qos)
    probe.spin(seconds, until=lambda: got)
    probe.spin(0.5)
    return got


def assert_the_plants_urdf(got):
    assert got == [urdf(load_plant(PLANT))], 'expected this plant\'s URDF, once'
    robot = yourdfpy.URDF.load(io.StringIO(got[0]), build_scene_graph=True, load_meshes=False)
    assert robot.validate() and robot.actuated_joint_names == ['shoulder', 'elbow']


@pytest.mark.parametrize('publish', [True, False])
def test_sim_latched_description(rig, publish):
    graph, tnode = rig
    start(graph, 'sim', {'plant': PLANT, 'publish_robot_description': publish})
    # joint_states flowing: the sim's start-up, and its one publication, are over
    assert tnode.spin(30.0, until=lambda: len(tnode.js) >= 20 or graph.dead()), 'no joint_states'
    assert not graph.dead()
    got = late_descriptions(tnode, 20.0 if publish else 3.0)
    if publish:
        assert_the_plants_urdf(got)
    else:
        assert got == []


def test_driver_publishes_its_plants_description_before_configure(rig):
    """The driver knows its plant from the start: no device needed for the description."""
    graph, tnode = rig
    graph.start_node('driver', 'pendubot_driver', 'driver', params_file=config_files('driver'),
                     params={'plant': PLANT, 'port': '/dev/null/no-device'})
    assert tnode.spin(30.0, until=lambda: tnode.node.count_publishers('robot_description') > 0
                      or graph.dead()), 'no robot_description publisher'
    assert not graph.dead()
    tnode.spin(1.0)
    assert_the_plants_urdf(late_descriptions(tnode, 20.0))
