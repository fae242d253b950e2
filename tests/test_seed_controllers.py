"""The seeds' own controllers on their own rigs, in the pure loop a new user writes
(docs/library.md): pendubot_model's RK4 at 1 ms, the controller at 500 Hz on the positions,
input_delay and measurement_delay 0, from hanging at rest or a few encoder counts off it.

* Block's collocated PFL swing-up (seed 000, 5.3-5.9; ``swingup_method: pfl``) with the
  thesis gains (Kp 150, Kd 21.7 toward top; Kp 32, Kd 4.85 and q1d = 1.4 sin 5t toward mid)
  on block1996_energy. The swing-up is an open-loop shot: link 1 follows the trajectory
  exactly (q1'' = v), and what link 2 keeps once link 1 has settled is fixed by the gains,
  the trajectory and the torque limit. The thesis step alone leaves 0.90 E_top on this rig
  (link 2 gets 53 % of its upright energy), so it never reaches the top; Block tuned his shot
  on his rig, and added the negative kick. ``pfl_aim`` does that tuning on the model.

* Ordaz-Oliver et al.'s sub-optimal law (seed 003, eq. 13-14; ``start_mode: suboptimal``)
  with the paper's simulation gains (Q = diag(8, 11.5, 5, 5), R = 2.5, kE = 49.8) and its
  experiment gains (Q = diag(6.87, 7.8, 4.5, 5.2), R = 2, kE = 12.5) on quanser_mck, with the
  paper's +-9.5 N*m saturation. The law is implemented as derived (suboptimal.py); these
  tests record that, on the published parameters, it cannot do what the paper reports; and
  that the nearest law (``suboptimal_variant: nearest``: r11 to the sampling bound, kE per
  E_top, a P-bar whose k(x) keeps its sign, the linear term's torque and power limited)
  does, with either gain set.

A swing-up shot flips with the last bits of floating point near the edge of its band, so
each test asks for a fraction of several starts, well below what was measured.
"""
import math

import pytest

from pendubot_model import Integrator, energy_top, load_plant
from pendubot_control import PendubotController
from pendubot_control.parameters import ControllerConfig
from pendubot_control.swingup import PFLSwingup, shot_energy

RATE = 500.0
# hanging at rest and a few encoder counts (1.5 mrad) to a few hundredths of a rad off it
STARTS = [(0.0, 0.0), (0.01, 0.0), (-0.01, 0.0), (0.0, 0.01), (0.0, -0.01), (0.02, 0.0),
          (-0.02, 0.01), (0.01, -0.02)]


def _loop(rig, values, x0, T):
    """The library doc's loop: (balanced at the setpoint at T, time of the catch)."""
    p = load_plant(rig)
    cfg = {"input_delay": 0.0, "measurement_delay": 0.0, "rate": RATE}
    cfg.update(values)
    ctl = PendubotController(p, ControllerConfig.for_plant(rig, cfg))
    sim, Ts = Integrator(p), 1.0 / RATE
    x, t, caught = (x0[0], x0[1], 0.0, 0.0), 0.0, None
    for _ in range(int(round(T * RATE))):
        r = ctl.step(t, (x[0], x[1]))
        if caught is None and r.mode in ("balance",):
            caught = t
        for _ in range(2):
            x = sim.step(x, r.u, Ts / 2)
        t += Ts
    xs = ctl.setpoint[0]
    near = (abs(math.remainder(x[0] - xs[0], 2 * math.pi)) < 0.05
            and abs(math.remainder(x[1] - xs[1], 2 * math.pi)) < 0.05
            and abs(x[2]) < 0.5 and abs(x[3]) < 0.5)
    return near and ctl.mode == values.get("start_mode", "balance"), caught


def test_thesis_step_alone_leaves_too_little_energy():
    """The cause: the thesis step q1d = pi with Kp 150, Kd 21.7, no kick, leaves the arm
    with 0.905 E_top at the 10 V limit (0.85 unsaturated), whatever the estimator or rate:
    link 2 swings below upright for good."""
    p = load_plant("block1996_energy")
    E = shot_energy(p, PFLSwingup(p, "top", 150.0, 21.7), math.pi, RATE, 1.0) / energy_top(p)
    assert 0.88 < E < 0.93, E
    free = p.replace(u_max=1e6)
    E_free = shot_energy(free, PFLSwingup(free, "top", 150.0, 21.7), math.pi, RATE, 1.0)
    assert 0.83 < E_free / energy_top(p) < 0.87
    won = sum(_loop("block1996_energy", {"swingup_method": "pfl", "pfl_aim": False,
                                         "kick_duration": 0.0}, x0, 3.0)[0]
              for x0 in STARTS[:3])
    assert won == 0


