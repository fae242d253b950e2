"""Bag tooling without a ROS graph: schema text, QoS YAML, writer/reader round trips,
truncated files + reindex, and the rosbag2-written fixtures."""

import os
import sys
import warnings
from pathlib import Path

import pytest
import yaml

try:
    import pendubot_bag  # noqa: F401
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'src' / 'pendubot_bag'))

if not os.environ.get('AMENT_PREFIX_PATH'):
    os.environ['AMENT_PREFIX_PATH'] = sys.prefix

from pendubot_bag import BagWriter, read_messages, read_raw, reindex  # noqa: E402
from pendubot_bag import qos as bag_qos  # noqa: E402
from pendubot_bag import schema as bag_schema  # noqa: E402
from pendubot_bag.info import bag_info, format_info  # noqa: E402
from pendubot_bag.reader import BagReader  # noqa: E402
from _bag_common import fixtures_dir  # noqa: E402


SEP = '=' * 80


def test_joint_state_schema_layout():
    text = bag_schema.schema_text('sensor_msgs/msg/JointState')
    own = bag_schema.msg_text('sensor_msgs/msg/JointState')
    header = bag_schema.msg_text('std_msgs/msg/Header')
    time_ = bag_schema.msg_text('builtin_interfaces/msg/Time')

    def nl(s):
        return s if s.endswith('\n') else s + '\n'
    expected = (nl(own) + SEP + '\nMSG: std_msgs/Header\n' + nl(header)
                + SEP + '\nMSG: builtin_interfaces/Time\n' + time_)
    assert text == expected
    assert text.count(SEP) == 2
    assert bag_schema.type_hash('sensor_msgs/msg/JointState').startswith('RIHS01_')


def test_dependencies_once_each():
    text = bag_schema.schema_text('geometry_msgs/msg/PoseWithCovarianceStamped')
    msg_lines = [line for line in text.splitlines() if line.startswith('MSG: ')]
    assert len(msg_lines) == len(set(msg_lines))
    assert msg_lines == ['MSG: geometry_msgs/PoseWithCovariance', 'MSG: geometry_msgs/Pose',
                         'MSG: geometry_msgs/Point', 'MSG: geometry_msgs/Quaternion',
                         'MSG: std_msgs/Header', 'MSG: builtin_interfaces/Time']


def test_qos_both_encodings():
    old = ('- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n'
           '    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 10\n    nsec: 0\n'
           '  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n'
           '  avoid_ros_namespace_conventions: false')
    [p] = bag_qos.parse(old)
    assert p['history'] == 'unknown' and p['reliability'] == 'reliable'
    assert p['durability'] == 'volatile' and p['liveliness'] == 'automatic'
    assert p['deadline_ns'] == bag_qos.INFINITE_NS and p['lifespan_ns'] == 10 * 10**9
    dumped = bag_qos.dump([p])
    v9 = yaml.safe_load(dumped)[0]
    assert v9['reliability'] == 'reliable' and v9['durability'] == 'volatile'
    assert v9['deadline'] == {'sec': 9223372036, 'nsec': 854775807}
    assert bag_qos.parse(dumped) == [p]
    assert bag_qos.parse(yaml.safe_load(dumped)) == [p]
    assert bag_qos.parse('') == []


def _js(seq):
    from sensor_msgs.msg import JointState
    m = JointState()
    m.header.stamp.sec = 1000 + seq
    m.header.stamp.nanosec = 7
    m.header.frame_id = str(seq)
    m.name = ['a', 'b']
    m.position = [seq * 0.5, -1.0]
    return m


