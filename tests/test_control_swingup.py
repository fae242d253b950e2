"""Regression tests of the control quality: pure closed-loop simulations with the ROS
graph's timing (closed_loop.run: RK4 at <= 1 ms, quantised samples at the plant's sample period,
the controller stepping as the node does (pendubot_control.trigger), 1.5 ms transport each
way, ZOH, positions only, delay-compensated estimate)."""
import math

import pytest

from pendubot_model import load_plant, quantise
from pendubot_control import closed_loop
from pendubot_control.parameters import ControllerConfig
from pendubot_control import PendubotController


def _swing(rig, rate=500.0, target="top", T=5.0, plant_true=None, **extra):
    p = load_plant(rig)
    extra.update({"rate": rate, "target": target})
    c = PendubotController(p, ControllerConfig.for_plant(rig, extra))
    r = closed_loop.run(p, c, T=T, plant_true=plant_true)
    return p, c, r


RIGS = ("block1996_energy", "kourtikakis2014", "quanser_mck")


@pytest.mark.parametrize("rate", [200.0, 500.0, 1250.0])
@pytest.mark.parametrize("rig", RIGS)
def test_top_swingup_graph_timing(rig, rate):
    """Every rig with its overlay (as pendubot up passes it), every tested rate."""
    p, c, r = _swing(rig, rate=rate)
    ts = closed_loop.settled_time(r, c.setpoint[0])
    assert ts is not None and ts < 5.0
    assert r["mode"][-1] == "balance"
    assert max(abs(u) for u in r["u"]) <= p.u_max


@pytest.mark.parametrize("rate", [200.0, 500.0, 1250.0])
def test_block_mid_graph_timing(rate):
    p, c, r = _swing("block1996_energy", rate=rate, target="mid")
    ts = closed_loop.settled_time(r, c.setpoint[0])
    assert ts is not None and ts < 5.0 and r["mode"][-1] == "balance"


@pytest.mark.parametrize("rig", RIGS)
def test_top_with_20ms_measurement_delay(rig):
    """A 20 ms delay the stamps do not show, known to the controller (measurement_delay):
    the estimate is predicted over it with the model and the applied-input history."""
    p2 = load_plant(rig)
    c2 = PendubotController(p2, ControllerConfig.for_plant(rig, {"measurement_delay": 0.02}))
    r = closed_loop.run(p2, c2, T=6.0, extra_delay=0.02)
    ts = closed_loop.settled_time(r, c2.setpoint[0], tol_q=0.1)
    assert ts is not None and ts < 5.0 and r["mode"][-1] == "balance"


@pytest.mark.parametrize("rig", ["quanser_mck", "kourtikakis2014"])
def test_20ms_delay_uncompensated_fails(rig):
    """The same 20 ms with delay_compensation off: these two rigs never settle (the
    compensation, not the swing-up, is what copes with the delay)."""
    p = load_plant(rig)
    c = PendubotController(p, ControllerConfig.for_plant(rig, {
        "measurement_delay": 0.02, "delay_compensation": False}))
    r = closed_loop.run(p, c, T=6.0, extra_delay=0.02)
    assert closed_loop.settled_time(r, c.setpoint[0], tol_q=0.1) is None


@pytest.mark.parametrize("index", [3, 4])
def test_block_top_with_25pc_mismatch(index):
    """theta4 / theta5 of the simulated plant 25 % low, the controller on the nominal model."""
    p = load_plant("block1996_energy")
    th = list(p.theta)
    th[index] *= 0.75
    c = PendubotController(p, ControllerConfig.for_plant("block1996_energy"))
    r = closed_loop.run(p, c, T=6.0, plant_true=p.replace(theta=tuple(th)))
    ts = closed_loop.settled_time(r, c.setpoint[0], tol_q=0.1)
    assert ts is not None and ts < 5.0 and r["mode"][-1] == "balance"


