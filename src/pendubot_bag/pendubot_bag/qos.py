"""QoS profiles <-> rosbag2 ``offered_qos_profiles`` YAML.

Two encodings exist in the wild:
* metadata version 9 (Jazzy): policy names (``keep_last``, ``reliable`` ...),
  infinite durations as ``sec: 9223372036, nsec: 854775807``;
* older bags (metadata <= 8): the rmw integer enums (history 3 = unknown ...), and
  infinite durations as ``sec: 9223372036, nsec: 854775807`` or, older still,
  ``sec: 2147483647, nsec: 4294967295``.

Parsing accepts both, as a YAML string (MCAP channel metadata, old metadata.yaml)
or an already-parsed list (metadata.yaml v9). Writing produces the v9 form.
Only this module's ``to_rclpy``/``adapt_*`` helpers import rclpy.
"""

import yaml

INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807
INFINITE_NS = 9223372036854775807
_OLD_INFINITE = (2147483647, 4294967295)

# rmw enum values (identical to rclpy's enums)
HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
               4: 'best_available'}
DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
              4: 'best_available'}
LIVELINESS = {0: 'system_default', 1: 'automatic', 2: 'manual_by_node', 3: 'manual_by_topic',
              4: 'unknown', 5: 'best_available'}
_TABLES = {'history': HISTORY, 'reliability': RELIABILITY, 'durability': DURABILITY,
           'liveliness': LIVELINESS}
_DURATIONS = ('deadline', 'lifespan', 'liveliness_lease_duration')


def _policy_name(kind, value):
    table = _TABLES[kind]
    if isinstance(value, str):
        v = value.strip().lower()
        if v.isdigit():
            return table.get(int(v), 'unknown')
        return v
    if value is None:
        return 'system_default'
    return table.get(int(value), 'unknown')


def _policy_int(kind, name):
    for k, v in _TABLES[kind].items():
        if v == name:
            return k
    return 0


def _duration_ns(value):
    if value is None:
        return 0
    if isinstance(value, (int, float)):
        return int(value)
    sec = int(value.get('sec', 0))
    nsec = int(value.get('nsec', 0))
    if (sec, nsec) in ((INFINITE_SEC, INFINITE_NSEC), _OLD_INFINITE) or sec >= INFINITE_SEC:
        return INFINITE_NS
    return sec * 1_000_000_000 + nsec


def _duration_map(ns):
    ns = int(ns)
    if ns >= INFINITE_NS:
        return {'sec': INFINITE_SEC, 'nsec': INFINITE_NSEC}
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def normalize(profile):
    """One QoS map (any encoding) -> canonical dict with names and ns durations."""
    profile = profile or {}
    out = {
        'history': _policy_name('history', profile.get('history')),
        'depth': int(profile.get('depth', 0) or 0),
        'reliability': _policy_name('reliability', profile.get('reliability')),
        'durability': _policy_name('durability', profile.get('durability')),
        'liveliness': _policy_name('liveliness', profile.get('liveliness')),
        'avoid_ros_namespace_conventions': bool(profile.get('avoid_ros_namespace_conventions',
                                                            False)),
    }
    for key in _DURATIONS:
        out[key + '_ns'] = _duration_ns(profile.get(key))
    return out


def parse(value):
    """offered_qos_profiles (YAML string, list, or None/'') -> list of canonical dicts."""
    if value is None:
        return []
    if isinstance(value, str):
        if not value.strip():
            return []
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError:
            return []
    if isinstance(value, dict):
        value = [value]
    if not isinstance(value, list):
        return []
    return [normalize(p) for p in value if isinstance(p, dict)]


def to_v9_map(canonical):
    """Canonical dict -> v9 YAML map (key order as rosbag2 writes it)."""
    c = canonical
    return {
        'history': c['history'],
        'depth': c['depth'],
        'reliability': c['reliability'],
        'durability': c['durability'],
        'deadline': _duration_map(c['deadline_ns']),
        'lifespan': _duration_map(c['lifespan_ns']),
        'liveliness': c['liveliness'],
        'liveliness_lease_duration': _duration_map(c['liveliness_lease_duration_ns']),
        'avoid_ros_namespace_conventions': c['avoid_ros_namespace_conventions'],
    }


