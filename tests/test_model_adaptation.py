"""Online re-identification during the swing-up (pendubot_control.adaptation and the
controller's model_adapt): the fit itself, adoption only when the rig is not its parameter
file, what adoption changes, and the robustness points it wins (closed loop with the graph's
timing, deterministic seeds)."""
import math
import os
import time
from concurrent.futures import Future
from pathlib import Path

import numpy as np
import pytest

from pendubot_tools.bench import perturb
from pendubot_tools.bench import robustness as rb
from pendubot_control import adaptation, closed_loop
from pendubot_control.adaptation import SIGNIFICANCE, ModelAdapter, energy_fit, friction_kept
from pendubot_control.parameters import ControllerConfig
from pendubot_control import PendubotController
from pendubot_model import load_plant


# the estimator whose velocity noise the nominal design's failures below were measured with
# (the default's noise model, which trusts the model in balance, holds some of these points
# without the adaptation: kourtikakis2014 theta1 -25 % 4 of 4)
PREVIOUS_ESTIMATOR = {"kalman_accel_noise": 10.0, "kalman_model_error": 0.0}


def _controller(rig, **cfg):
    base = {"rate": 500.0, "model_adapt": True}
    base.update(cfg)
    return PendubotController(load_plant(rig), ControllerConfig.for_plant(rig, base))


class _Recorder:
    """Wraps a controller's step to keep (stamp, q, effort) of every new sample."""

    def __init__(self, ctl):
        self.ctl, self.rows = ctl, []

    @property
    def config(self):
        return self.ctl.config

    def step(self, t, q, dq=None, t_now=None, u_applied=None):
        if not self.rows or t > self.rows[-1][0]:
            self.rows.append((t, q[0], q[1], u_applied or 0.0))
        return self.ctl.step(t, q, dq, t_now=t_now, u_applied=u_applied)


def _mismatched(rig, index, frac):
    p = load_plant(rig)
    return p, perturb.perturb_lumped(p, index, frac)


@pytest.mark.parametrize("rig,index,frac,tol", [("kourtikakis2014", 2, -0.25, 0.04),
                                                ("quanser_mck", 1, 0.25, 0.04),
                                                ("block1996_energy", 4, 0.125, 0.10)])
def test_energy_fit_recovers_the_true_theta_from_one_second_of_swing_up(rig, index, frac, tol):
    p, true = _mismatched(rig, index, frac)
    ctl = _controller(rig, model_adapt=False)
    rec = _Recorder(ctl)
    closed_loop.run(p, rec, x0=(0.01, 0.0, 0.0, 0.0), T=1.0, plant_true=true, seed=3)
    a = np.array(rec.rows)
    th, stats, _ = energy_fit(a[:, 0], a[:, 1:3], a[:, 3], p.gravity)
    err = np.abs(th / np.array(true.theta) - 1.0)
    se = np.array(stats["se_rel"])
    assert err.max() < tol, err             # the mismatch was 12.5-25 % on one theta
    # the errors are what the fit says they may be (Block's rig after 1 s: theta2 and
    # theta5 together are poorly excited, up to +-12 % at an 8-14 % standard error)
    assert np.all(err < 3.0 * se + 0.01), (err, se)
    assert 0.0 <= stats["alpha"] <= 1.0 and stats["energy_rel"] < 0.05


# an elbow damping the parameter file lacks, ~50 x the robustness sweep's level 1 on this
# rig: the energy swing-up on the file's model never gets the arm up
ELBOW_DAMPING = 0.006   # N*m*s/rad


def test_energy_fit_with_friction_finds_an_elbow_damping_the_file_lacks():
    p = load_plant("kourtikakis2014")
    true = p.replace(fv=(0.0, ELBOW_DAMPING))
    ctl = _controller("kourtikakis2014", model_adapt=False)
    rec = _Recorder(ctl)
    closed_loop.run(p, rec, x0=(0.01, 0.0, 0.0, 0.0), T=2.0, plant_true=true, seed=3)
    a = np.array(rec.rows)
    th, stats, _ = energy_fit(a[:, 0], a[:, 1:3], a[:, 3], p.gravity, friction=True)
    assert np.max(np.abs(th / np.array(p.theta) - 1.0)) < 0.03
    fv, fc = friction_kept(stats)
    assert fv[1] == pytest.approx(ELBOW_DAMPING, rel=0.05)
    assert fv[0] == 0.0 and fc == (0.0, 0.0)   # not significant: the rig has none
    assert stats["friction_share"][1] > 0.1    # the elbow takes a good part of the work
    # without the friction columns the energy equations do not close: beyond the
    # adapter's max_residual (0.1), so the fit is refused and the design stays nominal
    _, plain, _ = energy_fit(a[:, 0], a[:, 1:3], a[:, 3], p.gravity)
    assert stats["energy_rel"] < 0.01 < 0.1 < plain["energy_rel"]


