"""The Python codec against the shared vectors (firmware/test/vectors.txt), and the C
codec against the same file via `make -C firmware host-test`, in one pytest run."""
import dataclasses
import os
import shutil
import subprocess
import sys

import pytest

from _serial_common import FIRMWARE, P, VECTORS

NAMES = {v: k for k, v in P.TYPE_NAMES.items()}


def _lines(kind):
    with open(VECTORS) as f:
        for line in f:
            parts = line.split()
            if parts and parts[0] == kind:
                yield parts[1:]


def test_vectors_file_is_current():
    sys.path.insert(0, os.path.join(FIRMWARE, "test"))
    try:
        import gen_vectors
    finally:
        sys.path.pop(0)
    with open(VECTORS) as f:
        assert f.read() == gen_vectors.generate(), \
            "stale: run python3 firmware/test/gen_vectors.py"


def test_frame_vectors():
    n = 0
    for parts in _lines("FRAME"):
        t = NAMES[parts[0]]
        seq = int(parts[1])
        fields = [int(x) for x in parts[2:-1]]
        raw = bytes.fromhex(parts[-1])
        msg = P.MESSAGE_TYPES[t](*fields)
        assert P.encode(msg, seq) == raw
        f = P.decode_one(raw)
        assert (f.type, f.seq) == (t, seq)
        assert [getattr(f.msg, x.name) for x in dataclasses.fields(f.msg)] == fields
        n += 1
    seen = {NAMES[p[0]] for p in _lines("FRAME")}
    assert seen == set(P.MESSAGE_TYPES), "every frame type has a vector"
    assert n >= 30


def test_crc_dac_config_vectors():
    for data, crc in _lines("CRC"):
        assert P.crc16(b"" if data == "-" else bytes.fromhex(data)) == int(crc, 16)
    for mv, code, sat in _lines("DAC"):
        assert P.mv_to_dac(int(mv)) == (int(code), bool(int(sat)))
    for code, mv in _lines("OUTMV"):
        assert P.dac_to_mv_int(int(code)) == int(mv)
    for *cfg, valid in _lines("CONFIG"):
        assert P.validate_configure(P.Configure(*map(int, cfg))) == bool(int(valid))


def test_stream_vectors():
    for hx, *counts in _lines("STREAM"):
        d = P.FrameDecoder()
        frames = d.feed(bytes.fromhex(hx))
        frames += d.flush()
        e = d.errors
        assert [len(frames), e["crc"], e["length"], e["unknown_type"], e["truncated"],
                d.skipped_bytes] == [int(c) for c in counts]


@pytest.mark.process
def test_firmware_host_test():
    """Builds firmware/test/test_protocol.c against protocol.c with the host gcc and runs
    it on the same vectors: the C and the Python codec agree byte for byte."""
    if shutil.which("gcc") is None or shutil.which("make") is None:
        pytest.skip("gcc/make not installed")
    r = subprocess.run(["make", "-C", FIRMWARE, "host-test"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert " 0 failures" in r.stdout, r.stdout
