"""Balance gain design against Block ch. 6 and Kourtikakis sec. IV-B."""

import math

import numpy as np
import pytest

from pendubot_control.design import (Design, average_gain, design, thesis_matrix_to_project,
                                     thesis_to_project, zoh)
from pendubot_model import equilibrium, load_plant, named_equilibrium, simulate

# Block 1996 ch. 6: lqrd, Ts = 5 ms, Q = diag(1, 0, 1, 0), R = 1 in the THESIS state order
# [q1, dq1, q2, dq2]; u = -K x with x the deviation from the equilibrium, which is our
# u = u_eq - K (x - x_eq) with u_eq = 0 at top/mid: same sign, only the order differs.
THESIS_K = {"top": [-32.68, -7.14, -32.76, -4.88], "mid": [10.96, 1.44, 19.28, 2.81]}
THESIS_Q = np.diag([1.0, 0.0, 1.0, 0.0])


@pytest.mark.parametrize("where", ["top", "mid"])
@pytest.mark.parametrize("method", ["dlqr", "lqrd"])
def test_thesis_gains(where, method):
    """Both the per-sample dlqr and MATLAB's lqrd (continuous cost sampled exactly, which
    Block used) reproduce the printed gains to < 0.1 %; the continuous 'lqr' does not
    (e.g. -34.9 vs -32.68 at top), which shows the thesis gains are the discrete ones."""
    p = load_plant("block1996_energy")
    x_eq, u_eq = named_equilibrium(p, where)
    Q = thesis_matrix_to_project(THESIS_Q)
    np.testing.assert_array_equal(np.diag(Q), [1, 1, 0, 0])
    d = design(p, x_eq, u_eq, method=method, Ts=0.005, Q=Q, R=1.0)
    assert isinstance(d, Design) and d.Ts == 0.005
    np.testing.assert_allclose(d.K, thesis_to_project(THESIS_K[where]), rtol=1e-2)
    np.testing.assert_array_equal(d.K_discrete, d.K)
    # the discrete closed loop is stable
    Ad, Bd = zoh(d.A, d.B, 0.005)
    assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ d.K[None, :]))) < 1


def test_thesis_gains_not_continuous_lqr():
    p = load_plant("block1996_energy")
    d = design(p, *named_equilibrium(p, "top"), method="lqr",
               Q=thesis_matrix_to_project(THESIS_Q), R=1.0)
    assert abs(d.K[0] / -32.68 - 1) > 0.05


# Kourtikakis et al. sec. IV-B: acker poles [-7.5 +- 2j, -8.5, -8], average-gain
# discretisation (13) at Ts = 0.8 ms, state order [th1, th2, dth1, dth2] (= ours). Angles
# from the x axis, so theta1d maps to project q1 = theta1d + pi/2, link 2 up.
# Findings: (a) the printed "K_pi/3" is labelled K but is K~ (the continuous K is
# -1.2479..., 1 % off; K~ matches to 1e-4); (b) the paper's u_eq signs are wrong: the
# physics (eq. 9) gives u_eq = a4 g cos(theta1d) = +0.151 at pi/3 and -0.151 at 2pi/3, the
# paper prints the opposite; (c) g is not printed: any g in [9.80, 9.81] gives < 0.1 %.
SEED001 = {
    math.pi / 3: ([1.2348, 1.3391, 0.2231, 0.1458], -0.151),
    math.pi / 2: ([0.7106, 0.9007, 0.1448, 0.0899], 0.0),
    2 * math.pi / 3: ([1.2348, 1.3391, 0.2231, 0.1458], 0.151),
}
POLES = [-7.5 + 2j, -7.5 - 2j, -8.5, -8]


