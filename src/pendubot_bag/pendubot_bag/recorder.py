"""``bag_recorder``: record topics into a rosbag2-compatible MCAP bag.

* raw (serialized) subscriptions, one per topic, created as soon as the topic is
  discovered (topics given explicitly are waited for; with ``--all`` discovery runs
  periodically and new topics are added while recording);
* subscription QoS adapted from the publishers' offered QoS (reliable / transient
  local only when every publisher offers it), which is also what is stored as
  ``offered_qos_profiles``;
* log_time = receive time (ns, system clock); publish_time = the message's
  ``header.stamp`` when the type starts with a std_msgs/Header, else receive time;
* the executor thread only enqueues; a writer thread does all disk I/O;
* ``--namespace NS`` records one rig of several in a domain: relative topic names resolve
  under /NS, ``--all`` takes only the topics under /NS (not another rig's, nor the global
  /diagnostics), and the recorder's node is /NS/bag_recorder;
* SIGINT / SIGTERM (or --duration) stop the recording and finalise the bag;
  received / written / dropped counts are reported at exit.
"""

import argparse
import json
import queue
import signal
import struct
import sys
import threading
import time
from datetime import datetime

from . import qos as qos_mod
from . import schema as schema_mod
from .writer import BagWriter, available_compressions, default_compression

_STOP = object()


def _header_first(type_name):
    """True if the first field of the type is a std_msgs/Header."""
    try:
        text = schema_mod.msg_text(type_name)
    except (schema_mod.TypeNotFound, ValueError):
        return False
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        if not line:
            continue
        tokens = line.split()
        return tokens[0] in ('std_msgs/Header', 'Header', 'std_msgs/msg/Header')
    return False


def header_stamp_ns(data):
    """header.stamp (ns) of CDR bytes whose first field is a Header, or None."""
    if len(data) < 12:
        return None
    endian = '<' if data[1] & 1 else '>'
    sec, nsec = struct.unpack_from(endian + 'iI', data, 4)
    if nsec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nsec


