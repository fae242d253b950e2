"""``pendubot topic list|echo|hz``: what ``ros2 topic`` does for these jobs."""
import argparse
import sys
import time

from pendubot_tools.rosnode import (LIST_TIMEOUT, add_namespace_arg, cli_node, full_name,
                                    settled_names, under)
from pendubot_tools.rosutil import format_plain, import_type, to_plain


def _topic_type(node, topic, timeout):
    deadline = time.monotonic() + timeout
    import rclpy
    while time.monotonic() < deadline:
        for name, types in node.get_topic_names_and_types():
            if name == topic and types:
                return types[0]
        rclpy.spin_once(node, timeout_sec=0.05)
    raise LookupError(f'topic {topic} not found within {timeout:.1f} s')


def _qos_like_publishers(node, topic):
    """A subscription QoS that matches the topic's publishers (reliable only if all are)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
    infos = node.get_publishers_info_by_topic(topic)
    reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    transient = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
    return QoSProfile(depth=100,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='pendubot topic', description=__doc__)
    sub = parser.add_subparsers(dest='verb', required=True)
    p = sub.add_parser('list', help='topics in the graph')
    p.add_argument('-t', '--show-types', action='store_true')
    p = sub.add_parser('echo', help='print messages')
    p.add_argument('topic')
    p.add_argument('--once', action='store_true')
    p.add_argument('-n', '--count', type=int, default=0, help='stop after N messages')
    p.add_argument('--field', help='print only this (dotted) field')
    p = sub.add_parser('hz', help='average rate')
    p.add_argument('topic')
    p.add_argument('--window', type=float, default=2.0, help='seconds to measure')
    for verb, p in sub.choices.items():
        if verb == 'list':
            p.add_argument('--timeout', type=float, default=LIST_TIMEOUT,
                           help='at most this many seconds for discovery to settle')
        else:
            p.add_argument('--timeout', type=float, default=5.0,
                           help='seconds to wait for the topic')
        add_namespace_arg(p, short=False)   # -n is echo's --count, as in ros2 topic
    args = parser.parse_args(argv)

    import rclpy
    with cli_node('pendubot_topic') as node:
        if args.verb == 'list':
            for name, types in settled_names(node, node.get_topic_names_and_types,
                                             args.timeout):
                if not under(name, args.namespace):
                    continue
                print(f'{name} [{", ".join(types)}]' if args.show_types else name)
            return 0
        topic = full_name(args.topic, args.namespace)
        try:
            type_name = _topic_type(node, topic, args.timeout)
            msg_type = import_type(type_name)
        except LookupError as exc:
            print(f'pendubot topic: {exc}', file=sys.stderr)
            return 2
        stamps = []
        limit = 1 if getattr(args, 'once', False) else getattr(args, 'count', 0)

        def on_msg(msg):
            stamps.append(time.monotonic())
            if args.verb == 'echo':
                value = to_plain(msg)
                for part in (args.field.split('.') if args.field else []):
                    value = value[part]
                print(format_plain(value) if isinstance(value, dict) else format_plain(value))
                print('---', flush=True)

        node.create_subscription(msg_type, topic, on_msg, _qos_like_publishers(node, topic))
        try:
            if args.verb == 'echo':
                while rclpy.ok() and not (limit and len(stamps) >= limit):
                    rclpy.spin_once(node, timeout_sec=0.1)
            else:
                end = time.monotonic() + args.timeout + args.window
                while time.monotonic() < end and (not stamps or stamps[-1] - stamps[0] < args.window):
                    rclpy.spin_once(node, timeout_sec=0.05)
                if len(stamps) < 2:
                    print(f'pendubot topic: fewer than 2 messages on {topic}', file=sys.stderr)
                    return 1
                dt = [b - a for a, b in zip(stamps, stamps[1:])]
                rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
                print(f'average rate: {rate:.3f}\n\tmin: {min(dt):.4f}s max: {max(dt):.4f}s '
                      f'window: {len(stamps)}')
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == '__main__':
    sys.exit(main())
