"""The firmware image in the loop: build/pendubot.elf on simavr's ATmega2560 with the shield
modelled around it (firmware/emu) and pendubot_model's arm behind it, over a real pty.

What only the image can show: it boots and streams frames the driver decodes, its DAC output
moves the arm and its decoders follow it, the command watchdog, the supply cut-off and the
DAC fault paths drop the amplifier-enable pin (the hardware cut-off) and report it, a dead
sample timer resets the MCU through the AVR watchdog, garbage on the UART does not stall
sampling, and virtual_arduino (the Python model) follows it.
Device times are the image's own (SAMPLE.t_us), so the assertions hold on a loaded machine.
"""
import json
import math
import random
import re
import subprocess
import time

import pytest

from _emulated_common import FIRMWARE, Board, build, needs_emulator

serial = pytest.importorskip('serial')

from pendubot_driver import protocol as P  # noqa: E402

pytestmark = [pytest.mark.process, needs_emulator]

PERIOD_US = 1000


@pytest.fixture(scope='module')
def build_dir(tmp_path_factory):
    return build(tmp_path_factory.mktemp('emu'))


@pytest.fixture
def boards(build_dir, tmp_path):
    started = []

    def start(*args):
        b = Board(build_dir, tmp_path / f'emu{len(started)}', *args)
        started.append(b)
        return b
    yield start
    for b in started:
        b.stop()


