"""Closed-loop pure simulation of a PendubotController (no ROS), modelling the ROS graph
(sim -> joint_states -> controller timer -> supervisor -> sim):

* the plant is integrated by RK4 at step h <= h_max (the sim node's step; a divisor of the
  sample period), with the applied input held over each step;
* a measurement is taken every ``sample_period`` (default ``plant.sample_period``: what the
  sim node publishes, 200 Hz for block1996/quanser, 1250 Hz for kourtikakis), encoder
  quantised, stamped with its sample time, and reaches the controller ``meas_delay`` s later;
* the controller runs at its own rate (ticks k / rate + ``phase``) on the LATEST sample that
  has arrived (the same sample again when none is new), with ``t_now`` = the tick time;
* its input reaches the plant ``input_delay`` s later and acts from the plant's next step
  (zero-order hold until the next command).

``synchronous(...)`` is the idealised loop (sampled at the controller rate, no delays).
Used by the regression tests and docs/controller.md.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from typing import Callable, Optional, Sequence

import numpy as np

from pendubot_model import Integrator

# transport delays of the ROS graph used by default (docs/benchmarks.md: 1-3 ms)
MEAS_DELAY = 0.0015
INPUT_DELAY = 0.0015


def quantise(q: float, cpr: int) -> float:
    d = 2.0 * math.pi / cpr
    return math.floor(q / d + 0.5) * d


def run(plant, ctl, x0: Sequence[float] = (0.0, 0.0, 0.0, 0.0), T: float = 5.0,
        h_max: float = 1e-3, quantised: bool = True, measured_velocity: bool = False,
        plant_true=None, events: Optional[Callable] = None,
        sample_period: Optional[float] = None, meas_delay: float = MEAS_DELAY,
        input_delay: float = INPUT_DELAY, phase: float = 0.0, extra_delay: float = 0.0):
    """Simulate T s (see the module docstring). ``events(t, ctl)`` is called before each
    control step (change setpoints, modes ...). ``plant_true`` (default plant) is the
    simulated plant, for model-mismatch runs. ``extra_delay``: a measurement delay NOT shown
    by the stamps (the sample stamped t was taken at t - extra_delay). Returns dict of
    arrays t, x (true state at each control tick), x_hat, u, mode (per control step)."""
    Ts = 1.0 / ctl.config.rate
    Tsm = float(sample_period if sample_period is not None else plant.sample_period)
    n_pub = max(1, math.ceil(Tsm / h_max - 1e-9))
    h = Tsm / n_pub
    integ = Integrator(plant_true or plant)
    cpr = plant.counts_per_rev
    x = tuple(float(v) for v in x0)
    N = int(round(T / Ts))
    ts = np.empty(N)
    X = np.empty((N, 4))
    XH = np.empty((N, 4))
    U = np.empty(N)
    modes = []
    # samples: arrival times and (stamp, q, dq); commands: arrival times and u
    s_arr, s_val = [], []
    c_arr, c_val = [], []
    u_applied = 0.0
    n = 0            # plant steps done; plant time n * h
    ci = 0           # next command to apply
    for k in range(N):
        tk = k * Ts + phase
        # advance the plant to the tick time, producing samples and applying commands
        while n * h <= tk + 1e-12:
            tn = n * h
            while ci < len(c_arr) and c_arr[ci] <= tn + 1e-12:
                u_applied = c_val[ci]
                ci += 1
            if n % n_pub == 0:
                q = ((quantise(x[0], cpr[0]), quantise(x[1], cpr[1])) if quantised
                     else (x[0], x[1]))
                s_arr.append(tn + meas_delay + extra_delay)
                s_val.append((tn + extra_delay, q, (x[2], x[3])))
            x = integ.step(x, u_applied, h)
            n += 1
        if events is not None:
            events(tk, ctl)
        i = bisect_right(s_arr, tk + 1e-12) - 1
        if i < 0:
            r = None
        else:
            stamp, q, dq = s_val[i]
            r = ctl.step(stamp, q, dq if measured_velocity else None, t_now=tk)
        # the state at the tick: interpolate nothing, report the plant state after the
        # last step (at most h old)
        ts[k], X[k] = tk, x
        if r is None:
            U[k], XH[k] = 0.0, x
            modes.append(ctl.mode)
            continue
        U[k], XH[k] = r.u, r.x_hat
        modes.append(r.mode)
        arr = tk + input_delay
        # the plant picks a command up at its first step after arrival
        arr = max(arr, tk + 1e-9)
        c_arr.append(arr)
        c_val.append(r.u)
    return {"t": ts, "x": X, "x_hat": XH, "u": U, "mode": modes}


def synchronous(plant, ctl, **kw):
    """The idealised loop: sample at the controller rate, no transport delays."""
    kw.setdefault("sample_period", 1.0 / ctl.config.rate)
    kw.setdefault("meas_delay", 0.0)
    kw.setdefault("input_delay", 0.0)
    return run(plant, ctl, **kw)


def settled_time(res, x_sp, tol_q=0.05, tol_dq=0.5, hold=0.5):
    """First time after which |wrapped angle errors| < tol_q and |dq| < tol_dq for `hold`
    s until the end; None if never."""
    t, X = res["t"], res["x"]
    e1 = np.abs(np.remainder(X[:, 0] - x_sp[0] + np.pi, 2 * np.pi) - np.pi)
    e2 = np.abs(np.remainder(X[:, 1] - x_sp[1] + np.pi, 2 * np.pi) - np.pi)
    ok = (e1 < tol_q) & (e2 < tol_q) & (np.abs(X[:, 2]) < tol_dq) & (np.abs(X[:, 3]) < tol_dq)
    bad = np.nonzero(~ok)[0]
    if len(bad) == 0:
        return float(t[0])
    i = bad[-1] + 1
    if i >= len(t) or t[-1] - t[i] < hold:
        return None
    return float(t[i])
