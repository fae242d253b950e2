"""Joint velocity from encoder positions only (pure; no ROS).

``FiniteDifference3`` - Block's thesis eqs. (7.1)-(7.2): backward difference, then the mean
of the last three differences (= (q_k - q_{k-3}) / (t_k - t_{k-3}) for a uniform clock).
Lag of about 1.5 sample periods and noise of one encoder count per 3 Ts.

``KalmanVelocity`` - the better estimator, and the default. A linear Kalman filter per joint
on the state [q, dq] with a KNOWN acceleration input: with ``use_model`` the prediction uses
the plant model's acceleration ddq = f(x_hat, u_applied) (the input applied over the last
period is known exactly: it is what the controller sent), so the filter only has to absorb
the model error, specified as white acceleration noise of variance

    sigma_j^2 = accel_noise^2 + (model_error * a_j)^2       (rad/s^2)^2, per joint j,

with a_j the model's own mean acceleration over the sample interval: a relative model error
(a theta 25 % off is 25 % of the accelerations it predicts) above a floor (what the model
leaves out at rest: friction, the input's ripple). In a swing-up (hundreds of rad/s^2) the
filter follows the motion; balancing, where the model predicts little, it trusts the model
and the quantisation noise stays out of the velocity (and of the input: u = -K x_hat).
The measurement noise is the encoder quantisation, uniform over one count, variance
delta^2/12 with delta = 2 pi / counts_per_rev. Why this one: the swing-up makes accelerations of hundreds of
rad/s^2, which a model-free alpha-beta filter or a filtered differentiator can only follow
with a wide bandwidth (= quantisation noise) or with lag; feeding the model acceleration
removes that trade-off, while the per-joint structure keeps it two 2x2 covariance updates
per sample (a few microseconds in CPython) and robust: with use_model off it degrades to the
classic constant-velocity (white-acceleration) Kalman filter, i.e. a time-varying alpha-beta
filter. The gain is recomputed from the actual sample interval, so a jittery timer is fine.

``LuenbergerVelocity`` - seed 002's observers from the positions (full order, or reduced:
the velocities only) in balance, the Kalman filter outside it (``output_feedback``).

``MeasuredVelocity`` - pass through velocities when the plant publishes them (sim with
publish_velocity), falling back to the Kalman filter when a sample has none.

Positions are differenced with wrap-around ((-pi, pi]) so a publisher that wraps angles does
not produce velocity spikes; the estimators return continuous (unwrapped) positions.
"""
from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from typing import Optional, Sequence, Tuple

from pendubot_model import Integrator, wrap  # bound once at import (RK4 on f_scalar)


class InputHistory:
    """The inputs the controller applied, as a piecewise-constant function of time:
    ``push(t_effective, u)`` (u acts from t_effective, the command time plus the expected
    input transport delay); ``value(t)``; ``segments(t0, t1)`` -> [(ta, tb, u), ...]
    covering [t0, t1]. Keeps ``horizon`` s of history."""

    def __init__(self, horizon: float = 0.5):
        self.horizon = horizon
        self.reset()

    def reset(self) -> None:
        self._t: list = []
        self._u: list = []

    def push(self, t: float, u: float) -> None:
        while self._t and self._t[-1] >= t:  # a later command supersedes one not yet active
            self._t.pop()
            self._u.pop()
        self._t.append(t)
        self._u.append(u)
        if len(self._t) > 64 and self._t[0] < t - self.horizon:
            i = bisect_right(self._t, t - self.horizon) - 1
            if i > 0:
                del self._t[:i]
                del self._u[:i]

    def value(self, t: float) -> float:
        i = bisect_right(self._t, t) - 1
        return self._u[i] if i >= 0 else 0.0

    def agrees(self, t0: float, t1: float, u: float, tol: float) -> bool:
        """Whether ``u`` is within ``tol`` of a value the history holds somewhere in [t0, t1]
        (the applied input a sample reports, against the commands that may have been acting
        given the transport jitter)."""
        return any(abs(v - u) <= tol for _, _, v in self.segments(t0, t1))

    def override(self, t0: float, t1: float, u: float) -> None:
        """The input was in fact ``u`` over (t0, t1] (a sample reported what the plant applied:
        the supervisor held zero, a limit clipped it); what the history says after t1 stays."""
        after = self.value(t1)
        i = bisect_left(self._t, t0)
        j = bisect_right(self._t, t1)
        self._t[i:j] = [t0, t1]
        self._u[i:j] = [u, after]

    def segments(self, t0: float, t1: float):
        out = []
        ts, us = self._t, self._u
        i = bisect_right(ts, t0) - 1
        ta = t0
        u = us[i] if i >= 0 else 0.0
        i += 1
        while i < len(ts) and ts[i] < t1:
            if ts[i] > ta:
                out.append((ta, ts[i], u))
                ta = ts[i]
            u = us[i]
            i += 1
        if t1 > ta:
            out.append((ta, t1, u))
        return out


