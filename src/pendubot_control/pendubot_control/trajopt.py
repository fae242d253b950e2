"""Swing-up trajectories by direct collocation on the plant model (pure: numpy, scipy).

From hanging at rest to an upright equilibrium (``top`` (pi, 0) or ``mid`` (0, pi)) in a
chosen time T, minimising

    J = int_0^T v^2 + (x - x_goal)' Q (x - x_goal) + w_du (dv/dt)^2 dt,   v = u / u_g

subject to the dynamics x' = f(x, u) of ``pendubot_model.dynamics`` (D C g + friction, the
model every law uses), with u_g = theta4 g0 (link 1's gravity torque, so that the weights
mean the same on every rig), |u| <= margin u_max, u(0) = 0 and u(T) = u_eq (the start and the
hand-over to the balance law without a torque step).

Transcription: Hermite-Simpson collocation in compressed form (Hargraves & Paris 1987;
Tedrake, Underactuated Robotics, "Trajectory optimization"; Kelly 2017, eq. 4.4-4.6) on N
equal intervals of h = T / N, the input piecewise linear between the knots:

    x_c = (x_k + x_k+1) / 2 + h / 8 (f_k - f_k+1),  u_c = (u_k + u_k+1) / 2
    0   = x_k+1 - x_k - h / 6 (f_k + 4 f(x_c, u_c) + f_k+1)         (the defect)

solved by SLSQP with the defects' analytic Jacobian (chain rule through x_c, with the
model's Jacobians by central differences). The state between knots is the cubic Hermite
interpolant of the knots and their derivatives f_k, the one the scheme integrates with.

``Trajectory`` holds the result with the model it was made for; ``to_dict``/``from_dict``
and ``save``/``load`` read and write it as JSON; ``check_model`` refuses a trajectory made
for another model.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from pendubot_model import Integrator, f_scalar, named_equilibrium, scalar_params

TARGETS = ("top", "mid")
# the model fields a trajectory depends on (check_model compares them)
MODEL_FIELDS = ("theta", "gravity", "fv", "fc", "friction_eps", "u_max")
# relative tolerance of check_model (the file's digits)
MODEL_RTOL = 1e-6
# central-difference step of the model's Jacobians (relative to 1 + |value|)
FD_STEP = 1e-6
FORMAT = "pendubot-trajectory/1"
# rad (q1, q2): optimise's arrive_by box about the goal, inside the bench's swing-up region
# (0.35, 0.45 rad: pendubot_tools.bench.metrics.swingup_time)
ARRIVE_BOX = (0.3, 0.4)


def dynamics(plant):
    """f(X, U) -> X' for rows X (n, 4), U (n,): ``pendubot_model.f_scalar`` on arrays."""
    k = scalar_params(plant)

    def f(X, U):
        a1, a2 = f_scalar(k, X[:, 0], X[:, 1], X[:, 2], X[:, 3], U,
                          _sin=np.sin, _cos=np.cos, _tanh=np.tanh)
        return np.column_stack((X[:, 2], X[:, 3], a1, a2))
    return f


def jacobians(f, X, U):
    """(A (n, 4, 4), B (n, 4)) = df/dx, df/du at the rows (central differences)."""
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    n = len(U)
    A = np.empty((n, 4, 4))
    for j in range(4):
        d = FD_STEP * (1.0 + np.abs(X[:, j]))
        Xp, Xm = X.copy(), X.copy()
        Xp[:, j] += d
        Xm[:, j] -= d
        A[:, :, j] = (f(Xp, U) - f(Xm, U)) / (2.0 * d)[:, None]
    d = FD_STEP * (1.0 + np.abs(U))
    B = (f(X, U + d) - f(X, U - d)) / (2.0 * d)[:, None]
    return A, B


def model_record(plant) -> dict:
    """The model fields a trajectory is made for (JSON-ready)."""
    rec = {"name": plant.name, "input_unit": plant.input_unit}
    for k in MODEL_FIELDS:
        v = getattr(plant, k)
        rec[k] = list(map(float, v)) if isinstance(v, (tuple, list)) else float(v)
    return rec


def model_mismatch(record: dict, plant) -> Optional[str]:
    """None when ``record`` (model_record) is ``plant``'s model, else what differs."""
    mine = model_record(plant)
    for k in MODEL_FIELDS:
        a, b = np.atleast_1d(record.get(k, np.nan)), np.atleast_1d(mine[k])
        if a.shape != b.shape or not np.allclose(a, b, rtol=MODEL_RTOL, atol=0.0):
            return (f"made for model {record.get('name', '?')!r} with {k} = {record.get(k)}, "
                    f"the model in use ({plant.name!r}) has {mine[k]}")
    return None


