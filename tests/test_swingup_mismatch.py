"""The energy swing-up's guards against a model that is not the plant (swingup.py:
energy_brake, energy_adapt, energy_stall_boost, energy_whirl, energy_held_angle), on their
own and in the robustness bench's closed loop (graph timing, the controller on the NOMINAL
model, deterministic seeds)."""
import math

import pytest

from pendubot_tools.bench import robustness as rb
from pendubot_control.swingup import EnergySwingup
from pendubot_model import energy_top, load_plant


def _sw(**kw):
    p = load_plant("block1996_energy")
    sw = EnergySwingup(p, 60.0, 8.0, 0.0, pump=400.0, margin=0.003, **kw)
    sw.q1f = math.pi  # the state machine sets the setpoint's q1
    return p, sw


def test_brake_removes_energy_whatever_the_model():
    p, sw = _sw(brake=0.5)
    E_top = energy_top(p)
    x = (math.pi, 0.3, 4.0, -2.0)        # link 1 spinning forward
    u, _ = sw(0.0, x, 1.6 * E_top, E_top)
    assert u < 0 and u == pytest.approx(-p.u_max)   # dE/dt = u q1' < 0 for the true plant
    u, _ = sw(0.01, (math.pi, 0.3, -1.0, 0.0), 1.3 * E_top, E_top)
    assert u == pytest.approx(0.5 * p.u_max)         # still braking (hysteresis: > 1.25)
    assert sw.braking
    sw(0.02, (math.pi, 0.3, -1.0, 0.0), 1.2 * E_top, E_top)
    assert not sw.braking                            # under E_sp + brake / 2: pumping again
    _, off = _sw()
    assert not math.isfinite(off.brake)


def test_a_whirling_link_2_is_pumped_down_with_the_total_at_its_target():
    # link 1 1 rad off the top and moving (not held), link 2 spinning past the bottom: the
    # total energy is handed in as its own target, so the total's pump rests; with
    # energy_whirl its link-2 energy (2.4 x upright) is pumped down instead, and a slower
    # link 2 (0.6 x upright) leaves the law as it was
    from pendubot_control.swingup import link2_energy, pfl_terms
    from pendubot_model import scalar_params, total

    p, on = _sw(whirl=1.5)
    _, off = _sw()
    k = scalar_params(p)
    E2_up = 2.0 * k[4]
    q1, dq1 = math.pi - 1.0, 2.0
    for w2, whirls in ((20.0, True), (10.0, False)):
        x = (q1, 0.3 - q1, dq1, w2 - dq1)
        assert (link2_energy(k, x) > 1.5 * E2_up) is whirls
        E = total(p, x)
        u_on, _ = on(0.0, x, E, E)
        u_off, _ = off(0.0, x, E, E)
        if not whirls:
            assert u_on == u_off
            continue
        # u = d_bar q1'' + h: the whirl's share of q1'' and what it does to link 2's energy
        # on a still elbow, dE2/dt = -theta3 cos q2 q1'' w2 (module docstring)
        dv = (u_on - u_off) / pfl_terms(on.k, x)[0]
        assert abs(dv) > 10.0                       # rad/s^2: the pump at work, not rounding
        assert -on.k[2] * math.cos(x[1]) * dv * w2 < 0.0


def test_adaptation_raises_the_target_at_a_short_apex_and_lowers_it_on_a_fast_pass():
    p, sw = _sw(adapt=1.0)
    E_top = energy_top(p)
    g5 = p.gravity * p.theta[4]
    # the pump has settled at the target: E steady at E_sp
    for k in range(40):
        sw(0.01 * k, (math.pi, -0.4, 0.0, 0.5), E_top, E_top)
    assert sw.offset == 0.0
    # link 2 stops (its absolute velocity changes sign) 0.2 rad short of upright
    sw(0.40, (math.pi, -0.2, 0.0, 0.01), E_top, E_top)
    sw(0.41, (math.pi, -0.2, 0.0, -0.01), E_top, E_top)
    assert sw.offset == pytest.approx(g5 * (1 - math.cos(0.2)))
    raised = sw.offset
    # an uncaught pass through upright at 3 rad/s: the kinetic energy above the margin's
    sw.reset()
    for k in range(40):
        sw(0.01 * k, (math.pi, -0.4, 0.0, 0.5), E_top, E_top)
    sw(0.40, (math.pi, -0.01, 0.0, 3.0), E_top, E_top)
    sw(0.41, (math.pi, 0.02, 0.0, 3.0), E_top, E_top)
    excess = 0.5 * p.theta[1] * 9.0 - 0.003 * E_top
    assert sw.offset == pytest.approx(-min(excess, EnergySwingup.ADAPT_STEP * E_top))
    assert raised > 0 > sw.offset
    # with link 1 swinging (not at the setpoint), an apex says nothing about the target
    sw.reset()
    for k in range(40):
        sw(0.01 * k, (math.pi, -0.4, 0.0, 0.5), E_top, E_top)
    sw(0.40, (math.pi + 0.5, -0.2, 0.0, 0.01), E_top, E_top)
    sw(0.41, (math.pi + 0.5, -0.2, 0.0, -0.01), E_top, E_top)
    assert sw.offset == 0.0


