"""Codec round trips, CRC, resync rules and unit scaling of pendubot_driver.protocol."""
import math

import pytest

from _serial_common import P

ALL_MESSAGES = [
    P.Ping(0xBEEF),
    P.Command(-10000), P.Command(0), P.Command(10000), P.Command(-32768), P.Command(32767),
    P.Enable(), P.Disable(),
    P.Configure(1250, 20, 8192, 4096),
    P.Sample(-2**31, 2**31 - 1, 2**32 - 1, 0x3F, 255, -32768),
    P.Sample(123, -456, 800, P.FLAG_ENABLED | P.FLAG_SUPPLY_OK, 7, 1234),
    P.Pong(), P.Pong(1, 0, 1, 0, 1250, 20, 8192, 4096, 77, 3),
    P.Ack(P.T_ENABLE, 5), P.Nak(P.T_CONFIGURE, 6, P.NAK_BAD_VALUE),
]


def test_crc_check_value():
    assert P.crc16(b"123456789") == P.CRC_CHECK == 0x29B1
    assert P.crc16_table(b"123456789") == 0x29B1
    for data in (b"", b"\x00", bytes(range(256)), b"\xa5\x5a" * 7):
        assert P.crc16(data) == P.crc16_table(data)


def test_every_type_has_a_class_and_size():
    assert set(P.MESSAGE_TYPES) == P.HOST_TO_DEVICE | P.DEVICE_TO_HOST
    assert not P.HOST_TO_DEVICE & P.DEVICE_TO_HOST
    assert all(t & 0x80 for t in P.DEVICE_TO_HOST)
    assert not any(t & 0x80 for t in P.HOST_TO_DEVICE)
    sizes = {P.TYPE_NAMES[t]: n for t, n in P.FRAME_SIZE.items()}
    assert sizes == {"PING": 9, "COMMAND": 9, "ENABLE": 7, "DISABLE": 7, "CONFIGURE": 19,
                     "SAMPLE": 23, "PONG": 27, "ACK": 9, "NAK": 10}
    assert max(P.PAYLOAD_SIZE.values()) <= P.MAX_PAYLOAD


@pytest.mark.parametrize("msg", ALL_MESSAGES, ids=lambda m: type(m).__name__)
@pytest.mark.parametrize("seq", [0, 1, 0xA5, 255])
def test_round_trip_every_type(msg, seq):
    frame = P.encode(msg, seq)
    assert len(frame) == P.FRAME_SIZE[msg.TYPE]
    assert frame[:2] == P.SYNC and frame[2] == P.PAYLOAD_SIZE[msg.TYPE]
    assert frame[3] == msg.TYPE and frame[4] == seq
    f = P.decode_one(frame)
    assert f == (msg.TYPE, seq, msg)
    assert msg.encode(seq) == frame


def test_fast_paths_match_generic_encoder():
    s = P.Sample(1, -2, 3, 4, 5, -6)
    assert P.encode_sample(9, 1, -2, 3, 4, 5, -6) == P.encode(s, 9)
    assert P.encode_command(300, -1234) == P.encode(P.Command(-1234), 300 & 0xFF)
    assert P.encode_command(1, 99999) == P.encode(P.Command(32767), 1)
    assert P.encode_ping(2, 5) == P.encode(P.Ping(5), 2)
    assert P.encode_enable(3) == P.encode(P.Enable(), 3)
    assert P.encode_disable(4) == P.encode(P.Disable(), 4)
    assert P.encode_configure(5, 1250, 20) == P.encode(P.Configure(1250, 20), 5)
    assert P.encode_ack(6, 3, 4) == P.encode(P.Ack(3, 4), 6)
    assert P.encode_nak(7, 5, 1, 3) == P.encode(P.Nak(5, 1, 3), 7)
    assert P.encode_pong(8, nonce=9) == P.encode(P.Pong(nonce=9), 8)