def test_an_adopted_elbow_friction_swings_up_and_balances():
    """The fitted friction goes into the adopted model and every design on it. Fractions
    over seeds (chaotic swing-ups): every start balances with the friction fit and none
    without; 3 of 4 and at most 1 of 4 asked."""
    p = load_plant("kourtikakis2014")
    true = p.replace(fv=(0.0, ELBOW_DAMPING))
    won = {False: 0, True: 0}
    for fit_friction in (False, True):
        for seed in range(4):
            ctl = _controller("kourtikakis2014", model_adapt_friction=fit_friction)
            res = closed_loop.run(p, ctl, x0=(0.01 * (seed % 3 - 1), 0.0, 0.0, 0.0), T=9.0,
                                  plant_true=true, seed=seed)
            won[fit_friction] += res["mode"][-1] == "balance" and bool(
                closed_loop.settled_time(res, ctl.setpoint[0], 0.05, 0.5))
            if fit_friction and ctl.adaptations:
                assert ctl.model.fv[1] == pytest.approx(ELBOW_DAMPING, rel=0.1)
                assert ctl.adapted_fit.fv == ctl.model.fv
    assert won[True] >= 3 and won[False] <= 1, won


@pytest.mark.parametrize("x0", [(math.pi + 0.05, -0.05, 0.0, 0.0),
                                (math.pi - 0.08, 0.05, 0.0, 0.0)])
def test_energy_fit_with_theta_held_finds_the_shoulder_friction_of_a_balance(x0):
    """quanser_mck balancing at the top with the robustness sweep's friction x2, which the
    file lacks: the shoulder's Coulomb friction holds link 1 in a slow swing, and the
    energy equations of 5 s of that balance, theta held at the file's (``energy_fit
    (theta=)``, what model_adapt_balance fits), give fc1 within 20 % (measured 4-9 %),
    dissipating most of the input's work. The same record with theta free is no fit of
    theta: a balance does not excite it (measured theta2 x2.2-3.2, theta3 at 0)."""
    p = load_plant("quanser_mck")
    true = perturb.add_friction(p, 2.0)
    ctl = _controller("quanser_mck", start_mode="balance", model_adapt=False)
    rec = _Recorder(ctl)
    res = closed_loop.run(p, rec, x0=x0, T=6.0, plant_true=true, seed=3)
    assert res["mode"][-1] == "balance"
    a = np.array(rec.rows)
    a = a[a[:, 0] >= 1.0]
    th, stats, _ = energy_fit(a[:, 0], a[:, 1:3], a[:, 3], p.gravity, theta=p.theta)
    assert th.tolist() == list(p.theta) and stats["se_rel"] == [0.0] * 5
    assert stats["fc"][0] == pytest.approx(true.fc[0], rel=0.2)
    assert stats["friction_share"][2] > 0.4 and stats["energy_rel"] < 0.1
    free, _, _ = energy_fit(a[:, 0], a[:, 1:3], a[:, 3], p.gravity, friction=True)
    assert np.max(np.abs(free / np.array(p.theta) - 1.0)) > 0.5


def test_balance_fits_adopt_the_shoulder_friction_and_end_the_slow_swing():
    """model_adapt_balance: the fits go on in balance on the friction alone, and the
    adopted friction goes into the compensation and the design. quanser_mck's top with
    friction x2 at both joints: without them about half of the starts end in the slow
    swing past the bench's 1 rad/s bound (measured 6 of 12 pass); with them every adopted
    fc1 is within 30 % of the truth (measured 0.0083-0.0116 for 0.0094 N*m) and 12 of 12
    pass, 10 of 12 asked."""
    p = load_plant("quanser_mck")
    true = perturb.add_friction(p, 2.0)
    ok = adopted = 0
    for seed in range(1, 13):
        rng = np.random.default_rng(seed)
        ctl = _controller("quanser_mck", target="top")
        x0 = (*rng.normal(0.0, 0.02, 2), 0.0, 0.0)
        res = closed_loop.run(p, ctl, x0=x0, T=10.0, plant_true=true, seed=seed)
        ok += perturb.success(res, ctl.setpoint[0])
        if ctl.adaptations:
            adopted += 1
            assert ctl.model.fc[0] == pytest.approx(true.fc[0], rel=0.3)
            assert ctl.model.theta == p.theta    # the balance's fits hold theta
            assert ctl.adapted_fit.theta_held
    assert adopted >= 10 and ok >= 10, (adopted, ok)


