"""The balance's observer and friction handling (pure): the velocity estimate on quantised
angles, the compensation of the model's shoulder friction, the disturbance estimate, the
friction-aware gain design over a friction range, and friction the model lacks (the
robustness bench's 'friction x2') on the seed rigs."""
import math
import random

import numpy as np
import pytest

from pendubot_model import Integrator, equilibrium, load_plant, quantise
from pendubot_control import PendubotController, closed_loop
from pendubot_control.design import design, friction_margin
from pendubot_control.estimator import KalmanVelocity
from pendubot_control.laws.balance import auto_balance_R
from pendubot_control.parameters import ControllerConfig

# the estimator before its noise model fitted the encoder (one acceleration std throughout)
PREVIOUS = {"accel_noise": 10.0}


def _velocity_error_std(plant, amplitude: float, **kw):
    """Std of the velocity error (per joint) of a KalmanVelocity on the quantised samples of
    the arm swinging freely about hanging (u = 0) from (amplitude, -amplitude)."""
    integ = Integrator(plant)
    h = 0.0002
    n = round(plant.sample_period / h)
    kf = KalmanVelocity(plant, **kw)
    x = (amplitude, -amplitude, 0.0, 0.0)
    err = []
    for k in range(int(3.0 / h)):
        if k % n == 0:
            t = k * h
            q = [quantise(x[j], plant.counts_per_rev[j]) for j in range(2)]
            _, dq = kf.update(t, q, 0.0)
            if t > 1.0:
                err.append((dq[0] - x[2], dq[1] - x[3]))
        x = integ.step(x, 0.0, h)
    return np.std(np.array(err), axis=0)


@pytest.mark.parametrize("rig", ["block1996_energy", "quanser_mck"])
def test_observer_velocity_noise_lower_on_small_motion(rig):
    """Motion of a balance's size (0.05 rad, u = 0, the model exact): the default noise
    model's velocity error is at most 1/2 of the plain noise model's (kalman_accel_noise 10,
    kalman_model_error 0) on both joints
    (measured 2.7-5.2 x lower at 200 Hz). In a large swing the relative model error trusts
    the samples more (there it is up to 2 x noisier: the price of following a swing-up on a
    model 25 % off)."""
    p = load_plant(rig)
    cfg = ControllerConfig.for_plant(rig)
    new = _velocity_error_std(p, 0.05, accel_noise=cfg.kalman_accel_noise,
                              model_error=cfg.kalman_model_error,
                              bias_noise=cfg.kalman_bias_noise)
    old = _velocity_error_std(p, 0.05, **PREVIOUS)
    assert np.all(new < old / 2.0), (new, old)


def test_bias_state_estimates_a_constant_torque():
    """A constant shoulder torque the model lacks: the bias state's D(q) b converges to it
    (within 10 % after 3 s at rest hanging, where the torque holds link 1 off vertical)."""
    p = load_plant("quanser_mck")
    tau = 0.02  # N*m, ~8 % of the gravity torque
    integ = Integrator(p)
    kf = KalmanVelocity(p, accel_noise=1.0, model_error=0.3, bias_noise=3.0)
    x = (0.0, 0.0, 0.0, 0.0)
    h = 0.001
    for k in range(3000):
        if k % 5 == 0:
            q = [quantise(x[j], p.counts_per_rev[j]) for j in range(2)]
            kf.update(k * h, q, 0.0)
        x = integ.step(x, tau, h)
    d1, _ = kf.torque_bias(x[:2])
    assert abs(d1 - tau) < 0.1 * tau, d1


def test_friction_compensation_adds_the_model_shoulder_friction():
    """block1996_friction carries fv, fc: the balance law adds fv1 dq1 + fc1
    tanh(dq1 / friction_compensation_velocity), scaled by friction_compensation."""
    p = load_plant("block1996_friction")
    out = {}
    for c in (0.0, 1.0):
        ctl = PendubotController(p, {"start_mode": "balance", "friction_compensation": c,
                                     "disturbance_compensation": 0.0})
        bal = ctl.parts["balance"]
        out[c] = bal.friction(0.2)
    v_c = ControllerConfig.for_plant("block1996_friction").friction_compensation_velocity
    assert out[0.0] == 0.0
    assert out[1.0] == pytest.approx(p.fv[0] * 0.2 + p.fc[0] * math.tanh(0.2 / v_c))


RIGS = ("block1996_energy", "kourtikakis2014", "quanser_mck")


