"""The trajectory swing-up: the collocation optimiser (trajopt), the TVLQR law along it
(laws/trajectory) with its funnel fallback and parameters, and `pendubot design
--trajectory` (pure; no ROS)."""
import math

import numpy as np
import pytest

from pendubot_control import PendubotController, closed_loop, trajopt
from pendubot_control.laws import trajectory as trajectory_law
from pendubot_control.parameters import ControllerConfig
from pendubot_model import load_plant

RIG = "kourtikakis2014"


@pytest.fixture(scope="module")
def plant():
    return load_plant(RIG)


@pytest.fixture(scope="module")
def coarse(plant):
    """A coarse optimisation (the test's budget): 12 intervals, 1 s, one guess."""
    return trajopt.optimise(plant, "top", T=1.0, N=12, swings=(0,))


def test_optimiser_obeys_the_model_the_limit_and_the_ends(plant, coarse):
    tr = coarse
    assert tr.defect < 1e-6
    assert np.max(np.abs(tr.u)) <= 0.8 * plant.u_max + 1e-9
    assert np.allclose(tr.x[0], 0.0) and tr.u[0] == 0.0
    assert np.allclose(tr.x[-1], [math.pi, 0.0, 0.0, 0.0], atol=1e-9)
    # independent of the collocation: RK4 on the model with the piecewise linear input
    # from each knot lands near the next knot (the scheme's error on a coarse grid)
    assert tr.knot_miss(plant) < 0.05
    assert tr.cost > 0


def test_knot_miss_is_the_model_integrated_from_knot_to_knot(plant, coarse):
    # a knot moved by 0.1 rad: the model from the knot before misses it by that much
    tr = coarse
    base = tr.knot_miss(plant)
    x = tr.x.copy()
    x[5, 1] += 0.1
    moved = trajopt.Trajectory(tr.t, x, tr.u, tr.target, tr.model)
    assert base < 0.05 and moved.knot_miss(plant) > 0.1 - base



def test_refine_starts_the_fine_grid_from_the_coarse_solution(plant, coarse):
    """Mesh refinement: the 12-interval solution, sampled at 24 intervals, leads the fine
    solve to a feasible trajectory that the model follows more closely (knot miss); a guess
    of another duration is refused."""
    fine = trajopt.optimise(plant, "top", T=1.0, N=24, guess=coarse)
    assert fine.defect < 1e-6 and len(fine.t) == 25
    assert fine.weights["refined_from"] == 12
    assert fine.knot_miss(plant) < coarse.knot_miss(plant)
    assert np.allclose(fine.x[-1], [math.pi, 0.0, 0.0, 0.0], atol=1e-9)
    with pytest.raises(ValueError, match="T = 1.2 s"):
        trajopt.optimise(plant, "top", T=1.2, N=24, guess=coarse)
    with pytest.raises(ValueError, match="w_du"):
        trajopt.optimise(plant, "top", T=1.0, N=12, w_du=-1.0)



def test_arrive_by_holds_the_knots_near_the_goal_from_then_on(plant):
    """arrive_by: every knot from that time on lies within ARRIVE_BOX of the goal, where the
    unbounded optimum is still swinging link 2 (1.2 rad off at 0.7 s); it costs more. An
    arrival time outside (0, T) is refused."""
    free = trajopt.optimise(plant, "top", T=1.4, N=14, swings=(0,))
    tr = trajopt.optimise(plant, "top", T=1.4, N=14, swings=(0,), arrive_by=0.7)
    assert tr.defect < 1e-6 and tr.weights["arrive_by"] == 0.7
    late = tr.t >= 0.7 - 1e-12
    box = np.asarray(trajopt.ARRIVE_BOX)
    assert np.any(np.abs(free.x[late, :2] - [math.pi, 0.0]) > box + 0.1)
    err = np.abs(tr.x[late, :2] - [math.pi, 0.0])
    assert np.all(err <= box + 1e-9), err
    assert tr.cost > free.cost
    with pytest.raises(ValueError, match="arrive_by"):
        trajopt.optimise(plant, "top", T=1.0, N=12, arrive_by=1.0)

def _controller(plant, **cfg):
    base = {"rate": 500.0, "target": "top", "swingup_method": "trajectory",
            "model_adapt": False}
    base.update(cfg)
    return PendubotController(plant, ControllerConfig.for_plant(plant.name, base))


def test_shipped_trajectories_are_for_their_plants():
    for rig in ("block1996_energy", "kourtikakis2014", "quanser_mck"):
        for target in ("top", "mid"):
            tr = trajopt.Trajectory.load(trajectory_law.shipped(rig, target))
            tr.check_model(load_plant(rig))
            # solved: defects far below the scheme's own error against the dynamics
            # (knot_miss, 1e-3 rad and more)
            assert tr.target == target and tr.defect < 1e-5
            # and on a grid that resolves the motion (the design command warns above 0.01;
            # kourtikakis2014 mid on 30 intervals misses by 0.16 and costs twice the torque
            # in flight)
            assert tr.knot_miss(load_plant(rig)) < 0.015, (rig, target)