def test_energy_fit_leaves_out_the_windows_of_a_whirl_the_filter_cannot_follow():
    """kourtikakis2014 with theta3 +25 %: the catch at 0.4 s on the parameter file's model
    fails and link 2 whirls at 70-110 rad/s, where the cubic Savitzky-Golay filter misses the
    positions by up to 0.15 rad. The record of the first 2 s, failed balance included (as a
    bag of the run gives it to ``pendubot identify``): the windows ending in the whirl bias
    the fit. Each start's whirl is chaotic, so the fit's error is compared over twelve
    starts: over sixty, its median is 3.3 % without those windows and 16 % with them, and
    leaving them out helps at 48 of 60 (the geometric mean of the error ratio over a dozen
    starts 2.6-4.9); asked: better on the geometric mean."""
    p, true = _mismatched("kourtikakis2014", 2, 0.25)
    rng = np.random.default_rng(0)
    log_ratio = []
    for _ in range(12):
        x0 = tuple(rng.normal(0.0, 0.015, 2))
        rec = _Recorder(_controller("kourtikakis2014"))
        closed_loop.run(p, rec, x0=(*x0, 0.0, 0.0), T=2.05, plant_true=true, seed=3)
        a = np.array(rec.rows)
        a = a[a[:, 0] <= 2.0]
        t, q, u = a[:, 0], a[:, 1:3], a[:, 3]
        assert np.max(np.abs(np.diff(q[:, 1]))) / np.median(np.diff(t)) > 50.0  # the whirl
        th, stats, _ = energy_fit(t, q, u, p.gravity)
        err = np.max(np.abs(th / np.array(true.theta) - 1.0))
        assert stats["rows_dropped"] > 0
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(adaptation, "TRACK_FACTOR", math.inf)
            th, stats, _ = energy_fit(t, q, u, p.gravity)
        assert stats["rows_dropped"] == 0
        log_ratio.append(math.log(np.max(np.abs(th / np.array(true.theta) - 1.0)) / err))
    assert np.mean(log_ratio) > 0.0, np.exp(np.mean(log_ratio))


class _FallWatch:
    """closed_loop.run's ``events``: the time of the first fall from balance, of the first
    adoption, and the record's first stamp at each step between the two."""

    def __init__(self):
        self.mode = self.fall = self.adopted = None
        self.starts = []

    def __call__(self, t, ctl):
        if self.mode == "balance" and ctl.mode == "swingup" and self.fall is None:
            self.fall = t
        if ctl.adaptations and self.adopted is None:
            self.adopted = t
        if self.fall is not None and self.adopted is None:
            self.starts.append(ctl.adapter.start)
        self.mode = ctl.mode


def test_a_fall_from_balance_starts_a_new_record():
    """kourtikakis2014 with theta3 +25 %: the first catch, on the parameter file's model,
    falls (link 2 answers a torque 13 x more than the model says, and at the graph's
    transport delay the balance loop is unstable; without delays it holds). That motion,
    fed back on the wrong model and then falling, fits badly: with it in the record the fits
    of the next seconds were refused (their prediction check, outside the bound) or not
    significant, and backed off. So the fall clears the record: the next fit is due
    model_adapt_after (1 s) after the fall and holds only what came after it. That fit is
    adopted at 34 of 40 random starts (the swing-up before it is chaotic); asked: 6 of 12."""
    p, true = _mismatched("kourtikakis2014", 2, 0.25)
    rng = np.random.default_rng(1)
    on_time = 0
    for _ in range(12):
        x0 = tuple(rng.normal(0.0, 0.015, 2))
        w = _FallWatch()
        closed_loop.run(p, _controller("kourtikakis2014"), x0=(*x0, 0.0, 0.0), T=3.5,
                        plant_true=true, seed=3, events=w)
        assert w.fall is not None, x0                   # the first catch fell
        # every sample in the record from then on came after the fall
        assert w.starts and all(s is None or s >= w.fall - 0.01 for s in w.starts), x0
        assert w.adopted is None or w.adopted >= w.fall + 1.0 - 0.01, x0
        on_time += w.adopted is not None and w.adopted < w.fall + 1.1
    assert on_time >= 6, on_time


def test_after_an_adopted_fit_the_next_is_due_one_period_on():
    """Fits that change nothing back off (1, 2, 4 periods), so after the fit at 4 s the next
    is due at 8 s; once that fit is adopted the next comes at 5 s instead, so a rough fit is
    soon replaced (kourtikakis2014 theta3 +25 %: a good fit at 8 s comes too late)."""
    ad = ModelAdapter(load_plant("block1996_energy"), after=1.0, period=1.0)
    n = [0]

    def run_to(t_end):   # samples every 5 ms up to t_end
        while 0.005 * n[0] <= t_end + 1e-9:
            ad.push(0.005 * n[0], 0.0, 0.0, 0.0)
            n[0] += 1

    for t_fit in (1.0, 2.0):
        run_to(t_fit)
        assert ad.due(t_fit) and not ad.due(t_fit - 0.005)
        ad.snapshot()
        ad.outcome(False)
    run_to(3.995)
    assert not ad.due(3.995)
    run_to(4.0)
    ad.snapshot()
    ad.outcome(True)
    run_to(4.995)
    assert not ad.due(4.995)
    run_to(5.0)
    assert ad.due(5.0)


