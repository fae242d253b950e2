"""Lifecycle node ``driver``: the Arduino Mega I/O module (firmware/, docs/serial-protocol.md)
as the plant of the ROS graph, with the same topics as ``sim`` (docs/interfaces.md).

Thin shell: the protocol is pendubot_driver.protocol, the logic (zeroing, scaling, the
device-enable rule, rest detection, session continuity, statistics) pendubot_driver.link, the
command path's gate pendubot_model.TorqueGate (effort_command acts only while the
supervisor's leased enable holds; its command timeout; the faults it latches) with its ROS
ends pendubot_common.plant_io.PlantIO (supervisor/enable in, plant/status out), as in the
sim.  docs/driver.md has the parameters, lifecycle, zeroing and recovery rules and the
diagnostics keys.

Threads: one serial thread owns reading (FrameDecoder) and publishes joint_states straight
from there, answering every SAMPLE with one COMMAND (lowest latency: no executor hop).
The executor thread (SingleThreadedExecutor) runs the effort_command and supervisor/enable
subscriptions, the lifecycle services, the rezero service and the diagnostics timer.  Writes
to the port go through one lock (``wlock``); requests that need an ACK (ENABLE, DISABLE) are
matched by the serial thread.  Both threads use the torque gate: every call on it and on
PlantIO (which reads it) holds a lock of its own (``glock``), taken for a few lines and never
together with ``wlock``.
"""
from __future__ import annotations

from pendubot_common import qos, run_node
from pendubot_common.plant_io import PlantIO
from pendubot_common.description import PARAMETER as DESCRIPTION, publish_robot_description
from pendubot_common.params import (ParamSpec, ParamTable, current_values, declare_all,
                                     make_on_set)
import random
import sys
import threading
import time
from typing import Optional

import rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pendubot_msgs.msg import EffortCommand
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pendubot_model import TorqueGate

from . import link as L
from . import protocol as P

JOINT_NAMES = ['shoulder', 'elbow']



def _sample_rate(rate):
    if 1_000_000 % rate:
        return f'{rate} Hz: 1e6/rate must be a whole number of microseconds'
    return None


def _not_empty(text):
    return None if text else 'must not be empty'


