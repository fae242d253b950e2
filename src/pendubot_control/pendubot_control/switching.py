"""Catch (swing-up -> balance) and fall-back (balance -> swing-up) tests (pure; no ROS).

Errors e = x - x_sp with wrapped angles, project order [q1, q2, dq1, dq2].

* window 'thesis' (Block ch. 7): catch when |e_q1| < 0.10 and |e_q2| < 0.20 rad (his x1, x3)
  and the balance law asks |u| < 9 V of the 10 V DAC, here |u| < catch_u_fraction * u_max.
* window 'kourtikakis' (seed 001): |theta1 - theta1d| <= 0.35, |theta2 - theta2d| <= 0.45,
  with the same |u| condition.
* window 'custom': catch_q1, catch_q2.
* fall-back when |e_q1| > fall_q1 or |e_q2| > fall_q2 (seed 001 turns the motor off at
  |theta1 - theta1d| > 1 rad).
"""
from __future__ import annotations

import math

WINDOWS = {"thesis": (0.10, 0.20), "kourtikakis": (0.35, 0.45)}


class SwitchLogic:
    def __init__(self, window: str = "thesis", catch_q1: float = 0.10, catch_q2: float = 0.20,
                 u_fraction: float = 0.9, u_max: float = 10.0, fall_q1: float = 1.0,
                 fall_q2: float = 1.0):
        if window == "custom":
            self.tol = (catch_q1, catch_q2)
        elif window in WINDOWS:
            self.tol = WINDOWS[window]
        else:
            raise ValueError(f"catch_window: thesis, kourtikakis or custom; got {window!r}")
        self.u_lim = u_fraction * u_max
        self.fall = (fall_q1, fall_q2)

    def can_catch(self, e, u_balance: float) -> bool:
        return abs(e[0]) < self.tol[0] and abs(e[1]) < self.tol[1] and abs(u_balance) < self.u_lim

    def has_fallen(self, e) -> bool:
        return abs(e[0]) > self.fall[0] or abs(e[1]) > self.fall[1]


def dither(t: float, amplitude: float, frequency: float) -> float:
    """Thesis ch. 7: 0.25 sin(40 t) V at the top (amplitude in the plant unit)."""
    return amplitude * math.sin(frequency * t) if amplitude else 0.0