def test_repeated_sample_is_predicted_not_refiltered():
    """No new joint_states since the last step (same stamp): the estimate is predicted with
    the model over the real elapsed time (not a dt = 0 filter step)."""
    p = load_plant("block1996_energy")
    c = PendubotController(p, {"start_mode": "idle", "input_delay": 0.0})
    c.step(0.0, (2.0, 0.0))
    c.step(0.005, (2.0, 0.0))
    r1 = c.step(0.005, (2.0, 0.0), t_now=0.005)
    r2 = c.step(0.005, (2.0, 0.0), t_now=0.025)
    # gravity accelerates link 1 (q1 = 2 rad) back down: the prediction moves
    assert r2.x_hat[2] < r1.x_hat[2] - 0.1
    assert r2.x_hat != r1.x_hat


def test_restepped_sample_prediction_goes_on_from_the_last_one():
    """Samples slower than the rate: each re-step continues the last prediction instead of
    integrating again from the sample; the result is the from-the-sample prediction (RK4
    steps split differently: agreement to 1e-9, not bitwise)."""
    from pendubot_control.estimator import predict

    p = load_plant("block1996_energy")
    c = PendubotController(p, {"start_mode": "balance", "input_delay": 0.0015})
    c.step(0.0, (math.pi + 0.05, -0.05))
    c.step(0.005, (math.pi + 0.05, -0.05))
    x_sample = c.observer._x_meas
    for t_now in (0.007, 0.009, 0.011, 0.013):
        r = c.step(0.005, (math.pi + 0.05, -0.05), t_now=t_now)
        assert c.observer._pred[1] == pytest.approx(t_now + 0.0015)
    full = predict(c._integ, x_sample, 0.005, 0.013 + 0.0015, c.observer.hist,
                   c.config.prediction_step)
    assert max(abs(a - b) for a, b in zip(r.x_hat, full)) < 1e-9
    # a new sample starts again from the sample
    c.step(0.010, (math.pi + 0.04, -0.04), t_now=0.0152)
    assert c.observer._pred[0] == 0.010


def test_input_history_segments():
    from pendubot_control.estimator import InputHistory

    h = InputHistory()
    h.push(0.0, 1.0)
    h.push(0.01, 2.0)
    h.push(0.02, 3.0)
    assert h.value(0.015) == 2.0 and h.value(-1.0) == 0.0
    assert h.segments(0.005, 0.025) == [(0.005, 0.01, 1.0), (0.01, 0.02, 2.0), (0.02, 0.025, 3.0)]
    # the plant reported 0 over (0.005, 0.015]: history corrected there, unchanged after
    assert h.agrees(0.005, 0.015, 2.0, 0.01) and not h.agrees(0.005, 0.015, 0.0, 0.01)
    h.override(0.005, 0.015, 0.0)
    assert [h.value(t) for t in (0.004, 0.006, 0.012, 0.016, 0.021)] == [1.0, 0.0, 0.0, 2.0, 3.0]


def test_energy_setpoint_cached():
    p = load_plant("block1996_energy")
    c = PendubotController(p, {})
    calls = []
    orig = c._energy
    c._energy = lambda x: calls.append(1) or orig(x)
    for k in range(10):
        E1 = c.step(0.002 * k, (0.0, 0.0)).energy_setpoint
    assert len(calls) == 10  # the state's energy only; the setpoint's is cached
    assert E1 == pytest.approx(2 * p.gravity * (p.theta[3] + p.theta[4]))


def test_block_mid_with_default_method():
    """Default config (energy method): toward mid it uses the thesis trajectory + energy."""
    p, c, r = _swing("block1996_energy", target="mid")
    ts = closed_loop.settled_time(r, c.setpoint[0])
    assert ts is not None and ts < 5.0 and r["mode"][-1] == "balance"


