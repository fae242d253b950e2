"""ros2msg schema text and RIHS01 type hashes from installed interface files.

Interface definitions are looked up under ``<prefix>/share/<pkg>/msg/`` for every
prefix on ``AMENT_PREFIX_PATH`` (then ``sys.prefix``), so stock ROS installs,
virtualenvs holding the ROS wheels and colcon ``install/`` prefixes all work.

The schema layout is the one rosbag2 writes into MCAP: the type's own ``.msg``
text, then for each dependency (depth first, direct dependencies of each type in
sorted order, each type once) a line of 80 ``=``, a line ``MSG: pkg/Type`` and
that type's ``.msg`` text.
"""

import functools
import json
import os
import re
import sys
from pathlib import Path

SEPARATOR = '=' * 80

PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
})


class TypeNotFound(LookupError):
    """The interface definition (or Python class) of a type is not installed."""


def prefixes():
    """Install prefixes to search, in priority order, without duplicates."""
    seen = []
    for entry in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if entry and entry not in seen:
            seen.append(entry)
    for entry in (sys.prefix, sys.base_prefix):
        if entry not in seen:
            seen.append(entry)
    return seen


_NAME_RE = re.compile(r'^[A-Za-z][A-Za-z0-9_]*$')
_KINDS = ('msg', 'srv', 'action')


def split_type(type_name):
    """'pkg/msg/Type' or 'pkg/Type' -> (pkg, 'msg', Type). A bag's type names are data:
    anything but identifiers and msg/srv/action is refused (ValueError), so a name can never
    become a path outside an install prefix or an arbitrary module."""
    parts = str(type_name).strip().split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if (len(parts) != 3 or parts[1] not in _KINDS
            or not all(_NAME_RE.match(p) for p in (parts[0], parts[2]))):
        raise ValueError(f'not a ROS interface type name: {type_name!r}')
    return parts[0], parts[1], parts[2]


def normalize_type(type_name):
    pkg, kind, name = split_type(type_name)
    return f'{pkg}/{kind}/{name}'


def find_interface_file(type_name, suffix):
    pkg, kind, name = split_type(type_name)
    for prefix in prefixes():
        candidate = Path(prefix) / 'share' / pkg / kind / f'{name}{suffix}'
        if candidate.is_file():
            return candidate
    return None


@functools.lru_cache(maxsize=None)
def msg_text(type_name):
    """The .msg text of a type (raises TypeNotFound)."""
    path = find_interface_file(type_name, '.msg')
    if path is None:
        raise TypeNotFound(f'no .msg definition installed for {type_name}')
    return path.read_text(encoding='utf-8')


_ARRAY_RE = re.compile(r'\[[^\]]*\]$')


def _field_base_type(token):
    token = _ARRAY_RE.sub('', token)
    token = token.split('<=')[0]
    return token


def direct_dependencies(type_name):
    """Sorted 'pkg/Type' names used by the fields of a type."""
    pkg, _, _ = split_type(type_name)
    deps = set()
    for raw in msg_text(type_name).splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        if len(tokens) < 2:
            continue
        if '=' in tokens[1] or (len(tokens) > 2 and tokens[2].startswith('=')):
            continue  # constant
        base = _field_base_type(tokens[0])
        if base in PRIMITIVES:
            continue
        if base == 'Header':
            base = 'std_msgs/Header'
        elif '/' not in base:
            base = f'{pkg}/{base}'
        else:
            p, _, t = split_type(base)
            base = f'{p}/{t}'
        deps.add(base)
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def schema_text(type_name):
    """rosbag2-style ros2msg schema text for 'pkg/msg/Type'."""
    type_name = normalize_type(type_name)
    own = split_type(type_name)
    own_short = f'{own[0]}/{own[2]}'
    parts = [msg_text(type_name)]
    seen = {own_short}

    def visit(t):
        for dep in direct_dependencies(t):
            if dep in seen:
                continue
            seen.add(dep)
            text = msg_text(dep)
            parts.append(f'{SEPARATOR}\nMSG: {dep}\n{text}')
            visit(dep)

    visit(type_name)
    out = parts[0]
    for part in parts[1:]:
        if not out.endswith('\n'):
            out += '\n'
        out += part
    return out


@functools.lru_cache(maxsize=None)
def type_hash(type_name):
    """RIHS01 hash string of a type from its .json type description, or ''."""
    type_name = normalize_type(type_name)
    path = find_interface_file(type_name, '.json')
    if path is None:
        return ''
    try:
        data = json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError):
        return ''
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == type_name:
            return entry.get('hash_string', '')
    return ''


def installed_interface_prefix(pkg, kind, name):
    """The install prefix whose ament index lists ``pkg``'s interface ``kind/name`` (the
    rosidl_interfaces resource every interface package installs), or None."""
    for prefix in prefixes():
        index = Path(prefix) / 'share' / 'ament_index' / 'resource_index' / 'rosidl_interfaces' / pkg
        try:
            listed = index.read_text(encoding='utf-8').split()
        except OSError:
            continue
        if f'{kind}/{name}.msg' in listed or f'{kind}/{name}.idl' in listed or \
                f'{kind}/{name}.{kind}' in listed:
            return Path(prefix)
    return None


@functools.lru_cache(maxsize=None)
def message_class(type_name):
    """The Python class of 'pkg/msg/Type' (raises TypeNotFound). Only an interface the ament
    index of an install prefix lists is imported, and only from that prefix: a type name read
    from a bag never decides which other module is imported (``this/msg/X``, a same-named
    folder in the working directory)."""
    try:
        pkg, kind, name = split_type(type_name)
    except ValueError as exc:
        raise TypeNotFound(str(exc)) from None
    prefix = installed_interface_prefix(pkg, kind, name)
    if prefix is None:
        raise TypeNotFound(f'{type_name} is not an installed ROS interface (no ament index '
                           f'entry for it on AMENT_PREFIX_PATH)')
    import importlib.util
    try:
        spec = importlib.util.find_spec(pkg)
    except (ImportError, ValueError) as exc:
        raise TypeNotFound(f'{type_name}: no Python package {pkg}: {exc}') from None
    origin = Path(spec.origin).resolve() if spec is not None and spec.origin else None
    if origin is None or not origin.is_relative_to(prefix.resolve()):
        raise TypeNotFound(f'{type_name}: the Python package {pkg} found ({origin}) is not the '
                           f'one installed under {prefix}')
    try:
        module = importlib.import_module(f'{pkg}.{kind}')
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise TypeNotFound(f'{type_name} is not installed: {exc}') from exc


def type_name_of(msg_or_class):
    """'pkg/msg/Type' of a message instance or class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    module = cls.__module__.split('.')
    # e.g. sensor_msgs.msg._joint_state
    return f'{module[0]}/{module[1]}/{cls.__name__}'


def is_installed(type_name):
    try:
        message_class(type_name)
        return True
    except TypeNotFound:
        return False
