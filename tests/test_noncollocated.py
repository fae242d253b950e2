"""Swing-up by non-collocated partial feedback linearisation (seed 002, 2.3.2, eq. 6;
``swingup_method: noncollocated``), in the pure loop with the graph's timing.

Seed 002 writes M(q) = [[a1 + 2 a2 c2, a3 + a2 c2], [a3 + a2 c2, a3]] with a1 = I1 + m1 d1^2
+ I2 + m2 (l1^2 + d2^2), a2 = m2 l1 d2, a3 = I2 + m2 d2^2 (d_i its centre-of-mass distance,
our lc_i); the project's D(q) (Block eq. 3.5, docs/conventions.md) has theta1 = m1 lc1^2 +
m2 l1^2 + I1, theta2 = m2 lc2^2 + I2, theta3 = m2 l1 lc2. So a2 = theta3, a3 = theta2 and
the seed's strong inertial coupling a3 > a2 is theta2 > theta3 in the project's thetas.

A chaotic swing-up flips with the last bit of floating point near the edge of its band, so
every claim is a fraction over several starts and jitter seeds, well below what was measured.
"""
import math

import numpy as np
import pytest

from pendubot_model import Integrator, forward_dynamics, load_plant, scalar_params
from pendubot_model.params import Plant
from pendubot_control import PendubotController, closed_loop
from pendubot_control.parameters import ControllerConfig
from pendubot_control.swingup import noncollocated_input

STRONG = ["block1996_energy", "block1996_friction", "block1996_minimization",
          "block1996_solid", "quanser_mck"]
STARTS = [(0.0, 0.0), (0.01, 0.0), (-0.01, 0.01), (0.0, -0.02), (0.02, 0.0), (-0.02, -0.01),
          (0.005, 0.005), (-0.015, 0.0)]
# after a fall from balance or a reset while moving: anywhere, moving
MOVING = [(0.5, 1.0, 2.0, -3.0), (2.0, -1.0, 0.0, 0.0), (-1.0, 0.5, -2.0, 1.0),
          (3.0, 1.5, 0.0, 0.0), (1.0, -2.5, 3.0, 3.0), (0.0, 3.0, 0.0, 0.0)]


def test_strong_coupling_is_theta2_above_theta3():
    """The mapping, from the physical parameters both sides define: the seed's a1..a3 by
    its own formulas equal theta1 + theta2, theta3, theta2, and a3 > a2 is the seed's
    I2 > m2 d2 (l1 - d2)."""
    m1, l1, d1, I1, m2, l2, d2, I2 = 0.1, 0.18, 0.09, 3e-4, 0.12, 0.22, 0.11, 5e-4
    p = Plant.from_physical(m1, l1, d1, I1, m2, l2, d2, I2, name="bars", gravity=9.81,
                            u_max=1.0)
    th1, th2, th3, th4, th5 = p.theta
    a1, a2, a3 = I1 + m1 * d1 ** 2 + I2 + m2 * (l1 ** 2 + d2 ** 2), m2 * l1 * d2, I2 + m2 * d2 ** 2
    assert (a1, a2, a3) == pytest.approx((th1 + th2, th3, th2), rel=1e-12)
    assert (a3 > a2) == (th2 > th3) == (I2 > m2 * d2 * (l1 - d2))
    for rig in STRONG:
        q = load_plant(rig)
        assert q.theta[1] > q.theta[2], rig
    k = load_plant("kourtikakis2014")
    assert k.theta[1] < k.theta[2]  # 0.0019 < 0.0024: d12 = 0 at q2 = +-2.48 rad