def test_the_record_keeps_the_horizon_in_order_and_ignores_samples_out_of_order():
    """The record over many trims and growths: the samples of the last horizon (up to 1.2
    horizons), oldest first, each row as pushed; a sample not later than the last is
    ignored."""
    ad = ModelAdapter(load_plant("kourtikakis2014"), horizon=5.0)
    ts = np.arange(20000) * 0.0008
    for k, t in enumerate(ts):
        ad.push(t, 0.1 * k, -0.2 * k, 0.3 * k)
        if k % 997 == 0:
            ad.push(t, 1e9, 1e9, 1e9)   # same stamp again
            ad.push(t - 0.1, 1e9, 1e9, 1e9)
    t, q, u = ad.snapshot()
    k = np.rint(t / 0.0008).astype(int)
    assert np.all(np.diff(k) == 1) and k[-1] == len(ts) - 1
    assert 5.0 - 1e-9 <= t[-1] - t[0] <= 6.0 + 1e-9 and ad.start == t[0]
    assert np.array_equal(q[:, 0], 0.1 * k) and np.array_equal(q[:, 1], -0.2 * k)
    assert np.array_equal(u, 0.3 * k)
    assert q.flags["C_CONTIGUOUS"] and t.base is None  # a copy: later pushes leave it alone
    ad.push(ts[-1] + 0.0008, 0.0, 0.0, 0.0)
    assert ad.snapshot()[0][-1] > t[-1] and np.array_equal(u, 0.3 * k)


def test_adapter_refuses_what_it_cannot_use():
    p = load_plant("block1996_energy")
    ad = ModelAdapter(p)
    t = np.arange(0, 1.0, 0.005)
    still = np.zeros((len(t), 2))
    assert ad.fit((t, still, np.zeros(len(t))), p.theta) is None
    assert "no fit" in ad.last_reason and ad.rejected == 1
    # a record of a plant with twice the inertia is outside the +-50 % bound
    big = p.replace(theta=tuple(v * (2.2 if i < 3 else 1.0) for i, v in enumerate(p.theta)))
    ctl = _controller("block1996_energy", model_adapt=False)
    rec = _Recorder(ctl)
    closed_loop.run(p, rec, T=1.0, plant_true=big, seed=1)
    a = np.array(rec.rows)
    assert ad.fit((a[:, 0], a[:, 1:3], a[:, 3]), p.theta) is None
    assert "outside" in ad.last_reason


def test_adopts_the_fit_balances_and_reset_restores_the_parameter_file():
    p, true = _mismatched("kourtikakis2014", 2, -0.25)
    ctl = _controller("kourtikakis2014", **PREVIOUS_ESTIMATOR)
    nominal_K = list(ctl._cur[2])
    res = closed_loop.run(p, ctl, x0=(0.01, 0.0, 0.0, 0.0), T=6.0, plant_true=true, seed=3)
    assert ctl.adaptations >= 1 and ctl.model is not ctl.plant
    err = np.abs(np.array(ctl.model.theta) / np.array(true.theta) - 1.0)
    assert err.max() < 0.05
    assert ctl._cur[2] != nominal_K                   # the balance gain was redesigned
    assert res["mode"][-1] == "balance" and closed_loop.settled_time(res, ctl.setpoint[0], 0.05, 0.5)
    ctl.reset()
    assert ctl.model is ctl.plant and ctl.adaptations == 0
    assert ctl._cur[2] == pytest.approx(nominal_K)
    # without the adaptation the same run never balances
    off = _controller("kourtikakis2014", model_adapt=False, **PREVIOUS_ESTIMATOR)
    res = closed_loop.run(p, off, x0=(0.01, 0.0, 0.0, 0.0), T=6.0, plant_true=true, seed=3)
    assert "balance" not in res["mode"][-500:]


def test_adoption_mid_swing_keeps_the_pfl_trajectory_going():
    # the mid swing-up follows a PFL trajectory started at t0; a model adopted during it
    # must not restart it (a fresh PFLSwingup would start over at the adoption time)
    p, true = _mismatched("block1996_energy", 2, 0.25)
    ctl = _controller("block1996_energy", target="mid")
    starts = set()
    closed_loop.run(p, ctl, x0=(0.01, 0.0, 0.0, 0.0), T=2.0, plant_true=true, seed=3,
            events=lambda t, c: starts.add(c.parts[c.config.swingup_method].pfl.t0))
    assert ctl.adaptations >= 1
    starts.discard(None)
    t0 = ctl.parts[ctl.config.swingup_method].pfl.t0
    assert starts == {t0} and t0 < 0.01