def to_v9_list(profiles):
    """List of canonical dicts (or any parseable value) -> list of v9 maps."""
    if not isinstance(profiles, list) or (profiles and 'deadline_ns' not in profiles[0]):
        profiles = parse(profiles)
    return [to_v9_map(p) for p in profiles]


def dump(profiles):
    """v9 YAML string, as stored in MCAP channel metadata."""
    lst = to_v9_list(profiles)
    if not lst:
        return ''
    return yaml.safe_dump(lst, sort_keys=False, default_flow_style=False).rstrip('\n')


# ---------------------------------------------------------------- rclpy side

def from_rclpy(profile):
    """rclpy QoSProfile -> canonical dict."""
    def ns(d):
        n = d.nanoseconds
        return INFINITE_NS if n >= INFINITE_NS or n < 0 else n
    return {
        'history': HISTORY.get(int(profile.history), 'unknown'),
        'depth': int(profile.depth),
        'reliability': RELIABILITY.get(int(profile.reliability), 'unknown'),
        'durability': DURABILITY.get(int(profile.durability), 'unknown'),
        'liveliness': LIVELINESS.get(int(profile.liveliness), 'unknown'),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
        'deadline_ns': ns(profile.deadline),
        'lifespan_ns': ns(profile.lifespan),
        'liveliness_lease_duration_ns': ns(profile.liveliness_lease_duration),
    }


def _rclpy_duration(ns):
    from rclpy.duration import Duration, Infinite
    if ns >= INFINITE_NS:
        return Infinite
    return Duration(nanoseconds=int(ns))


def adapt_for_subscription(offered, depth=1000):
    """QoS to subscribe to publishers offering ``offered`` (canonical dicts).

    Like rosbag2: reliable only if every publisher is reliable, transient_local only if
    every publisher is; keep_last with a deep queue so bursts are not dropped.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    reliable = bool(offered) and all(p['reliability'] == 'reliable' for p in offered)
    transient = bool(offered) and all(p['durability'] == 'transient_local' for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient
                    else DurabilityPolicy.VOLATILE))


def adapt_for_playback(offered, depth=100):
    """Publisher QoS for replaying a topic recorded with ``offered`` profiles.

    Uses the recorded profile when all publishers agreed on reliability/durability,
    otherwise falls back to reliable + volatile; history is keep_last(depth or recorded
    depth); deadline/lifespan/liveliness durations are copied when uniform.
    """
    from rclpy.qos import (DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile,
                           ReliabilityPolicy)
    if not offered:
        return QoSProfile(depth=depth)
    first = offered[0]
    rel = {p['reliability'] for p in offered}
    dur = {p['durability'] for p in offered}
    reliability = (ReliabilityPolicy.BEST_EFFORT if rel == {'best_effort'}
                   else ReliabilityPolicy.RELIABLE)
    durability = (DurabilityPolicy.TRANSIENT_LOCAL if dur == {'transient_local'}
                  else DurabilityPolicy.VOLATILE)
    kwargs = dict(history=HistoryPolicy.KEEP_LAST,
                  depth=max(depth, first['depth'] if first['history'] == 'keep_last' else 0),
                  reliability=reliability, durability=durability)
    if all(p == first for p in offered):
        lifespan = first['lifespan_ns']
        if 0 < lifespan < INFINITE_NS:
            kwargs['lifespan'] = _rclpy_duration(lifespan)
        if first['liveliness'] in ('automatic', 'manual_by_topic'):
            kwargs['liveliness'] = (LivelinessPolicy.AUTOMATIC if first['liveliness'] ==
                                    'automatic' else LivelinessPolicy.MANUAL_BY_TOPIC)
    return QoSProfile(**kwargs)
