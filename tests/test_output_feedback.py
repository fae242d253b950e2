"""Balancing by output feedback from the joint positions (seed 002, Lanari & Oriolo,
sec. 3.1.2; pendubot_control.output_feedback): observability from q and from q1 alone on
the up branch of the equilibrium manifold (item 5), the non-minimum phase P(s) = q1/u at
the up configurations and the compensator that still stabilises it, the observers' and the
compensator's placement, and each method catching and balancing on the seed rigs in the
pure loop of docs/library.md (encoder-quantised positions).

The pure-loop tests ask for a fraction of several starts, well below what was measured: a
swing-up flips with the last bits of floating point near the edge of its band."""
import math

import numpy as np
import pytest

from pendubot_model import Integrator, equilibrium, linearize, load_plant, named_equilibrium
from pendubot_control import PendubotController
from pendubot_control import output_feedback as of
from pendubot_control.design import design, zoh
from pendubot_control.laws.balance import auto_balance_R
from pendubot_control.parameters import ControllerConfig

RIGS = ("block1996_energy", "block1996_minimization", "block1996_solid", "block1996_friction",
        "kourtikakis2014", "kourtikakis2014_physical", "quanser_mck")
SEED_RIGS = ("block1996_energy", "kourtikakis2014", "quanser_mck")
MARGIN = 0.35  # setpoint_margin: the setpoints the controller accepts
# the observability margin (scale-free, in [0, 1]) below which a pair counts as
# unobservable; on the plant files' up branch the least is 0.58 from q and 0.45 from q1,
# asserted above WELL_OBSERVABLE
OBSERVABLE = 1e-3
WELL_OBSERVABLE = 0.1


def _up_branch(plant, n=61):
    """Linearisations on the up branch (q1 + q2 = pi) at the setpoints the controller
    accepts (q2 at least MARGIN from +-pi/2)."""
    for q1 in np.linspace(-math.pi, math.pi, n):
        x_eq, u_eq = equilibrium(plant, q1, "up")
        if abs(abs(math.remainder(x_eq[1], 2 * math.pi)) - math.pi / 2) < MARGIN:
            continue
        yield q1, linearize(plant, x_eq)


@pytest.mark.parametrize("rig", RIGS)
def test_observable_from_q_and_from_q1_on_the_up_branch(rig):
    """Seed 002 sec. 2.2: observable from y = q (C = [I 0]); and from q1 alone, which the
    compensator needs: no pole-zero cancellation in P(s) at any accepted up setpoint."""
    p = load_plant(rig)
    worst_q = worst_q1 = 1.0
    for _q1, (A, _B) in _up_branch(p):
        worst_q = min(worst_q, of.observability(A, of.C_Q))
        worst_q1 = min(worst_q1, of.observability(A, of.C_Q1))
    assert worst_q > WELL_OBSERVABLE, (rig, worst_q)
    assert worst_q1 > WELL_OBSERVABLE, (rig, worst_q1)


def test_the_observability_test_can_fail():
    """The same test on pairs that are not observable: link 2 decoupled from link 1
    (theta3 = theta5 = 0 in the linearisation) seen through q1 alone, and the elbow's
    velocity alone at a conservative equilibrium where only q1's mode shows (C A^k keeps a
    direction out)."""
    p = load_plant("block1996_energy")
    x_eq, _ = named_equilibrium(p, "top")
    A, _ = linearize(p, x_eq)
    A_dec = A.copy()
    A_dec[2, 1] = A_dec[2, 3] = A_dec[3, 0] = A_dec[3, 2] = 0.0  # no coupling either way
    assert of.observability(A_dec, of.C_Q1) < OBSERVABLE
    assert of.observability(A_dec, of.C_Q) > OBSERVABLE
    assert of.observability(A, np.zeros((1, 4))) == 0.0


