"""Supervisor node ``supervisor``: the gate on the command path, and setpoint cycling.

The controller's ``effort_command`` goes straight to the plant; the supervisor holds the right
to cut it. It publishes ``supervisor/enable`` (TorqueEnable, reliable, transient-local) at
every watchdog tick and at once on every change: enabled while armed, without a latched
fault, once both inputs have arrived and while both are younger than stale_timeout; with the
effort limit, the stale-command age and, in balance, the bound around the setpoint. The plant
(pendubot_model.TorqueGate in the sim and the driver) applies commands only while it holds an
enable younger than its lease, so a dead supervisor withdraws it by silence, and checks every
command and sample against those limits itself: a violation zeroes the torque at the plant at
once, and the plant reports it on ``plant/status``, where the supervisor latches it. The
supervisor watches ``plant/status`` and ``controller/state`` (a few tens of messages a second,
not every sample) with the pure ``pendubot_control.safety.Safety``. Ages are on the monotonic
clock.

Services: ``supervisor/arm`` (std_srvs/SetBool; arming clears a latched fault),
``supervisor/cycle_setpoint`` (std_srvs/Trigger). Publishes ``supervisor/status``
(SupervisorStatus) and ``/diagnostics``. Calls the controller's ``controller/set_setpoint``.
See docs/supervisor.md.
"""
from __future__ import annotations

from pendubot_common import qos, run_node
from pendubot_common.diagnostics import status_name
from pendubot_common.params import (ParamSpec, ParamTable, current_values, declare_all,
                                     make_on_set)
import math
import secrets
import sys
import time

from rclpy.node import Node

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pendubot_msgs.msg import ControllerState, PlantStatus, SupervisorStatus, TorqueEnable
from pendubot_msgs.srv import SetSetpoint
from std_srvs.srv import SetBool, Trigger

from pendubot_control.safety import Safety, SafetyConfig, SetpointCycler

TWO_PI = 2.0 * math.pi


def _lease_covers_ticks(v):
    if v['enable_lease'] < 2.0 / v['watchdog_rate']:
        return (f"enable_lease {v['enable_lease']:g} s must cover at least two watchdog periods "
                f"(2 / watchdog_rate = {2.0 / v['watchdog_rate']:g} s)")
    return None


def _below_pi(v):
    return None if v < math.pi else (
        f'must be below pi: |wrap(q1 - q1_setpoint)| never exceeds pi, got {v:g}')


