"""Linearisation: Block ch. 6 published A, B; finite differences; controllability."""

import math
import zlib

import numpy as np
import pytest

from pendubot_control.design import thesis_matrix_to_project, thesis_to_project
from pendubot_model import (controllability_margin, equilibrium, f, is_controllable,
                            linearize, load_plant, named_equilibrium)

# Block 1996, ch. 6, energy-method parameters; thesis state order [q1, dq1, q2, dq2] and
# thesis angles (top = (pi/2, 0), mid = (-pi/2, pi)). Converted to the project below:
# the state reorder is the permutation [0, 2, 1, 3] (a similarity transform P A P^T, P B);
# the angle shift q1 = q1_thesis + pi/2 does not change A or B (a constant offset).
THESIS = {
    "top": (np.array([[0, 1, 0, 0], [51.9265, 0, -13.9704, 0], [0, 0, 0, 1], [-52.8402, 0, 68.4210, 0]]),
            np.array([0, 15.9549, 0, -29.3596])),
    "mid": (np.array([[0, 1, 0, 0], [-51.9265, 0, 13.9704, 0], [0, 0, 0, 1], [51.0128, 0, 40.4801, 0]]),
            np.array([0, 15.9549, 0, -2.5502])),
}


@pytest.mark.parametrize("where", ["top", "mid"])
def test_thesis_A_B(where):
    p = load_plant("block1996_energy")
    x_eq, u_eq = named_equilibrium(p, where)
    assert u_eq == 0.0  # Block: u_r = 0 at top and mid
    A, B = linearize(p, x_eq, u_eq)
    A_t, B_t = THESIS[where]
    np.testing.assert_allclose(A, thesis_matrix_to_project(A_t), rtol=1e-3, atol=1e-12)
    np.testing.assert_allclose(B.ravel(), thesis_to_project(B_t), rtol=1e-3, atol=1e-12)


def _fd(p, x_eq, u_eq, e=1e-6):
    A = np.column_stack([(f(p, x_eq + e * v, u_eq) - f(p, x_eq - e * v, u_eq)) / (2 * e)
                         for v in np.eye(4)])
    B = ((f(p, x_eq, u_eq + e) - f(p, x_eq, u_eq - e)) / (2 * e)).reshape(4, 1)
    return A, B


@pytest.mark.parametrize("name", ["block1996_energy", "kourtikakis2014", "quanser_mck",
                                  "block1996_minimization"])
@pytest.mark.parametrize("branch", ["up", "down"])
def test_analytic_vs_finite_differences(name, branch):
    p = load_plant(name)
    rng = np.random.default_rng(zlib.crc32(f"{name}{branch}".encode()))
    for q1 in rng.uniform(-math.pi, math.pi, 8):
        x_eq, u_eq = equilibrium(p, q1, branch)
        A, B = linearize(p, x_eq, u_eq)
        Af, Bf = _fd(p, x_eq, u_eq)
        scale = np.max(np.abs(A))
        np.testing.assert_allclose(A, Af, rtol=1e-6, atol=1e-7 * scale)
        np.testing.assert_allclose(B, Bf, rtol=1e-6, atol=1e-9)


def test_linearize_with_friction():
    p = load_plant("block1996_friction")
    x_eq, u_eq = equilibrium(p, 2.5, "up")
    Af, Bf = _fd(p, x_eq, u_eq, e=1e-7)  # FD sees the tanh Coulomb slope fc/eps
    A, B = linearize(p, x_eq, u_eq, include_coulomb=True)
    np.testing.assert_allclose(A, Af, rtol=1e-5, atol=1e-6)
    A0, _ = linearize(p, x_eq, u_eq)  # default: viscous only
    Av, _ = linearize(p.replace(fc=(0.0, 0.0)), x_eq, u_eq, include_coulomb=True)
    np.testing.assert_allclose(A0, Av)


@pytest.mark.parametrize("name", ["block1996_energy", "kourtikakis2014", "quanser_mck"])
def test_controllability_lost_only_at_q2_pm_half_pi(name):
    """Block ch. 6 / Lanari-Oriolo / Kourtikakis: uncontrollable only at q2 = +-pi/2 on
    the equilibrium set (thesis: x_r1 = 0 or -pi with x_r3 = +-pi/2, i.e. project
    q1 = pi/2 or -pi/2 - link 1 horizontal - on both branches)."""
    p = load_plant(name)
    singular = []
    for branch in ("up", "down"):
        for q1 in np.linspace(-math.pi, math.pi, 1441):  # 0.25 degree grid, contains +-pi/2
            x_eq, u_eq = equilibrium(p, q1, branch)
            m = controllability_margin(*linearize(p, x_eq, u_eq))
            dist = abs(abs(x_eq[1]) - math.pi / 2)
            if dist < 1e-9:
                assert m < 1e-12
                singular.append((branch, round(q1, 6)))
            else:
                # margin grows linearly with the distance from the singular point
                assert m > 0.1 * min(dist, 0.3), (branch, q1, m)
    h = round(math.pi / 2, 6)
    assert sorted(singular) == [("down", -h), ("down", h), ("up", -h), ("up", h)]


def test_is_controllable():
    p = load_plant("block1996_energy")
    assert is_controllable(*linearize(p, *named_equilibrium(p, "top")))
    assert not is_controllable(*linearize(p, *equilibrium(p, math.pi / 2, "up")))
