"""``pendubot view``: the running graph, live in Foxglove, with no ROS on the viewing machine.

    pendubot view [--host 127.0.0.1] [--port 8765] [--namespace NS] [--tf-rate 30]

A thin rclpy node in front of a Foxglove WebSocket server (foxglove-sdk; the protocol
foxglove_bridge speaks; WebSocket subprotocol ``foxglove.sdk.v1``). It forwards the rig's topics
as they are on the wire (CDR, with rosbag2's ros2msg schema text, as foxglove_bridge does,
so Foxglove decodes them as on a ROS graph): ``joint_states``, ``controller/state``,
``supervisor/status`` and ``robot_description`` (the URDF, std_msgs/String, which
Foxglove's 3D panel takes as a robot model). From ``joint_states`` and that URDF it adds ``tf``
(foxglove.FrameTransforms, base_link -> link1 -> link2 -> tip, what robot_state_publisher
would put on /tf), at most ``--tf-rate`` a second. Nothing is sent back to the graph: the
server advertises no client publishing, services or parameters.

Names are ROS names under ``--namespace`` (``/NS/joint_states``, ``/NS/tf``); the frames
are the URDF's link names. The server listens on loopback unless ``--host`` says otherwise
(docs/view.md: an SSH tunnel for a remote viewer).
"""
from __future__ import annotations

import argparse
import ipaddress
import sys
from typing import List, Optional

import foxglove
from foxglove.channels import FrameTransformsChannel
from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3
from foxglove.websocket import ServerListener
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from pendubot_bag.recorder import header_stamp_ns
from pendubot_bag.schema import message_class, schema_text
from pendubot_common import qos, run_node
from pendubot_common.decimate import StampDecimator
from pendubot_model.urdf import joint_transforms, parse_joints

DEFAULT_PORT = 8765
RESEND_PERIOD = 0.2  # s, how soon a client that subscribes to robot_description gets it
TF_RATE = 30.0   # Hz: the 3D panel's frame rate is enough; every sample would cost CPU for nothing