def test_aimed_kick_is_small_and_short():
    """pfl_aim solves the kick's amplitude for the default 0.4 s so that the shot leaves
    E_top (measured 2.47 V of the 10 V DAC: "a small open loop step", ch. 5)."""
    p = load_plant("block1996_energy")
    ctl = PendubotController(p, ControllerConfig.for_plant(
        "block1996_energy", {"swingup_method": "pfl", "input_delay": 0.0}))
    pfl = ctl.parts["pfl"].pfl
    assert pfl.kick_duration == 0.4 and 2.0 < pfl.kick_amplitude < 3.0
    E = shot_energy(p, pfl, math.pi, RATE, 1.0) / energy_top(p)
    assert E == pytest.approx(1.0, abs=1e-3)


def test_pfl_top_swings_up_and_catches():
    """Thesis gains, the aimed kick, then the step: caught at 0.90-0.91 s and balanced from
    all 8 starts when measured."""
    out = [_loop("block1996_energy", {"swingup_method": "pfl"}, x0, 4.0) for x0 in STARTS]
    assert sum(ok for ok, _ in out) >= 6, out
    assert all(c < 1.5 for ok, c in out if ok), out


def test_pfl_mid_swings_up_and_catches():
    """The thesis mid sine, its amplitude aimed (1.4 -> 1.418 rad), with the cost-to-go
    catch: balanced from 6 of these 8 starts when measured (caught at 1.8 s, once at 3.3 s; the thesis's
    trajectory lasting 2 pi / 5 = 1.26 s)."""
    out = [_loop("block1996_energy", {"swingup_method": "pfl", "target": "mid",
                                      "catch_window_mid": "lqr"}, x0, 6.0) for x0 in STARTS]
    assert sum(ok for ok, _ in out) >= 4, out


SUB_SIM = {"suboptimal_Q": [8.0, 11.5, 5.0, 5.0], "suboptimal_R": 2.5, "suboptimal_kE": 49.8}
SUB_EXP = {"suboptimal_Q": [6.87, 7.8, 4.5, 5.2], "suboptimal_R": 2.0, "suboptimal_kE": 12.5}


def _sub_loop(gains, x0, T, rate):
    """The same loop in mode suboptimal at ``rate`` (RK4 at <= 1 ms): (held at the top at T,
    the energy at T / E_top)."""
    from pendubot_model import total_scalar

    p = load_plant("quanser_mck")
    cfg = {"input_delay": 0.0, "measurement_delay": 0.0, "rate": rate,
           "start_mode": "suboptimal"}
    cfg.update(gains)
    ctl = PendubotController(p, ControllerConfig.for_plant("quanser_mck", cfg))
    sim, Ts = Integrator(p), 1.0 / rate
    n = max(1, math.ceil(Ts / 1e-3 - 1e-9))
    x, t = tuple(x0), 0.0
    for _ in range(int(round(T * rate))):
        u = ctl.step(t, (x[0], x[1])).u
        for _ in range(n):
            x = sim.step(x, u, Ts / n)
        t += Ts
    held = (abs(math.remainder(x[0] - math.pi, 2 * math.pi)) < 0.05
            and abs(math.remainder(x[1], 2 * math.pi)) < 0.05
            and abs(x[2]) < 0.5 and abs(x[3]) < 0.5)
    return held, total_scalar(p, x) / energy_top(p)


