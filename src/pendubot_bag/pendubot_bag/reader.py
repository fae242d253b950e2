"""Read bag folders and bare .mcap files (rosbag2's or ours).

* Complete files (with a summary) are read through mcap's seeking reader in
  log-time order.
* Files without a summary -- e.g. a recording killed with SIGKILL -- are scanned
  record by record; the scan stops at the first incomplete record, so everything
  up to the last complete chunk is returned.
* ``reindex(path)`` rewrites such a file with a summary, the ``rosbag2`` metadata
  record and a fresh ``metadata.yaml``.

Pure Python except ``read_messages``/``read_arrays``, which deserialize with
``rclpy.serialization`` and the installed message classes.
"""

import io
import os
import struct
import warnings
from collections import namedtuple
from pathlib import Path

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import (Channel, Chunk, Footer, Header, Message, Metadata, Schema,
                          Statistics)
from mcap.stream_reader import breakup_chunk

from . import metadata as metadata_mod
from . import qos as qos_mod
from . import schema as schema_mod

MAGIC = b'\x89MCAP0\r\n'

RawMessage = namedtuple('RawMessage', 'topic type_name log_time_ns publish_time_ns data')
TopicInfo = namedtuple('TopicInfo', 'name type_name serialization_format offered_qos_profiles '
                                    'type_hash message_count channel_metadata schema_text')


class BagError(RuntimeError):
    pass


# ------------------------------------------------------------------ scanning

class ScanResult:
    def __init__(self):
        self.header = None
        self.schemas = {}
        self.channels = {}
        self.metadata = []
        self.complete = False      # reached the footer
        self.truncated_at = None   # byte offset where scanning stopped early
        self.chunks = 0
        self.damaged = []          # (byte offset, why) of records skipped as damaged


def _read_body(opcode, body):
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.HEADER:
        return Header.read(stream)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    if opcode == Opcode.CHUNK:
        return Chunk.read(stream)
    if opcode == Opcode.METADATA:
        return Metadata.read(stream)
    if opcode == Opcode.FOOTER:
        return Footer.read(stream)
    if opcode == Opcode.STATISTICS:
        return Statistics.read(stream)
    return None


def _parse(opcode, body):
    """(record, records inside it or None); raises on a damaged record (a chunk's CRC)."""
    record = _read_body(opcode, body)
    inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else None
    return record, inner


def _next_chunk(fh, start, size):
    """(offset, record, inner) of the first intact chunk at or after ``start``, or None:
    where to resume after a record whose own length field is damaged."""
    fh.seek(start)
    data = fh.read()
    i = data.find(bytes([Opcode.CHUNK]))
    while i >= 0:
        if i + 9 + 36 <= len(data):
            length = struct.unpack_from('<Q', data, i + 1)[0]
            # a chunk's own framing must agree before it is parsed (and its body copied):
            # times, size and CRC (28 bytes), a short compression name, then the records
            b = i + 9
            cl = struct.unpack_from('<I', data, b + 28)[0]
            rl = (struct.unpack_from('<Q', data, b + 32 + cl)[0]
                  if cl <= 16 and b + 40 + cl <= len(data) else -1)
            if i + 9 + length <= len(data) and rl == length - 40 - cl:
                try:
                    rec, inner = _parse(Opcode.CHUNK, data[i + 9:i + 9 + length])
                    return start + i, rec, inner, length
                except Exception:  # noqa: BLE001 - not a chunk here, look further
                    pass
        i = data.find(bytes([Opcode.CHUNK]), i + 1)
    return None