# (topic relative to the namespace, ROS type, transient-local): what the view forwards
TOPICS = (
    ('joint_states', 'sensor_msgs/msg/JointState', False),
    ('controller/state', 'pendubot_msgs/msg/ControllerState', False),
    ('supervisor/status', 'pendubot_msgs/msg/SupervisorStatus', False),
    ('robot_description', 'std_msgs/msg/String', True),
)


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (localhost, 127.0.0.0/8, ::1)."""
    if host == 'localhost':
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def exposure_warning(host: str, port: int) -> Optional[str]:
    """The warning for a server that listens beyond this machine, or None on loopback."""
    if is_loopback(host):
        return None
    return (f'WARNING: the view listens on {host}:{port}, beyond this machine: anyone who '
            'can reach that port watches the rig (no authentication, no encryption). On a '
            'shared network keep the default 127.0.0.1 and use an SSH tunnel '
            f'(ssh -L {port}:localhost:{port} HOST; docs/view.md)')


class _Listener(ServerListener):
    """The server's listener: the SDK calls every callback of the protocol (on_unsubscribe
    at each unsubscribe and disconnect, ...), so it is a ServerListener, whose callbacks do
    nothing unless overridden; a client's subscription to robot_description asks the view
    to send it again."""

    def __init__(self, subscribed):
        self._subscribed = subscribed

    def on_subscribe(self, client, channel):
        self._subscribed(channel)


class View(Node):
    """The node: a raw subscription to each of TOPICS, forwarded to a Foxglove channel of the
    same name, and the frame transforms from joint_states (decimated to ``tf_rate``)."""

    def __init__(self, host: str = '127.0.0.1', port: int = DEFAULT_PORT,
                 namespace: str = '', tf_rate: float = TF_RATE):
        super().__init__('view', namespace=namespace, start_parameter_services=False)
        self._tf_due = StampDecimator(1.0 / tf_rate if tf_rate > 0 else 0.0).due
        self._joints = None
        self._description = None     # the newest robot_description (CDR), for late clients
        self._resend = False
        try:
            self.server = foxglove.start_server(name='pendubot', host=host, port=port,
                                                server_listener=_Listener(self._on_client_subscribe))
        except RuntimeError as exc:  # FoxgloveError: e.g. the port is taken
            raise ValueError(f'no Foxglove server on {host}:{port}: {exc}') from None
        warning = exposure_warning(host, self.server.port)
        if warning:
            self.get_logger().warn(warning)
        self.channels = {}
        for rel, type_name, latched in TOPICS:
            sub = self.create_subscription(
                message_class(type_name), rel, getattr(self, '_on_' + rel.replace('/', '_')),
                qos.DESCRIPTION if latched else qos.SENSOR, raw=True)
            self.channels[rel] = foxglove.Channel(
                sub.topic_name, message_encoding='cdr',
                schema=foxglove.Schema(name=type_name, encoding='ros2msg',
                                       data=schema_text(type_name).encode()))
        self.tf = FrameTransformsChannel(self.resolve_topic_name('tf'))
        # robot_description is latched in ROS: a client that subscribes later gets it again
        # (from this node's thread: the listener runs on the server's)
        self.create_timer(RESEND_PERIOD, self._resend_description)
        self.get_logger().info(
            f'Foxglove WebSocket server on ws://{host}:{self.server.port}: '
            f'{", ".join(c.topic() for c in self.channels.values())}, {self.tf.topic()}')

    def _on_controller_state(self, data: bytes):
        self.channels['controller/state'].log(data)

    def _on_supervisor_status(self, data: bytes):
        self.channels['supervisor/status'].log(data)

    def _on_client_subscribe(self, channel):
        """A client subscribed to a channel (on the server's thread)."""
        if channel.id == self.channels['robot_description'].id():
            self._resend = True

    def _resend_description(self):
        if self._resend and self._description is not None:
            self._resend = False
            self.channels['robot_description'].log(self._description)

    def _on_robot_description(self, data: bytes):
        self._description = data
        self.channels['robot_description'].log(data)
        try:
            self._joints = parse_joints(deserialize_message(data, String).data)
        except ValueError as exc:
            self.get_logger().warn(f'robot_description: {exc}; no frame transforms')

    def _on_joint_states(self, data: bytes):
        stamp = header_stamp_ns(data)
        self.channels['joint_states'].log(data, log_time=stamp)
        if self._joints is None or stamp is None or not self.tf.has_sinks() \
                or not self._tf_due(stamp * 1e-9):
            return
        m = deserialize_message(data, JointState)
        self.tf.log(frame_transforms(self._joints, m.name, m.position, stamp), log_time=stamp)

    def on_exit(self):
        self.server.stop()


def frame_transforms(joints, names, positions, stamp_ns: int):
    """foxglove.FrameTransforms of the URDF ``joints`` at a joint_states sample."""
    ts = Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
    return FrameTransforms(transforms=[
        FrameTransform(timestamp=ts, parent_frame_id=t.parent, child_frame_id=t.child,
                       translation=Vector3(x=t.translation[0], y=t.translation[1],
                                           z=t.translation[2]),
                       rotation=Quaternion(x=t.rotation[0], y=t.rotation[1], z=t.rotation[2],
                                           w=t.rotation[3]))
        for t in joint_transforms(joints, dict(zip(names, positions)))])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='pendubot view', description=__doc__.splitlines()[0])
    p.add_argument('--host', default='127.0.0.1',
                   help='address to listen on (default 127.0.0.1: this machine only; '
                        'another address is warned about, docs/view.md)')
    p.add_argument('--port', type=int, default=DEFAULT_PORT, help='TCP port (0: any free one)')
    p.add_argument('--namespace', default='', metavar='NS',
                   help="the rig's ROS namespace (topics /NS/joint_states, ...)")
    p.add_argument('--tf-rate', type=float, default=TF_RATE,
                   help='Hz, most frame transforms a second (0: every joint sample)')
    return p


def main(argv: Optional[List[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ros_args = []
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        argv, ros_args = argv[:i], argv[i:]
    parser = build_parser()
    args = parser.parse_args(argv)
    if not 0 <= args.port <= 65535:
        parser.error(f'--port {args.port}: a TCP port is 0..65535')
    if not args.tf_rate >= 0:
        parser.error(f'--tf-rate {args.tf_rate:g}: Hz >= 0')
    return run_node(lambda: View(args.host, args.port, args.namespace, args.tf_rate),
                    args=['view'] + ros_args, name='view')


if __name__ == '__main__':
    sys.exit(main())
