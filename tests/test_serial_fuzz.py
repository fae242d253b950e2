"""Property-based fuzzing of the FrameDecoder (hypothesis, derandomized for CI).

Properties: never crash; never yield a frame that was not sent (byte-for-byte present in
the input); every damaged frame is counted; good frames survive any surrounding damage;
sequence gaps and replays are accounted for exactly.
"""
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _serial_common import P

SETTINGS = settings(max_examples=300, derandomize=True, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

i32 = st.integers(-2**31, 2**31 - 1)
u8 = st.integers(0, 255)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 2**32 - 1)

messages = st.one_of(
    st.builds(P.Sample, i32, i32, u32, u8, u8, st.integers(-32768, 32767)),
    st.builds(P.Ping, u16),
    st.builds(P.Command, st.integers(-32768, 32767)),
    st.just(P.Enable()), st.just(P.Disable()),
    st.builds(P.Configure, u16, u16, u32, u32),
    st.builds(P.Pong, u8, u8, u8, u8, u16, u16, u32, u32, u16, u16),
    st.builds(P.Ack, u8, u8),
    st.builds(P.Nak, u8, u8, u8),
)

# what happens to each frame on the wire
ops = st.one_of(
    st.tuples(st.just("keep")),
    st.tuples(st.just("keep")),
    st.tuples(st.just("keep")),
    st.tuples(st.just("delete")),
    st.tuples(st.just("replay")),
    st.tuples(st.just("garbage"), st.binary(min_size=1, max_size=12)),
    st.tuples(st.just("truncate"), st.integers(1, 40)),
    st.tuples(st.just("corrupt"), st.integers(0, 40), st.integers(1, 255)),
)


def chunked(data, cuts):
    """Split data at the given (sorted, deduplicated) cut points."""
    pts = sorted({c % (len(data) + 1) for c in cuts}) if data else []
    out, last = [], 0
    for p in pts:
        out.append(data[last:p])
        last = p
    out.append(data[last:])
    return out


@SETTINGS
@given(st.binary(max_size=600), st.lists(st.integers(0, 600), max_size=8))
def test_random_bytes_never_crash_nor_invent_frames(data, cuts):
    d = P.FrameDecoder()
    frames = []
    for c in chunked(data, cuts):
        frames += d.feed(c)
    frames += d.flush()
    for f in frames:  # anything decoded must literally be in the input
        assert P.encode(f.msg, f.seq) in data
    assert d._buf == bytearray()


@SETTINGS
@given(st.lists(st.tuples(messages, ops), min_size=1, max_size=60),
       st.lists(st.integers(0, 5000), max_size=12))
def test_damaged_streams(items, cuts):
    seq = P.SeqCounter(200)  # wraps through 255 -> 0 inside the test
    wire = bytearray()
    expected = []
    damaged_with_header = 0   # damage that leaves the sync pair intact
    damaged = 0
    lost = 0
    replays = 0
    # first and last frames are intact so every gap is visible to the sequence check
    items = [(P.Ping(1), ("keep",))] + items + [(P.Ping(2), ("keep",))]
    for msg, op in items:
        s = seq.next()
        frame = P.encode(msg, s)
        kind = op[0]
        if kind == "keep":
            wire += frame
            expected.append((s, msg))
        elif kind == "delete":
            lost += 1
        elif kind == "replay":
            wire += frame + frame
            expected += [(s, msg), (s, msg)]
            replays += 1
        elif kind == "garbage":
            wire += op[1] + frame
            expected.append((s, msg))
        elif kind == "truncate":
            k = min(op[1], len(frame) - 1)
            wire += frame[:k]
            damaged += 1
            lost += 1
            damaged_with_header += k >= 2
        elif kind == "corrupt":
            pos = op[1] % len(frame)
            b = bytearray(frame)
            b[pos] ^= op[2]
            wire += b
            damaged += 1
            lost += 1
            damaged_with_header += pos >= 2
    wire = bytes(wire)

    d = P.FrameDecoder()
    got = []
    for c in chunked(wire, cuts):
        got += d.feed(c)
    got += d.flush()

    # good frames survive, in order, and nothing else comes out (no wrong sample, ever)
    assert [(f.seq, f.msg) for f in got] == expected
    for f in got:
        assert f.type == f.msg.TYPE
    # every damaged frame is counted
    assert d.bad_frames >= damaged_with_header
    assert d.bad_frames + d.skipped_bytes >= damaged
    if damaged == 0 and not any(op[0] == "garbage" for _, op in items):
        assert d.bad_frames == 0 and d.skipped_bytes == 0
    # sequence accounting (runs of < 128 lost frames by construction)
    assert d.seq_lost == lost
    assert d.seq_repeats == replays


@SETTINGS
@given(st.lists(st.builds(P.Sample, i32, i32, u32, u8, u8, st.integers(-32768, 32767)),
                min_size=2, max_size=30),
       st.integers(0, 29), st.integers(1, 22))
def test_interleaved_mid_frame(samples, where, split):
    """A frame inserted in the middle of another: the outer one is lost and counted,
    the inner one and everything after it still decode."""
    frames = [P.encode(s, i) for i, s in enumerate(samples)]
    where %= len(frames) - 1
    outer, inner = frames[where], frames[where + 1]
    wire = b"".join(frames[:where]) + outer[:split] + inner + outer[split:] + \
        b"".join(frames[where + 2:])
    d = P.FrameDecoder(accept=P.DEVICE_TO_HOST)
    got = d.feed(wire)
    got += d.flush()
    want = samples[:where] + [samples[where + 1]] + samples[where + 2:]
    assert [f.msg for f in got] == want
    assert d.bad_frames + d.skipped_bytes >= 1
    if split >= 2:  # the outer frame's sync pair made it: it is a counted bad frame
        assert d.bad_frames >= 1
    assert d.seq_lost == (1 if where else 0) and d.seq_repeats == 0


@SETTINGS
@given(st.binary(min_size=1, max_size=64), messages, u8)
def test_garbage_then_frame_always_recovers(garbage, msg, s):
    frame = P.encode(msg, s)
    d = P.FrameDecoder()
    got = d.feed(garbage + frame)
    assert got and got[-1] == (msg.TYPE, s, msg)