def predict(integ: "Integrator", x, t0: float, t1: float, inputs, h_max: float = 0.001):
    """The model state at t1 from x at t0 under ``inputs`` (InputHistory or a constant),
    RK4 with steps <= h_max following the input segments. x = [q1, q2, dq1, dq2]."""
    if t1 <= t0:
        return tuple(x)
    segs = inputs.segments(t0, t1) if isinstance(inputs, InputHistory) else [(t0, t1, inputs)]
    x = tuple(x)
    step = integ.step
    try:
        for ta, tb, u in segs:
            d = tb - ta
            n = max(1, int(math.ceil(d / h_max - 1e-9)))
            h = d / n
            for _ in range(n):
                x = step(x, u, h)
                if not (abs(x[2]) < 1e4 and abs(x[3]) < 1e4):
                    return None  # diverged (estimate beyond physical sense)
    except (OverflowError, ValueError):  # inf reached inside an RK4 stage
        return None
    return x


class FiniteDifference3:
    """Thesis (7.1)-(7.2): v_k = mean of the last three backward differences."""

    name = "fd3"

    def __init__(self, plant=None):
        self.reset()

    def set_model(self, plant) -> None:
        """Model-free: nothing to change."""

    def reset(self) -> None:
        self._q: Optional[list] = None
        self._t: Optional[float] = None
        self._hist: list = []  # last 3 backward differences per sample, [(v1, v2), ...]

    def carry(self, old) -> bool:
        """Take over ``old``'s estimate: another FiniteDifference3's history, or a Kalman
        filter's positions and velocities as the one difference so far. False if it has
        none."""
        if isinstance(old, FiniteDifference3):
            if old._q is None:
                return False
            self._q, self._t, self._hist = list(old._q), old._t, list(old._hist)
            return True
        kf = getattr(old, "_kf", old)
        if not isinstance(kf, KalmanVelocity) or kf._x is None:
            return False
        x = kf._x
        self._q, self._t, self._hist = [x[0], x[1]], kf._t, [(x[2], x[3])]
        return True

    def update(self, t: float, q: Sequence[float], u_prev: float = 0.0,
               dq: Optional[Sequence[float]] = None) -> Tuple[Tuple[float, float], Tuple[float, float]]:
        if self._q is None:
            self._q = [float(q[0]), float(q[1])]
            self._t = t
            return (self._q[0], self._q[1]), (0.0, 0.0)
        dt = t - self._t
        q1 = self._q[0] + wrap(q[0] - self._q[0])
        q2 = self._q[1] + wrap(q[1] - self._q[1])
        if dt > 0:
            self._hist.append(((q1 - self._q[0]) / dt, (q2 - self._q[1]) / dt))
            if len(self._hist) > 3:
                del self._hist[0]
            self._t = t
        self._q = [q1, q2]
        if not self._hist:
            return (q1, q2), (0.0, 0.0)
        n = len(self._hist)
        return (q1, q2), (sum(h[0] for h in self._hist) / n, sum(h[1] for h in self._hist) / n)


