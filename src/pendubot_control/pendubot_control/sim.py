"""Closed-loop pure simulation of a PendubotController (no ROS): the model integrated by
RK4 at <= 1 ms, the controller sampled at its rate with zero-order hold, encoder
quantisation from plant.counts_per_rev. Used by the regression tests and docs/controller.md.
"""
from __future__ import annotations

import math
from typing import Callable, Optional, Sequence

import numpy as np

from pendubot_model import Integrator


def quantise(q: float, cpr: int) -> float:
    d = 2.0 * math.pi / cpr
    return math.floor(q / d + 0.5) * d


def run(plant, ctl, x0: Sequence[float] = (0.0, 0.0, 0.0, 0.0), T: float = 5.0,
        h_max: float = 1e-3, quantised: bool = True, measured_velocity: bool = False,
        plant_true=None, events: Optional[Callable] = None):
    """Simulate T s. ``events(t, ctl)`` is called before each control step (change
    setpoints, modes ...). ``plant_true`` (default plant) is the simulated plant, for
    model-mismatch runs. Returns dict of arrays t, x, u, mode (per control step)."""
    Ts = 1.0 / ctl.config.rate
    n_sub = max(1, math.ceil(Ts / h_max - 1e-9))
    h = Ts / n_sub
    integ = Integrator(plant_true or plant)
    cpr = plant.counts_per_rev
    x = tuple(float(v) for v in x0)
    N = int(round(T / Ts))
    ts = np.empty(N)
    X = np.empty((N, 4))
    XH = np.empty((N, 4))
    U = np.empty(N)
    modes = []
    for k in range(N):
        t = k * Ts
        if events is not None:
            events(t, ctl)
        q = (quantise(x[0], cpr[0]), quantise(x[1], cpr[1])) if quantised else x[:2]
        r = ctl.step(t, q, x[2:] if measured_velocity else None)
        ts[k], X[k], U[k], XH[k] = t, x, r.u, r.x_hat
        modes.append(r.mode)
        for _ in range(n_sub):
            x = integ.step(x, r.u, h)
    return {"t": ts, "x": X, "x_hat": XH, "u": U, "mode": modes}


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