@pytest.mark.parametrize("rig", ["block1996_energy", "block1996_friction", "quanser_mck"])
def test_eq6_makes_the_elbow_follow_a2(rig):
    """Seed 002 eq. (6) (friction included, as the project's collocated PFL): the model's
    q2'' is a2 exactly, and q1'' = -(h2 + theta2 a2) / d12."""
    p = load_plant(rig)
    k = scalar_params(p)
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = rng.uniform([-4, -3, -8, -8], [4, 3, 8, 8])
        a2 = rng.normal(0, 50)
        u = noncollocated_input(k, x, a2)
        ddq = forward_dynamics(p, x[:2], x[2:], u)
        assert ddq[1] == pytest.approx(a2, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("rig", STRONG)
def test_noncollocated_swings_up_to_the_top_and_catches(rig):
    """From hanging at rest and up to 0.02 rad off, 8 starts with the graph's scheduling
    jitter: in balance at 12 s from at least 7 (measured: all 8, caught at 3.0-9.3 s), each
    catch with link 1 within 0.5 rad of the top (no catch test in the phase ``rise``: on
    its orbit link 1 comes fast, and the lqr region admits it up to 1 rad off)."""
    p = load_plant(rig)
    held, caught, caught_e1 = 0, [], []
    for seed, x0 in enumerate(STARTS):
        ctl = PendubotController(p, ControllerConfig.for_plant(
            rig, {"swingup_method": "noncollocated"}))
        res = closed_loop.run(p, ctl, x0=(*x0, 0.0, 0.0), T=12.0, jitter=0.0005, seed=seed)
        mode = np.asarray(res["mode"])
        i = np.nonzero(mode == "balance")[0]
        if len(i):
            caught.append(float(res["t"][i[0]]))
            caught_e1.append(float(res["x"][i[0], 0]) - math.pi)
        held += mode[-1] == "balance"
    assert held >= 7, (rig, held, caught)
    assert min(caught) > 1.0  # a swing-up: link 1's zero dynamics pumped over swings
    assert all(abs(math.remainder(e, 2 * math.pi)) < 0.55 for e in caught_e1), caught_e1


@pytest.mark.parametrize("rig", ["block1996_energy", "quanser_mck"])
def test_noncollocated_catches_from_a_moving_start(rig):
    """Entered anywhere and moving (a fall from balance, a reset): caught and balanced at
    12 s from at least 5 of 6 (measured: 6 of 6)."""
    p = load_plant(rig)
    held = 0
    for seed, x0 in enumerate(MOVING):
        ctl = PendubotController(p, ControllerConfig.for_plant(
            rig, {"swingup_method": "noncollocated"}))
        res = closed_loop.run(p, ctl, x0=x0, T=12.0, jitter=0.0005, seed=seed)
        held += res["mode"][-1] == "balance"
    assert held >= 5, (rig, held)


def test_noncollocated_pumps_the_zero_dynamics_with_the_elbow_held():
    """How it swings: the elbow stays within the offset A (+ the PD's lag) of q2 = 0 while
    link 1 swings up along its zero dynamics, and Ez reaches its homoclinic value 2 G."""
    p = load_plant("block1996_energy")
    ctl = PendubotController(p, ControllerConfig.for_plant(
        "block1996_energy", {"swingup_method": "noncollocated", "model_adapt": False}))
    law = ctl.parts["noncollocated"]
    sim, Ts, x, t = Integrator(p), 1 / 500.0, (0.0, 0.0, 0.0, 0.0), 0.0
    q2_max, Ez_max, phases = 0.0, 0.0, set()
    while ctl.mode == "swingup" and t < 10.0:
        r = ctl.step(t, (x[0], x[1]), t_now=t)
        phases.add(r.phase)
        for _ in range(2):
            x = sim.step(x, r.u, Ts / 2)
        t += Ts
        q2_max = max(q2_max, abs(math.remainder(x[1], 2 * math.pi)))
        Ez_max = max(Ez_max, law.zero_dynamics_energy(x) / (2 * law.G))
    assert ctl.mode == "balance", t
    assert {"kick", "swing", "rise"} <= phases
    assert q2_max < law.A + 0.15, q2_max
    assert 0.95 < Ez_max < 1.15, Ez_max


def test_refused_without_strong_coupling_and_toward_mid():
    """kourtikakis2014 (theta2 < theta3): refused at start-up and as a live change, the old
    method staying in force, each with the reason; toward mid on any rig likewise."""
    k = load_plant("kourtikakis2014")
    with pytest.raises(ValueError, match="strong inertial coupling theta2 > theta3"):
        PendubotController(k, {"swingup_method": "noncollocated"})
    ctl = PendubotController(k, {})
    with pytest.raises(ValueError, match="theta2 = 0.0019 <= theta3 = 0.0024"):
        ctl.target({"swingup_method": "noncollocated"})  # the node's on-set check
    with pytest.raises(ValueError, match="theta2 = 0.0019 <= theta3 = 0.0024"):
        ctl.update({"swingup_method": "noncollocated"})
    assert ctl.config.swingup_method == "energy"
    b = load_plant("block1996_energy")
    with pytest.raises(ValueError, match="toward the top only"):
        PendubotController(b, {"swingup_method": "noncollocated", "target": "mid"})
    ctl = PendubotController(b, {"swingup_method": "noncollocated"})
    with pytest.raises(ValueError, match="toward the top only"):
        ctl.target({"target": "mid"})
    with pytest.raises(ValueError, match="toward the top only"):
        ctl.update({"target": "mid"})
    assert ctl.config.target == "top"