def test_little_endian_layout():
    f = P.encode(P.Sample(0x01020304, -1, 0xA0B0C0D0, 0x11, 0x22, -2), 3)
    assert f[5:9] == bytes([4, 3, 2, 1])
    assert f[9:13] == b"\xff\xff\xff\xff"
    assert f[13:17] == bytes([0xD0, 0xC0, 0xB0, 0xA0])
    assert f[17:21] == bytes([0x11, 0x22, 0xFE, 0xFF])
    crc = P.crc16(f[2:-2])
    assert f[-2:] == bytes([crc & 0xFF, crc >> 8])


def test_byte_by_byte_feed():
    frames = b"".join(P.encode(m, i) for i, m in enumerate(ALL_MESSAGES))
    d = P.FrameDecoder()
    out = []
    for b in frames:
        out += d.feed(bytes([b]))
    assert [f.msg for f in out] == ALL_MESSAGES
    assert d.bad_frames == 0 and d.skipped_bytes == 0 and d.seq_gaps == 0


def test_error_reasons_are_counted():
    good = P.encode(P.Sample(1, 2, 3, 4, 5, 6), 0)
    d = P.FrameDecoder()
    bad = bytearray(good)
    bad[10] ^= 0x40
    assert d.feed(bytes(bad)) == [] and d.errors["crc"] == 1
    assert d.feed(good[:9] + good) == [P.Frame(P.T_SAMPLE, 0, P.Sample(1, 2, 3, 4, 5, 6))]
    assert d.errors["truncated"] == 1
    d.feed(P.encode_frame(0x42, 1, b"xy"))
    assert d.errors["unknown_type"] == 1
    d.feed(P.encode_frame(P.T_SAMPLE, 2, b"\0" * 3))
    assert d.errors["length"] == 1
    d.feed(bytes([0xA5, 0x5A, P.MAX_PAYLOAD + 1]))
    assert d.errors["length"] == 2
    d.feed(good[:5])
    assert d.flush() == [] and d.errors["truncated"] == 2
    # a short frame hidden behind a long truncated candidate comes out at flush()
    cmd = P.encode_command(9, -5)
    assert d.feed(good[:3] + cmd) == []
    assert d.flush() == [P.Frame(P.T_COMMAND, 9, P.Command(-5))]
    assert d.errors["truncated"] == 3
    d.feed(b"\x00\x01garbage")
    assert d.skipped_bytes >= 9
    assert d.bad_frames == 7


def test_direction_filter():
    host = P.FrameDecoder(accept=P.DEVICE_TO_HOST)
    assert host.feed(P.encode_command(0, 100)) == []
    assert host.errors["unknown_type"] == 1
    dev = P.FrameDecoder(accept=P.HOST_TO_DEVICE)
    assert dev.feed(P.encode_command(0, 100))[0].msg == P.Command(100)


def test_sequence_tracking():
    d = P.FrameDecoder()
    seqs = [250, 251, 252, 253, 254, 255, 0, 1, 5, 5, 3, 4]
    d.feed(b"".join(P.encode(P.Ping(), s) for s in seqs))
    assert d.frames_ok == len(seqs)
    assert d.seq_gaps == 1 and d.seq_lost == 3   # 1 -> 5
    assert d.seq_repeats == 2                    # 5 again, then 3
    c = P.SeqCounter(254)
    assert [c.next() for _ in range(4)] == [254, 255, 0, 1]


def test_payload_too_long_rejected():
    with pytest.raises(ValueError):
        P.encode_frame(0x10, 0, b"\0" * (P.MAX_PAYLOAD + 1))


def test_counts_to_rad():
    assert P.counts_to_rad(8192, 8192) == pytest.approx(2 * math.pi)
    assert P.counts_to_rad(1024, 4096, sign=-1) == pytest.approx(-math.pi / 2)
    assert P.counts_to_rad(0, 8192, offset_rad=-math.pi / 2) == pytest.approx(-math.pi / 2)
    for c in (-5000, -1, 0, 1, 4095, 123456):
        a = P.counts_to_rad(c, 4096, -1, 0.3)
        assert P.rad_to_counts(a, 4096, -1, 0.3) == c
    assert P.wrap_count_delta(-2**31, 2**31 - 1) == 1
    assert P.wrap_count_delta(5, 10) == -5