@pytest.mark.parametrize("theta1d", sorted(SEED001))
def test_seed001_gains(theta1d):
    p = load_plant("kourtikakis2014")
    K_paper, u_eq_paper = SEED001[theta1d]
    x_eq, u_eq = equilibrium(p, theta1d + math.pi / 2, "up")
    assert x_eq[0] + x_eq[1] == pytest.approx(math.pi)  # theta1 + theta2 = pi/2 in the paper
    # physics: u_eq = a4 g cos(theta1d); the paper's sign is opposite
    assert u_eq == pytest.approx(p.theta[3] * p.gravity * math.cos(theta1d), abs=1e-12)
    assert abs(u_eq) == pytest.approx(abs(u_eq_paper), abs=1e-3)
    if u_eq_paper:
        assert math.copysign(1, u_eq) == -math.copysign(1, u_eq_paper)
    d = design(p, x_eq, u_eq, method="acker", Ts=0.8e-3, poles=POLES)
    np.testing.assert_allclose(sorted(d.closed_loop_poles(), key=lambda z: (z.real, z.imag)),
                               sorted(POLES, key=lambda z: (z.real, z.imag)), atol=1e-6)
    expected = -np.array(K_paper)  # the paper prints K~ = -[...]
    np.testing.assert_allclose(d.K_discrete, expected, rtol=1e-2)
    np.testing.assert_allclose(d.K_discrete, expected, rtol=1e-3)  # in fact to 0.1 %
    # the first-order form printed in (13) agrees with the exact average at this Ts
    np.testing.assert_allclose(average_gain(d.A, d.B, d.K, 0.8e-3, exact=False), d.K_discrete,
                               rtol=1e-4)


def test_seed001_pi3_label_is_K_tilde():
    p = load_plant("kourtikakis2014")
    d = design(p, *equilibrium(p, math.pi / 3 + math.pi / 2, "up"), method="acker",
               Ts=0.8e-3, poles=POLES)
    paper = -np.array(SEED001[math.pi / 3][0])
    assert np.max(np.abs(d.K / paper - 1)) > 0.008  # continuous K is ~1 % away
    assert np.max(np.abs(d.K_discrete / paper - 1)) < 1e-3  # printed to 4 digits


def test_place_equals_acker():
    p = load_plant("kourtikakis2014")
    x_eq, u_eq = named_equilibrium(p, "top")
    a = design(p, x_eq, u_eq, method="acker", poles=POLES)
    b = design(p, x_eq, u_eq, method="place", poles=POLES)
    np.testing.assert_allclose(a.K, b.K, rtol=1e-8)
    assert a.K_discrete is None


def test_average_gain_limits():
    p = load_plant("kourtikakis2014")
    d = design(p, *named_equilibrium(p, "top"), method="acker", poles=POLES)
    np.testing.assert_allclose(average_gain(d.A, d.B, d.K, 1e-9), d.K, rtol=1e-6)


def test_balance_closed_loop_nonlinear():
    """The dlqr gain balances the nonlinear plant at the top from a 0.05 rad offset."""
    p = load_plant("block1996_energy")
    x_eq, u_eq = named_equilibrium(p, "top")
    d = design(p, x_eq, u_eq, method="dlqr", Ts=p.sample_period, Q=[1, 1, 0, 0], R=1)
    _, X, U = simulate(p, x_eq + [0.05, -0.05, 0, 0], lambda t, x: d.control(x), T=3.0,
                       h=1e-3, control_period=p.sample_period)
    assert np.max(np.abs(X[-1] - x_eq)) < 1e-3


@pytest.mark.parametrize("kwargs, match", [
    (dict(method="dlqr"), "Ts"),
    (dict(method="acker"), "poles"),
    (dict(method="acker", poles=[-1, -2, -3]), "poles"),
    (dict(method="acker", poles=[-1, -2, -3, 4]), "poles"),
    (dict(method="lqr", Q=[1, 2]), "Q"),
    (dict(method="lqr", R=[1, 2]), "R"),
    (dict(method="magic"), "method"),
])
def test_design_errors(kwargs, match):
    p = load_plant("block1996_energy")
    with pytest.raises(ValueError, match=match):
        design(p, *named_equilibrium(p, "top"), **kwargs)


