"""Robustness-bench perturbations (pure functions) and a handful of closed-loop points.

Behaviour that can fail: the nominal plant must be caught and held, a dead actuator must not
be; the perturbation helpers are checked against hand-computed values. No timing asserts.
"""
import math
import random

import pytest

from pendubot_tools.bench import perturb
from pendubot_tools.bench import robustness as rb
from pendubot_control import PendubotController
from pendubot_model import load_plant


def test_lumped_and_friction_perturbations():
    p = load_plant("kourtikakis2014")
    q = perturb.perturb_lumped(p, 2, -0.25)
    assert q.theta[2] == pytest.approx(0.75 * p.theta[2])
    assert q.theta[:2] == p.theta[:2]
    f = perturb.add_friction(p, 2.0)
    (v1, v2), (c1, c2) = perturb.reference_friction(p)
    assert f.fv == pytest.approx((2 * v1, 2 * v2)) and f.fc == pytest.approx((2 * c1, 2 * c2))
    # 'x1' is Block's assumed friction carried by the gravity torques: the shoulder's Coulomb
    # friction is the same 1.9 % of the torque that holds the arm out on every rig (scaled
    # by u_max it would be 39 % on quanser_mck, whose actuator is 39 x its gravity torque)
    share = []
    for rig in ("block1996_energy", "kourtikakis2014", "quanser_mck"):
        pl = load_plant(rig)
        share.append(perturb.reference_friction(pl)[1][0]
                     / (pl.gravity * (pl.theta[3] + pl.theta[4])))
    assert share == pytest.approx([0.1 / 5.1724] * 3, rel=1e-3)


def test_physical_perturbation_matches_yaml_at_zero():
    p = load_plant("kourtikakis2014_physical")
    phys = perturb.physical_params("kourtikakis2014_physical")
    assert phys is not None and perturb.physical_params("kourtikakis2014") is None
    same = perturb.perturb_physical(p, phys, "m2", 0.0)
    assert same.theta == pytest.approx(p.theta)
    heavier = perturb.perturb_physical(p, phys, "m2", 0.25)
    assert heavier.theta[4] == pytest.approx(1.25 * p.theta[4])  # th5 = m2 lc2


def test_lag_pulses():
    # tau y' = u - y from 0 with u = 1 over h = tau: 1 - e^-1
    assert perturb.lag_step(0.0, 1.0, 0.01, 0.01) == pytest.approx(1 - math.exp(-1))
    assert perturb.lag_step(0.3, 1.0, 0.01, 0.0) == 1.0
    pulses = perturb.pulse_train(random.Random(1), 10.0, 3, 2.0, 0.05)
    assert len(pulses) == 3 and all(abs(a) == 2.0 for _, a, _ in pulses)
    tc, a, w = pulses[0]
    assert perturb.pulse_value([(tc, a, w)], tc) == pytest.approx(a)
    assert perturb.pulse_value([(tc, a, w)], tc + w) == pytest.approx(a * math.exp(-0.5))
    assert perturb.pulse_value([(tc, a, w)], tc + 5 * w) == 0.0


def _balance_run(gain=1.0, delay=0.0, T=3.0):
    """Start 0.05 rad off the top in balance mode (independent of the swing-up tuning)."""
    p = load_plant("block1996_energy")
    ctl = PendubotController(p, {"rate": 500.0, "start_mode": "balance", "target": "top"})
    pert = perturb.Perturbation(gain=gain, delay=delay)
    res = perturb.run(p, ctl, pert, x0=(math.pi + 0.05, -0.05, 0.0, 0.0), T=T)
    return perturb.success(res, ctl.setpoint[0])


def test_nominal_balance_succeeds_and_dead_actuator_fails():
    assert _balance_run(gain=1.0)
    assert not _balance_run(gain=0.0)  # -100 % actuator: the arm falls