class BagRecorder:
    """Record topics with rclpy. Use ``run()`` (blocking) or start()/stop()."""

    def __init__(self, output, topics=None, all_topics=False, compression=None,
                 chunk_size=256 * 1024, max_chunk_age=1.0, discovery_period=0.5,
                 queue_size=200_000, depth=1000, exclude=(), node_name='bag_recorder',
                 use_events_executor=True, log=None, namespace=''):
        if not topics and not all_topics:
            raise ValueError('give topics or all_topics=True')
        self.output = output
        self.namespace = '/' + namespace.strip('/') if namespace.strip('/') else ''
        self.wanted = [t if t.startswith('/') else f'{self.namespace}/{t}' for t in topics or []]
        self.all_topics = all_topics
        self.exclude = {t if t.startswith('/') else f'{self.namespace}/{t}' for t in exclude}
        self.depth = depth
        self.discovery_period = discovery_period
        self.log = log or (lambda text: print(f'[bag_recorder] {text}', file=sys.stderr,
                                              flush=True))
        self.writer = BagWriter(output, compression=compression, chunk_size=chunk_size,
                                max_chunk_age=max_chunk_age)
        self.queue = queue.Queue(maxsize=queue_size)
        self.received = {}
        self.written = {}
        self.dropped = {}
        self.write_errors = 0
        self._subs = {}
        self._header_types = {}
        self._stop = False  # set by a signal: a plain flag (spin.run_node: why no lock)
        self._node_name = node_name
        self._use_events_executor = use_events_executor
        self._writer_thread = threading.Thread(target=self._writer_loop, name='bag_writer',
                                               daemon=True)
        self.first_message = threading.Event()

    # ---------------------------------------------------------- writer thread
    def _writer_loop(self):
        w = self.writer
        q = self.queue
        while True:
            try:
                item = q.get(timeout=0.2)
            except queue.Empty:
                w.maybe_flush()
                continue
            if item is _STOP:
                break
            try:
                if item[0] == 'm':
                    _, topic, data, log_ns, pub_ns = item
                    w.write(topic, data, log_ns, pub_ns)
                    self.written[topic] = self.written.get(topic, 0) + 1
                else:
                    _, topic, type_name, profiles = item
                    w.add_topic(topic, type_name, offered_qos_profiles=profiles)
            except Exception as exc:  # keep recording the rest
                self.write_errors += 1
                if self.write_errors < 10:
                    self.log(f'write error: {exc!r}')

    # ------------------------------------------------------------- discovery
    def wants(self, name):
        """Whether a topic of the graph is to be recorded: a named one, or with --all
        every one (under the namespace, when given), never an excluded one."""
        if name in self.exclude:
            return False
        if not self.all_topics:
            return name in self.wanted
        return name.startswith(self.namespace + '/')

    def _discover(self):
        node = self.node
        for name, types in node.get_topic_names_and_types():
            if name in self._subs or not self.wants(name):
                continue
            if not types:
                continue
            type_name = types[0]
            if len(types) > 1:
                self.log(f'{name} has several types {types}; recording {type_name}')
            try:
                cls = schema_mod.message_class(type_name)
            except (schema_mod.TypeNotFound, ValueError):
                if name not in self._skipped:
                    self._skipped.add(name)
                    self.log(f'skipping {name}: type {type_name} is not installed')
                continue
            infos = [i for i in node.get_publishers_info_by_topic(name)
                     if i.node_name != self._node_name]
            if not infos:
                continue  # only subscribers so far: wait for a publisher to learn its QoS
            offered = [qos_mod.from_rclpy(i.qos_profile) for i in infos]
            sub_qos = qos_mod.adapt_for_subscription(offered, depth=self.depth)
            self._header_types[name] = _header_first(type_name)
            self.received[name] = 0
            self.written.setdefault(name, 0)
            self.dropped[name] = 0
            self.queue.put(('t', name, type_name, offered))
            self._subs[name] = node.create_subscription(
                cls, name, self._make_callback(name), sub_qos, raw=True)
            self.log(f'subscribed to {name} [{type_name}] '
                     f'({offered[0]["reliability"]}, {offered[0]["durability"]})')

    def _make_callback(self, topic):
        has_header = self._header_types[topic]
        put = self.queue.put_nowait
        received = self.received
        dropped = self.dropped
        first = self.first_message
        time_ns = time.time_ns

        def callback(data):
            log_ns = time_ns()
            pub_ns = header_stamp_ns(data) if has_header else None
            if pub_ns is None:
                pub_ns = log_ns
            received[topic] += 1
            try:
                put(('m', topic, data, log_ns, pub_ns))
            except queue.Full:
                dropped[topic] += 1
            if not first.is_set():
                first.set()
        return callback

    # ----------------------------------------------------------------- run
    def stop(self, *_):
        self._stop = True

    def run(self, duration=None, install_signal_handlers=True, context=None, on_report=None):
        """Record until stopped (or ``duration`` s); returns the report. The bag is closed
        and ``on_report(report)`` called BEFORE the node is destroyed, which is then done
        under ``pendubot_common.destroy_under_deadline`` (the process exits if it hangs)."""
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from pendubot_common.spin import participant_scope
        own_context = False
        with participant_scope():  # the graph's transport and discovery (spin.run_node)
            if context is None and not rclpy.ok():
                rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
                own_context = True
            self.node = rclpy.create_node(self._node_name, namespace=self.namespace or None,
                                          enable_rosout=False, start_parameter_services=False)
        if install_signal_handlers:
            signal.signal(signal.SIGINT, self.stop)
            signal.signal(signal.SIGTERM, self.stop)
        self._skipped = set()
        executor = None
        if self._use_events_executor:
            try:
                from rclpy.experimental import EventsExecutor
                executor = EventsExecutor()
            except Exception:
                executor = None
        if executor is None:
            executor = SingleThreadedExecutor()
        executor.add_node(self.node)
        self._writer_thread.start()
        self._discover()
        self.node.create_timer(self.discovery_period, self._discover)
        self.log(f'recording to {self.output} '
                 f'({"all topics" if self.all_topics else ", ".join(self.wanted)})')
        t_end = None if duration is None else time.monotonic() + duration
        try:
            while not self._stop:
                if t_end is not None and time.monotonic() >= t_end:
                    break
                executor.spin_once(timeout_sec=0.1)
        finally:
            for sub in list(self._subs.values()):
                self.node.destroy_subscription(sub)
            try:
                executor.shutdown(timeout_sec=1.0)
            except Exception:
                pass
            # no callback runs any more: finish the bag first, the DDS teardown last
            self.queue.put(_STOP)
            self._writer_thread.join()
            self.writer.close()
            report = self.report()
            if on_report is not None:
                on_report(report)
            from pendubot_common import destroy_under_deadline
            destroy_under_deadline(
                self.node, 0 if report['dropped'] == 0 and report['write_errors'] == 0 else 1,
                'bag_recorder', shutdown=own_context)
            if install_signal_handlers:
                # stopped: a second SIGINT or SIGTERM (a terminal's Ctrl-C reaches this
                # process and its launcher, which sends its own) must not kill it while
                # the interpreter exits, which puts the default handlers back
                for s in (signal.SIGINT, signal.SIGTERM):
                    signal.signal(s, signal.SIG_IGN)
        return report

    def report(self):
        rec = sum(self.received.values())
        wr = sum(self.written.values())
        dr = sum(self.dropped.values())
        return {'received': rec, 'written': wr, 'dropped': dr,
                'write_errors': self.write_errors,
                'topics': {t: {'received': self.received.get(t, 0),
                               'written': self.written.get(t, 0),
                               'dropped': self.dropped.get(t, 0)}
                           for t in sorted(set(self.received) | set(self.written))}}