# "applies at configure": read by on_configure (or the serial thread it starts); refused
# while configured (inactive/active) - cleanup, set, configure.  Live: put into effect at
# once by _apply_parameters or read where used.  diagnostics_period: a timer made at start.
PARAMETERS = ParamTable('driver', (
    ParamSpec('port', '/dev/ttyACM0', 'string',
              'serial device, or the virtual Arduino --link path', at_configure=True,
              validator=_not_empty),
    ParamSpec('baud', 1000000, 'integer', 'bit/s, 8N1 (the firmware runs 1 Mbit/s)',
              range=(300, 4000000), at_configure=True),
    ParamSpec('sample_rate', 1000, 'integer',
              'device sample rate = joint_states rate, Hz (1e6/rate integral)',
              range=(P.RATE_MIN_HZ, P.RATE_MAX_HZ), at_configure=True, validator=_sample_rate),
    ParamSpec('watchdog_timeout', 0.05, 'double',
              'device command watchdog, s (whole ms)',
              range=(P.WATCHDOG_MIN_MS * 1e-3, P.WATCHDOG_MAX_MS * 1e-3), at_configure=True),
    ParamSpec('counts_per_rev', [8192, 4096], 'integer_array',
              'encoder counts per rev after x4 [shoulder, elbow] (seed 001); ignored when '
              'plant is set', range=(1, 1 << 24), length=(2,), at_configure=True),
    ParamSpec('joint_sign', [1, 1], 'integer_array',
              'encoder direction -> model direction, +1/-1 per joint', length=(2,),
              choices=(1, -1), at_configure=True),
    ParamSpec('kt', L.SEED001_KT, 'double', 'motor torque constant, N*m/A (seed 001)',
              range=(0.0, 100.0), lo_open=True, at_configure=True),
    ParamSpec('ka', L.SEED001_KA, 'double', 'amplifier gain, A/V (seed 001); v = u/(kt*ka)',
              range=(0.0, 100.0), lo_open=True, at_configure=True),
    ParamSpec('v_limit', 10.0, 'double', 'amplifier command clamp, V',
              range=(0.0, 10.0), lo_open=True),
    ParamSpec('command_timeout', 0.012, 'double',
              'zero output when no effort_command for this long, s (the torque gate\'s); at most '
              "50 ms: the graph's deadline for a dead controller -> zero torque",
              range=(0.0, 0.05), lo_open=True),
    ParamSpec('require_enable', True, 'bool',
              "apply effort_command only while the supervisor's leased enable "
              '(supervisor/enable) holds; false: no supervisor (benches, a lab\'s own gate)',
              read_only=True),
    ParamSpec('status_rate', 25.0, 'double',
              'plant/status rate, Hz, on the sample stamps (and at once when the torque gate '
              'latches a fault)', range=(0.0, float(P.RATE_MAX_HZ)), lo_open=True,
              read_only=True),
    ParamSpec('plant', '', 'string',
              "plant set: counts_per_rev from it, and for a volts-input plant kt*ka = "
              "input_gain ('' = the parameters)", at_configure=True),
    ParamSpec('auto_activate', False, 'bool',
              'configure + activate on start (configure retried every reconnect_period until '
              'the device answers); also re-activates after an automatic re-zero. Set live: '
              'true starts that, false stops it'),
    ParamSpec('auto_rezero', False, 'bool',
              'after a device reset, re-zero by itself once the arm has been at rest for '
              'rest_time (the rest pose is taken as hanging down)'),
    ParamSpec('rest_time', 1.0, 'double', 's without encoder motion that counts as "at rest"',
              range=(0.0, 60.0), lo_open=True, at_configure=True),
    ParamSpec('rest_tolerance', 2, 'integer', 'counts of motion still counted as at rest',
              range=(0, 1000), at_configure=True),
    ParamSpec('link_timeout', 0.25, 'double',
              'link declared down after this long without a SAMPLE, s', range=(0.0, 5.0),
              lo_open=True, at_configure=True),
    ParamSpec('reconnect_period', 0.5, 'double',
              'retry period for open + handshake while the link is down, s',
              range=(0.0, 60.0), lo_open=True, at_configure=True),
    ParamSpec('handshake_timeout', 1.0, 'double',
              'PING/PONG + CONFIGURE budget per attempt, s (used at the next attempt)',
              range=(0.0, 60.0), lo_open=True),
    ParamSpec('reenable_after_trip', True, 'bool',
              're-ENABLE after a device watchdog trip / supply sag while active (output stays '
              '0 until fresh commands)'),
    ParamSpec('ping_period', 1.0, 'double',
              'PING period for the round-trip measurement while up, s (0 = off)',
              range=(0.0, 60.0), at_configure=True),
    ParamSpec('diagnostics_period', 1.0, 'double', '/diagnostics period, s',
              range=(0.0, 60.0), lo_open=True, read_only=True),
    DESCRIPTION,
))


class LinkError(Exception):
    pass


class DriverNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__('driver', **kwargs)
        values = declare_all(self, PARAMETERS)  # ValueError(reason): exit 2
        self.add_on_set_parameters_callback(make_on_set(
            PARAMETERS, apply=self._apply_parameters, current=current_values(self, PARAMETERS),
            configured=lambda: self.lifecycle_state() != 'unconfigured'))
        self.log = self.get_logger()
        self.ser = None
        self.dec = P.FrameDecoder(accept=P.DEVICE_TO_HOST)
        self.tx_seq = P.SeqCounter()
        self.wlock = threading.Lock()
        self.health = L.LinkHealth()
        self.latency = L.LatencyTracker()
        self.ping_rtt = L.Window()
        self.clock = L.DeviceClock()
        # the command path (times: time.monotonic()); glock guards gate and io
        self.glock = threading.Lock()
        self.gate = TorqueGate(float(values['command_timeout']), bool(values['require_enable']))
        self.device_gate = L.CommandGate()
        self.zero: Optional[L.EncoderZero] = None
        self.rest = L.RestDetector()
        self.thread: Optional[threading.Thread] = None
        self.stop_evt = threading.Event()
        self.active = False           # lifecycle active: output wanted
        self.last_sample: Optional[P.Sample] = None
        self.last_flags = 0
        self.session = (None, None)   # (t_us, host monotonic) of the last sample
        self.pong: Optional[P.Pong] = None
        self.pending = None           # [type, seq, Event, result]
        self.ping_nonce = None
        self.last_enable_try = 0.0
        self.last_disable_try = 0.0
        self.want_deactivate = False  # serial thread -> executor: zero lost while active
        self.auto_pending = False
        self.cfg = None
        self._session_saved = (None, None)
        self._diag_win = (time.monotonic(), 0, 0)
        self.js_pub = self.create_publisher(JointState, 'joint_states', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(EffortCommand, 'effort_command', self._on_command, qos.COMMAND)
        self.io = PlantIO(self, self.gate, float(values['status_rate']), self._on_enable)
        self.create_service(Trigger, 'driver/rezero', self._on_rezero)
        publish_robot_description(self, str(values['plant']))
        self.create_timer(float(self.get_parameter('diagnostics_period').value),
                          self._publish_diagnostics)
        self.create_timer(0.05, self._housekeeping)
        if self.get_parameter('auto_activate').value:
            self.auto_pending = True

    # ------------------------------------------------------------------ parameters ---
    def _apply_parameters(self, changes):
        """Live changes, checked against PARAMETERS; configure-time ones arrive here only
        while unconfigured, and on_configure reads them."""
        if 'command_timeout' in changes:
            with self.glock:
                self.gate.command_timeout = changes['command_timeout']
        if 'v_limit' in changes and self.cfg is not None:
            self.cfg['v_limit'] = changes['v_limit']
        if 'auto_activate' in changes:
            self.auto_pending = changes['auto_activate']

    def _read_params(self):
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        cpr = [int(v) for v in gp('counts_per_rev')]
        kt, ka = float(gp('kt')), float(gp('ka'))
        plant_name = str(gp('plant') or '')
        if plant_name:
            from pendubot_model import load_plant
            plant = load_plant(plant_name)
            cpr = list(plant.counts_per_rev)
            kt, ka = L.gains_from_plant(plant, kt, ka)
        cfg = dict(port=str(gp('port')), baud=int(gp('baud')), rate=int(gp('sample_rate')),
                   wd_ms=int(round(float(gp('watchdog_timeout')) * 1000)), cpr=cpr,
                   sign=[int(v) for v in gp('joint_sign')], kt=kt, ka=ka,
                   v_limit=float(gp('v_limit')), plant=plant_name)
        why = L.check_config(cfg['rate'], cfg['wd_ms'], cpr)
        if why:
            raise ValueError(why)
        if not (kt > 0 and ka > 0):
            raise ValueError('kt and ka must be > 0')
        if not 0 < cfg['v_limit'] <= 10.0:
            raise ValueError('v_limit must be in (0, 10] V')
        L.EncoderZero(cpr, cfg['sign'])  # validates
        return cfg

    # ------------------------------------------------------------------ lifecycle ----
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.cfg = self._read_params()
        except (ValueError, FileNotFoundError) as exc:
            self.log.error(f'configure: bad parameters: {exc}')
            return TransitionCallbackReturn.FAILURE
        c = self.cfg
        self.zero = L.EncoderZero(c['cpr'], c['sign'])
        self.rest = L.RestDetector(float(self.get_parameter('rest_time').value),
                                   int(self.get_parameter('rest_tolerance').value))
        self.health.timeout = float(self.get_parameter('link_timeout').value)
        try:
            first = self._connect()
        except LinkError as exc:
            self.log.error(f'configure: {exc}')
            self._close()
            self.health.down(time.monotonic(), str(exc))
            return TransitionCallbackReturn.FAILURE
        # zero: counts of the first sample after configure = arm hanging at rest (seed 001)
        self.zero.set(first.count1, first.count2)
        self.log.info(
            f'configured {c["port"]}: {c["rate"]} Hz, watchdog {c["wd_ms"]} ms, cpr {c["cpr"]}, '
            f'kt*ka {c["kt"] * c["ka"]:.5f} N*m/V, '
            + ('gated by supervisor/enable' if self.gate.require_enable else 'NO enable gate')
            + f'; zero at counts ({first.count1}, {first.count2}) - the arm must be hanging '
            'at rest now')
        self.stop_evt.clear()
        self.thread = threading.Thread(target=self._serial_loop, name='driver-serial', daemon=True)
        self.thread.start()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.health.state != L.UP:
            self.log.error(f'activate refused: link {self.health.state} ({self.health.reason})')
            return TransitionCallbackReturn.FAILURE
        if not (self.zero and self.zero.valid):
            self.log.error('activate refused: encoder zero unknown (device reset); hang the arm '
                           'at rest and call driver/rezero (or set auto_rezero)')
            return TransitionCallbackReturn.FAILURE
        self.active = True
        self.last_enable_try = time.monotonic()
        res = self._request(P.T_ENABLE, P.encode_enable, 0.5)
        if res is None or res[0] != 'ack':
            self.active = False
            why = 'no ACK' if res is None else f'NAK code {res[1]}' + (
                ' (supply low)' if res[1] == P.NAK_SUPPLY_LOW else '')
            self.log.error(f'activate: ENABLE failed: {why}')
            self._safe_output()
            return TransitionCallbackReturn.FAILURE
        self.log.info('active: output enabled, streaming commands')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._safe_output(wait=True)
        self.log.info('inactive: zero sent, output disabled')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._safe_output()
        self._stop_thread()
        self._close()
        self.health.down(time.monotonic(), 'cleaned up')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._safe_output(wait=True)
        self._stop_thread()
        self._close()
        self.log.info('shut down: output disabled, port closed')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.log.error(f'error processing (from {state.label}): zero + DISABLE, port closed')
        self.active = False
        try:
            self._safe_output()
        except Exception:  # noqa: BLE001
            pass
        self._stop_thread()
        self._close()
        self.health.down(time.monotonic(), 'error processing')
        return TransitionCallbackReturn.SUCCESS  # -> unconfigured

    def lifecycle_state(self) -> str:
        return self._state_machine.current_state[1]

    # ------------------------------------------------------------------ port ---------
    def _write(self, build, *args) -> int:
        """Frame with the next host SEQ and write; returns the SEQ.  Raises LinkError."""
        ser = self.ser
        if ser is None:
            raise LinkError('port not open')
        with self.wlock:
            seq = self.tx_seq.next()
            try:
                ser.write(build(seq, *args))
            except Exception as exc:  # serial.SerialException, OSError
                self.health.c.write_errors += 1
                raise LinkError(f'write failed: {exc}') from exc
        return seq

    def _close(self):
        ser, self.ser = self.ser, None
        if ser is not None:
            try:
                ser.close()
            except Exception:  # noqa: BLE001
                pass
        self.dec.flush()
        self.dec.reset()

    def _open(self):
        import serial
        c = self.cfg
        try:
            ser = serial.Serial()
            ser.port = c['port']
            ser.baudrate = c['baud']
            ser.timeout = 0.01
            ser.write_timeout = 0.05
            ser.exclusive = True
            ser.open()
        except Exception as exc:  # noqa: BLE001
            raise LinkError(f'cannot open {c["port"]}: {exc}') from exc
        self.ser = ser

    def _read_frames(self, deadline: float):
        """Handshake-time reader (the serial thread is not running)."""
        out = []
        while not out and time.monotonic() < deadline:
            try:
                data = self.ser.read(self.ser.in_waiting or 1)
            except Exception as exc:  # noqa: BLE001
                raise LinkError(f'read failed: {exc}') from exc
            if data:
                out = self.dec.feed(data)
        return out

    def _await(self, pred, timeout: float):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for fr in self._read_frames(deadline):
                r = pred(fr)
                if r is not None:
                    return r
        return None

    def _connect(self) -> P.Sample:
        """Open, PING/PONG (protocol version), DISABLE, CONFIGURE, verify, first SAMPLE.
        Runs in whichever thread owns reading.  Raises LinkError; leaves the port open."""
        c = self.cfg
        self.health.opening()
        self._close()
        self._open()
        try:
            self.ser.reset_input_buffer()
        except Exception:  # noqa: BLE001
            pass
        self.dec.reset()
        budget = float(self.get_parameter('handshake_timeout').value)
        t_end = time.monotonic() + budget
        pong = None
        while pong is None and time.monotonic() < t_end:
            nonce = random.getrandbits(16)
            self._write(P.encode_ping, nonce)
            pong = self._await(lambda f: f.msg if f.type == P.T_PONG and f.msg.nonce == nonce
                               else None, 0.1)
        if pong is None:
            raise LinkError(f'no PONG from {c["port"]} within {budget:g} s (not the pendubot '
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
        seq = self._write(P.encode_configure, c['rate'], c['wd_ms'], c['cpr'][0], c['cpr'][1])
        r = self._await(acked(P.T_CONFIGURE, seq), 0.3)
        if r is None:
            raise LinkError('CONFIGURE not acknowledged')
        if r[0] == 'nak':
            raise LinkError(f'CONFIGURE refused (NAK code {r[1]})')
        nonce = random.getrandbits(16)
        self._write(P.encode_ping, nonce)
        pong = self._await(lambda f: f.msg if f.type == P.T_PONG and f.msg.nonce == nonce
                           else None, 0.3)
        if pong is None or (pong.sample_rate_hz, pong.watchdog_ms, pong.cpr1, pong.cpr2) != (
                c['rate'], c['wd_ms'], c['cpr'][0], c['cpr'][1]):
            raise LinkError(f'device configuration does not match after CONFIGURE: {pong}')
        self.pong = pong
        first = self._await(lambda f: f.msg if f.type == P.T_SAMPLE else None,
                            max(0.1, 20.0 / c['rate']))
        if first is None:
            raise LinkError('no SAMPLE after CONFIGURE')
        now = time.monotonic()
        self.clock.reset()
        self.latency.reset()
        self.health.up(now)
        self._note_sample(first, now)
        return first

    # ------------------------------------------------------------------ safe state ---
    def _safe_output(self, wait: bool = False):
        """Zero command + DISABLE (best effort; the device watchdog backs this up)."""
        self.device_gate.close()
        if self.ser is None:
            return
        try:
            self._write(P.encode_command, 0)
            if wait and self.thread is not None and self.thread.is_alive():
                r = self._request(P.T_DISABLE, P.encode_disable, 0.3)
                if r is None:
                    self.log.warn('DISABLE not acknowledged (device watchdog will zero the output)')
            else:
                self._write(P.encode_disable)
        except LinkError as exc:
            self.log.warn(f'safe state: {exc}')

    def _request(self, type_, build, timeout):
        """Write a frame that the device ACKs/NAKs and wait for the serial thread to match it."""
        ser = self.ser
        if ser is None:
            return None
        ev = threading.Event()
        with self.wlock:
            seq = self.tx_seq.next()
            slot = [type_, seq, ev, None]
            self.pending = slot
            try:
                ser.write(build(seq))
            except Exception as exc:  # noqa: BLE001
                self.health.c.write_errors += 1
                self.pending = None
                self.log.warn(f'write failed: {exc}')
                return None
        ev.wait(timeout)
        self.pending = None
        return slot[3]

    def _stop_thread(self):
        self.stop_evt.set()
        t, self.thread = self.thread, None
        if t is not None and t is not threading.current_thread():
            t.join(2.0)

    # ------------------------------------------------------------------ serial thread -
    def _serial_loop(self):
        last_rx = time.monotonic()
        next_ping = time.monotonic() + float(self.get_parameter('ping_period').value)
        ping_period = float(self.get_parameter('ping_period').value)
        reconnect = float(self.get_parameter('reconnect_period').value)
        idle = max(0.005, 3.0 / self.cfg['rate'])
        while not self.stop_evt.is_set():
            if self.health.state != L.UP:
                try:
                    first = self._connect()
                    self._on_reconnect(first)
                    last_rx = time.monotonic()
                except LinkError as exc:
                    self._close()
                    if self.health.state != L.DOWN or self.health.reason != str(exc):
                        self.log.warn(f'link down, retrying every {reconnect:g} s: {exc}',
                                      throttle_duration_sec=5.0)
                    self.health.down(time.monotonic(), str(exc))
                    self.stop_evt.wait(reconnect)
                continue
            try:
                data = self.ser.read(self.ser.in_waiting or 1)
            except Exception as exc:  # noqa: BLE001 - SerialException/OSError/TypeError on close
                self._link_lost(f'port vanished: {exc}')
                continue
            now = time.monotonic()
            wall = time.time()
            if data:
                last_rx = now
                frames = self.dec.feed(data)
            elif now - last_rx > idle:
                frames = self.dec.flush()
            else:
                frames = []
            try:
                for fr in frames:
                    self._dispatch(fr, now, wall)
                if self.health.check(now):
                    self._link_lost(f'no SAMPLE for {self.health.timeout * 1e3:.0f} ms')
                    continue
                if ping_period > 0 and now >= next_ping:
                    next_ping = now + ping_period
                    self.ping_nonce = (random.getrandbits(16), now)
                    self._write(P.encode_ping, self.ping_nonce[0])
            except LinkError as exc:
                self._link_lost(str(exc))
            except Exception as exc:  # noqa: BLE001 - a bug or the context going away
                if self.stop_evt.is_set() or not self.context.ok():
                    break
                self.log.error(f'serial thread: unexpected {type(exc).__name__}: {exc}; '
                               'safe state, reconnecting')
                self._safe_output()
                self._link_lost(f'internal error: {exc}')

    def _link_lost(self, reason: str):
        self.log.error(f'link lost: {reason}; output is zero (device watchdog), reconnecting')
        self.device_gate.close()
        self._close()
        self.health.down(time.monotonic(), reason)

    def _on_reconnect(self, first: P.Sample):
        """After a new handshake in the serial thread: did the zero survive?"""
        last_t_us, last_host = self.session_before
        if L.same_session(last_t_us, last_host, first.t_us, time.monotonic()):
            self.log.info('link back, same device session: zero kept')
            return
        self.health.c.device_resets += 1
        self.zero.invalidate(L.ZERO_LOST)
        self.rest.reset()
        self.log.error('link back but the device RESET (its clock restarted): the encoder zero '
                       'is lost. Output stays disabled until the arm hangs at rest and '
                       'driver/rezero is called' + (' (auto_rezero on)' if
                                                    self.get_parameter('auto_rezero').value else ''))
        if self.active:
            self.want_deactivate = True

    @property
    def session_before(self):
        return self._session_saved

    def _note_sample(self, s: P.Sample, now: float):
        self._session_saved = self.session if self.session[0] is not None else (None, None)
        self.session = (s.t_us, now)

    def _dispatch(self, fr, now: float, wall: float):
        t = fr.type
        if t == P.T_SAMPLE:
            self._on_sample(fr.msg, now, wall)
        elif t in (P.T_ACK, P.T_NAK):
            m = fr.msg
            ty, sq = (m.acked_type, m.acked_seq) if t == P.T_ACK else (m.rejected_type, m.rejected_seq)
            if t == P.T_NAK:
                self.health.c.naks += 1
                if m.code == P.NAK_SUPPLY_LOW:
                    self.log.warn('ENABLE refused: supply low', throttle_duration_sec=2.0)
            if ty == P.T_ENABLE and t == P.T_ACK:
                self.device_gate.open(now)
            slot = self.pending
            if slot is not None and slot[0] == ty and slot[1] == sq:
                slot[3] = ('ack', 0) if t == P.T_ACK else ('nak', fr.msg.code)
                slot[2].set()
        elif t == P.T_PONG:
            self.pong = fr.msg
            pn = self.ping_nonce
            if pn is not None and fr.msg.nonce == pn[0]:
                self.ping_rtt.add(now - pn[1])
                self.ping_nonce = None

    def _on_sample(self, s: P.Sample, now: float, wall: float):
        h = self.health
        h.sample(now)
        self.session = (s.t_us, now)
        flags = s.flags
        new = flags & ~self.last_flags
        if new & P.FLAG_WATCHDOG_TRIPPED:
            h.c.watchdog_trips += 1
            self.log.error('device watchdog tripped: output zeroed (host commands late)')
        if (self.last_flags & P.FLAG_SUPPLY_OK) and not (flags & P.FLAG_SUPPLY_OK):
            h.c.supply_low_events += 1
            self.log.error('device reports 12 V supply low: output disabled')
        if flags & P.FLAG_RX_ERROR:
            h.c.rx_error_samples += 1
        if flags & P.FLAG_SATURATED:
            h.c.saturated_samples += 1
        self.last_flags = flags
        self.last_sample = s
        stamp = self.clock.stamp(s.t_us, wall)
        self.latency.echo(s.cmd_seq, now)
        z = self.zero
        at_rest = self.rest.update(s.count1, s.count2, self.clock.unwrapped_us * 1e-6)
        if not z.valid:
            if (at_rest and not (flags & P.FLAG_ENABLED)
                    and self.get_parameter('auto_rezero').value):
                z.set(s.count1, s.count2)
                self.log.warn(f'auto_rezero: arm at rest for {self.rest.rest_time:g} s; '
                              f'zero set at counts ({s.count1}, {s.count2})')
                self.auto_pending = self.auto_pending or bool(
                    self.get_parameter('auto_activate').value)
        enabled = bool(flags & P.FLAG_ENABLED)
        if not z.valid:
            self._output(False, enabled, flags, now)
            return
        q1, q2 = z.angles(s.count1, s.count2)
        c = self.cfg
        msg = JointState()
        sec = int(stamp)
        msg.header.stamp.sec = sec
        msg.header.stamp.nanosec = min(999_999_999, int((stamp - sec) * 1e9))
        msg.name = JOINT_NAMES
        msg.position = [q1, q2]
        msg.effort = [L.mv_to_effort(s.out_mv, c['kt'], c['ka']), 0.0]
        if self.context.ok():
            self.js_pub.publish(msg)
            h.c.published += 1
        # the torque from this sample on: the gate's, unless the command predates the
        # device's (re)enable
        with self.glock:
            self.io.check(now, stamp, [q1, q2])
            effort = self.device_gate.output(self.gate.effort(now), self.gate.cmd_time)
        mv = self._output(True, enabled, flags, now, effort)
        applied = L.mv_to_effort(mv, c['kt'], c['ka'])
        if self.context.ok():
            with self.glock:
                self.io.published(now, msg.header.stamp, stamp, [q1, q2], applied)

    def _output(self, zero_valid: bool, enabled: bool, flags: int, now: float,
                effort: float = 0.0) -> int:
        """Answer a sample: COMMAND with ``effort`` (N*m) while active with a valid zero and
        the output enabled, else (re-)ENABLE or zero + DISABLE as the state asks; returns
        the mV sent (0 when none)."""
        h = self.health
        if self.active and zero_valid:
            if enabled:
                c = self.cfg
                mv = L.effort_to_mv(effort, c['kt'], c['ka'], c['v_limit'])
                seq = self._write(P.encode_command, mv)
                h.c.commands_sent += 1
                self.latency.sent(seq, now)
                return mv
            elif (now - self.last_enable_try > 0.3 and self.pending is None
                  and (self.get_parameter('reenable_after_trip').value
                       or not (flags & P.FLAG_WATCHDOG_TRIPPED))
                  and flags & P.FLAG_SUPPLY_OK):
                self.last_enable_try = now
                self.device_gate.close()
                self.log.warn('output not enabled while active: sending ENABLE',
                              throttle_duration_sec=2.0)
                self._write(P.encode_enable)
        elif enabled and now - self.last_disable_try > 0.1 and self.pending is None:
            self.last_disable_try = now
            self._write(P.encode_command, 0)
            self._write(P.encode_disable)
        return 0

    # ------------------------------------------------------------------ executor side -
    def _on_command(self, msg: EffortCommand):
        self.health.c.commands_received += 1
        st = msg.header.stamp
        now = time.monotonic()
        with self.glock:
            self.gate.command(now, float(msg.effort), st.sec + 1e-9 * st.nanosec,
                              tuple(msg.effort_next), float(msg.period))
            self.io.after_command(now)

    def _on_enable(self, enable):
        with self.glock:
            self.gate.enable(time.monotonic(), enable)

    def _on_rezero(self, req, resp):
        if self.zero is None or self.health.state != L.UP:
            resp.success, resp.message = False, 'not configured / link down'
        elif self.active:
            resp.success, resp.message = False, 'refused while active: deactivate first'
        elif not self.rest.at_rest:
            resp.success, resp.message = False, (
                f'arm not at rest (still for {self.rest.rest_for():.2f} s of '
                f'{self.rest.rest_time:g} s): let it hang still')
        else:
            s = self.last_sample
            self.zero.set(s.count1, s.count2)
            resp.success, resp.message = True, f'zero set at counts ({s.count1}, {s.count2})'
            self.log.warn('rezero: ' + resp.message)
        return resp

    def _housekeeping(self):
        st = self.lifecycle_state()
        if self.want_deactivate and st == 'active':
            self.want_deactivate = False
            self.log.error('deactivating: encoder zero lost')
            self.trigger_deactivate()
            if self.get_parameter('auto_activate').value:
                self.auto_pending = True
            return
        if not self.auto_pending:
            return
        now = time.monotonic()
        if now < getattr(self, '_auto_next', 0.0):
            return
        self._auto_next = now + float(self.get_parameter('reconnect_period').value)
        if st == 'unconfigured':
            self.trigger_configure()
        elif st == 'inactive' and self.health.state == L.UP and self.zero and self.zero.valid:
            if self.trigger_activate() == TransitionCallbackReturn.SUCCESS:
                self.auto_pending = False

    def _publish_diagnostics(self):
        now = time.monotonic()
        h, c, d = self.health, self.health.c, self.dec
        w0, s0, p0 = self._diag_win
        self._diag_win = (now, c.samples, c.published)
        dt = max(now - w0, 1e-9)
        lat = self.latency.window.take()
        rtt = self.ping_rtt.take()
        s = self.last_sample
        flags = s.flags if s is not None and h.state == L.UP else 0
        st = DiagnosticStatus(name='driver', hardware_id=str(self.cfg['port'] if self.cfg else ''))
        zs = self.zero.state if self.zero else 'unconfigured'
        lstate = self.lifecycle_state()
        with self.glock:
            gate = self.gate.report(now)
            fault = self.gate.fault
        if h.state != L.UP and lstate in ('inactive', 'active'):
            st.level, st.message = DiagnosticStatus.ERROR, f'link {h.state}: {h.reason}'
        elif zs == L.ZERO_LOST:
            st.level, st.message = DiagnosticStatus.ERROR, 'encoder zero lost (device reset): rezero'
        elif lstate == 'active' and not (flags & P.FLAG_ENABLED):
            st.level, st.message = DiagnosticStatus.WARN, 'active but output not enabled: ' + (
                ', '.join(L.flag_names(flags)) or 'no flags')
        elif lstate == 'unconfigured':
            st.level, st.message = DiagnosticStatus.WARN, f'unconfigured ({h.reason})'
        elif fault:
            st.level, st.message = DiagnosticStatus.WARN, f'{lstate}, torque gate fault: {fault}'
        else:
            st.level, st.message = DiagnosticStatus.OK, f'{lstate}, link up'
        ms = lambda w, k: f'{w[k] * 1e3:.3f}' if w.get('n') else 'nan'  # noqa: E731
        kv = {
            'lifecycle_state': lstate,
            'link_state': h.state,
            'link_reason': h.reason,
            'port': self.cfg['port'] if self.cfg else '',
            'firmware': ('%d.%d.%d' % (self.pong.fw_major, self.pong.fw_minor, self.pong.fw_patch))
            if self.pong else '',
            'protocol_version': str(self.pong.protocol_version) if self.pong else '',
            'sample_rate_configured': str(self.cfg['rate']) if self.cfg else '',
            'sample_rate_achieved': f'{(c.samples - s0) / dt:.1f}',
            'publish_rate_achieved': f'{(c.published - p0) / dt:.1f}',
            'samples': str(c.samples),
            'published': str(c.published),
            'frames_ok': str(d.frames_ok),
            'bad_frames': str(d.bad_frames),
            'corrupt_crc': str(d.errors['crc']),
            'corrupt_length': str(d.errors['length']),
            'corrupt_unknown_type': str(d.errors['unknown_type']),
            'corrupt_truncated': str(d.errors['truncated']),
            'skipped_bytes': str(d.skipped_bytes),
            'seq_gaps': str(d.seq_gaps),
            'seq_lost': str(d.seq_lost),
            'seq_repeats': str(d.seq_repeats),
            'latency_mean_ms': ms(lat, 'mean'),
            'latency_p99_ms': ms(lat, 'p99'),
            'latency_max_ms': ms(lat, 'max'),
            'ping_rtt_ms': ms(rtt, 'mean'),
            'device_flags': ','.join(L.flag_names(flags)),
            'enabled': str(bool(flags & P.FLAG_ENABLED)),
            'supply_ok': str(bool(flags & P.FLAG_SUPPLY_OK)),
            'watchdog_tripped': str(bool(flags & P.FLAG_WATCHDOG_TRIPPED)),
            'saturated': str(bool(flags & P.FLAG_SATURATED)),
            'wdt_reset': str(bool(flags & P.FLAG_WDT_RESET)),
            'device_rx_errors': str(self.pong.rx_errors) if self.pong else '',
            'rx_error_samples': str(c.rx_error_samples),
            'out_mv': str(s.out_mv if s is not None and h.state == L.UP else 0),
            'effort_applied_nm': f'{L.mv_to_effort(s.out_mv, self.cfg["kt"], self.cfg["ka"]):.4f}'
            if s is not None and self.cfg and h.state == L.UP else '0.0',
            'zero_state': zs,
            'at_rest': str(self.rest.at_rest),
            'commands_received': str(c.commands_received),
            'commands_sent': str(c.commands_sent),
            'enables_received': str(self.io.enables_received),
            **gate,
            'watchdog_trips': str(c.watchdog_trips),
            'supply_low_events': str(c.supply_low_events),
            'disconnects': str(c.disconnects),
            'reconnects': str(c.reconnects),
            'handshake_failures': str(c.handshake_failures),
            'device_resets': str(c.device_resets),
            'naks': str(c.naks),
            'write_errors': str(c.write_errors),
        }
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    def on_exit(self):
        """Process exit (SIGINT/SIGTERM): zero, disable, close, whatever state we are in."""
        self.active = False
        self._safe_output()
        self._stop_thread()
        self._close()


def main(args=None) -> int:
    # SingleThreadedExecutor: the hot path (SAMPLE -> joint_states, COMMAND) is the serial
    # thread; the executor only carries effort_command, services and timers, and rclpy
    # 7.1's EventsExecutor does not run a LifecycleNode's timers.
    return run_node(DriverNode, args, name='driver', executor='single')


if __name__ == '__main__':
    main()
