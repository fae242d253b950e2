"""Linear balance law about an equilibrium (pure; no ROS).

    u = u_eq - K (x - x_eq),   angles of (x - x_eq) wrapped into (-pi, pi]

K designed at start-up by ``pendubot_control.design.design`` (lqrd / dlqr / lqr / place /
acker; for a sampled controller the discrete gain K_discrete is used) or given explicitly.

Published gains (seed 000, Block's thesis) are in HIS state order [q1, dq1, q2, dq2] with
u = -K x; his angles are measured from the horizontal but in the same direction as ours, so
deviations x - x_eq are identical and only the order changes:
``thesis_gain_to_project(K_thesis)`` -> project order [q1, q2, dq1, dq2], same signs. E.g.
K_top = [-32.68 -7.14 -32.76 -4.88] (thesis) -> [-32.68, -32.76, -7.14, -4.88].
Seed 001 (Kourtikakis) already uses [th1, th2, dth1, dth2] = ours and u = u_eq - K dx.
"""
from __future__ import annotations

from typing import Sequence

from pendubot_model import wrap

from .design import thesis_to_project


def thesis_gain_to_project(K) -> list:
    """Block's [q1, dq1, q2, dq2] gain row -> project [q1, q2, dq1, dq2] (same signs)."""
    return [float(v) for v in thesis_to_project(K)]


def error(x: Sequence[float], x_eq: Sequence[float]) -> list:
    """x - x_eq with the two angle errors wrapped into (-pi, pi]."""
    return [wrap(x[0] - x_eq[0]), wrap(x[1] - x_eq[1]), x[2] - x_eq[2], x[3] - x_eq[3]]


def law(u_eq: float, K: Sequence[float], e: Sequence[float]) -> float:
    """The state-feedback law u = u_eq - K e (e = error(x, x_eq)); the one copy of it."""
    return u_eq - (K[0] * e[0] + K[1] * e[1] + K[2] * e[2] + K[3] * e[3])