def test_switching_it_off_live_goes_back_to_the_parameter_file():
    p, true = _mismatched("kourtikakis2014", 2, -0.25)
    ctl = _controller("kourtikakis2014", **PREVIOUS_ESTIMATOR)
    closed_loop.run(p, ctl, x0=(0.01, 0.0, 0.0, 0.0), T=1.5, plant_true=true, seed=3)
    assert ctl.model is not ctl.plant
    ctl.update({"model_adapt": False})
    assert ctl.model is ctl.plant and ctl.adapted_fit is None
    assert ctl.E_top == pytest.approx(ctl.parts["energy"].sw.E_scale)


# Every seed rig is caught before the first fit at 1 s (block1996_energy at 0.5 s,
# kourtikakis2014 0.40 s, quanser_mck 0.78 s); block's rig with energy_kp 60 (the default;
# the rig's overlay has 80) swings up for 1.3 s, so its adapter fits from a nominal swing.
SLOW_BLOCK = {"energy_kp": 60.0}


@pytest.mark.parametrize("friction", [False, True])
@pytest.mark.parametrize("rig,cfg,fits", [("block1996_energy", SLOW_BLOCK, 1),
                                          ("block1996_energy", {}, 0), ("quanser_mck", {}, 0),
                                          ("kourtikakis2014", {}, 0),
                                          ("block1996_friction", {}, 1)])
def test_a_rig_that_is_its_parameter_file_keeps_the_nominal_design(rig, cfg, fits, friction):
    p = load_plant(rig)
    runs = []
    for adapt in (True, False):
        ctl = _controller(rig, model_adapt=adapt, model_adapt_friction=friction, **cfg)
        runs.append((closed_loop.run(p, ctl, x0=(0.01, 0.0, 0.0, 0.0), T=4.0, seed=5), ctl))
    (on, c_on), (off, _) = runs
    assert c_on.adapter.fits >= fits and c_on.adaptations == 0
    assert np.array_equal(on["u"], off["u"])          # bit for bit the same run



@pytest.mark.parametrize("rig", ["block1996_energy", "kourtikakis2014", "quanser_mck",
                                 "block1996_friction"])
@pytest.mark.parametrize("target", ["top", "mid"])
def test_a_long_balance_on_a_rig_that_is_its_file_adopts_no_friction(rig, target):
    """model_adapt_balance: 30 s at the target on a rig that is its parameter file (one
    whose file has friction too) go on fitting the friction in balance and adopt nothing:
    the fits find no friction beyond the file's, or are refused (a balance that settles
    moves within a few encoder counts, and its energy equations do not close: measured
    residuals 0.13-0.95 > 0.1)."""
    p = load_plant(rig)
    ctl = _controller(rig, target=target)
    res = closed_loop.run(p, ctl, x0=(0.01, 0.0, 0.0, 0.0), T=30.0, seed=4)
    assert res["mode"][-1] == "balance"
    assert ctl.adapter.fits >= 4 and ctl.adaptations == 0, ctl.adapter.last_reason


@pytest.mark.parametrize("jitter", [0.0005, 0.001])
def test_a_nominal_rig_with_the_graphs_transport_jitter_adopts_nothing(jitter):
    # the graph's transport delays vary (here: exponential, mean 0.5-1 ms on every sample,
    # command and tick). On Block's rig that moved theta2/theta5 up to 12 % in 1 s of
    # swing-up at a textbook standard error of 1.5 %: 3 of these 12 runs adopted a wrong model
    # (make demo once adopted 0.8 x). The jackknife standard error keeps them all nominal.
    rig = "block1996_energy"    # with SLOW_BLOCK: the others catch before the first fit
    p = load_plant(rig)
    fits = 0
    for seed in range(6):
        # the friction fit on every other run: its four more unknowns find nothing either
        ctl = _controller(rig, model_adapt_friction=bool(seed % 2), **SLOW_BLOCK)
        closed_loop.run(p, ctl, x0=(0.01 * (seed % 3 - 1), 0.0, 0.0, 0.0), T=2.5, seed=seed,
                jitter=jitter)
        fits += ctl.adapter.fits
        assert ctl.adaptations == 0, (seed, np.array(ctl.model.theta) / np.array(p.theta))
    assert fits >= 6                          # every run did fit, and kept the nominal design


def test_a_significant_fit_that_predicts_the_motion_worse_is_not_adopted():
    # the record (stamp, q, effort) of a fit the controller node made in a ROS graph run
    # (sim, controller, supervisor as processes) on the NOMINAL block1996_energy rig, dumped
    # from the node: by the jackknife alone its theta4 +5 % at a 1 % standard error is a
    # significant change beyond model_adapt_threshold (with theta2 / theta5 at -18 / -14 %);
    # the parameter file predicts the motion better
    d = np.load(Path(__file__).parent / "data" / "graph_fit_record.npz")
    p = load_plant("block1996_energy")
    ad = ModelAdapter(p)
    fit = ad.fit((d["t"], d["q"], d["u"]), p.theta)
    assert fit is not None, ad.last_reason
    dev = np.abs(np.array(fit.theta) / np.array(p.theta) - 1.0)
    se = np.array(fit.stats["se_rel"])
    assert np.any((dev > 0.05) & (dev > SIGNIFICANCE * se)), (dev, se)
    assert fit.stats["prediction_ratio"] > 1.0
    assert fit.change == 0.0 and "no better" in ad.last_reason


