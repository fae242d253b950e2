"""Lifecycle node ``driver``: the Arduino Mega I/O module (firmware/, docs/serial-protocol.md)
as the plant of the ROS graph, with the same topics as ``sim`` (docs/interfaces.md).

Thin shell: the device session (handshake, ACK matching, reading and answering frames, the
enable/re-enable and auto-rezero policy, reconnect, device-reset detection, statistics) is
pendubot_driver.session.Session, on the protocol pendubot_driver.protocol and the pure
helpers pendubot_driver.link; the command path's gate is pendubot_model.TorqueGate
(effort_command acts only while the supervisor's leased enable holds; its command timeout;
the faults it latches) with its ROS ends pendubot_common.plant_io.PlantIO
(supervisor/enable in, plant/status out), as in the sim.  This node keeps the parameters,
topics, lifecycle transitions, diagnostics and threads.  docs/driver.md has the
parameters, lifecycle, zeroing and recovery rules and the diagnostics keys.

Threads: one serial thread runs ``Session.poll`` (it owns reading) and publishes
joint_states straight from there, answering every SAMPLE with one COMMAND (lowest latency:
no executor hop).  The executor thread (SingleThreadedExecutor) runs the effort_command and
supervisor/enable subscriptions, the lifecycle services, the rezero service and the
diagnostics timer.  Writes to the port go through one lock (``Session.wlock``); requests
that need an ACK (ENABLE, DISABLE) are matched by the serial thread.  Both threads use the
torque gate: every call on it and on PlantIO (which reads it) holds a lock of its own
(``Session.glock``), taken for a few lines and never together with ``wlock``.
"""
from __future__ import annotations

from pendubot_common import qos, run_node
from pendubot_common.plant_io import PlantIO, command_args
from pendubot_common.description import PARAMETER as DESCRIPTION, publish_robot_description
from pendubot_common.diagnostics import status_name
from pendubot_common.params import (ParamSpec, ParamTable, current_values, declare_all,
                                     make_on_set)
import threading
import time
from typing import Optional

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pendubot_msgs.msg import EffortCommand
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pendubot_model import TorqueGate

from . import link as L
from . import protocol as P
from .session import (JointSample, LinkError, SerialTransport, Session, SessionConfig,
                      SessionEvents)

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
    ParamSpec('zero_pose', [0.0, 0.0], 'double_array',
              'joint angles [q1, q2] of the pose the encoders are zeroed in (configure, '
              'driver/rezero, auto_rezero), rad; [0, 0] = hanging straight down. Per rig: '
              'one that rests against a stop, or whose calibration puts the hanging pose '
              'off the vertical', length=(2,), range=(-3.15, 3.15), at_configure=True),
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


# live parameters the session reads where it uses them (Session attributes of the same name)
SESSION_POLICY = ('handshake_timeout', 'reenable_after_trip', 'auto_rezero')


class _NodeEvents(SessionEvents):
    """The session's events as the node's topics and log (serial thread)."""

    def __init__(self, node: 'DriverNode') -> None:
        self.node = node
        self.msg: Optional[JointState] = None

    def log(self, level: str, text: str) -> None:
        # one call site per level: rclpy keys its logging state by call site and severity
        if level == 'error':
            self.node.log.error(text)
        elif level == 'warn':
            self.node.log.warn(text)
        else:
            self.node.log.info(text)

    def joint_sample(self, js: JointSample) -> bool:
        msg = JointState()
        sec = int(js.stamp)
        msg.header.stamp.sec = sec
        msg.header.stamp.nanosec = min(999_999_999, int((js.stamp - sec) * 1e9))
        msg.name = JOINT_NAMES
        msg.position = list(js.position)
        msg.effort = [js.effort, 0.0]
        self.msg = msg
        if not self.node.context.ok():
            return False
        self.node.js_pub.publish(msg)
        return True

    def applied(self, js: JointSample, effort: float) -> None:
        n = self.node
        if n.context.ok():
            with n.glock:
                n.io.published(js.now, self.msg.header.stamp, js.stamp, list(js.position), effort)

    def zero_lost(self) -> None:
        self.node.want_deactivate = True

    def rezeroed(self) -> None:
        n = self.node
        n.auto_pending = n.auto_pending or bool(n.get_parameter('auto_activate').value)