@pytest.mark.parametrize("rig", SEED_RIGS)
@pytest.mark.parametrize("at", ("top", "mid"))
def test_rhp_zero_at_the_up_configurations_and_the_compensator_stabilises(rig, at):
    """Seed 002: at q1 + q2 = pi, H_e,22 = -a5, so P(s) = (M22 s^2 + H22) / ... has the
    real zeros +-sqrt(a5 / M22) = +-sqrt(g theta5 / theta2) (frictionless), one in the right
    half plane: non-minimum phase. The open loop is unstable too. The compensator of the 7
    poles still places them (continuous: roots of a D + b N; sampled: the loop that runs)."""
    p = load_plant(rig).replace(fv=(0.0, 0.0))
    x_eq, u_eq = named_equilibrium(p, at)
    Ts = 0.002
    d = design(p, x_eq, u_eq, method="lqrd", Ts=Ts, Q=[1, 1, 0.5, 0],
               R=auto_balance_R(p, math.nan))
    num, den = of.q1_transfer(d.A, d.B)
    z = of.rhp_zero(num)
    assert z is not None and z == pytest.approx(math.sqrt(p.gravity * p.theta[4] / p.theta[1]),
                                                rel=1e-6)
    assert np.roots(den).real.max() > 0.5            # unstable open loop
    cl = of.sampled_poles(*zoh(d.A, d.B, Ts), d.K_discrete, Ts)
    poles, reg, _ = of.compensator_poles(cl, 2.0)
    c = of.Compensator(d.A, d.B, poles, Ts, reg)
    ch = np.polyadd(np.polymul(c.a_s, den), np.polymul(c.b_s, num))
    assert np.sort_complex(np.roots(ch)) == pytest.approx(np.sort_complex(poles), rel=1e-5)
    assert np.sort_complex(c.sampled) == pytest.approx(np.sort_complex(poles), rel=1e-5)
    assert c.sampled.real.max() < 0
    # on the regulator's subspace the compensator applies the LQR's own gain
    assert c.K_eff == pytest.approx(d.K_discrete, rel=1e-6)
    # it is unstable itself: one real unstable pole of P lies beyond its real RHP zero, an
    # odd number, so no stable compensator stabilises P (parity interlacing)
    assert np.roots(c.a_s).real.max() > 0


@pytest.mark.parametrize("rig", SEED_RIGS)
@pytest.mark.parametrize("dt", (0.0008, 0.002, 0.005))
def test_observer_error_poles_are_placed(rig, dt):
    p = load_plant(rig)
    x_eq, u_eq = named_equilibrium(p, "top")
    d = design(p, x_eq, u_eq, method="lqrd", Ts=0.002, Q=[1, 1, 0.5, 0],
               R=auto_balance_R(p, math.nan))
    od = of.OutputFeedback(3.0).build(d.A, d.B, d.K_discrete, 0.002)
    cl = of.sampled_poles(*zoh(d.A, d.B, 0.002), d.K_discrete, 0.002)
    assert np.sort_complex(od.observer.poles["luenberger"]) == pytest.approx(
        np.sort_complex(3.0 * cl))
    for kind, n in (("luenberger", 4), ("reduced", 2)):
        want = np.sort_complex(np.exp(od.observer.poles[kind] * dt))
        got = np.sort_complex(od.observer.error_poles(kind, dt))
        assert len(got) == n
        assert got == pytest.approx(want, abs=1e-7)


def test_explicit_poles_and_refusals():
    p = load_plant("kourtikakis2014")
    ctl = PendubotController(p, {"estimator": "luenberger", "rate": 500.0})
    ctl.update({"observer_poles_real": [-40, -40, -60, -80], "observer_poles_imag": [5, -5, 0, 0]})
    od = ctl.built.sched.output_at(math.pi, "up")
    assert sorted(od.observer.poles["luenberger"].real) == [-80, -60, -40, -40]
    assert sorted(od.observer.poles["reduced"].real) == [-80, -60]  # the fastest two
    with pytest.raises(ValueError, match="conjugate pairs"):
        ctl.update({"observer_poles_imag": [5, 5, 0, 0]})
    assert ctl.config.observer_poles_imag == [5.0, -5.0, 0.0, 0.0]  # the old value holds
    ctl.update({"balance_method": "compensator"})
    with pytest.raises(ValueError, match="compensator_poles"):
        ctl.update({"compensator_poles_real": [-5.0] * 6 + [-1e-3], "compensator_poles_imag": [0.0] * 6 + [1.0]})
    assert ctl.config.balance_method == "compensator" and not any(ctl.config.compensator_poles_real)


RATE = 500.0
STARTS = [(0.0, 0.0), (0.01, 0.0), (-0.01, 0.0), (0.0, 0.01), (0.02, 0.0), (-0.02, 0.01)]


