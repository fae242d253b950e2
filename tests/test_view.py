"""The live view (pendubot_bringup.view, `pendubot view`): the frames it computes from a URDF
are the model's kinematics, and, in a graph test, a client speaking the Foxglove WebSocket
protocol (``websockets``; foxglove-sdk 0.30 names it ``foxglove.sdk.v1``, the framing of
ws-protocol's foxglove.websocket.v1, which it refuses) connects to it, sees the
advertised channels and receives the graph's messages with the content that was published."""
import json
import math
import struct
import time

import numpy as np
import pytest

from _graph_common import Graph, GraphProbe, start

from pendubot_bringup.paths import find_executable
from pendubot_tools.bench.view_client import SUBPROTOCOL, port_in
from pendubot_model import list_plants, load_plant
from pendubot_model.kinematics import link_ends
from pendubot_model.urdf import joint_transforms, parse_joints, urdf

LINKS = {'link1': 'base_link', 'link2': 'link1', 'tip': 'link2'}  # child: parent


def _qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def _rotate(q, v):
    return _qmul(_qmul(q, [*v, 0.0]), [-q[0], -q[1], -q[2], q[3]])[:3]


def positions_in_base(transforms):
    """{frame: position in base_link} from {child: (parent, translation, rotation)}."""
    out = {'base_link': (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))}

    def pose(frame):
        if frame not in out:
            parent, t, r = transforms[frame]
            pt, pr = pose(parent)
            out[frame] = (pt + _rotate(pr, t), _qmul(pr, r))
        return out[frame]
    return {f: pose(f)[0] for f in transforms}


@pytest.mark.parametrize('name', list_plants())
def test_frames_are_the_models_kinematics(name):
    """The elbow (link2's origin) and the tip from the URDF's transforms, chained, are
    kinematics.link_ends in base_link's y-z plane, over random angles."""
    p = load_plant(name)
    joints = parse_joints(urdf(p))
    rng = np.random.default_rng(3)
    for q in rng.uniform(-2 * math.pi, 2 * math.pi, (30, 2)):
        tfs = joint_transforms(joints, {'shoulder': q[0], 'elbow': q[1]})
        assert {t.child: t.parent for t in tfs} == LINKS
        for t in tfs:
            assert np.linalg.norm(t.rotation) == pytest.approx(1.0)
        pos = positions_in_base({t.child: (t.parent, np.array(t.translation), np.array(t.rotation))
                                 for t in tfs})
        for frame, (x, y) in zip(('link2', 'tip'), link_ends(p, q)):
            np.testing.assert_allclose(pos[frame], [0.0, x, y], atol=1e-12)


def test_a_joint_without_a_position_has_no_transform():
    joints = parse_joints(urdf(load_plant('block1996_energy')))
    assert {t.child for t in joint_transforms(joints, {'shoulder': 0.1})} == {'link1', 'tip'}


@pytest.mark.parametrize('text', ['', '<robot', '<model/>',
                                  '<robot><joint name="j"><parent link="a"/></joint></robot>',
                                  '<robot><joint name="j"><parent link="a"/><child link="b"/>'
                                  '<origin xyz="1 2"/></joint></robot>'])
def test_not_a_urdf_is_refused(text):
    with pytest.raises(ValueError):
        parse_joints(text)


def test_the_default_host_is_loopback_and_another_is_warned_about():
    from pendubot_bringup.view import build_parser, exposure_warning
    args = build_parser().parse_args([])
    assert args.host == '127.0.0.1' and exposure_warning(args.host, args.port) is None
    for host in ('localhost', '127.0.0.2', '::1'):
        assert exposure_warning(host, 8765) is None
    for host in ('0.0.0.0', '192.168.1.20', '::', 'rig.lab.example'):
        assert 'WARNING' in exposure_warning(host, 8765)


