"""Swing-up by time-varying LQR along an optimised trajectory (``trajopt``, ``tvlqr``),
swing-up method ``trajectory``.

The trajectory (hanging at rest -> the target's equilibrium) is the file
``trajectory_file``, or with it empty the shipped config/trajectories/<plant>_<target>.json,
or, when there is none, optimised when the controller is built with this method
(trajectory_time, trajectory_knots; a live change that would need an optimisation is
refused instead: it would stall the loop). A file made for another model is refused with
the reason.

At each entry of the swing-up the trajectory starts (tau = 0 at the entry's first step) and
the law tracks it, u = u0(tau) - K(tau) (x - x0(tau)) (angle errors wrapped), in phase
``track``, in which the controller runs no catch test. From the trajectory's end (phase
``arrive``) the last gain, the infinite-horizon LQR at the goal, holds and the catch test
hands over to the balance law as for every method.

Funnel rule: the law falls back to the energy method (the ``energy`` law, for the rest of
this entry of the swing-up) at the first step where

    (x - x0(tau))' S(tau) (x - x0(tau)) > trajectory_rho

(S: the TVLQR cost-to-go), or when no catch came HOLD_AFTER s after the trajectory's end.
A swing-up entered away from the trajectory's start (after a fall from balance, a reset
while moving) fails the rule at its first step and is the energy method's.

Estimator: while the law tracks (phases ``track`` and ``arrive``) the estimator's relative
model error is ``trajectory_model_error`` instead of kalman_model_error (the controller sets
it at each step): the TVLQR feeds the estimate back at every step, and on a fast swing the
estimate's noise is most of the input's roughness; off the plan (the energy fallback) and
in balance the estimator is as configured.

Model adaptation: on an adopted model the trajectory is kept (it is already being flown,
and a new optimisation would start from another state) and the plan is re-linearised on
the new model; the funnel rule decides whether the nominal inputs still do.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pendubot_model.paramspec import ParamSpec

from .. import trajopt, tvlqr
from .base import Law, LawSpec

# s after the trajectory's end without a catch: fall back to the energy method
HOLD_AFTER = 1.0
# the phases in which the law follows the plan (trajectory_model_error applies)
TRACKING_PHASES = ("track", "arrive")


def _file_ok(v: str):
    if v and not v.endswith(".json"):
        return "a trajectory file is a .json (pendubot design --trajectory), or '' (shipped)"
    return None


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="trajectory", **k)


PARAMS = (
    _P("trajectory_file", "", "string",
       "swing-up method trajectory: the trajectory file (JSON of pendubot design "
       "--trajectory); '' = config/trajectories/<plant>_<target>.json when shipped, else "
       "optimised on the plant at start-up; a file made for another model is refused",
       validator=_file_ok),
    _P("trajectory_time", 1.5, "double",
       "swing-up method trajectory: duration T of a trajectory optimised at start-up, s "
       "(a file has its own)", range=(0.3, 10.0, 0.0)),
    _P("trajectory_knots", 30, "integer",
       "swing-up method trajectory: collocation intervals of a trajectory optimised at "
       "start-up", range=(8, 200)),
    _P("trajectory_Q", [10.0, 10.0, 1.0, 1.0], "double_array",
       "swing-up method trajectory: TVLQR state weights of the cost int e' Q e + R du^2 dt, "
       "[q1, q2, dq1, dq2]",
       length=(4,), range=(0.0, 1e6, 0.0)),
    _P("trajectory_R", 100.0, "double",
       "swing-up method trajectory: TVLQR input weight R on (du / theta4 g0)^2 (the input "
       "relative to link 1's gravity torque: the same meaning on every rig)",
       range=(1e-6, 1e6, 0.0), lo_open=True),
    _P("trajectory_model_error", 0.1, "double",
       "swing-up method trajectory: the estimator's relative model error "
       "(kalman_model_error) while the trajectory is tracked (phases track, arrive): the "
       "TVLQR feeds back the estimate at every step, so its noise is the input's roughness; "
       "nan = kalman_model_error throughout", range=(0.0, 100.0, 0.0), nan_ok=True),
    _P("trajectory_rho", 10.0, "double",
       "swing-up method trajectory: tracking funnel; fall back to the energy method once "
       "the TVLQR cost-to-go (x - x0)' S (x - x0) exceeds it (0 = from the start)",
       range=(0.0, 1e6, 0.0)),
)

# optimised trajectories of this process, by (model, target, T, N)
_CACHE: dict = {}


def shipped(plant_name: str, target: str) -> Path:
    """config/trajectories/<plant>_<target>.json (it may not exist)."""
    from pendubot_model import config_dir

    return config_dir() / "trajectories" / f"{plant_name}_{target}.json"


def source(model, p, target: str, plant_name: str, live: bool) -> trajopt.Trajectory:
    """The trajectory of the parameters (module docstring); ValueError(reason) if refused.
    ``live``: a change while running, which loads a file but does not optimise (seconds of
    optimisation in the loop's parameter callback would stall the loop)."""
    path = Path(p.trajectory_file) if p.trajectory_file else shipped(plant_name, target)
    if p.trajectory_file or path.is_file():
        traj = trajopt.Trajectory.load(path)
        if traj.target != target:
            raise ValueError(f"trajectory_file: {path} goes to {traj.target}, the target is "
                             f"{target}")
        try:
            traj.check_model(model)
        except ValueError as exc:
            raise ValueError(f"trajectory_file: {path}: {exc}") from None
        return traj
    key = (repr(trajopt.model_record(model)), target, p.trajectory_time, p.trajectory_knots)
    if key not in _CACHE and live:
        raise ValueError(f"trajectory_file: no trajectory for {plant_name} toward {target} "
                         f"({path} does not exist), and a live change does not optimise one: "
                         f"make it with `pendubot design --trajectory --plant {plant_name} "
                         f"--target {target} -o FILE.json`, or start with swingup_method "
                         "trajectory")
    if key not in _CACHE:
        _CACHE[key] = trajopt.optimise(model, target, T=p.trajectory_time,
                                       N=p.trajectory_knots)
    return _CACHE[key]


class TrajectoryLaw(Law):
    """TVLQR along the plan, the energy law when outside the funnel (module docstring).
    ``plan`` None: the method is not selected (nothing was built)."""

    def __init__(self, plan, traj, energy, rho: float, R_native: float):
        self.plan, self.traj, self.energy, self.rho = plan, traj, energy, rho
        self.R_native = R_native
        self.reset()

    def reset(self) -> None:
        self.entry = None
        self.t0 = None
        self.fallen = False
        self.phase = ""
        self.V = math.nan

    def carry(self, old) -> None:
        if isinstance(old, TrajectoryLaw):
            self.entry, self.t0, self.fallen = old.entry, old.t0, old.fallen

    def energy_target(self, ctx) -> float:
        return self.energy.energy_target(ctx) if self.fallen else ctx.E_sp

    def tracking(self, tau: float, x):
        """(u, V): the TVLQR input and the funnel value at tau (linear in tau between the
        grid points)."""
        pl = self.plan
        s = min(max(tau / pl.Ts, 0.0), len(pl.tau) - 1.0)
        i = min(int(s), len(pl.tau) - 2)
        a = s - i
        x0 = (1 - a) * pl.x0[i] + a * pl.x0[i + 1]
        e = np.asarray(x, dtype=float) - x0
        e[:2] = np.remainder(e[:2] + math.pi, 2 * math.pi) - math.pi
        K = (1 - a) * pl.K[i] + a * pl.K[i + 1]
        S = pl.S[i] if a < 0.5 else pl.S[i + 1]
        u0 = (1 - a) * pl.u0[i] + a * pl.u0[i + 1]
        return float(u0 - K @ e), float(e @ S @ e)

    def __call__(self, t, x, ctx) -> float:
        if ctx.entry != self.entry:  # a new swing-up: the trajectory starts now
            self.entry, self.t0, self.fallen = ctx.entry, t, self.plan is None
        tau = t - self.t0
        if not self.fallen:
            u, self.V = self.tracking(tau, x)
            if self.V > self.rho or tau > self.plan.T + HOLD_AFTER:
                self.fallen = True
            else:
                self.phase = "track" if tau < self.plan.T else "arrive"
                return u
        u = self.energy(t, x, ctx)
        self.phase = self.energy.phase or "energy"
        return u


def build(ctx) -> TrajectoryLaw:
    p, sp, energy = ctx.params, ctx.parts["setpoint"], ctx.parts["energy"]
    if p.swingup_method != "trajectory":
        return TrajectoryLaw(None, None, energy, p.trajectory_rho, 1.0)
    model = ctx.model
    old = ctx.old
    same_source = (isinstance(old, TrajectoryLaw) and old.traj is not None
                   and old.traj.target == sp.kind and not _source_changed(ctx))
    if same_source:
        traj = old.traj  # (an adopted model keeps the trajectory: module docstring)
    else:
        plant_name = model.name.split("[")[0]
        traj = source(model, p, sp.kind, plant_name, live=old is not None)
    ug = model.theta[3] * model.gravity
    R = p.trajectory_R / (ug * ug)
    try:
        pl = tvlqr.plan(model, traj, 1.0 / p.rate, p.trajectory_Q, R)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ValueError(f"trajectory_Q/R: the TVLQR design failed: {exc}") from None
    return TrajectoryLaw(pl, traj, energy, p.trajectory_rho, R)


def _source_changed(ctx) -> bool:
    """Did a parameter that chooses the trajectory change since ctx.old was built?"""
    old = ctx.old
    keys = ("trajectory_file", "trajectory_time", "trajectory_knots")
    return getattr(old, "source_key", None) != tuple(ctx.params[k] for k in keys)


def _build(ctx) -> TrajectoryLaw:
    law = build(ctx)
    keys = ("trajectory_file", "trajectory_time", "trajectory_knots")
    law.source_key = tuple(ctx.params[k] for k in keys)
    return law


LAW = LawSpec("trajectory", ("trajectory", "swingup", "rate"), _build,
              needs=("setpoint", "energy"), params=PARAMS)