@pytest.mark.parametrize("rig,index,frac", [("block1996_energy", 1, -0.25),
                                            ("kourtikakis2014", 0, -0.25),
                                            ("quanser_mck", 4, -0.25)])
def test_the_fit_of_a_mismatched_rig_predicts_the_motion_better(rig, index, frac):
    p, true = _mismatched(rig, index, frac)
    ctl = _controller(rig, model_adapt=False)
    rec = _Recorder(ctl)
    closed_loop.run(p, rec, x0=(0.01, 0.0, 0.0, 0.0), T=1.0, plant_true=true, seed=3)
    a = np.array(rec.rows)
    ad = ModelAdapter(p)
    fit = ad.fit((a[:, 0], a[:, 1:3], a[:, 3]), p.theta)
    assert fit is not None and fit.change > 0.2, ad.last_reason
    assert fit.stats["prediction_ratio"] < 0.5
    # and the same check refuses the parameter file's theta against the true one
    th, stats, run = energy_fit(a[:, 0], a[:, 1:3], a[:, 3], p.gravity)
    assert not ad._predicts_better(run, p.theta, true.theta, stats)
    assert stats["prediction_ratio"] > 2.0


class _Deferred:
    """What the node does with ctl.offload: run the work after the step has returned."""

    def __init__(self, ctl, fail=False):
        self.ctl, self.fail, self.jobs, self.ran = ctl, fail, [], 0
        ctl.offload = self.offload

    @property
    def config(self):
        return self.ctl.config

    def offload(self, fn, *args):
        fut = Future()
        self.jobs.append((fut, fn, args))
        return fut

    def step(self, *a, **kw):
        r = self.ctl.step(*a, **kw)
        while self.jobs:
            fut, fn, args = self.jobs.pop(0)
            assert not fut.done()            # nothing of it ran inside the step
            self.ran += 1
            if self.fail:
                fut.set_exception(RuntimeError("boom"))
            else:
                fut.set_result(fn(*args))
        return r


def test_offloaded_fit_runs_after_the_step_and_is_adopted_by_a_later_one():
    p, true = _mismatched("kourtikakis2014", 2, -0.25)
    ctl = _controller("kourtikakis2014", **PREVIOUS_ESTIMATOR)
    d = _Deferred(ctl)
    res = closed_loop.run(p, d, x0=(0.01, 0.0, 0.0, 0.0), T=6.0, plant_true=true, seed=3)
    assert d.ran >= 1 and ctl.adaptations >= 1
    assert res["mode"][-1] == "balance"
    # a fit that raises changes nothing and is counted as refused
    ctl = _controller("kourtikakis2014")
    d = _Deferred(ctl, fail=True)
    closed_loop.run(p, d, x0=(0.01, 0.0, 0.0, 0.0), T=2.5, plant_true=true, seed=3)
    assert d.ran >= 1 and ctl.adaptations == 0 and ctl.model is ctl.plant
    assert ctl.adapter.rejected >= 1 and "boom" in ctl.adapter.last_reason


class _InWorker(_Deferred):
    """The node's offload: each job in the worker process (pickled there and back), the
    step after it waiting until it is done (so that the run is the in-process one's)."""

    def __init__(self, ctl):
        from pendubot_control.worker import Worker
        super().__init__(ctl)
        self.worker = Worker()
        ctl.offload = self.offload

    def offload(self, fn, *args):
        job = self.worker.submit(fn, *args)
        self.jobs.append(job)
        return job

    def step(self, *a, **kw):
        r = self.ctl.step(*a, **kw)
        while self.jobs:
            job = self.jobs.pop(0)
            deadline = time.monotonic() + 60.0
            while not job.done():
                assert time.monotonic() < deadline, "the worker did not answer"
                time.sleep(0.001)
            self.ran += 1
        return r


def test_fits_and_designs_in_the_worker_process_are_the_in_process_ones():
    """The node's worker: the fit, the design on it and its adoption, bit for bit what the
    same jobs give in the loop's own process, and the worker runs at normal scheduling."""
    from pendubot_control.worker import info
    p, true = _mismatched("kourtikakis2014", 2, -0.25)
    runs = []
    for make in (_Deferred, _InWorker):
        ctl = _controller("kourtikakis2014", **PREVIOUS_ESTIMATOR)
        d = make(ctl)
        runs.append((closed_loop.run(p, d, x0=(0.01, 0.0, 0.0, 0.0), T=6.0, plant_true=true,
                                     seed=3), ctl, d))
    (a, ctl_a, _), (b, ctl_b, w) = runs
    assert w.ran >= 2 and ctl_b.adaptations >= 1 and b["mode"][-1] == "balance"
    assert ctl_b.adaptations == ctl_a.adaptations and ctl_b.model.theta == ctl_a.model.theta
    assert np.array_equal(np.asarray(a["x"]), np.asarray(b["x"]))
    job = w.worker.submit(info)
    while not job.done():
        time.sleep(0.001)
    assert job.result()["nice"] == 0 and job.result()["policy"] == os.SCHED_OTHER
    assert job.result()["pid"] == w.worker.proc.pid
    w.worker.close()


