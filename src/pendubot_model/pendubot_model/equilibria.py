"""Equilibria of the pendubot (Block eqs. 6.2-6.3, Kourtikakis eq. 9), project convention.

With dq = ddq = 0 the second row of D q'' + C q' + g = [u, 0] gives th5 g0 sin(q1 + q2) = 0,
so q1 + q2 = 0 (link 2 hanging, branch 'down') or q1 + q2 = pi (link 2 upright, branch 'up'),
and the first row gives u_eq = th4 g0 sin q1 (Block 6.2 with cos(q1_h) = sin q1). With
friction the equilibria are unchanged (F(0) = 0).
"""
from __future__ import annotations

import math

import numpy as np

from .params import Plant

NAMED = {"down": (0.0, "down"), "top": (math.pi, "up"), "mid": (0.0, "up")}


def wrap(a: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


def equilibrium(p: Plant, q1: float, branch: str = "up"):
    """(x_eq, u_eq) with shoulder angle q1: branch 'up' (q1 + q2 = pi) or 'down' (q1 + q2 = 0).

    q2 is wrapped to (-pi, pi]; q1 is kept as given. u_eq = th4 g0 sin q1 (native unit).
    """
    if branch == "up":
        q2 = wrap(math.pi - q1)
    elif branch == "down":
        q2 = wrap(-q1)
    else:
        raise ValueError(f"branch: must be 'up' or 'down', got {branch!r}")
    x_eq = np.array([float(q1), q2, 0.0, 0.0])
    u_eq = p.theta[3] * p.gravity * math.sin(q1)
    return x_eq, (0.0 if abs(u_eq) < 1e-15 else u_eq)


def named_equilibrium(p: Plant, name: str):
    """'top' = (pi, 0), 'mid' = (0, pi), 'down' = (0, 0); returns (x_eq, u_eq)."""
    try:
        q1, branch = NAMED[name]
    except KeyError:
        raise ValueError(f"equilibrium name: must be one of {sorted(NAMED)}, got {name!r}") from None
    return equilibrium(p, q1, branch)


def is_equilibrium(p: Plant, x, u: float, tol: float = 1e-9) -> bool:
    """True when f(p, x, u) vanishes (to tol)."""
    from .dynamics import f

    return bool(np.max(np.abs(f(p, x, u))) < tol)