def scan_records(path, result=None):
    """Yield Schema/Channel/Message/Metadata records in file order, tolerating a
    truncated tail and damaged records: a record that does not parse (a chunk whose CRC
    fails) is skipped and listed in ``result.damaged``, and scanning goes on after it
    (after the next intact chunk when its length field itself is damaged). Fills
    ``result`` (a ScanResult) as it goes."""
    result = result if result is not None else ScanResult()
    size = os.path.getsize(path)
    with open(path, 'rb') as fh:
        if fh.read(8) != MAGIC:
            raise BagError(f'{path}: not an MCAP file')
        pos = 8
        while True:
            fh.seek(pos)
            head = fh.read(9)
            if len(head) < 9:
                result.truncated_at = pos
                return
            opcode, length = struct.unpack('<BQ', head)
            record = inner = None
            fits = pos + 9 + length <= size
            if fits:
                body = fh.read(length)
                try:
                    record, inner = _parse(opcode, body)
                except Exception as exc:  # noqa: BLE001 - a damaged record: skip it
                    result.damaged.append((pos, f'{type(exc).__name__}: {exc}'))
                    pos += 9 + length
                    continue
            if not fits:
                # the length runs past the end: a cut tail, or a damaged length field
                found = _next_chunk(fh, pos + 1, size)
                if found is None:
                    result.truncated_at = pos
                    return
                result.damaged.append((pos, 'record length damaged'))
                pos, record, inner, length = found
            pos += 9 + length
            if isinstance(record, Footer):
                result.complete = True
                return
            records = inner if inner is not None else [record]
            if inner is not None:
                result.chunks += 1
            for rec in records:
                if isinstance(rec, Header):
                    result.header = rec
                elif isinstance(rec, Schema):
                    result.schemas[rec.id] = rec
                    yield rec
                elif isinstance(rec, Channel):
                    result.channels[rec.id] = rec
                    yield rec
                elif isinstance(rec, Message):
                    yield rec
                elif isinstance(rec, Metadata):
                    result.metadata.append(rec)
                    yield rec


def _has_summary(path):
    try:
        with open(path, 'rb') as fh:
            summary = make_reader(fh).get_summary()
        return summary
    except (McapError, struct.error, ValueError, OSError, EOFError):
        return None
    except Exception:
        return None


# -------------------------------------------------------------------- reader

