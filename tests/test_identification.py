"""Identification (Block 1996 ch. 4) from pure-sim excitation runs of known plants.

Recovered-parameter tolerances: 2 % without friction and without quantisation;
5 % on theta and 20 % on the friction coefficients with friction AND 4096-count encoder
quantisation. The runs are made by identification.simulate_excitation (what a bag of the sim
graph in excitation mode holds: samples at 5 ms, ZOH input, RK4 at 1 ms).
"""

import math

import numpy as np
import pytest

from pendubot_control import excitation as ex
from pendubot_control import identification as idn
from pendubot_model import f, load_plant, simulate, total


def _run(plant, kind, duration, amplitude=None, quantised=False, **kw):
    amp = ex.thesis_amplitude(kind, plant) if amplitude is None else amplitude
    sig = ex.signal(kind, amp, chirp_duration=duration, **kw)
    return idn.simulate_excitation(plant, sig, duration, quantised=quantised)


def _max_err(errs, names):
    return max(abs(errs[n]) for n in names)


# --------------------------------------------------------------------------- excitation
def test_excitation_signals_match_the_thesis():
    block = load_plant("block1996_energy")
    assert ex.thesis_amplitude("step", block) == pytest.approx(2.5, rel=1e-3)   # v = 2.5 V
    assert ex.thesis_amplitude("sine", block) == pytest.approx(0.5, rel=1e-3)   # 0.5 sin 7.7t
    assert ex.default_amplitude("step", block.u_max) == pytest.approx(2.5)
    assert ex.default_amplitude("sine", block.u_max) == pytest.approx(0.5)
    s = ex.signal("sine", u_max=10.0)
    assert s(0.3) == pytest.approx(0.5 * math.sin(7.7 * 0.3))
    st = ex.signal("step", 2.5, t_on=0.1)
    assert st(0.05) == 0.0 and st(0.2) == 2.5
    c = ex.signal("chirp", 1.0, f0=0.5, f1=4.0, chirp_duration=4.0)
    tt = np.linspace(0, 4, 4001)
    y = np.array([c(t) for t in tt])
    assert np.max(np.abs(y)) <= 1.0 + 1e-12
    # instantaneous frequency sweeps f0 -> f1: zero crossings denser at the end
    zc = np.flatnonzero(np.diff(np.sign(y)) != 0)
    assert np.sum(tt[zc] > 3.0) > 2 * np.sum(tt[zc] < 1.0)
    assert c(4.0 + 0.3) == pytest.approx(c(0.3))          # repeats
    with pytest.raises(ValueError):
        ex.signal("square")


