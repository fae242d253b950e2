"""One parameter table per node: the single source for start-up and live validation, the
ROS ParameterDescriptors, the docs tables and the defaults YAML.

A node writes its parameters once, as a ``ParamTable`` of ``ParamSpec``; then

    values = declare_all(node, TABLE)             # descriptors; start values checked
    node.add_on_set_parameters_callback(make_on_set(TABLE, apply=node._apply,
                                                    current=current_values(node, TABLE)))

and every ``ros2 param set`` (``pendubot param set``) goes through ``TABLE.check``: a refused
value comes back over the parameter service with the reason, the old value stays.

The top half (ParamSpec, ParamTable, docs and YAML generation) is pure Python; only
``descriptor``, ``declare_all``, ``make_on_set`` and ``current_values`` touch rclpy, which
they import when called.

When a value may change (``ParamSpec.changes``):
  live       accepted at any time; the node's ``apply`` callback puts it into effect;
  start      read-only (descriptor ``read_only``): fixed at start-up, restart the node;
  configure  lifecycle nodes: read at configure; refused while the node is configured
             (inactive/active) with "applies at configure: deactivate and cleanup first".

Command line: ``python -m pendubot_common.params table MODULE:ATTR`` prints a table,
``yaml MODULE:ATTR`` the defaults YAML, ``docs [--check] FILE...`` rewrites (or checks) the
generated tables between the markers ``<!-- params-table MODULE:ATTR -->`` and
``<!-- /params-table -->`` in Markdown files.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterator, Mapping, Optional, Sequence, Tuple

TYPES = ('double', 'integer', 'string', 'bool', 'double_array', 'integer_array',
         'string_array')
CHANGES = ('live', 'start', 'configure')

Validator = Callable[[Any], Optional[str]]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    type: one of TYPES. default: the declared default; None = declared by type and unset
    (the node treats "unset" as "none given"). range: (min, max) or (min, max, step),
    closed, for numbers and for every element of a number array; lo_open: exclude min
    ("(min, max]"). choices: allowed values (strings, or numbers). length: allowed array
    lengths. nan_ok: a double may be nan ("automatic"). read_only: fixed at start-up.
    at_configure: read at a lifecycle configure, refused while configured. validator(value)
    -> None, or a reason (a str), or raises ValueError(reason); called with the coerced value.
    """

    name: str
    default: Any
    type: str
    description: str
    range: Optional[Tuple[float, ...]] = None
    lo_open: bool = False
    choices: Optional[Tuple[Any, ...]] = None
    length: Optional[Tuple[int, ...]] = None
    nan_ok: bool = False
    read_only: bool = False
    at_configure: bool = False
    validator: Optional[Validator] = None

    def __post_init__(self):
        if self.type not in TYPES:
            raise ValueError(f'{self.name}: unknown type {self.type!r}')
        if self.read_only and self.at_configure:
            raise ValueError(f'{self.name}: read_only and at_configure exclude each other')
        if self.range is not None and len(self.range) not in (2, 3):
            raise ValueError(f'{self.name}: range is (min, max) or (min, max, step)')
        if self.default is not None:
            coerce(self, self.default)  # a table with a bad default is a bug: fail at import

    @property
    def changes(self) -> str:
        return 'start' if self.read_only else 'configure' if self.at_configure else 'live'

    @property
    def step(self) -> float:
        return float(self.range[2]) if self.range is not None and len(self.range) == 3 else 0.0

    def allowed(self) -> str:
        """The constraint in words: '(0.0, 0.05]', 'up | down', 'length 4; [-1.0, 1.0]' ..."""
        out = []
        if self.choices:
            out.append(' | '.join(_fmt(c) for c in self.choices))
        if self.range is not None:
            lo, hi = self.range[0], self.range[1]
            if self.type.startswith('double'):
                lo, hi = float(lo), float(hi)
            out.append(('each in ' if self.type.endswith('_array') else '')
                       + f"{'(' if self.lo_open else '['}{_fmt(lo)}, {_fmt(hi)}]"
                       + (f' step {_fmt(self.range[2])}' if self.step else ''))
        if self.length:
            out.append('length ' + ' or '.join(str(n) for n in self.length))
        if self.nan_ok:
            out.append('nan')
        return '; '.join(out)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_number(spec: ParamSpec, v: float, what: str) -> None:
    if isinstance(v, float) and math.isnan(v):
        if spec.nan_ok:
            return
        raise ValueError(f'{what}: nan not allowed')
    if spec.range is not None:
        lo, hi = spec.range[0], spec.range[1]
        if not ((lo < v if spec.lo_open else lo <= v) and v <= hi):
            raise ValueError(f"{what}: {_fmt(v)} outside {'(' if spec.lo_open else '['}"
                             f"{_fmt(lo)}, {_fmt(hi)}]")
        if spec.step and abs((v - lo) / spec.step - round((v - lo) / spec.step)) > 1e-9:
            raise ValueError(f'{what}: {_fmt(v)} is not {_fmt(lo)} + k * {_fmt(spec.step)}')
    elif isinstance(v, float) and not math.isfinite(v):
        raise ValueError(f'{what}: must be finite')
    if spec.choices is not None and v not in spec.choices:
        raise ValueError(f'{what}: must be one of {", ".join(_fmt(c) for c in spec.choices)}; '
                         f'got {_fmt(v)}')