def test_refuses_uncontrollable():
    p = load_plant("block1996_energy")
    for q1 in (math.pi / 2, math.pi / 2 + 1e-4, -math.pi / 2):
        with pytest.raises(ValueError, match="uncontrollable"):
            design(p, *equilibrium(p, q1, "up"), method="lqr")
    design(p, *equilibrium(p, math.pi / 2 + 0.1, "up"), method="lqr")  # 0.1 rad away is fine


def test_default_balance_weights_damp_link_1_under_mid():
    # toward mid link 1 hangs like a pendulum under the balanced link 2: with the thesis's
    # position-only weights its closed-loop pair on Block's rig is damped at -1.08 1/s only,
    # and 12.5 % more theta2 than the model leaves it at -0.2 1/s (the balance limit-cycled
    # there in the robustness bench); the default weight on dq1 moves it past -4
    import numpy as np

    from pendubot_tools.bench import perturb
    from pendubot_control.design import zoh
    from pendubot_control.parameters import ControllerConfig
    from pendubot_control import PendubotController
    from pendubot_model import linearize, load_plant

    rig = "block1996_energy"
    p = load_plant(rig)

    def slowest(Q, frac):
        cfg = {"rate": 500.0, "target": "mid"}
        if Q is not None:
            cfg["balance_Q"] = Q
        c = PendubotController(p, ControllerConfig.for_plant(rig, cfg))
        x_sp, u_eq, K, _ = c._cur
        true = perturb.perturb_lumped(p, 1, frac)
        A, B = linearize(true, x_sp, u_eq)[:2]
        Ad, Bd = zoh(np.asarray(A, float), np.asarray(B, float).reshape(4, 1), 0.002)
        z = np.linalg.eigvals(Ad - Bd @ np.asarray(K, float).reshape(1, 4))
        return float(np.max(np.log(np.abs(z)))) / 0.002   # slowest decay rate, 1/s

    assert slowest([1.0, 1.0, 0.0, 0.0], 0.0) > -1.5
    assert slowest([1.0, 1.0, 0.0, 0.0], 0.125) > -0.5
    assert slowest(None, 0.0) < -4.0
    assert slowest(None, 0.125) < -4.0


def _near_singular_top():
    """kourtikakis2014 with theta3 +25 %: th1 th2 - th3^2 = 3.1e-7 against the file's
    3.55e-6, so link 2 answers a torque 13 x more (B) and the plain lqrd at 500 Hz puts a
    closed-loop pole at -263 rad/s."""
    from pendubot_tools.bench import perturb

    p = load_plant("kourtikakis2014")
    return p, perturb.perturb_lumped(p, 2, 0.25).replace(name=p.name)


def _fastest_sampled_pole(d, Ts):
    Ad, Bd = zoh(d.A, d.B, Ts)
    z = np.linalg.eigvals(Ad - Bd @ d.K_discrete[None, :]).astype(complex)
    return float(np.max(np.abs(np.log(z) / Ts)))


def test_max_pole_raises_R_only_where_the_design_is_too_fast():
    from pendubot_control.laws.balance import auto_balance_R

    nominal, fast = _near_singular_top()
    Ts, bound = 1 / 500, 2 * math.pi * 500 / 20
    Q = [1.0, 1.0, 0.5, 0.0]
    for p in (nominal, fast):
        R = auto_balance_R(p, float("nan"))
        x_eq, u_eq = named_equilibrium(p, "top")
        plain = design(p, x_eq, u_eq, method="lqrd", Ts=Ts, Q=Q, R=R)
        capped = design(p, x_eq, u_eq, method="lqrd", Ts=Ts, Q=Q, R=R, max_pole=bound)
        if p is nominal:  # -38.6 rad/s: untouched
            assert _fastest_sampled_pole(plain, Ts) < bound
            np.testing.assert_array_equal(capped.K_discrete, plain.K_discrete)
            continue
        assert _fastest_sampled_pole(plain, Ts) > 1.5 * bound
        # the least R that meets the bound: within it, and not far below it
        assert 0.9 * bound < _fastest_sampled_pole(capped, Ts) <= bound
        assert capped.R[0, 0] > 2 * R
        Ad, Bd = zoh(capped.A, capped.B, Ts)
        assert np.max(np.abs(np.linalg.eigvals(Ad - Bd @ capped.K_discrete[None, :]))) < 1


