"""Supervisor node ``supervisor``: the gate on the command path, and setpoint cycling.

Forwards ``controller/command`` to ``effort_command`` (the plant's input) while armed and
healthy, event-driven (each command is checked and forwarded in its own callback: no extra
delay, and the supervisor never re-sends an old command). Otherwise it sends zero, once per
joint sample (stamped with the sample), and immediately when a fault latches. The checks are
the pure ``pendubot_control.safety.Safety``; a watchdog timer evaluates staleness.

Services: ``supervisor/arm`` (std_srvs/SetBool; arming clears a latched fault),
``supervisor/cycle_setpoint`` (std_srvs/Trigger). Publishes ``supervisor/status``
(SupervisorStatus) and ``/diagnostics``. Calls the controller's ``controller/set_setpoint``.
See docs/supervisor.md.
"""
from __future__ import annotations

from pendubot_common import run_node
from pendubot_common.params import (ParamSpec, ParamTable, current_values, declare_all,
                                     make_on_set)
import math
import sys

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pendubot_msgs.msg import ControllerState, EffortCommand, SupervisorStatus
from pendubot_msgs.srv import SetSetpoint
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from pendubot_control.safety import Safety, SafetyConfig, SetpointCycler

RELIABLE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                      reliability=ReliabilityPolicy.RELIABLE)
SENSOR = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5,
                    reliability=ReliabilityPolicy.BEST_EFFORT)