@pytest.mark.parametrize("x0", [(0.0, 0.0, 0.0, 0.0), (0.03, -0.04, 0.0, 0.0),
                                (-0.04, 0.05, 0.1, -0.1)])
def test_tvlqr_tracks_from_a_perturbed_start_and_hands_over(plant, x0):
    ctl = _controller(plant)
    law = ctl.parts["trajectory"]
    r = closed_loop.run(plant, ctl, x0=x0, T=3.0)
    modes = r["mode"]
    assert not law.fallen, law.V
    assert modes[-1] == "balance"
    i = modes.index("balance")
    tau = r["t"][i] - law.t0
    assert tau >= law.plan.T - 0.01  # the hand-over is at the trajectory's end, not before
    e = r["x"][-1] - np.array([math.pi, 0.0, 0.0, 0.0])
    assert np.max(np.abs(e[:2])) < 0.05
    # it followed the nominal: the largest angle error on the way is well inside the funnel
    sel = (r["t"] - law.t0) < law.plan.T
    x_nom, _ = law.traj.sample(plant, r["t"][sel] - law.t0)
    err = np.abs(np.remainder(r["x"][sel, :2] - x_nom[:, :2] + np.pi, 2 * np.pi) - np.pi)
    assert err.max() < 0.3


def test_funnel_fallback_to_the_energy_method(plant):
    ctl = _controller(plant)
    law = ctl.parts["trajectory"]
    r = closed_loop.run(plant, ctl, x0=(1.2, -1.0, 0.0, 0.0), T=0.2)
    assert law.fallen and law.phase != "track"
    assert r["mode"][-1] == "swingup"

    # pushed far off on the way: a torque pulse of the full limit for 0.1 s
    class Pulse:
        def command(self, u, t):
            return u

        def torque(self, u, t, h):
            return u + (plant.u_max if 0.3 <= t < 0.4 else 0.0)

    ctl = _controller(plant)
    law = ctl.parts["trajectory"]
    closed_loop.run(plant, ctl, T=0.6, actuator=Pulse())
    assert law.fallen and law.V > law.rho


def test_parameters_refused_with_a_reason(plant, tmp_path):
    ctl = _controller(plant)
    for changes, words in (({"trajectory_file": "a.txt"}, ".json"),
                           ({"trajectory_rho": -1.0}, "outside"),
                           ({"trajectory_R": 0.0}, "outside"),
                           ({"trajectory_Q": [1.0, 1.0]}, "needs 4"),
                           ({"trajectory_file": str(tmp_path / "none.json")}, "cannot read")):
        with pytest.raises(ValueError, match=words):
            ctl.update(changes)
    assert ctl.config.trajectory_file == ""


def test_design_command_writes_a_file_that_loads_and_another_plant_refuses_it(tmp_path):
    from pendubot_tools import design_cli

    out = tmp_path / "k.json"
    rc = design_cli.main(["--trajectory", "--plant", RIG, "--target", "top", "--time", "1.0",
                          "--knots", "12", "-o", str(out)])
    assert rc == 0 and out.is_file() and out.with_suffix(".png").is_file()
    tr = trajopt.Trajectory.load(out)
    tr.check_model(load_plant(RIG))
    assert tr.model["name"] == RIG and len(tr.t) == 13
    # the controller on this plant takes it ...
    ctl = _controller(load_plant(RIG), trajectory_file=str(out))
    assert ctl.parts["trajectory"].traj.T == pytest.approx(1.0)
    # ... another plant's refuses it, saying why
    other = load_plant("quanser_mck")
    with pytest.raises(ValueError, match="made for model 'kourtikakis2014'"):
        _controller(other, trajectory_file=str(out))
    # and a file toward the other target
    with pytest.raises(ValueError, match="goes to top"):
        _controller(load_plant(RIG), trajectory_file=str(out), target="mid")
    # mesh refinement from the command line: solved on 6 intervals, then on 12 from it
    ref = tmp_path / "r.json"
    assert design_cli.main(["--trajectory", "--plant", RIG, "--target", "top", "--time", "1.0",
                            "--knots", "12", "--coarse-knots", "6", "-o", str(ref)]) == 0
    assert trajopt.Trajectory.load(ref).weights["refined_from"] == 6
    assert design_cli.main(["--trajectory", "--plant", RIG, "--target", "top",
                            "--coarse-knots", "2", "-o", str(ref)]) == 2



