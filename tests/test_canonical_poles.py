"""Canonical pole placements (seed 002, 3.1.1): ``balance_method`` butterworth and bessel.

The poles of the normalised 4th-order prototype (-3 dB at 1 rad/s) scaled to
``balance_bandwidth`` and placed by Ackermann's formula; nan = the LQR design's natural
frequency |p1 p2 p3 p4|^(1/4) at each setpoint. The gain scheduler designs them at every
setpoint as it does the LQR."""
import math

import numpy as np
import pytest

from pendubot_model import equilibrium, linearize, load_plant
from pendubot_control import PendubotController, closed_loop
from pendubot_control.design import canonical_poles, design, loop_poles, lqr_bandwidth
from pendubot_control.parameters import ControllerConfig
from pendubot_control.scheduling import GainScheduler

RIGS = ["block1996_energy", "block1996_friction", "block1996_minimization", "block1996_solid",
        "quanser_mck", "kourtikakis2014"]
METHODS = ["butterworth", "bessel"]


def _gain_response(poles, w):
    """|H(j w)| of the all-pole H(s) = prod(-p) / prod(s - p) (unit gain at s = 0)."""
    return abs(np.prod(-poles) / np.prod(1j * w - poles))


@pytest.mark.parametrize("kind", METHODS)
def test_prototype_poles_are_the_minus_3_db_prototype_scaled(kind):
    w = 7.0
    p = canonical_poles(kind, w)
    assert len(p) == 4 and np.all(p.real < 0)
    np.testing.assert_allclose(np.sort_complex(p), np.sort_complex(np.conj(p)))
    assert _gain_response(p, w) == pytest.approx(1 / math.sqrt(2), rel=1e-6)
    np.testing.assert_allclose(canonical_poles(kind, 2 * w), 2 * p)
    if kind == "butterworth":  # on the circle of radius w, 22.5 + 45 k degrees off the axis
        np.testing.assert_allclose(np.abs(p), w)
        ang = np.sort(np.degrees(np.abs(np.angle(-p))))
        np.testing.assert_allclose(ang, [22.5, 22.5, 67.5, 67.5])
    else:  # Bessel: real parts spread, the poles farther out than the Butterworth's
        assert np.all(np.abs(p) > w)


@pytest.mark.parametrize("kind", METHODS)
@pytest.mark.parametrize("rig", RIGS)
def test_ackermann_places_the_prototype_at_the_scheduler_setpoints(rig, kind):
    """At the top, mid and setpoints off them on both branches: the continuous closed loop
    A - B K has exactly the prototype's poles at the automatic bandwidth, which is the
    LQR design's natural frequency there."""
    plant = load_plant(rig)
    Ts = 1 / 500.0
    for q1, branch in [(math.pi, "up"), (0.0, "up"), (math.pi - 0.3, "up"), (0.25, "up"),
                       (0.0, "down"), (0.4, "down")]:
        x, u = equilibrium(plant, q1, branch)
        lqr = design(plant, x, u, "lqrd", Ts, Q=[1, 1, 0.5, 0])
        w = lqr_bandwidth(lqr)
        assert w == pytest.approx(float(np.prod(np.abs(loop_poles(lqr))) ** 0.25))
        d = design(plant, x, u, kind, Ts, Q=[1, 1, 0.5, 0])
        np.testing.assert_allclose(np.sort_complex(d.closed_loop_poles()),
                                   np.sort_complex(canonical_poles(kind, w)), rtol=1e-6)
        sched = GainScheduler(plant, method=kind, Ts=Ts, Q=[1, 1, 0.5, 0])
        np.testing.assert_allclose(sched.gain_at(q1, branch), d.K_discrete)
        # and a given bandwidth is the one placed
        d5 = design(plant, x, u, kind, Ts, bandwidth=5.0 * w)
        np.testing.assert_allclose(np.sort_complex(d5.closed_loop_poles()),
                                   np.sort_complex(canonical_poles(kind, 5.0 * w)), rtol=1e-6)
        # the sampled loop of the gain used is stable too
        assert np.all(loop_poles(d).real < 0)


def test_automatic_bandwidth_on_block_is_7_4_rad_s_and_equal_at_top_and_mid():
    plant = load_plant("block1996_energy")
    ws = []
    for q1 in (math.pi, 0.0):
        x, u = equilibrium(plant, q1, "up")
        ws.append(lqr_bandwidth(design(plant, x, u, "lqrd", 1 / 500.0, Q=[1, 1, 0.5, 0])))
    assert ws[0] == pytest.approx(7.39, abs=0.01) and ws[1] == pytest.approx(ws[0], rel=1e-3)


def test_bandwidth_is_validated():
    plant = load_plant("block1996_energy")
    x, u = equilibrium(plant, math.pi, "up")
    with pytest.raises(ValueError, match="bandwidth"):
        design(plant, x, u, "bessel", 0.002, bandwidth=-1.0)
    with pytest.raises(ValueError, match="balance_bandwidth"):
        ControllerConfig({"balance_bandwidth": 0.0})
    ctl = PendubotController(plant, {"balance_method": "butterworth", "balance_bandwidth": 12.0})
    # the gain in use is the sampled (average-gain) one: its continuous loop is near the
    # placed circle of 12 rad/s
    A, B = linearize(plant, x)
    cl = np.linalg.eigvals(A - B @ np.asarray(ctl.setpoint_gain).reshape(1, -1))
    np.testing.assert_allclose(np.abs(cl), 12.0, rtol=0.05)


STARTS = [(0.0, 0.0), (0.01, 0.0), (-0.01, 0.01), (0.0, -0.02)]


@pytest.mark.parametrize("target", ["top", "mid"])
@pytest.mark.parametrize("kind", METHODS)
@pytest.mark.parametrize("rig", RIGS)
def test_canonical_gain_catches_and_balances(rig, kind, target):
    """The energy swing-up hands over through the catch test to the canonical gain, which
    holds the arm: 4 starts with the graph's scheduling jitter, in balance at 6 s within
    0.1 rad of the setpoint over the last second at all of them but at most one (measured:
    all; block1996_friction's top with butterworth keeps the elbow friction's limit cycle,
    inside 0.1 rad)."""
    plant = load_plant(rig)
    held = 0
    for seed, x0 in enumerate(STARTS):
        ctl = PendubotController(plant, ControllerConfig.for_plant(
            rig, {"balance_method": kind, "target": target}))
        res = closed_loop.run(plant, ctl, x0=(*x0, 0.0, 0.0), T=6.0, jitter=0.0005, seed=seed)
        xs = ctl.setpoint[0]
        last = res["t"] > res["t"][-1] - 1.0
        e = np.abs(np.remainder(res["x"][last, :2] - np.asarray(xs[:2]) + np.pi, 2 * np.pi)
                   - np.pi)
        held += res["mode"][-1] == "balance" and float(e.max()) < 0.1
    assert held >= 3, (rig, kind, target, held)
