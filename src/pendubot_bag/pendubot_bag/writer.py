"""BagWriter: a rosbag2-compatible bag folder (``metadata.yaml`` + ``<name>_0.mcap``).

Pure Python (mcap + PyYAML), no rclpy. Layout written (see docs/bags.md):

* MCAP header profile ``ros2``; chunked; compression zstd when the ``zstandard``
  module is importable, else lz4 when ``lz4`` is, else none;
* schema ``pkg/msg/Type``, encoding ``ros2msg`` (schema.schema_text);
* channel encoding ``cdr`` with metadata ``offered_qos_profiles`` (v9 YAML string)
  and ``topic_type_hash``;
* messages: log_time = receive time, publish_time = source time, CDR bytes;
* a metadata record ``rosbag2`` with ``serialized_metadata`` (BagMetadata v9 YAML),
  the same document under ``rosbag2_bagfile_information:`` in ``metadata.yaml``.

Crash tolerance: ``metadata.yaml`` is written provisionally at open, the file is
unbuffered at the OS level, and chunks are closed after ``max_chunk_age`` seconds
as well as when ``chunk_size`` is reached, so after SIGKILL everything up to the
last complete chunk is on disk (reader.reindex restores the summary).
"""

import os
import time
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from . import qos as qos_mod
from . import schema as schema_mod

METADATA_VERSION = 9
LIBRARY = 'pendubot_bag'
INT64_MAX = 9223372036854775807


def available_compressions():
    out = ['none']
    try:
        import lz4.frame  # noqa: F401
        out.append('lz4')
    except ImportError:
        pass
    try:
        import zstandard  # noqa: F401
        out.append('zstd')
    except ImportError:
        pass
    return out


def default_compression():
    avail = available_compressions()
    return 'zstd' if 'zstd' in avail else ('lz4' if 'lz4' in avail else 'none')


_COMPRESSION = {'none': CompressionType.NONE, '': CompressionType.NONE,
                'lz4': CompressionType.LZ4, 'zstd': CompressionType.ZSTD}


class _UnbufferedFile:
    """Every write goes straight to the OS (mcap wraps RawIOBase in a buffer)."""

    def __init__(self, path):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data):
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self):
        return self._pos

    def flush(self):
        pass

    def fsync(self):
        os.fsync(self._fd)

    def close(self):
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def ros_distro():
    return os.environ.get('ROS_DISTRO', 'jazzy')


def build_metadata(files, topics, compression_mode=''):
    """BagMetadata v9 dict.

    files: list of dicts {path, start_ns, end_ns, count}
    topics: list of dicts {name, type, serialization_format, offered_qos_profiles
            (canonical list), type_description_hash, message_count}
    """
    starts = [f['start_ns'] for f in files if f['count']]
    ends = [f['end_ns'] for f in files if f['count']]
    start = min(starts) if starts else INT64_MAX
    duration = (max(ends) - start) if starts else 0
    total = sum(f['count'] for f in files)
    return {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t['name'],
                'type': t['type'],
                'serialization_format': t.get('serialization_format', 'cdr'),
                'offered_qos_profiles': qos_mod.to_v9_list(t.get('offered_qos_profiles') or []),
                'type_description_hash': t.get('type_description_hash', ''),
            }, 'message_count': t['message_count']}
            for t in topics
        ],
        'compression_format': '',
        'compression_mode': compression_mode,
        'relative_file_paths': [f['path'] for f in files],
        'files': [
            {'path': f['path'],
             'starting_time': {'nanoseconds_since_epoch': f['start_ns'] if f['count']
                               else INT64_MAX},
             'duration': {'nanoseconds': (f['end_ns'] - f['start_ns']) if f['count'] else 0},
             'message_count': f['count']}
            for f in files
        ],
        'custom_data': None,
        'ros_distro': ros_distro(),
    }


def dump_metadata(meta):
    return yaml.safe_dump(meta, sort_keys=False, default_flow_style=False, width=1000)


def write_metadata_yaml(folder, meta):
    folder = Path(folder)
    tmp = folder / '.metadata.yaml.tmp'
    tmp.write_text(dump_metadata({'rosbag2_bagfile_information': meta}), encoding='utf-8')
    os.replace(tmp, folder / 'metadata.yaml')


