"""``bag_player``: replay a bag (ours or rosbag2's) with its original timing.

* publishes the stored CDR bytes as they are (no deserialization);
* message times are the log (receive) times, scaled by ``--rate``;
* publisher QoS from the recorded ``offered_qos_profiles``;
* ``--clock [HZ]`` publishes rosgraph_msgs/Clock on /clock with the bag time
  (HZ=0: one clock message before every message);
* channels whose type is not installed, or not ``cdr``, are skipped with a warning;
* before exiting, waits up to ``--wait-for-all-acked`` ms (default 1000) until every
  subscriber of a reliable topic has acknowledged every message: a DDS writer destroyed
  right after its last write takes that message's repair with it. rosbag2's option of the
  same name defaults to off; here it defaults to a bounded wait, 0 = forever, -1 = off.
"""

import argparse
import json
import signal
import sys
import time

from . import qos as qos_mod
from . import schema as schema_mod
from .reader import BagReader


class BagPlayer:
    def __init__(self, bag, rate=1.0, topics=None, clock_hz=None, loop=False,
                 start_offset=0.0, delay=0.0, wait_for=(), wait_timeout=30.0,
                 wait_acked_ms=1000, node_name='bag_player', log=None):
        if rate <= 0:
            raise ValueError('rate must be > 0')
        self.reader = BagReader(bag)
        self.rate = rate
        self.topics_filter = list(topics) if topics else None
        self.clock_hz = clock_hz
        self.loop = loop
        self.start_offset = start_offset
        self.delay = delay
        self.wait_for = list(wait_for or [])
        self.wait_timeout = wait_timeout
        self.wait_acked_ms = wait_acked_ms
        self.node_name = node_name
        self.log = log or (lambda text: print(f'[bag_player] {text}', file=sys.stderr,
                                              flush=True))
        self.published = {}
        self.skipped = {}
        self.clock_published = 0
        self._stop = False
        self._reported = False

    def stop(self, *_):
        self._stop = True

    def _make_publishers(self, node):
        pubs = {}
        for name, info in self.reader.topics().items():
            if self.topics_filter is not None and name not in self.topics_filter:
                continue
            if info.serialization_format != 'cdr':
                self.log(f'WARNING: skipping {name}: serialization format '
                         f'{info.serialization_format!r} is not cdr')
                self.skipped[name] = 'format'
                continue
            try:
                cls = schema_mod.message_class(info.type_name)
            except (schema_mod.TypeNotFound, ValueError):
                self.log(f'WARNING: skipping {name}: type {info.type_name!r} is not installed')
                self.skipped[name] = 'type'
                continue
            qos = qos_mod.adapt_for_playback(info.offered_qos_profiles)
            pubs[name] = node.create_publisher(cls, name, qos)
            self.published[name] = 0
        return pubs

    def _sleep_until(self, target, clock_pub, to_bag_ns):
        """Sleep until monotonic ``target``, publishing /clock at clock_hz meanwhile."""
        while not self._stop:
            now = time.monotonic()
            if clock_pub is not None and self.clock_hz:
                if now >= self._next_clock:
                    self._publish_clock(clock_pub, to_bag_ns(now))
                    self._next_clock = max(self._next_clock + 1.0 / self.clock_hz, now)
                wake = min(target, self._next_clock)
            else:
                wake = target
            if now >= target:
                return
            time.sleep(min(max(wake - now, 0.0), 0.05))

    def _wait_for_subscribers(self, pubs):
        missing = [t for t in self.wait_for if t not in pubs]
        if missing:
            self.log(f'WARNING: --wait-for topics not played: {missing}')
        waiting = [pubs[t] for t in self.wait_for if t in pubs]
        deadline = time.monotonic() + self.wait_timeout
        while not self._stop and time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in waiting):
                return True
            time.sleep(0.02)
        self.log(f'WARNING: no subscriber on some of {self.wait_for} '
                 f'after {self.wait_timeout} s; playing anyway')
        return False

    def _publish_clock(self, pub, bag_ns):
        from rosgraph_msgs.msg import Clock
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
        pub.publish(msg)
        self.clock_published += 1

    def run(self, install_signal_handlers=True, on_report=None):
        """Play; returns the report. ``on_report(report)`` is called with it once playing
        is over and BEFORE the node is destroyed, which is then done under
        ``pendubot_common.destroy_under_deadline`` (the process exits if it hangs)."""
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from pendubot_common.spin import participant_scope
        own = False
        with participant_scope():  # the graph's transport and discovery (spin.run_node)
            if not rclpy.ok():
                rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
                own = True
            node = rclpy.create_node(self.node_name, enable_rosout=False,
                                     start_parameter_services=False)
        if install_signal_handlers:
            signal.signal(signal.SIGINT, self.stop)
            signal.signal(signal.SIGTERM, self.stop)
        try:
            pubs = self._make_publishers(node)
            clock_pub = None
            if self.clock_hz is not None:
                from rosgraph_msgs.msg import Clock
                clock_pub = node.create_publisher(
                    Clock, '/clock', QoSProfile(depth=10,
                                                reliability=ReliabilityPolicy.RELIABLE))
            stats = self.reader.stats()
            if stats['start_ns'] is None or not pubs:
                self.log('nothing to play')
                return self._done(on_report)
            if self.wait_for:
                self._wait_for_subscribers(dict(pubs, **({'/clock': clock_pub}
                                                         if clock_pub else {})))
            if self.delay > 0:
                t = time.monotonic() + self.delay
                while not self._stop and time.monotonic() < t:
                    time.sleep(0.02)
            bag_start = stats['start_ns'] + int(self.start_offset * 1e9)
            wanted = list(pubs)
            while not self._stop:
                self._play_once(pubs, clock_pub, bag_start, wanted)
                if not self.loop:
                    break
            self._wait_acked(pubs, clock_pub)
            return self._done(on_report)
        finally:
            from pendubot_common import destroy_under_deadline
            destroy_under_deadline(node, 0 if self._reported else 1, 'bag_player', shutdown=own)

    def _done(self, on_report):
        report = self.report()
        if on_report is not None:
            on_report(report)
        self._reported = True
        return report

    def _wait_acked(self, pubs, clock_pub):
        if self.wait_acked_ms < 0:
            return
        from rclpy.duration import Duration
        timeout = (Duration(seconds=-1) if self.wait_acked_ms == 0
                   else Duration(nanoseconds=int(self.wait_acked_ms * 1e6)))
        for name, pub in list(pubs.items()) + ([('/clock', clock_pub)] if clock_pub else []):
            if not pub.wait_for_all_acked(timeout):
                self.log(f'WARNING: {name}: not every message acknowledged within '
                         f'{self.wait_acked_ms} ms')

    def _play_once(self, pubs, clock_pub, bag_start, wanted):
        t0 = time.monotonic()
        self._next_clock = t0

        def to_bag_ns(mono):
            return bag_start + int((mono - t0) * self.rate * 1e9)

        for raw in self.reader.raw_messages(wanted):
            if self._stop:
                return
            if raw.log_time_ns < bag_start:
                continue
            target = t0 + (raw.log_time_ns - bag_start) / 1e9 / self.rate
            self._sleep_until(target, clock_pub, to_bag_ns)
            if self._stop:
                return
            if clock_pub is not None and not self.clock_hz:
                self._publish_clock(clock_pub, raw.log_time_ns)
            pubs[raw.topic].publish(raw.data)
            self.published[raw.topic] += 1

    def report(self):
        return {'published': sum(self.published.values()), 'topics': dict(self.published),
                'skipped': dict(self.skipped), 'clock': self.clock_published}


