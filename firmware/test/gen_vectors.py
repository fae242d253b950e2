#!/usr/bin/env python3
"""Generate firmware/test/vectors.txt from the Python codec (the shared test vectors).

    python3 firmware/test/gen_vectors.py            # rewrite vectors.txt
    python3 firmware/test/gen_vectors.py --check    # exit 1 if vectors.txt is stale

The C host test (test_protocol.c) and tests/test_serial_vectors.py both read the file, so
the firmware codec and the Python codec are checked against the same bytes.

Line formats (fields are decimal, frames/streams are lowercase hex, '#' starts a comment):
    CRC    <data-hex> <crc16-hex4>
    FRAME  <TYPE> <seq> <field>... <frame-hex>        fields in payload order
    DAC    <mv> <code> <saturated>
    OUTMV  <code> <mv>
    CONFIG <rate_hz> <watchdog_ms> <cpr1> <cpr2> <valid>
    STREAM <hex> <frames> <crc> <length> <unknown_type> <truncated> <skipped>
           (decoded with every type accepted, counters read after flushing)
"""
import dataclasses
import os
import random
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
try:
    from pendubot_driver import protocol as P
except ImportError:  # running from a source checkout without the package installed
    sys.path.insert(0, os.path.join(HERE, "..", "..", "src", "pendubot_driver"))
    from pendubot_driver import protocol as P

OUT = os.path.join(HERE, "vectors.txt")


def frame_line(msg, seq):
    vals = [getattr(msg, f.name) for f in dataclasses.fields(msg)]
    return " ".join(["FRAME", P.TYPE_NAMES[msg.TYPE], str(seq)] + [str(v) for v in vals]
                    + [P.encode(msg, seq).hex()])


def messages(rng):
    I32 = (-2**31, 2**31 - 1)
    yield P.Ping(0), 0
    yield P.Ping(0xFFFF), 255
    yield P.Ping(0x1234), 17
    for mv in (0, 1, -1, 10000, -10000, 32767, -32768, 2500, -4321):
        yield P.Command(mv), rng.randrange(256)
    yield P.Enable(), 3
    yield P.Disable(), 250
    yield P.Configure(1000, 50, 8192, 4096), 1
    yield P.Configure(1250, 20, 8192, 4096), 2
    yield P.Configure(65535, 65535, 2**32 - 1, 2**32 - 1), 255
    yield P.Sample(0, 0, 0, 0, 0, 0), 0
    yield P.Sample(I32[0], I32[1], 2**32 - 1, 0xFF, 255, -32768), 255
    yield P.Sample(I32[1], I32[0], 123456789, 0x03, 42, 32767), 128
    # payload bytes that contain the sync pair (A5 5A) must not confuse anyone
    yield P.Sample(0x5AA55AA5, 0x00A55A00, 0xA55A, 0xA5, 0x5A, 0x5AA5), 0xA5
    for _ in range(12):
        yield P.Sample(rng.randint(*I32), rng.randint(*I32), rng.randrange(2**32),
                       rng.randrange(256), rng.randrange(256), rng.randint(-32768, 32767)), \
            rng.randrange(256)
    yield P.Pong(), 0
    yield P.Pong(1, 2, 3, 4, 1250, 20, 8192, 4096, 0xBEEF, 65535), 9
    yield P.Ack(P.T_ENABLE, 7), 10
    yield P.Ack(P.T_CONFIGURE, 255), 11
    yield P.Nak(P.T_CONFIGURE, 3, P.NAK_BAD_VALUE), 12
    yield P.Nak(0x81, 200, P.NAK_UNKNOWN_TYPE), 13
    yield P.Nak(P.T_ENABLE, 14, P.NAK_DAC_FAULT), 14
    yield P.Sample(100, -100, 8000, P.FLAG_SUPPLY_OK | P.FLAG_DAC_FAULT, 9, 0), 15