def test_torque_and_volts():
    kt, ka = 0.141, 1.25
    assert P.torque_to_volts(0.151, kt, ka) == pytest.approx(0.151 / (kt * ka))
    assert P.torque_to_volts(100.0, kt, ka) == 10.0
    assert P.torque_to_volts(-100.0, kt, ka) == -10.0
    assert P.torque_to_volts(float("nan"), kt, ka) == 0.0
    assert P.volts_to_torque(P.torque_to_volts(0.5, kt, ka), kt, ka) == pytest.approx(0.5)
    assert P.volts_to_mv(1.2345) == 1234 or P.volts_to_mv(1.2345) == 1235
    assert P.volts_to_mv(12.0) == 10000 and P.volts_to_mv(-12.0) == -10000
    assert P.volts_to_mv(float("nan")) == 0
    assert P.mv_to_volts(-2500) == -2.5


def test_dac_scaling():
    assert P.mv_to_dac(0) == (2048, False)
    assert P.mv_to_dac(-10000) == (0, False)
    assert P.mv_to_dac(10000) == (4095, False)  # +10 V is one LSB beyond the DAC
    assert P.mv_to_dac(10001) == (4095, True)
    assert P.mv_to_dac(9995) == (4095, False)
    assert P.mv_to_dac(-10001) == (0, True)
    assert P.mv_to_dac(-32768) == (0, True)
    for code in range(0, 4096):
        mv = P.dac_to_mv_int(code)
        assert P.mv_to_dac(mv) == (code, False)     # round trip is exact
        assert abs(mv - P.dac_to_mv(code)) <= 0.5
    for mv in range(-10000, 9996, 7):
        code, sat = P.mv_to_dac(mv)
        assert not sat and abs(P.dac_to_mv(code) - mv) <= P.DAC_MV_PER_LSB / 2 + 1e-9


def test_configure_validation():
    assert P.validate_configure(P.Configure())
    assert P.validate_configure(P.Configure(1250, 20))
    assert not P.validate_configure(P.Configure(1024, 20))   # 1e6 / 1024 not integral
    assert not P.validate_configure(P.Configure(1000, 0))
    assert not P.validate_configure(P.Configure(3000, 20))


def test_line_budget():
    """The numbers quoted in docs/serial-protocol.md."""
    assert P.line_load(1000, 1_000_000) == pytest.approx(0.23)
    assert P.line_load(1250, 1_000_000) == pytest.approx(0.2875)
    assert P.line_load(1250, 500_000) == pytest.approx(0.575)
    assert P.line_load(1250, 250_000) > 1.0          # does not fit
    assert P.line_load(1000, 250_000) == pytest.approx(0.92)
    assert P.line_load(1000, 1_000_000, P.FRAME_SIZE[P.T_COMMAND]) == pytest.approx(0.09)
    assert P.max_rate_hz(115200) == pytest.approx(500.87, abs=0.01)


def test_decoder_speed():
    """Decode 1 s of 1.25 kHz telemetry well within 1 s (generous bound for slow CI)."""
    import time
    data = b"".join(P.encode_sample(i, i, -i, 800 * i, 3, i, 0) for i in range(1250))
    d = P.FrameDecoder(accept=P.DEVICE_TO_HOST)
    t0 = time.perf_counter()
    n = 0
    for k in range(0, len(data), 64):   # USB-sized chunks
        n += len(d.feed(data[k:k + 64]))
    dt = time.perf_counter() - t0
    assert n == 1250 and d.bad_frames == 0
    assert dt < 0.25, f"decoder too slow: {dt:.3f} s per second of data"