def _loop(rig, values, x0, T=6.0):
    """docs/library.md's loop with the rig's samples (encoder-quantised, every
    plant.sample_period: 200 Hz on Block's rig and quanser_mck, held between) at the
    controller's 500 Hz: balanced at T? (No transport: the compensator's delay is 0, the
    seed's third order.)"""
    p = load_plant(rig)
    cfg = {"input_delay": 0.0, "measurement_delay": 0.0, "rate": RATE, "compensator_delay": 0.0}
    cfg.update(values)
    ctl = PendubotController(p, ControllerConfig.for_plant(rig, cfg))
    sim, Ts = Integrator(p), 1.0 / RATE
    every = max(1, int(round(p.sample_period / Ts)))
    r1, r2 = (2 * math.pi / c for c in p.counts_per_rev)
    x, t = (x0[0], x0[1], 0.0, 0.0), 0.0
    for k in range(int(round(T * RATE))):
        if k % every == 0:
            sample = (t, (round(x[0] / r1) * r1, round(x[1] / r2) * r2))
        r = ctl.step(sample[0], sample[1], t_now=t)
        for _ in range(2):
            x = sim.step(x, r.u, Ts / 2)
        t += Ts
    xs = ctl.setpoint[0]
    return (ctl.mode == "balance" and abs(math.remainder(x[0] - xs[0], 2 * math.pi)) < 0.05
            and abs(math.remainder(x[1] - xs[1], 2 * math.pi)) < 0.05
            and abs(x[2]) < 0.5 and abs(x[3]) < 0.5)


# measured (6 starts each): every observer case 6 of 6; the compensator 6 of 6 on
# kourtikakis2014 toward mid, 4 of 6 at its top, and 0 of 6 on the 200 Hz rigs: there its
# catches fall (docs/controller.md 'Output feedback'; the balance itself holds, next test)
OTHER_RIGS = tuple(r for r in RIGS if r not in SEED_RIGS)  # measured 6 of 6 each, both targets
CASES = ([(rig, t, {"estimator": e}, 5) for rig in SEED_RIGS for t in ("top", "mid")
          for e in ("luenberger", "reduced")]
         + [(rig, t, {"estimator": e}, 5) for rig in OTHER_RIGS
            for t, e in (("top", "luenberger"), ("mid", "reduced"))]
         + [("kourtikakis2014", "mid", {"balance_method": "compensator"}, 5),
            ("kourtikakis2014", "top", {"balance_method": "compensator"}, 3)])


@pytest.mark.parametrize("rig,target,values,least", CASES)
def test_catches_and_balances_in_the_pure_loop(rig, target, values, least):
    won = sum(_loop(rig, dict(values, target=target), x0) for x0 in STARTS)
    assert won >= least, (rig, target, values, won)


@pytest.mark.parametrize("rig", SEED_RIGS)
@pytest.mark.parametrize("target", ("top", "mid"))
def test_compensator_holds_the_balance_with_the_graphs_timing(rig, target):
    """From q1 alone, designed with the loop's delay (compensator_delay 3.5 ms), in the
    graph-timed loop (closed_loop.run: the rig's samples, 1.5 ms transport each way,
    quantised): entered in balance a few hundredths of a rad off the setpoint, it settles
    there (measured: every start on every seed rig; Block's rig with the encoder's
    quantisation in the input, docs/controller.md)."""
    from pendubot_control import closed_loop

    p = load_plant(rig)
    held = 0
    offsets = ((0.03, -0.03), (-0.02, 0.03), (0.0, 0.02))
    for i, (d1, d2) in enumerate(offsets):
        ctl = PendubotController(p, ControllerConfig.for_plant(
            rig, {"balance_method": "compensator", "start_mode": "balance", "target": target}))
        xs = ctl.setpoint[0]
        res = closed_loop.run(p, ctl, x0=(xs[0] + d1, xs[1] + d2, 0.0, 0.0), T=3.0, seed=i)
        held += (res["mode"][-1] == "balance"
                 and closed_loop.settled_time(res, xs, tol_dq=1.0, hold=0.5) is not None)
    assert held >= len(offsets) - 1, (rig, target, held)


def test_an_explicit_gain_along_a_slew_designs_its_output_feedback_once_per_grid_point():
    """balance_K given: the output feedback at the setpoint is designed exactly there, and a
    slew's (``prime``) at the grid points, so that the steps of the slew design nothing and
    the designs stay one per grid point, not one per step's q1."""
    from pendubot_control.scheduling import GainScheduler
    p = load_plant("block1996_energy")
    K = GainScheduler(p, method="dlqr", Ts=0.002, R=auto_balance_R(p, math.nan)).gain_at(
        math.pi, "up")
    s = GainScheduler(p, Ts=0.002, K_explicit=K, output=of.OutputFeedback())
    assert s.gain_at(math.pi, "up") == K
    exact = s.output_at(math.pi, "up")
    assert exact is s.output_at(math.pi, "up") and len(s.outputs()) == 1
    s.prime(math.pi, math.pi + 0.1, "up")
    made = len(s.outputs())
    assert made == 12   # the exact one and the 11 grid points 3.14 .. 3.24
    for k in range(1, 500):   # the steps of the slew: nothing new
        s.output_at(math.pi + 0.1 * k / 500, "up")
    assert len(s.outputs()) == made
