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
    """pfl_aim solves the kick's amplitude for the default 0.24 s so that the shot leaves
    E_top (measured 4.04 V of the 10 V DAC: "a small open loop step", ch. 5)."""
    p = load_plant("block1996_energy")
    ctl = PendubotController(p, ControllerConfig.for_plant(
        "block1996_energy", {"swingup_method": "pfl", "input_delay": 0.0}))
    pfl = ctl.parts["pfl"].pfl
    assert pfl.kick_duration == 0.24 and 3.0 < pfl.kick_amplitude < 5.0
    E = shot_energy(p, pfl, math.pi, RATE, 1.0) / energy_top(p)
    assert E == pytest.approx(1.0, abs=1e-3)


def test_pfl_top_swings_up_and_catches():
    """Thesis gains, the aimed kick, then the step: caught at 0.77-0.79 s and balanced from
    all 8 starts (and from 10 of 10 more offsets up to 0.03 rad) when measured."""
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
