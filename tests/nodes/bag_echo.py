"""Test helper process: print what arrives on one topic, as JSON lines.

``python tests/nodes/bag_echo.py --topic /chatter --type std_msgs/msg/String`` prints
``{"ready": true}`` once subscribed, one ``{"topic", "value", "t"}`` line per message, and
``{"received": N}`` at the end (``--count`` messages, ``--timeout`` s, or SIGINT).
"""

import argparse
import json
import signal
import sys
import time


def echo(args):
    import rclpy
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from pendubot_bag.schema import message_class
    cls = message_class(args.type)
    node = rclpy.create_node('bag_test_echo', enable_rosout=False,
                             start_parameter_services=False)
    got = []
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    reliability = (ReliabilityPolicy.BEST_EFFORT if args.best_effort
                   else ReliabilityPolicy.RELIABLE)

    def cb(msg):
        if args.type.endswith('/Clock'):
            value = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        elif hasattr(msg, 'data'):
            value = msg.data
        else:
            value = str(msg)
        got.append(value)
        print(json.dumps({'topic': args.topic, 'value': value, 't': time.time()}), flush=True)

    node.create_subscription(cls, args.topic, cb, QoSProfile(depth=1000,
                                                             reliability=reliability))
    print(json.dumps({'ready': True}), flush=True)
    deadline = time.monotonic() + args.timeout
    while not stop and time.monotonic() < deadline and (args.count <= 0 or len(got) < args.count):
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({'received': len(got)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(prog='bag_echo')
    p.add_argument('--topic', required=True)
    p.add_argument('--type', required=True)
    p.add_argument('--count', type=int, default=0)
    p.add_argument('--timeout', type=float, default=30.0)
    p.add_argument('--best-effort', action='store_true')
    return echo(p.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
