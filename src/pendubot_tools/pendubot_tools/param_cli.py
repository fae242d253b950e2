"""``pendubot param list|get|set|dump NODE ...``: what ``ros2 param`` does, over the same services.

``set`` sends one SetParameters request to the node's ``<node>/set_parameters`` service and
prints the node's answer: on refusal, the reason its on-set callback gave, and exit code 1.
Values are parsed as YAML (``150``, ``2.5``, ``true``, ``[1.0, 0, 1, 0]``, ``top``); where the
node already holds a double (array), integers are sent as doubles, as a user means them.
"""
import argparse
import sys

import yaml
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.msg import Parameter as ParameterMsg
from rclpy.parameter import parameter_value_to_python

from pendubot_tools.rosnode import add_namespace_arg, cli_node, full_name

TYPE_NAMES = {
    ParameterType.PARAMETER_NOT_SET: 'not set', ParameterType.PARAMETER_BOOL: 'bool',
    ParameterType.PARAMETER_INTEGER: 'integer', ParameterType.PARAMETER_DOUBLE: 'double',
    ParameterType.PARAMETER_STRING: 'string', ParameterType.PARAMETER_BYTE_ARRAY: 'byte array',
    ParameterType.PARAMETER_BOOL_ARRAY: 'bool array',
    ParameterType.PARAMETER_INTEGER_ARRAY: 'integer array',
    ParameterType.PARAMETER_DOUBLE_ARRAY: 'double array',
    ParameterType.PARAMETER_STRING_ARRAY: 'string array',
}


def to_parameter_value(text: str, current_type: int) -> ParameterValue:
    """A ParameterValue from YAML text, coerced toward the type the node already has."""
    value = yaml.safe_load(text) if text.strip() else ''
    pv = ParameterValue()
    if isinstance(value, bool):
        pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, int) and current_type == ParameterType.PARAMETER_DOUBLE:
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, float(value)
    elif isinstance(value, int):
        pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, value
    elif isinstance(value, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, list):
        if all(isinstance(v, bool) for v in value) and value:
            pv.type, pv.bool_array_value = ParameterType.PARAMETER_BOOL_ARRAY, value
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in value) and value \
                and current_type != ParameterType.PARAMETER_DOUBLE_ARRAY:
            pv.type, pv.integer_array_value = ParameterType.PARAMETER_INTEGER_ARRAY, value
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            pv.type = ParameterType.PARAMETER_DOUBLE_ARRAY
            pv.double_array_value = [float(v) for v in value]
        elif all(isinstance(v, str) for v in value):
            pv.type, pv.string_array_value = ParameterType.PARAMETER_STRING_ARRAY, value
        else:
            raise ValueError(f'cannot send a list of mixed types: {value!r}')
    else:
        raise ValueError(f'cannot send {text!r} as a parameter value')
    return pv


def _call(node, future, timeout):
    import rclpy
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise TimeoutError('no answer from the parameter service')
    return future.result()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='pendubot param', description=__doc__.splitlines()[0])
    parser.add_argument('--timeout', type=float, default=5.0, help='seconds to wait for the node')
    sub = parser.add_subparsers(dest='verb', required=True)
    p = sub.add_parser('list', help="the node's parameter names")
    p.add_argument('node')
    p = sub.add_parser('get', help='one parameter value')
    p.add_argument('node')
    p.add_argument('name')
    p = sub.add_parser('set', help='set one parameter (the node may refuse, with a reason)')
    p.add_argument('node')
    p.add_argument('name')
    p.add_argument('value')
    p = sub.add_parser('dump', help='all parameters as a params YAML file')
    p.add_argument('node')
    p = sub.add_parser('describe', help='type, description and range of a parameter')
    p.add_argument('node')
    p.add_argument('name')
    for p in sub.choices.values():
        add_namespace_arg(p)
    args = parser.parse_args(argv)

    from rclpy.parameter_client import AsyncParameterClient
    node_name = full_name(args.node, args.namespace)
    with cli_node('pendubot_param') as node:
        client = AsyncParameterClient(node, node_name)
        if not client.wait_for_services(timeout_sec=args.timeout):
            print(f'pendubot param: node {node_name} not found (no parameter services)', file=sys.stderr)
            return 2
        if args.verb == 'list':
            names = _call(node, client.list_parameters(), args.timeout).result.names
            print('\n'.join(f'  {n}' for n in sorted(names)))
        elif args.verb in ('get', 'describe'):
            if args.verb == 'get':
                values = _call(node, client.get_parameters([args.name]), args.timeout).values
                if not values or values[0].type == ParameterType.PARAMETER_NOT_SET:
                    print(f'pendubot param: {node_name} has no parameter {args.name!r}', file=sys.stderr)
                    return 1
                print(yaml.safe_dump(parameter_value_to_python(values[0]), default_flow_style=True).strip()
                      .removesuffix('...').strip())
            else:
                d = _call(node, client.describe_parameters([args.name]), args.timeout).descriptors[0]
                print(f'{d.name}: {TYPE_NAMES.get(d.type, d.type)}, read-only: {d.read_only}')
                if d.description:
                    print(f'  {d.description}')
                for r in list(d.floating_point_range) + list(d.integer_range):
                    print(f'  range: [{r.from_value}, {r.to_value}] step {r.step}')
                if d.additional_constraints:
                    print(f'  constraints: {d.additional_constraints}')
        elif args.verb == 'set':
            types = _call(node, client.get_parameter_types([args.name]), args.timeout).types
            current = types[0] if types else ParameterType.PARAMETER_NOT_SET
            try:
                value = to_parameter_value(args.value, current)
            except ValueError as exc:
                print(f'pendubot param: {exc}', file=sys.stderr)
                return 2
            result = _call(node, client.set_parameters([ParameterMsg(name=args.name, value=value)]),
                           args.timeout).results[0]
            if result.successful:
                print('Set parameter successful')
                return 0
            print(f'Setting parameter failed: {result.reason}', file=sys.stderr)
            return 1
        elif args.verb == 'dump':
            names = _call(node, client.list_parameters(), args.timeout).result.names
            values = _call(node, client.get_parameters(list(names)), args.timeout).values
            params = {n: parameter_value_to_python(v) for n, v in sorted(zip(names, values))}
            # a node in a namespace is keyed by its full name, which rcl matches only there
            key = node_name.lstrip('/') if node_name.count('/') == 1 else node_name
            print(yaml.safe_dump({key: {'ros__parameters': params}}, sort_keys=False), end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
