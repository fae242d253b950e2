"""Catch (swing-up -> balance) and fall-back (balance -> swing-up) tests (pure; no ROS).

Errors e = x - x_sp with wrapped angles, project order [q1, q2, dq1, dq2].

* window 'thesis' (Block ch. 7): catch when |e_q1| < 0.10 and |e_q2| < 0.20 rad (his x1, x3)
  and the balance law asks |u| < 9 V of the 10 V DAC, here |u| < catch_u_fraction * u_max.
* window 'kourtikakis' (seed 001): |theta1 - theta1d| <= 0.35, |theta2 - theta2d| <= 0.45,
  with the same |u| condition.
* window 'custom': catch_q1, catch_q2.
* window 'lqr' (default): catch when the cost-to-go e' P e of the sampled balance loop is
  below a level set on which the linear law stays unsaturated and the angle errors stay
  below catch_angle (``catch_ellipsoid``), scaled by catch_level; plus the |u| condition.
  Plant-independent: the test follows the gains and the torque limit of each rig, instead of
  fixed angle windows that ignore the velocities.
* catch check (``catch_rollout`` s, ``SwitchLogic.holds``): a catch the test admits is taken
  only if the balance law, simulated on the nominal model from the estimate (sampled,
  saturated), holds: near the edge of a generous region some states pass the test but fall.
* fall-back when |e_q1| > fall_q1 or |e_q2| > fall_q2 (seed 001 turns the motor off at
  |theta1 - theta1d| > 1 rad).
"""
from __future__ import annotations

import math

from .balance import error, law

WINDOWS = {"thesis": (0.10, 0.20), "kourtikakis": (0.35, 0.45)}


def catch_ellipsoid(plant, x_eq, u_eq, K, Ts, angle=0.3, velocity=3.0, u_lim=None):
    """(P, level) of the cost-to-go catch test 'lqr': V(e) = e' P e with P the discrete
    Lyapunov matrix of the SAMPLED closed loop Ad - Bd K (ZOH at Ts, linearised at x_eq)
    for the weight diag(1/angle^2, 1/angle^2, 1/velocity^2, 1/velocity^2). The level
    c = min(c_u, c_q): inside {V <= c} the linear law never asks more than u_lim - |u_eq|
    (c_u = (u_lim - |u_eq|)^2 / (K P^-1 K')) and both angle errors stay below ``angle``
    (c_q = angle^2 / (P^-1)_ii), where the linearisation holds. The ellipsoid is invariant
    for the unsaturated linear closed loop, so a catch inside it needs no saturation."""
    import numpy as np
    import scipy.linalg
    from pendubot_model import linearize

    from .design import zoh

    A, B = linearize(plant, x_eq, u_eq)[:2]
    Ad, Bd = zoh(np.asarray(A, float), np.asarray(B, float).reshape(4, 1), Ts)
    Kr = np.asarray(K, float).reshape(1, 4)
    Acl = Ad - Bd @ Kr
    if max(abs(np.linalg.eigvals(Acl))) >= 1.0:
        raise ValueError("balance gain does not stabilise the sampled linearisation")
    W = np.diag([angle ** -2, angle ** -2, velocity ** -2, velocity ** -2])
    P = scipy.linalg.solve_discrete_lyapunov(Acl.T, W)
    Pi = np.linalg.inv(P)
    lim = (u_lim if u_lim is not None else plant.u_max) - abs(u_eq)
    c_u = lim * lim / float((Kr @ Pi @ Kr.T)[0, 0]) if lim > 0 else 0.0
    c_q = min(angle * angle / Pi[0, 0], angle * angle / Pi[1, 1])
    return P, min(c_u, c_q)


class SwitchLogic:
    def __init__(self, window: str = "thesis", catch_q1: float = 0.10, catch_q2: float = 0.20,
                 u_fraction: float = 0.9, u_max: float = 10.0, fall_q1: float = 1.0,
                 fall_q2: float = 1.0):
        self.P, self.level, self.level_scale = None, 0.0, 1.0
        if window == "lqr":
            self.tol = (math.inf, math.inf)
        elif window == "custom":
            self.tol = (catch_q1, catch_q2)
        elif window in WINDOWS:
            self.tol = WINDOWS[window]
        else:
            raise ValueError(f"catch_window: lqr, thesis, kourtikakis or custom; got {window!r}")
        self.u_lim = u_fraction * u_max
        self.fall = (fall_q1, fall_q2)

    def set_ellipsoid(self, P, level: float, scale: float = 1.0) -> None:
        """Use the cost-to-go test e' P e < level (window 'lqr'; see catch_ellipsoid);
        ``scale`` = catch_level, the factor already in ``level``."""
        self.P = [[float(v) for v in row] for row in P]
        self.level = float(level)
        self.level_scale = float(scale)

    def cost(self, e) -> float:
        P = self.P
        return sum(e[i] * P[i][j] * e[j] for i in range(4) for j in range(4))

    def can_catch(self, e, u_balance: float) -> bool:
        if not (abs(e[0]) < self.tol[0] and abs(e[1]) < self.tol[1]
                and abs(u_balance) < self.u_lim):
            return False
        return self.P is None or self.cost(e) < self.level

    def holds(self, integ, x, x_sp, u_eq, K, u_max: float, Ts: float, horizon: float,
              h_max: float = 0.002, control=None) -> bool:
        """The catch check (``catch_rollout``): simulate the sampled, saturated balance law
        u = sat(u_eq - K e) on the model ``integ`` from x for ``horizon`` s. True if the
        angle errors never pass the fall-back bounds and the end state is inside the
        unscaled level set (lqr; ``level / catch_level``) or within the angle window.
        ``control(e) -> u - u_eq``: a dynamic law instead (the compensator), stepped at Ts."""
        if control is None:
            Ts = max(Ts, h_max)  # at high rates a 2 ms hold is close enough, and 5x cheaper
        n_sub = max(1, int(math.ceil(Ts / h_max - 1e-9)))
        h = Ts / n_sub
        step = integ.step
        x = tuple(x)
        try:
            for _ in range(max(1, int(round(horizon / Ts)))):
                e = error(x, x_sp)
                if self.has_fallen(e):
                    return False
                u = law(u_eq, K, e) if control is None else u_eq + control(e)
                u = u_max if u > u_max else (-u_max if u < -u_max else u)
                for _ in range(n_sub):
                    x = step(x, u, h)
        except (OverflowError, ValueError):
            return False
        e = error(x, x_sp)
        if self.P is not None:
            return self.cost(e) < self.level / max(self.level_scale, 1.0)
        return abs(e[0]) < self.tol[0] and abs(e[1]) < self.tol[1]

    def has_fallen(self, e) -> bool:
        return abs(e[0]) > self.fall[0] or abs(e[1]) > self.fall[1]


def dither(t: float, amplitude: float, frequency: float) -> float:
    """Thesis ch. 7: 0.25 sin(40 t) V at the top (amplitude in the plant unit)."""
    return amplitude * math.sin(frequency * t) if amplitude else 0.0