class _PickleCounter:
    pickled = 0

    def __reduce__(self):  # counts here; the child unpickles a plain string
        _PickleCounter.pickled += 1
        return (str, ("pickled",))


def test_a_worker_without_io_in_done_does_its_io_only_in_poll():
    """The controller node's worker: submitting a job and asking whether it is done neither
    pickles nor touches the pipe; ``poll`` (after the step's command) does both."""
    from pendubot_control.worker import Worker
    w = Worker(io_in_done=False)
    try:
        _PickleCounter.pickled = 0
        job = w.submit(repr, _PickleCounter())
        assert _PickleCounter.pickled == 0 and not job.done()
        deadline = time.monotonic() + 60.0
        time.sleep(0.2)
        assert not job.done()  # the child has nothing yet
        while not job.done():
            assert time.monotonic() < deadline, "the worker did not answer"
            w.poll()
            time.sleep(0.001)
        assert _PickleCounter.pickled == 1 and job.result() == "'pickled'"
    finally:
        w.close()


def test_the_worker_outlives_a_ctrl_c_and_ends_with_its_parent():
    """A terminal's Ctrl-C reaches the worker too: it goes on (the parent's teardown ends it
    by closing its stdin) and says nothing."""
    import signal
    from pendubot_control.worker import Worker
    w = Worker()
    try:
        job = w.submit(math.sqrt, 9.0)
        deadline = time.monotonic() + 60.0
        while not job.done():
            assert time.monotonic() < deadline
            time.sleep(0.001)
        for _ in range(20):
            w.proc.send_signal(signal.SIGINT)
        time.sleep(0.2)
        assert w.proc.poll() is None
        job = w.submit(math.sqrt, 16.0)
        while not job.done():
            assert time.monotonic() < deadline
            time.sleep(0.001)
        assert job.result() == 4.0
    finally:
        w.close()
    assert w.proc.returncode == 0


def test_the_worker_loads_its_preload_before_the_first_job():
    """The controller node's worker imports the jobs' modules as it starts (its first job,
    a design or a fit, does not wait 1.5 s for scipy); without preload they are not
    imported."""
    from pendubot_control.worker import Worker
    probe = "'pendubot_control.controller' in __import__('sys').modules"
    for preload, loaded in (((), False), (("pendubot_control.controller",), True)):
        w = Worker(preload=preload)
        try:
            job = w.submit(eval, probe)
            deadline = time.monotonic() + 60.0
            while not job.done():
                assert time.monotonic() < deadline
                time.sleep(0.001)
            assert job.result() is loaded, preload
        finally:
            w.close()


def test_closing_a_worker_with_a_job_out_ends_it_at_once():
    """A node's teardown does not wait for a job whose answer nobody will read (a first
    design still running kept the controller's exit 1.5 s)."""
    from pendubot_control.worker import Worker
    w = Worker()
    job = w.submit(time.sleep, 120.0)
    w.poll()
    t0 = time.monotonic()
    w.close(timeout=40.0)  # what an idle child gets to end at the end of its input
    assert time.monotonic() - t0 < 20.0 and w.proc.returncode is not None
    assert job.done() and _raised(job.result) is not None


def test_a_dead_worker_fails_its_jobs():
    from pendubot_control.worker import Worker, WorkerDied
    w = Worker()
    w.proc.kill()
    w.proc.wait()
    job = w.submit(math.sqrt, 4.0)
    assert job.done() and isinstance(_raised(job.result), WorkerDied)
    w.close()


def _raised(fn):
    try:
        fn()
    except Exception as exc:  # noqa: BLE001
        return exc
    return None


def _wins(rig, criterion, level, runs, **cfg):
    """Successes at one robustness point over its first `runs` seeds (the sweep's runs)."""
    base = {"rate": 500.0, "model_adapt": True}
    base.update(cfg)
    out = [rb.run_point((rig, "top", criterion, level, i, 10.0, base)) for i in range(runs)]
    assert all(r["error"] is None for r in out), out
    return sum(r["success"] for r in out)


