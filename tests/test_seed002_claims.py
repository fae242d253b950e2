"""Seed 002's (Lanari & Oriolo) control-property claims, as tests that fail if a claim is
false. Seed 002 writes the model in a1..a5 (a4, a5 with g); in the project's thetas
(docs/conventions.md) a1 = th1 + th2, a2 = th3, a3 = th2, a4 = g th4, a5 = g th5.

* 3.1.1: "a pure PD at the first joint (u1 = u1e + kp (q1 - q1e) + kd q1') is not
  sufficient to stabilize the Pendubot at the up-up configuration, even when the system is
  completely damped". Derived below from the characteristic polynomial's coefficients
  (Stodola: a Hurwitz polynomial has all of them positive) and checked on a wide grid.
* 2.2: controllability of the linearisation is lost only at q2 = +-pi/2 on the equilibrium
  manifold, whatever the friction ("we set F = 0 for simplicity, but the result is general").
"""
import itertools
import math

import numpy as np
import pytest

from pendubot_model import D, controllability_margin, equilibrium, linearize, load_plant

RIGS = ["block1996_energy", "block1996_minimization", "block1996_solid", "quanser_mck",
        "kourtikakis2014"]


def seed002_a(plant):
    """a1..a5 of seed 002 (its M(q), e(q)) from the project's thetas (docs/conventions.md:
    D = [[th1 + th2 + 2 th3 c2, th2 + th3 c2], [., th2]] = [[a1 + 2 a2 c2, a3 + a2 c2], [., a3]])."""
    th1, th2, th3, th4, th5 = plant.theta
    g = plant.gravity
    return th1 + th2, th3, th2, g * th4, g * th5


def pd_charpoly(plant, kp, kd, f1, f2):
    """Coefficients c4..c0 of det(M s^2 + (F + diag(kd, 0)) s + H + diag(kp, 0)), the
    linearisation at up-up (q = (pi, 0)) under u = u_eq - kp (q1 - pi) - kd q1' (the
    project's sign; seed 002's kp, kd are these negated), F = diag(f1, f2):

        c4 = det M
        c3 = m11 f2 + m22 (f1 + kd)
        c2 = a3 (kp - a4) - a5 (a1 - a3) + f2 (f1 + kd)
        c1 = -a5 (f1 + kd) - f2 (a4 + a5 - kp)
        c0 = a5 (a4 - kp)

    with M = [[a1 + 2 a2, a2 + a3], [a2 + a3, a3]] and H = -[[a4 + a5, a5], [a5, a5]]."""
    a1, a2, a3, a4, a5 = seed002_a(plant)
    m11, m12, m22 = a1 + 2 * a2, a2 + a3, a3
    return np.array([m11 * m22 - m12 ** 2,
                     m11 * f2 + m22 * (f1 + kd),
                     a3 * (kp - a4) - a5 * (a1 - a3) + f2 * (f1 + kd),
                     -a5 * (f1 + kd) - f2 * (a4 + a5 - kp),
                     a5 * (a4 - kp)])


def _closed_loop(plant, kp, kd, f1, f2):
    p = plant.replace(fv=(f1, f2))
    x, u = equilibrium(p, math.pi, "up")
    A, B = linearize(p, x, u)
    return A - B @ np.array([[kp, 0.0, kd, 0.0]])


@pytest.mark.parametrize("rig", RIGS)
def test_seed002_parameters_are_the_project_thetas(rig):
    """The mapping seed 002 <- project: its M(q) is the project's D(q) at every q2."""
    plant = load_plant(rig)
    a1, a2, a3, _, _ = seed002_a(plant)
    for q2 in np.linspace(-math.pi, math.pi, 13):
        c2 = math.cos(q2)
        np.testing.assert_allclose(D(plant, (0.3, q2)),
                                   [[a1 + 2 * a2 * c2, a3 + a2 * c2], [a3 + a2 * c2, a3]],
                                   rtol=1e-12)


@pytest.mark.parametrize("rig", RIGS)
def test_pd_charpoly_is_the_linearisation_s(rig):
    plant = load_plant(rig)
    a = seed002_a(plant)
    rng = np.random.default_rng(0)
    for _ in range(20):
        kp, kd = rng.normal(0, 3 * a[3]), rng.normal(0, a[0])
        f1, f2 = rng.uniform(0, 0.1 * a[0]), rng.uniform(0, 0.1 * a[0])
        c = pd_charpoly(plant, kp, kd, f1, f2)
        # np.poly is monic: det(s I - A_cl) = p(s) / det M
        np.testing.assert_allclose(np.poly(_closed_loop(plant, kp, kd, f1, f2)), c / c[0],
                                   rtol=1e-7, atol=1e-9 * np.abs(c / c[0]).max())


@pytest.mark.parametrize("rig", RIGS)
def test_no_pd_on_link_1_stabilises_up_up_by_the_coefficient_signs(rig):
    """The derivation: c0 > 0 needs kp < a4; then c1 > 0 needs f1 + kd < 0, since
    f2 (a4 + a5 - kp) >= 0; and then c2 = a3 (kp - a4) - a5 (a1 - a3) + f2 (f1 + kd) < 0,
    because a1 - a3 = th1 > 0. So c0, c1, c2 are never all positive, for any friction
    f1, f2 >= 0 (complete damping included), and the loop is never Hurwitz. Checked on each
    side of every step of the argument over a grid of gains and friction."""
    plant = load_plant(rig)
    a1, a2, a3, a4, a5 = seed002_a(plant)
    assert a1 - a3 == pytest.approx(plant.theta[0]) and a1 > a3 and a5 > 0
    kps = np.concatenate([-np.geomspace(1e-3, 1e3, 25) * a4, [0.0, a4],
                          np.geomspace(1e-3, 1e3, 25) * a4])
    kds = np.concatenate([-np.geomspace(1e-3, 1e3, 25) * a1, [0.0],
                          np.geomspace(1e-3, 1e3, 25) * a1])
    frictions = [0.0, 1e-3 * a1, 0.1 * a1, 10 * a1]
    for kp, kd, f1, f2 in itertools.product(kps, kds, frictions, frictions):
        c = pd_charpoly(plant, kp, kd, f1, f2)
        assert not np.all(c[2:] > 0), (kp, kd, f1, f2, c)
        if c[4] > 0:
            assert kp < a4
            if c[3] > 0:
                assert f1 + kd < 0 and c[2] < 0