def test_path_actuator_is_hidden_from_the_controller():
    """Gain and lag act on the plant's torque, not on the effort the samples carry."""
    pert = perturb.Perturbation(gain=0.5, lag_tau=0.01)
    a = perturb.PathActuator(pert)
    assert a.command(2.0, 0.0) == 1.0
    # the lag from rest: after one tau at a held 1.0, 1 - e^-1 (in 10 steps of tau / 10)
    y = [a.torque(1.0, 0.001 * k, 0.001) for k in range(10)]
    assert y[-1] == pytest.approx(1 - math.exp(-1)) and all(b > c for b, c in zip(y[1:], y))
    # in the closed loop: a 20 ms lag changes the true motion, the controller's own record of
    # its command stays what it commanded
    p = load_plant("block1996_energy")
    runs = []
    for tau in (0.0, 0.02):
        ctl = PendubotController(p, {"rate": 500.0, "start_mode": "balance", "target": "top"})
        runs.append(perturb.run(p, ctl, perturb.Perturbation(lag_tau=tau),
                                x0=(math.pi + 0.05, -0.05, 0.0, 0.0), T=0.2))
    assert runs[0]["u"][0] == runs[1]["u"][0]
    n = min(len(runs[0]["x"]), len(runs[1]["x"]))
    dq = max(abs(a[i] - b[i]) for a, b in zip(runs[0]["x"][:n], runs[1]["x"][:n])
             for i in (0, 1))
    assert dq > 3e-3  # an angle 3-9 mrad apart somewhere in the 0.2 s (0 without the lag)


def test_sweep_points_and_runner():
    pts = rb.points()
    assert ("block1996_energy", "top", "nominal", 0.0) in pts
    assert not any(c in perturb.PHYSICAL_NAMES for r, _, c, _ in pts if r == "quanser_mck")
    res = rb.run_point(("block1996_energy", "top", "actuator", -1.0, 0, 2.0, {"rate": 200.0}))
    assert res["error"] is None and res["success"] is False
    s = rb.summarise([res, dict(res, success=True, run=1)])
    assert s["fractions"][("block1996_energy", "top")]["actuator"][-1.0] == 0.5


def test_disturbances_scale_with_the_rigs_gravity_torque():
    """Input noise and pulses are defined on Block's rig (sigma / u_max, N*m) and carried to
    another rig by the ratio of the gravity torques g (theta4 + theta5), not by u_max."""
    block, quanser = load_plant("block1996_energy"), load_plant("quanser_mck")
    assert perturb.torque_scale(block) == pytest.approx(1.0)
    rng = random.Random(0)
    p, _ = rb.make_perturbation(block, "input_noise", 0.05, rng, 10.0)
    assert p.input_noise == pytest.approx(0.05 * block.u_max)          # as defined there
    p, _ = rb.make_perturbation(block, "pulses", 2.0, rng, 10.0)
    assert all(abs(a) == pytest.approx(2.0 / block.input_gain) for _, a, _ in p.pulses)
    # quanser_mck: its 9.5 N*m actuator is 39 x its 0.24 N*m gravity torque
    g = lambda pl: pl.gravity * (pl.theta[3] + pl.theta[4]) * pl.input_gain  # noqa: E731
    p, _ = rb.make_perturbation(quanser, "input_noise", 0.05, rng, 10.0)
    assert p.input_noise * quanser.input_gain == pytest.approx(
        0.05 * block.u_max * block.input_gain * g(quanser) / g(block))
    assert p.input_noise < 0.1 * 0.05 * quanser.u_max


@pytest.mark.parametrize("rig,target,criterion,level", [
    ("block1996_energy", "top", "nominal", 0.0),       # settles: ends early, succeeds
    ("quanser_mck", "mid", "theta2", 0.25),            # settles at mid
    ("block1996_energy", "top", "friction", 5.0),      # fails: never settles
    ("block1996_energy", "top", "pulses", 1.0),        # not before its last pulse
    ("block1996_energy", "top", "vel_noise", 0.05)])   # random to the end: never stops
