"""Seed 003's non-switching sub-optimal law (Ordaz-Oliver et al. 2011, eqs. 6-9, 13-14).

Derivation (project state order x = [q1, q2, dq1, dq2] = the paper's [x1a, x1u, x2a, x2u],
deviation xb = x - x_eq with wrapped angles). Eq. (6)-(7): u = -kE E~ R^-1 xb_2 - k(x) xb
with k(x) = R^-1 [D^-1 P12', D^-1 P22'] restricted to the actuated row, i.e.
k(x) = R^-1 B(x)' P with B(x) = [0; 0; D(x)^-1 [1, 0]'], the input vector of the nonlinear
model (12) frozen at x; P is the continuous Riccati solution of the linearisation at x_eq
(Proposition 2.1: at x = x_eq, k = R^-1 B' P is the LQR gain). The first row of D^-1 is
[d22, -d21] / det D, hence for one input with weight r11:

    k1j(x) = (d22 p_j3 - d21 p_j4) / (r11 det D(x))                                   (14)
    u = u_eq - (kE E~ / r11) dq1 - sum_j k1j(x) xb_j                                  (13)

Typos fixed against the printed paper:
* (13) writes kE E~ r22 / det(R): with the diagonal 2x2 R of (6) (only the actuated entry
  matters) r22 / det R = r22 / (r11 r22) = 1 / r11. For the single-input pendubot R = r11.
* (14) "r1" is r11; the printed Table I d11 = a1 + a2 + a3 cos x2 lacks the factor 2
  (d11 = a1 + a2 + 2 a3 cos x2, Block 3.6) and its det D sign is inconsistent: det D is
  d11 d22 - d12^2 = a1 a2 - a3^2 cos^2 x2 > 0 (derived, used here via pendubot_model's D).
* u_eq is added so the law also holds off the top (the paper's top has u_eq = 0).
E~ = E(x) - E(x_eq) (energy zero hanging down). With E~ < 0 the first term is positive
feedback on dq1 (pumps energy, dE/dt = u dq1); it vanishes at the equilibrium.
On quanser_mck with the paper's gains the LQR of Proposition 2.1 has a pole near -1900 rad/s
(too fast for a 500 Hz loop) and from hanging the law whirls the arm, saturated
(docs/controller.md, "Ordaz-Oliver's sub-optimal law on quanser_mck").

``variant="nearest"``: the nearest law that does swing quanser_mck up, (13)-(14) with these
changes (docs/controller.md, "The nearest law"):

* r11 raised to the least value whose Riccati closed loop has no pole faster than
  ``max_pole`` (``design.bounded_R``, as the balance: 2 pi rate / balance_sampling_ratio);
* E~ taken in units of E(x_eq) (the setpoint's energy above hanging), i.e. kE per E_top;
* the P of (14) is not the Riccati solution but a P-bar of the paper's section 4.3 kind
  (18): the entries (14) uses are solved from the LQR gain K = R^-1 B' P at x_eq (so
  Proposition 2.1 holds) with the free ones p13 = p23 = p33 = 0, and the linear term
  k(x) xb is limited to +-``linear_limit`` N*m (default (a4 + a5) g);
* and to +-P / |dq1| (``power_limit`` w = 19 (rad/s)^2: P = w kE / r11, the energy
  term's power at E~ = -E(x_eq) and |dq1| = sqrt(w)), so that the power the linear term
  puts in, |k(x) xb dq1| <= P, is one the energy term removes at an energy error
  |E~| / E(x_eq) = w / dq1^2: without it, with the experiment gains (kE / r11 a quarter of
  the simulation set's) the saturated linear term, whose dq1 feedback is positive (k13 < 0),
  pumps the arm to 1.5 E_top and it whirls for good.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import scipy.linalg

from pendubot_model import linearize, total_scalar

from .balance import error


VARIANTS = ("paper", "nearest")


def p_bar(K, B, r: float) -> np.ndarray:
    """A symmetric P-bar with R^-1 B' P-bar = K at x_eq (eq. 16, 19) whose entries p13, p23,
    p33 are zero (the paper's (18) fixes p13, p24, p34 instead): p_j4 = r k_j / B2 (j = 1-3),
    p44 = (r k4 - B1 p34) / B2; p11 = p22 = 100, p12 = 0 as the paper's. (14) then reads
    k1j(x) = -d21(x) p_j4 / (r det D(x)) for j <= 3: the LQR gain scaled by the input's
    reach to link 2, g2(x) / g2(x_eq) (Table III), positive for any q2 where a2 > a3, where
    the Riccati P's k(x) changes sign a few tenths of a radian off q2 = 0."""
    b1, b2 = float(B[2]), float(B[3])
    P = np.zeros((4, 4))
    P[0, 0] = P[1, 1] = 100.0
    for j in range(3):
        P[j, 3] = P[3, j] = r * K[j] / b2
    P[3, 3] = (r * K[3] - b1 * P[2, 3]) / b2
    return P


class SubOptimal:
    """Eq. (13)-(14) about (x_eq, u_eq) with Q (4 diagonal entries, project order), input
    weight R = r11 and energy gain kE. ``variant`` "paper": P the Riccati solution, as
    derived; "nearest": r11 raised until no closed-loop pole is faster than ``max_pole``
    rad/s (None: R as given), E~ per E(x_eq), P = ``p_bar``, the linear term limited to
    +-``linear_limit`` (None or nan: (theta4 + theta5) g) and to +-``power_limit`` kE /
    (r11 |dq1|) (``power_limit`` in (rad/s)^2; None, nan or inf: no such limit)."""

    def __init__(self, plant, x_eq: Sequence[float], u_eq: float, Q, R: float, kE: float,
                 variant: str = "paper", max_pole: float | None = None,
                 linear_limit: float | None = None, power_limit: float | None = None):
        if variant not in VARIANTS:
            raise ValueError(f"variant: one of {VARIANTS}, got {variant!r}")
        self.plant = plant
        self.variant = variant
        self.x_eq = [float(v) for v in x_eq]
        self.u_eq = float(u_eq)
        A, B = linearize(plant, np.asarray(self.x_eq), u_eq)
        if variant == "nearest" and max_pole is not None:
            from .design import design

            R = float(design(plant, self.x_eq, u_eq, "lqr", Q=Q, R=R,
                             max_pole=max_pole).R[0, 0])
        Qm = np.diag(np.asarray(Q, dtype=float))
        Rm = np.array([[float(R)]])
        self.P = scipy.linalg.solve_continuous_are(A, B, Qm, Rm)
        self.r = float(R)
        self.kE = float(kE)
        self._th = plant.theta
        self.K_lqr = (np.linalg.solve(Rm, B.T @ self.P)).ravel()
        self.E_sp = self.energy(self.x_eq)
        self.E_unit, self.limit, self.power = 1.0, math.inf, math.inf
        if variant == "nearest":
            self.P = p_bar(self.K_lqr, np.asarray(B, dtype=float).ravel(), self.r)
            if self.E_sp > 0.0:
                self.E_unit = self.E_sp
            th4, th5 = self._th[3:5]
            self.limit = (float(linear_limit) if linear_limit is not None
                          and math.isfinite(linear_limit) else (th4 + th5) * plant.gravity)
            if power_limit is not None and math.isfinite(power_limit):
                self.power = float(power_limit) * self.kE / self.r

    def energy(self, x) -> float:
        return total_scalar(self.plant, x)

    def gains(self, x) -> list:
        """(k11(x) .. k14(x)) of (14) with this law's P."""
        th1, th2, th3 = self._th[:3]
        c2 = math.cos(x[1])
        d11 = th1 + th2 + 2 * th3 * c2
        d12 = th2 + th3 * c2
        d22 = th2
        det = d11 * d22 - d12 * d12
        P = self.P
        return [(d22 * P[j, 2] - d12 * P[j, 3]) / (self.r * det) for j in range(4)]

    def __call__(self, x, E=None) -> float:
        """u of (13) at state x (E: its energy, computed when None), not saturated."""
        e = error(x, self.x_eq)
        if E is None:
            E = self.energy(x)
        k = self.gains(x)
        lin = sum(kj * ej for kj, ej in zip(k, e))
        lim = self.limit
        if self.power < math.inf and self.power < lim * abs(x[2]):
            lim = self.power / abs(x[2])
        lin = min(lim, max(-lim, lin))
        return self.u_eq - self.kE * (E - self.E_sp) / (self.r * self.E_unit) * x[2] - lin