class KalmanVelocity:
    """Per-joint [q, dq] Kalman filter with the model acceleration as known input
    (see module docstring)."""

    name = "kalman"

    h_max = 0.001  # s, RK4 step of the model prediction between samples

    def __init__(self, plant, accel_noise: float = 50.0, use_model: bool = True,
                 model_error: float = 0.0, bias_noise: float = 0.0):
        self.plant = plant
        self._integ = Integrator(plant.replace(u_max=math.inf))
        self.accel_noise = float(accel_noise)
        self.use_model = bool(use_model)
        self.model_error = float(model_error)
        self.bias_noise = float(bias_noise)
        cpr = plant.counts_per_rev
        self._r = [(2.0 * math.pi / c) ** 2 / 12.0 for c in cpr]
        self.reset()

    def set_model(self, plant) -> None:
        """Predict with another model from now on (the estimate is kept)."""
        self.plant = plant
        self._integ = Integrator(plant.replace(u_max=math.inf))

    def reset(self) -> None:
        self._x: Optional[list] = None  # [q1, q2, dq1, dq2]
        self._P = None
        self._t: Optional[float] = None
        self.bias = [0.0, 0.0]          # the acceleration the model misses, rad/s^2
        self._Pb = None                 # per joint 3x3 covariance of [q, dq, bias]
        self.bias_on = True

    def carry(self, old) -> bool:
        """Take over ``old``'s estimate and covariance (a KalmanVelocity, or the one inside a
        MeasuredVelocity), so that a retune of the noise model goes on from the estimate
        instead of from an unknown velocity; the bias state only if both run one of the
        same noise. False if there is nothing to take over."""
        old = getattr(old, "_kf", old)
        if isinstance(old, FiniteDifference3) and old._q is not None:
            # its velocity as the mean, known to +-1 rad/s (the start's prior)
            h, n = old._hist, max(1, len(old._hist))
            v1, v2 = sum(d[0] for d in h) / n, sum(d[1] for d in h) / n
            self._x, self._t = [old._q[0], old._q[1], v1, v2], old._t
            self._P = [[r, 0.0, 0.0, 1.0] for r in self._r]
            return True
        if not isinstance(old, KalmanVelocity) or old._x is None:
            return False
        self._x, self._t = list(old._x), old._t
        self._P = [list(p) for p in old._P]
        if self.bias_noise == old.bias_noise and old._Pb is not None:
            self.bias, self._Pb = list(old.bias), [[list(r) for r in P] for P in old._Pb]
        self.bias_on = old.bias_on
        return True

    def estimate_bias(self, on: bool) -> None:
        """Run the bias state (bias_noise > 0) or not: off, the bias is 0 and the filter is
        the [q, dq] one; on again, the bias starts from 0, unknown."""
        on = bool(on)
        if on != self.bias_on:
            self.bias_on = on
            self.bias = [0.0, 0.0]
            self._Pb = None

    def torque_bias(self, q: Sequence[float]):
        """The joint torques the model misses, D(q) bias (native unit): D q'' = tau - h
        with q'' = model + bias."""
        th1, th2, th3 = self.plant.theta[:3]
        c2 = math.cos(q[1])
        d11, d12 = th1 + th2 + 2.0 * th3 * c2, th2 + th3 * c2
        b1, b2 = self.bias
        return d11 * b1 + d12 * b2, d12 * b1 + th2 * b2

    def update(self, t: float, q: Sequence[float], u_prev=0.0,
               dq: Optional[Sequence[float]] = None, dq_var: float = 0.0):
        """Filter the position sample q taken at t. ``u_prev``: the input applied since the
        last sample, a number or an InputHistory (then the prediction follows every input
        change between the two samples). A repeated or older sample (dt <= 0) leaves the
        estimate unchanged: predict it to the present with ``predict``. ``dq`` with
        ``dq_var`` > 0: measured velocities of that variance ((rad/s)^2), fused with the
        positions (measurement z = [q_j, dq_j], R = diag(quantisation, dq_var))."""
        if self._x is None:
            self._x = [float(q[0]), float(q[1]), 0.0, 0.0]
            # prior: position within a count, velocity unknown (assume at rest +- 1 rad/s)
            self._P = [[r, 0.0, 0.0, 1.0] for r in self._r]  # [Ppp, Ppv, Pvp(unused), Pvv]
            self._t = t
            return (self._x[0], self._x[1]), (0.0, 0.0)
        dt = t - self._t
        x = self._x
        if dt > 0:
            t_prev = self._t
            self._t = t
            xm = None
            if self.use_model:
                xm = predict(self._integ, x, t_prev, t, u_prev, self.h_max)
            if xm is None:  # no model, or the model prediction diverged: constant velocity
                xm = (x[0] + x[2] * dt, x[1] + x[3] * dt, x[2], x[3])
            s0, eps = self.accel_noise ** 2, self.model_error / dt
            if self.bias_noise > 0.0 and self.bias_on:
                self._update_bias(dt, x, xm, q, dq, dq_var, s0, eps)
                return (x[0], x[1]), (x[2], x[3])
            for j in range(2):
                p, v = xm[j], xm[2 + j]
                # the model's error grows with the acceleration it predicts (mean over dt)
                s2 = s0 + (eps * (v - x[2 + j])) ** 2
                Ppp, Ppv, _, Pvv = self._P[j]
                # P = F P F' + Qd, F = [[1, dt], [0, 1]], Qd = s2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]
                Ppp = Ppp + 2 * dt * Ppv + dt * dt * Pvv + s2 * dt ** 4 / 4
                Ppv = Ppv + dt * Pvv + s2 * dt ** 3 / 2
                Pvv = Pvv + s2 * dt * dt
                y = wrap(q[j] - p)  # position innovation, wrapped
                if dq is not None and dq_var > 0.0:
                    # z = [q_j, dq_j]: S = P + R, K = P S^-1, P <- (I - K) P
                    r = self._r[j]
                    a, b, d = Ppp + r, Ppv, Pvv + dq_var
                    det = a * d - b * b
                    i11, i12, i22 = d / det, -b / det, a / det
                    k11, k12 = Ppp * i11 + Ppv * i12, Ppp * i12 + Ppv * i22
                    k21, k22 = Ppv * i11 + Pvv * i12, Ppv * i12 + Pvv * i22
                    yv = float(dq[j]) - v
                    p += k11 * y + k12 * yv
                    v += k21 * y + k22 * yv
                    Ppp, Ppv, Pvv = ((1 - k11) * Ppp - k12 * Ppv,
                                     (1 - k11) * Ppv - k12 * Pvv,
                                     -k21 * Ppv + (1 - k22) * Pvv)
                else:
                    S = Ppp + self._r[j]
                    kp, kv = Ppp / S, Ppv / S
                    p += kp * y
                    v += kv * y
                    Pvv = Pvv - kv * Ppv
                    Ppv = (1 - kp) * Ppv
                    Ppp = (1 - kp) * Ppp
                self._P[j] = [Ppp, Ppv, Ppv, Pvv]
                x[j], x[2 + j] = p, v
        return (x[0], x[1]), (x[2], x[3])


    def _update_bias(self, dt, x, xm, q, dq, dq_var, s0, eps) -> None:
        """The filter with a third state per joint, the acceleration the model misses
        (a random walk of intensity bias_noise^2): [q, dq, b]' = F [q, dq, b] + model,
        F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]]; sequential scalar updates on q (and
        dq when measured)."""
        if self._Pb is None:
            big = (10.0 * self.accel_noise) ** 2
            self._Pb = [[[P[0], P[1], 0.0], [P[1], P[3], 0.0], [0.0, 0.0, big]] for P in self._P]
        sb2 = self.bias_noise ** 2 * dt
        h2 = 0.5 * dt * dt
        for j in range(2):
            b = self.bias[j]
            st = [xm[j] + b * h2, xm[2 + j] + b * dt, b]
            a2 = s0 + (eps * (xm[2 + j] - x[2 + j])) ** 2
            P = self._Pb[j]
            # P <- F P F' + Q
            FP = [[P[0][k] + dt * P[1][k] + h2 * P[2][k] for k in range(3)],
                  [P[1][k] + dt * P[2][k] for k in range(3)],
                  list(P[2])]
            P = [[FP[i][0] + dt * FP[i][1] + h2 * FP[i][2], FP[i][1] + dt * FP[i][2], FP[i][2]]
                 for i in range(3)]
            P[0][0] += a2 * dt ** 4 / 4
            P[0][1] += a2 * dt ** 3 / 2
            P[1][0] += a2 * dt ** 3 / 2
            P[1][1] += a2 * dt * dt
            P[2][2] += sb2
            meas = [(0, wrap(q[j] - st[0]), self._r[j])]
            if dq is not None and dq_var > 0.0:
                meas.append((1, None, dq_var))
            for i, y, r in meas:
                if y is None:
                    y = float(dq[j]) - st[1]
                S = P[i][i] + r
                K = [P[k][i] / S for k in range(3)]
                st = [st[k] + K[k] * y for k in range(3)]
                P = [[P[a][c] - K[a] * P[i][c] for c in range(3)] for a in range(3)]
            self._Pb[j] = P
            self._P[j] = [P[0][0], P[0][1], P[0][1], P[1][1]]
            x[j], x[2 + j], self.bias[j] = st