def test_energy_regressors_are_the_model_energy():
    """DL(q, dq) . theta == pendubot_model total energy (thesis 4.2-4.7 converted to our
    convention: the sin q1_h of eq. 4.4 becomes 1 - cos q1)."""
    p = load_plant("block1996_energy")
    rng = np.random.default_rng(1)
    X = rng.uniform(-4, 4, size=(50, 4))
    DL = idn.energy_regressors(X[:, :2], X[:, 2:], p.gravity)
    E = np.array([total(p, x) for x in X])
    np.testing.assert_allclose(DL @ np.asarray(p.theta), E, rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------- no friction, 2 %
@pytest.mark.parametrize("name", ["block1996_energy", "quanser_mck"])
def test_energy_method_recovers_theta(name):
    p = load_plant(name)
    d = _run(p, "step", 8.0)                          # thesis 4.2: step input
    res = idn.identify(d["t"], d["q"], d["u"], method="energy", reference=p)
    errs = res.relative_errors(p)
    print(name, "energy", {k: f"{100 * v:+.3f} %" for k, v in errs.items()})
    assert _max_err(errs, idn.THETA_NAMES) < 0.02
    assert res.stats["rms_q1"] < 0.01 and res.stats["rms_q2"] < 0.01
    assert res.q_sim.shape == d["q"].shape
    # the reported standard errors cover the actual errors, and are not vacuous
    err = np.abs(res.theta - np.asarray(p.theta))
    assert np.all(err < 3.0 * res.std_errors + 1e-4 * np.asarray(p.theta)), (err, res.std_errors)
    assert np.all(res.std_errors < 0.05 * np.asarray(p.theta)), res.std_errors
    assert "+-" in res.summary() and "jackknife" in res.summary()


@pytest.mark.parametrize("name", ["block1996_energy", "quanser_mck"])
def test_simulation_error_method_recovers_theta(name):
    p = load_plant(name)
    d = _run(p, "sine", 6.0)                          # thesis 4.3: 0.5 sin(7.7 t) (scaled)
    res = idn.identify(d["t"], d["q"], d["u"], method="simulation-error", reference=p,
                       segment=2.0, substeps=2, max_nfev=30)
    errs = res.relative_errors(p)
    print(name, "simulation-error", {k: f"{100 * v:+.3f} %" for k, v in errs.items()})
    assert _max_err(errs, idn.THETA_NAMES) < 0.02
    assert res.stats["rms_q1"] < 1e-3 and res.stats["rms_q2"] < 1e-3



def test_a_record_with_lost_samples_restarts_the_resimulation_after_each_gap():
    """Samples lost from the record (a recorder that fell behind a loaded machine: gaps of
    40 to 280 ms were seen in graph bags): make_run marks the grid points it fills inside
    each gap not valid, a segment starts after each gap, the gap's points weigh nothing
    and no energy window spans one, so theta is found as without the gaps (< 2 %; measured
    1e-8). Integrating through the gaps with the input held from before each one, the fit
    is far off (measured 43 %). (The resampled grid t0 + k Ts falls a rounding error before
    the samples; its input must be the sample's own, not the one before: taken one sample
    late, this fit was 2.4 % off.)"""
    p = load_plant("block1996_energy")
    d = _run(p, "sine", 6.0)
    t = np.asarray(d["t"])
    keep = np.ones(len(t), dtype=bool)
    for a, b in ((0.9, 1.18), (2.5, 2.56), (3.7, 3.86), (4.8, 4.85)):
        keep &= ~((t > a) & (t < b))
    tq, qq, uq = t[keep], np.asarray(d["q"])[keep], np.asarray(d["u"])[keep]
    run = idn.make_run(tq, qq, uq)
    assert run.valid is not None and 40 < int((~run.valid).sum()) < 120
    assert len(idn.segment_bounds(len(run.t), run.Ts, 2.0, run.valid)) >= 5
    res = idn.identify(tq, qq, uq, method="simulation-error", reference=p, segment=2.0,
                       substeps=2, max_nfev=30)
    assert _max_err(res.relative_errors(p), idn.THETA_NAMES) < 0.02
    # the same record with every grid point taken as real: integrated through the gaps
    blind = idn.make_run(tq, qq, uq)
    blind.valid = None
    init = idn.energy_method(blind, gravity=p.gravity, reference=p)
    off = idn.simulation_error_method(blind, init, segment=2.0, substeps=2, max_nfev=30,
                                      reference=p)
    assert _max_err(off.relative_errors(p), idn.THETA_NAMES) > 0.05


# ------------------------------------------------ friction + quantisation, 5 % / 20 %
@pytest.fixture(scope="module")
def friction_fit():
    p = load_plant("block1996_friction")
    d = _run(p, "chirp", 6.0, amplitude=1.0, quantised=True)   # 1 V chirp 0.2 -> 5 Hz
    energy = idn.identify(d["t"], d["q"], d["u"], method="energy", friction=True, reference=p)
    simerr = idn.identify(d["t"], d["q"], d["u"], method="simulation-error", friction=True,
                          reference=p, segment=2.0, substeps=2, max_nfev=30, name="fit")
    return p, d, energy, simerr


def test_friction_and_quantisation(friction_fit):
    p, d, energy, simerr = friction_fit
    # the data really are quantised
    step = 2 * math.pi / 4096
    assert np.allclose(d["q"] / step, np.round(d["q"] / step))
    e_errs = energy.relative_errors(p)
    s_errs = simerr.relative_errors(p)
    print("energy + friction", {k: f"{100 * v:+.2f} %" for k, v in e_errs.items()})
    print("simulation-error + friction", {k: f"{100 * v:+.2f} %" for k, v in s_errs.items()})
    # energy method: theta fine, friction only roughly (as the thesis found, App. A)
    assert _max_err(e_errs, idn.THETA_NAMES) < 0.05
    # simulation error from the energy estimate: theta 5 %, friction 20 %
    assert _max_err(s_errs, idn.THETA_NAMES) < 0.05
    assert _max_err(s_errs, idn.FRICTION_NAMES) < 0.20
    # residual ~ quantisation noise: rms about 1/sqrt(12) count
    counts = simerr.residuals / step
    assert np.sqrt(np.mean(counts ** 2)) < 0.6


def test_written_yaml_loads_and_has_the_same_dynamics(friction_fit, tmp_path):
    p, d, _, res = friction_fit
    path = tmp_path / "fit.yaml"
    idn.write_plant_yaml(res, path, name="fit", reference=p)
    q = load_plant(str(path))
    assert q.name == "fit" and q.input_unit == p.input_unit
    assert q.input_gain == p.input_gain and q.u_max == p.u_max
    assert q.counts_per_rev == p.counts_per_rev and q.sample_period == p.sample_period
    np.testing.assert_allclose(q.theta, res.theta, rtol=1e-12)
    np.testing.assert_allclose(q.fv + q.fc, tuple(res.fv) + tuple(res.fc), rtol=1e-12)
    assert q.gravity == pytest.approx(p.gravity) and q.friction_eps == p.friction_eps
    rng = np.random.default_rng(2)
    for x in rng.uniform(-3, 3, size=(20, 4)):
        u = float(rng.uniform(-5, 5))
        np.testing.assert_allclose(f(q, x, u), f(res.plant, x, u), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(f(q, x, u), f(p, x, u), rtol=0.05, atol=0.05)
    # and a 2 s free swing from the side looks like the true plant's
    x0 = [1.0, -0.5, 0.0, 0.0]
    _, Xq, _ = simulate(q, x0, lambda t, x: 0.0, 2.0, h=1e-3)
    _, Xp, _ = simulate(p, x0, lambda t, x: 0.0, 2.0, h=1e-3)
    assert np.max(np.abs(Xq[:, :2] - Xp[:, :2])) < 0.02


def test_yaml_without_reference_plant(tmp_path):
    p = load_plant("quanser_mck")
    d = _run(p, "step", 6.0)
    res = idn.identify(d["t"], d["q"], d["u"], method="energy")          # N*m, no rig data
    path = tmp_path / "bare.yaml"
    idn.write_plant_yaml(res, path)
    q = load_plant(str(path))
    assert q.input_unit == "N*m" and "link_lengths" in q.assumed
    assert q.link_lengths[0] == pytest.approx(p.theta[2] / p.theta[4], rel=0.03)  # l1 = th3/th5


def test_identify_cli_simulate_and_bag(tmp_path, capsys):
    from pendubot_tools import identify_cli
    bag = tmp_path / "run_bag"
    out = tmp_path / "sim.yaml"
    rep = tmp_path / "report"
    rc = identify_cli.main(["--simulate", "block1996_energy", "--excitation", "step",
                            "--duration", "6", "--unit-of", "block1996_energy",
                            "--write-bag", str(bag), "-o", str(out), "--report", str(rep)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "relative error vs block1996_energy" in text
    assert load_plant(str(out)).input_unit == "V"
    assert (rep / "fit.txt").is_file()
    assert (rep / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the same run read back from the bag (N*m on the topic -> volts via --unit-of)
    out2 = tmp_path / "bag.yaml"
    rc = identify_cli.main([str(bag), "--method", "energy", "--unit-of", "block1996_energy",
                            "--plant-name", "from_bag", "-o", str(out2)])
    assert rc == 0
    a, b = load_plant(str(out)), load_plant(str(out2))
    assert b.name == "from_bag"
    np.testing.assert_allclose(a.theta, b.theta, rtol=1e-6)
    np.testing.assert_allclose(b.theta, load_plant("block1996_energy").theta, rtol=0.02)
    assert identify_cli.main([str(tmp_path / "missing_bag")]) == 2