def add_arguments(parser):
    parser.add_argument('bag', help='bag folder or .mcap file')
    parser.add_argument('-r', '--rate', type=float, default=1.0)
    parser.add_argument('--clock', nargs='?', type=float, const=100.0, default=None,
                        metavar='HZ', help='publish /clock (default 100 Hz; 0 = per message)')
    parser.add_argument('--topics', nargs='+', default=None)
    parser.add_argument('-l', '--loop', action='store_true')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S')
    parser.add_argument('-d', '--delay', type=float, default=0.0, metavar='S',
                        help='wait S seconds after creating publishers (discovery)')
    parser.add_argument('--wait-for', nargs='+', default=[], metavar='TOPIC',
                        help='before playing, wait until each TOPIC has a subscriber')
    parser.add_argument('--wait-timeout', type=float, default=30.0, metavar='S')
    parser.add_argument('--wait-for-all-acked', type=int, default=1000, metavar='MS',
                        help='before exiting, wait up to MS ms until reliable subscribers '
                             'acknowledged every message (0 = forever, -1 = do not wait)')


def run_from_args(args):
    player = BagPlayer(args.bag, rate=args.rate, topics=args.topics, clock_hz=args.clock,
                       loop=args.loop, start_offset=args.start_offset, delay=args.delay,
                       wait_for=args.wait_for, wait_timeout=args.wait_timeout,
                       wait_acked_ms=args.wait_for_all_acked)
    player.run(on_report=lambda report: print(json.dumps(report), flush=True))
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog='pendubot bag play')
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