@pytest.mark.parametrize("flags, words", [
    (["--guesses", "a,b"], "--guesses: comma-separated integers, got 'a,b'"),
    (["--coarse-knots", "x"], "--coarse-knots: 0, or intervals of at least 4 each, got 'x'"),
    (["-o", "t.yaml"], "-o: a trajectory file is a .json, got 't.yaml'"),
])
def test_design_command_refuses_bad_flags_saying_why(flags, words, capsys):
    from pendubot_tools import design_cli

    argv = ["--trajectory", "--plant", RIG, "--target", "top", "-o", "t.json"] + flags
    assert design_cli.main(argv) == 2
    assert capsys.readouterr().err.strip() == f"pendubot design: error: {words}"


def test_the_estimator_trusts_the_model_more_while_the_trajectory_is_tracked(plant):
    """trajectory_model_error while the law tracks (phase track), kalman_model_error once it
    is not (here: balance after the catch); nan keeps kalman_model_error throughout."""
    ctl = _controller(plant)
    cfg = ctl.config
    assert cfg.trajectory_model_error == 0.1 and cfg.kalman_model_error == 0.3
    closed_loop.run(plant, ctl, x0=(0.0, 0.0, 0.0, 0.0), T=0.3)
    assert ctl.mode == "swingup" and ctl.observer.est.model_error == 0.1
    ctl.reset()
    ctl.set_mode("balance")
    closed_loop.run(plant, ctl, x0=(math.pi, 0.0, 0.0, 0.0), T=0.3)
    assert ctl.mode == "balance" and ctl.observer.est.model_error == 0.3
    same = _controller(plant, trajectory_model_error=math.nan)
    closed_loop.run(plant, same, x0=(0.0, 0.0, 0.0, 0.0), T=0.3)
    assert same.mode == "swingup" and same.observer.est.model_error == 0.3


def test_default_method_builds_no_trajectory(plant):
    ctl = PendubotController(plant, ControllerConfig.for_plant(RIG))
    assert ctl.config.swingup_method == "energy"
    assert ctl.parts["trajectory"].plan is None


def test_an_adopted_model_keeps_the_trajectory_and_relinearises(plant):
    from pendubot_control.controller import _Built

    ctl = _controller(plant, model_adapt=True)
    old = ctl._b
    law = old.parts["trajectory"]
    fitted = plant.replace(theta=tuple(v * (1.1 if i == 1 else 1.0)
                                       for i, v in enumerate(plant.theta)),
                           name=f"{plant.name}[adapted]")
    nb = _Built(fitted, old.cfg, old)      # what adoption builds on a fit
    new = nb.parts["trajectory"]
    assert new.traj is law.traj            # the trajectory in flight is kept ...
    assert not np.allclose(new.plan.K, law.plan.K)  # ... and the plan is the new model's
    with pytest.raises(ValueError, match="made for model"):
        law.traj.check_model(fitted)       # (a file would be refused for it)


def test_a_live_change_loads_but_does_not_optimise():
    other = load_plant("block1996_friction")  # no shipped trajectory
    assert not trajectory_law.shipped(other.name, "top").is_file()
    ctl = PendubotController(other, ControllerConfig.for_plant(other.name))
    with pytest.raises(ValueError, match="a live change does not optimise"):
        ctl.update({"swingup_method": "trajectory"})
    assert ctl.config.swingup_method == "energy"


# the reference at the top (pendubot bench quality --no-ros, 10 s): the energy
# swing-up with the estimator's plain noise model, (swing-up s, sum u^2 dt, std(du))
ENERGY_REFERENCE = {"block1996_energy": (0.644, 3.648, 0.108),
                    "kourtikakis2014": (0.562, 0.058, 0.010),
                    "quanser_mck": (1.175, 0.053, 0.011)}


@pytest.mark.parametrize("rig", sorted(ENERGY_REFERENCE))
def test_the_trajectory_swing_up_costs_a_third_of_the_torque_and_roughness(rig):
    """On the shipped trajectory (fine enough for the motion: knot_miss), at most 1/3 of the
    reference's torque cost and roughness, at most twice its swing-up time. A tracked
    trajectory is not chaotic like the energy pump: one run (measured, cost / roughness /
    time against the reference: block1996_energy 0.29 / 0.19 / 1.7x, kourtikakis2014
    0.32 / 0.23 / 1.8x, quanser_mck 0.10 / 0.19 / 0.9x; kourtikakis2014's cost is the
    closest to its bound, 5 % under it)."""
    from pendubot_tools.bench import quality
    m = quality.pure(rig, "top", config={"swingup_method": "trajectory"})
    t_ref, cost_ref, rough_ref = ENERGY_REFERENCE[rig]
    assert m["_final_mode"] == "balance", m
    assert m["swingup_time"] is not None and m["swingup_time"] <= 2.0 * t_ref, m
    assert m["integral_u2"] <= cost_ref / 3.0, m
    assert m["torque_smoothness"] <= rough_ref / 3.0, m