@dataclass
class Trajectory:
    """Knots t (N+1,), x (N+1, 4), u (N+1,) of a swing-up toward ``target``, the model it
    was made for (``model``: model_record), its cost J and largest defect."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    target: str
    model: dict
    cost: float = math.nan
    defect: float = math.nan
    weights: dict = field(default_factory=dict)

    @property
    def T(self) -> float:
        return float(self.t[-1])

    def check_model(self, plant) -> None:
        """Raise ValueError(reason) unless the trajectory was made for ``plant``'s model."""
        why = model_mismatch(self.model, plant)
        if why:
            raise ValueError(f"trajectory {why}; make one for it with `pendubot design "
                             f"--trajectory --plant {plant.name} --target {self.target}`")

    def sample(self, plant, times: Sequence[float]):
        """(x (n, 4), u (n,)) at ``times`` (clipped to [0, T]): the cubic Hermite state
        interpolant of the knots with derivatives f(x_k, u_k) on ``plant``, u linear."""
        tt = np.clip(np.asarray(times, dtype=float), 0.0, self.T)
        F = dynamics(plant)(self.x, self.u)
        i = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, len(self.t) - 2)
        h = self.t[i + 1] - self.t[i]
        s = ((tt - self.t[i]) / h)[:, None]
        h = h[:, None]
        h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
        h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
        x = h00 * self.x[i] + h10 * h * F[i] + h01 * self.x[i + 1] + h11 * h * F[i + 1]
        u = (1 - s[:, 0]) * self.u[i] + s[:, 0] * self.u[i + 1]
        return x, u

    def knot_miss(self, plant, substeps: int = 40) -> float:
        """The largest angle error (rad) by which the model, integrated (RK4, ``substeps``
        per interval) from each knot with the piecewise linear input, misses the next knot.
        The defects are those of the collocation scheme; this is its error against the
        dynamics: where it is large the grid is too coarse for the motion (a fast whip of
        link 2 between two knots), and the TVLQR must make up the difference with feedback
        (torque and roughness). Few tenths of a degree: resolved."""
        integ = Integrator(plant.replace(u_max=math.inf))
        worst = 0.0
        for k in range(len(self.t) - 1):
            h = (self.t[k + 1] - self.t[k]) / substeps
            x = tuple(self.x[k])
            for j in range(substeps):
                s = (j + 0.5) / substeps
                x = integ.step(x, (1 - s) * self.u[k] + s * self.u[k + 1], h)
            worst = max(worst, float(np.max(np.abs(np.subtract(x[:2], self.x[k + 1][:2])))))
        return worst

    def to_dict(self) -> dict:
        return {"format": FORMAT, "target": self.target, "model": self.model,
                "T": self.T, "cost": float(self.cost), "max_defect": float(self.defect),
                "weights": self.weights, "state_order": ["q1", "q2", "dq1", "dq2"],
                "t": self.t.tolist(), "x": self.x.tolist(), "u": self.u.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Trajectory":
        if d.get("format") != FORMAT:
            raise ValueError(f"not a trajectory file (format {d.get('format')!r}, want {FORMAT!r})")
        if d.get("target") not in TARGETS:
            raise ValueError(f"target: {d.get('target')!r} is not one of {', '.join(TARGETS)}")
        t = np.asarray(d["t"], dtype=float)
        x = np.asarray(d["x"], dtype=float).reshape(-1, 4)
        u = np.asarray(d["u"], dtype=float)
        if not (len(t) == len(x) == len(u) >= 2) or np.any(np.diff(t) <= 0) or t[0] != 0.0:
            raise ValueError("t, x, u: need as many knots each, t increasing from 0")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise ValueError("x, u: must be finite")
        return cls(t, x, u, d["target"], dict(d["model"]), float(d.get("cost", math.nan)),
                   float(d.get("max_defect", math.nan)), dict(d.get("weights", {})))

    def save(self, path) -> None:
        Path(path).write_text(json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path) -> "Trajectory":
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except OSError as exc:
            raise ValueError(f"cannot read {path}: {exc.strerror}") from None
        except (KeyError, TypeError, json.JSONDecodeError) as exc:
            raise ValueError(f"{path}: not a trajectory file ({type(exc).__name__}: {exc})") \
                from None


def goal(plant, target: str):
    """(x_goal, u_eq) of ``target``: top (pi, 0) or mid (0, pi)."""
    if target not in TARGETS:
        raise ValueError(f"target: must be one of {', '.join(TARGETS)}, got {target!r}")
    return named_equilibrium(plant, target)


def _initial_guess(t, x0, xg, T, swings: int):
    """Knots of a guess: the angles move from x0 to xg with ``swings`` back-and-forth
    swings of link 1 on top (a pumping motion), velocities their derivatives."""
    s = t / T
    ramp = s - np.sin(2 * np.pi * s) / (2 * np.pi)          # 0 -> 1, flat at both ends
    dramp = (1 - np.cos(2 * np.pi * s)) / T
    amp = 0.6 * np.sin(np.pi * s)
    osc, dosc = np.sin(2 * np.pi * swings * s), 2 * np.pi * swings / T * np.cos(2 * np.pi * swings * s)
    X = np.empty((len(t), 4))
    X[:, 0] = x0[0] + (xg[0] - x0[0]) * ramp + amp * osc
    X[:, 1] = x0[1] + (xg[1] - x0[1]) * ramp - 2 * amp * osc
    X[:, 2] = (xg[0] - x0[0]) * dramp + amp * dosc + 0.6 * np.pi / T * np.cos(np.pi * s) * osc
    X[:, 3] = (xg[1] - x0[1]) * dramp - 2 * (amp * dosc + 0.6 * np.pi / T * np.cos(np.pi * s) * osc)
    return X


def optimise(plant, target: str = "top", T: float = 1.5, N: int = 40,
             Q: Sequence[float] = (0.0, 0.0, 1e-4, 1e-4), w_du: float = 3e-3,
             u_margin: float = 0.8, swings: Sequence[int] = (0, 1, 2),
             maxiter: int = 300, x0: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
             guess: Optional[Trajectory] = None, arrive_by: Optional[float] = None,
             arrive_box: Sequence[float] = ARRIVE_BOX) -> Trajectory:
    """The least-cost swing-up to ``target`` in T s on N intervals (module docstring).
    ``Q``: diagonal state weight and ``w_du``: input-rate weight, both relative to
    (u / theta4 g0)^2; ``u_margin``: |u| <= u_margin u_max. Each initial guess of
    ``swings`` (link-1 swings on the way) is solved and the feasible one of least cost
    returned, with its cost J in the native unit (u^2 s); with ``guess`` (a trajectory of
    the same T, e.g. on fewer knots: ``refine``) the one start is it, sampled at the knots.
    ``arrive_by`` (s, < T): every knot from then on within ``arrive_box`` (rad, q1 and q2)
    of the goal, the swing-up done by then and the rest of T a gentle settling (a long T
    spends less torque, the box keeps the arrival early). Raises ValueError when none
    converges to a feasible trajectory."""
    from scipy.optimize import minimize

    xg, u_eq = goal(plant, target)
    x0 = np.asarray(x0, dtype=float)
    if not (T > 0 and N >= 4):
        raise ValueError(f"T, N: need T > 0 and N >= 4, got {T}, {N}")
    if not w_du >= 0.0:
        raise ValueError(f"w_du: need a weight >= 0, got {w_du}")
    f = dynamics(plant)
    h = T / N
    t = np.linspace(0.0, T, N + 1)
    Qd = np.asarray(Q, dtype=float)
    nx = 4 * (N + 1)
    u_lim = u_margin * plant.u_max if math.isfinite(plant.u_max) else math.inf
    I4 = np.eye(4)

    # the solver's variables: the knots' states and v = u / us (us: link 1's gravity
    # torque), the cost / T: every variable and the cost of order one
    us = plant.theta[3] * plant.gravity

    def split(z):
        return z[:nx].reshape(N + 1, 4), z[nx:] * us

    w = np.full(N + 1, h)
    w[0] = w[-1] = h / 2  # trapezoid weights of the state cost

    def cost(z):
        X, V = z[:nx].reshape(N + 1, 4), z[nx:]
        a, b = V[:-1], V[1:]
        J = h / 3 * np.sum(a * a + a * b + b * b)                 # int v^2 (v linear)
        J += np.sum(w * np.sum(Qd * (X - xg) ** 2, axis=1))
        J += w_du * np.sum((b - a) ** 2) / h
        return J / T

    def cost_grad(z):
        X, V = z[:nx].reshape(N + 1, 4), z[nx:]
        gX = 2 * w[:, None] * Qd * (X - xg)
        gV = np.zeros(N + 1)
        a, b = V[:-1], V[1:]
        gV[:-1] += h / 3 * (2 * a + b) - 2 * w_du * (b - a) / h
        gV[1:] += h / 3 * (2 * b + a) + 2 * w_du * (b - a) / h
        return np.concatenate([gX.ravel(), gV]) / T

    def mid(X, U, F):
        xc = 0.5 * (X[:-1] + X[1:]) + h / 8 * (F[:-1] - F[1:])
        uc = 0.5 * (U[:-1] + U[1:])
        return xc, uc

    def defects(z):
        X, U = split(z)
        F = f(X, U)
        xc, uc = mid(X, U, F)
        Fc = f(xc, uc)
        return (X[1:] - X[:-1] - h / 6 * (F[:-1] + 4 * Fc + F[1:])).ravel()

    def defects_jac(z):
        X, U = split(z)
        F = f(X, U)
        A, B = jacobians(f, X, U)
        xc, uc = mid(X, U, F)
        Ac, Bc = jacobians(f, xc, uc)
        Jm = np.zeros((4 * N, nx + N + 1))
        for k in range(N):
            r = slice(4 * k, 4 * k + 4)
            Jm[r, 4 * k:4 * k + 4] = -I4 - h / 6 * (A[k] + 4 * Ac[k] @ (I4 / 2 + h / 8 * A[k]))
            Jm[r, 4 * k + 4:4 * k + 8] = I4 - h / 6 * (A[k + 1] + 4 * Ac[k] @ (I4 / 2 - h / 8 * A[k + 1]))
            Jm[r, nx + k] = -h / 6 * us * (B[k] + 4 * (h / 8 * Ac[k] @ B[k] + Bc[k] / 2))
            Jm[r, nx + k + 1] = -h / 6 * us * (B[k + 1] + 4 * (-h / 8 * Ac[k] @ B[k + 1]
                                                              + Bc[k] / 2))
        return Jm

    # the ends: start state, goal state, u(0) = 0, u(T) = u_eq (fixed by equal bounds)
    lo = np.full(nx + N + 1, -np.inf)
    hi = np.full(nx + N + 1, np.inf)
    lo[:4] = hi[:4] = x0
    lo[nx - 4:nx] = hi[nx - 4:nx] = xg
    lo[nx:] = -u_lim / us
    hi[nx:] = u_lim / us
    lo[nx] = hi[nx] = 0.0
    lo[-1] = hi[-1] = u_eq / us
    if arrive_by is not None:
        if not 0.0 < arrive_by < T:
            raise ValueError(f"arrive_by: need 0 < arrive_by < T = {T} s, got {arrive_by}")
        for k in np.nonzero(t >= arrive_by - 1e-12)[0]:
            for j in range(2):
                lo[4 * k + j] = max(lo[4 * k + j], xg[j] - arrive_box[j])
                hi[4 * k + j] = min(hi[4 * k + j], xg[j] + arrive_box[j])
    bounds = list(zip(lo, hi))
    if guess is not None:
        if abs(guess.T - T) > 1e-9 * T:
            raise ValueError(f"guess: a trajectory of T = {T} s, got {guess.T} s")
        Xg, Ug = guess.sample(plant, t)
        starts = [(Xg, np.clip(Ug, -u_lim, u_lim) / us)]
    else:
        starts = [(_initial_guess(t, x0, xg, T, n_sw), np.zeros(N + 1)) for n_sw in swings]
    best = None
    for X, V0 in starts:
        z0 = np.concatenate([X.ravel(), V0])
        z0[nx] = 0.0
        z0[-1] = u_eq / us
        res = minimize(cost, z0, jac=cost_grad, method="SLSQP", bounds=bounds,
                       constraints=[{"type": "eq", "fun": defects, "jac": defects_jac}],
                       options={"maxiter": maxiter, "ftol": 1e-8})
        dmax = float(np.max(np.abs(defects(res.x))))
        if dmax > 1e-5:
            continue
        if best is None or res.fun < best[0]:
            best = (float(res.fun), res.x, dmax)
    if best is None:
        raise ValueError(f"trajectory optimisation toward {target} in {T} s did not converge "
                         "to a feasible trajectory (try another T or N)")
    X, U = split(best[1])
    weights = {"T": T, "N": N, "Q": list(map(float, Qd)), "w_du": w_du, "u_margin": u_margin}
    if guess is not None:
        weights["refined_from"] = len(guess.t) - 1
    if arrive_by is not None:
        weights["arrive_by"] = float(arrive_by)
        weights["arrive_box"] = list(map(float, arrive_box))
    return Trajectory(t, X.copy(), U.copy(), target, model_record(plant),
                      best[0] * T * us * us, best[2], weights)


def refine(plant, target: str = "top", T: float = 1.5, N: int = 60,
           coarse: Union[int, Sequence[int]] = 30, **kw) -> Trajectory:
    """``optimise`` on ``coarse`` intervals (or on each of a sequence in turn, each solve
    started from the one before), then on N starting from that result (mesh refinement).
    On a fine grid the sinusoid guesses often do not converge, and a coarse solution that
    exploits its grid (a large ``Trajectory.knot_miss``) still leads the fine solve to a
    nearby motion the grid resolves. ``kw``: optimise's weights and ``swings`` (of the
    first solve)."""
    grids = [coarse] if isinstance(coarse, int) else list(coarse)
    tr = optimise(plant, target, T=T, N=grids[0], **kw)
    kw.pop("swings", None)
    for n in grids[1:] + [N]:
        tr = optimise(plant, target, T=T, N=n, guess=tr, **kw)
    return tr