# -- protobuf wire format (enough for foxglove.FrameTransforms) ----------------------------
def _varint(buf, i):
    v = shift = 0
    while True:
        b = buf[i]
        i += 1
        v |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return v, i


def pb_fields(buf):
    """{field number: [values]}: varints as ints, 64-bit as doubles, length-delimited as bytes."""
    out, i = {}, 0
    while i < len(buf):
        key, i = _varint(buf, i)
        num, wire = key >> 3, key & 7
        if wire == 0:
            v, i = _varint(buf, i)
        elif wire == 1:
            v, i = struct.unpack_from('<d', buf, i)[0], i + 8
        elif wire == 2:
            n, i = _varint(buf, i)
            v, i = bytes(buf[i:i + n]), i + n
        else:
            raise ValueError(f'wire type {wire}')
        out.setdefault(num, []).append(v)
    return out


def decode_frame_transforms(buf):
    """foxglove.FrameTransforms (foxglove's FrameTransforms.proto / FrameTransform.proto:
    transforms = 1; timestamp = 1, parent_frame_id = 2, child_frame_id = 3, translation = 4,
    rotation = 5; Vector3 x, y, z = 1..3; Quaternion x, y, z, w = 1..4; Timestamp seconds,
    nanos = 1, 2) -> [(stamp_ns, parent, child, translation, rotation)]."""
    out = []
    for raw in pb_fields(buf).get(1, []):
        f = pb_fields(raw)
        ts = pb_fields(f.get(1, [b''])[0])
        vec = pb_fields(f.get(4, [b''])[0])
        quat = pb_fields(f.get(5, [b''])[0])
        out.append((ts.get(1, [0])[0] * 1_000_000_000 + ts.get(2, [0])[0],
                    f.get(2, [b''])[0].decode(), f.get(3, [b''])[0].decode(),
                    np.array([vec.get(k, [0.0])[0] for k in (1, 2, 3)]),
                    np.array([quat.get(k, [0.0])[0] for k in (1, 2, 3, 4)])))
    return out


def test_the_decoder_reads_what_the_sdk_encodes():
    """The field numbers above, checked against the SDK's own encoder."""
    from pendubot_bringup.view import frame_transforms
    joints = parse_joints(urdf(load_plant('block1996_energy')))
    msg = frame_transforms(joints, ['shoulder', 'elbow'], [0.4, -1.2], 5_000_000_123)
    got = decode_frame_transforms(msg.encode())
    want = joint_transforms(joints, {'shoulder': 0.4, 'elbow': -1.2})
    assert [(s, p, c) for s, p, c, _, _ in got] == [(5_000_000_123, t.parent, t.child) for t in want]
    for (*_, tr, rot), t in zip(got, want):
        np.testing.assert_allclose(tr, t.translation, atol=1e-15)
        np.testing.assert_allclose(rot, t.rotation, atol=1e-15)


# -- the graph test ----------------------------------------------------------------------
def _port_of(child, timeout=30.0):
    """The port from the view's start-up line (what `bench cpu --view` reads too)."""
    end = time.time() + timeout
    while time.time() < end and child.poll() is None:
        port = port_in(child.log_text())
        if port:
            return port
        time.sleep(0.1)
    raise AssertionError(f'the view did not start:\n{child.log_text()[-3000:]}')


