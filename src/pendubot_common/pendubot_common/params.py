"""One parameter table per node: the single source for start-up and live validation, the
ROS ParameterDescriptors, the docs tables and the defaults YAML.

A node writes its parameters once, as a ``ParamTable`` of ``ParamSpec``; then

    values = declare_all(node, TABLE)             # descriptors; start values checked
    node.add_on_set_parameters_callback(make_on_set(TABLE, apply=node._apply,
                                                    current=current_values(node, TABLE)))

and every ``ros2 param set`` (``pendubot param set``) goes through ``TABLE.check``: a refused
value comes back over the parameter service with the reason, the old value stays.

The pure half (ParamSpec, ParamTable, coercion, docs and YAML generation) is
``pendubot_model.paramspec``, re-exported here, so that the pure controller library
validates its configuration without ROS; this module adds the ROS half: ``descriptor``,
``declare_all``, ``make_on_set`` and ``current_values``, which import rclpy when called.

Command line: ``python -m pendubot_common.params table MODULE:ATTR`` prints a table,
``yaml MODULE:ATTR`` the defaults YAML, ``docs [--check] FILE...`` rewrites (or checks) the
generated tables between the markers ``<!-- params-table MODULE:ATTR -->`` and
``<!-- /params-table -->`` in Markdown files.
"""
from __future__ import annotations

from typing import Any, Callable, Dict, Mapping, Optional

from pendubot_model.paramspec import (CHANGES, TYPES, ParamSpec, ParamTable, Validator,
                                      coerce)

__all__ = ['CHANGES', 'TYPES', 'ParamSpec', 'ParamTable', 'Validator', 'coerce', 'descriptor',
           'declare_all', 'current_values', 'make_on_set', 'load_table', 'render_docs']


# ---------------------------------------------------------------------------------------
# rclpy glue
# ---------------------------------------------------------------------------------------
def descriptor(spec: ParamSpec):
    """The ParameterDescriptor of a spec: type, description, read_only, floating_point_range
    / integer_range (not for nan_ok doubles: nan is outside any range) and the whole
    constraint in words in additional_constraints."""
    from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                    ParameterType)

    ptype = {'double': ParameterType.PARAMETER_DOUBLE,
             'integer': ParameterType.PARAMETER_INTEGER,
             'string': ParameterType.PARAMETER_STRING,
             'bool': ParameterType.PARAMETER_BOOL,
             'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
             'integer_array': ParameterType.PARAMETER_INTEGER_ARRAY,
             'string_array': ParameterType.PARAMETER_STRING_ARRAY}[spec.type]
    d = ParameterDescriptor(name=spec.name, type=ptype, description=spec.description,
                            read_only=spec.read_only)
    if spec.range is not None:
        if spec.type == 'double' and not spec.nan_ok:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.range[0]), to_value=float(spec.range[1]), step=spec.step)]
        elif spec.type == 'integer':
            d.integer_range = [IntegerRange(from_value=int(spec.range[0]),
                                            to_value=int(spec.range[1]), step=int(spec.step))]
    cons = [spec.allowed()] if spec.allowed() else []
    cons.append({'live': 'settable live', 'start': 'read-only: fixed at start-up',
                 'configure': 'applies at configure (refused while configured: deactivate '
                              'and cleanup first)'}[spec.changes])
    if spec.default is None:
        cons.append('unset by default')
    d.additional_constraints = '; '.join(cons)
    return d


def _pyval(v: Any) -> Any:
    if hasattr(v, 'tolist'):
        return v.tolist()
    if isinstance(v, (tuple, list)) or type(v).__name__ == 'array':
        return list(v)
    return v


def _widen(table: ParamTable, param):
    """A Parameter with integers where the spec wants doubles (``-p rate:=500``,
    ``ros2 param set /sim command_timeout 0``) as the double; anything else unchanged."""
    from rclpy.parameter import Parameter

    spec = table.by_name.get(param.name)
    if spec is None:
        return param
    T = Parameter.Type
    if spec.type == 'double' and param.type_ == T.INTEGER:
        return Parameter(param.name, T.DOUBLE, float(param.value))
    if spec.type == 'double_array' and param.type_ == T.INTEGER_ARRAY:
        return Parameter(param.name, T.DOUBLE_ARRAY, [float(v) for v in param.value])
    return param