def coerce(spec: ParamSpec, value: Any) -> Any:
    """Check one value against its spec and return it normalised (int -> float for doubles,
    sequences -> lists). Raises ValueError(reason)."""
    name, t = spec.name, spec.type
    if value is None:
        if spec.default is None:
            return None  # unset, and allowed to be
        raise ValueError(f'{name}: a value is required')
    if t == 'double':
        if not _is_number(value):
            raise ValueError(f'{name}: expected a number, got {value!r}')
        value = float(value)
        _check_number(spec, value, name)
    elif t == 'integer':
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f'{name}: expected an integer, got {value!r}')
        _check_number(spec, value, name)
    elif t == 'bool':
        if not isinstance(value, bool):
            raise ValueError(f'{name}: expected true or false, got {value!r}')
    elif t == 'string':
        if not isinstance(value, str):
            raise ValueError(f'{name}: expected a string, got {value!r}')
        if spec.choices is not None and value not in spec.choices:
            raise ValueError(f'{name}: must be one of {", ".join(spec.choices)}; got {value!r}')
    else:  # arrays
        if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
            raise ValueError(f'{name}: expected a list, got {value!r}')
        value = list(value)
        elem = t[:-len('_array')]
        if elem == 'double':
            if not all(_is_number(v) for v in value):
                raise ValueError(f'{name}: expected a list of numbers, got {value!r}')
            value = [float(v) for v in value]
        elif elem == 'integer':
            if not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
                raise ValueError(f'{name}: expected a list of integers, got {value!r}')
        elif not all(isinstance(v, str) for v in value):
            raise ValueError(f'{name}: expected a list of strings, got {value!r}')
        if spec.length is not None and len(value) not in spec.length:
            want = ' or '.join(str(n) for n in spec.length)
            raise ValueError(f'{name}: needs {want} values, got {len(value)}')
        if elem != 'string':
            for i, v in enumerate(value):
                _check_number(spec, v, f'{name}[{i}]')
        elif spec.choices is not None:
            bad = [v for v in value if v not in spec.choices]
            if bad:
                raise ValueError(f'{name}: {bad[0]!r} is not one of {", ".join(spec.choices)}')
    if spec.validator is not None:
        why = spec.validator(value)
        if why:
            raise ValueError(f'{name}: {why}')
    return value