PARAMETERS = ParamTable('supervisor', (
    ParamSpec('plant', 'block1996_energy', 'string',
              'plant parameter set, for the default effort_limit', read_only=True),
    ParamSpec('effort_limit', 0.0, 'double',
              '|command| above this is a fault, N*m; 0 = plant u_max * input_gain * (1 + '
              'effort_margin) (also when set live)', range=(0.0, 1000.0)),
    ParamSpec('effort_margin', 0.05, 'double',
              'relative margin over the plant saturation for the default effort_limit',
              range=(0.0, 1.0), read_only=True),
    ParamSpec('max_balance_error', 1.0, 'double',
              'fault when in balance and |wrap(q1 - q1_setpoint)| exceeds this, rad; below pi',
              range=(0.0, math.pi), lo_open=True, validator=_below_pi),
    ParamSpec('stale_timeout', 0.15, 'double',
              'fault when plant/status or controller/state (each at 25 Hz by default) is older '
              'than this, s', range=(0.0, 1.0), lo_open=True),
    ParamSpec('max_command_age', 0.05, 'double',
              'fault (at the plant, which checks every command) when an effort_command answers '
              'a sample older than the plant\'s newest by more than this, s',
              range=(0.0, 1.0), lo_open=True),
    ParamSpec('startup_grace', 2.0, 'double',
              "s after each input's first arrival in which its staleness disables but does "
              'not latch', range=(0.0, 60.0), read_only=True),
    ParamSpec('require_controller_state', True, 'bool',
              'enable the plant only after (and fault when stale) controller/state', read_only=True),
    ParamSpec('arm_on_start', True, 'bool',
              'armed at start (the demo); false: call supervisor/arm', read_only=True),
    ParamSpec('watchdog_rate', 25.0, 'double',
              'staleness check and supervisor/enable heartbeat rate, Hz',
              range=(0.0, 2000.0), lo_open=True, read_only=True),
    ParamSpec('enable_lease', 0.1, 'double',
              'the plant drops the torque enable this long after the newest one it received, '
              's: a dead supervisor means zero torque within it; >= 2 / watchdog_rate',
              range=(0.0, 1.0), lo_open=True),
    ParamSpec('status_rate', 25.0, 'double',
              'supervisor/status rate, Hz (equal to watchdog_rate: sent on the watchdog tick, '
              'no timer of its own)',
              range=(0.0, 1000.0), lo_open=True, read_only=True),
    ParamSpec('setpoints', None, 'double_array',
              'q1 values (rad, floats) to cycle through, on setpoint_branch; unset = no '
              'cycling', range=(-TWO_PI, TWO_PI), read_only=True),
    ParamSpec('setpoint_branch', 'up', 'string',
              'branch of the setpoints: up (q1 + q2 = pi) or down (q1 + q2 = 0)',
              choices=('up', 'down'), read_only=True),
    ParamSpec('cycle_period', 0.0, 'double',
              'hold each setpoint this long in balance before the next, s; 0 = only on '
              'supervisor/cycle_setpoint', range=(0.0, 3600.0)),
    ParamSpec('setpoint_step', 0.0, 'double',
              "approach a new setpoint in steps of this size, rad; 0 = jump (Block's demo: "
              '0.0873 every 2.0 s)', range=(0.0, math.pi)),
    ParamSpec('setpoint_step_period', 0.5, 'double', 'time between those steps, s',
              range=(0.0, 60.0), lo_open=True),
), check=_lease_covers_ticks)


def _new_token() -> int:
    """A command token for one arming: random, never 0 (0 turns the plant's check off)."""
    return secrets.randbits(64) or 1