def test_a_foxglove_client_sees_the_arm(ros_env, tmp_path, request):
    from websockets.sync.client import connect
    from rclpy.serialization import deserialize_message
    from pendubot_msgs.msg import ControllerState
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    graph = Graph(env=ros_env, log_dir=tmp_path / 'logs')
    request.addfinalizer(graph.stop)
    probe = GraphProbe()
    request.addfinalizer(probe.close)
    plant = 'block1996_energy'
    p = load_plant(plant)
    start(graph, 'sim', {'plant': plant, 'initial_state': [1.0, -0.5, 0.0, 0.0]})  # it swings
    view = graph.start('view', [str(find_executable('pendubot_bringup', 'view')), '--port', '0'])
    port = _port_of(view)
    probe.fake, probe.fake_state = 0.0, True  # controller/state from the probe (no enable: no torque)

    with connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL], max_size=None,
                 max_queue=None, open_timeout=20) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channels, info = {}, None
        want = {'/joint_states', '/controller/state', '/supervisor/status',
                '/robot_description', '/tf'}
        end = time.time() + 20
        while time.time() < end and (info is None or not want <= set(channels)):
            msg = json.loads(ws.recv(timeout=20))
            if msg['op'] == 'serverInfo':
                info = msg
            elif msg['op'] == 'advertise':
                channels.update({c['topic']: c for c in msg['channels']})
        assert info is not None and want <= set(channels), (info, list(channels))
        schemas = {t: (c['encoding'], c['schemaName'], c.get('schemaEncoding')) for t, c in channels.items()}
        assert schemas['/joint_states'] == ('cdr', 'sensor_msgs/msg/JointState', 'ros2msg')
        assert schemas['/controller/state'] == ('cdr', 'pendubot_msgs/msg/ControllerState', 'ros2msg')
        assert schemas['/supervisor/status'] == ('cdr', 'pendubot_msgs/msg/SupervisorStatus', 'ros2msg')
        assert schemas['/robot_description'] == ('cdr', 'std_msgs/msg/String', 'ros2msg')
        assert schemas['/tf'] == ('protobuf', 'foxglove.FrameTransforms', 'protobuf')
        assert channels['/joint_states']['schema'].startswith('# This is a message that holds data')
        assert 'MSG: std_msgs/Header' in channels['/joint_states']['schema']

        topics = ('/joint_states', '/tf', '/robot_description', '/controller/state')
        got = {t: [] for t in topics}

        def subscribe(*ids):
            ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                {'id': i, 'channelId': channels[topics[i]]['id']} for i in ids]}))

        def receive(until, timeout=60.0):
            end = time.time() + timeout
            while time.time() < end and not until():
                probe.spin(0.005)
                while True:  # everything that has arrived
                    try:
                        frame = ws.recv(timeout=0)
                    except TimeoutError:
                        break
                    if isinstance(frame, bytes):
                        assert frame[0] == 0x01  # message data
                        sub, log_time = struct.unpack_from('<IQ', frame, 1)
                        got[topics[sub]].append((log_time, frame[13:]))

        def enough():
            return (len(got['/joint_states']) >= 200 and len(probe.js) >= 100 and len(got['/tf']) >= 10
                    and got['/robot_description'] and len(got['/controller/state']) >= 5)

        # transforms first: they need the URDF, so the view has it before this client asks
        # for robot_description, which it must then send again (it is latched in ROS)
        subscribe(1)
        receive(lambda: got['/tf'])
        assert got['/tf'], 'no frame transforms'
        subscribe(0, 2, 3)
        receive(enough)
        assert enough(), {t: len(v) for t, v in got.items()}

    # joint_states: what the sim published (the probe's copy, by stamp to 0.1 ms: the probe
    # keeps stamps as float seconds), stamped as logged
    published = {round(s * 1e4): pos for s, _, pos, _, _ in probe.js}
    js = {}
    for log_time, data in got['/joint_states']:
        m = deserialize_message(data, JointState)
        stamp = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        assert log_time == stamp and list(m.name) == ['shoulder', 'elbow']
        js[stamp] = list(m.position)
    common = [s for s in js if round(s * 1e-5) in published]
    assert len(common) >= 50, (len(js), len(published))
    assert all(js[s] == published[round(s * 1e-5)] for s in common)
    assert len({tuple(v) for v in js.values()}) > 10  # the arm moves

    # tf: the URDF's frames at a joint_states sample, the model's kinematics, decimated
    stamps = []
    for log_time, data in got['/tf']:
        tfs = decode_frame_transforms(data)
        assert {c: par for _, par, c, _, _ in tfs} == LINKS
        stamp = tfs[0][0]
        assert log_time == stamp and all(s == stamp for s, *_ in tfs)
        stamps.append(stamp)
        if stamp in js:
            pos = positions_in_base({c: (par, t, r) for _, par, c, t, r in tfs})
            for frame, (x, y) in zip(('link2', 'tip'), link_ends(p, js[stamp])):
                np.testing.assert_allclose(pos[frame], [0.0, x, y], atol=1e-9)
    assert sum(s in js for s in stamps) >= 5
    assert min(b - a for a, b in zip(stamps, stamps[1:])) >= 1e9 / 30.0 - 1e3  # --tf-rate 30

    # the URDF, as the sim publishes it; the probe's controller/state
    assert deserialize_message(got['/robot_description'][0][1], String).data == urdf(p)
    cs = deserialize_message(got['/controller/state'][-1][1], ControllerState)
    assert cs.mode == 'swingup' and list(cs.x_setpoint) == [math.pi, 0.0, 0.0, 0.0]