class ParamTable:
    """The parameters of one node, in declaration (and documentation) order.

    ``check(values) -> reason or None`` (optional) tests combinations; it gets every value
    (the current ones with the changes on top).
    """

    def __init__(self, node: str, specs: Sequence[ParamSpec],
                 check: Optional[Callable[[Dict[str, Any]], Optional[str]]] = None):
        self.node = node
        self.specs: Tuple[ParamSpec, ...] = tuple(specs)
        self.by_name: Dict[str, ParamSpec] = {s.name: s for s in self.specs}
        if len(self.by_name) != len(self.specs):
            raise ValueError(f'{node}: duplicate parameter names')
        self.cross_check = check
        why = self.validate(self.defaults(), live=False)
        if why:
            raise ValueError(f'{node}: defaults refused: {why}')

    def __iter__(self) -> Iterator[ParamSpec]:
        return iter(self.specs)

    def __len__(self) -> int:
        return len(self.specs)

    def __contains__(self, name: object) -> bool:
        return name in self.by_name

    def __getitem__(self, name: str) -> ParamSpec:
        return self.by_name[name]

    def names(self) -> Tuple[str, ...]:
        return tuple(s.name for s in self.specs)

    def defaults(self) -> Dict[str, Any]:
        return {s.name: (list(s.default) if isinstance(s.default, (list, tuple)) else s.default)
                for s in self.specs}

    def checked(self, changes: Mapping[str, Any], current: Optional[Mapping[str, Any]] = None,
                *, live: bool = True, configured: bool = False) -> Dict[str, Any]:
        """The changes, coerced; raises ValueError(reason) for the first refusal: an unknown
        name, a read-only parameter (``live``), a configure-time one while ``configured``,
        a bad value, or a combination refused by the table's check (with ``current``, or
        the defaults, filling in the rest)."""
        out: Dict[str, Any] = {}
        for name, value in changes.items():
            spec = self.by_name.get(name)
            if spec is None:
                raise ValueError(f'{self.node}: unknown parameter {name!r}')
            if live and spec.read_only:
                raise ValueError(f'{name} is read-only: fixed at start-up (restart the '
                                 f'{self.node} to change it)')
            if live and configured and spec.at_configure:
                raise ValueError(f'{name} applies at configure: deactivate and cleanup first')
            out[name] = coerce(spec, value)
        if self.cross_check is not None:
            merged = dict(self.defaults() if current is None else current)
            merged.update(out)
            why = self.cross_check(merged)
            if why:
                raise ValueError(why)
        return out

    def validate(self, changes: Mapping[str, Any], current: Optional[Mapping[str, Any]] = None,
                 *, live: bool = True, configured: bool = False) -> Optional[str]:
        """None if ``checked`` accepts the changes, else the reason."""
        try:
            self.checked(changes, current, live=live, configured=configured)
        except ValueError as exc:
            return str(exc)
        return None

    # -- documentation -------------------------------------------------------------------
    def markdown(self) -> str:
        """The parameter table as Markdown."""
        what = {'live': 'live', 'start': 'read-only', 'configure': 'at configure'}
        rows = ['| name | type | default | allowed | changes | description |',
                '|---|---|---|---|---|---|']
        for s in self.specs:
            default = 'unset' if s.default is None else f'`{_fmt(s.default)}`'
            rows.append(f'| `{s.name}` | {s.type} | {default} | '
                        f'{_md(s.allowed())} | {what[s.changes]} | {_md(s.description)} |')
        return '\n'.join(rows) + '\n'

    def yaml(self, header: str = '') -> str:
        """A params file with every default (unset parameters as comments)."""
        lines = [f'# {ln}' if ln else '#' for ln in header.splitlines()]
        lines += [f'{self.node}:', '  ros__parameters:']
        for s in self.specs:
            if s.default is None:
                lines.append(f'    # {s.name}: unset')
            else:
                lines.append(f'    {s.name}: {_yaml(s.default)}')
        return '\n'.join(lines) + '\n'


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return 'true' if v else 'false'
    if isinstance(v, float):
        return 'nan' if math.isnan(v) else repr(v)
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_fmt(x) for x in v) + ']'
    if isinstance(v, str):
        return v if v else "''"
    return str(v)


def _yaml(v: Any) -> str:
    if isinstance(v, float) and math.isnan(v):
        return '.nan'
    if isinstance(v, str):
        return "'" + v.replace("'", "''") + "'"
    if isinstance(v, (list, tuple)):
        return '[' + ', '.join(_yaml(x) for x in v) + ']'
    return _fmt(v)


def _md(text: str) -> str:
    return text.replace('|', '\\|')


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