@pytest.mark.parametrize("rig", RIGS)
def test_friction_aware_design_stable_over_friction_range(rig):
    """An elbow damped by b2 = 0.1 sqrt(theta2 g theta5) (the identified friction in the
    plant file): the gain designed on it (linearised with both joints' viscous terms) keeps
    the slowest closed-loop mode below -1.5 1/s over b2 in [0, 2 x that] at both targets
    (measured -2.0 .. -3.8). At the top the gain designed without it has far less margin
    over the same range on Block's rig and quanser_mck (measured -0.6, -0.7)."""
    p = load_plant(rig)
    b2 = 0.1 * math.sqrt(p.theta[1] * p.gravity * p.theta[4])
    pf = p.replace(fv=(p.fv[0], b2))
    kw = dict(method="lqrd", Ts=0.002, Q=[1.0, 1.0, 0.5, 0.0], R=auto_balance_R(p, math.nan))
    for q1 in (math.pi, 0.0):
        x, ue = equilibrium(p, q1, "up")
        K = design(pf, x, ue, **kw).K_discrete
        assert friction_margin(p, x, K, (0.0, 2 * b2), Ts=0.002) < -1.5
        if q1 == math.pi and rig != "kourtikakis2014":
            K0 = design(p, x, ue, **kw).K_discrete
            assert friction_margin(p, x, K0, (0.0, 2 * b2), Ts=0.002) > -1.0


# the disturbance observer: the bias state and its compensation in balance
DOB = {"kalman_bias_noise": 3.0, "disturbance_compensation": 1.0}


@pytest.mark.parametrize("rig,target,extra,starts,need", [
    ("quanser_mck", "mid", {}, 2, 2),
    ("block1996_energy", "mid", {}, 2, 2),
    # about 9 starts in 10 succeed: asking 8 of 12 fails about 1 run in 600
    ("quanser_mck", "top", DOB, 12, 8),
])
def test_friction_x2_unknown_to_the_model_balances(rig, target, extra, starts, need):
    """Friction twice the bench's reference at both joints, not in the model. Toward mid
    (the cases that fell: the pump stalled short of upright, the energy average outside the
    adaptation's band) the defaults end balanced at the target (within 0.35 rad and
    1 rad/s) from every start. At quanser_mck's top the friction leaves a slow swing near
    the 1 rad/s bound until the balance's fits adopt the shoulder's friction
    (model_adapt_balance, tests/test_model_adaptation.py); the disturbance observer,
    which follows the same torque without a model of it, holds about 9 starts in 10
    (8 of 12 asked)."""
    from pendubot_tools.bench import perturb

    p = load_plant(rig)
    pt = perturb.add_friction(p, 2.0)
    ok = 0
    for seed in range(1, starts + 1):
        rng = random.Random(seed)
        ctl = PendubotController(p, ControllerConfig.for_plant(rig, {"target": target, **extra}))
        x0 = (rng.gauss(0.0, 0.02), rng.gauss(0.0, 0.02), 0.0, 0.0)
        r = closed_loop.run(p, ctl, x0=x0, T=10.0, plant_true=pt)
        ok += perturb.success(r, ctl.setpoint[0])
    assert ok >= need, ok


def test_no_linear_gain_balances_on_both_sides_of_the_elbow_damping_limit():
    """``elbow_damping_limit``: at the top an open-loop pole crosses the elbow's zero
    z = sqrt(th5 g / (th2 + th3)) at one elbow damping b2*, where the mode is uncontrollable
    (PBH); there is none toward mid. The LQR gain designed on the frictionless elbow is
    unstable just above b2*, the one designed at 2 b2* is unstable on the frictionless
    elbow: the Coulomb friction's equivalent damping, which grows without bound as the
    motion shrinks, crosses b2* (docs/controller.md "The passive elbow's friction")."""
    from pendubot_model import elbow_damping_limit, linearize

    p = load_plant("quanser_mck")
    x, ue = equilibrium(p, math.pi, "up")
    b_star = elbow_damping_limit(p, x)
    assert 0.004 < b_star < 0.006, b_star  # 0.0047 N*m*s/rad
    A, B = linearize(p.replace(fv=(p.fv[0], b_star)), x)
    z = math.sqrt(p.theta[4] * p.gravity / (p.theta[1] + p.theta[2]))
    assert np.min(np.abs(np.linalg.eigvals(A) - z)) < 1e-6 * z
    assert np.linalg.svd(np.hstack([A - z * np.eye(4), B]), compute_uv=False)[-1] < 1e-9
    assert math.isinf(elbow_damping_limit(p, equilibrium(p, 0.0, "up")[0]))
    kw = dict(method="lqrd", Ts=0.002, Q=[1.0, 1.0, 0.5, 0.0], R=auto_balance_R(p, math.nan))
    K0 = design(p, x, ue, **kw).K_discrete
    K2 = design(p.replace(fv=(p.fv[0], 2 * b_star)), x, ue, **kw).K_discrete
    assert friction_margin(p, x, K0, (0.0, 0.25 * b_star), Ts=0.002) < -1.0
    assert friction_margin(p, x, K0, (1.1 * b_star, 1.1 * b_star), Ts=0.002, points=1) > 0.0
    assert friction_margin(p, x, K2, (2 * b_star, 10 * b_star), Ts=0.002) < 0.0
    assert friction_margin(p, x, K2, (0.0, 0.0), Ts=0.002, points=1) > 0.0