def declare_all(node, table: ParamTable) -> Dict[str, Any]:
    """Declare every parameter of ``table`` on ``node`` with its descriptor and return the
    start values (coerced; None = unset). Integer values for double parameters (overrides
    and later sets) are taken as doubles. Raises ValueError(reason) when a start value
    (default, params file or -p) is refused: ``pendubot_common.run_node`` prints it and
    the process exits with 2."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.parameter import Parameter

    overrides = getattr(node, '_parameter_overrides', None)  # rclpy keeps -p / files here
    if isinstance(overrides, dict):
        for name in table.names():
            if name in overrides:
                overrides[name] = _widen(table, overrides[name])
    values: Dict[str, Any] = {}
    for spec in table:
        d = descriptor(spec)
        try:
            if spec.default is None:
                p = node.declare_parameter(spec.name, Parameter.Type(d.type), d)
            else:
                p = node.declare_parameter(spec.name, spec.default, d)
        except (InvalidParameterTypeException, InvalidParameterValueException) as exc:
            raise ValueError(f'{table.node}: parameter {spec.name}: {exc} '
                             f'(expected {spec.type}{"; " + spec.allowed() if spec.allowed() else ""})'
                             ) from None
        values[spec.name] = None if p.type_ == Parameter.Type.NOT_SET else _pyval(p.value)
    try:
        values = table.checked(values, live=False)
    except ValueError as exc:
        raise ValueError(f'{table.node}: {exc}') from None
    node.add_pre_set_parameters_callback(lambda params: [_widen(table, p) for p in params])
    return values


def current_values(node, table: ParamTable) -> Callable[[], Dict[str, Any]]:
    """A function returning the node's current values of the table's parameters."""
    from rclpy.parameter import Parameter

    def get() -> Dict[str, Any]:
        out = {}
        for name in table.names():
            p = node.get_parameter_or(name, Parameter(name, Parameter.Type.NOT_SET, None))
            out[name] = None if p.type_ == Parameter.Type.NOT_SET else _pyval(p.value)
        return out
    return get


def make_on_set(table: ParamTable, apply: Optional[Callable[[Dict[str, Any]], None]] = None,
                *, current: Optional[Callable[[], Mapping[str, Any]]] = None,
                configured: Optional[Callable[[], bool]] = None):
    """The on-set-parameters callback: the request's parameters of ``table`` (others, e.g.
    use_sim_time, pass) are checked together (``ParamTable.checked``, with ``current()``
    for combinations and ``configured()`` for configure-time ones); then ``apply(changes)``
    puts them into effect (it may raise ValueError(reason) to refuse). A refusal returns
    SetParametersResult(successful=False, reason=...) and no value changes."""
    from rcl_interfaces.msg import SetParametersResult

    def on_set(params) -> 'SetParametersResult':
        changes = {p.name: _pyval(p.value) for p in params if p.name in table}
        if not changes:
            return SetParametersResult(successful=True)
        try:
            vals = table.checked(changes, current() if current is not None else None,
                                 live=True, configured=bool(configured and configured()))
            if apply is not None:
                apply(vals)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    return on_set


# ---------------------------------------------------------------------------------------
# command line: tables, YAML, docs
# ---------------------------------------------------------------------------------------
BEGIN = '<!-- params-table '
END = '<!-- /params-table -->'


def load_table(ref: str) -> ParamTable:
    """``'package.module:ATTR'`` -> the ParamTable."""
    import importlib

    mod, _, attr = ref.partition(':')
    table = getattr(importlib.import_module(mod), attr or 'PARAMETERS')
    # (under ``python -m`` this module is __main__: compare with the imported class)
    if not isinstance(table, importlib.import_module('pendubot_common.params').ParamTable):
        raise TypeError(f'{ref} is not a ParamTable')
    return table


def render_docs(text: str) -> str:
    """``text`` with every generated table (between ``<!-- params-table MODULE:ATTR -->``
    and ``<!-- /params-table -->``) regenerated from its table."""
    out, pos = [], 0
    while True:
        i = text.find(BEGIN, pos)
        if i < 0:
            out.append(text[pos:])
            return ''.join(out)
        j = text.index('-->', i) + 3
        k = text.index(END, j)
        ref = text[i + len(BEGIN):j - 3].strip()
        out.append(text[pos:j] + '\n' + load_table(ref).markdown())
        pos = k


def main(argv=None) -> int:
    import argparse
    import sys

    ap = argparse.ArgumentParser(prog='python -m pendubot_common.params',
                                 description='Parameter tables: print, YAML, docs.')
    sub = ap.add_subparsers(dest='cmd', required=True)
    sub.add_parser('table', help='Markdown table').add_argument('ref', help='MODULE:ATTR')
    sub.add_parser('yaml', help='defaults params file').add_argument('ref', help='MODULE:ATTR')
    d = sub.add_parser('docs', help='regenerate the tables in Markdown files')
    d.add_argument('--check', action='store_true', help='only report files that differ (exit 1)')
    d.add_argument('files', nargs='+')
    a = ap.parse_args(argv)
    if a.cmd == 'table':
        sys.stdout.write(load_table(a.ref).markdown())
    elif a.cmd == 'yaml':
        sys.stdout.write(load_table(a.ref).yaml())
    else:
        stale = []
        for f in a.files:
            with open(f) as fh:
                old = fh.read()
            new = render_docs(old)
            if new != old:
                stale.append(f)
                if not a.check:
                    with open(f, 'w') as fh:
                        fh.write(new)
        for f in stale:
            print(f'{"differs" if a.check else "updated"}: {f}')
        return 1 if (a.check and stale) else 0
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
