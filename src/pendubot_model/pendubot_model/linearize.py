"""Analytic linearisation about an equilibrium and controllability (Block ch. 6, App. B).

At an equilibrium (dq = 0, q'' = 0) the C q' term and the dD/dq q'' term vanish to first
order, so with M = D(q_eq)^-1:

    A = [[0, I], [-M dg/dq, -M dF/ddq]],   B = [0, 0, M [1, 0]^T]          (Block 6.4-6.5)

dg/dq = [[a c1 + b c12, b c12], [b c12, b c12]], a = th4 g0, b = th5 g0, c1 = cos q1,
c12 = cos(q1 + q2). dF/ddq = diag(fv) (+ diag(fc)/eps, the slope of the tanh Coulomb band,
only with include_coulomb=True: the smoothed Coulomb term is not a physical damping).
State order [q1, q2, dq1, dq2]; B in the plant's native input unit.
"""
from __future__ import annotations

import math

import numpy as np

from .dynamics import D
from .params import Plant


def linearize(p: Plant, x_eq, u_eq: float = 0.0, include_coulomb: bool = False):
    """(A, B) of x' = A (x - x_eq) + B (u - u_eq). u_eq is not needed by the formula (it is
    implied by x_eq) and accepted for symmetry with the design API."""
    q1, q2 = float(x_eq[0]), float(x_eq[1])
    if abs(x_eq[2]) > 1e-12 or abs(x_eq[3]) > 1e-12:
        raise ValueError("x_eq: velocities must be zero at an equilibrium")
    M = np.linalg.inv(D(p, (q1, q2)))
    a = p.theta[3] * p.gravity
    b = p.theta[4] * p.gravity
    c1, c12 = math.cos(q1), math.cos(q1 + q2)
    dg = np.array([[a * c1 + b * c12, b * c12], [b * c12, b * c12]])
    dF = np.diag(p.fv)
    if include_coulomb:
        dF = dF + np.diag(p.fc) / p.friction_eps
    A = np.zeros((4, 4))
    A[0:2, 2:4] = np.eye(2)
    A[2:4, 0:2] = -M @ dg
    A[2:4, 2:4] = -M @ dF
    B = np.zeros((4, 1))
    B[2:4, 0] = M[:, 0]
    return A, B


def controllability_matrix(A, B) -> np.ndarray:
    """[B, AB, A^2 B, ..., A^(n-1) B]."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    cols = [B]
    for _ in range(A.shape[0] - 1):
        cols.append(A @ cols[-1])
    return np.hstack(cols)


def controllability_margin(A, B) -> float:
    """Scale-free controllability measure in [0, 1]; 0 means uncontrollable.

    sigma_min / sigma_max of the controllability matrix of (A / s, B) with s the spectral
    radius of A (time rescaled so B, AB/s, A^2 B/s^2, ... are commensurate), after scaling
    each row to unit norm (so positions and velocities weigh alike). For the pendubot it
    vanishes on the equilibrium set only where q2 = +-pi/2 (tests/test_model_linearize.py).
    """
    A = np.asarray(A, dtype=float)
    s = max(float(np.max(np.abs(np.linalg.eigvals(A)))), 1e-9)
    W = controllability_matrix(A / s, B)
    rn = np.linalg.norm(W, axis=1)
    if np.any(rn == 0):
        return 0.0
    sv = np.linalg.svd(W / rn[:, None], compute_uv=False)
    return float(sv[-1] / sv[0])


def is_controllable(A, B, tol: float = 1e-6) -> bool:
    """controllability_margin(A, B) > tol."""
    return controllability_margin(A, B) > tol


def elbow_damping_limit(p: Plant, x_eq) -> float:
    """The elbow's viscous friction fv2 (plant torque unit s/rad) at which the equilibrium
    x_eq cannot be balanced by any controller of the shoulder input, or inf when there is
    none >= 0.

    The elbow's row of the linearisation, D21 e1'' + D22 e2'' + fv2 e2' + b c12 (e1 + e2) = 0
    (module docstring), has with e2 = 0 the motion e1 ~ exp(z t), z^2 = -b c12 / D21: a zero
    of u -> q2 that no damping moves (z = sqrt(th5 g0 / (th2 + th3)) at the top). The
    characteristic polynomial det(s I - A) is affine in fv2 (it enters one column of A), so
    there is one fv2 at which it vanishes at s = z: an open-loop pole sits on the zero, and
    that unstable mode is uncontrollable (PBH). Every linear controller, of any gain or
    order, then has a closed-loop pole at +z, so none is stable on both sides of this fv2.
    A Coulomb friction at the elbow acts as a damping 4 fc / (pi |dq2|) that sweeps through
    it as the motion shrinks: a linear balance law holds the arm in a limit cycle there
    (docs/controller.md "The passive elbow's friction")."""
    q1, q2 = float(x_eq[0]), float(x_eq[1])
    z2 = -p.theta[4] * p.gravity * math.cos(q1 + q2) / D(p, (q1, q2))[1, 0]
    if z2 <= 0.0:
        return math.inf  # the zero is not real: no pole of A can reach it
    z = math.sqrt(z2)

    def charpoly_at_z(fv2: float) -> float:
        A, _ = linearize(p.replace(fv=(p.fv[0], fv2)), x_eq)
        return float(np.linalg.det(z * np.eye(4) - A))

    d0, d1 = charpoly_at_z(0.0), charpoly_at_z(1.0)
    if d1 == d0:
        return math.inf
    b = -d0 / (d1 - d0)
    return b if b >= 0.0 else math.inf