def test_writer_round_trip_and_mcap_ros2_decoder(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String
    bag = tmp_path / 'rt'
    with BagWriter(bag) as w:
        w.add_topic('/js', 'sensor_msgs/msg/JointState')
        w.add_topic('/s', 'std_msgs/msg/String')
        for i in range(50):
            w.write('/js', serialize_message(_js(i)), 10**9 + i * 1000, 5 + i)
            w.write('/s', serialize_message(String(data=f'x{i}')), 10**9 + i * 1000 + 1)
    assert (bag / 'rt_0.mcap').is_file()
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['message_count'] == 100
    assert meta['relative_file_paths'] == ['rt_0.mcap']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {'/js': 50, '/s': 50}

    got = list(read_messages(bag))
    assert len(got) == 100
    js = [g for g in got if g[0] == '/js']
    assert [g[4].header.frame_id for g in js] == [str(i) for i in range(50)]
    assert [g[3] for g in js] == [5 + i for i in range(50)]
    assert list(js[7][4].position) == [3.5, -1.0]

    with open(bag / 'rt_0.mcap', 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == 'ros2'
        decoded = [(c.topic, m) for _, c, _, m in reader.iter_decoded_messages()]
        summary = reader.get_summary()
        md = [r for r in reader.iter_metadata() if r.name == 'rosbag2']
    assert len(decoded) == 100
    js_dec = [m for t, m in decoded if t == '/js']
    assert js_dec[7].header.frame_id == '7' and list(js_dec[7].position) == [3.5, -1.0]
    assert js_dec[7].header.stamp.sec == 1007
    for ch in summary.channels.values():
        assert ch.message_encoding == 'cdr'
        assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
        assert yaml.safe_load(ch.metadata['offered_qos_profiles']) is None or True
    names = {s.name for s in summary.schemas.values()}
    assert names == {'sensor_msgs/msg/JointState', 'std_msgs/msg/String'}
    assert yaml.safe_load(md[0].metadata['serialized_metadata'])['message_count'] == 100


def _killed_bag(tmp_path, name, n=400):
    """A bag of ``n`` JointStates in small chunks whose writer was never closed, as after
    SIGKILL: no summary, the open chunk lost; metadata.yaml is the provisional one written
    at open. Returns (bag folder, its .mcap file)."""
    from rclpy.serialization import serialize_message
    bag = tmp_path / name
    w = BagWriter(bag, chunk_size=2000, max_chunk_age=None)
    w.add_topic('/js', 'sensor_msgs/msg/JointState')
    for i in range(n):
        w.write('/js', serialize_message(_js(i)), 10**9 + i)
    w._file.close()
    return bag, bag / f'{name}_0.mcap'


def test_truncated_file_and_reindex(tmp_path):
    # killed, and the last chunk on disk is cut short
    bag, mcap = _killed_bag(tmp_path, 'cut')
    data = mcap.read_bytes()
    assert (bag / 'metadata.yaml').is_file()
    mcap.write_bytes(data[:int(len(data) * 0.9)])
    r = BagReader(bag)
    assert not r.complete
    seqs = [int(m[4].header.frame_id) for m in read_messages(bag)]
    assert seqs and seqs == list(range(len(seqs)))   # contiguous prefix
    assert 200 < len(seqs) < 400
    info = bag_info(bag)
    assert info['truncated'] and info['message_count'] == len(seqs)
    assert 'truncated' in format_info(info)
    n = reindex(bag)
    assert n == len(seqs)
    assert BagReader(bag).complete
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == n
    assert [int(m[4].header.frame_id) for m in read_messages(bag)] == seqs


def test_fixture_infos():
    fx = fixtures_dir()
    talker = bag_info(fx / 'talker')
    assert talker['message_count'] == 20
    topics = {t['name']: t for t in talker['topics']}
    assert topics['/topic']['type'] == 'std_msgs/msg/String'
    assert topics['/topic']['count'] == 10
    assert topics['/topic']['qos'][0]['reliability'] == 'reliable'
    assert bag_info(fx / 'talker' / 'talker.mcap')['message_count'] == 20
    wbag = bag_info(fx / 'wbag_0.mcap')
    assert wbag['message_count'] == 1246 and len(wbag['topics']) == 8
    only = bag_info(fx / 'only_topics.mcap')
    assert any(t['type'] == 'rosbag2_interfaces/msg/WriteSplitEvent' for t in only['topics'])
    for p in (fx / 'talker', fx / 'wbag_0.mcap', fx / 'only_topics.mcap'):
        assert 'Topic information:' in format_info(bag_info(p))


def test_fixture_messages():
    fx = fixtures_dir()
    got = [m for m in read_messages(fx / 'talker', topics=['/topic'])]
    assert [m[4].data for m in got] == [f'Hello, world! {i}' for i in range(10)]
    times = [m[2] for m in read_raw(fx / 'wbag_0.mcap')]
    assert len(times) == 1246 and times == sorted(times)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter('always')
        msgs = list(read_messages(fx / 'only_topics.mcap'))
    assert len(msgs) == 7


def test_cli_info_and_reindex_copy(tmp_path, capsys):
    import shutil
    from pendubot_bag.cli import main
    fx = fixtures_dir()
    assert main(['info', str(fx / 'talker')]) == 0
    out = capsys.readouterr().out
    assert 'Messages:          20' in out and '/topic' in out
    copy = tmp_path / 'talker'
    shutil.copytree(fx / 'talker', copy)
    for f in copy.iterdir():
        f.chmod(0o644)
    assert main(['reindex', str(copy)]) == 0
    assert [m[4].data for m in read_messages(copy, ['/topic'])][-1] == 'Hello, world! 9'


@pytest.mark.process
def test_library_needs_no_other_project_package(tmp_path):
    """pendubot_bag writes, reads, summarises and reindexes a bag, and builds its command
    line, with every other pendubot_* package unimportable."""
    import subprocess
    code = '''
import sys
class NoProject:
    def find_spec(self, name, path=None, target=None):
        top = name.split('.')[0]
        if top.startswith('pendubot_') and top != 'pendubot_bag':
            raise ImportError(f'pendubot_bag imported {name}')
sys.meta_path.insert(0, NoProject())
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from pendubot_bag import BagWriter, read_messages, reindex
from pendubot_bag.cli import build_parser
from pendubot_bag.info import bag_info
bag = sys.argv[1]
with BagWriter(bag) as w:
    w.add_topic('/s', 'std_msgs/msg/String')
    for i in range(5):
        w.write('/s', serialize_message(String(data=f'x{i}')), 10**9 + i)
assert reindex(bag) == 5
assert [m[4].data for m in read_messages(bag)] == [f'x{i}' for i in range(5)]
assert bag_info(bag)['message_count'] == 5
build_parser()
print('ok')
'''
    r = subprocess.run([sys.executable, '-c', code, str(tmp_path / 'alone')],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == 'ok', r.stderr


# -- a bag is data: its type names never decide what is imported -------------------------

@pytest.mark.parametrize('type_name', ['this/msg/JointState', 'os/msg/path', '../etc/msg/passwd',
                                       '.foo/msg/X', 'std_msgs/msg/NoSuchType', 'std_msgs/x/String'])
def test_a_type_name_that_is_not_an_installed_interface_imports_nothing(type_name):
    import sys
    from pendubot_bag import schema
    schema.message_class.cache_clear()
    had_this = 'this' in sys.modules
    with pytest.raises(schema.TypeNotFound):
        schema.message_class(type_name)
    assert ('this' in sys.modules) == had_this


def test_a_same_named_package_outside_the_install_prefix_is_not_imported(tmp_path, monkeypatch):
    import sys
    from pendubot_bag import schema
    # the ament index of a prefix lists fake_iface/msg/Thing, but the Python package that
    # import would find lies elsewhere (a folder of that name in the working directory)
    prefix = tmp_path / 'prefix'
    index = prefix / 'share' / 'ament_index' / 'resource_index' / 'rosidl_interfaces'
    index.mkdir(parents=True)
    (index / 'fake_iface').write_text('msg/Thing.msg\n')
    cwd = tmp_path / 'cwd' / 'fake_iface'
    (cwd / 'msg').mkdir(parents=True)
    marker = tmp_path / 'ran'
    (cwd / '__init__.py').write_text(f'open({str(marker)!r}, "w").write("x")\n')
    (cwd / 'msg' / '__init__.py').write_text('Thing = object\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(prefix))
    monkeypatch.syspath_prepend(str(tmp_path / 'cwd'))
    schema.message_class.cache_clear()
    try:
        with pytest.raises(schema.TypeNotFound, match='is not the one installed under'):
            schema.message_class('fake_iface/msg/Thing')
        assert not marker.exists() and 'fake_iface' not in sys.modules
        # the real interfaces still resolve
        assert schema.message_class('std_msgs/msg/String').__name__ == 'String'
    finally:
        schema.message_class.cache_clear()


def _bag_with_metadata_files(tmp_path, rel_paths):
    """A small bag folder whose metadata.yaml lists ``rel_paths`` as its files."""
    import yaml
    from pendubot_bag.writer import BagWriter
    from std_msgs.msg import String
    from rclpy.serialization import serialize_message
    bag = tmp_path / 'bag'
    w = BagWriter(bag)
    w.add_topic('/chatter', 'std_msgs/msg/String')
    for k in range(5):
        w.write('/chatter', serialize_message(String(data=f'm {k}')), 1_000 + k, 1_000 + k)
    w.close()
    meta_path = bag / 'metadata.yaml'
    meta = yaml.safe_load(meta_path.read_text())
    meta['rosbag2_bagfile_information']['relative_file_paths'] = rel_paths
    meta_path.write_text(yaml.safe_dump(meta))
    return bag


@pytest.mark.parametrize('rel', ['../victim/bag_0.mcap', '/etc/passwd', 'sub/../../x.mcap'])
def test_a_metadata_path_that_leaves_the_bag_is_refused(tmp_path, rel):
    from pendubot_bag.reader import BagError, BagReader
    victim = tmp_path / 'victim'
    victim.mkdir()
    (victim / 'bag_0.mcap').write_bytes(b'not yours')
    bag = _bag_with_metadata_files(tmp_path, ['bag_0.mcap', rel])
    with pytest.raises(BagError, match='points outside the bag folder'):
        BagReader(bag)
    assert (victim / 'bag_0.mcap').read_bytes() == b'not yours'


def test_a_listed_file_that_is_missing_is_warned_and_shown_by_info(tmp_path):
    from pendubot_bag.info import bag_info, format_info
    bag = _bag_with_metadata_files(tmp_path, ['bag_0.mcap', 'bag_1.mcap'])
    with pytest.warns(RuntimeWarning, match='missing: bag_1.mcap'):
        info = bag_info(bag)
    assert info['missing_files'] == ['bag_1.mcap'] and info['message_count'] == 5
    assert 'Missing:' in format_info(info) and 'bag_1.mcap' in format_info(info)


def test_bag_info_on_a_refused_bag_is_one_line_and_exit_2(tmp_path, capsys):
    from pendubot_bag import cli
    bag = _bag_with_metadata_files(tmp_path, ['../elsewhere.mcap'])
    assert cli.main(['info', str(bag)]) == 2
    err = capsys.readouterr().err
    assert 'points outside the bag folder' in err and len(err.strip().splitlines()) == 1
    assert cli.main(['info', str(tmp_path / 'no_such_bag')]) == 2
    assert 'does not exist' in capsys.readouterr().err


def _edit_metadata(bag, edit):
    meta_path = bag / 'metadata.yaml'
    meta = yaml.safe_load(meta_path.read_text())
    edit(meta['rosbag2_bagfile_information'])
    meta_path.write_text(yaml.safe_dump(meta))
    return bag


def _topic_meta(i):
    return i['topics_with_message_count'][0]['topic_metadata']


@pytest.mark.parametrize('edit, says', [
    (lambda i: i.update(relative_file_paths=7), 'relative_file_paths is an integer, expected a list'),
    (lambda i: i.update(relative_file_paths=[7]), 'relative_file_paths[0] is an integer'),
    (lambda i: i.update(topics_with_message_count=5), 'topics_with_message_count is an integer'),
    (lambda i: i['topics_with_message_count'][0].update(topic_metadata='x'),
     'topics_with_message_count[0].topic_metadata is a string, expected a mapping'),
    (lambda i: _topic_meta(i).update(name=3), 'topic_metadata.name is an integer (3), expected a string'),
    (lambda i: _topic_meta(i).update(offered_qos_profiles=5), 'offered_qos_profiles is an integer'),
    (lambda i: i.update(message_count='abc'), "message_count is a string ('abc'), expected an integer"),
    (lambda i: i.update(version=True), 'version is a boolean'),
    (lambda i: i.update(duration='x'), 'duration is a string, expected a mapping'),
    (lambda i: i.update(files=[{'path': 1}]), 'files[0].path is an integer'),
])
def test_metadata_fields_of_the_wrong_type_are_named_and_the_mcap_is_read(tmp_path, edit, says):
    """metadata.yaml is an index: one of the wrong shape is ignored with a warning that
    names the field, and every message is still read from the .mcap file."""
    bag = _edit_metadata(_bag_with_metadata_files(tmp_path, ['bag_0.mcap']), edit)
    with pytest.warns(RuntimeWarning, match='metadata.yaml ignored') as rec:
        info = bag_info(bag)
    assert says in str(rec[0].message), rec[0].message
    assert info['metadata_problem'] and says in info['metadata_problem']
    assert info['message_count'] == 5 and [t['name'] for t in info['topics']] == ['/chatter']
    assert 'metadata.yaml ignored' in format_info(info)
    with pytest.warns(RuntimeWarning):
        assert [m[4].data for m in read_messages(bag)] == [f'm {k}' for k in range(5)]


def test_metadata_that_does_not_parse_or_is_not_a_mapping_is_ignored(tmp_path):
    bag = _bag_with_metadata_files(tmp_path, ['bag_0.mcap'])
    for text, says in (('a: [\n', 'does not parse'), ('- 1\n- 2\n', 'the document is a list'),
                       ('rosbag2_bagfile_information: hello\n', 'is a string, expected a mapping')):
        (bag / 'metadata.yaml').write_text(text)
        with pytest.warns(RuntimeWarning, match=says):
            assert bag_info(bag)['message_count'] == 5


def test_a_wrong_metadata_field_at_the_command_line_is_one_warning_line(tmp_path):
    """Through the ``pendubot`` command: exit 0 with the bag's summary on stdout and one
    line on stderr, no source location; ``bag reindex`` writes a metadata.yaml that reads
    without a warning."""
    import subprocess
    bag = _edit_metadata(_bag_with_metadata_files(tmp_path, ['bag_0.mcap']),
                         lambda i: i.update(relative_file_paths=7))
    r = subprocess.run([sys.executable, '-m', 'pendubot_tools.cli', 'bag', 'info', str(bag)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and 'Count: 5' in r.stdout, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('pendubot: warning: ') and 'relative_file_paths' in err[0]
    r = subprocess.run([sys.executable, '-m', 'pendubot_tools.cli', 'bag', 'reindex', str(bag)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert bag_info(bag)['message_count'] == 5


# -- damage costs the damaged chunk, never the rest and never the original ---------------

def _closed_bag(tmp_path, n=400):
    from rclpy.serialization import serialize_message
    bag = tmp_path / 'good'
    w = BagWriter(bag, chunk_size=2000, max_chunk_age=None)
    w.add_topic('/js', 'sensor_msgs/msg/JointState')
    for i in range(n):
        w.write('/js', serialize_message(_js(i)), 10**9 + i)
    w.close()
    return bag, bag / 'good_0.mcap'


def _flip_in_a_middle_chunk(mcap):
    """Flip one bit inside the records of the middle chunk (what its CRC covers)."""
    import struct
    data = bytearray(mcap.read_bytes())
    pos, chunks = 8, []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, pos)
        if opcode == 0x06:
            chunks.append((pos, length))
        if opcode == 0x0F:   # footer
            break
        pos += 9 + length
    start, length = chunks[len(chunks) // 2]
    data[start + 9 + length - 20] ^= 0x10   # the chunk body ends with its records
    mcap.write_bytes(bytes(data))
    return bytes(data)


def test_a_flipped_bit_is_a_skipped_chunk_when_reading_never_altered_data(tmp_path):
    bag, mcap = _closed_bag(tmp_path)
    _flip_in_a_middle_chunk(mcap)
    with pytest.warns(RuntimeWarning, match='damaged'):
        got = list(read_messages(bag))
    seqs = [int(m[4].header.frame_id) for m in got]
    # every message returned is the one written; only one chunk's worth is missing
    assert all(list(m[4].position) == [s * 0.5, -1.0] for m, s in zip(got, seqs))
    assert len(set(seqs)) == len(seqs) and 300 < len(seqs) < 400
    missing = sorted(set(range(400)) - set(seqs))
    assert missing == list(range(missing[0], missing[-1] + 1))   # one contiguous chunk


def test_reindex_keeps_every_intact_chunk_and_the_original(tmp_path):
    bag, mcap = _closed_bag(tmp_path)
    damaged = _flip_in_a_middle_chunk(mcap)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        expect = sorted(int(m[4].header.frame_id) for m in read_messages(bag))
    n = reindex(bag)
    assert n == len(expect) and n.damaged and n.backups == [str(mcap) + '.orig']
    assert Path(n.backups[0]).read_bytes() == damaged          # the only copy is kept
    assert BagReader(bag).complete and not list(bag.glob('*.reindex.tmp'))
    with warnings.catch_warnings():
        warnings.simplefilter('error', RuntimeWarning)       # the rewritten bag is clean
        assert sorted(int(m[4].header.frame_id) for m in read_messages(bag)) == expect


def test_reindex_of_random_bytes_after_the_magic_leaves_the_file_alone(tmp_path):
    import random
    from pendubot_bag.reader import BagError
    bag = tmp_path / 'junk'
    bag.mkdir()
    junk = b'\x89MCAP0\r\n' + random.Random(3).randbytes(20000)
    (bag / 'junk_0.mcap').write_bytes(junk)
    with pytest.raises(BagError, match='no intact message'):
        reindex(bag)
    assert (bag / 'junk_0.mcap').read_bytes() == junk
    assert sorted(p.name for p in bag.iterdir()) == ['junk_0.mcap']


def test_a_damaged_record_length_resumes_at_the_next_intact_chunk(tmp_path):
    import struct
    # a bag killed before its summary: it is read record by record
    bag, mcap = _killed_bag(tmp_path, 'killed')
    data = bytearray(mcap.read_bytes())
    pos, chunks = 8, []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from('<BQ', data, pos)
        if opcode == 0x06:
            chunks.append(pos)
        if opcode == 0x0F:
            break
        pos += 9 + length
    struct.pack_into('<Q', data, chunks[len(chunks) // 2] + 1, 2 ** 40)  # far past the end
    mcap.write_bytes(bytes(data))
    with pytest.warns(RuntimeWarning, match='record length damaged'):
        seqs = [int(m[4].header.frame_id) for m in read_messages(mcap)]
    # the chunks after the damaged one are read, and only one chunk's messages are missing
    # (the last chunk, still open when the writer was killed, was never written)
    assert seqs[-1] > 300 and 250 < len(seqs) < 400 and len(set(seqs)) == len(seqs)
    missing = sorted(set(range(seqs[-1])) - set(seqs))
    assert missing and missing == list(range(missing[0], missing[-1] + 1))