def test_stall_boost_grows_after_a_second_of_deficit_and_decays():
    p, sw = _sw(stall_boost=1.0)
    E_top = energy_top(p)
    # link 1 0.5 rad off the setpoint: the pump regulates the E given (held at the setpoint
    # it would regulate the state's link-2 energy instead)
    x = (math.pi + 0.5, -2.0, 0.0, 1.0)
    for k in range(100):                  # 1 s at 0.8 E_top: not yet
        sw(0.01 * k, x, 0.8 * E_top, E_top)
    assert sw.boost == 1.0
    for k in range(100, 200):             # one more second: boost ~ 2
        sw(0.01 * k, x, 0.8 * E_top, E_top)
    assert 1.8 < sw.boost < 2.1
    for k in range(200, 300):             # at the target: back to 1 at twice the rate
        sw(0.01 * k, x, E_top, E_top)
    assert sw.boost == 1.0


def test_each_uncaught_pass_aims_the_next_one_slower():
    p, sw = _sw(adapt=1.0)
    E_top = energy_top(p)
    offsets = []
    for n in range(3):
        # link 2 whirling one way with E settled at the target (offset included): a pass
        # through upright at 2 rad/s, then round through hanging (not a pass) and back
        E = E_top + sw.offset
        for k in range(40):
            sw(n + 0.01 * k, (math.pi, -0.4, 0.0, 0.5), E, E_top)
        for k, q2 in enumerate((-0.01, 0.02, 3.0, -3.0)):
            sw(n + 0.4 + 0.01 * k, (math.pi, q2, 0.0, 2.0), E, E_top)
        offsets.append(sw.offset)
    assert sw.pass_margin == pytest.approx(0.003 * 0.5 ** 3)
    steps = [offsets[0]] + [b - a for a, b in zip(offsets, offsets[1:])]
    ke = 0.5 * p.theta[1] * 4.0
    for i, st in enumerate(steps):   # the pass's kinetic energy above a halving margin
        assert st == pytest.approx(-min(ke - 0.003 * 0.5 ** i * E_top,
                                        EnergySwingup.ADAPT_STEP * E_top))
    sw.reset()
    assert sw.pass_margin == 0.003


def test_stall_boost_also_grows_when_the_energy_stays_over_its_target():
    p, sw = _sw(stall_boost=1.0)
    E_top = energy_top(p)
    x = (math.pi + 0.5, -2.0, 0.0, 1.0)   # link 1 off the setpoint: the E given is regulated
    for k in range(200):                  # 3 % over for 2 s, no progress: boost ~ 2
        sw(0.01 * k, x, 1.03 * E_top, E_top)
    assert 1.8 < sw.boost < 2.1
    # coming down: once 1 % of E_top closer (progress) the boost stops growing, and inside
    # the 2 % excess band it holds (it decays only within 1 %)
    for k in range(200, 228):
        sw(0.01 * k, x, (1.03 - 0.0005 * (k - 200)) * E_top, E_top)
    b = sw.boost
    assert 2.0 < b < 2.4
    for k in range(228, 300):
        sw(0.01 * k, x, 1.016 * E_top, E_top)
    assert sw.boost == b
    # and a climb that keeps going is never boosted
    _, sw2 = _sw(stall_boost=1.0)
    for k in range(300):
        sw2(0.01 * k, x, min(0.9, 0.003 * k) * E_top, E_top)
    assert sw2.boost == 1.0


def _run(rig, criterion, level, **cfg):
    # the guards on their own: without the online re-identification (model_adapt), which
    # wins most of these points by itself (tests/test_model_adaptation.py)
    base = {"rate": 500.0, "model_adapt": False}
    base.update(cfg)
    res = rb.run_point((rig, "top", criterion, level, 0, 10.0, base))
    assert res["error"] is None, res["error"]
    return res["success"]


def _wins(rig, criterion, level, runs, **cfg):
    """Successes over the point's first `runs` seeds, the guards on their own as in _run:
    one chaotic run's outcome flips with the last bits of the arithmetic (another CPU)."""
    base = {"rate": 500.0, "model_adapt": False}
    base.update(cfg)
    out = [rb.run_point((rig, "top", criterion, level, i, 10.0, base)) for i in range(runs)]
    assert all(r["error"] is None for r in out), out
    return sum(r["success"] for r in out)