class DriverNode(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__('driver', **kwargs)
        values = declare_all(self, PARAMETERS)  # ValueError(reason): exit 2
        self.add_on_set_parameters_callback(make_on_set(
            PARAMETERS, apply=self._apply_parameters, current=current_values(self, PARAMETERS),
            configured=lambda: self.lifecycle_state() != 'unconfigured'))
        self.log = self.get_logger()
        # the command path (times: time.monotonic()); session.glock guards gate and io
        self.gate = TorqueGate(float(values['command_timeout']), bool(values['require_enable']))
        self.session = Session(self.gate, _NodeEvents(self))
        self.glock = self.session.glock
        for name in SESSION_POLICY:
            setattr(self.session, name, values[name])
        self.thread: Optional[threading.Thread] = None
        self.stop_evt = threading.Event()
        self.want_deactivate = False  # serial thread -> executor: zero lost while active
        self.auto_pending = False
        self.cfg: Optional[SessionConfig] = None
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
            self.cfg.v_limit = changes['v_limit']
        if 'auto_activate' in changes:
            self.auto_pending = changes['auto_activate']
        for name in SESSION_POLICY:
            if name in changes:
                setattr(self.session, name, changes[name])

    def _read_params(self) -> SessionConfig:
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        cpr = [int(v) for v in gp('counts_per_rev')]
        kt, ka = float(gp('kt')), float(gp('ka'))
        plant_name = str(gp('plant') or '')
        if plant_name:
            from pendubot_model import load_plant
            plant = load_plant(plant_name)
            cpr = list(plant.counts_per_rev)
            kt, ka = L.gains_from_plant(plant, kt, ka)
        cfg = SessionConfig(
            port=str(gp('port')), rate=int(gp('sample_rate')),
            wd_ms=int(round(float(gp('watchdog_timeout')) * 1000)), cpr=cpr,
            sign=[int(v) for v in gp('joint_sign')], kt=kt, ka=ka, v_limit=float(gp('v_limit')),
            rest_time=float(gp('rest_time')), rest_tolerance=int(gp('rest_tolerance')),
            link_timeout=float(gp('link_timeout')),
            reconnect_period=float(gp('reconnect_period')),
            ping_period=float(gp('ping_period')),
            zero_pose=[float(v) for v in gp('zero_pose')])
        cfg.check()
        return cfg

    # ------------------------------------------------------------------ lifecycle ----
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self.cfg = c = self._read_params()
        except (ValueError, FileNotFoundError) as exc:
            self.log.error(f'configure: bad parameters: {exc}')
            return TransitionCallbackReturn.FAILURE
        try:
            first = self.session.configure(
                c, SerialTransport(c.port, int(self.get_parameter('baud').value)))
        except LinkError as exc:
            self.log.error(f'configure: {exc}')
            return TransitionCallbackReturn.FAILURE
        # zero: counts of the first sample after configure = arm hanging at rest (seed 001)
        self.log.info(
            f'configured {c.port}: {c.rate} Hz, watchdog {c.wd_ms} ms, cpr {c.cpr}, '
            f'kt*ka {c.kt * c.ka:.5f} N*m/V, '
            + ('gated by supervisor/enable' if self.gate.require_enable else 'NO enable gate')
            + f'; zero at counts ({first.count1}, {first.count2}) = q {list(c.zero_pose)} - '
            'the arm must be at rest in that pose now')
        self.stop_evt.clear()
        self.thread = threading.Thread(target=self._serial_loop, name='driver-serial', daemon=True)
        self.session.reader = self.thread
        self.thread.start()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if not self.session.activate():
            return TransitionCallbackReturn.FAILURE
        self.log.info('active: output enabled, streaming commands')
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.session.deactivate()
        self.log.info('inactive: zero sent, output disabled')
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.session.active = False
        self.session.safe_output()
        self._stop_thread()
        self.session.close('cleaned up')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.session.deactivate()
        self._stop_thread()
        self.session.close()
        self.log.info('shut down: output disabled, port closed')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.log.error(f'error processing (from {state.label}): zero + DISABLE, port closed')
        self.session.active = False
        try:
            self.session.safe_output()
        except Exception:  # noqa: BLE001
            pass
        self._stop_thread()
        self.session.close('error processing')
        return TransitionCallbackReturn.SUCCESS  # -> unconfigured

    def lifecycle_state(self) -> str:
        return self._state_machine.current_state[1]

    # ------------------------------------------------------------------ serial thread -
    def _stop_thread(self):
        self.stop_evt.set()
        t, self.thread = self.thread, None
        if t is not None and t is not threading.current_thread():
            t.join(2.0)

    def _serial_loop(self):
        s = self.session
        while not self.stop_evt.is_set():
            try:
                wait = s.poll()
            except Exception as exc:  # noqa: BLE001 - a bug or the context going away
                if self.stop_evt.is_set() or not self.context.ok():
                    break
                self.log.error(f'serial thread: unexpected {type(exc).__name__}: {exc}; '
                               'safe state, reconnecting')
                s.safe_output()
                s.link_lost(f'internal error: {exc}')
                continue
            if wait > 0:
                self.stop_evt.wait(wait)

    # ------------------------------------------------------------------ executor side -
    def _on_command(self, msg: EffortCommand):
        self.session.health.c.commands_received += 1
        now = time.monotonic()
        with self.glock:
            self.gate.command(now, *command_args(msg))
            self.io.after_command(now)

    def _on_enable(self, enable):
        with self.glock:
            self.gate.enable(time.monotonic(), enable)

    def _on_rezero(self, req, resp):
        resp.success, resp.message = self.session.rezero()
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
        elif st == 'inactive' and self.session.activate_refusal() is None:
            if self.trigger_activate() == TransitionCallbackReturn.SUCCESS:
                self.auto_pending = False

    def _publish_diagnostics(self):
        now = time.monotonic()
        ses = self.session
        h, c, d = ses.health, ses.health.c, ses.dec
        w0, s0, p0 = self._diag_win
        self._diag_win = (now, c.samples, c.published)
        dt = max(now - w0, 1e-9)
        lat = ses.latency.window.take()
        rtt = ses.ping_rtt.take()
        s = ses.last_sample
        flags = s.flags if s is not None and h.state == L.UP else 0
        st = DiagnosticStatus(name=status_name(self), hardware_id=str(self.cfg.port if self.cfg else ''))
        zs = ses.zero.state if ses.zero else 'unconfigured'
        lstate = self.lifecycle_state()
        with self.glock:
            gate = self.gate.report(now)
            fault = self.gate.fault
        if h.state != L.UP and lstate in ('inactive', 'active'):
            st.level, st.message = DiagnosticStatus.ERROR, f'link {h.state}: {h.reason}'
        elif flags & P.FLAG_DAC_FAULT:
            st.level, st.message = DiagnosticStatus.ERROR, 'device DAC fault: amplifier disabled'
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
            'port': self.cfg.port if self.cfg else '',
            'firmware': ('%d.%d.%d' % (ses.pong.fw_major, ses.pong.fw_minor, ses.pong.fw_patch))
            if ses.pong else '',
            'protocol_version': str(ses.pong.protocol_version) if ses.pong else '',
            'sample_rate_configured': str(self.cfg.rate) if self.cfg else '',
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
            'dac_fault': str(bool(flags & P.FLAG_DAC_FAULT)),
            'wdt_reset': str(bool(flags & P.FLAG_WDT_RESET)),
            'device_rx_errors': str(ses.pong.rx_errors) if ses.pong else '',
            'rx_error_samples': str(c.rx_error_samples),
            'out_mv': str(s.out_mv if s is not None and h.state == L.UP else 0),
            'effort_applied_nm': f'{L.mv_to_effort(s.out_mv, self.cfg.kt, self.cfg.ka):.4f}'
            if s is not None and self.cfg and h.state == L.UP else '0.0',
            'zero_state': zs,
            'at_rest': str(ses.rest.at_rest),
            'commands_received': str(c.commands_received),
            'commands_sent': str(c.commands_sent),
            'enables_received': str(self.io.enables_received),
            **gate,
            'watchdog_trips': str(c.watchdog_trips),
            'supply_low_events': str(c.supply_low_events),
            'dac_fault_events': str(c.dac_fault_events),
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
        self.session.active = False
        self.session.safe_output()
        self._stop_thread()
        self.session.close()


def main(args=None) -> int:
    # SingleThreadedExecutor: the hot path (SAMPLE -> joint_states, COMMAND) is the serial
    # thread; the executor only carries effort_command, services and timers, and rclpy
    # 7.1's EventsExecutor does not run a LifecycleNode's timers.
    return run_node(DriverNode, args, name='driver', executor='single')


if __name__ == '__main__':
    main()
