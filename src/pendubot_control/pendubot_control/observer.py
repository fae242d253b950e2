"""The controller's observer (pure; no ROS): the state estimate an input is computed from.

Three jobs, in this order on each step:
  reconciliation  a sample's reported applied input (joint_states effort) that matches none
                  of the commands that may have been acting then (the supervisor held zero,
                  a device limit clipped it) corrects the input history since the previous
                  sample, and the prediction holds it until a sample agrees again;
  estimation      the velocity estimator (``estimator`` group: fd3 | kalman | measured |
                  luenberger | reduced) on
                  each new sample, at its time t - measurement_delay (a sample with a
                  non-finite position or velocity is dropped and counted, ``rejected``);
  prediction      delay compensation (``prediction`` group): the estimate at the sample time
                  predicted with the model in use and the input history to the time the
                  step's input acts (t_now + input_delay).
"""
from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

from pendubot_model import Integrator

from .estimator import InputHistory, make_estimator, predict
from .laws.base import same_value

# a reported input within this fraction of u_max of a command in [sample - APPLIED_WINDOW,
# sample + input_delay] agrees with the commands
APPLIED_TOLERANCE = 0.02
APPLIED_WINDOW = 0.005


def _finite(v) -> bool:
    return all(math.isfinite(a) for a in v)


