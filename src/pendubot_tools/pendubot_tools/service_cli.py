"""``pendubot service list|call``: what ``ros2 service`` does for these jobs.

    pendubot service call /supervisor/arm std_srvs/srv/SetBool "{data: true}"
    pendubot service call /controller/set_setpoint pendubot_msgs/srv/SetSetpoint "{q1: 3.0, branch: up}"
    pendubot service call -n rig2 supervisor/arm "{data: true}"     # = /rig2/supervisor/arm

The type may be left out when the service is in the graph.
"""
import argparse
import sys
import time

import yaml

from pendubot_tools.rosnode import (LIST_TIMEOUT, add_namespace_arg, cli_node, full_name,
                                    settled_names, under)
from pendubot_tools.rosutil import fill, format_plain, import_type, to_plain


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='pendubot service', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='verb', required=True)
    p = sub.add_parser('list', help='services in the graph')
    p.add_argument('-t', '--show-types', action='store_true')
    p = sub.add_parser('call', help='call a service once and print the response')
    p.add_argument('service')
    p.add_argument('type', nargs='?', help='pkg/srv/Type (looked up in the graph if left out)')
    p.add_argument('request', nargs='?', default='{}', help='request fields as YAML')
    parser.add_argument('--timeout', type=float, default=None,
                        help='seconds to wait for the service (call: default 5) or, at most, '
                             f'for discovery to settle (list: default {LIST_TIMEOUT:g})')
    for p in sub.choices.values():
        add_namespace_arg(p)
    args = parser.parse_args(argv)

    import rclpy
    with cli_node('pendubot_service') as node:
        if args.verb == 'list':
            for name, types in settled_names(node, node.get_service_names_and_types,
                                             LIST_TIMEOUT if args.timeout is None else args.timeout):
                if not under(name, args.namespace):
                    continue
                print(f'{name} [{", ".join(types)}]' if args.show_types else name)
            return 0
        name = full_name(args.service, args.namespace)
        if args.timeout is None:
            args.timeout = 5.0
        type_name, request_text = args.type, args.request
        if type_name and '/' not in type_name:  # only a request was given
            type_name, request_text = None, type_name
        if type_name is None:
            deadline = time.monotonic() + args.timeout
            while type_name is None and time.monotonic() < deadline:
                type_name = dict(node.get_service_names_and_types()).get(name, [None])[0]
                rclpy.spin_once(node, timeout_sec=0.05)
            if type_name is None:
                print(f'pendubot service: {name} not found', file=sys.stderr)
                return 2
        try:
            srv_type = import_type(type_name)
            request = fill(srv_type.Request(), yaml.safe_load(request_text) or {})
        except (LookupError, ValueError) as exc:
            print(f'pendubot service: {exc}', file=sys.stderr)
            return 2
        client = node.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=args.timeout):
            print(f'pendubot service: {name} not available', file=sys.stderr)
            return 2
        future = client.call_async(request)
        rclpy.spin_until_future_complete(node, future, timeout_sec=args.timeout)
        if not future.done():
            print(f'pendubot service: no response from {name}', file=sys.stderr)
            return 1
        print(format_plain(to_plain(future.result())))
    return 0


if __name__ == '__main__':
    sys.exit(main())