def _yaml_metadata_file(folder):
    """(inner mapping or None, problem or None) of a folder's metadata.yaml. A file that
    does not parse or has fields of the wrong type is ignored (the caller reads the .mcap
    files in the folder) with a problem to report."""
    p = Path(folder) / 'metadata.yaml'
    if not p.is_file():
        return None, None
    try:
        data = yaml.safe_load(p.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        return None, f'does not parse ({str(exc).splitlines()[0]})'
    bad = metadata_mod.problem(data)
    if bad:
        return None, bad
    return data.get('rosbag2_bagfile_information', data), None


class BagReader:
    """A bag folder (metadata.yaml + .mcap files) or a bare .mcap file."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.exists():
            raise BagError(f'{self.path} does not exist')
        if self.path.is_dir():
            self.folder = self.path
            self.yaml_metadata, self.metadata_problem = _yaml_metadata_file(self.path)
            if self.metadata_problem:
                warnings.warn(f'{self.path}/metadata.yaml ignored: {self.metadata_problem}; '
                              'reading the .mcap files in the folder '
                              '(pendubot bag reindex writes a new one)',
                              RuntimeWarning, stacklevel=2)
            files = []
            self.missing_files = []
            if self.yaml_metadata:
                for rel in self.yaml_metadata.get('relative_file_paths') or []:
                    cand = self._inside(rel)
                    if not cand.is_file():
                        cand = self.path / Path(rel).name   # old bags store bag/bag_0.mcap
                    if cand.is_file() and cand not in files:
                        files.append(cand)
                    elif not cand.is_file():
                        self.missing_files.append(str(rel))
                if self.missing_files:
                    warnings.warn(f'{self.path}: metadata.yaml lists {len(self.missing_files)} '
                                  f'file(s) that are missing: {", ".join(self.missing_files)}',
                                  RuntimeWarning, stacklevel=2)
            if not files:
                files = sorted(self.path.glob('*.mcap'))
            if not files:
                raise BagError(f'{self.path}: no .mcap files')
            self.files = files
        else:
            self.folder = self.path.parent
            self.yaml_metadata = self.metadata_problem = None
            self.missing_files = []
            self.files = [self.path]
        self._summaries = {f: _has_summary(f) for f in self.files}
        self._topics = None
        self._scan_stats = None

    def _inside(self, rel) -> Path:
        """A metadata.yaml file entry as a path in the bag folder; BagError for one that
        would leave it (absolute, ``..``, a symlink out)."""
        rel_s = str(rel)
        cand = (self.path / rel_s).resolve()
        root = self.path.resolve()
        if Path(rel_s).is_absolute() or not cand.is_relative_to(root):
            raise BagError(f'{self.path}: metadata.yaml relative_file_paths entry {rel_s!r} '
                           'points outside the bag folder; refused')
        return self.path / rel_s

    # ---- per-file iteration of raw records -------------------------------
    def _iter_file(self, path, topics=None):
        """Yield (channel, schema, message) for one file."""
        summary = self._summaries.get(path)
        seen = set()
        if summary is not None:
            try:
                with open(path, 'rb') as fh:
                    reader = make_reader(fh, validate_crcs=True)
                    for sch, ch, msg in reader.iter_messages(topics=topics, log_time_order=True):
                        seen.add((msg.channel_id, msg.sequence, msg.log_time))
                        yield ch, sch, msg
                return
            except Exception as exc:  # noqa: BLE001 - a damaged chunk: scan the file instead
                warnings.warn(f'{path}: {type(exc).__name__}: {exc}; reading it record by '
                              'record, damaged chunks skipped', RuntimeWarning, stacklevel=2)
        res = ScanResult()
        for rec in scan_records(path, res):
            if isinstance(rec, Message):
                ch = res.channels.get(rec.channel_id)
                if ch is None:
                    continue
                if topics is not None and ch.topic not in topics:
                    continue
                if seen and (rec.channel_id, rec.sequence, rec.log_time) in seen:
                    continue
                yield ch, res.schemas.get(ch.schema_id), rec
        if res.damaged:
            warnings.warn(f'{path}: {len(res.damaged)} damaged record(s) skipped (first at byte '
                          f'{res.damaged[0][0]}: {res.damaged[0][1]})', RuntimeWarning, stacklevel=2)

    @property
    def complete(self):
        """True when every file has a summary (was closed properly)."""
        return all(s is not None for s in self._summaries.values())

    def raw_messages(self, topics=None):
        """Yield RawMessage in (per file) log-time order."""
        if topics is not None:
            topics = list(topics)
        for f in self.files:
            for ch, sch, msg in self._iter_file(f, topics):
                yield RawMessage(ch.topic, sch.name if sch else '', msg.log_time,
                                 msg.publish_time, msg.data)

    # ---- topics / statistics ----------------------------------------------
    def _collect(self):
        """Channels, schemas, counts and times over all files."""
        topics = {}
        counts = {}
        start = end = None
        total = 0
        truncated = False
        rosbag2_meta = None

        def add_channel(ch, sch):
            if ch.topic in topics:
                return
            md = dict(ch.metadata or {})
            topics[ch.topic] = dict(
                name=ch.topic, type_name=sch.name if sch else '',
                serialization_format=ch.message_encoding,
                offered_qos_profiles=qos_mod.parse(md.get('offered_qos_profiles')),
                type_hash=md.get('topic_type_hash', ''), channel_metadata=md,
                schema_text=(sch.data.decode('utf-8', 'replace') if sch else ''))

        for f in self.files:
            summary = self._summaries[f]
            if summary is not None:
                for ch in summary.channels.values():
                    add_channel(ch, summary.schemas.get(ch.schema_id))
                st = summary.statistics
                if st is not None:
                    for cid, n in st.channel_message_counts.items():
                        ch = summary.channels.get(cid)
                        if ch is not None:
                            counts[ch.topic] = counts.get(ch.topic, 0) + n
                    total += st.message_count
                    if st.message_count:
                        start = st.message_start_time if start is None else min(
                            start, st.message_start_time)
                        end = st.message_end_time if end is None else max(
                            end, st.message_end_time)
                    try:
                        with open(f, 'rb') as fh:
                            for md in make_reader(fh).iter_metadata():
                                if md.name == 'rosbag2':
                                    rosbag2_meta = md.metadata.get('serialized_metadata')
                    except Exception:
                        pass
                    continue
            res = ScanResult()
            for rec in scan_records(f, res):
                if isinstance(rec, Channel):
                    add_channel(rec, res.schemas.get(rec.schema_id))
                elif isinstance(rec, Message):
                    ch = res.channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    counts[ch.topic] = counts.get(ch.topic, 0) + 1
                    total += 1
                    start = rec.log_time if start is None else min(start, rec.log_time)
                    end = rec.log_time if end is None else max(end, rec.log_time)
                elif isinstance(rec, Metadata) and rec.name == 'rosbag2':
                    rosbag2_meta = rec.metadata.get('serialized_metadata')
            if not res.complete:
                truncated = True

        # topics only known from metadata.yaml (e.g. zero messages, no channel)
        meta = self.yaml_metadata
        if meta is None and rosbag2_meta:
            try:
                meta = yaml.safe_load(rosbag2_meta)
            except yaml.YAMLError:
                meta = None
            if metadata_mod.problem(meta):
                meta = None   # the file's own rosbag2 record is an index too; the records rule
        for entry in (meta or {}).get('topics_with_message_count') or []:
            tm = entry.get('topic_metadata') or {}
            name = tm.get('name')
            if name and name not in topics:
                topics[name] = dict(
                    name=name, type_name=tm.get('type', ''),
                    serialization_format=tm.get('serialization_format', 'cdr'),
                    offered_qos_profiles=qos_mod.parse(tm.get('offered_qos_profiles')),
                    type_hash=tm.get('type_description_hash', ''), channel_metadata={},
                    schema_text='')
        self._topics = {n: TopicInfo(message_count=counts.get(n, 0), **t)
                        for n, t in sorted(topics.items())}
        self._scan_stats = dict(start_ns=start, end_ns=end, message_count=total,
                                truncated=truncated, rosbag2_metadata=rosbag2_meta,
                                metadata=meta)

    def topics(self):
        """dict name -> TopicInfo."""
        if self._topics is None:
            self._collect()
        return dict(self._topics)

    def stats(self):
        """dict start_ns, end_ns, message_count, truncated, metadata."""
        if self._scan_stats is None:
            self._collect()
        return dict(self._scan_stats)


# ------------------------------------------------------------ convenience API

def read_raw(bag, topics=None):
    """Yield RawMessage(topic, type_name, log_time_ns, publish_time_ns, data)."""
    yield from BagReader(bag).raw_messages(topics)


def read_messages(bag, topics=None, on_missing_type='warn'):
    """Yield (topic, type_name, log_time_ns, publish_time_ns, msg) with msg deserialized
    into the installed Python class; ``bag``: a path or an open BagReader. Topics whose type
    is not installed are skipped with a warning (on_missing_type='warn'), silently
    ('skip'), or raise ('raise')."""
    from rclpy.serialization import deserialize_message
    reader = bag if isinstance(bag, BagReader) else BagReader(bag)
    missing = set()
    classes = {}
    for raw in reader.raw_messages(topics):
        cls = classes.get(raw.type_name)
        if cls is None and raw.type_name not in missing:
            try:
                cls = schema_mod.message_class(raw.type_name)
                classes[raw.type_name] = cls
            except (schema_mod.TypeNotFound, ValueError):
                if on_missing_type == 'raise':
                    raise
                missing.add(raw.type_name)
                if on_missing_type == 'warn':
                    warnings.warn(f'{raw.topic}: type {raw.type_name} is not installed; '
                                  'skipping its messages', RuntimeWarning, stacklevel=2)
        if cls is None:
            continue
        yield (raw.topic, raw.type_name, raw.log_time_ns, raw.publish_time_ns,
               deserialize_message(raw.data, cls))


def _flatten(msg, prefix, out):
    fields = msg.get_fields_and_field_types()
    for name, ftype in fields.items():
        value = getattr(msg, name)
        key = f'{prefix}{name}'
        if hasattr(value, 'get_fields_and_field_types'):
            if ftype == 'builtin_interfaces/Time' or ftype == 'builtin_interfaces/Duration':
                out[key] = value.sec + value.nanosec * 1e-9
            else:
                _flatten(value, key + '.', out)
        elif isinstance(value, (bool, int, float)):
            out[key] = value
        elif isinstance(value, str):
            out[key] = value
        else:
            try:
                seq = list(value)
            except TypeError:
                continue
            if seq and not isinstance(seq[0], (bool, int, float, str)):
                continue
            out[key] = seq


def read_arrays(bag, topic):
    """Columns of one topic as numpy arrays: 't' (log time, s), 'publish_t' (s) and
    every scalar / numeric-sequence field flattened with dotted names (header stamps
    in seconds). Sequences of equal length become 2-D arrays (n_msgs x len)."""
    import numpy as np
    cols = {'t': [], 'publish_t': []}
    rows = 0
    for _, _, log_ns, pub_ns, msg in read_messages(bag, [topic]):
        flat = {}
        _flatten(msg, '', flat)
        cols['t'].append(log_ns * 1e-9)
        cols['publish_t'].append(pub_ns * 1e-9)
        for k, v in flat.items():
            cols.setdefault(k, [None] * rows).append(v)
        rows += 1
        for v in cols.values():
            if len(v) < rows:
                v.append(None)
    out = {}
    for k, v in cols.items():
        try:
            arr = np.asarray(v)
            if arr.dtype == object:
                arr = np.asarray(v, dtype=object)
        except ValueError:
            arr = np.asarray(v, dtype=object)
        out[k] = arr
    return out


# ------------------------------------------------------------------- reindex

class ReindexResult(int):
    """The number of messages kept, with ``backups`` (path of each original, kept beside
    it) and ``damaged`` ((file, byte offset, why) of each record skipped)."""

    def __new__(cls, kept, backups, damaged):
        self = super().__new__(cls, kept)
        self.backups, self.damaged = list(backups), list(damaged)
        return self


def _backup_name(f: Path) -> Path:
    cand = f.with_name(f.name + '.orig')
    k = 1
    while cand.exists():
        cand = f.with_name(f'{f.name}.orig.{k}')
        k += 1
    return cand


def reindex(path, compression=None):
    """Rewrite the .mcap file(s) of a bag (folder or bare file) with a complete summary,
    the rosbag2 metadata record and (for folders) metadata.yaml. Keeps every intact chunk
    and record, skips only the damaged ones (``ReindexResult.damaged``) and a cut tail. The
    original of each rewritten file is kept beside it (``<file>.orig``, ``ReindexResult.
    backups``); a file with no intact message is left as it is (BagError), and a failed
    rewrite leaves no temporary file. Returns the number of messages kept."""
    from .writer import BagWriter, build_metadata, write_metadata_yaml
    reader = BagReader(path)
    files_meta = []
    topic_counts = {}
    topic_info = {}
    kept_total = 0
    rewritten = []
    damaged = []
    for f in reader.files:
        tmp = f.with_name(f.name + '.reindex.tmp')
        res = ScanResult()
        try:
            writer = BagWriter(tmp, compression=compression, bare_file=True, max_chunk_age=None,
                               chunk_size=1024 * 1024)
            start = end = None
            count = 0
            for rec in scan_records(f, res):
                if isinstance(rec, Channel):
                    sch = res.schemas.get(rec.schema_id)
                    type_name = sch.name if sch else ''
                    writer.add_topic(rec.topic, type_name,
                                     offered_qos_profiles=rec.metadata.get('offered_qos_profiles'),
                                     schema_text=sch.data.decode('utf-8') if sch else '',
                                     type_hash=rec.metadata.get('topic_type_hash', ''),
                                     serialization_format=rec.message_encoding,
                                     channel_metadata=rec.metadata)
                    topic_info.setdefault(rec.topic, writer.topics[rec.topic])
                elif isinstance(rec, Message):
                    ch = res.channels.get(rec.channel_id)
                    if ch is None:
                        continue
                    writer.write(ch.topic, rec.data, rec.log_time, rec.publish_time, rec.sequence)
                    count += 1
                    topic_counts[ch.topic] = topic_counts.get(ch.topic, 0) + 1
                    start = rec.log_time if start is None else min(start, rec.log_time)
                    end = rec.log_time if end is None else max(end, rec.log_time)
            damaged += [(str(f), off, why) for off, why in res.damaged]
            if count == 0 and (res.damaged or res.truncated_at is not None):
                raise BagError(f'{f}: no intact message found'
                               + (f' ({len(res.damaged)} damaged record(s))' if res.damaged else '')
                               + '; the file is left as it is')
            files_meta.append({'path': f.name, 'start_ns': start or 0, 'end_ns': end or 0,
                               'count': count})
            kept_total += count
            topics = [dict(t, message_count=topic_counts.get(n, 0))
                      for n, t in sorted(topic_info.items())]
            writer.close(bag_metadata=build_metadata(files_meta, topics))
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        backup = _backup_name(f)
        os.replace(f, backup)
        os.replace(tmp, f)
        rewritten.append(str(backup))
    if reader.path.is_dir():
        topics = [dict(t, message_count=topic_counts.get(n, 0))
                  for n, t in sorted(topic_info.items())]
        old = (reader.yaml_metadata or {}).get('topics_with_message_count') or []
        if topics or not old:  # a header-only bag keeps the topic list it had
            write_metadata_yaml(reader.path, build_metadata(files_meta, topics))
    return ReindexResult(kept_total, rewritten, damaged)