def test_a_client_that_unsubscribes_and_disconnects_costs_no_error(ros_env, tmp_path, request):
    """A client that subscribes, unsubscribes and disconnects (what Foxglove does when a
    panel closes or the window goes): the view handles each with no error in its log, and
    serves the next client."""
    from websockets.sync.client import connect

    graph = Graph(env=ros_env, log_dir=tmp_path / 'logs')
    request.addfinalizer(graph.stop)
    view = graph.start('view', [str(find_executable('pendubot_bringup', 'view')), '--port', '0'])
    port = _port_of(view)

    def session(unsubscribe):
        with connect(f'ws://127.0.0.1:{port}', subprotocols=[SUBPROTOCOL], max_size=None,
                     max_queue=None, open_timeout=20) as ws:
            channels = {}
            end = time.time() + 20
            while time.time() < end and '/joint_states' not in channels:
                msg = json.loads(ws.recv(timeout=20))
                if msg['op'] == 'advertise':
                    channels.update({c['topic']: c['id'] for c in msg['channels']})
            assert '/joint_states' in channels, channels
            ws.send(json.dumps({'op': 'subscribe', 'subscriptions': [
                {'id': 7, 'channelId': channels['/joint_states']},
                {'id': 8, 'channelId': channels['/robot_description']}]}))
            time.sleep(0.5)
            if unsubscribe:
                ws.send(json.dumps({'op': 'unsubscribe', 'subscriptionIds': [7]}))
                time.sleep(0.5)
        time.sleep(1.0)   # the server sees the close and drops the client's subscriptions

    session(unsubscribe=True)
    session(unsubscribe=False)
    assert view.poll() is None, view.log_text()[-3000:]
    graph.stop()
    log = view.log_text()
    assert 'Callback failed' not in log and 'Error' not in log, log[-3000:]


def test_a_namespaced_rig_is_served_under_its_names(ros_env):
    """``--namespace rig2``: the view reads /rig2/... and serves the channels by those names."""
    import rclpy
    from pendubot_bringup.view import View

    rclpy.init()
    try:
        view = View(port=0, namespace='rig2')
        try:
            assert sorted(c.topic() for c in view.channels.values()) == [
                '/rig2/controller/state', '/rig2/joint_states', '/rig2/robot_description',
                '/rig2/supervisor/status']
            assert view.tf.topic() == '/rig2/tf'
            assert view.server.port > 0
        finally:
            view.on_exit()
            view.destroy_node()
    finally:
        rclpy.try_shutdown()


@pytest.mark.parametrize('argv', [['--port', '70000'], ['--port', '-1'], ['--tf-rate', '-5'],
                                  ['--tf-rate', 'nan']])
def test_bad_options_are_refused(argv, capsys):
    from pendubot_bringup.view import main
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and argv[0] in capsys.readouterr().err