@pytest.mark.parametrize("x0", [(-0.02, -0.02), (0.01, 0.0), (0.02, 0.02)])
def test_block_mid_a_missed_shot_is_pumped_up_again(x0):
    # from these small offsets (of 12 on a 0.01-0.02 rad grid, 7 miss without the pump; with
    # it all 12 settle) the thesis mid shot misses the catch window (link 2 then
    # swings on below upright for good: the PD holds link 1 still, so the energy term has
    # nothing to work with); the link-2 pump after the shot (energy_mid_pump) catches it
    p = load_plant("block1996_energy")
    out = {}
    for pump in (50.0, 0.0):
        c = PendubotController(p, ControllerConfig.for_plant(
            "block1996_energy", {"rate": 500.0, "target": "mid", "energy_mid_pump": pump}))
        r = closed_loop.run(p, c, x0=(x0[0], x0[1], 0.0, 0.0), T=8.0, seed=1)
        out[pump] = (closed_loop.settled_time(r, c.setpoint[0]), r["mode"][-1])
    assert out[50.0][0] is not None and out[50.0][0] < 6.0 and out[50.0][1] == "balance", out
    assert out[0.0][0] is None and out[0.0][1] == "swingup", out


@pytest.mark.parametrize("rig", RIGS)
def test_mid_swingup_entered_swinging_pumps_at_once(rig):
    # what a fall from the mid balance leaves: link 2 swinging well short of upright. The
    # pfl method settles to hanging at rest first, which with link 1 held never ends on
    # these frictionless elbows (none of these starts balanced so); the energy method's
    # mid pump works from any motion. A pump-up is chaotic: 3 of 4 starts asked
    p = load_plant(rig)
    won, phases = 0, set()
    for x0 in [(0.0, 2.4, 0.0, 0.0), (0.01, 2.39, 0.0, 0.0), (0.3, 2.0, -1.0, 3.0),
               (0.29, 2.01, -1.0, 3.0)]:
        c = PendubotController(p, ControllerConfig.for_plant(rig, {"rate": 500.0,
                                                                  "target": "mid"}))
        r = closed_loop.run(p, c, x0=x0, T=6.0, seed=1,
                            events=lambda t, ctl: phases.add(ctl.parts["energy"].phase))
        ts = closed_loop.settled_time(r, c.setpoint[0])
        won += ts is not None and ts < 5.0 and r["mode"][-1] == "balance"
    assert won >= 3, won
    assert "pump" in phases and "settle" not in phases, phases


def test_overlay_loader():
    assert ControllerConfig().catch_window == "lqr" and ControllerConfig().energy_margin == 0.01
    assert ControllerConfig.for_plant("block1996_energy").energy_margin == 0.003
    assert ControllerConfig.for_plant("quanser_mck").energy_kd == 6.0
    assert ControllerConfig.for_plant("kourtikakis2014", {"rate": 200.0}).rate == 200.0


def test_lqr_catch_level_set():
    """The cost-to-go catch: inside the level set the linear law stays below the limit."""
    import numpy as np

    p = load_plant("quanser_mck")
    c = PendubotController(p, ControllerConfig.for_plant("quanser_mck", {"catch_window": "lqr"}))
    sw = c._b.switch
    P, lev = np.array(sw.P), sw.level
    K = np.array(c._b.K)
    # the largest |K e| on {e' P e = lev} is sqrt(lev K P^-1 K')
    assert math.sqrt(lev * K @ np.linalg.solve(P, K)) <= 0.9 * p.u_max + 1e-9
    assert sw.can_catch([0.0, 0.0, 0.0, 0.0], 0.0)
    assert not sw.can_catch([0.5, 0.0, 0.0, 0.0], 0.0)