class BagWriter:
    """Write one bag folder.

    >>> w = BagWriter('out_bag')
    >>> w.add_topic('/chatter', 'std_msgs/msg/String')
    >>> w.write('/chatter', cdr_bytes, log_time_ns)
    >>> w.close()
    """

    def __init__(self, path, compression=None, chunk_size=256 * 1024, max_chunk_age=1.0,
                 overwrite=False, bare_file=False):
        self.path = Path(path)
        if compression is None:
            compression = default_compression()
        if compression not in _COMPRESSION:
            raise ValueError(f'unknown compression {compression!r}')
        if compression not in ('', 'none') and compression not in available_compressions():
            raise ValueError(f'compression {compression!r} needs a module that is not installed')
        self.compression = compression
        self.bare_file = bare_file
        if bare_file:
            self.folder = self.path.parent
            self.file_path = self.path
            self.folder.mkdir(parents=True, exist_ok=True)
        else:
            if self.path.exists():
                if not overwrite and any(self.path.iterdir()):
                    raise FileExistsError(f'bag folder {self.path} exists and is not empty')
            self.path.mkdir(parents=True, exist_ok=True)
            self.folder = self.path
            self.file_path = self.path / f'{self.path.name}_0.mcap'
            if overwrite:
                for old in self.path.glob('*.mcap'):
                    old.unlink()
        self._file = _UnbufferedFile(str(self.file_path))
        self._writer = Writer(self._file, chunk_size=chunk_size,
                              compression=_COMPRESSION[compression])
        self._writer.start(profile='ros2', library=LIBRARY)
        self._max_chunk_age = max_chunk_age
        self._chunk_opened = None
        self._schemas = {}
        self._topics = {}   # name -> dict
        self._start = None
        self._end = None
        self._count = 0
        self._closed = False
        self._write_metadata()

    # ------------------------------------------------------------------ topics
    def add_topic(self, name, type_name, offered_qos_profiles=None, schema_text=None,
                  type_hash=None, serialization_format='cdr', channel_metadata=None):
        """Register a topic; returns its channel id. Idempotent per topic name."""
        if name in self._topics:
            return self._topics[name]['channel_id']
        try:
            type_name = schema_mod.normalize_type(type_name)
        except ValueError:
            pass  # keep foreign/empty names as they are
        if type_name not in self._schemas:
            if schema_text is None:
                try:
                    schema_text = schema_mod.schema_text(type_name)
                except (schema_mod.TypeNotFound, ValueError):
                    schema_text = ''
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding='ros2msg', data=schema_text.encode('utf-8'))
        if type_hash is None:
            try:
                type_hash = schema_mod.type_hash(type_name)
            except ValueError:
                type_hash = ''
        profiles = qos_mod.parse(offered_qos_profiles) if not (
            isinstance(offered_qos_profiles, list) and offered_qos_profiles
            and 'deadline_ns' in offered_qos_profiles[0]) else offered_qos_profiles
        if channel_metadata is not None:
            metadata = dict(channel_metadata)
        else:
            metadata = {'offered_qos_profiles': qos_mod.dump(profiles),
                        'topic_type_hash': type_hash or ''}
        channel_id = self._writer.register_channel(
            topic=name, message_encoding=serialization_format,
            schema_id=self._schemas[type_name], metadata=metadata)
        self._topics[name] = {
            'name': name, 'type': type_name, 'serialization_format': serialization_format,
            'offered_qos_profiles': profiles, 'type_description_hash': type_hash or '',
            'message_count': 0, 'channel_id': channel_id,
        }
        self._write_metadata()
        return channel_id

    @property
    def topics(self):
        return dict(self._topics)

    @property
    def message_count(self):
        return self._count

    # ---------------------------------------------------------------- messages
    def write(self, topic, data, log_time_ns, publish_time_ns=None, sequence=0):
        info = self._topics[topic]
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
        self._writer.add_message(channel_id=info['channel_id'], log_time=int(log_time_ns),
                                 data=bytes(data), publish_time=int(publish_time_ns),
                                 sequence=sequence)
        info['message_count'] += 1
        self._count += 1
        if self._start is None or log_time_ns < self._start:
            self._start = log_time_ns
        if self._end is None or log_time_ns > self._end:
            self._end = log_time_ns
        self.maybe_flush()

    def maybe_flush(self):
        """Close the open chunk if it is older than max_chunk_age (call periodically)."""
        now = time.monotonic()
        if self._chunk_opened is None:
            self._chunk_opened = now
            return
        if self._max_chunk_age is not None and now - self._chunk_opened >= self._max_chunk_age:
            self.flush()

    def flush(self):
        """Write out the open chunk now (uses mcap's Writer internals when present)."""
        finalize = getattr(self._writer, '_Writer__finalize_chunk', None)
        if finalize is not None and not self._closed:
            finalize()
        self._chunk_opened = None

    # ------------------------------------------------------------------- close
    def metadata(self):
        files = [{'path': self.file_path.name, 'start_ns': self._start or 0,
                  'end_ns': self._end or 0, 'count': self._count}]
        topics = sorted(self._topics.values(), key=lambda t: t['name'])
        return build_metadata(files, topics)

    def _write_metadata(self):
        if not self.bare_file:
            write_metadata_yaml(self.folder, self.metadata())

    def close(self, bag_metadata=None):
        """Finish the file. ``bag_metadata`` overrides the BagMetadata stored in the
        ``rosbag2`` record (used by reindex for multi-file bags)."""
        if self._closed:
            return
        meta = bag_metadata if bag_metadata is not None else self.metadata()
        self.flush()
        self._writer.add_metadata('rosbag2', {'serialized_metadata': dump_metadata(meta)})
        self._writer.finish()
        self._file.close()
        self._closed = True
        self._write_metadata()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
