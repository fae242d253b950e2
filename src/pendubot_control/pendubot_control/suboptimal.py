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
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import scipy.linalg

from pendubot_model import linearize, total_scalar

from .balance import error


class SubOptimal:
    def __init__(self, plant, x_eq: Sequence[float], u_eq: float, Q, R: float, kE: float):
        self.plant = plant
        self.x_eq = [float(v) for v in x_eq]
        self.u_eq = float(u_eq)
        A, B = linearize(plant, np.asarray(self.x_eq), u_eq)
        Qm = np.diag(np.asarray(Q, dtype=float))
        Rm = np.array([[float(R)]])
        self.P = scipy.linalg.solve_continuous_are(A, B, Qm, Rm)
        self.r = float(R)
        self.kE = float(kE)
        self._th = plant.theta
        self.K_lqr = (np.linalg.solve(Rm, B.T @ self.P)).ravel()
        self.E_sp = self.energy(self.x_eq)

    def energy(self, x) -> float:
        return total_scalar(self.plant, x)

    def gains(self, x) -> list:
        th1, th2, th3 = self._th[:3]
        c2 = math.cos(x[1])
        d11 = th1 + th2 + 2 * th3 * c2
        d12 = th2 + th3 * c2
        d22 = th2
        det = d11 * d22 - d12 * d12
        P = self.P
        return [(d22 * P[j, 2] - d12 * P[j, 3]) / (self.r * det) for j in range(4)]

    def __call__(self, x, E=None) -> float:
        e = error(x, self.x_eq)
        if E is None:
            E = self.energy(x)
        k = self.gains(x)
        return (self.u_eq - self.kE * (E - self.E_sp) / self.r * x[2]
                - sum(kj * ej for kj, ej in zip(k, e)))