def test_brake_saves_a_swing_up_the_pump_would_spin_away():
    # block1996_energy with theta2 -25 %: without the brake the pump drives link 1 into a
    # spin that gains energy without bound (no seed is caught); with it ~60 % of the seeds
    # are, the threshold well below that
    assert _wins("block1996_energy", "theta2", -0.25, 8) >= 2
    assert _wins("block1996_energy", "theta2", -0.25, 4, energy_brake=0.0) <= 1


def test_braking_from_40_percent_over_gets_a_whirl_out():
    """block1996_energy with theta3 +25 %, as the robustness sweep runs it: a first swing
    that overshoots can leave link 2 whirling round while link 1 wanders, the energy swinging
    +-50 % about its target, so never 50 % over it. The rig's overlay brakes from 40 % over
    (energy_brake 0.4). The seeds are those of the sweep's first 48 at which braking from
    50 % fails on the machine these figures were taken on (AMD EPYC); 6 of the 8 pass with
    the overlay's brake there. On other arithmetic they are ordinary seeds, which pass at
    46 of 48 with it (40 of 48 without)."""
    seeds = (3, 11, 19, 22, 26, 39, 41, 45)
    out = [rb.run_point(("block1996_energy", "top", "theta3", 0.25, i, 10.0, {}))
           for i in seeds]
    assert all(r["error"] is None for r in out), out
    assert sum(r["success"] for r in out) >= 5


def test_a_whirl_the_total_energy_hides_is_pumped_out():
    """block1996_energy, theta +-12.5/25 %, as the robustness sweep runs it (the re-identified
    model adopted within 2 s): after an overshooting first swing the total energy can sit at
    its target with link 2 whirling round and a saturated link 1 wandering, for the rest of
    the run. These are the runs of the sweep's first 48 seeds that fail without
    energy_whirl on the machine these figures were taken on (AMD EPYC); 13 of the 15 pass
    with it there. On other arithmetic they are ordinary runs, which pass at about 99 %."""
    runs = (("theta1", -0.25, 7), ("theta1", -0.125, 0), ("theta2", -0.125, 46),
            ("theta2", 0.25, 2), ("theta2", 0.25, 5), ("theta2", 0.25, 8), ("theta2", 0.25, 12),
            ("theta3", -0.25, 7), ("theta3", -0.25, 17), ("theta3", -0.25, 21),
            ("theta3", -0.25, 32), ("theta3", -0.125, 3), ("theta3", -0.125, 21),
            ("theta3", -0.125, 35), ("theta5", 0.125, 0))
    out = [rb.run_point(("block1996_energy", "top", c, lv, i, 10.0, {})) for c, lv, i in runs]
    assert all(r["error"] is None for r in out), out
    assert sum(r["success"] for r in out) >= 10


def test_held_angle_decides_where_the_pump_regulates_link_2s_energy():
    # link 1 0.35 rad past the top and still, link 2 short of upright: with the default
    # 0.3 rad it is not held and the total's pump rests at the total's target; with 0.4 the
    # pump regulates the energy with link 1 at rest at the setpoint, which is below that
    # target by the potential link 1 would gain there
    from pendubot_model import total

    p, d = _sw()
    _, wide = _sw(held_angle=0.4)
    x = (math.pi + 0.35, 0.4, 0.2, 3.0)
    E = total(p, x)
    assert d(0.0, x, E, E)[0] != wide(0.0, x, E, E)[0]
    x = (math.pi + 0.25, 0.4, 0.2, 3.0)                # held by both
    E = total(p, x)
    assert d(0.0, x, E, E)[0] == wide(0.0, x, E, E)[0]


def test_a_wider_held_angle_helps_the_near_singular_rig():
    """kourtikakis2014 with theta3 +25 % (det D at the top 3.1e-7 against 3.55e-6): link 1
    answers link 2's swing by 0.3-0.4 rad at its apexes, and with the default 0.3 rad "held"
    the pump leaves link 2's energy and the target stops adapting there. These are the runs
    of the sweep's first 96 seeds at that point that fail with 0.3 on the machine these
    figures were taken on (AMD EPYC); 5 of the 9 pass with the rig's overlay (0.4) there,
    7-9 with x0 moved by 1e-9..1e-3 relative. On other arithmetic they are ordinary runs,
    which pass at about 95 %."""
    seeds = (22, 41, 44, 60, 61, 66, 71, 82, 83)
    out = [rb.run_point(("kourtikakis2014", "top", "theta3", 0.25, i, 10.0, {})) for i in seeds]
    assert all(r["error"] is None for r in out), out
    assert sum(r["success"] for r in out) >= 3