# Each run is a chaotic swing-up whose outcome flips with the last bits of the arithmetic
# (another CPU's SIMD path), so a point asserts a fraction of its seeds against thresholds
# well clear of the fractions seen with the adaptation and without it (in the comments)
@pytest.mark.parametrize("rig,criterion,level,runs,at_least,at_most", [
    ("kourtikakis2014", "theta1", -0.25, 4, 3, 1),   # all / none: the balance fails at the top
    ("kourtikakis2014", "theta3", -0.25, 4, 3, 1),   # all / none
    # an inertia matrix 3 % from singular: ~60 % / none
    ("kourtikakis2014", "theta3", 0.25, 10, 3, 1),
    # all / ~40 %
    ("quanser_mck", "theta3", -0.25, 10, 8, 7),
])
def test_robustness_points_the_adaptation_wins(rig, criterion, level, runs, at_least, at_most):
    won = _wins(rig, criterion, level, runs, **PREVIOUS_ESTIMATOR)
    assert won >= at_least, (won, runs)
    won = _wins(rig, criterion, level, runs, model_adapt=False, **PREVIOUS_ESTIMATOR)
    assert won <= at_most, (won, runs)


def test_the_adaptation_schedule_follows_its_parameters_from_the_first_fit():
    ctl = _controller("block1996_energy", model_adapt_after=2.5)
    assert ctl.adapter.after == 2.5
    ctl.update({"model_adapt_period": 3.0, "model_adapt_bound": 0.25})
    assert (ctl.adapter.period, ctl.adapter.bound) == (3.0, 0.25)
    p = load_plant("block1996_energy")
    closed_loop.run(p, ctl, x0=(0.01, 0.0, 0.0, 0.0), T=2.4, seed=1)
    assert ctl.adapter.fits == 0       # nothing before 2.5 s of swing-up


def test_an_adopted_model_steadies_the_balance_of_a_near_singular_rig():
    """kourtikakis2014 with theta3 +25 % (link 2 answers a torque 13 x more than on the file's
    rig): over swing-ups from rest that adopt a fit and end balanced, the balance's std(du)
    over the last 2 s with adapted_model_error (0.1 in balance on the adopted model) against
    nan (kalman_model_error 0.3 throughout); the median over the starts that balance."""
    p, true = _mismatched("kourtikakis2014", 2, 0.25)

    def roughness(adapted):
        out = []
        ctl = _controller("kourtikakis2014", adapted_model_error=adapted)
        for seed in range(10):
            ctl.reset()
            res = closed_loop.run(p, ctl, x0=(0.005 * (seed - 4.5), 0.0, 0.0, 0.0), T=8.0,
                                  plant_true=true, seed=seed)
            t, u = np.asarray(res["t"]), np.asarray(res["u"])
            late = t > 6.0
            if ctl.adaptations and all(m == "balance" for m, k in zip(res["mode"], late) if k):
                if ctl.observer.est.model_error == (0.3 if math.isnan(adapted) else adapted):
                    out.append(float(np.std(np.diff(u[late]))))
        return out

    on, off = roughness(0.1), roughness(float("nan"))
    assert len(on) >= 3 and len(off) >= 3, (on, off)
    assert np.median(on) < 0.4 * np.median(off), (on, off)


def test_adapted_model_error_is_live_without_restarting_the_estimator():
    # read at every step: a retune keeps the estimate (an estimator-group change starts a
    # new filter, which mid-balance would drop the velocity estimate)
    ctl = _controller("kourtikakis2014")
    est = ctl.observer.est
    ctl.update({"adapted_model_error": 0.2})
    assert ctl.observer.est is est and ctl.config.adapted_model_error == 0.2
    with pytest.raises(ValueError, match="adapted_model_error"):
        ctl.update({"adapted_model_error": -1.0})
    assert ctl.config.adapted_model_error == 0.2
    ctl.update({"kalman_model_error": 0.25})
    assert ctl.observer.est is not est


def test_refining_fits_count_on_the_near_singular_rig():
    """kourtikakis2014's overlay: model_adapt_threshold 0.01. At theta3 +25 %, theta3^2 /
    (theta1 theta2) = 0.97, so det D moves 30 x as much as theta1, and the fits after the
    first adoption (1-3 % changes) are what brings det D right. These are the runs of the
    sweep's first 96 seeds at that point that fail with the default 0.05 on the machine
    these figures were taken on (AMD EPYC): with 0.01 all 7 pass there, 6 of 7 with x0 moved
    by 1e-9..1e-3 relative (with 0.05: 0 of 7, and 3-5 of 7 moved; they are chaotic runs).
    Over 192 runs at the top 6 fail instead of 9, over 96 toward mid 6 instead of 10."""
    assert ControllerConfig.for_plant("kourtikakis2014").model_adapt_threshold == 0.01
    runs = [("top", 22), ("top", 111), ("top", 186), ("mid", 27), ("mid", 37), ("mid", 73),
            ("mid", 85)]
    out = [rb.run_point(("kourtikakis2014", t, "theta3", 0.25, i, 10.0, {})) for t, i in runs]
    assert all(r["error"] is None for r in out), out
    assert sum(r["success"] for r in out) >= 5, out