@pytest.mark.parametrize("gains", [SUB_SIM, SUB_EXP], ids=["simulation", "experiment"])
def test_suboptimal_riccati_gain_is_too_fast_for_500_hz(gains):
    """Near the top (13) is the LQR u = -R^-1 B' P x (Proposition 2.1). On quanser_mck the
    input is cheap (B ~ 1/det D, det D = 1.6e-6), and the paper's Q, R put a closed-loop pole
    at -1853 rad/s (simulation gains; -2079 experiment): |p| Ts = 3.7 at 500 Hz, beyond the
    2 a zero-order hold allows, so the sampled loop is unstable at the equilibrium itself
    and falls from 0.01 rad off the top; at 2 kHz it holds."""
    import numpy as np

    from pendubot_model import linearize
    from pendubot_control.design import zoh
    from pendubot_control.suboptimal import SubOptimal

    p = load_plant("quanser_mck")
    sub = SubOptimal(p, (math.pi, 0.0, 0.0, 0.0), 0.0, gains["suboptimal_Q"],
                     gains["suboptimal_R"], gains["suboptimal_kE"])
    A, B = (np.asarray(m, float) for m in linearize(p, np.array([math.pi, 0, 0, 0]), 0.0)[:2])
    K = sub.K_lqr.reshape(1, 4)
    assert min(np.linalg.eigvals(A - B @ K).real) < -1500.0
    for rate, stable in ((500.0, False), (2000.0, True)):
        Ad, Bd = zoh(A, B.reshape(4, 1), 1.0 / rate)
        assert (max(abs(np.linalg.eigvals(Ad - Bd @ K))) < 1.0) == stable
    assert not _sub_loop(gains, (math.pi - 0.01, 0.01, 0.0, 0.0), 1.0, 500.0)[0]
    assert _sub_loop(gains, (math.pi - 0.01, 0.01, 0.0, 0.0), 1.0, 2000.0)[0]


@pytest.mark.parametrize("gains", [SUB_SIM, SUB_EXP], ids=["simulation", "experiment"])
def test_suboptimal_does_not_swing_up_on_published_parameters(gains):
    """Even where its balance holds (2 kHz), the law does not swing quanser_mck up within
    the paper's 6 s: its input is saturated at +-9.5 N*m (53 x the gravity torque a4 g)
    nearly all the time, and the arm whirls with 8-28 E_top at 6 s when measured (none of
    these starts, nor of 8 starts at 500 Hz over 20 s, nor at 20 kHz, got to the top)."""
    out = [_sub_loop(gains, (d, 0.0, 0.0, 0.0), 6.0, 2000.0) for d in (0.0, 0.01)]
    assert not any(held for held, _ in out), out
    assert all(E > 2.0 for _, E in out), out


# The nearest law (suboptimal_variant: nearest, docs/controller.md "The nearest law"): the
# paper's two gain sets transformed by one rule; the experiment set's energy gain kE / r11 is
# a quarter of the simulation set's.
NEAREST = {"start_mode": "suboptimal", "suboptimal_variant": "nearest"}


@pytest.mark.parametrize("gains", [SUB_SIM, SUB_EXP], ids=["simulation", "experiment"])
def test_nearest_suboptimal_is_the_lqr_at_the_top_within_the_sampling_bound(gains):
    """r11 raised to the balance's bound (fastest pole <= 2 pi 500 / 20 rad/s; 2.5 -> 352,
    2 -> 355); the P-bar of (14) gives the LQR gain at the top (Proposition 2.1) and, for
    q1, q2, dq1, that gain scaled by g2(x) / g2(x_eq) > 0 elsewhere."""
    import numpy as np

    from pendubot_control.suboptimal import SubOptimal

    p = load_plant("quanser_mck")
    top = (math.pi, 0.0, 0.0, 0.0)
    args = (p, top, 0.0, gains["suboptimal_Q"], gains["suboptimal_R"], gains["suboptimal_kE"])
    sub = SubOptimal(*args, variant="nearest", max_pole=2 * math.pi * RATE / 20)
    paper = SubOptimal(*args)
    assert 100 * paper.r < sub.r < 200 * paper.r
    from pendubot_model import linearize

    A, B = (np.asarray(m, float) for m in linearize(p, np.array(top), 0.0)[:2])
    poles = np.linalg.eigvals(A - B.reshape(4, 1) @ sub.K_lqr.reshape(1, 4))
    assert max(abs(poles)) <= 2 * math.pi * RATE / 20 * 1.001
    assert np.allclose(sub.gains(top), sub.K_lqr, rtol=1e-9)
    assert np.allclose(paper.gains(top), paper.K_lqr, rtol=1e-9)
    th1, th2, th3 = p.theta[:3]
    g2 = [-(th2 + th3 * math.cos(q2)) / (th1 * th2 - (th3 * math.cos(q2)) ** 2)
          for q2 in (0.0, 1.0, math.pi)]
    for q2, g in zip((1.0, math.pi), g2[1:]):
        k = sub.gains((math.pi, q2, 0.0, 0.0))
        assert np.allclose(k[:3], np.asarray(sub.K_lqr[:3]) * g / g2[0], rtol=1e-9)
        # the Riccati P's (14) changes sign there (k11 from -59 to +1500 ... +28000)
        assert paper.gains((math.pi, q2, 0.0, 0.0))[0] > 0 > paper.K_lqr[0]
    # the linear term's power is limited to 19 kE / r11 W (suboptimal_power_limit),
    # its torque to (a4 + a5) g where link 1 is slow
    lim = SubOptimal(*args, variant="nearest", max_pole=2 * math.pi * RATE / 20, power_limit=19.0)
    P = 19.0 * lim.kE / lim.r
    for x, bound in (((1.0, 0.5, 20.0, -5.0), P / 20.0), ((1.0, 0.5, 0.0, 0.0), lim.limit)):
        u_E = -lim.kE * (lim.energy(x) - lim.E_sp) / (lim.r * lim.E_sp) * x[2]
        assert abs(lim(x) - u_E) == pytest.approx(bound, rel=1e-9)


