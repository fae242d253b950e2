"""Pendubot equations of motion, project convention (q1 from the downward vertical).

    D(q) q'' + C(q, q') q' + g(q) + F(q') = [u, 0]                         Block (3.1)

with D from Block (3.6), C from (3.7), and g from (3.8) rewritten with q1_thesis = q1 - pi/2
(cos(q1 - pi/2) = sin q1). Friction F (Block App. A, form of Lanari & Oriolo's viscous
diag(f1, f2), plus a smoothed Coulomb term) is F_i = fv_i dq_i + fc_i tanh(dq_i / eps).
The tanh band (eps = plant.friction_eps, default 0.01 rad/s) replaces sign(dq) so the ODE
stays Lipschitz for fixed-step RK4.

Two implementations of the same equations: the numpy reference (D, C, g, friction,
forward_dynamics, f) and a scalar math-module one (``f_scalar``) for the integrator's hot
path. tests/test_model_dynamics.py proves they agree.
"""
from __future__ import annotations

import math

import numpy as np

from .params import Plant


def D(p: Plant, q) -> np.ndarray:
    """Inertia matrix, Block eq. (3.6)."""
    th1, th2, th3 = p.theta[:3]
    c2 = math.cos(q[1])
    d12 = th2 + th3 * c2
    return np.array([[th1 + th2 + 2.0 * th3 * c2, d12], [d12, th2]])


def C(p: Plant, q, dq) -> np.ndarray:
    """Coriolis/centripetal matrix, Block eq. (3.7): th3 sin q2 [[-dq2, -dq1-dq2], [dq1, 0]]."""
    h = p.theta[2] * math.sin(q[1])
    return np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])


def g(p: Plant, q) -> np.ndarray:
    """Gravity vector, Block eq. (3.8) with q1_thesis = q1 - pi/2:
    [th4 g0 sin q1 + th5 g0 sin(q1+q2), th5 g0 sin(q1+q2)]."""
    a = p.theta[3] * p.gravity
    b = p.theta[4] * p.gravity * math.sin(q[0] + q[1])
    return np.array([a * math.sin(q[0]) + b, b])


def friction(p: Plant, dq) -> np.ndarray:
    """Joint friction F(dq) = fv*dq + fc*tanh(dq/eps) (Block App. A, smoothed Coulomb)."""
    dq = np.asarray(dq, dtype=float)
    return np.asarray(p.fv) * dq + np.asarray(p.fc) * np.tanh(dq / p.friction_eps)


def forward_dynamics(p: Plant, q, dq, u: float) -> np.ndarray:
    """q'' = D^-1 ([u, 0] - C q' - g - F), Block eq. (3.9). u in the native input unit."""
    dq = np.asarray(dq, dtype=float)
    rhs = np.array([u, 0.0]) - C(p, q, dq) @ dq - g(p, q) - friction(p, dq)
    return np.linalg.solve(D(p, q), rhs)


def f(p: Plant, x, u: float) -> np.ndarray:
    """State derivative for x = [q1, q2, dq1, dq2] (no saturation here; see integrate)."""
    x = np.asarray(x, dtype=float)
    return np.concatenate([x[2:], forward_dynamics(p, x[:2], x[2:], u)])


def scalar_params(p: Plant) -> tuple:
    """The constants f_scalar needs, precomputed once per plant."""
    th1, th2, th3, th4, th5 = p.theta
    return (th1, th2, th3, th4 * p.gravity, th5 * p.gravity,
            p.fv[0], p.fv[1], p.fc[0], p.fc[1], 1.0 / p.friction_eps)


def f_scalar(k: tuple, q1: float, q2: float, dq1: float, dq2: float, u: float,
             _sin=math.sin, _cos=math.cos, _tanh=math.tanh) -> tuple:
    """Same equations as ``f`` on plain floats; k = scalar_params(p). Returns (ddq1, ddq2).

    Expanded: C q' = [-h dq2 (2 dq1 + dq2), h dq1^2] with h = th3 sin q2; q'' by Cramer's
    rule on the 2x2 D (det D = th1 th2 - th3^2 cos^2 q2 > 0).
    """
    th1, th2, th3, a, b, fv1, fv2, fc1, fc2, ieps = k
    c2 = _cos(q2)
    h = th3 * _sin(q2)
    s12 = b * _sin(q1 + q2)
    r1 = u + h * dq2 * (dq1 + dq1 + dq2) - a * _sin(q1) - s12 - fv1 * dq1
    r2 = -h * dq1 * dq1 - s12 - fv2 * dq2
    if fc1:
        r1 -= fc1 * _tanh(dq1 * ieps)
    if fc2:
        r2 -= fc2 * _tanh(dq2 * ieps)
    d12 = th2 + th3 * c2
    d11 = th1 + th2 + 2.0 * th3 * c2
    idet = 1.0 / (d11 * th2 - d12 * d12)
    return (th2 * r1 - d12 * r2) * idet, (d11 * r2 - d12 * r1) * idet
