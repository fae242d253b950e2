"""The controller node: a thin ROS shell around pendubot_control.controller.

Parameters: the table pendubot_control.parameters.PARAMETERS, declared and checked with
pendubot_common.params like every node's; every set goes through the on-set callback, which
calls the pure ``PendubotController.update`` (all changes of one request validated first,
applied atomically; refusals come back with the reason and the old values stay). ``rate``
and ``trigger`` may change live: the timer is re-created.

When a step runs: pendubot_control.trigger.StepTrigger (``trigger`` sample: in the
joint_states callback, decimated to ``rate``; with ``fill_in``, when samples are slower than
``rate``, the steps of the rest of the sample period are planned with it and sent in the
same message (``effort_next``), for the plant to apply at their offsets; timer: a
free-running timer at ``rate``), the same rule ``pendubot_control.closed_loop.run`` models.

Topics (docs/interfaces.md; QoS pendubot_common.qos):
  sub joint_states (sensor_msgs/JointState; joints 'shoulder', 'elbow' found by name) SENSOR
  pub effort_command (pendubot_msgs/EffortCommand, N*m = u * plant.input_gain,
      header.stamp = stamp of the joint sample used) COMMAND: straight to the plant, which
      applies it while the supervisor's enable holds
  pub controller/state (pendubot_msgs/ControllerState) COMMAND, at ``state_rate`` (and at
      once when the mode or the setpoint changes)
  sub supervisor/enable (pendubot_msgs/TorqueEnable) ENABLE: its command_token goes into
      every effort_command (the plant applies only commands with the token of its enable)
Services: controller/set_mode (SetMode), controller/set_setpoint (SetSetpoint; implemented
as an atomic set of the parameters setpoint_q1/setpoint_branch, so they stay in sync).
Nothing is published before the first joint sample. Executor and shutdown: pendubot_common.run_node
(EventsExecutor, never multi-threaded).

Nothing heavy runs in the loop's thread (docs/controller.md, "Off the loop"): the model
adaptation's fits and designs, the rebuild of a live parameter change (a gain design, a
trajectory) and the gain scheduler's designs along a setpoint slew run in a worker process
(``pendubot_control.worker``, normal scheduling), and the loop adopts each result at a step boundary.
The worker's I/O (pickling a job, the pipe, a reply) and the log lines of a step happen after
the step's command is published.
A parameter change is checked at once (names, ranges, the cross-checks, the setpoint's
margin) and answered; it takes effect when built, a few to some tens of ms later. If the
build fails (a design that does not exist), the parameters go back to the values in use and
the node logs why.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Any, Dict, List, Optional

import numpy as np

from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from pendubot_common import qos, run_node
from pendubot_common.decimate import StampDecimator
from pendubot_common.params import current_values, declare_all, make_on_set
from pendubot_msgs.msg import ControllerState, EffortCommand, TorqueEnable
from pendubot_msgs.srv import SetMode, SetSetpoint

from . import parameters
from .controller import PendubotController, build_job
from .laws.balance import Setpoint
from .laws.base import same_value
from .modes import MODE_IDS
from .trigger import StepTrigger
from .worker import Worker

STATS_WINDOW = 1000   # steps in controller/state.compute_stats
JOB_POLL = 0.02       # s: while a job is out, it is also polled between steps at this period


class ControllerNode(Node):
    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        table = parameters.PARAMETERS
        values = declare_all(self, table)  # ValueError -> exit with the reason
        from pendubot_model import integrate, load_plant

        self.plant = load_plant(values["plant"])
        integrate.use_backend(values["model_backend"])
        self.ctl = PendubotController(self.plant, values)  # ValueError -> exit with reason
        # polled after each command (_poll_jobs); the child loads the jobs' modules at once
        self.worker = Worker(io_in_done=False, preload=("pendubot_control.controller",))
        self.ctl.offload = self._submit
        # polls between steps only while a job is out (a timer costs a wake-up each period)
        self._job_timer = self.create_timer(JOB_POLL, self._poll_jobs)
        self._job_timer.cancel()
        self._wanted = (self.ctl.model, self.ctl.config)  # the newest configuration accepted
        self._build = None       # (job, the build it starts from)
        self._rebuild = False    # another change came while a build ran
        self._restoring = False  # the parameters go back after a failed build
        self._compute = np.zeros(STATS_WINDOW)  # the last steps' compute times, s (a ring)
        self._n_compute = 0
        self._adaptations = 0
        self._fits = 0
        self.add_on_set_parameters_callback(
            make_on_set(table, apply=self._apply, current=current_values(self, table)))
        self._sample = None  # (t_stamp_s, stamp_msg, q, dq, recv_latency, u_applied)
        self._idx: Optional[tuple] = None
        self._names: Optional[List[str]] = None
        self._steps = 0
        self._rejected = 0  # observer.rejected last reported
        self._last_step_wall: Optional[float] = None
        self._state_every = StampDecimator()  # controller/state at state_rate on the stamps
        self._state_key = None          # (mode, setpoint) of the last one published
        self.pub_cmd = self.create_publisher(EffortCommand, "effort_command", qos.COMMAND)
        self.pub_state = self.create_publisher(ControllerState, "controller/state", qos.COMMAND)
        self.sub = self.create_subscription(JointState, "joint_states", self._on_joints, qos.SENSOR)
        self._token = 0
        self.create_subscription(TorqueEnable, "supervisor/enable", self._on_enable, qos.ENABLE)
        self.srv_mode = self.create_service(SetMode, "controller/set_mode", self._srv_mode)
        self.srv_sp = self.create_service(SetSetpoint, "controller/set_setpoint", self._srv_setpoint)
        self.timer = None
        self._make_timer()
        x_sp, u_eq = self.ctl.setpoint
        self.get_logger().info(
            f"plant {self.plant.name}, {self.ctl.config.rate:g} Hz, mode {self.ctl.mode}, "
            f"setpoint {[round(v, 4) for v in x_sp]}, u_eq {u_eq:.4f} {self.plant.input_unit}, "
            f"model {integrate.backend()}")

    def _on_enable(self, msg) -> None:
        self._token = int(msg.command_token)

    # -- parameters -----------------------------------------------------------------------
    def _apply(self, changes: Dict[str, Any]) -> None:
        """Accept checked changes (ValueError(reason) refuses them all) and start their
        build in the worker; ``_take_build`` installs it (module docstring)."""
        if self._restoring:  # the values in use: nothing to build
            return
        self._wanted = self.ctl.target(changes, self._wanted[1])
        self._start_build()

    def _start_build(self) -> None:
        if self._build is not None:
            self._rebuild = True  # one build at a time; the next starts from the newest
            return
        model, cfg = self._wanted
        if model is not self.ctl.model and model is not self.ctl.plant:
            model = self.ctl.model  # adopted meanwhile: build on the model in use
        old = self.ctl.built
        if not self.ctl.needs_build(model, cfg):  # nothing to design: in effect at once
            self._install(build_job(model, cfg, old)[0])
            return
        self._build = (self._submit(build_job, model, cfg, old, self.ctl.slew_from()), old)

    def _take_build(self) -> None:
        """Install a finished build (at a step boundary: after a step, or from the timer)."""
        if self._build is None:
            return
        job, old = self._build
        if not job.done():
            return
        self._build = None
        try:
            nb, taken = job.result()
        except Exception as exc:  # noqa: BLE001 - a refused design: back to the values in use
            self._restore(f"{type(exc).__name__}: {exc}" if not isinstance(exc, ValueError)
                          else str(exc))
            return
        if old is not self.ctl.built:  # a model was adopted meanwhile: build again on it
            self._start_build()
            return
        nb.relink(old, taken)
        self._install(nb)
        if self._rebuild:
            self._rebuild = False
            self._start_build()

    def _install(self, nb) -> None:
        key = self._trigger_key()
        self.ctl.install(nb)
        if self._trigger_key() != key:
            self._make_timer()

    def _restore(self, why: str) -> None:
        """A build failed: the parameters go back to the configuration in use."""
        cfg = self.ctl.config
        back = [Parameter(k, self.get_parameter(k).type_, cfg[k])
                for k, v in self._wanted[1].as_dict().items() if not same_value(v, cfg[k])]
        self._wanted = (self.ctl.model, cfg)
        self._rebuild = False
        self.get_logger().error(
            f"parameter change not built ({why}): back to "
            + ", ".join(f"{p.name} = {p.value}" for p in back))
        self._restoring = True
        try:
            self.set_parameters(back)
        finally:
            self._restoring = False

    def _trigger_key(self):
        cfg = self.ctl.config
        return (cfg.rate, cfg.trigger, cfg.fill_in)

    def _make_timer(self) -> None:
        """The step trigger, and a timer only for trigger timer (a sample-triggered loop
        plans its fill-in steps with the sample)."""
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        self.trigger = StepTrigger(*self._trigger_key())
        cfg = self.ctl.config
        if cfg.trigger == "timer":
            self.timer = self.create_timer(1.0 / cfg.rate, self._on_timer)

    # -- services -------------------------------------------------------------------------
    def _srv_mode(self, req, resp):
        try:
            self.ctl.set_mode(req.mode)
            resp.success, resp.message = True, f"mode {req.mode}"
        except ValueError as exc:
            resp.success, resp.message = False, str(exc)
        return resp

    def _srv_setpoint(self, req, resp):
        res = self.set_parameters_atomically([
            Parameter("setpoint_q1", Parameter.Type.DOUBLE, float(req.q1)),
            Parameter("setpoint_branch", Parameter.Type.STRING, req.branch)])
        resp.success = bool(res.successful)
        sp = Setpoint(*self._wanted)  # accepted: the one being built (checked, cheap)
        x_sp, u_eq = sp.x, sp.u_eq
        resp.message = res.reason if not res.successful else "ok"
        resp.x_setpoint = [float(v) for v in x_sp]
        resp.u_eq = float(u_eq)
        return resp

    # -- loop -----------------------------------------------------------------------------
    def _on_joints(self, msg: JointState) -> None:
        if self._names != list(msg.name):
            try:
                self._idx = (msg.name.index("shoulder"), msg.name.index("elbow"))
                self._names = list(msg.name)
            except ValueError:
                self.get_logger().warn("joint_states without 'shoulder'/'elbow'",
                                       throttle_duration_sec=5.0)
                return
        i, j = self._idx
        try:
            q = (float(msg.position[i]), float(msg.position[j]))
        except IndexError:
            return
        dq = None  # measured velocities feed only estimator measured
        if self.ctl.config.estimator == "measured" and len(msg.velocity) > max(i, j):
            dq = (float(msg.velocity[i]), float(msg.velocity[j]))
        # the shoulder torque the plant applied (sim/driver publish it): corrects the
        # estimator's input history when the command did not reach the arm
        u_applied = (float(msg.effort[i]) / self.plant.input_gain
                     if len(msg.effort) > i else None)
        st = msg.header.stamp
        t = st.sec + 1e-9 * st.nanosec
        now = self.get_clock().now().nanoseconds * 1e-9
        self._sample = (t, st, q, dq, now - t, u_applied)
        if self.trigger.sample(t):
            self._step(now)

    def _on_timer(self) -> None:
        if self._sample is not None and self.trigger.timer():
            self._step()

    def _step(self, now: Optional[float] = None) -> None:
        """One step on the newest sample; ``now``: the stamps' clock read as the sample
        arrived (the callback that steps on it reads no second time)."""
        s = self._sample
        t0 = time.perf_counter()
        period = 0.0 if self._last_step_wall is None else t0 - self._last_step_wall
        self._last_step_wall = t0
        t, stamp, q, dq, latency, u_applied = s
        # t_now on the stamps' clock: the library predicts the estimate from the sample time
        # to now + input_delay (delay compensation; also when no new sample arrived)
        if now is None:
            now = self.get_clock().now().nanoseconds * 1e-9
        r = self.ctl.step(t, q, dq, t_now=now, u_applied=u_applied)
        if self.ctl.observer.rejected != self._rejected:
            self._rejected = self.ctl.observer.rejected
            self.get_logger().warn(
                f"joint sample with a non-finite position or velocity dropped "
                f"({self._rejected} so far)", throttle_duration_sec=1.0)
        # fill_in: the steps of the rest of the sample period, planned now on the held
        # sample (what steps between samples would compute) and sent with this command
        plan = [self.ctl.step(t, q, dq, t_now=now + off, u_applied=u_applied)
                for off in self.trigger.fill_offsets()]
        effort = r.u * self.plant.input_gain
        cmd = EffortCommand()
        cmd.header.stamp = stamp
        cmd.effort = float(effort)
        cmd.token = self._token
        if self.ctl.config.command_latency > 0:
            cmd.act_delay = max(0.0, r.t_act - t)
        if plan:
            cmd.effort_next = [float(p.u * self.plant.input_gain) for p in plan]
            cmd.period = self.trigger.Ts
        self.pub_cmd.publish(cmd)
        compute = time.perf_counter() - t0
        self._compute[self._n_compute % STATS_WINDOW] = compute
        self._n_compute += 1
        self._steps += 1 + len(plan)
        for res in [r] + plan:
            if self._state_is_due(t, res):
                self._publish_state(res, stamp, res.u * self.plant.input_gain, period,
                                    latency, compute)
        self._log_fits()
        self._poll_jobs()

    def _submit(self, fn, *args):
        """A job for the worker; the poll timer runs until it is answered."""
        job = self.worker.submit(fn, *args)
        if self._job_timer.is_canceled():
            self._job_timer.reset()
        return job

    def _poll_jobs(self) -> None:
        """The worker's I/O, then a finished build installed (after a step, or from the
        timer between steps while a job is out)."""
        self.worker.poll()
        self._take_build()
        if not self.worker.pending and not self._job_timer.is_canceled():
            self._job_timer.cancel()

    def _log_fits(self) -> None:
        if self.ctl.adaptations != self._adaptations:
            self._adaptations = self.ctl.adaptations
            if self._adaptations:
                self._log_adaptation()
        ad = self.ctl.adapter
        if ad.fits != self._fits:
            self._fits = ad.fits
            if ad.last_reason:  # refused, or significant but not adopted (why)
                self.get_logger().info(f"model fit {ad.fits} not adopted: {ad.last_reason}")

    def _state_is_due(self, t: float, r) -> bool:
        """controller/state at state_rate on the step stamps, and at once on a change of
        mode or setpoint (the supervisor's bounds check follows them)."""
        key = (r.mode, tuple(r.x_setpoint))
        rate = self.ctl.config.state_rate
        self._state_every.period = 1.0 / rate if rate > 0 else 0.0
        changed, self._state_key = key != self._state_key, key
        return self._state_every.due(t, now=changed)

    def compute_stats(self) -> List[float]:
        """p50, p99, max of the last STATS_WINDOW steps' compute time, s (order statistics
        by np.partition: np.percentile costs ten times as much, at every state message)."""
        c = self._compute[:min(self._n_compute, STATS_WINDOW)]
        n = len(c)
        if not n:
            return [0.0, 0.0, 0.0]
        i50, i99 = (n - 1) // 2, min(n - 1, int(0.99 * (n - 1) + 0.5))
        part = np.partition(c, (i50, i99, n - 1))
        return [float(part[i50]), float(part[i99]), float(part[n - 1])]

    def _publish_state(self, r, stamp, effort, period, latency, compute) -> None:
        m = ControllerState()
        m.header.stamp = stamp
        m.mode_id = MODE_IDS[r.mode]
        m.mode = r.mode
        m.swingup_method = self.ctl.config.swingup_method
        m.x_setpoint = [float(v) for v in r.x_setpoint]
        m.u_eq = float(r.u_eq)
        m.x_hat = [float(v) for v in r.x_hat]
        m.energy = float(r.energy)
        m.energy_setpoint = float(r.energy_setpoint)
        m.energy_target = float(r.energy_target)
        m.model_theta = [float(v) for v in self.ctl.model.theta]
        m.model_adaptations = self.ctl.adaptations
        m.u = float(r.u)
        m.u_unsaturated = float(r.u_unsat) if math.isfinite(r.u_unsat) else 0.0
        m.effort = float(effort)
        m.saturated = bool(r.saturated)
        m.period = float(period)
        m.latency = float(latency)
        m.step = self._steps
        m.compute_time = compute
        m.compute_stats = self.compute_stats()
        m.jobs_pending = self.worker.pending
        self.pub_state.publish(m)

    def on_exit(self) -> None:
        self.worker.close()

    def _log_adaptation(self) -> None:
        fit = self.ctl.adapted_fit
        ratio = [round(a / b, 3) for a, b in zip(self.ctl.model.theta, self.plant.theta)]
        self.get_logger().info(
            f"model adapted ({self._adaptations}): theta / plant file {ratio}, from "
            f"{fit.samples} samples (energy residual {fit.stats['energy_rel']:.3f}, "
            + ("theta held, the friction alone" if fit.theta_held else
               f"standard errors {[round(100 * v, 1) for v in fit.stats['se_rel']]} %")
            + f", position error {fit.stats.get('prediction_ratio', math.nan):.2f} x the "
            "model's)"
            + ("" if fit.fv is None else
               f"; friction fv {[round(v, 6) for v in fit.fv]}, fc "
               f"{[round(v, 6) for v in fit.fc]} (native units)")
            + f"; balance gain {[round(v, 3) for v in self.ctl.setpoint_gain]}")


def main(args=None) -> int:
    return run_node(ControllerNode, args, name="controller")


if __name__ == "__main__":
    sys.exit(main())