def add_arguments(parser):
    parser.add_argument('topics', nargs='*', help='topics to record')
    parser.add_argument('-a', '--all', action='store_true',
                        help='record all topics (with --namespace: all under it)')
    parser.add_argument('-n', '--namespace', default='', metavar='NS',
                        help="one rig's topics: relative names under /NS, --all only /NS/...")
    parser.add_argument('-o', '--output', help='bag folder (default rosbag2_<date>)')
    parser.add_argument('--duration', type=float, default=None, help='stop after S seconds')
    parser.add_argument('--compression', choices=available_compressions(),
                        default=default_compression())
    parser.add_argument('--chunk-size', type=int, default=256 * 1024, help='bytes')
    parser.add_argument('--max-chunk-age', type=float, default=1.0,
                        help='close a chunk after S seconds (bounds loss on a crash)')
    parser.add_argument('--exclude', nargs='*', default=[], help='topics not to record')
    parser.add_argument('--executor', choices=['events', 'single'], default='events')
    parser.add_argument('--report', help='write the received/written/dropped JSON here')


def run_from_args(args):
    if not args.topics and not args.all:
        print('bag record: give topics or --all', file=sys.stderr)
        return 2
    output = args.output or datetime.now().strftime('rosbag2_%Y_%m_%d-%H_%M_%S')
    rec = BagRecorder(output, topics=args.topics, all_topics=args.all,
                      compression=args.compression, chunk_size=args.chunk_size,
                      max_chunk_age=args.max_chunk_age, exclude=args.exclude,
                      use_events_executor=args.executor == 'events',
                      namespace=args.namespace)
    def emit(report):
        text = json.dumps(report)
        print(f'[bag_recorder] received {report["received"]}, written {report["written"]}, '
              f'dropped {report["dropped"]}', file=sys.stderr, flush=True)
        print(text, flush=True)
        if args.report:
            with open(args.report, 'w') as fh:
                fh.write(text)

    report = rec.run(duration=args.duration, on_report=emit)
    return 0 if report['dropped'] == 0 and report['write_errors'] == 0 else 1


def main(argv=None):
    parser = argparse.ArgumentParser(prog='pendubot bag record')
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == '__main__':
    sys.exit(main())