@pytest.mark.parametrize("rig", RIGS)
def test_no_pd_on_link_1_stabilises_up_up_on_a_wide_grid(rig):
    """The same on the linearisation itself: over kp, kd from 1e-3 to 1e4 times the rig's
    own scales, either sign, and friction from none to heavy at both joints (completely
    damped), some eigenvalue of A - B K with K = [kp, 0, kd, 0] has a real part >= 0."""
    plant = load_plant(rig)
    a1, _, _, a4, _ = seed002_a(plant)
    kps = np.concatenate([-np.geomspace(1e-3, 1e4, 15), np.geomspace(1e-3, 1e4, 15)]) * a4
    kds = np.concatenate([-np.geomspace(1e-3, 1e4, 15), np.geomspace(1e-3, 1e4, 15)]) * a1
    worst = -math.inf
    for kp, kd, f in itertools.product(kps, kds, [(0.0, 0.0), (0.01, 0.01), (1.0, 1.0),
                                                  (0.0, 1.0), (1.0, 0.0)]):
        f1, f2 = f[0] * a1, f[1] * a1
        worst_here = float(np.linalg.eigvals(_closed_loop(plant, kp, kd, f1, f2)).real.max())
        worst = max(worst, -worst_here)
        assert worst_here > -1e-9, (kp, kd, f1, f2, worst_here)
    # while the full state feedback of the project's own design does stabilise it
    from pendubot_control.design import design

    x, u = equilibrium(plant, math.pi, "up")
    assert design(plant, x, u, "lqr", Q=[1, 1, 0.5, 0]).closed_loop_poles().real.max() < 0


def test_controllability_is_lost_where_n_and_H_Minv_n_are_dependent():
    """Seed 002 2.2 (F = 0): det P = 0 iff n and H M^-1 n are dependent, i.e. iff the
    second entry of H M^-1 n, -a5 a2 cos(q1 + q2) cos q2 / det M, vanishes: on the
    equilibrium manifold cos(q1 + q2) = +-1, so iff cos q2 = 0. Checked against the
    linearisation's controllability along the whole manifold, on both branches, with the
    shoulder's friction too (it does not change the result, as the seed says)."""
    for rig in ("block1996_energy", "quanser_mck", "kourtikakis2014"):
        base = load_plant(rig)
        a1, a2, a3, a4, a5 = seed002_a(base)
        for f1 in (0.0, 0.1 * a1):
            plant = base.replace(fv=(f1, 0.0))
            for branch in ("up", "down"):
                for q1 in np.linspace(-math.pi, math.pi, 721):
                    x, u = equilibrium(plant, q1, branch)
                    M = D(plant, x[:2])
                    c12, c2 = math.cos(x[0] + x[1]), math.cos(x[1])
                    H = np.array([[a4 * math.cos(x[0]) + a5 * c12, a5 * c12],
                                  [a5 * c12, a5 * c12]])
                    v = H @ np.linalg.solve(M, [1.0, 0.0])
                    scale = a5 * a2 / np.linalg.det(M)
                    assert v[1] == pytest.approx(-scale * c12 * c2, abs=1e-9 * scale)
                    assert abs(c12) == pytest.approx(1.0)
                    m = controllability_margin(*linearize(plant, x, u))
                    if abs(c2) < 1e-12:
                        assert m < 1e-9, (rig, f1, branch, q1, m)
                    else:
                        assert m > 0.05 * min(abs(c2), 0.3), (rig, f1, branch, q1, m)


@pytest.mark.parametrize("rig", ["block1996_energy", "quanser_mck", "kourtikakis2014"])
def test_an_elbow_damping_restores_controllability_at_q2_half_pi(rig):
    """Where the seed's "the result is general" does not hold: a viscous friction f2 at the
    ELBOW makes the linearisation at q2 = +-pi/2 controllable (PBH: the rank of [A - l I, B]
    at link 2's modes l grows in proportion to f2). Link 1's rotation then drags link 2
    through the elbow's damping torque f2 (w2 - w1), which needs no horizontal acceleration
    of the elbow; the frictionless elbow has only that acceleration to turn link 2 with."""
    base = load_plant(rig)
    a1 = seed002_a(base)[0]
    for q1, branch in [(math.pi / 2, "up"), (-math.pi / 2, "up"), (math.pi / 2, "down")]:
        pbh = []
        for f2 in (0.0, 1e-3 * a1, 1e-2 * a1):
            plant = base.replace(fv=(0.0, f2))
            x, u = equilibrium(plant, q1, branch)
            A, B = linearize(plant, x, u)
            lam = np.linalg.eigvals(A)
            pbh.append(min(np.linalg.svd(np.hstack([A - l * np.eye(4), B]),
                                         compute_uv=False)[-1] for l in lam if abs(l) > 1e-6))
        assert pbh[0] < 1e-12
        assert pbh[1] > 1e-5 and pbh[2] == pytest.approx(10 * pbh[1], rel=0.3), pbh
