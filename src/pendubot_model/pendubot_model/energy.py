"""Mechanical energy, project convention (in native-input-unit * rad, i.e. J / input_gain).

Kinetic energy K = 1/2 dq^T D(q) dq (Block eq. 4.1/4.2). Potential energy, Block eq. (4.4)
V = th4 g sin q1_h + th5 g sin(q1_h + q2) re-expressed with q1_h = q1 - pi/2 and shifted so
that V = 0 hanging down (0, 0):

    V = g0 [th4 (1 - cos q1) + th5 (1 - cos(q1 + q2))]

so dV/dq = g(q) of dynamics.g, V(top) = 2 g0 (th4 + th5), V(mid) = 2 g0 th5 (link 1 down, link 2 up).
"""
from __future__ import annotations

import math

import numpy as np

from .dynamics import D
from .params import Plant


def kinetic(p: Plant, x) -> float:
    """K = 1/2 dq^T D(q) dq."""
    dq = np.asarray(x[2:4], dtype=float)
    return 0.5 * float(dq @ D(p, x[:2]) @ dq)


def potential(p: Plant, x) -> float:
    """V, zero hanging down; see module docstring."""
    q1, q2 = float(x[0]), float(x[1])
    return p.gravity * (p.theta[3] * (1.0 - math.cos(q1)) + p.theta[4] * (1.0 - math.cos(q1 + q2)))


def total(p: Plant, x) -> float:
    """E = K + V."""
    return kinetic(p, x) + potential(p, x)


def total_scalar(p: Plant, x) -> float:
    """E = K + V as ``total``, on plain floats (no numpy; the controller's every step):
    d11 = th1 + th2 + 2 th3 cos q2, d12 = th2 + th3 cos q2, d22 = th2 (Block 3.6)."""
    th1, th2, th3, th4, th5 = p.theta
    q1, q2, w1, w2 = x
    c2 = math.cos(q2)
    d11 = th1 + th2 + 2 * th3 * c2
    d12 = th2 + th3 * c2
    return (0.5 * (d11 * w1 * w1 + 2 * d12 * w1 * w2 + th2 * w2 * w2)
            + p.gravity * (th4 * (1 - math.cos(q1)) + th5 * (1 - math.cos(q1 + q2))))


def energy_top(p: Plant) -> float:
    """E at the upright (top) equilibrium: 2 g0 (th4 + th5)."""
    return 2.0 * p.gravity * (p.theta[3] + p.theta[4])