def test_max_pole_below_the_mirror_of_the_unstable_pole_takes_the_slowest_design():
    # the open loop's unstable pole is at +62 rad/s: no R brings the loop under 30 rad/s;
    # the design goes as far as R can (toward -62) and stays stable
    _, p = _near_singular_top()
    x_eq, u_eq = named_equilibrium(p, "top")
    unstable = float(np.max(np.linalg.eigvals(design(p, x_eq, u_eq, method="lqr").A).real))
    d = design(p, x_eq, u_eq, method="lqrd", Ts=1 / 500, Q=[1, 1, 0.5, 0], R=144.0,
               max_pole=30.0)
    fastest = _fastest_sampled_pole(d, 1 / 500)
    assert unstable < fastest < 1.1 * unstable


def test_the_sampling_ratio_halves_the_balance_roughness_on_a_near_singular_rig():
    """Balancing the near-singular rig (the model exact, 500 Hz, quantised encoders) with the
    default balance_sampling_ratio against 0 (off): the torque's roughness std(du) after
    the first 2 s, mean over four starts."""
    from pendubot_control import PendubotController, closed_loop
    from pendubot_control.parameters import ControllerConfig

    _, p = _near_singular_top()

    def roughness(extra):
        cfg = {"rate": 500.0, "target": "top", "start_mode": "balance", "model_adapt": False}
        cfg.update(extra)
        ctl = PendubotController(p, ControllerConfig.for_plant("kourtikakis2014", cfg))
        out = []
        for s in range(4):
            rng = np.random.default_rng(s)
            ctl.reset()
            r = closed_loop.run(p, ctl, x0=(math.pi + rng.normal(0, 0.03),
                                            rng.normal(0, 0.03), 0.0, 0.0), T=5.0, seed=s)
            assert not r["diverged"]
            t, u = np.asarray(r["t"]), np.asarray(r["u"])
            out.append(np.std(np.diff(u[t > 2.0])))
        return float(np.mean(out))

    off, on = roughness({"balance_sampling_ratio": 0.0}), roughness({})
    assert on < 0.75 * off, (on, off)


def test_bounded_R_from_a_nearby_hint_takes_two_or_three_designs():
    # a slewing setpoint designs each new grid point inside the control loop: from the
    # neighbour's R the bound costs two designs, not a dozen, and lands on the same R
    from pendubot_control.design import _design, bounded_R

    _, p = _near_singular_top()
    x_eq, u_eq = named_equilibrium(p, "top")
    d0 = design(p, x_eq, u_eq, method="lqrd", Ts=1 / 500, Q=[1, 1, 0.5, 0], R=144.0)
    bound = 2 * math.pi * 500 / 20
    calls = []

    def at(r):
        calls.append(r)
        return _design(d0.A, d0.B, x_eq, u_eq, "lqrd", 1 / 500, [1, 1, 0.5, 0], r, None, True)

    least = float(bounded_R(at, 144.0, bound).R[0, 0])
    assert len(calls) > 8
    for hint, most in ((least * 1.01, 2), (least * 1.08, 3), (least * 0.97, 3),
                       (least * 10.0, 30), (least / 3.0, 30)):
        calls.clear()
        d = bounded_R(at, 144.0, bound, hint=hint)
        assert len(calls) <= most, (hint, len(calls))
        assert _fastest_sampled_pole(d, 1 / 500) <= bound
        # the least R within a hint step (from a hint) or the bisection's 1 %
        assert least / 1.02 < float(d.R[0, 0]) < least * 1.06, (hint, float(d.R[0, 0]), least)
