"""Small rclpy helpers shared by the command-line tools: types by name, messages <-> dicts.

(rosidl_runtime_py, which does this in a ROS install, is not available from PyPI.)
"""
import math
import time

import numpy as np


def import_type(name: str):
    """The Python class of an interface named 'pkg/msg/Type', 'pkg/srv/Type' or 'pkg/Type'
    (LookupError if it is not an installed interface). A name read from the graph is data
    like one read from a bag: the bag library's resolver, which imports only what the ament
    index of an install prefix lists, serves both."""
    from pendubot_bag.schema import message_class
    return message_class(name.strip('/'))


def to_plain(value):
    """A message (or field value) as plain Python: dicts, lists, numbers, strings."""
    if hasattr(value, 'get_fields_and_field_types'):
        return {f: to_plain(getattr(value, f)) for f in value.get_fields_and_field_types()}
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        value = value.tolist() if hasattr(value, 'tolist') else list(value)
        return [to_plain(v) for v in value]
    if isinstance(value, bytes):
        return list(value)
    return value


def fill(msg, values: dict):
    """Set a message's fields from a (nested) dict; unknown fields raise ValueError."""
    fields = msg.get_fields_and_field_types()
    for key, value in (values or {}).items():
        if key not in fields:
            raise ValueError(f'{type(msg).__name__} has no field {key!r} (fields: {", ".join(fields)})')
        current = getattr(msg, key)
        if hasattr(current, 'get_fields_and_field_types') and isinstance(value, dict):
            fill(current, value)
        else:
            if isinstance(current, float) and isinstance(value, int):
                value = float(value)
            if isinstance(current, np.ndarray):
                value = np.asarray(value, dtype=current.dtype)
            setattr(msg, key, value)
    return msg


def format_plain(value, indent=0) -> str:
    """YAML-like text of a plain value, the way ``ros2 topic echo`` prints."""
    pad = '  ' * indent
    if isinstance(value, dict):
        lines = []
        for k, v in value.items():
            if isinstance(v, dict) and v:
                lines.append(f'{pad}{k}:')
                lines.append(format_plain(v, indent + 1))
            else:
                lines.append(f'{pad}{k}: {format_plain(v)}')
        return '\n'.join(lines)
    if isinstance(value, list):
        return '[' + ', '.join(format_plain(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, str):
        return repr(value)
    return str(value)


def wait_for(predicate, timeout: float, spin=None, period: float = 0.01) -> bool:
    """Spin (if given) until predicate() is true or timeout seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if spin is not None:
            spin(period)
        else:
            time.sleep(period)
        if predicate():
            return True
    return bool(predicate())