def _time_to_top(gains, x0, T):
    """The library doc's loop (RK4 at 1 ms, the controller at 500 Hz on the positions,
    input_delay and measurement_delay 0) in mode suboptimal, nearest law: the time from which
    the arm stays within 0.05 rad and 0.5 rad/s of the top up to T, or None."""
    p = load_plant("quanser_mck")
    cfg = {"input_delay": 0.0, "measurement_delay": 0.0, "rate": RATE}
    cfg.update(NEAREST, **gains)
    ctl = PendubotController(p, ControllerConfig.for_plant("quanser_mck", cfg))
    sim, Ts = Integrator(p), 1.0 / RATE
    x, t, since = (x0[0], x0[1], 0.0, 0.0), 0.0, None
    for _ in range(int(round(T * RATE))):
        u = ctl.step(t, (x[0], x[1])).u
        for _ in range(2):
            x = sim.step(x, u, Ts / 2)
        t += Ts
        near = (abs(math.remainder(x[0] - math.pi, 2 * math.pi)) < 0.05
                and abs(math.remainder(x[1], 2 * math.pi)) < 0.05
                and abs(x[2]) < 0.5 and abs(x[3]) < 0.5)
        since = (since if since is not None else t) if near else None
    return since


def test_nearest_suboptimal_without_the_power_limit_whirls_with_the_experiment_gains():
    """The cause: the linear term's dq1 feedback is positive (k13 < 0), and saturated at
    +-L it puts in up to L |dq1|, which the energy term (kE / r11 E_top = 0.035 N*m*s with
    the experiment gains) removes only at |E~| / E_top = L / (0.035 |dq1|): the arm whirls
    at 1.43-1.57 E_top at 6 and 10 s when measured, and none of these starts is held."""
    g = dict(SUB_EXP, suboptimal_variant="nearest", suboptimal_power_limit=float("nan"))
    out = [_sub_loop(g, (x0[0], x0[1], 0.0, 0.0), 6.0, RATE) for x0 in STARTS[:3]]
    assert not any(held for held, _ in out), out
    assert all(E > 1.25 for _, E in out), out


@pytest.mark.parametrize("gains,by_6,by_10", [(SUB_SIM, 6, 7), (SUB_EXP, 5, 6)],
                         ids=["simulation", "experiment"])
def test_nearest_suboptimal_swings_up_within_6_s(gains, by_6, by_10):
    """From hanging and 7 starts up to 0.02 rad off, the nearest law (the paper's +-9.5 N*m
    saturation, the default limits) reaches the top and stays. Measured: simulation gains
    8 of 8 at 2.3-5.5 s (20 of 20 at 2.3-5.5 s with 12 more starts up to 0.03 rad off);
    experiment gains 8 of 8 at 3.8-6.6 s (7 within 6 s; 20 of 20 at 3.3-9.7 s, 16 within
    6 s), the paper's 3-6 s."""
    out = [_time_to_top(gains, x0, 10.0) for x0 in STARTS]
    assert sum(t is not None and t <= 6.0 for t in out) >= by_6, out
    assert sum(t is not None for t in out) >= by_10, out