def _slow_shoulder_swing(r, x_sp, after: float = 6.0, w: float = 40.0) -> float:
    """Largest |q1 - q1_sp| after ``after`` s, averaged over one period of a dither at w rad/s
    (what is left is the slow swing, not the dither's)."""
    t = np.asarray(r["t"])
    e1 = np.remainder(np.asarray(r["x"])[:, 0] - x_sp[0] + math.pi, 2 * math.pi) - math.pi
    n = max(1, int(round(2 * math.pi / w / float(np.median(np.diff(t))))))
    slow = np.convolve(e1, np.ones(n) / n, mode="same")
    return float(np.max(np.abs(slow[(t > after) & (t < t[-1] - 0.2)])))


def test_dither_removes_the_elbow_friction_limit_cycle():
    """quanser_mck's top with friction x2 the model lacks: the elbow's Coulomb friction holds
    the balance without dither in a slow swing of link 1 (measured 0.15-0.17 rad at 6 of 6
    starts). A dither of 0.04 N*m at 40 rad/s shakes the elbow at about 0.8 rad/s, the
    friction averages to a damping below b2*, and the swing is gone: at least 3 of 4 starts
    balance with a slow swing under 0.1 rad, between the two (measured 12 of 12 balanced,
    0.007-0.021 rad at 11 starts, 0.079 at one), acting from the catch on (dither_gate 0;
    the gate: the test below)."""
    from pendubot_tools.bench import perturb

    p = load_plant("quanser_mck")
    pt = perturb.add_friction(p, 2.0)

    def run(seed, extra):
        rng = random.Random(seed)
        ctl = PendubotController(p, ControllerConfig.for_plant("quanser_mck", extra))
        x0 = (rng.gauss(0.0, 0.02), rng.gauss(0.0, 0.02), 0.0, 0.0)
        r = closed_loop.run(p, ctl, x0=x0, T=10.0, plant_true=pt)
        return perturb.success(r, ctl.setpoint[0]), _slow_shoulder_swing(r, ctl.setpoint[0])

    assert run(1, {})[1] > 0.1
    dithered = [run(seed, {"dither_amplitude": 0.04, "dither_frequency": 40.0})
                for seed in range(1, 5)]
    assert sum(ok and swing < 0.1 for ok, swing in dithered) >= 3, dithered


def test_the_dither_gate_shakes_only_a_balance_in_the_friction_cycle():
    """quanser_mck, dither 0.04 N*m gated at 0.2 rad/s, the elbow's RMS speed over
    1 s from 2 s after the catch (0.06-0.08 in a nominal balance, 0.45-0.54 in the cycle of
    friction x2). On the plant file the gate stays shut and every input is the one without
    dither; with friction x2 it opens and the slow swing is gone by 8 s, at 3 or more of
    4 starts (measured 4)."""
    from pendubot_tools.bench import perturb

    p = load_plant("quanser_mck")

    def run(seed, extra, plant_true=None, T=6.0):
        rng = random.Random(seed)
        cfg = {"dither_amplitude": 0.04, "dither_gate": 0.2}
        cfg.update(extra)
        ctl = PendubotController(p, ControllerConfig.for_plant("quanser_mck", cfg))
        x0 = (rng.gauss(0.0, 0.02), rng.gauss(0.0, 0.02), 0.0, 0.0)
        r = closed_loop.run(p, ctl, x0=x0, T=T, plant_true=plant_true)
        return ctl, r

    ctl, r = run(1, {})
    assert r["mode"][-1] == "balance" and not ctl.parts["balance"].dithering
    _, r0 = run(1, {"dither_amplitude": 0.0})
    assert np.array_equal(r["u"], r0["u"])

    pt = perturb.add_friction(p, 2.0)
    out = []
    for seed in range(1, 5):
        ctl, r = run(seed, {}, pt, T=10.0)
        out.append((ctl.parts["balance"].dithering, perturb.success(r, ctl.setpoint[0]),
                    _slow_shoulder_swing(r, ctl.setpoint[0], after=8.0)))
    assert sum(d and ok and swing < 0.1 for d, ok, swing in out) >= 3, out