class MeasuredVelocity:
    """Use measured velocities when given; else a KalmanVelocity. ``velocity_noise`` (std
    of the measured velocities, rad/s): 0 = take them (and the positions) as measured; > 0 =
    fuse them into the Kalman filter with that variance (the filter's estimate is used)."""

    @property
    def model_error(self) -> float:
        return self._kf.model_error

    @model_error.setter
    def model_error(self, v: float) -> None:
        self._kf.model_error = float(v)

    name = "measured"

    def __init__(self, plant, accel_noise: float = 50.0, use_model: bool = True,
                 velocity_noise: float = 0.0, model_error: float = 0.0,
                 bias_noise: float = 0.0):
        self._kf = KalmanVelocity(plant, accel_noise, use_model, model_error, bias_noise)
        self.velocity_noise = float(velocity_noise)

    def set_model(self, plant) -> None:
        self._kf.set_model(plant)

    def torque_bias(self, q):
        return self._kf.torque_bias(q)

    def estimate_bias(self, on: bool) -> None:
        self._kf.estimate_bias(on)

    def reset(self) -> None:
        self._kf.reset()

    def carry(self, old) -> bool:
        return self._kf.carry(old)

    def update(self, t, q, u_prev=0.0, dq=None):
        have = dq is not None and len(dq) >= 2
        var = self.velocity_noise ** 2
        # without a variance the filter still runs: warm for samples without velocity
        qe, dqe = self._kf.update(t, q, u_prev, dq if have else None, var)
        if have and not var:
            return (float(q[0]), float(q[1])), (float(dq[0]), float(dq[1]))
        return qe, dqe


