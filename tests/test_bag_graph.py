"""Bag record / play against a real ROS graph, every node in its own process, each test
in a graph of its own (the ``ros_env`` fixture)."""

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import yaml

from pendubot_bag import read_messages
from pendubot_bag.reader import BagReader
from _bag_common import fixtures_dir


class Proc:
    """A subprocess whose stdout/stderr lines are collected by reader threads."""

    def __init__(self, args, env, cwd=None):
        self.p = subprocess.Popen([sys.executable] + args, env=env, cwd=cwd,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.out, self.err = [], []
        self._threads = [threading.Thread(target=self._pump, args=(s, l), daemon=True)
                         for s, l in ((self.p.stdout, self.out), (self.p.stderr, self.err))]
        for t in self._threads:
            t.start()

    @staticmethod
    def _pump(stream, lines):
        for line in stream:
            lines.append(line.rstrip('\n'))

    def wait_for(self, text, timeout=30.0, stream='any'):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            pool = (self.out + self.err) if stream == 'any' else getattr(self, stream)
            for line in pool:
                if text in line:
                    return line
            if self.p.poll() is not None and time.monotonic() > deadline - timeout + 0.5:
                pool = self.out + self.err
                if not any(text in line for line in pool):
                    time.sleep(0.2)
            time.sleep(0.05)
        raise AssertionError(f'timed out waiting for {text!r}; stdout={self.out[-20:]} '
                             f'stderr={self.err[-20:]}')

    def finish(self, timeout=60.0):
        rc = self.p.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=5)
        return rc

    def json_lines(self):
        out = []
        for line in self.out:
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
        return out

    def kill(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


MOD = ['-m', 'pendubot_bag.cli']
PUB = ['-m', 'pendubot_tools.bench.bag_publisher']
ECHO = [str(Path(__file__).resolve().parent / 'nodes' / 'bag_echo.py')]


def _record(bag, env, extra=()):
    rec = Proc(MOD + ['record', '-o', str(bag), '/joint_states', '/chatter', *extra], env)
    rec.wait_for('recording to')
    return rec


def _check_recorded(bag, sent):
    by_topic = {'/joint_states': [], '/chatter': []}
    last_log = 0
    for topic, _type_name, log_ns, pub_ns, msg in read_messages(bag):
        assert log_ns >= last_log
        last_log = log_ns
        by_topic[topic].append((log_ns, pub_ns, msg))
    js = by_topic['/joint_states']
    st = by_topic['/chatter']
    assert len(js) > 0.5 * sent and len(st) > 0.5 * sent
    js_seq = [int(m.header.frame_id) for _, _, m in js]
    # contiguous run up to the last one sent (only the discovery window may be missing)
    assert js_seq == list(range(js_seq[0], sent)), js_seq[:5]
    st_seq = [int(m.data.split()[1]) for _, _, m in st]
    assert st_seq == list(range(st_seq[0], sent))
    for _log_ns, pub_ns, m in js:
        seq = int(m.header.frame_id)
        assert list(m.position) == [seq * 0.001, -seq * 0.002]
        assert list(m.name) == ['shoulder', 'elbow']
        assert pub_ns == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
    return js_seq, st_seq


def test_record_sigint_and_read_back(tmp_path, ros_env):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    bag = tmp_path / 'rec'
    rec = _record(bag, ros_env)
    # the publisher waits until the recorder has matched (DDS discovery of a new
    # participant can take seconds here), then publishes a numbered sequence
    pub = Proc(PUB + ['--rate', '200', '--duration', '2', '--kinds', 'js,str',
                      '--wait-subscribers', '1'], ros_env)
    try:
        assert pub.finish(timeout=60) == 0
        sent = [j['sent'] for j in pub.json_lines() if 'sent' in j][0]
        assert sent > 100
        rec.wait_for('subscribed to /joint_states')
        time.sleep(0.5)
        rec.p.send_signal(signal.SIGINT)
        assert rec.finish(timeout=60) == 0, rec.err
    finally:
        rec.kill()
        pub.kill()
    report = [j for j in rec.json_lines() if 'received' in j][0]
    assert report['dropped'] == 0 and report['received'] == report['written']

    js_seq, st_seq = _check_recorded(bag, sent)

    # independent decoder: mcap_ros2 parses our schema text itself
    with open(bag / 'rec_0.mcap', 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        dec = [(c.topic, m) for _, c, _, m in reader.iter_decoded_messages()]
    dec_js = [int(m.header.frame_id) for t, m in dec if t == '/joint_states']
    dec_st = [int(m.data.split()[1]) for t, m in dec if t == '/chatter']
    assert sorted(dec_js) == js_seq and sorted(dec_st) == st_seq

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {'/joint_states': len(js_seq), '/chatter': len(st_seq)}
    assert meta['message_count'] == len(js_seq) + len(st_seq) == report['written']
    for t in meta['topics_with_message_count']:
        qos = t['topic_metadata']['offered_qos_profiles']
        assert qos and qos[0]['reliability'] == 'reliable'


def test_sigkill_recording_is_readable(tmp_path, ros_env):
    from pendubot_bag import reindex
    bag = tmp_path / 'killed'
    rec = _record(bag, ros_env, ['--max-chunk-age', '0.2', '--chunk-size', '4096'])
    pub = Proc(PUB + ['--rate', '200', '--duration', '30', '--kinds', 'js,str',
                      '--wait-subscribers', '1'], ros_env)
    try:
        rec.wait_for('subscribed to /joint_states')
        rec.wait_for('subscribed to /chatter')
        pub.wait_for('matched')
        time.sleep(2.0)
        rec.p.send_signal(signal.SIGKILL)
        rec.finish(timeout=30)
    finally:
        rec.kill()
        pub.p.send_signal(signal.SIGINT)
        try:
            pub.finish(timeout=30)
        finally:
            pub.kill()
    assert (bag / 'metadata.yaml').is_file()
    reader = BagReader(bag)
    assert not reader.complete
    js = [int(m.header.frame_id) for t, _, _, _, m in read_messages(bag) if t == '/joint_states']
    assert len(js) > 50
    assert js == list(range(js[0], js[0] + len(js)))   # no holes
    n = reindex(bag)
    assert BagReader(bag).complete
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == n > 0


def _echo(env, topic, type_name, count, timeout=60, best_effort=False):
    args = ECHO + ['--topic', topic, '--type', type_name, '--count', str(count),
                   '--timeout', str(timeout)]
    if best_effort:
        args.append('--best-effort')
    p = Proc(args, env)
    p.wait_for('"ready"')
    return p


def test_play_talker_fixture(ros_env):
    fx = fixtures_dir()
    echo = _echo(ros_env, '/topic', 'std_msgs/msg/String', 10)
    try:
        play = Proc(MOD + ['play', str(fx / 'talker'), '--rate', '4', '--delay', '0.5',
                           '--wait-for', '/topic'], ros_env)
        assert play.finish(timeout=60) == 0, play.err
        assert echo.finish(timeout=60) == 0
    finally:
        echo.kill()
        play.kill()
    values = [j['value'] for j in echo.json_lines() if 'value' in j]
    assert len(values) >= 5
    # the bag's messages, in the bag's order, none twice; which of the first few arrive
    # depends on when the DDS endpoints matched
    sent = [f'Hello, world! {i}' for i in range(10)]
    assert len(set(values)) == len(values) and set(values) <= set(sent), values
    assert values == sorted(values, key=sent.index), values
    report = [j for j in play.json_lines() if 'published' in j][0]
    assert report['topics']['/topic'] == 10


def test_play_skips_uninstalled_type(ros_env):
    fx = fixtures_dir()
    play = Proc(MOD + ['play', str(fx / 'only_topics.mcap'), '--rate', '1'], ros_env)
    assert play.finish(timeout=60) == 0, play.err
    assert any('WriteSplitEvent' in line and 'skipping' in line for line in play.err)
    report = [j for j in play.json_lines() if 'published' in j][0]
    assert report['skipped'] == {'/events/write_split': 'type'}
    assert report['topics']['/parameter_events'] == 7


def test_play_clock_publishes_clock(ros_env):
    fx = fixtures_dir()
    echo = _echo(ros_env, '/clock', 'rosgraph_msgs/msg/Clock', 20)
    try:
        play = Proc(MOD + ['play', str(fx / 'talker'), '--clock', '100', '--delay', '0.5',
                           '--topics', '/topic', '--wait-for', '/clock'], ros_env)
        assert play.finish(timeout=60) == 0, play.err
        assert echo.finish(timeout=60) == 0
    finally:
        echo.kill()
        play.kill()
    clocks = [j['value'] for j in echo.json_lines() if 'value' in j]
    assert len(clocks) >= 20
    start = 1585866235112411371
    end = 1585866239643508139
    assert all(start <= c <= end + 10**9 for c in clocks)
    assert clocks == sorted(clocks)


def test_record_then_play_round_trip(tmp_path, ros_env):
    """Our own bag played back into a subscriber (QoS from offered_qos_profiles)."""
    bag = tmp_path / 'own'
    rec = _record(bag, ros_env)
    pub = Proc(PUB + ['--rate', '50', '--duration', '1', '--kinds', 'js,str',
                      '--wait-subscribers', '1'], ros_env)
    try:
        assert pub.finish(timeout=60) == 0
        time.sleep(0.5)
        rec.p.send_signal(signal.SIGINT)
        assert rec.finish(timeout=60) == 0
    finally:
        rec.kill()
        pub.kill()
    recorded = [m.data for t, _, _, _, m in read_messages(bag, ['/chatter'])]
    assert recorded
    echo = _echo(ros_env, '/chatter', 'std_msgs/msg/String', len(recorded))
    try:
        play = Proc(MOD + ['play', str(bag), '--delay', '0.5', '--topics', '/chatter',
                           '--wait-for', '/chatter'], ros_env)
        assert play.finish(timeout=60) == 0, play.err
        assert echo.finish(timeout=60) == 0
    finally:
        echo.kill()
        play.kill()
    values = [j['value'] for j in echo.json_lines() if 'value' in j]
    assert values == recorded
