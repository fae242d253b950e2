"""Shape check of rosbag2's ``metadata.yaml`` (``rosbag2_bagfile_information``).

metadata.yaml is an index: the messages are in the .mcap files beside it. A reader
that meets a file of the wrong shape (a hand edit, another tool's bug, a truncated
write) ignores it and reads the folder's .mcap files, so no data is lost over it;
``problem`` names the first field that is wrong, for that warning.

Keys may be absent (older metadata versions lack some); a key that is present must
have the type rosbag2 writes.
"""

_INT = (int,)
_TEXT = (str,)


_NAMES = {bool: 'a boolean', int: 'an integer', float: 'a number', str: 'a string',
          list: 'a list', dict: 'a mapping', type(None): 'empty'}


def _kind(value) -> str:
    return _NAMES.get(type(value), f'a {type(value).__name__}')


def _is(value, types) -> bool:
    return isinstance(value, types) and not (isinstance(value, bool) and bool not in types)


def _fields(where: str, d, spec):
    """First problem of mapping ``d`` against ``spec`` (key -> types or a nested spec)."""
    if not isinstance(d, dict):
        return f'{where} is {_kind(d)}, expected a mapping'
    for key, want in spec.items():
        if key not in d or d[key] is None and key in _NULLABLE:
            continue
        path = f'{where}.{key}' if where else key
        if isinstance(want, dict):
            p = _fields(path, d[key], want)
        elif callable(want):
            p = want(path, d[key])
        else:
            p = None if _is(d[key], want) else (
                f'{path} is {_kind(d[key])} ({d[key]!r:.40}), expected '
                + ' or '.join(_NAMES.get(t, t.__name__) for t in want))
        if p:
            return p
    return None


def _list_of(item):
    def check(path, value):
        if not isinstance(value, list):
            return f'{path} is {_kind(value)}, expected a list'
        for i, v in enumerate(value):
            p = (_fields(f'{path}[{i}]', v, item) if isinstance(item, dict) else
                 None if _is(v, item) else f'{path}[{i}] is {_kind(v)}, expected a string')
            if p:
                return p
        return None
    return check


def _qos(path, value):
    # v9 writes a list of policies; older versions a YAML string
    return None if isinstance(value, (list, str)) else (
        f'{path} is {_kind(value)}, expected a list or a string')


_NULLABLE = frozenset({'custom_data', 'compression_format', 'compression_mode'})

_TOPIC = {'topic_metadata': {'name': _TEXT, 'type': _TEXT, 'serialization_format': _TEXT,
                             'offered_qos_profiles': _qos, 'type_description_hash': _TEXT},
          'message_count': _INT}

_INFO = {
    'version': _INT,
    'storage_identifier': _TEXT,
    'duration': {'nanoseconds': _INT},
    'starting_time': {'nanoseconds_since_epoch': _INT},
    'message_count': _INT,
    'topics_with_message_count': _list_of(_TOPIC),
    'compression_format': _TEXT,
    'compression_mode': _TEXT,
    'relative_file_paths': _list_of(_TEXT),
    'files': _list_of({'path': _TEXT, 'starting_time': {'nanoseconds_since_epoch': _INT},
                       'duration': {'nanoseconds': _INT}, 'message_count': _INT}),
    'custom_data': (dict,),
    'ros_distro': _TEXT,
}


def problem(data) -> str | None:
    """None for a well-formed parsed metadata.yaml document, else a sentence naming the
    first wrong field. ``data`` is the whole document (``rosbag2_bagfile_information:``
    at the top) or, as old tools wrote it, the inner mapping alone."""
    if not isinstance(data, dict):
        return f'the document is {_kind(data)}, expected a mapping'
    if 'rosbag2_bagfile_information' in data:
        return _fields('rosbag2_bagfile_information', data['rosbag2_bagfile_information'], _INFO)
    return _fields('', data, _INFO)