class Observer:
    """``sample`` each step's joint sample, ``estimate`` the state when the input acts,
    ``push`` the input sent. ``estimator_params``: the names of the estimator group."""

    def __init__(self, plant, cfg, model, estimator_params: Sequence[str]):
        self.plant = plant               # the parameter file's (u_max of the tolerance)
        self.hist = InputHistory()       # inputs as applied (corrected by u_applied)
        self.cmd_hist = InputHistory()   # inputs as commanded
        self._est_params = tuple(estimator_params)
        self.rejected = 0  # samples dropped for a non-finite position or velocity (ever)
        self.cfg = None
        self.est = None
        self.configure(cfg, model)
        self.set_model(model)
        self.reset()

    def configure(self, cfg, model) -> None:
        """Take ``cfg``; a new estimator (on ``model``) when its group changed, which goes on
        from the old one's estimate where it can (``carry``: a retuned noise model), else
        starts from the next sample (another kind of estimator)."""
        old, self.cfg = self.cfg, cfg
        if old is not None and all(same_value(old[n], cfg[n]) for n in self._est_params):
            return
        prev = self.est
        self.est = make_estimator(cfg.estimator, model, cfg.kalman_accel_noise,
                                  cfg.kalman_use_model, cfg.velocity_noise,
                                  cfg.kalman_model_error, cfg.kalman_bias_noise)
        if old is not None and not self.est.carry(prev):
            self.est.reset()
            self.t_sample = None

    def set_model_error(self, model_error: float) -> None:
        """The estimator's relative model error from this step on (an estimator without a
        model, fd3, has none)."""
        if hasattr(self.est, "model_error"):
            self.est.model_error = model_error

    def set_model(self, model) -> None:
        """Predict and estimate with ``model`` from now on (the estimate is kept)."""
        self._integ = Integrator(model.replace(u_max=math.inf))
        self.est.set_model(model)
        self._pred = None

    def reset(self) -> None:
        self.est.reset()
        self.hist.reset()
        self.cmd_hist.reset()
        self.applied_corrections = 0
        self._invalid = False  # the newest sample was dropped (none filtered since)
        self._u_held = None  # input the plant reports while commands do not reach it
        self.t_sample = None  # stamp of the last sample filtered
        self._x_meas = None   # estimate at that sample's time
        self._pred = None     # (sample stamp, t, x): the last delay-compensated prediction

    def sample(self, t: float, q, dq, u_applied: Optional[float]) -> Tuple[float, bool]:
        """(ts, new): the sample's time t - measurement_delay, and whether it is new (an
        older or repeated stamp is not filtered again). A sample with a non-finite position
        (or given velocity) is dropped: (the last filtered sample's ts, False), ``rejected``
        counts it, and the estimate is predicted from the last good sample while that is
        within ``max_prediction`` (``estimate``). The first good sample more than
        ``max_prediction`` after the last restarts the estimator from it, as a new one."""
        cfg = self.cfg
        ts = t - cfg.measurement_delay
        if self.t_sample is not None and t <= self.t_sample:
            return ts, False
        if not _finite(q) or (dq is not None and not _finite(dq)):
            self.rejected += 1
            self._invalid = True
            return (ts if self.t_sample is None else self.t_sample - cfg.measurement_delay), False
        if self._invalid:
            self._invalid = False
            if self.t_sample is not None and t - self.t_sample > cfg.max_prediction:
                self.est.reset()
                self.t_sample = None
        if u_applied is not None and self.t_sample is not None and math.isfinite(u_applied):
            tol = APPLIED_TOLERANCE * self.plant.u_max
            t_prev = self.t_sample - cfg.measurement_delay
            # against what was COMMANDED (not the corrected history): a command still in
            # transport stays a match, and a hold that goes on is seen on every sample
            if self.cmd_hist.agrees(ts - APPLIED_WINDOW, ts + cfg.input_delay, u_applied, tol):
                self._u_held = None
            else:
                self.hist.override(t_prev, ts, u_applied)
                self._u_held = u_applied  # predict with it until a sample agrees again
                self.applied_corrections += 1
        self.t_sample = t
        qe, dqe = self.est.update(ts, q, self.hist, dq)
        self._x_meas = (qe[0], qe[1], dqe[0], dqe[1])
        return ts, True

    def linearise(self, design) -> None:
        """The observers' design at the setpoint in use (balance), or None: estimator
        luenberger / reduced run on it (``LuenbergerVelocity``)."""
        fn = getattr(self.est, "linearise", None)
        if fn is not None:
            fn(design)

    def estimate_disturbance(self, on: bool) -> None:
        """Run the estimator's bias state (the disturbance estimate) or not: the controller
        runs it in balance only (in a swing-up the relative model error covers the model's
        errors, and a bias lagging a swing's reversals biases the velocity)."""
        fn = getattr(self.est, "estimate_bias", None)
        if fn is not None:
            fn(on)

    def shoulder_disturbance(self, q) -> float:
        """The shoulder torque the model misses (native unit), from the estimator's
        acceleration bias (kalman_bias_noise > 0; else 0)."""
        tb = getattr(self.est, "torque_bias", None)
        return tb(q)[0] if tb is not None else 0.0

    def applied(self, ts: float, u_applied: Optional[float]) -> float:
        """The input in force at ts: the reported one, else the history's."""
        if u_applied is not None and math.isfinite(u_applied):
            return u_applied
        return self.hist.value(ts)

    def estimate(self, ts: float, t_act: float):
        """The state at t_act (delay compensation on), else at the sample time ts; None
        with no good sample yet, or when the newest samples were dropped (``sample``) and
        the last good one is more than ``max_prediction`` before t_act."""
        x = self._x_meas
        cfg = self.cfg
        if x is None or (self._invalid and t_act - ts > cfg.max_prediction):
            return None
        if not cfg.delay_compensation:
            return x
        t1 = min(t_act, ts + cfg.max_prediction)
        inputs = self.hist if self._u_held is None else self._u_held
        # re-stepping the same sample (samples slower than the rate): go on from the last
        # prediction; the inputs before its time have not changed since (a new command
        # acts from its own t_act, later; corrections come only with a new sample)
        pc = self._pred
        t0, x0 = ((pc[1], pc[2]) if pc is not None and pc[0] == self.t_sample
                  and ts <= pc[1] <= t1 else (ts, x))
        xp = predict(self._integ, x0, t0, t1, inputs, cfg.prediction_step)
        if xp is None:
            self._pred = None
            return x
        self._pred = (self.t_sample, t1, xp)
        return xp

    def push(self, t_act: float, u: float) -> None:
        """The input sent, acting from t_act."""
        self.hist.push(t_act, u)
        self.cmd_hist.push(t_act, u)
