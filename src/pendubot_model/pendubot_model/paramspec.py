"""Parameter specs and tables, pure Python: one table per node is the single source for
start-up and live validation, the docs tables and the defaults YAML.

``ParamSpec`` is one parameter (type, default, range, choices, length, when it may change);
``ParamTable`` the parameters of one node, with ``checked`` (coerce and validate a set of
changes, ValueError(reason) on the first refusal), ``markdown`` and ``yaml``. The ROS half
(descriptors, declaring, the on-set callback) is ``pendubot_common.params``.

When a value may change (``ParamSpec.changes``):
  live       accepted at any time; the node's ``apply`` callback puts it into effect;
  start      read-only (descriptor ``read_only``): fixed at start-up, restart the node;
  configure  lifecycle nodes: read at configure; refused while the node is configured
             (inactive/active) with "applies at configure: deactivate and cleanup first".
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
    group: the part of the node that reads it (a node that rebuilds what a change affects
    keys on it; '' = none).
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
    group: str = ''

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

    def groups(self) -> Dict[str, Tuple[str, ...]]:
        """group -> the names of its parameters, in table order."""
        out: Dict[str, list] = {}
        for s in self.specs:
            out.setdefault(s.group, []).append(s.name)
        return {g: tuple(n) for g, n in out.items()}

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
        lines += [f'{params_key(self.node)}:', '  ros__parameters:']
        for s in self.specs:
            if s.default is None:
                lines.append(f'    # {s.name}: unset')
            else:
                lines.append(f'    {s.name}: {_yaml(s.default)}')
        return '\n'.join(lines) + '\n'


def params_key(node: str) -> str:
    """The key of a node's section in a params file: ``/**/NODE`` (rcl's wildcard), which
    matches the node in any namespace, so one file serves ``/sim`` and ``/rig1/sim`` alike
    (a bare ``NODE`` key matches only ``/NODE``)."""
    return f'/**/{node}'


def node_section(data: Mapping, node: str) -> Dict[str, Any]:
    """The ``ros__parameters`` of ``node`` in a loaded params file, under any key rcl would
    apply to it in the root namespace (``/**/NODE``, ``NODE``, ``/NODE``, ``/**``), later
    keys of the file winning as they do in rcl; ``{}`` when there is none."""
    keys = {params_key(node), node, f'/{node}', '/**'}
    out: Dict[str, Any] = {}
    for key, section in (data or {}).items():
        if key in keys and isinstance(section, Mapping):
            out.update(section.get('ros__parameters') or {})
    return out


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