class Link:
    """The host end of the pty: frames out, frames in (what the driver does, by hand)."""

    def __init__(self, path):
        self.port = serial.Serial(path, 1000000, timeout=0.01)
        self.dec = P.FrameDecoder()
        self.seq = P.SeqCounter()
        self.frames = []

    def send(self, msg):
        seq = self.seq.next()
        self.port.write(msg.encode(seq) if isinstance(msg, P.Message) else msg(seq))
        return seq

    def read(self):
        got = self.dec.feed(self.port.read(self.port.in_waiting or 1))
        self.frames += got
        return got

    def until(self, pred, timeout=5.0, answer=None):
        """Read until pred(frame) holds; answer(sample) is sent after each SAMPLE."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for f in self.read():
                if f.type == P.T_SAMPLE and answer is not None:
                    m = answer(f.msg)
                    if m is not None:
                        self.send(m)
                if pred(f):
                    return f
        raise AssertionError(f'timed out; last frames {self.frames[-5:]}')

    def request(self, msg, timeout=5.0, answer=None, retry=0.5):
        """Send and wait for its ACK / NAK (or PONG). The firmware drops a reply its TX ring
        has no room for (device.c: "the host times out and retries"; a test process held up
        on a loaded machine lets the samples fill it), so a request unanswered for `retry` s
        is sent again under a new seq, as the driver does, until `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            seq = self.send(msg)
            try:
                return self.until(
                    lambda f, seq=seq: f.type in (P.T_ACK, P.T_NAK, P.T_PONG)
                    and getattr(f.msg, 'acked_seq', getattr(f.msg, 'rejected_seq', seq)) == seq,
                    max(0.0, min(retry, deadline - time.monotonic())), answer)
            except AssertionError:
                if time.monotonic() >= deadline:
                    raise

    def samples(self, since=0):
        return [f.msg for f in self.frames[since:] if f.type == P.T_SAMPLE]

    def close(self):
        self.port.close()


@pytest.fixture
def link_to(request):
    links = []

    def connect(board):
        link = Link(board.link)
        links.append(link)
        link.until(lambda f: f.type == P.T_SAMPLE)
        return link
    yield connect
    for link in links:
        link.close()


def command(mv):
    return lambda seq: P.encode_command(seq, mv)


def enabled(s):
    return bool(s.flags & P.FLAG_ENABLED)


def test_boots_and_streams_frames_the_driver_decodes(boards, link_to):
    board = boards()
    link = link_to(board)
    pong = link.request(lambda seq: P.encode_ping(seq, 4242))
    assert pong.type == P.T_PONG and pong.msg.nonce == 4242
    assert pong.msg.protocol_version == P.PROTOCOL_VERSION
    assert (pong.msg.fw_major, pong.msg.fw_minor, pong.msg.fw_patch) == P.FIRMWARE_VERSION
    assert (pong.msg.sample_rate_hz, pong.msg.watchdog_ms, pong.msg.cpr1, pong.msg.cpr2) == (
        1000, 50, 8192, 4096)
    n0 = len(link.frames)
    link.until(lambda f: len(link.samples(n0)) >= 200)
    s = link.samples(n0)
    assert all(b.t_us - a.t_us == PERIOD_US for a, b in zip(s, s[1:])), 'a sample is missing'
    # the start-up write of 0 V was taken (no DAC_FAULT), the supply is up, nothing enabled
    assert {x.flags for x in s} == {P.FLAG_SUPPLY_OK}
    assert {(x.count1, x.count2, x.out_mv) for x in s} == {(0, 0, 0)}   # hanging at rest


def _commanded(link, rate, watchdog_ms, mv, n):
    """CONFIGURE, ENABLE, then n samples each answered with COMMAND mv; those samples.
    (A watchdog_ms far above the period: the test process is no real-time host.)"""
    assert link.request(P.Configure(rate, watchdog_ms, 8192, 4096)).type == P.T_ACK
    assert link.request(P.Enable()).type == P.T_ACK
    n0 = len(link.frames)
    link.until(lambda f: len(link.samples(n0)) >= n, answer=lambda s: P.Command(mv))
    return link.samples(n0)


def test_dac_output_moves_the_arm_and_the_decoders_follow(boards, link_to):
    """ENABLE, then +2 V: the amplifier pin rises, the shoulder swings the positive way
    (counts up, the elbow lagging back), out_mv is the DAC code's voltage; DISABLE drops the
    pin."""
    board = boards()
    link = link_to(board)
    s = _commanded(link, 1250, 1000, 2000, 250)
    assert all(b.t_us - a.t_us == 800 for a, b in zip(s, s[1:]))
    assert s[-1].flags & P.FLAG_ENABLED
    assert s[-1].out_mv == P.dac_to_mv_int(P.mv_to_dac(2000)[0])
    assert s[-1].count1 > 100 and s[-1].count2 < -100, s[-1]
    assert link.request(P.Disable()).type == P.T_ACK
    time.sleep(0.1)
    assert [on for _, on in board.amp()] == [False, True, False]


def test_command_watchdog_drops_the_output_within_watchdog_ms(boards, link_to):
    """The driver stops answering: 50 ms (watchdog_ms) of the image's time after it took the
    last COMMAND the output is 0 V, WATCHDOG_TRIPPED is set and the amplifier pin is low."""
    board = boards()
    link = link_to(board)
    assert all(enabled(x) for x in _commanded(link, 1000, 50, 1500, 200))
    last = link.send(command(1500)) & 0xFF
    n1 = len(link.frames)
    link.until(lambda f: f.type == P.T_SAMPLE and f.msg.flags & P.FLAG_WATCHDOG_TRIPPED)
    s = link.samples(n1)
    took = next(x for x in s if x.cmd_seq == last)        # the first tick after it arrived
    trip = next(x for x in s if x.flags & P.FLAG_WATCHDOG_TRIPPED)
    assert not enabled(trip) and trip.out_mv == 0
    assert all(enabled(x) and x.out_mv == 1499 for x in s if x.t_us < trip.t_us and x is not s[0])
    assert 49_000 <= trip.t_us - took.t_us <= 51_000, (took, trip)
    time.sleep(0.1)
    assert [on for _, on in board.amp()] == [False, True, False]


HOLD = lambda s: P.Command(1000)  # noqa: E731  the host's answer to each sample


def _cut_at_3s(link, fault, ticks):
    """Enabled and commanded from before the fault injected at 3 s (emulated): the first
    sample with fault(sample) has the output off, within `ticks` ticks of 3 s. A 1 s
    command watchdog: a test process stalled by a loaded machine does not trip it first."""
    assert link.request(P.Configure(1000, 1000, 8192, 4096)).type == P.T_ACK
    assert link.request(P.Enable()).type == P.T_ACK
    n0 = len(link.frames)
    link.until(lambda f: f.type == P.T_SAMPLE and fault(f.msg), timeout=10, answer=HOLD)
    s = link.samples(n0)
    # until() reads the link in batches: cut at the first sample with the fault, the ones
    # after it in the same batch are not the cut
    s = s[:next(i for i, x in enumerate(s) if fault(x)) + 1]
    assert s[0].t_us < 3_000_000, 'the board started too late for the fault at 3 s'
    assert all(enabled(x) for x in s[1:-1]), [x for x in s if not enabled(x)][:3]
    cut = s[-1]
    assert not enabled(cut) and cut.out_mv == 0
    assert 3_000_000 <= cut.t_us <= 3_000_000 + ticks * PERIOD_US, cut
    return cut


def test_supply_sag_cuts_the_output_and_enable_is_refused(boards, link_to):
    board = boards('--sag-at', '3.0', '--sag-for', '1.0', '--sag-volts', '9.5')
    link = link_to(board)
    # ADC conversions run one tick ahead, debounced over 3 samples
    _cut_at_3s(link, lambda s: not s.flags & P.FLAG_SUPPLY_OK, ticks=6)
    nak = link.request(P.Enable(), answer=HOLD)
    assert nak.type == P.T_NAK and nak.msg.code == P.NAK_SUPPLY_LOW
    link.until(lambda f: f.type == P.T_SAMPLE and f.msg.flags & P.FLAG_SUPPLY_OK, timeout=10)
    assert link.request(P.Enable()).type == P.T_ACK
    assert [on for _, on in board.amp()][:3] == [False, True, False]


@pytest.mark.parametrize('fault', ['nak', 'hang'])
def test_dac_fault_is_reported_and_the_amplifier_disabled(boards, link_to, fault):
    """The MCP4725 stops acknowledging (nak) or holds the bus (hang) at 3 s: within
    DAC_FAULT_TICKS (3) ticks DAC_FAULT is set and the pin is low; ENABLE is refused while
    the writes fail, and accepted once the DAC takes them again."""
    board = boards(f'--dac-{fault}-at', '3.0', f'--dac-{fault}-for', '1.0')
    link = link_to(board)
    _cut_at_3s(link, lambda s: s.flags & P.FLAG_DAC_FAULT, ticks=5)
    time.sleep(0.1)
    assert [on for _, on in board.amp()] == [False, True, False]
    nak = link.request(P.Enable())
    assert nak.type == P.T_NAK and nak.msg.code == P.NAK_DAC_FAULT
    link.until(lambda f: f.type == P.T_SAMPLE and f.msg.t_us > 4_010_000, timeout=10)
    assert link.request(P.Enable()).type == P.T_ACK
    link.until(lambda f: f.type == P.T_SAMPLE and enabled(f.msg)
               and not f.msg.flags & P.FLAG_DAC_FAULT)


def test_a_dead_sample_timer_resets_the_mcu_through_the_avr_watchdog(boards, link_to):
    """The sample timer's interrupt stops at 3 s with the output on: nothing pets the AVR
    watchdog, which resets the MCU ~64 ms later (WDTO_60MS); the reset drops the amplifier
    pin, and the image comes back from 0 with WDT_RESET in every sample, disabled. Until
    the reset the DAC holds its last output: the window the hardware watchdog bounds."""
    board = boards('--timer-stop-at', '3.0')
    link = link_to(board)
    _commanded(link, 1000, 1000, 1000, 10)
    link.until(lambda f: f.type == P.T_SAMPLE and f.msg.flags & P.FLAG_WDT_RESET,
               timeout=10, answer=HOLD)
    s = link.samples()
    before, after = s[-2], s[-1]
    assert enabled(before) and before.out_mv == 1001
    assert 2_990_000 < before.t_us <= 3_000_000 + PERIOD_US, before   # its last sample
    assert after.t_us == PERIOD_US and not enabled(after) and after.out_mv == 0
    assert after.flags == P.FLAG_SUPPLY_OK | P.FLAG_WDT_RESET
    time.sleep(0.1)
    (reset,) = [float(t) for t in board.kind('RESET')]
    assert 0.055 <= reset - 3.0 <= 0.070, reset
    assert board.amp()[-1] == (reset, False) and board.amp()[-2][1]


def test_the_sample_isr_stays_within_its_static_worst_case(boards, link_to, build_dir):
    """The emulator's cycle counter over the sample ISR (vector to return, the interrupts
    nested after its sei not counted), with a COMMAND per sample at 1.25 kHz, against
    ``make cycles``' longest path over the disassembly."""
    text = subprocess.run(['make', '-s', '-C', str(FIRMWARE), f'BUILD={build_dir}', 'cycles'],
                          capture_output=True, text=True, timeout=120).stdout
    worst = int(re.search(r'worst-case (\d+) cycles', text).group(1))
    board = boards()
    link = link_to(board)
    _commanded(link, 1250, 1000, 1500, 1500)
    n = len(board.kind('ISR'))
    link.until(lambda f: len(board.kind('ISR')) > n, answer=HOLD)
    isr = json.loads(board.kind('ISR')[-1])
    assert isr['isr_count'] > 1500
    assert worst / 2 < isr['own_cycles_median'] <= isr['own_cycles_max'] <= worst, (isr, text)


def test_garbage_on_the_uart_does_not_stall_sampling(boards, link_to):
    board = boards()
    link = link_to(board)
    rng = random.Random(3)
    n0 = len(link.frames)
    t_end = time.monotonic() + 1.0
    while time.monotonic() < t_end:
        link.port.write(bytes(rng.randrange(256) for _ in range(2000)))
        link.read()
    link.port.reset_output_buffer()
    n1 = len(link.frames)
    link.until(lambda f: len(link.samples(n1)) >= 100)
    s = link.samples(n0)
    assert len(s) > 800
    assert all(b.t_us - a.t_us == PERIOD_US for a, b in zip(s, s[1:])), 'sampling stalled'
    assert any(x.flags & P.FLAG_RX_ERROR for x in s)
    pong = link.request(lambda seq: P.encode_ping(seq, 7))
    assert pong.msg.rx_errors > 0
    assert board.proc.poll() is None


def test_virtual_arduino_follows_the_image(boards, link_to):
    """The image swings the arm under a sine of commands; virtual_arduino's Device (in
    process) is given, each period, the output the image reports it applied: the same flags,
    the same out_mv and device times, and encoder counts within a few counts after 1.5 s of
    swinging (the image's DAC takes its write ~75 us after the tick)."""
    from pendubot_model import load_plant
    from pendubot_sim.virtual_arduino import Device
    from pendubot_driver.link import SEED001_KA, SEED001_KT, gains_from_plant

    rate, n = 500, 750
    plant = load_plant('block1996_energy')
    cpr = plant.counts_per_rev
    board = boards('--plant', 'block1996_energy')
    link = link_to(board)
    assert link.request(P.Configure(rate, 50, *cpr)).type == P.T_ACK
    assert link.request(P.Enable()).type == P.T_ACK
    n0 = len(link.frames)
    k = iter(range(10 ** 9))
    link.until(lambda f: len(link.samples(n0)) >= n, timeout=20, answer=lambda s: P.Command(
        int(3000 * math.sin(2 * math.pi * next(k) / rate))))
    image = link.samples(n0)[:n]

    dev = Device(plant, *gains_from_plant(plant, SEED001_KT, SEED001_KA), cpr, (1, 1),
                 (0, 0, 0, 0))
    seq = P.SeqCounter()
    dev.receive(P.encode_configure(seq.next(), rate, 50, *cpr))
    dev.receive(P.encode_enable(seq.next()))
    t0 = image[0].t_us
    for i, e in enumerate(image):
        dev.receive(P.encode_command(seq.next(), e.out_mv))
        m = P.decode_one(dev.tick()).msg
        assert (m.flags, m.out_mv, m.t_us - 1_000_000 // rate) == (e.flags, e.out_mv,
                                                                  e.t_us - t0), (i, m, e)
        assert abs(m.count1 - e.count1) <= 3 and abs(m.count2 - e.count2) <= 3, (i, m, e)
    assert abs(image[-1].count1) > 500   # it did swing


def test_bad_input_is_refused_with_a_reason(build_dir, tmp_path):
    import subprocess
    import sys
    emu = build_dir / 'pendubot_emu'
    r = subprocess.run([str(emu), '--elf', str(tmp_path / 'none.elf')], capture_output=True,
                       text=True, timeout=10)
    assert r.returncode == 1 and 'cannot read the firmware elf' in r.stderr, r.stderr
    r = subprocess.run([str(emu), '--baud', '9600'], capture_output=True, text=True, timeout=10)
    assert r.returncode == 2 and 'usage' in r.stderr
    r = subprocess.run([sys.executable, '-m', 'pendubot_sim.emulated_board', '--build',
                        str(build_dir), '--supply', '30'], capture_output=True, text=True,
                       timeout=30)
    assert r.returncode == 2 and '--supply 30.0: want 0..20 V' in r.stderr, r.stderr