def test_adaptation_finds_the_energy_a_mismatched_model_misses():
    # theta5 +25 %: the model's upright energy is below the plant's, so at E = the target
    # link 2's apexes stop short of upright; those apexes raise the target (by 0.21 of
    # 10.4 J in 2 s) and the arm is caught at 2.4 s, never without. (theta5 -25 %, link 2
    # passing too fast, the rig's energy_kp 80 catches without the adaptation.)
    assert _run("block1996_energy", "theta5", 0.25)
    assert not _run("block1996_energy", "theta5", 0.25, energy_adapt=0.0)


@pytest.mark.parametrize("seed,x0", [(0, (0.0188, -0.0279)), (2, (0.0468, -0.0133)),
                                     (3, (0.0019, 0.025))])
def test_held_at_the_top_the_pump_regulates_link_2s_energy(seed, x0):
    # Block's rig with theta2 25 % low, the controller designed on that very plant: with the
    # pump on the total energy link 2 passes upright at ~5 rad/s, pass after pass (E at its
    # target, link 1's wobble and the coupling term in it), and these starts are not caught
    # in 10 s; on link 2's own energy they are
    from pendubot_tools.bench import perturb
    from pendubot_control import closed_loop
    from pendubot_control.parameters import ControllerConfig
    from pendubot_control import PendubotController

    rig = "block1996_energy"
    true = perturb.perturb_lumped(load_plant(rig), 1, -0.25).replace(name=rig)
    c = PendubotController(true, ControllerConfig.for_plant(rig, {"rate": 500.0}))
    r = closed_loop.run(true, c, x0=(x0[0], x0[1], 0.0, 0.0), T=6.0, seed=seed)
    ts = closed_loop.settled_time(r, c.setpoint[0])
    assert ts is not None and ts < 5.0 and r["mode"][-1] == "balance"


def test_mid_pump_stall_boost_grows_only_on_a_lasting_shortfall():
    # the mid pump's boost watches link 2's energy averaged over STALL_TAU: link 1 held
    # under mid, link 2 swinging 6 % short of upright for 3 s after the shot -> boosted;
    # the same swing at its target -> never; energy_stall_boost 0 -> never
    from pendubot_control.swingup import PFLSwingup, link2_energy
    from pendubot_model import scalar_params

    p = load_plant("kourtikakis2014")
    k = scalar_params(p)
    E2_sp = 2.0 * k[4]

    def swing(level, rate):
        pf = PFLSwingup(p, "mid", 32.0, 4.85, pump=150.0, stall_boost=rate)
        pf.start(0.0, (0.0, 0.0, 0.0, 0.0), 0.0)
        t_pump = 2 * math.pi / pf.w + pf.PUMP_AFTER
        # link 2's angle for an apex at this energy, then a state at that apex
        a = math.acos(1.0 - level * E2_sp / k[4])
        for n in range(1500):
            t = t_pump + 0.002 * n
            x = (0.0, a if n % 2 else -a, 0.0, 0.0)
            assert link2_energy(k, x) == pytest.approx(level * E2_sp)
            pf(t, x)
        return pf.stall.value

    assert swing(0.94, 1.0) > 2.0
    assert swing(1.0, 1.0) == 1.0
    assert swing(0.94, 0.0) == 1.0


def test_mid_pump_stall_boost_swings_up_a_light_link_2():
    # kourtikakis2014 with theta2 -25 % toward mid (model adaptation on, the default): the
    # fit is right within 1 % after 1 s, but link 2's energy then sat 5-7 % short of
    # upright for 8 s (pump 50, no boost: neither start caught)
    for run in (0, 1):
        res = rb.run_point(("kourtikakis2014", "mid", "theta2", -0.25, run, 10.0,
                            {"rate": 500.0}))
        assert res["error"] is None and res["success"], res


def test_held_at_the_top_the_stall_boost_watches_link_2s_shortfall():
    # Block's rig with twice the reference friction: link 1 held at the top, link 2 11 %
    # short of upright for 8 s = 2.2 % of E_top, inside the total energy's 3 % band (and
    # outside the adaptation's 2 %): on link 2's own scale the boost sees it
    from pendubot_control.swingup import link2_energy

    p, sw = _sw(stall_boost=1.0)
    E_top = energy_top(p)
    d = math.acos(2.0 * 0.89 - 1.0)           # link 2's apex at 89 % of its upright energy
    for n in range(300):                      # 3 s of apexes, link 1 still at pi
        x = (math.pi, d if n % 2 else -d, 0.0, 0.0)
        E = 2.0 * sw.k[3] + link2_energy(sw.k, x)   # the arm's energy, link 1 at rest up
        assert 0.02 < (E_top - E) / E_top < 0.03
        sw(0.01 * n, x, E, E_top)
    assert sw.boost > 1.5
