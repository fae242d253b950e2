"""The device session of the driver, without ROS: one connection to the I/O module
(docs/serial-protocol.md) through a ``Transport``, on an explicit clock.

``Session`` does the handshake, matches ACK/NAK to requests, reads and dispatches frames,
answers every SAMPLE (COMMAND with the torque gate's effort, or ENABLE / zero + DISABLE as
the state asks), re-enables after a device watchdog trip or a supply sag, re-zeroes at rest
after a device reset, reconnects, and keeps the link and latency statistics.  What it
learns goes to its owner through ``SessionEvents`` (samples to publish, the applied
effort, a lost zero, log lines).  The lifecycle node (driver_node.py) wraps one;
docs/driver.md, "The session without ROS", shows one driven by hand.

Threads: ``poll()`` belongs to one thread (the reader); ``activate``, ``deactivate``,
``safe_output`` and ``rezero`` may be called from another while it runs.  Writes go
through ``wlock``; a request that needs an ACK is matched by the reader (or, with no
``reader`` thread, by the caller pumping ``poll()`` itself).  ``glock`` guards ``gate``
and is never held together with ``wlock``.
"""
from __future__ import annotations

import random
import threading
import time
from dataclasses import dataclass
from typing import Callable, List, NamedTuple, Optional, Protocol, Sequence, Tuple

from pendubot_model import TorqueGate

from . import link as L
from . import protocol as P

ENABLE_RETRY = 0.3     # s between ENABLEs while active and not enabled
DISABLE_RETRY = 0.1    # s between zero + DISABLEs while inactive and still enabled
ENABLE_TIMEOUT = 0.5   # s for the ACK of the ENABLE of activate
DISABLE_TIMEOUT = 0.3  # s for the ACK of a DISABLE that is waited for


class LinkError(Exception):
    pass


