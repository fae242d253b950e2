"""Load for the recording benchmark and the bag tests: publish a numbered sequence.

``python -m pendubot_tools.bench.bag_publisher --rate 1000 --kinds js,str,cmd`` publishes
JointState (``header.frame_id`` = the sequence number), String (``msg N``) and
Float64MultiArray (``[N, 0.25]``) at ``--rate`` for ``--duration`` s, then prints
``{"sent": N}``; with ``--wait-subscribers`` it first waits for that many matches per topic.
"""

import argparse
import json
import signal
import sys
import time


def _init():
    import rclpy
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    return rclpy


def pub(args):
    rclpy = _init()
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String
    node = rclpy.create_node('bag_test_publisher', enable_rosout=False,
                             start_parameter_services=False)
    kinds = args.kinds.split(',')
    pubs = {}
    if 'js' in kinds:
        pubs['js'] = node.create_publisher(JointState, args.prefix + 'joint_states', 100)
    if 'str' in kinds:
        pubs['str'] = node.create_publisher(String, args.prefix + 'chatter', 100)
    if 'cmd' in kinds:
        pubs['cmd'] = node.create_publisher(Float64MultiArray, args.prefix + 'command', 100)
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    if args.wait_subscribers:
        deadline = time.monotonic() + args.wait_timeout
        while time.monotonic() < deadline and not stop:
            if all(p.get_subscription_count() >= args.wait_subscribers for p in pubs.values()):
                break
            time.sleep(0.02)
        print(json.dumps({'matched': {k: p.get_subscription_count() for k, p in pubs.items()}}),
              flush=True)
    period = 1.0 / args.rate
    t0 = time.monotonic()
    seq = 0
    js = JointState()
    js.name = ['shoulder', 'elbow']
    s = String()
    cmd = Float64MultiArray()
    while not stop:
        target = t0 + seq * period
        now = time.monotonic()
        if now - t0 >= args.duration:
            break
        if target > now:
            time.sleep(target - now)
        stamp_ns = time.time_ns()
        if 'js' in pubs:
            js.header.stamp.sec, js.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
            js.header.frame_id = str(seq)
            js.position = [seq * 0.001, -seq * 0.002]
            js.velocity = [1.0, float(seq)]
            js.effort = [0.5]
            pubs['js'].publish(js)
        if 'str' in pubs:
            s.data = f'msg {seq}'
            pubs['str'].publish(s)
        if 'cmd' in pubs:
            cmd.data = [float(seq), 0.25]
            pubs['cmd'].publish(cmd)
        seq += 1
    # reliable subscribers have the whole sequence before `sent` is reported (a loaded
    # recorder can be a second behind)
    from rclpy.duration import Duration
    for p in pubs.values():
        p.wait_for_all_acked(Duration(seconds=10.0))
    time.sleep(args.linger)
    print(json.dumps({'sent': seq}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(prog='bag_publisher')
    p.add_argument('--rate', type=float, default=200.0)
    p.add_argument('--duration', type=float, default=2.0)
    p.add_argument('--kinds', default='js,str')
    p.add_argument('--prefix', default='/')
    p.add_argument('--wait-subscribers', type=int, default=0)
    p.add_argument('--wait-timeout', type=float, default=20.0)
    p.add_argument('--linger', type=float, default=0.5)
    return pub(p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
