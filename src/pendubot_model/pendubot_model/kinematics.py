"""Forward kinematics of the two links in the project convention (docs/conventions.md).

Positions are in the arm's vertical plane, origin on the shoulder axis, seen from the front:
x horizontal (q1 = pi/2 points link 1 along +x), y up, against gravity.
"""
from __future__ import annotations

import numpy as np

from .params import Plant

JOINT_NAMES = ("shoulder", "elbow")  # q1, q2: the names in joint_states and the URDF


def link_ends(p: Plant, q) -> np.ndarray:
    """Elbow and tip positions [[x1, y1], [x2, y2]] (m) at q = (q1, q2):
    p1 = l1 (sin q1, -cos q1), p2 = p1 + l2 (sin(q1 + q2), -cos(q1 + q2)).
    q1, q2 may be arrays; then each coordinate is an array of their shape."""
    q1, q2 = np.asarray(q[0], dtype=float), np.asarray(q[1], dtype=float)
    l1, l2 = p.link_lengths
    elbow = np.array([l1 * np.sin(q1), -l1 * np.cos(q1)])
    tip = elbow + np.array([l2 * np.sin(q1 + q2), -l2 * np.cos(q1 + q2)])
    return np.array([elbow, tip])