def test_a_run_ends_early_only_once_settled_and_with_the_full_runs_outcome(
        rig, target, criterion, level):
    job = (rig, target, criterion, level, 0, 10.0, {"rate": 500.0}, "graph")
    early, full = rb.run_point(job + (True,)), rb.run_point(job + (False,))
    assert early["error"] is None and full["settled_at"] is None
    assert early["success"] == full["success"]
    if criterion == "vel_noise" or not full["success"]:
        assert early["settled_at"] is None
    else:
        assert early["settled_at"] is not None and early["settled_at"] < 9.0
    if criterion == "pulses" and early["settled_at"] is not None:
        pert, _ = rb.make_perturbation(load_plant(rig), criterion, level, random.Random(
            __import__("zlib").crc32(f"{rig}|{target}|{criterion}|{level}|0".encode())), 10.0, None)
        assert early["settled_at"] > max(tc for tc, _, _ in pert.pulses)


def test_settled_waits_while_the_error_grows():
    pert = perturb.Perturbation()
    s = perturb.Settled((math.pi, 0.0), pert, q_tol=0.05, dq_tol=0.5, hold=0.5)
    # an error that keeps growing (slowly, and within the tolerance all along): never settled
    grow = [s(0.002 * k, (math.pi + 1e-3 * 1.02 ** (0.01 * k), 0.0, 0.0, 0.0), "balance")
            for k in range(400)]
    assert not any(grow)
    s = perturb.Settled((math.pi, 0.0), pert, q_tol=0.05, dq_tol=0.5, hold=0.5)
    steady = [s(0.002 * k, (math.pi + 1e-3 * math.cos(0.3 * k), 0.0, 0.0, 0.0), "balance")
              for k in range(400)]
    assert any(steady) and not any(steady[:250])   # after 0.5 s of it, not before
    # swinging up (or a noisy path) never counts
    s = perturb.Settled((math.pi, 0.0), perturb.Perturbation(input_noise=0.1))
    assert not any(s(0.002 * k, (math.pi, 0.0, 0.0, 0.0), "balance") for k in range(2000))


def test_part5_targets_count_every_seed_rig_point_and_name_the_misses():
    # the target groups as the bench prints them: a point is met only at success fraction 1, the
    # physical rig and other criteria do not count, and a group with no point run is left out
    results = []
    for rig in rb.SEED_RIGS + rb.PHYSICAL_RIGS:
        for tgt in rb.TARGETS:
            for crit in ("theta1", "theta5", "friction"):
                for lv in (-0.25, 0.25, 5.0):
                    for run in range(2):
                        miss = (rig, tgt, crit, lv, run) == ("kourtikakis2014", "top", "theta5",
                                                             0.25, 1)
                        results.append({"rig": rig, "target": tgt, "criterion": crit,
                                        "level": lv, "run": run,
                                        "success": crit == "friction" or not miss})
    results.append({"rig": "block1996_energy", "target": "top", "criterion": "friction",
                    "level": 5.0, "run": 0, "success": False})
    v = {g["name"]: g for g in rb.targets(rb.summarise(results))}
    assert set(v) == {"every theta +-25 %"}   # no +-12.5 % or delay point ran
    g = v["every theta +-25 %"]
    assert (g["passed"], g["points"], g["met"]) == (23, 24, False)  # 3 rigs x 2 x 2 x 2
    assert g["fails"] == ["kourtikakis2014/top theta5 +0.25 0.50"]
    assert (g["runs"], g["failed_runs"]) == (48, 1)
    results = [r for r in results if not (r["criterion"] == "theta5" and r["run"] == 1)]
    g = rb.targets(rb.summarise(results))[0]
    assert g["met"] and g["passed"] == g["points"] == 24 and g["fails"] == []
    assert (g["runs"], g["failed_runs"]) == (36, 0)   # every theta5 point down to 1 run
