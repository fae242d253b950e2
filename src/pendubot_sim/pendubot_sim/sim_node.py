"""Simulator node ``sim``: the pendubot model integrated at a fixed step in real time.

Publishes what the driver publishes (docs/interfaces.md): ``joint_states`` at the rig's sample
rate with encoder-quantised positions, the applied shoulder torque (N*m, after saturation) in
``effort[0]``, header.stamp = the sample's time. Applies ``effort_command`` (N*m) through the
plant-side gate (pendubot_model.TorqueGate: only while the supervisor's leased enable holds,
zero when no command has arrived for ``command_timeout``), converted to the plant's native
unit and saturated at u_max. The plant and its timing rules are pendubot_model's
``PlantStepper`` (RK4, zero-order hold, causal pickup, gate, saturation, encoders), the same
the pure closed loop drives; this node is the shell: clock, topics, services, parameters,
diagnostics. See docs/sim.md.

Timing: one timer at the publish rate on the steady clock. Each tick integrates the steps the
wall clock demands since the start (catch-up without drift), applying every command and
enable from the first step that starts at or after its arrival, and publishes each sample as
soon as it is integrated; a lag larger than ``max_catchup`` is dropped (counted) instead of
being raced through.
"""
from __future__ import annotations

from pendubot_common import qos, run_node
from pendubot_common.plant_io import PlantIO, command_args
from pendubot_common.description import PARAMETER as DESCRIPTION, publish_robot_description
from pendubot_common.diagnostics import status_name
from pendubot_common.params import (ParamSpec, ParamTable, current_values, declare_all,
                                     make_on_set)
import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from pendubot_msgs.msg import EffortCommand
from pendubot_msgs.srv import ResetState
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool

from pendubot_model import TorqueGate, integrate, load_plant
from pendubot_model.plant_stepper import PlantStepper

JOINT_NAMES = ['shoulder', 'elbow']

MAX_RATE = 20000.0   # Hz: step and publish rates above this are a typo, not a plant


def _rtf_needs_clock(v):
    if v['real_time_factor'] != 1.0 and not v['publish_clock']:
        return ('real_time_factor != 1 needs publish_clock: true (stamps would not be wall '
                'time)')
    return None


PARAMETERS = ParamTable('sim', (
    ParamSpec('plant', 'block1996_energy', 'string',
              'plant parameter set (config/plants/<name>.yaml or a path)', read_only=True),
    ParamSpec('step_rate', 0.0, 'double',
              'integration rate, Hz (RK4 step h = 1/step_rate); 0 = the smallest whole '
              'multiple of publish_rate at or above 1 kHz (1 kHz for 200 Hz rigs, 1.25 kHz for '
              'the 0.8 ms rig)', range=(0.0, MAX_RATE), read_only=True),
    ParamSpec('publish_rate', 0.0, 'double',
              'joint_states rate, Hz; 0 = 1/plant.sample_period (the rig); must be '
              'step_rate/k', range=(0.0, MAX_RATE), read_only=True),
    ParamSpec('publish_velocity', False, 'bool',
              'publish true joint velocities (the rig publishes none)'),
    ParamSpec('command_timeout', 0.012, 'double',
              'apply zero when no effort_command for this long, s (sim time); at most 50 ms: '
              "the graph's deadline for a dead controller -> zero torque", range=(0.0, 0.05),
              lo_open=True),
    ParamSpec('require_enable', True, 'bool',
              "apply effort_command only while the supervisor's leased enable "
              '(supervisor/enable) holds; false: no supervisor (benches, a lab\'s own gate)',
              read_only=True),
    ParamSpec('initial_state', [0.0, 0.0, 0.0, 0.0], 'double_array',
              'x0 = [q1, q2, dq1, dq2], rad and rad/s (floats); [0, 0, 0, 0] = hanging down',
              range=(-100.0, 100.0), length=(4,), read_only=True),
    ParamSpec('publish_clock', False, 'bool',
              'publish /clock (sim time) with each sample; stamps then start at 0',
              read_only=True),
    ParamSpec('real_time_factor', 1.0, 'double',
              'sim seconds per wall second (> 1 faster); != 1 needs publish_clock',
              range=(0.0, 100.0), lo_open=True, read_only=True),
    ParamSpec('max_catchup', 0.05, 'double',
              'largest lag integrated in one tick, s of sim time; more is dropped (counted), '
              'not raced through', range=(0.0, 1.0), lo_open=True, read_only=True),
    ParamSpec('inject_nan_at', -1.0, 'double',
              'fault injection: positions NaN from this sim time on (s since start; < 0 off); '
              'setting it re-arms the injection', range=(-1.0, 1e6)),
    ParamSpec('status_rate', 25.0, 'double',
              'plant/status rate, Hz, on the sample stamps (and at once when the torque gate '
              'latches a fault)', range=(0.0, MAX_RATE), lo_open=True, read_only=True),
    ParamSpec('diagnostics_period', 1.0, 'double', '/diagnostics period, s (wall)',
              range=(0.0, 60.0), lo_open=True, read_only=True),
    integrate.backend_parameter(),
    DESCRIPTION,
), check=_rtf_needs_clock)


