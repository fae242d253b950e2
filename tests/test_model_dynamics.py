"""Dynamics: scalar vs numpy f, energy, equilibria, RK4 integrator."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pendubot_model import (C, D, energy_top, equilibrium, f, f_scalar, g,
                            is_equilibrium, kinetic, load_plant, named_equilibrium, potential,
                            rk4_step, scalar_params, simulate, total)

PLANTS = ["block1996_energy", "block1996_friction", "kourtikakis2014", "quanser_mck"]
angle = st.floats(-7.0, 7.0)
speed = st.floats(-30.0, 30.0)


@pytest.mark.parametrize("name", PLANTS)
@settings(max_examples=200, deadline=None)
@given(q1=angle, q2=angle, w1=speed, w2=speed, u=st.floats(-10, 10))
def test_scalar_matches_numpy(name, q1, q2, w1, w2, u):
    p = load_plant(name)
    ref = f(p, [q1, q2, w1, w2], u)
    got = f_scalar(scalar_params(p), q1, q2, w1, w2, u)
    np.testing.assert_allclose(got, ref[2:], rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(ref[:2], [w1, w2])


def test_thesis_matrices_in_project_convention():
    """D, C, g against Block (3.6)-(3.8) evaluated in the thesis convention q1_h = q1 - pi/2."""
    p = load_plant("block1996_energy")
    t1, t2, t3, t4, t5 = p.theta
    q, dq = np.array([0.7, -1.3]), np.array([2.0, -0.5])
    q1h = q[0] - math.pi / 2
    g_thesis = [t4 * p.gravity * math.cos(q1h) + t5 * p.gravity * math.cos(q1h + q[1]),
                t5 * p.gravity * math.cos(q1h + q[1])]
    np.testing.assert_allclose(g(p, q), g_thesis, rtol=1e-12)
    s = math.sin(q[1])
    np.testing.assert_allclose(C(p, q, dq), [[-t3 * s * dq[1], -t3 * s * dq[1] - t3 * s * dq[0]],
                                             [t3 * s * dq[0], 0]])
    assert D(p, q)[0, 0] == pytest.approx(t1 + t2 + 2 * t3 * math.cos(q[1]))
    # Lagrangian consistency: D' - 2C is skew-symmetric (passivity)
    dD = -t3 * s * dq[1] * np.array([[2, 1], [1, 0]])  # dD/dt
    N = dD - 2 * C(p, q, dq)
    np.testing.assert_allclose(N, -N.T, atol=1e-12)


def test_potential_is_gradient_of_g():
    p = load_plant("quanser_mck")
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(-4, 4, 2)
        e = 1e-6
        grad = [(potential(p, [*(q + e * np.eye(2)[i]), 0, 0])
                 - potential(p, [*(q - e * np.eye(2)[i]), 0, 0])) / (2 * e) for i in range(2)]
        np.testing.assert_allclose(grad, g(p, q), rtol=1e-6, atol=1e-9)


def test_energy_zero_and_top():
    p = load_plant("block1996_energy")
    assert total(p, [0, 0, 0, 0]) == 0.0
    x_top, _ = named_equilibrium(p, "top")
    assert potential(p, x_top) == pytest.approx(energy_top(p))
    assert energy_top(p) == pytest.approx(2 * p.gravity * (p.theta[3] + p.theta[4]))
    x_mid, _ = named_equilibrium(p, "mid")
    assert potential(p, x_mid) == pytest.approx(2 * p.gravity * p.theta[4])
    assert kinetic(p, [0.3, 0.2, 1.0, -1.0]) > 0


@pytest.mark.parametrize("name", ["block1996_energy", "kourtikakis2014", "quanser_mck"])
def test_energy_conserved_rk4(name):
    """No friction, no input: relative energy drift < 1e-6 over 10 s at h = 1 ms."""
    p = load_plant(name)
    x0 = np.array([2.0, -1.0, 1.5, -2.0])  # swinging, both links moving
    E0 = total(p, x0)
    _, X, _ = simulate(p, x0, lambda t, x: 0.0, T=10.0, h=1e-3)
    drift = max(abs(total(p, x) - E0) for x in X[::10])
    assert drift / E0 < 1e-6
    assert np.ptp(X[:, 0]) > 1.0  # non-trivial motion


def test_friction_dissipates():
    p = load_plant("block1996_friction")
    _, X, _ = simulate(p, [2.0, -1.0, 1.5, -2.0], lambda t, x: 0.0, T=5.0, h=1e-3)
    E = [total(p, x) for x in X[::100]]
    assert all(b <= a + 1e-9 for a, b in zip(E, E[1:])) and E[-1] < 0.5 * E[0]


@pytest.mark.parametrize("name", PLANTS)
def test_equilibria_physics(name):
    p = load_plant(name)
    for q1 in np.linspace(-3, 3, 13):
        for branch in ("up", "down"):
            x, u = equilibrium(p, q1, branch)
            assert is_equilibrium(p, x, u)
            s = x[0] + x[1]
            assert math.cos(s) == pytest.approx(-1.0 if branch == "up" else 1.0)
            assert u == pytest.approx(p.theta[3] * p.gravity * math.sin(q1), abs=1e-15)
    assert tuple(named_equilibrium(p, "top")[0]) == (math.pi, 0, 0, 0)
    assert tuple(named_equilibrium(p, "mid")[0]) == (0, math.pi, 0, 0)
    assert tuple(named_equilibrium(p, "down")[0]) == (0, 0, 0, 0)
    with pytest.raises(ValueError, match="branch"):
        equilibrium(p, 0.0, "sideways")


def test_rk4_saturation_and_wrapper():
    p = load_plant("block1996_energy")
    x = np.array([0.1, 0.2, 0.0, 0.0])
    np.testing.assert_array_equal(rk4_step(p, x, 50.0, 1e-3), rk4_step(p, x, p.u_max, 1e-3))
    assert not np.allclose(rk4_step(p, x, 5.0, 1e-3), rk4_step(p, x, p.u_max, 1e-3))
    _, _, U = simulate(p, x, lambda t, x: -100.0, T=0.01, h=1e-3)
    assert np.all(U == -p.u_max)


def test_rk4_converges_4th_order():
    p = load_plant("kourtikakis2014")
    x0, T = (2.5, 0.3, 1.0, 0.0), 0.5
    ends = [simulate(p, x0, lambda t, x: 0.1, T=T, h=h)[1][-1] for h in (4e-3, 2e-3, 1e-3)]
    e1, e2 = np.linalg.norm(ends[0] - ends[2]), np.linalg.norm(ends[1] - ends[2])
    assert 10 < e1 / e2 < 20  # e ~ c h^4: (4^4 - 1) / (2^4 - 1) = 17 for a 4th-order method


def test_control_period_zoh():
    p = load_plant("block1996_energy")
    calls = []
    simulate(p, [0, 0, 0, 0], lambda t, x: calls.append(t) or 0.0, T=0.05, h=1e-3,
             control_period=5e-3)
    assert np.allclose(calls, np.arange(10) * 5e-3)
    with pytest.raises(ValueError, match="control_period"):
        simulate(p, [0, 0, 0, 0], lambda t, x: 0.0, T=0.01, h=1e-3, control_period=1.5e-3)


@pytest.mark.parametrize("name", PLANTS)
def test_compiled_step_is_the_python_step_to_the_last_bit(name):
    """integrate.use_backend("numba"): the same rk4_scalar and f_scalar compiled; every
    step, saturated or not, with and without Coulomb friction, gives the same floats."""
    pytest.importorskip("numba")
    import random

    from pendubot_model import Integrator, integrate

    p = load_plant(name)
    rnd = random.Random(name)
    cases = [((rnd.uniform(-7, 7), rnd.uniform(-7, 7), rnd.uniform(-30, 30),
               rnd.uniform(-30, 30)), rnd.uniform(-2, 2) * p.u_max,
              rnd.choice((1e-3, 2e-3, rnd.uniform(1e-5, 2e-3)))) for _ in range(20000)]
    integ = Integrator(p)
    with integrate.using_backend("python"):
        ref = [integ.step(*c) for c in cases]
    with integrate.using_backend("numba"):
        assert integrate.backend() == "numba"
        got = [integ.step(*c) for c in cases]
    assert integrate.backend() == "python"
    assert got == ref
    assert any(abs(c[1]) > p.u_max for c in cases)  # the saturation ran too


def test_an_unknown_backend_is_refused_and_changes_nothing():
    from pendubot_model import integrate

    with pytest.raises(ValueError, match="one of auto, python, numba"):
        integrate.use_backend("c")
    assert integrate.backend() == "python"
    assert integrate.resolve_backend("python") == "python"


COMPILE = ("import sys; from pendubot_model import integrate; f = integrate._compile(); "
           "print(sum(f.stats.cache_hits.values()), f.stats.cache_path)")


def test_the_compiled_step_is_kept_on_disk_per_version_of_its_sources(tmp_path):
    """The first process compiles into $PENDUBOT_CACHE_DIR/numba/<hash>, the next loads it;
    the folder's name changes with an edit of dynamics.py (numba's own cache would miss
    it: it keys on the file of the compiled function alone); where the folder cannot be
    made, the step is compiled in memory."""
    pytest.importorskip("numba")
    import os
    import shutil
    import subprocess
    import sys

    from pendubot_model import integrate

    def compile_in_a_process(cache):
        env = dict(os.environ, PENDUBOT_CACHE_DIR=str(cache))
        out = subprocess.run([sys.executable, "-c", COMPILE], env=env, capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 0, out.stderr
        hits, path = out.stdout.split()
        return int(hits), path

    hits, path = compile_in_a_process(tmp_path / "c")
    assert hits == 0 and path.startswith(str(tmp_path / "c" / "numba")), path
    assert any(p.suffix == ".nbc" for p in (tmp_path / "c").rglob("*"))
    assert compile_in_a_process(tmp_path / "c") == (1, path)
    (tmp_path / "file").write_text("")
    assert compile_in_a_process(tmp_path / "file") == (0, "None")

    src = tmp_path / "src"
    src.mkdir()
    here = os.path.dirname(integrate.__file__)
    for name in ("integrate.py", "dynamics.py"):
        shutil.copy(os.path.join(here, name), src / name)
    assert integrate.cache_dir(src) == integrate.cache_dir()
    with open(src / "dynamics.py", "a") as fh:
        fh.write("\n# an edit\n")
    assert integrate.cache_dir(src) != integrate.cache_dir()
