"""Frames through a real pseudo-terminal with pyserial, byte-exact, at high rate."""
import os
import threading
import time
import tty

import pytest

from _serial_common import P

serial = pytest.importorskip("serial")

N_SAMPLES = 5000  # 4 s of telemetry at 1.25 kHz, sent as fast as the pty takes it


@pytest.fixture
def pty_pair():
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    name = os.ttyname(slave)
    port = serial.Serial(name, baudrate=1_000_000, timeout=0.05)
    yield master, port
    port.close()
    os.close(slave)
    os.close(master)


def _write_all(fd, data, chunk=257):
    view = memoryview(data)
    while view:
        n = os.write(fd, view[:chunk])
        view = view[n:]


def test_device_to_host_through_pty(pty_pair):
    master, port = pty_pair
    samples = [P.Sample(i, -3 * i, 800 * i, P.FLAG_ENABLED | P.FLAG_SUPPLY_OK, i & 0xFF,
                        (i * 7) % 20001 - 10000) for i in range(N_SAMPLES)]
    wire = b"".join(P.encode(s, i) for i, s in enumerate(samples))
    t = threading.Thread(target=_write_all, args=(master, wire), daemon=True)
    d = P.FrameDecoder(accept=P.DEVICE_TO_HOST)
    got, raw = [], bytearray()
    t0 = time.perf_counter()
    t.start()
    deadline = t0 + 30
    while len(got) < N_SAMPLES and time.perf_counter() < deadline:
        chunk = port.read(port.in_waiting or 1)
        raw += chunk
        got += d.feed(chunk)
    dt = time.perf_counter() - t0
    t.join(5)
    assert bytes(raw) == wire                     # byte-exact through the tty layer
    assert [f.msg for f in got] == samples
    assert d.bad_frames == 0 and d.skipped_bytes == 0 and d.seq_lost == 0
    rate = N_SAMPLES / dt
    assert rate > 1250, f"only {rate:.0f} samples/s through the pty"


def test_host_to_device_through_pty(pty_pair):
    master, port = pty_pair
    n = 3000
    wire = b"".join(P.encode_command(i + 3, (i * 13) % 20001 - 10000) for i in range(n))
    wire = P.encode_ping(0, 42) + P.encode_configure(1, 1250, 20) + P.encode_enable(2) + wire
    d = P.FrameDecoder(accept=P.HOST_TO_DEVICE)
    got = []
    done = threading.Event()

    def reader():
        while not done.is_set() or len(got) < n + 3:
            try:
                chunk = os.read(master, 4096)
            except OSError:
                break
            got.extend(d.feed(chunk))
            if len(got) >= n + 3:
                break

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    port.write(wire)
    port.flush()
    done.set()
    t.join(20)
    assert len(got) == n + 3
    assert got[0].msg == P.Ping(42) and got[1].msg == P.Configure(1250, 20)
    assert got[2].msg == P.Enable()
    assert [f.msg.millivolts for f in got[3:]] == [(i * 13) % 20001 - 10000 for i in range(n)]
    assert d.bad_frames == 0 and d.seq_lost == 0