def stamp_from_seconds(t: float) -> Time:
    ns = int(round(t * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def auto_step_rate(publish_rate: float, at_least: float = 1000.0) -> float:
    """The smallest whole multiple of the publish rate that is at least `at_least` Hz
    (1 kHz for the 200 Hz rigs, 1.25 kHz for seed 001's 0.8 ms rig)."""
    return publish_rate * max(1, math.ceil(at_least / publish_rate - 1e-9))


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim', **kwargs)
        values = declare_all(self, PARAMETERS)  # ValueError(reason): exit 2
        gp = values.__getitem__
        self.plant = load_plant(gp('plant'))
        integrate.use_backend(gp('model_backend'))
        publish_rate = float(gp('publish_rate')) or 1.0 / self.plant.sample_period
        step_rate = float(gp('step_rate')) or auto_step_rate(publish_rate)
        self.rtf = float(gp('real_time_factor'))
        self.publish_clock = bool(gp('publish_clock'))
        x0 = [float(v) for v in gp('initial_state')]
        # ranges, types and real_time_factor/publish_clock: checked by declare_all
        if not 0 < publish_rate <= step_rate:
            raise ValueError(f'sim: publish_rate {publish_rate:g} Hz must be in (0, step_rate '
                             f'= {step_rate:g} Hz]')
        self.h = 1.0 / step_rate
        self.step_rate = step_rate
        self.pub_every = max(1, int(round(step_rate / publish_rate)))
        if abs(self.pub_every * publish_rate - step_rate) > 1e-6 * step_rate:
            self.get_logger().warn(
                f'publish_rate {publish_rate} Hz is not step_rate/k: publishing every '
                f'{self.pub_every} steps = {step_rate / self.pub_every:.3f} Hz')
        self.publish_rate = step_rate / self.pub_every
        self.max_catchup_steps = max(1, int(float(gp('max_catchup')) / self.h))
        self.command_timeout = float(gp('command_timeout'))
        self.publish_velocity = bool(gp('publish_velocity'))
        self.inject_nan_at = float(gp('inject_nan_at'))
        if self.get_parameter('use_sim_time').value:
            self.get_logger().warn('use_sim_time is ignored by the sim: it is the clock')

        self.gate = TorqueGate(self.command_timeout, bool(gp('require_enable')))
        self.nan_fired = False
        # statistics
        self.late_steps = 0             # steps integrated later than one tick after due
        self.tick_late_max = 0.0        # s, the latest tick since the last diagnostics
        self.dropped_steps = 0          # steps skipped because the lag exceeded max_catchup
        self.commands_received = 0
        self._win = (time.monotonic(), 0, 0.0, 0, 0)   # wall, n, t, samples, dropped

        self.js_pub = self.create_publisher(JointState, 'joint_states', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.clock_pub = self.create_publisher(ClockMsg, '/clock', 10) if self.publish_clock else None
        self.create_subscription(EffortCommand, 'effort_command', self._on_command, qos.COMMAND)
        self.io = PlantIO(self, self.gate, float(gp('status_rate')), self._on_enable)
        publish_robot_description(self, self.plant)
        self.create_service(ResetState, 'sim/reset', self._on_reset)
        self.create_service(SetBool, 'sim/inject_nan', self._on_inject_nan)
        self.add_on_set_parameters_callback(make_on_set(
            PARAMETERS, apply=self._apply_parameters, current=current_values(self, PARAMETERS)))

        # time base: stamps are epoch + plant time; epoch = ROS time now, or 0 with /clock
        self._loop_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.t0_mono = time.monotonic()
        self.epoch = 0.0 if self.publish_clock else self.get_clock().now().nanoseconds * 1e-9
        self.plant_sim = PlantStepper(self.plant, self.h, self.gate, sample_every=self.pub_every,
                                      x0=x0, epoch=self.epoch)
        self.plant_sim.on_command = self.io.after_command
        self._begin_step()
        self.create_timer(self.h * self.pub_every / self.rtf, self._tick, clock=self._loop_clock)
        self.create_timer(float(gp("diagnostics_period")), self._publish_diagnostics, clock=self._loop_clock)
        self.get_logger().info(
            f'plant {self.plant.name}: step {step_rate:g} Hz, joint_states {self.publish_rate:g} Hz, '
            f'command_timeout {self.command_timeout * 1e3:g} ms, model {integrate.backend()}, '
            + ('gated by supervisor/enable, ' if self.gate.require_enable else 'NO enable gate, ')
            + (f'/clock at x{self.rtf:g}' if self.publish_clock else 'real time'))

    # -- loop ---------------------------------------------------------------------------
    def _sim_now(self) -> float:
        """Now on the sim's time axis (what the plant's t is measured on)."""
        return (time.monotonic() - self.t0_mono) * self.rtf

    def _tick(self):
        s = self.plant_sim
        due = s.steps_due(self._sim_now())
        if due <= 0:
            return
        if due > self.max_catchup_steps:
            drop = due - self.max_catchup_steps
            self.dropped_steps += drop
            if self.publish_clock:
                # sim time is the clock: fall behind instead of jumping
                self.t0_mono += drop * self.h / self.rtf
            else:
                # stamps stay wall time: the physics pauses for `drop` steps (gap in samples)
                s.skip(drop)
                self._begin_step()
            due = self.max_catchup_steps
        self.late_steps += max(0, due - self.pub_every)
        if due > self.pub_every:
            self.tick_late_max = max(self.tick_late_max,
                                     (due - self.pub_every) * self.h / self.rtf)
        for _ in range(due):
            s.integrate()
            self._begin_step()

    def _begin_step(self):
        """The plant begins its step at its t; publish the sample when one is due."""
        s = self.plant_sim
        if not self.nan_fired and 0.0 <= self.inject_nan_at <= s.t:
            self.nan_fired = s.nan_positions = True
            self.get_logger().warn(f'fault injection: NaN positions from t = {s.t:.3f} s')
        smp = s.begin_step(s.sample_due)
        if smp is None:
            return
        stamp = stamp_from_seconds(smp.stamp)
        if self.clock_pub is not None:
            self.clock_pub.publish(ClockMsg(clock=stamp))
        msg = JointState()
        msg.header.stamp = stamp
        msg.name = JOINT_NAMES
        msg.position = list(smp.position)
        msg.velocity = list(smp.velocity) if self.publish_velocity else []
        msg.effort = [smp.effort, 0.0]
        self.js_pub.publish(msg)
        self.io.published(smp.t, stamp, smp.stamp, msg.position, smp.effort)

    # -- inputs -------------------------------------------------------------------------
    def _on_command(self, msg: EffortCommand):
        self.commands_received += 1
        self.plant_sim.command(self._sim_now(), *command_args(msg))

    def _on_enable(self, enable):
        self.plant_sim.enable(self._sim_now(), enable)

    def _on_reset(self, req, resp):
        x = [float(v) for v in req.x]
        if not all(math.isfinite(v) for v in x):
            resp.success, resp.message = False, 'x must be finite'
            return resp
        self.plant_sim.reset(x)
        self.plant_sim.nan_positions = False
        self.nan_fired = True  # inject_nan_at fires once; reset clears it
        resp.success, resp.message = True, f'state reset at t = {self.plant_sim.t:.3f} s'
        self.get_logger().info(f'reset to {x}')
        return resp

    def _on_inject_nan(self, req, resp):
        self.plant_sim.nan_positions = bool(req.data)
        self.nan_fired = True
        resp.success = True
        resp.message = 'positions NaN from the next sample' if req.data else 'NaN injection cleared'
        self.get_logger().warn(resp.message)
        return resp

    def _apply_parameters(self, changes):
        """Live parameters, already checked against PARAMETERS (the others are read-only)."""
        if 'command_timeout' in changes:
            self.command_timeout = changes['command_timeout']
            self.gate.command_timeout = self.command_timeout
        if 'publish_velocity' in changes:
            self.publish_velocity = changes['publish_velocity']
        if 'inject_nan_at' in changes:
            self.inject_nan_at = changes['inject_nan_at']
            self.nan_fired = False

    # -- diagnostics --------------------------------------------------------------------
    def _publish_diagnostics(self):
        now = time.monotonic()
        s = self.plant_sim
        w0, n0, t0, s0, d0 = self._win
        self._win = (now, s.n, s.t, self.io.samples, self.dropped_steps)
        dt = max(now - w0, 1e-9)
        integrated = (s.n - n0) - (self.dropped_steps - d0) * (0 if self.publish_clock else 1)
        rate = integrated / dt
        rtf = (s.t - t0) / dt
        pub_rate = (self.io.samples - s0) / dt
        nominal = self.step_rate * self.rtf
        st = DiagnosticStatus(name=status_name(self), hardware_id=self.plant.name)
        finite = all(math.isfinite(v) for v in s.x)
        if not finite or s.nan_positions:
            st.level, st.message = DiagnosticStatus.ERROR, (
                'state not finite' if not finite else 'NaN positions injected')
        elif self.dropped_steps > d0 or rate < 0.9 * nominal:
            st.level, st.message = DiagnosticStatus.WARN, 'falling behind real time'
        else:
            st.level, st.message = DiagnosticStatus.OK, 'running'
        kv = {
            'plant': self.plant.name,
            'sim_time': f'{s.t:.4f}',
            'step_rate_nominal': f'{nominal:.1f}',
            'step_rate_achieved': f'{rate:.1f}',
            'real_time_factor_achieved': f'{rtf:.4f}',
            'publish_rate_achieved': f'{pub_rate:.1f}',
            'late_steps': str(self.late_steps),
            'tick_late_max_ms': f'{1e3 * self.tick_late_max:.2f}',
            'dropped_steps': str(self.dropped_steps),
            'commands_received': str(self.commands_received),
            'enables_received': str(self.io.enables_received),
            **self.gate.report(s.t),
            'u_applied_nm': f'{s.u_applied * s.input_gain:.4f}',
            'x': '[' + ', '.join(f'{v:.4f}' for v in s.x) + ']',
        }
        st.values = [KeyValue(key=k, value=v) for k, v in kv.items()]
        self.tick_late_max = 0.0
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)


def main(args=None) -> int:
    return run_node(SimNode, args, name='sim')


if __name__ == '__main__':
    main()