def stream_cases(rng):
    good = [P.encode(P.Sample(i, -i, 800 * i, 3, i, i), i) for i in range(4)]
    cmd = P.encode(P.Command(-1234), 77)
    cases = [
        good[0] + good[1],
        b"\x00\xff\xa5" + good[0] + b"\x5a\x5a",                     # garbage around
        good[0][:10] + good[1],                                    # truncated, then good
        bytes([good[0][0], good[0][1], 200]) + good[2],            # LEN > MAX_PAYLOAD
        good[0][:7] + bytes([good[0][7] ^ 0x01]) + good[0][8:] + cmd,  # bit flip
        P.encode_frame(0x42, 5, b"\x01\x02") + good[3],            # unknown type
        P.encode_frame(P.T_SAMPLE, 6, b"\x00" * 4) + cmd,          # wrong length for type
        good[1] + good[1],                                         # replay
        good[2] + good[0][:12],                                    # trailing partial frame
        b"\xa5",                                                   # lone sync0 at end
        b"\xa5\x5a",
    ]
    for _ in range(8):  # random mixtures
        parts = []
        for _ in range(rng.randrange(2, 7)):
            r = rng.random()
            f = rng.choice(good + [cmd])
            if r < 0.4:
                parts.append(f)
            elif r < 0.6:
                parts.append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 9))))
            elif r < 0.8:
                parts.append(f[:rng.randrange(1, len(f))])
            else:
                b = bytearray(f)
                b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
                parts.append(bytes(b))
        cases.append(b"".join(parts))
    cases.append(good[0][:3] + cmd)  # short frame hidden behind a long candidate
    for data in cases:
        d = P.FrameDecoder()
        frames = d.feed(data)
        frames += d.flush()
        e = d.errors
        yield "STREAM %s %d %d %d %d %d %d" % (data.hex(), len(frames), e["crc"], e["length"],
                                               e["unknown_type"], e["truncated"],
                                               d.skipped_bytes)


def generate():
    rng = random.Random(4)
    lines = ["# Pendubot serial protocol test vectors, protocol version %d." % P.PROTOCOL_VERSION,
             "# GENERATED by firmware/test/gen_vectors.py from pendubot_driver.protocol;"
             " do not edit.",
             "# Formats: see the docstring of gen_vectors.py."]
    for data in (b"123456789", b"", b"\x00", b"\xa5\x5a", bytes(range(256))):
        lines.append("CRC %s %04x" % (data.hex() or "-", P.crc16(data)))
    for msg, seq in messages(rng):
        lines.append(frame_line(msg, seq))
    for mv in sorted({-32768, -20000, -10001, -10000, -9999, -5000, -3, -2, -1, 0, 1, 2, 3,
                      4, 5, 1250, 5000, 9990, 9993, 9995, 9997, 9998, 10000, 10001, 32767}
                     | {rng.randint(-11000, 11000) for _ in range(20)}):
        code, sat = P.mv_to_dac(mv)
        lines.append("DAC %d %d %d" % (mv, code, int(sat)))
    for code in (0, 1, 2047, 2048, 2049, 3000, 4094, 4095):
        lines.append("OUTMV %d %d" % (code, P.dac_to_mv_int(code)))
    for cfg in ((1000, 50, 8192, 4096), (1250, 20, 8192, 4096), (2000, 1, 1, 1),
                (49, 50, 1, 1), (2001, 50, 1, 1), (1024, 50, 1, 1), (1000, 0, 1, 1),
                (1000, 5001, 1, 1), (1000, 50, 0, 1), (1000, 50, 1, 0), (50, 5000, 1, 1)):
        lines.append("CONFIG %d %d %d %d %d" % (cfg + (int(P.validate_configure(P.Configure(*cfg))),)))
    lines.extend(stream_cases(rng))
    return "\n".join(lines) + "\n"


def main():
    text = generate()
    if "--check" in sys.argv:
        with open(OUT) as f:
            if f.read() != text:
                print("vectors.txt is stale: run python3 firmware/test/gen_vectors.py")
                return 1
        return 0
    with open(OUT, "w") as f:
        f.write(text)
    print("wrote", OUT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