class Transport(Protocol):
    """Bytes to and from the device.  ``read`` waits a short while (a serial timeout) and
    returns what came, b'' when nothing did; ``read`` and ``write`` raise on a dead port."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def discard_input(self) -> None: ...

    def read(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...


class SerialTransport:
    """A serial port through pyserial (exclusive, 10 ms read timeout)."""

    def __init__(self, port: str, baud: int) -> None:
        self.port, self.baud = port, int(baud)
        self.ser = None

    def open(self) -> None:
        import serial
        ser = serial.Serial()
        ser.port = self.port
        ser.baudrate = self.baud
        ser.timeout = 0.01
        ser.write_timeout = 0.05
        ser.exclusive = True
        ser.open()
        self.ser = ser

    def close(self) -> None:
        ser, self.ser = self.ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001
                pass

    def discard_input(self) -> None:
        try:
            self.ser.reset_input_buffer()
        except Exception:  # noqa: BLE001
            pass

    def read(self) -> bytes:
        ser = self.ser
        return ser.read(ser.in_waiting or 1)

    def write(self, data: bytes) -> None:
        self.ser.write(data)


@dataclass
class SessionConfig:
    """What a session needs (the driver's parameters of the same names, docs/driver.md):
    ``rate`` = sample_rate (Hz), ``wd_ms`` = watchdog_timeout in whole ms, ``cpr`` =
    counts_per_rev, ``sign`` = joint_sign, ``zero_pose`` = zero_pose; ``port`` names the
    device in messages only."""
    port: str
    rate: int
    wd_ms: int
    cpr: Sequence[int]
    sign: Sequence[int]
    kt: float
    ka: float
    v_limit: float
    rest_time: float
    rest_tolerance: int
    link_timeout: float
    reconnect_period: float
    ping_period: float
    zero_pose: Sequence[float] = (0.0, 0.0)

    def check(self) -> None:
        """Raises ValueError(why) for a configuration the device or the scaling refuses."""
        why = L.check_config(self.rate, self.wd_ms, self.cpr)
        if why:
            raise ValueError(why)
        if not (self.kt > 0 and self.ka > 0):
            raise ValueError('kt and ka must be > 0')
        if not 0 < self.v_limit <= 10.0:
            raise ValueError('v_limit must be in (0, 10] V')
        L.EncoderZero(self.cpr, self.sign, self.zero_pose)  # validates


class JointSample(NamedTuple):
    """A SAMPLE with a valid zero: what joint_states carries."""
    now: float                  # receive time, s (the session clock)
    stamp: float                # device latch time on the wall clock, s
    position: Tuple[float, float]   # rad
    effort: float               # N*m applied at the latch (SAMPLE.out_mv)
    sample: P.Sample


class SessionEvents:
    """The owner's side; every method is called from the thread that runs ``poll()``
    (``log`` also from the caller of activate/deactivate/rezero)."""

    def log(self, level: str, text: str) -> None:
        """``level``: 'info', 'warn' or 'error' (throttling is done by the session)."""

    def joint_sample(self, js: JointSample) -> bool:
        """Publish ``js``; return whether it went out (counted as published)."""
        return True

    def applied(self, js: JointSample, effort: float) -> None:
        """The torque (N*m) sent in answer to ``js`` (0 when none)."""

    def zero_lost(self) -> None:
        """The device reset while active: the owner deactivates."""

    def rezeroed(self) -> None:
        """``auto_rezero`` set the zero."""


class _Pending:
    def __init__(self, type_: int, seq: int) -> None:
        self.type, self.seq = type_, seq
        self.event = threading.Event()
        self.result: Optional[Tuple[str, int]] = None   # ('ack', 0) or ('nak', code)


class Session:
    """One device session.  ``clock()`` is monotonic seconds (the gate's clock too),
    ``wall()`` the clock of the sample stamps.  Policy attributes, read where used:
    ``handshake_timeout`` (s), ``reenable_after_trip``, ``auto_rezero``."""

    def __init__(self, gate: TorqueGate, events: Optional[SessionEvents] = None,
                 clock: Callable[[], float] = time.monotonic,
                 wall: Callable[[], float] = time.time,
                 rng: Optional[random.Random] = None) -> None:
        self.gate = gate
        self.glock = threading.Lock()
        self.events = events or SessionEvents()
        self.clock, self.wall = clock, wall
        self.rng = rng or random.Random()
        self.handshake_timeout = 1.0
        self.reenable_after_trip = True
        self.auto_rezero = False
        self.reader: Optional[threading.Thread] = None
        self.cfg: Optional[SessionConfig] = None
        self.transport: Optional[Transport] = None
        self.is_open = False
        self.dec = P.FrameDecoder(accept=P.DEVICE_TO_HOST)
        self.tx_seq = P.SeqCounter()
        self.wlock = threading.Lock()
        self.health = L.LinkHealth()
        self.latency = L.LatencyTracker()
        self.ping_rtt = L.Window()
        self.device_clock = L.DeviceClock()
        self.device_gate = L.CommandGate()
        self.zero: Optional[L.EncoderZero] = None
        self.rest = L.RestDetector()
        self.active = False           # output wanted
        self.last_sample: Optional[P.Sample] = None
        self.last_flags = 0
        self.pong: Optional[P.Pong] = None
        self.pending: Optional[_Pending] = None
        self.ping_nonce = None
        self.last_enable_try = 0.0
        self.last_disable_try = 0.0
        self._session = (None, None)   # (t_us, clock) of the last sample
        self._session_before = (None, None)
        self._throttled = {}
        self._last_rx = self._next_ping = 0.0
        self._idle = 0.005

    # ------------------------------------------------------------------ logging -------
    def _log(self, level: str, text: str, throttle: float = 0.0, key: str = '') -> None:
        """Log through the owner; with ``throttle``, at most once per ``throttle`` s per
        ``key``."""
        if throttle > 0:
            now = self.clock()
            last = self._throttled.get(key)
            if last is not None and now - last < throttle:
                return
            self._throttled[key] = now
        self.events.log(level, text)

    # ------------------------------------------------------------------ lifecycle -----
    def configure(self, cfg: SessionConfig, transport: Transport) -> P.Sample:
        """Connect and zero at the first sample; raises LinkError (port closed, link down)."""
        self.cfg, self.transport = cfg, transport
        self.zero = L.EncoderZero(cfg.cpr, cfg.sign, cfg.zero_pose)
        self.rest = L.RestDetector(cfg.rest_time, cfg.rest_tolerance)
        self.health.timeout = cfg.link_timeout
        try:
            first = self.connect()
        except LinkError as exc:
            self.close(str(exc))
            raise
        self.zero.set(first.count1, first.count2)
        now = self.clock()
        self._last_rx = now
        self._next_ping = now + cfg.ping_period
        self._idle = max(0.005, 3.0 / cfg.rate)
        return first

    def activate_refusal(self) -> Optional[str]:
        """Why activate is refused now (None if it may go ahead)."""
        if self.health.state != L.UP:
            return f'activate refused: link {self.health.state} ({self.health.reason})'
        if not (self.zero and self.zero.valid):
            return ('activate refused: encoder zero unknown (device reset); hang the arm '
                    'at rest and call driver/rezero (or set auto_rezero)')
        return None

    def activate(self) -> bool:
        """ENABLE and stream commands; False (logged, output safe) when refused or NAKed."""
        why = self.activate_refusal()
        if why:
            self._log('error', why)
            return False
        self.active = True
        self.last_enable_try = self.clock()
        res = self._request(P.T_ENABLE, P.encode_enable, ENABLE_TIMEOUT)
        if res is None or res[0] != 'ack':
            self.active = False
            why = 'no ACK' if res is None else f'NAK code {res[1]}' + (
                {P.NAK_SUPPLY_LOW: ' (supply low)', P.NAK_DAC_FAULT: ' (DAC fault)'}.get(res[1], ''))
            self._log('error', f'activate: ENABLE failed: {why}')
            self.safe_output()
            return False
        return True

    def deactivate(self) -> None:
        self.active = False
        self.safe_output(wait=True)

    def close(self, reason: Optional[str] = None) -> None:
        """Close the port; with ``reason``, the link is down for it."""
        t, self.is_open = self.transport, False
        if t is not None:
            t.close()
        self.dec.flush()
        self.dec.reset()
        if reason is not None:
            self.health.down(self.clock(), reason)

    def rezero(self) -> Tuple[bool, str]:
        """Zero at the current counts: refused while active, with the link down or while
        the arm moves."""
        if self.zero is None or self.health.state != L.UP:
            return False, 'not configured / link down'
        if self.active:
            return False, 'refused while active: deactivate first'
        if not self.rest.at_rest:
            return False, (f'arm not at rest (still for {self.rest.rest_for():.2f} s of '
                           f'{self.rest.rest_time:g} s): let it hang still')
        s = self.last_sample
        self.zero.set(s.count1, s.count2)
        msg = f'zero set at counts ({s.count1}, {s.count2})'
        self._log('warn', 'rezero: ' + msg)
        return True, msg

    # ------------------------------------------------------------------ port ----------
    def _write(self, build, *args) -> int:
        """Frame with the next host SEQ and write; returns the SEQ.  Raises LinkError."""
        if not self.is_open:
            raise LinkError('port not open')
        with self.wlock:
            seq = self.tx_seq.next()
            try:
                self.transport.write(build(seq, *args))
            except Exception as exc:  # serial.SerialException, OSError
                self.health.c.write_errors += 1
                raise LinkError(f'write failed: {exc}') from exc
        return seq

    def _open(self) -> None:
        try:
            self.transport.open()
        except Exception as exc:  # noqa: BLE001
            raise LinkError(f'cannot open {self.cfg.port}: {exc}') from exc
        self.is_open = True

    def _read_frames(self, deadline: float) -> List[P.Frame]:
        """Handshake-time reader (``poll`` is not running)."""
        out: List[P.Frame] = []
        while not out and self.clock() < deadline:
            try:
                data = self.transport.read()
            except Exception as exc:  # noqa: BLE001
                raise LinkError(f'read failed: {exc}') from exc
            if data:
                out = self.dec.feed(data)
        return out

    def _await(self, pred, timeout: float):
        deadline = self.clock() + timeout
        while self.clock() < deadline:
            for fr in self._read_frames(deadline):
                r = pred(fr)
                if r is not None:
                    return r
        return None

    def connect(self) -> P.Sample:
        """Open, PING/PONG (protocol version), DISABLE, CONFIGURE, verify, first SAMPLE.
        Runs in whichever thread owns reading.  Raises LinkError; leaves the port open."""
        c = self.cfg
        self.health.opening()
        self.close()
        self._open()
        self.transport.discard_input()
        self.dec.reset()
        budget = float(self.handshake_timeout)
        t_end = self.clock() + budget
        pong = None
        while pong is None and self.clock() < t_end:
            nonce = self.rng.getrandbits(16)
            self._write(P.encode_ping, nonce)
            pong = self._await(lambda f, nonce=nonce: f.msg if f.type == P.T_PONG and f.msg.nonce == nonce
                               else None, 0.1)
        if pong is None:
            raise LinkError(f'no PONG from {c.port} within {budget:g} s (not the pendubot '
                            'firmware, wrong baud, or the board is still booting)')
        if pong.protocol_version != P.PROTOCOL_VERSION:
            raise LinkError(f'device speaks protocol {pong.protocol_version}, driver speaks '
                            f'{P.PROTOCOL_VERSION}: flash matching firmware')
        self.pong = pong

        def acked(type_, seq):
            def pred(f):
                if f.type == P.T_ACK and f.msg.acked_type == type_ and f.msg.acked_seq == seq:
                    return ('ack', 0)
                if f.type == P.T_NAK and f.msg.rejected_type == type_ and f.msg.rejected_seq == seq:
                    return ('nak', f.msg.code)
                return None
            return pred

        seq = self._write(P.encode_disable)
        if self._await(acked(P.T_DISABLE, seq), 0.3) is None:
            raise LinkError('DISABLE not acknowledged')
        seq = self._write(P.encode_configure, c.rate, c.wd_ms, c.cpr[0], c.cpr[1])
        r = self._await(acked(P.T_CONFIGURE, seq), 0.3)
        if r is None:
            raise LinkError('CONFIGURE not acknowledged')
        if r[0] == 'nak':
            raise LinkError(f'CONFIGURE refused (NAK code {r[1]})')
        nonce = self.rng.getrandbits(16)
        self._write(P.encode_ping, nonce)
        pong = self._await(lambda f: f.msg if f.type == P.T_PONG and f.msg.nonce == nonce
                           else None, 0.3)
        if pong is None or (pong.sample_rate_hz, pong.watchdog_ms, pong.cpr1, pong.cpr2) != (
                c.rate, c.wd_ms, c.cpr[0], c.cpr[1]):
            raise LinkError(f'device configuration does not match after CONFIGURE: {pong}')
        self.pong = pong
        first = self._await(lambda f: f.msg if f.type == P.T_SAMPLE else None,
                            max(0.1, 20.0 / c.rate))
        if first is None:
            raise LinkError('no SAMPLE after CONFIGURE')
        now = self.clock()
        self.device_clock.reset()
        self.latency.reset()
        self.health.up(now)
        self._session_before = self._session if self._session[0] is not None else (None, None)
        self._session = (first.t_us, now)
        return first

    # ------------------------------------------------------------------ safe state ----
    def safe_output(self, wait: bool = False) -> None:
        """Zero command + DISABLE (best effort; the device watchdog backs this up); with
        ``wait``, for the DISABLE's ACK."""
        self.device_gate.close()
        if not self.is_open:
            return
        try:
            self._write(P.encode_command, 0)
            if wait and self._can_wait():
                r = self._request(P.T_DISABLE, P.encode_disable, DISABLE_TIMEOUT)
                if r is None:
                    self._log('warn', 'DISABLE not acknowledged (device watchdog will zero '
                              'the output)')
            else:
                self._write(P.encode_disable)
        except LinkError as exc:
            self._log('warn', f'safe state: {exc}')

    def _can_wait(self) -> bool:
        r = self.reader
        return r is None or (r.is_alive() and r is not threading.current_thread())

    def _request(self, type_: int, build, timeout: float) -> Optional[Tuple[str, int]]:
        """Write a frame that the device ACKs/NAKs and wait for it to be matched."""
        if not self.is_open:
            return None
        with self.wlock:
            slot = _Pending(type_, self.tx_seq.next())
            self.pending = slot
            try:
                self.transport.write(build(slot.seq))
            except Exception as exc:  # noqa: BLE001
                self.health.c.write_errors += 1
                self.pending = None
                self._log('warn', f'write failed: {exc}')
                return None
        if self.reader is None:
            deadline = self.clock() + timeout
            while (not slot.event.is_set() and self.clock() < deadline
                   and self.health.state == L.UP and not self.poll()):
                pass
        else:
            slot.event.wait(timeout)
        self.pending = None
        return slot.result

    # ------------------------------------------------------------------ reading -------
    def poll(self) -> float:
        """One turn of the reader: reconnect while the link is down, else read, dispatch
        and answer what came.  Returns how long to wait before the next turn (s, 0 = at
        once)."""
        if self.health.state != L.UP:
            try:
                first = self.connect()
                self._on_reconnect(first)
                self._last_rx = self.clock()
            except LinkError as exc:
                self.close()
                if self.health.state != L.DOWN or self.health.reason != str(exc):
                    self._log('warn', f'link down, retrying every {self.cfg.reconnect_period:g} '
                              f's: {exc}', throttle=5.0, key='link down')
                self.health.down(self.clock(), str(exc))
                return self.cfg.reconnect_period
            return 0.0
        try:
            data = self.transport.read()
        except Exception as exc:  # noqa: BLE001 - SerialException/OSError/TypeError on close
            self.link_lost(f'port vanished: {exc}')
            return 0.0
        now, wall = self.clock(), self.wall()
        if data:
            self._last_rx = now
            frames = self.dec.feed(data)
        elif now - self._last_rx > self._idle:
            frames = self.dec.flush()
        else:
            frames = []
        try:
            for fr in frames:
                self._dispatch(fr, now, wall)
            if self.health.check(now):
                self.link_lost(f'no SAMPLE for {self.health.timeout * 1e3:.0f} ms')
                return 0.0
            period = self.cfg.ping_period
            if period > 0 and now >= self._next_ping:
                self._next_ping = now + period
                self.ping_nonce = (self.rng.getrandbits(16), now)
                self._write(P.encode_ping, self.ping_nonce[0])
        except LinkError as exc:
            self.link_lost(str(exc))
        return 0.0

    def link_lost(self, reason: str) -> None:
        self._log('error', f'link lost: {reason}; output is zero (device watchdog), '
                  'reconnecting')
        self.device_gate.close()
        self.close(reason)

    def _on_reconnect(self, first: P.Sample) -> None:
        """After a new handshake: did the zero survive?"""
        last_t_us, last_host = self._session_before
        if L.same_session(last_t_us, last_host, first.t_us, self.clock()):
            self._log('info', 'link back, same device session: zero kept')
            return
        self.health.c.device_resets += 1
        self.zero.invalidate(L.ZERO_LOST)
        self.rest.reset()
        self._log('error', 'link back but the device RESET (its clock restarted): the encoder '
                  'zero is lost. Output stays disabled until the arm hangs at rest and '
                  'driver/rezero is called' + (' (auto_rezero on)' if self.auto_rezero else ''))
        if self.active:
            self.events.zero_lost()

    def _dispatch(self, fr: P.Frame, now: float, wall: float) -> None:
        t = fr.type
        if t == P.T_SAMPLE:
            self._on_sample(fr.msg, now, wall)
        elif t in (P.T_ACK, P.T_NAK):
            m = fr.msg
            ty, sq = (m.acked_type, m.acked_seq) if t == P.T_ACK else (m.rejected_type, m.rejected_seq)
            if t == P.T_NAK:
                self.health.c.naks += 1
                if m.code == P.NAK_SUPPLY_LOW:
                    self._log('warn', 'ENABLE refused: supply low', throttle=2.0,
                              key='supply low')
                elif m.code == P.NAK_DAC_FAULT:
                    self._log('warn', 'ENABLE refused: DAC fault', throttle=2.0,
                              key='dac fault')
            if ty == P.T_ENABLE and t == P.T_ACK:
                self.device_gate.open(now)
            slot = self.pending
            if slot is not None and slot.type == ty and slot.seq == sq:
                slot.result = ('ack', 0) if t == P.T_ACK else ('nak', m.code)
                slot.event.set()
        elif t == P.T_PONG:
            self.pong = fr.msg
            pn = self.ping_nonce
            if pn is not None and fr.msg.nonce == pn[0]:
                self.ping_rtt.add(now - pn[1])
                self.ping_nonce = None

    def _on_sample(self, s: P.Sample, now: float, wall: float) -> None:
        h = self.health
        h.sample(now)
        self._session = (s.t_us, now)
        flags = s.flags
        new = flags & ~self.last_flags
        if new & P.FLAG_WATCHDOG_TRIPPED:
            h.c.watchdog_trips += 1
            self._log('error', 'device watchdog tripped: output zeroed (host commands late)')
        if (self.last_flags & P.FLAG_SUPPLY_OK) and not (flags & P.FLAG_SUPPLY_OK):
            h.c.supply_low_events += 1
            self._log('error', 'device reports 12 V supply low: output disabled')
        if new & P.FLAG_DAC_FAULT:
            h.c.dac_fault_events += 1
            self._log('error', 'device DAC fault: writes not acknowledged, amplifier disabled')
        if flags & P.FLAG_RX_ERROR:
            h.c.rx_error_samples += 1
        if flags & P.FLAG_SATURATED:
            h.c.saturated_samples += 1
        self.last_flags = flags
        self.last_sample = s
        stamp = self.device_clock.stamp(s.t_us, wall)
        self.latency.echo(s.cmd_seq, now)
        z = self.zero
        at_rest = self.rest.update(s.count1, s.count2, self.device_clock.unwrapped_us * 1e-6)
        enabled = bool(flags & P.FLAG_ENABLED)
        if not z.valid and at_rest and not enabled and self.auto_rezero:
            z.set(s.count1, s.count2)
            self._log('warn', f'auto_rezero: arm at rest for {self.rest.rest_time:g} s; '
                      f'zero set at counts ({s.count1}, {s.count2})')
            self.events.rezeroed()
        if not z.valid:
            self._answer(False, enabled, flags, now)
            return
        c = self.cfg
        js = JointSample(now, stamp, z.angles(s.count1, s.count2),
                         L.mv_to_effort(s.out_mv, c.kt, c.ka), s)
        if self.events.joint_sample(js):
            h.c.published += 1
        # the torque from this sample on: the gate's, unless the command predates the
        # device's (re)enable
        with self.glock:
            self.gate.sample(now, stamp, js.position)
            effort = self.device_gate.output(self.gate.effort(now), self.gate.cmd_time)
        mv = self._answer(True, enabled, flags, now, effort)
        self.events.applied(js, L.mv_to_effort(mv, c.kt, c.ka))

    def _answer(self, zero_valid: bool, enabled: bool, flags: int, now: float,
                effort: float = 0.0) -> int:
        """Answer a sample: COMMAND with ``effort`` (N*m) while active with a valid zero and
        the output enabled, else (re-)ENABLE or zero + DISABLE as the state asks; returns
        the mV sent (0 when none)."""
        if self.active and zero_valid:
            if enabled:
                c = self.cfg
                mv = L.effort_to_mv(effort, c.kt, c.ka, c.v_limit)
                seq = self._write(P.encode_command, mv)
                self.health.c.commands_sent += 1
                self.latency.sent(seq, now)
                return mv
            elif (now - self.last_enable_try > ENABLE_RETRY and self.pending is None
                  and (self.reenable_after_trip or not (flags & P.FLAG_WATCHDOG_TRIPPED))
                  and flags & P.FLAG_SUPPLY_OK):
                self.last_enable_try = now
                self.device_gate.close()
                self._log('warn', 'output not enabled while active: sending ENABLE',
                          throttle=2.0, key='re-enable')
                self._write(P.encode_enable)
        elif enabled and now - self.last_disable_try > DISABLE_RETRY and self.pending is None:
            self.last_disable_try = now
            self._write(P.encode_command, 0)
            self._write(P.encode_disable)
        return 0