TWO_PI = 2.0 * math.pi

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
              'fault when in balance and |wrap(q1 - q1_setpoint)| exceeds this, rad',
              range=(0.0, TWO_PI), lo_open=True),
    ParamSpec('stale_timeout', 0.05, 'double',
              'fault when joint_states or controller/state is older than this, s',
              range=(0.0, 1.0), lo_open=True),
    ParamSpec('startup_grace', 2.0, 'double',
              's after the first joint sample in which staleness blocks forwarding but does '
              'not latch', range=(0.0, 60.0), read_only=True),
    ParamSpec('require_controller_state', True, 'bool',
              'forward only after (and fault when stale) controller/state', read_only=True),
    ParamSpec('arm_on_start', True, 'bool',
              'armed at start (the demo); false: call supervisor/arm', read_only=True),
    ParamSpec('watchdog_rate', 200.0, 'double', 'staleness check rate, Hz',
              range=(0.0, 2000.0), lo_open=True, read_only=True),
    ParamSpec('status_rate', 20.0, 'double', 'supervisor/status rate, Hz',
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
))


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
        self.effort_forwarded = 0.0
        self.forwarded_total = 0
        self.zeros_total = 0
        self.x_setpoint = [math.nan] * 4
        self.setpoint_result = ''
        self._sp_future = None
        self._pending_q1 = None

        self.pub_cmd = self.create_publisher(EffortCommand, 'effort_command', RELIABLE)
        self.pub_status = self.create_publisher(SupervisorStatus, 'supervisor/status', RELIABLE)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(JointState, 'joint_states', self._on_joints, SENSOR)
        self.create_subscription(EffortCommand, 'controller/command', self._on_command, RELIABLE)
        self.create_subscription(ControllerState, 'controller/state', self._on_cstate, RELIABLE)
        self.create_service(SetBool, 'supervisor/arm', self._srv_arm)
        self.create_service(Trigger, 'supervisor/cycle_setpoint', self._srv_cycle)
        self.sp_client = self.create_client(SetSetpoint, 'controller/set_setpoint')
        self.add_on_set_parameters_callback(make_on_set(
            PARAMETERS, apply=self._apply_parameters, current=current_values(self, PARAMETERS)))
        self.create_timer(1.0 / float(self._p('watchdog_rate')), self._watchdog)
        self.create_timer(1.0 / float(self._p('status_rate')), self._publish_status)
        self.create_timer(0.05, self._cycle_tick)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(
            f'effort_limit {limit:.4g} N*m, stale_timeout {self.safety.config.stale_timeout:g} s, '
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

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- command path -------------------------------------------------------------------
    def _send(self, effort: float, stamp) -> None:
        m = EffortCommand()
        m.header.stamp = stamp
        m.effort = float(effort)
        self.pub_cmd.publish(m)
        self.effort_forwarded = float(effort)

    def _send_zero(self, stamp=None) -> None:
        if stamp is None:
            stamp = self.get_clock().now().to_msg()
        self._send(0.0, stamp)
        self.zeros_total += 1

    def _latched(self) -> None:
        self.get_logger().error(f'FAULT: {self.safety.fault_reason} -> zero torque until re-armed')
        self._send_zero(self._last_js_stamp_msg())
        self._publish_status()

    def _last_js_stamp_msg(self):
        return getattr(self, '_js_stamp_msg', None)

    def _on_command(self, msg: EffortCommand) -> None:
        stamp = _sec(msg.header.stamp)
        effort, latched = self.safety.command(self._now(), stamp if stamp > 0 else None, msg.effort)
        if latched:
            self._latched()
        elif effort is not None:
            self._send(effort, msg.header.stamp)
            self.forwarded_total += 1

    def _on_joints(self, msg: JointState) -> None:
        self._js_stamp_msg = msg.header.stamp
        if self.safety.joint_state(self._now(), _sec(msg.header.stamp), msg.position,
                                   msg.velocity, msg.effort):
            self._latched()
        elif not self.safety.may_forward():
            self._send_zero(msg.header.stamp)

    def _on_cstate(self, msg: ControllerState) -> None:
        self.x_setpoint = [float(v) for v in msg.x_setpoint]
        if self.safety.controller_state(self._now(), msg.mode_id, msg.x_setpoint):
            self._latched()

    def _watchdog(self) -> None:
        if self.safety.check(self._now()):
            self._latched()

    # -- services -----------------------------------------------------------------------
    def _srv_arm(self, req, resp):
        resp.message = self.safety.arm() if req.data else self.safety.disarm()
        resp.success = True
        if not req.data:
            self._send_zero(self._last_js_stamp_msg())
        self.get_logger().info(resp.message)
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
        for k, v in changes.items():
            self.values[k] = v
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

    # -- reporting ----------------------------------------------------------------------
    def _publish_status(self) -> None:
        now = self._now()
        s = self.safety
        m = SupervisorStatus()
        m.header.stamp = self.get_clock().now().to_msg()
        m.armed = s.armed
        m.fault = s.fault
        m.fault_reason = s.fault_reason
        self._conditions = s.active_conditions(now)
        m.active_conditions = self._conditions
        m.joint_state_age, m.controller_state_age, m.command_age = s.ages(now)
        m.effort_forwarded = self.effort_forwarded
        m.setpoint_index = self.cycler.index
        m.x_setpoint = [float(v) for v in self.x_setpoint]
        m.faults_total = s.faults_total
        self.pub_status.publish(m)

    def _publish_diagnostics(self) -> None:
        now = self._now()
        s = self.safety
        st = DiagnosticStatus(name='supervisor', hardware_id=str(self._p('plant')))
        if s.fault:
            st.level, st.message = DiagnosticStatus.ERROR, f'fault: {s.fault_reason}'
        elif not s.may_forward():
            st.level = DiagnosticStatus.WARN
            st.message = 'disarmed' if not s.armed else 'waiting for ' + ', '.join(s.waiting())
        else:
            st.level, st.message = DiagnosticStatus.OK, 'armed, forwarding'
        js, cs, cmd = s.ages(now)
        kv = {
            'armed': str(s.armed), 'fault': str(s.fault), 'fault_reason': s.fault_reason,
            'active_conditions': ','.join(getattr(self, '_conditions', [])),
            'joint_state_age': f'{js:.4f}', 'controller_state_age': f'{cs:.4f}',
            'command_age': f'{cmd:.4f}', 'effort_forwarded': f'{self.effort_forwarded:.4f}',
            'effort_limit': f'{s.config.effort_limit:.4f}', 'forwarded_total': str(self.forwarded_total),
            'zeros_total': str(self.zeros_total), 'faults_total': str(s.faults_total),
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