class LuenbergerVelocity(KalmanVelocity):
    """Seed 002 sec. 3.1.2's observers (``output_feedback``): ``kind`` luenberger (full
    order) or reduced (the velocities only, q as measured). In balance the controller gives
    the design at the setpoint in use (``linearise``), and each sample is the model's
    prediction from the estimate corrected with the observer's gain for that sample
    interval; outside balance (``linearise(None)``: the swing-up, whose states are far from
    any one linearisation) it is the Kalman filter, whose estimate the observer takes over
    at the catch and hands back at a fall. The prediction always uses the model
    (kalman_use_model concerns the Kalman filter only)."""

    def __init__(self, plant, kind: str, accel_noise: float = 50.0, use_model: bool = True,
                 model_error: float = 0.0, bias_noise: float = 0.0):
        super().__init__(plant, accel_noise, use_model, model_error, bias_noise)
        self.name = self.kind = kind
        self.design = None

    def linearise(self, design) -> None:
        """The ``output_feedback.ObserverDesign`` at the setpoint in use, or None."""
        self.design = design

    def update(self, t: float, q: Sequence[float], u_prev=0.0,
               dq: Optional[Sequence[float]] = None, dq_var: float = 0.0):
        d = self.design
        if d is None or self._x is None or not t > self._t:
            return super().update(t, q, u_prev, dq, dq_var)
        x, t_prev = self._x, self._t
        self._t = t
        xm = predict(self._integ, x, t_prev, t, u_prev, self.h_max)
        if xm is None:
            xm = (x[0] + x[2] * (t - t_prev), x[1] + x[3] * (t - t_prev), x[2], x[3])
        y1, y2 = wrap(q[0] - xm[0]), wrap(q[1] - xm[1])
        L = d.gain(self.kind, t - t_prev)
        if self.kind == "reduced":   # q as measured (continuous), dq corrected
            x[0], x[1] = xm[0] + y1, xm[1] + y2
            x[2] = xm[2] + L[0, 0] * y1 + L[0, 1] * y2
            x[3] = xm[3] + L[1, 0] * y1 + L[1, 1] * y2
        else:
            for i in range(4):
                x[i] = xm[i] + L[i, 0] * y1 + L[i, 1] * y2
        return (x[0], x[1]), (x[2], x[3])


def make_estimator(kind: str, plant, accel_noise: float = 50.0, use_model: bool = True,
                   velocity_noise: float = 0.0, model_error: float = 0.0,
                   bias_noise: float = 0.0):
    if kind == "fd3":
        return FiniteDifference3(plant)
    if kind == "kalman":
        return KalmanVelocity(plant, accel_noise, use_model, model_error, bias_noise)
    if kind == "measured":
        return MeasuredVelocity(plant, accel_noise, use_model, velocity_noise, model_error,
                                bias_noise)
    if kind in ("luenberger", "reduced"):
        return LuenbergerVelocity(plant, kind, accel_noise, use_model, model_error, bias_noise)
    raise ValueError(f"estimator: must be fd3, kalman, measured, luenberger or reduced; "
                     f"got {kind!r}")