def test_setpoints_off_upright_in_small_steps():
    """Thesis practice: from the top, step the setpoint every 2 s along the up branch."""
    p = load_plant("block1996_energy")
    c = PendubotController(p, {"rate": 500.0, "start_mode": "balance"})
    steps = [math.pi + 0.075, math.pi + 0.15, math.pi - 0.075, math.pi - 0.15]

    done = [0]

    def ev(t, ctl):  # the first step at or after each 1.5 s mark moves the setpoint
        i = min(int(t // 1.5), len(steps))
        if i > done[0]:
            done[0] = i
            ctl.set_setpoint(steps[i - 1], "up")

    r = closed_loop.run(p, c, x0=(math.pi, 0.0, 0.0, 0.0), T=1.5 * (len(steps) + 1), events=ev)
    assert r["mode"][-1] == "balance"
    x_sp = c.setpoint[0]
    assert abs(x_sp[0] - (math.pi - 0.15)) < 1e-12
    assert closed_loop.settled_time(r, x_sp) is not None


def test_uncontrollable_setpoint_refused_state_unchanged():
    p = load_plant("block1996_energy")
    c = PendubotController(p, {})
    before = c.config.as_dict()
    with pytest.raises(ValueError, match="uncontrollable"):
        c.set_setpoint(math.pi / 2 + 0.1, "up")
    with pytest.raises(ValueError, match="needs 4"):
        c.update({"balance_Q": [1.0, 2.0], "balance_R": 3.0})
    with pytest.raises(ValueError, match="outside"):
        c.update({"rate": 1e6})
    with pytest.raises(ValueError, match="unknown"):
        c.update({"no_such": 1})
    assert c.config.as_dict() == before


def test_thesis_gain_converter_matches_design():
    """Block's published K_top (his order, energy-method parameters, lqrd at 5 ms, Q =
    diag(1,0,1,0), R = 1) equals our design after reordering."""
    from pendubot_control.balance import thesis_gain_to_project
    from pendubot_control.scheduling import GainScheduler

    p = load_plant("block1996_energy")
    K = GainScheduler(p, "lqrd", 0.005, [1, 1, 0, 0], 1.0).exact(math.pi, "up")
    K_th = thesis_gain_to_project([-32.68, -7.14, -32.76, -4.88])
    assert max(abs(a - b) / abs(b) for a, b in zip(K, K_th)) < 0.03


def test_estimators_track_velocity():
    from pendubot_control.estimator import FiniteDifference3, KalmanVelocity

    p = load_plant("block1996_energy")
    for est in (FiniteDifference3(p), KalmanVelocity(p, use_model=False)):
        for k in range(200):
            t = k * 0.002
            est.update(t, (quantise(2.0 * t, 4096), 0.0))
        _, dq = est.update(0.4, (quantise(0.8, 4096), 0.0))
        assert abs(dq[0] - 2.0) < 0.3


def test_measured_velocities_with_a_known_noise_are_fused_not_passed_through():
    # estimator measured: velocities with noise sigma 0.2 rad/s, the arm at 2 rad/s on
    # link 1; as measured (velocity_noise 0) the estimate is the noise, told the sensor's
    # sigma the filter fuses them with the encoder positions
    import random

    from pendubot_control.estimator import make_estimator

    p = load_plant("block1996_energy")

    def errors(velocity_noise):
        est = make_estimator("measured", p, 10.0, False, velocity_noise)
        rng = random.Random(1)
        err = []
        for k in range(1000):
            t = k * 0.002
            dq = (2.0 + rng.gauss(0.0, 0.2), rng.gauss(0.0, 0.2))
            _, dqe = est.update(t, (quantise(2.0 * t, 4096), 0.0), 0.0, dq)
            if k > 100:
                err.append(dqe[0] - 2.0)
        return (sum(e * e for e in err) / len(err)) ** 0.5

    raw, fused = errors(0.0), errors(0.2)
    assert raw == pytest.approx(0.2, rel=0.15)
    assert fused < 0.3 * raw


def test_excitation_and_idle():
    p = load_plant("block1996_energy")
    c = PendubotController(p, {"start_mode": "excitation", "excitation_type": "step"})
    assert c.step(0.0, (0.0, 0.0)).u == pytest.approx(2.5, rel=1e-3)
    q = PendubotController(load_plant("quanser_mck"), {"start_mode": "excitation"})
    assert q.step(0.0, (0.0, 0.0)).u < 0.2  # gravity-scaled, not 0.25 * 9.5 N*m
    c.set_mode("idle")
    assert c.step(0.002, (0.0, 0.0)).u == 0.0
    with pytest.raises(ValueError):
        c.set_mode("dance")


def test_block_mid_swingup_and_balance():
    p = load_plant("block1996_energy")
    c = PendubotController(p, {"rate": 500.0, "target": "mid", "swingup_method": "pfl",
                               "pfl_energy_ke": 10.0, "catch_window": "kourtikakis"})
    r = closed_loop.run(p, c, T=5.0)
    assert c.setpoint[0][:2] == [0.0, math.pi]
    ts = closed_loop.settled_time(r, c.setpoint[0])
    assert ts is not None and ts < 5.0


def _late_du_std(r, frac=0.8):
    import numpy as np

    u = np.asarray(r["u"])[int(len(r["u"]) * frac):]
    return float(np.std(np.diff(u)))


# the estimator and balance defaults before the noise model fitted the encoder: one
# acceleration std for swing-up and balance alike, no bias state, no disturbance compensation
PREVIOUS_ESTIMATOR = {"kalman_accel_noise": 10.0, "kalman_model_error": 0.0,
                      "kalman_bias_noise": 0.0, "disturbance_compensation": 0.0}


@pytest.mark.parametrize("rig", ["block1996_energy", "quanser_mck"])
def test_balance_chatter_reduced(rig):
    """Encoder quantisation through the velocity estimate into the gain is the balance
    input's roughness (std of du): the defaults (a process-noise floor of 1 rad/s^2 plus
    0.3 x the model's acceleration) cut it at least 3x against the plain noise model
    (measured 6.0x on Block's rig, 9.1x on quanser_mck, from the start at 200 Hz)."""
    p = load_plant(rig)
    out = {}
    for name, extra in (("previous", PREVIOUS_ESTIMATOR), ("default", {})):
        c = PendubotController(p, ControllerConfig.for_plant(
            rig, {"rate": 200.0, "start_mode": "balance", **extra}))
        r = closed_loop.run(p, c, x0=(math.pi + 0.02, -0.02, 0.0, 0.0), T=3.0)
        assert r["mode"][-1] == "balance"
        out[name] = _late_du_std(r)
    assert out["default"] < out["previous"] / 3.0, out


def test_link2_pump_repumps_with_link1_held():
    """The q1' pump stalls once the PD holds link 1 still at the top (link 2 swinging as
    a free pendulum below upright, for ever). The link-2 pump (energy_pump) still drives
    the energy to E_top and the arm is caught (this start stalls with the q1' pump at the
    default energy_kp 60; with the rig's 80 its first swing is caught before any stall)."""
    p = load_plant("block1996_energy")
    stalled = PendubotController(p, ControllerConfig.for_plant("block1996_energy", {
        "energy_ke": 30.0, "energy_pump": 0.0, "energy_margin": 0.0,
        "catch_window": "kourtikakis", "energy_kp": 60.0}))
    r0 = closed_loop.run(p, stalled, x0=(0.02, 0.0, 0.0, 0.0), T=5.0)
    assert r0["mode"][-1] == "swingup"
    c = PendubotController(p, ControllerConfig.for_plant("block1996_energy"))
    r = closed_loop.run(p, c, x0=(0.02, 0.0, 0.0, 0.0), T=5.0)
    ts = closed_loop.settled_time(r, c.setpoint[0])
    assert ts is not None and ts < 5.0 and r["mode"][-1] == "balance"


# timer phase (fraction of the slower of controller / sample period), meas_delay,
# input_delay, start offsets (q1, q2): 8 cases of the kind `pendubot bench timing` draws
TIMING_CASES = [(0.512, 0.001, 0.001, 0.019, -0.014), (0.949, 0.002, 0.001, 0.006, -0.003),
                (0.828, 0.003, 0.001, 0.008, 0.002), (0.028, 0.001, 0.002, 0.015, 0.002),
                (0.33, 0.002, 0.002, 0.016, -0.008), (0.453, 0.003, 0.002, 0.003, -0.004),
                (0.203, 0.001, 0.003, 0.005, 0.01), (0.28, 0.002, 0.003, 0.01, 0.019)]


@pytest.mark.parametrize("trigger", ["sample", "timer"])
@pytest.mark.parametrize("rig", RIGS)
def test_top_swingup_timing_sweep(rig, trigger):
    """The graph's run-to-run difference is timing (timer phase vs the sample stream,
    1-3 ms transport each way, scheduling jitter, lost samples) plus the start: settled
    within 5 s in every case (`pendubot bench timing` is the Monte Carlo this samples,
    docs/benchmarks.md)."""
    p = load_plant(rig)
    ok = []
    for k, (ph, md, idl, o1, o2) in enumerate(TIMING_CASES):
        c = PendubotController(p, ControllerConfig.for_plant(rig, {"rate": 500.0,
                                                                   "trigger": trigger}))
        phase = ph * max(1.0 / c.config.rate, p.sample_period)
        r = closed_loop.run(p, c, x0=(o1, o2, 0.0, 0.0), T=6.0, phase=phase, meas_delay=md,
                    input_delay=idl, jitter=0.001, drop=0.01, seed=k)
        # velocities within the robustness bench's 1 rad/s: the balance's quantisation
        # chatter alone reaches 0.42-0.52 rad/s in dq2 on these rigs (a 0.5 bound would time it)
        ts = closed_loop.settled_time(r, c.setpoint[0], tol_dq=1.0)
        ok.append(ts is not None and ts < 5.0 and r["mode"][-1] == "balance")
    assert all(ok), ok


def test_prediction_that_overflows_returns_none_not_an_exception():
    """A diverging model prediction (an absurd input held over the horizon) must not raise
    out of the controller's step (the node would die): predict returns None and the step
    falls back to the filtered estimate."""
    from pendubot_control.estimator import predict
    from pendubot_model import Integrator

    p = load_plant("quanser_mck")
    integ = Integrator(p.replace(u_max=math.inf))
    assert predict(integ, (0.0, 0.0, 0.0, 0.0), 0.0, 0.5, 1e9) is None
    assert predict(integ, (0.0, 0.0, 0.0, 0.0), 0.0, 0.01, 0.0) == pytest.approx((0, 0, 0, 0))


@pytest.mark.parametrize("rig", ["quanser_mck", "block1996_energy"])
def test_applied_input_keeps_the_estimate_when_commands_are_held_back(rig):
    """The graph's start: the controller already swings up while the supervisor still holds
    zero (it was discovering the controller). The arm does not move; told the applied input
    (joint_states effort), the model-based estimate stays at rest. Without it the Kalman
    model integrates the unapplied input into a large false velocity."""
    p = load_plant(rig)
    out = {}
    for told in (True, False):
        c = PendubotController(p, ControllerConfig.for_plant(rig))
        for k in range(40):  # 0.2 s of 200 Hz samples at rest, every one reporting u = 0
            r = c.step(0.005 * k, (0.0, 0.0), t_now=0.005 * k + 0.001,
                       u_applied=0.0 if told else None)
        out[told] = max(abs(r.x_hat[2]), abs(r.x_hat[3]))
        assert abs(r.u) > 0.01 * p.u_max  # it was asking for torque all along
    assert out[True] < 0.05 and out[False] > 1.0, out


def test_catch_rollout_refuses_an_edge_state_that_falls():
    """An edge state of the lqr region, e ~ (0.02, 0.85, -0.23, -7.3) on quanser_mck (seen
    caught in the graph), falls from there, in the graph and in the pure sim. The rollout
    check (SwitchLogic.holds) refuses it and accepts a state near upright."""
    from pendubot_control.balance import error, law

    p = load_plant("quanser_mck")
    # the gain of that graph run: the thesis's position-only weights (with the default
    # weight on dq1 the balance holds this state, and the rollout still refuses it)
    c = PendubotController(p, ControllerConfig.for_plant("quanser_mck", {
        "start_mode": "balance", "balance_Q": [1.0, 1.0, 0.0, 0.0]}))
    sw = c._b.switch
    x_sp, u_eq = c.setpoint
    K = c._b.K
    edge = (math.pi + 0.02, 0.85, -0.23, -7.34)
    e = error(edge, x_sp)
    assert sw.can_catch(e, law(u_eq, K, e))  # the region test alone admits it
    args = (x_sp, u_eq, K, p.u_max, 1.0 / c.config.rate, c.config.catch_rollout)
    assert not sw.holds(c._integ, edge, *args)
    r = closed_loop.run(p, c, x0=edge, T=0.5)
    assert r["mode"][-1] == "idle"  # balance set explicitly: falling out of the basin -> idle
    near = (math.pi + 0.02, -0.03, 0.1, -0.2)
    assert sw.holds(c._integ, near, *args)


@pytest.mark.parametrize("change", [{"kalman_accel_noise": 3.0}, {"kalman_model_error": 0.2},
                                    {"kalman_bias_noise": 3.0}, {"estimator": "measured"},
                                    {"estimator": "fd3"}])
def test_a_live_estimator_retune_goes_on_from_the_estimate(change):
    """In the swing-up (link 2 at several rad/s), a live change of the estimator's noise
    model, or a switch to another estimator, keeps the velocity estimate: the first step
    after it is within 1 rad/s of the one before (a filter started afresh reads 0)."""
    p = load_plant("block1996_energy")
    c = PendubotController(p, ControllerConfig.for_plant("block1996_energy", {"rate": 500.0}))
    seen = []

    def events(t, ctl):
        if t >= 0.3 and not seen:
            ctl.update(change)
            seen.append(t)

    xs = []
    orig = c.step

    def step(t, q, *a, **k):
        r = orig(t, q, *a, **k)
        xs.append((t, r.x_hat))
        return r

    c.step = step
    closed_loop.run(p, c, x0=(0.0, 0.0, 0.0, 0.0), T=0.4, events=events)
    t_change = seen[0]
    before = [x for t, x in xs if t < t_change][-1]
    after = next(x for t, x in xs if t >= t_change)
    assert max(abs(before[2]), abs(before[3])) > 3.0  # a swing-up, not rest
    assert abs(after[2] - before[2]) < 1.0 and abs(after[3] - before[3]) < 1.0, (before, after)


def test_a_primed_slew_designs_nothing_and_gives_the_lazy_gains():
    """GainScheduler.prime (the node's worker designs a slew's grid gains before it starts):
    the slew then designs nothing, and its gains are the ones the slew would design."""
    from pendubot_control.scheduling import GainScheduler
    p = load_plant("block1996_energy")
    path = [math.pi - 0.002 * k for k in range(80)]
    lazy = GainScheduler(p, "lqrd", 0.005, [1, 1, 0, 0], 1.0)
    expect = [lazy.gain(q, "up") for q in path]
    primed = GainScheduler(p, "lqrd", 0.005, [1, 1, 0, 0], 1.0)
    primed.prime(path[0], path[-1], "up")
    designs = []
    primed._design = lambda q1, branch: designs.append(q1)
    assert [primed.gain(q, "up") for q in path] == expect
    assert designs == []