def _sec(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


class SupervisorNode(Node):
    def __init__(self, **kwargs):
        super().__init__('supervisor', **kwargs)
        self.values = declare_all(self, PARAMETERS)  # ValueError(reason): exit 2
        self.plant = None
        limit = self._effort_limit(self.values['effort_limit'])
        self.safety = Safety(SafetyConfig(
            effort_limit=limit,
            max_balance_error=float(self._p('max_balance_error')),
            stale_timeout=float(self._p('stale_timeout')),
            require_controller_state=bool(self._p('require_controller_state')),
            startup_grace=float(self._p('startup_grace'))))
        self.branch = str(self._p('setpoint_branch'))
        self.cycler = SetpointCycler(self._p('setpoints') or [], float(self._p('cycle_period')),
                                     float(self._p('setpoint_step')), float(self._p('setpoint_step_period')))
        if bool(self._p('arm_on_start')):
            self.safety.arm()
        self.plant_status = None        # the newest plant/status
        self.effort_applied_max = 0.0   # since the previous supervisor/status
        self.mode = (0, '', math.nan)   # mode_id, mode, stamp it was entered
        self.enables_sent = 0
        self.arm_id = 1 if self.safety.armed else 0
        self.command_token = _new_token()
        self._enable_key_sent = None    # (enabled, balance, q1_setpoint) of the newest one
        self.x_setpoint = [math.nan] * 4
        self.setpoint_result = ''
        self._sp_future = None
        self._pending_q1 = None

        self.pub_enable = self.create_publisher(TorqueEnable, 'supervisor/enable', qos.ENABLE)
        self.pub_status = self.create_publisher(SupervisorStatus, 'supervisor/status', qos.COMMAND)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(PlantStatus, 'plant/status', self._on_plant, qos.COMMAND)
        self.create_subscription(ControllerState, 'controller/state', self._on_cstate, qos.COMMAND)
        self.create_service(SetBool, 'supervisor/arm', self._srv_arm)
        self.create_service(Trigger, 'supervisor/cycle_setpoint', self._srv_cycle)
        self.sp_client = self.create_client(SetSetpoint, 'controller/set_setpoint')
        self.add_on_set_parameters_callback(make_on_set(
            PARAMETERS, apply=self._apply_parameters, current=current_values(self, PARAMETERS)))
        # one timer for the periodic work (every wake-up of a process costs CPU, a few hundred
        # us here, more than the work): status on the watchdog tick when their rates agree
        wd, st = float(self._p('watchdog_rate')), float(self._p('status_rate'))
        self._status_on_tick = abs(wd - st) <= 1e-9 * wd
        self.create_timer(1.0 / wd, self._tick)
        if not self._status_on_tick:
            self.create_timer(1.0 / st, self._publish_status)
        self.create_timer(1.0, self._publish_diagnostics)
        self._publish_enable()
        self.get_logger().info(
            f'effort_limit {limit:.4g} N*m, stale_timeout {self.safety.config.stale_timeout:g} s, '
            f'enable_lease {self._p("enable_lease"):g} s, '
            f'max_balance_error {self.safety.config.max_balance_error:g} rad, '
            f'{"armed" if self.safety.armed else "disarmed"}, setpoints {self.cycler.setpoints}')

    def _p(self, name):
        return self.values[name]

    def _effort_limit(self, value: float) -> float:
        """effort_limit as given, or for 0 the plant's saturation times (1 + effort_margin)."""
        if value > 0:
            return float(value)
        if self.plant is None:
            from pendubot_model import load_plant
            try:
                self.plant = load_plant(self._p('plant'))
            except (OSError, KeyError, ValueError) as exc:
                raise ValueError(f'effort_limit 0 needs the plant {self._p("plant")!r}: {exc}') from None
        return self.plant.u_max_nm * (1.0 + float(self._p('effort_margin')))

    @staticmethod
    def _now() -> float:
        """Receive times and ages: the monotonic clock (a wall-clock step must not make a
        dead stream look fresh)."""
        return time.monotonic()

    # -- the enable ---------------------------------------------------------------------
    def _should_enable(self, now: float) -> bool:
        return self.safety.may_forward() and self.safety.fresh(now)

    @property
    def enabled(self) -> bool:
        """What the newest supervisor/enable said."""
        return bool(self._enable_key_sent and self._enable_key_sent[0])

    def _disable_reason(self) -> str:
        s = self.safety
        if s.fault:
            return f'fault: {s.fault_reason}'
        if not s.armed:
            return 'not armed'
        if s.waiting():
            return 'waiting for ' + ', '.join(s.waiting())
        return 'inputs stale'

    def _enable_key(self, now: float):
        s = self.safety
        bounded = s.balance and s.q1_setpoint is not None
        return (self._should_enable(now), bounded, s.q1_setpoint if bounded else None)

    def _publish_enable(self, key=None) -> None:
        key = key or self._enable_key(self._now())
        en, bounded, q1_sp = key
        c = self.safety.config
        m = TorqueEnable()
        m.header.stamp = self.get_clock().now().to_msg()
        m.enabled = en
        m.lease = float(self._p('enable_lease'))
        m.effort_limit = float(c.effort_limit)
        m.max_command_age = float(self._p('max_command_age'))
        m.arm_id = self.arm_id
        m.command_token = self.command_token
        m.balance = bounded
        m.q1_setpoint = float(q1_sp) if bounded else math.nan
        m.max_balance_error = float(c.max_balance_error)
        m.reason = '' if en else self._disable_reason()
        self.enables_sent += 1
        m.sequence = self.enables_sent
        self.pub_enable.publish(m)
        self._enable_key_sent = key

    def _enable_changed(self) -> None:
        key = self._enable_key(self._now())
        if key != self._enable_key_sent:
            self._publish_enable(key)

    def _latched(self) -> None:
        self.get_logger().error(f'FAULT: {self.safety.fault_reason} -> zero torque until re-armed')
        self._publish_enable()
        self._publish_status()

    # -- inputs -------------------------------------------------------------------------
    def _on_plant(self, msg: PlantStatus) -> None:
        now = self._now()
        self.plant_status = msg
        self.effort_applied_max = max(self.effort_applied_max, float(msg.effort_applied_max))
        s = self.safety
        latched = s.joint_state(now, _sec(msg.header.stamp), msg.position, (),
                                [msg.effort_applied])
        # a fault of this arming (one latched under an earlier one clears with this enable)
        if msg.fault and msg.arm_id == self.arm_id:
            latched = s.plant_fault(now, msg.fault) or latched
        if latched:
            self._latched()
        else:
            self._enable_changed()

    def _on_cstate(self, msg: ControllerState) -> None:
        self.x_setpoint = [float(v) for v in msg.x_setpoint]
        if msg.mode_id != self.mode[0] or msg.mode != self.mode[1]:
            self.mode = (int(msg.mode_id), msg.mode, _sec(msg.header.stamp))
        if self.safety.controller_state(self._now(), msg.mode_id, msg.x_setpoint):
            self._latched()
        else:
            self._enable_changed()

    def _tick(self) -> None:
        """The watchdog tick: staleness check and enable heartbeat, setpoint cycling, and
        supervisor/status when its rate is the watchdog's."""
        self._watchdog()
        self._cycle_tick()
        if self._status_on_tick:
            self._publish_status()

    def _watchdog(self) -> None:
        if self.safety.check(self._now()):
            self._latched()
        else:
            self._publish_enable()  # the heartbeat that renews the plant's lease

    # -- services -----------------------------------------------------------------------
    def _srv_arm(self, req, resp):
        if req.data:
            self.arm_id += 1  # the plant's gate clears a fault it latched under an earlier one
            self.command_token = _new_token()
            resp.message = self.safety.arm()
        else:
            resp.message = self.safety.disarm()
        resp.success = True
        self.get_logger().info(resp.message)
        if self.safety.fault:  # a standing condition latched again at once
            self._latched()
        else:
            self._publish_enable()
            self._publish_status()
        return resp

    def _srv_cycle(self, req, resp):
        try:
            q1 = self.cycler.next(self.x_setpoint[0] if math.isfinite(self.x_setpoint[0]) else None)
        except ValueError as exc:
            resp.success, resp.message = False, str(exc)
            return resp
        resp.success = True
        resp.message = f'setpoint {self.cycler.index}: q1 = {q1:.4f} ({self.branch})'
        self._cycle_tick(force=True)
        return resp

    def _cycle_tick(self, force: bool = False) -> None:
        s = self.safety
        healthy = s.may_forward() and s.balance
        cur = self.x_setpoint[0] if math.isfinite(self.x_setpoint[0]) else None
        q1 = self.cycler.update(self._now(), healthy or (force and s.may_forward()), cur)
        if q1 is not None:
            self._call_setpoint(q1)
        elif self._pending_q1 is not None and self._sp_future is None:
            self._call_setpoint(self._pending_q1)

    def _call_setpoint(self, q1: float) -> None:
        if self._sp_future is not None and not self._sp_future.done():
            self._pending_q1 = q1  # newest wins; sent when the previous call returns
            return
        if not self.sp_client.service_is_ready():
            self._pending_q1 = q1
            self.get_logger().warn('controller/set_setpoint not available', throttle_duration_sec=2.0)
            return
        self._pending_q1 = None
        self._sp_future = self.sp_client.call_async(SetSetpoint.Request(q1=float(q1), branch=self.branch))
        self._sp_future.add_done_callback(lambda fut, q1=q1: self._setpoint_done(fut, q1))

    def _setpoint_done(self, fut, q1) -> None:
        self._sp_future = None
        try:
            r = fut.result()
        except Exception as exc:  # noqa: BLE001
            self.setpoint_result = f'q1 = {q1:.4f}: call failed: {exc}'
        else:
            self.setpoint_result = f'q1 = {q1:.4f}: ' + ('ok' if r.success else f'refused: {r.message}')
        (self.get_logger().info if 'ok' in self.setpoint_result[-2:] else self.get_logger().warn)(
            f'set_setpoint {self.setpoint_result}')

    def _apply_parameters(self, changes):
        """Live parameters, already checked against PARAMETERS (the others are read-only)."""
        c = self.safety.config
        limit = self._effort_limit(changes['effort_limit']) if 'effort_limit' in changes else None
        if limit is not None:
            c.effort_limit = limit
            self.get_logger().info(f'effort_limit {limit:.4g} N*m')
        if 'max_balance_error' in changes:
            c.max_balance_error = changes['max_balance_error']
        if 'stale_timeout' in changes:
            c.stale_timeout = changes['stale_timeout']
        if 'cycle_period' in changes:
            self.cycler.cycle_period = changes['cycle_period']
        if 'setpoint_step' in changes:
            self.cycler.step = changes['setpoint_step']
        if 'setpoint_step_period' in changes:
            self.cycler.step_period = changes['setpoint_step_period']
        for k, v in changes.items():  # after the config took them (it may refuse one)
            self.values[k] = v

    # -- reporting ----------------------------------------------------------------------
    def _publish_status(self) -> None:
        now = self._now()
        s = self.safety
        m = SupervisorStatus()
        m.header.stamp = self.get_clock().now().to_msg()
        m.armed = s.armed
        m.torque_enabled = bool(self.enabled)
        m.fault = s.fault
        m.fault_reason = s.fault_reason
        self._conditions = s.active_conditions(now)
        m.active_conditions = self._conditions
        m.joint_state_age, m.controller_state_age = s.ages(now)
        p = self.plant_status
        if p is not None:
            m.effort_applied = float(p.effort_applied)
            m.position = [float(v) for v in p.position]
            m.sample_stamp = _sec(p.header.stamp)
            m.samples = p.samples
        else:
            m.position, m.sample_stamp = [math.nan, math.nan], math.nan
        m.effort_applied_max = self.effort_applied_max
        self.effort_applied_max = 0.0
        m.mode_id, m.mode, m.mode_since = self.mode
        m.setpoint_index = self.cycler.index
        m.x_setpoint = [float(v) for v in self.x_setpoint]
        m.faults_total = s.faults_total
        self.pub_status.publish(m)

    def _publish_diagnostics(self) -> None:
        now = self._now()
        s = self.safety
        st = DiagnosticStatus(name=status_name(self), hardware_id=str(self._p('plant')))
        if s.fault:
            st.level, st.message = DiagnosticStatus.ERROR, f'fault: {s.fault_reason}'
        elif not self.enabled:
            st.level, st.message = DiagnosticStatus.WARN, self._disable_reason()
        else:
            st.level, st.message = DiagnosticStatus.OK, 'armed, torque enabled'
        js, cs = s.ages(now)
        p = self.plant_status
        kv = {
            'armed': str(s.armed), 'fault': str(s.fault), 'fault_reason': s.fault_reason,
            'active_conditions': ','.join(getattr(self, '_conditions', [])),
            'joint_state_age': f'{js:.4f}', 'controller_state_age': f'{cs:.4f}',
            'effort_applied': f'{p.effort_applied if p else 0.0:.4f}',
            'effort_limit': f'{s.config.effort_limit:.4f}', 'torque_enabled': str(self.enabled),
            'plant_samples': str(p.samples if p else 0),
            'commands_refused': str(p.commands_refused if p else 0),
            'commands_late': str(p.commands_late if p else 0),
            'commands_foreign': str(p.commands_foreign if p else 0),
            'enables_sent': str(self.enables_sent), 'arm_id': str(self.arm_id),
            'faults_total': str(s.faults_total),
            'setpoint_index': str(self.cycler.index),
            'x_setpoint': '[' + ', '.join(f'{v:.4f}' for v in self.x_setpoint) + ']',
            'last_setpoint_result': self.setpoint_result,
        }
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(arr)


def main(args=None) -> int:
    return run_node(SupervisorNode, args, name='supervisor')


if __name__ == '__main__':
    sys.exit(main())
