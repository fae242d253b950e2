"""``pendubot bag info``: a summary in the style of ``ros2 bag info``."""

import time
from pathlib import Path

from .reader import BagReader


def _size(n):
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if n < 1024 or unit == 'GiB':
            return f'{n:.1f} {unit}' if unit != 'B' else f'{n} B'
        n /= 1024.0
    return f'{n:.1f} GiB'


def _stamp(ns):
    sec, nsec = divmod(int(ns), 1_000_000_000)
    human = time.strftime('%b %d %Y %H:%M:%S', time.localtime(sec))
    return f'{human}.{nsec:09d} ({sec}.{nsec:09d})'


def bag_info(path):
    """Dict describing a bag (used by format_info and tests)."""
    reader = BagReader(path)
    stats = reader.stats()
    topics = reader.topics()
    meta = stats.get('metadata') or {}
    start, end = stats['start_ns'], stats['end_ns']
    return {
        'path': str(Path(path)),
        'files': [str(f.name) for f in reader.files],
        'missing_files': list(reader.missing_files),
        'metadata_problem': reader.metadata_problem,
        'size': sum(f.stat().st_size for f in reader.files),
        'storage_id': meta.get('storage_identifier', 'mcap'),
        'ros_distro': meta.get('ros_distro', ''),
        'metadata_version': meta.get('version'),
        'complete': reader.complete,
        'truncated': stats['truncated'],
        'start_ns': start,
        'end_ns': end,
        'duration_ns': (end - start) if start is not None else 0,
        'message_count': stats['message_count'],
        'topics': [
            {'name': t.name, 'type': t.type_name, 'count': t.message_count,
             'serialization_format': t.serialization_format,
             'type_hash': t.type_hash,
             'qos': t.offered_qos_profiles}
            for t in topics.values()
        ],
    }


def format_info(info):
    lines = []
    label = '{:<19}{}'
    lines.append(label.format('Files:', info['files'][0] if info['files'] else ''))
    for f in info['files'][1:]:
        lines.append(label.format('', f))
    for f in info.get('missing_files') or []:
        lines.append(label.format('Missing:', f'{f} (listed in metadata.yaml, not in the folder)'))
    if info.get('metadata_problem'):
        lines.append(label.format('Metadata:', f"metadata.yaml ignored: {info['metadata_problem']} "
                                  '(run `pendubot bag reindex`)'))
    lines.append(label.format('Bag size:', _size(info['size'])))
    lines.append(label.format('Storage id:', info['storage_id']))
    if info['ros_distro']:
        lines.append(label.format('ROS Distro:', info['ros_distro']))
    if info['metadata_version'] is not None:
        lines.append(label.format('Metadata version:', info['metadata_version']))
    if not info['complete']:
        state = ('truncated (no summary; run `pendubot bag reindex`)' if info['truncated']
                 else 'no summary')
        lines.append(label.format('State:', state))
    lines.append(label.format('Duration:', f"{info['duration_ns'] / 1e9:.9f}s"))
    if info['start_ns'] is not None:
        lines.append(label.format('Start:', _stamp(info['start_ns'])))
        lines.append(label.format('End:', _stamp(info['end_ns'])))
    lines.append(label.format('Messages:', info['message_count']))
    first = True
    for t in info['topics']:
        text = (f"Topic: {t['name']} | Type: {t['type']} | Count: {t['count']} | "
                f"Serialization Format: {t['serialization_format']}")
        lines.append(label.format('Topic information:' if first else '', text))
        first = False
    if first:
        lines.append(label.format('Topic information:', ''))
    return '\n'.join(lines)
