"""Identification of theta1..theta5 (and joint friction) from a recorded run (pure; no ROS).

Two methods of Block's thesis (seed 000, ch. 4), in the project convention
(docs/conventions.md: q1 from the downward vertical, x = [q1, q2, dq1, dq2], input in the
plant's native unit):

``energy_method`` - sec. 4.2, the energy theorem as a linear least-squares problem.
    E(t_b) - E(t_a) = int_a^b u dq1 dt - int_a^b F(dq) . dq dt                          (4.8)
    E = K + V is linear in theta (4.5):  E = DL(q, dq) . theta with
        DL1 = 1/2 dq1^2
        DL2 = 1/2 dq1^2 + dq1 dq2 + 1/2 dq2^2
        DL3 = cos q2 (dq1^2 + dq1 dq2)
        DL4 = g0 (1 - cos q1)                 (thesis: g sin q1_h, q1_h = q1 - pi/2)
        DL5 = g0 (1 - cos(q1 + q2))           (thesis: g sin(q1_h + q2))
    and the friction work (App. A; F_i = fv_i dq_i + fc_i tanh(dq_i/eps)) is linear in
    fv, fc, so with --friction four more columns  int dq_i^2 dt  and  int tanh(dq_i/eps) dq_i dt
    join the regressor. One row per window [t_a, t_b] (``window`` s long, every ``stride`` s;
    window=None gives the thesis's cumulative rows (t_0, t_K) of eq. 4.14). Solved
    non-negative (scipy.optimize.nnls; the thesis's "nls" is Matlab's nnls / lsqnonneg).
    Columns are normalised before the solve (the friction and gravity columns differ by
    orders of magnitude).
    Input work: with a zero-order-held input u_k over [t_k, t_k+1) the work is exactly
    sum u_k (q1[k+1] - q1[k]) - no differentiated velocity enters the left-hand side (the
    thesis's trapezoid of tau * dq1 does; the ZOH sum is its exact counterpart).
    Velocities (K and the friction columns) come from the positions by a Savitzky-Golay
    smoothing differentiator (cubic, window ``sg_window`` s, zero phase), the positions for
    DL from the same filter.

``simulation_error_method`` - sec. 4.3: re-simulate the recorded input with the
    pendubot_model RK4 integrator and minimise sum (q_meas - q_sim)^2 over theta (and fv, fc)
    with scipy.optimize.least_squares (bounded >= 0), started from the energy-method
    estimate. The thesis simulated one record from rest; the pendubot is chaotic at the
    energies a step excitation reaches, so here the record is cut into ``segment``-second
    pieces (multiple shooting), each started from its measured (smoothed) state and, with
    ``fit_x0`` (default), that initial state refined as 4 extra unknowns per segment.
    The thesis weighted positions and velocities; we fit positions only (velocities are not
    measured on the rig).

Thesis typos / conventions converted (recorded here for the tests and the lead):
  * (4.1) K = 1/2 dq^T D dq (the transpose is missing in the text).
  * (4.3)/(4.4) V uses sin q1 because q1 is from the horizontal there; in the project
    convention V = g0 [th4 (1 - cos q1) + th5 (1 - cos(q1 + q2))] (same up to a constant,
    which cancels in every energy difference).
  * (4.9) T = tau + Gamma_f: Gamma_f is the friction FORCE, i.e. -F(dq) in our model
    D q'' + C q' + g + F = [u, 0]; the friction work enters with a minus sign.
  * after (4.13): "since DL_i(0) = 0" is not true for DL4, DL5 (g sin q1(0) != 0); what makes
    (4.14) valid is that the window equations telescope, which is why the m-file subtracts
    dL(1). The m-file also skips its first 10 samples (kept here as ``skip``).
  * the m-file calls "nls"; the solver is non-negative least squares (nnls).
  * the m-file's "g=386; (SI Units = 9.8)" - with theta4/theta5 per metre use g0 in m/s^2.

Results carry the re-simulated trajectory; ``write_plant_yaml`` writes the schema of
config/plants/*.yaml (pendubot_model.params) so ``load_plant(path)`` loads the fit.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from pendubot_model import HeldCommand, Integrator, Plant, PlantStepper

THETA_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5")
FRICTION_NAMES = ("fv1", "fv2", "fc1", "fc2")
TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------------------
# data preparation
# ---------------------------------------------------------------------------------------
@dataclass
class Run:
    """One recorded run on a uniform sample grid.

    t (N,), q (N, 2) unwrapped positions, u (N,) native-unit input held over [t_k, t_k+1),
    Ts sample period. ``q_s``/``dq`` are filled by ``prepare`` (smoothed positions and
    velocities). ``valid`` (N,) bool: False at the grid points ``make_run`` filled inside a
    gap of the record (None: every sample is real)."""

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    Ts: float
    q_s: Optional[np.ndarray] = None
    dq: Optional[np.ndarray] = None
    sg_window: int = 0
    valid: Optional[np.ndarray] = None


# a stamp step above this many sample periods is a gap: samples the record lost (a
# recorder that fell behind), whose inputs are unknown
GAP_PERIODS = 1.5


def make_run(t, q, u, *, resample: bool = True) -> Run:
    """Build a Run from raw samples: unwrap the angles, and (if the clock jitters by more
    than 10 % of the median period) resample onto a uniform grid (positions linearly,
    the input as zero-order hold). Grid points inside a gap (a stamp step above
    GAP_PERIODS periods) are marked not ``valid``: what the input did there is not in the
    record, so the re-simulation starts again after each gap and ignores them."""
    t = np.asarray(t, dtype=float)
    q = np.unwrap(np.asarray(q, dtype=float).reshape(len(t), 2), axis=0)
    u = np.asarray(u, dtype=float).reshape(len(t))
    if len(t) < 20:
        raise ValueError(f"need at least 20 samples, got {len(t)}")
    if not np.any(np.abs(u) > 0) or np.ptp(q[:, 0]) == 0:
        # nothing to fit: the least squares would return theta ~ 0 and call it a success
        raise ValueError("the record holds no excitation (the input is zero or link 1 never "
                         "moved): record a run in the excitation mode with the supervisor armed")
    order = np.argsort(t, kind="stable")
    t, q, u = t[order], q[order], u[order]
    dt = np.diff(t)
    Ts = float(np.median(dt))
    if not Ts > 0:
        raise ValueError("time stamps do not increase")
    valid = None
    if resample and np.max(np.abs(dt - Ts)) > 0.1 * Ts:
        tu = t[0] + Ts * np.arange(int(math.floor((t[-1] - t[0]) / Ts)) + 1)
        qu = np.column_stack([np.interp(tu, t, q[:, j]) for j in range(2)])
        # the sample at or before each grid point (a sample a rounding error after it counts
        # as at it: the grid t0 + k Ts drifts by the last bits of the median Ts)
        idx = np.clip(np.searchsorted(t, tu + 1e-6 * Ts, side="right") - 1, 0, len(t) - 1)
        step = np.r_[dt, Ts][idx]          # the stamp step each grid point falls in
        valid = (step <= GAP_PERIODS * Ts) | (tu - t[idx] <= 0.5 * Ts)
        if np.all(valid):
            valid = None
        t, q, u = tu, qu, u[idx]
    return Run(t=t - t[0], q=q, u=u, Ts=Ts, valid=valid)


def smooth_derivative(q: np.ndarray, Ts: float, window: int, polyorder: int = 3):
    """Savitzky-Golay smoothed positions and first derivative (zero phase; the ends use a
    polynomial fit of the edge window). ``window`` odd number of samples."""
    from scipy.signal import savgol_filter
    window = max(polyorder + 2, int(window) | 1)
    qs = savgol_filter(q, window, polyorder, deriv=0, axis=0, mode="interp")
    dq = savgol_filter(q, window, polyorder, deriv=1, delta=Ts, axis=0, mode="interp")
    return qs, dq


def prepare(run: Run, sg_window: float = 0.1) -> Run:
    """Fill run.q_s and run.dq with the Savitzky-Golay filter over ``sg_window`` seconds
    (cubic; 0.1 s = 21 samples at 5 ms: velocity noise from 4096-count quantisation about
    0.01 rad/s, pass band well above the pendubot's few hertz of motion)."""
    n = max(5, int(round(sg_window / run.Ts)) | 1)
    run.q_s, run.dq = smooth_derivative(run.q, run.Ts, n)
    run.sg_window = n
    return run


# ---------------------------------------------------------------------------------------
# energy method (thesis 4.2)
# ---------------------------------------------------------------------------------------
def energy_regressors(q: np.ndarray, dq: np.ndarray, gravity: float) -> np.ndarray:
    """DL (N, 5): E = K + V = DL . theta (thesis 4.5-4.7 in the project convention)."""
    q1, q2 = q[:, 0], q[:, 1]
    w1, w2 = dq[:, 0], dq[:, 1]
    c2 = np.cos(q2)
    return np.column_stack([
        0.5 * w1 * w1,
        0.5 * w1 * w1 + w1 * w2 + 0.5 * w2 * w2,
        c2 * (w1 * w1 + w1 * w2),
        gravity * (1.0 - np.cos(q1)),
        gravity * (1.0 - np.cos(q1 + q2)),
    ])


def _cumtrapz(y: np.ndarray, Ts: float) -> np.ndarray:
    out = np.zeros_like(y, dtype=float)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * Ts, axis=0)
    return out


def window_rows(n: int, Ts: float, window: Optional[float], stride: Optional[float] = None,
                skip: int = 10):
    """Sample indices (a, b) of the energy equations' windows [t_a, t_b] on n samples:
    ``window`` s long every ``stride`` s (default window / 4), from sample ``skip``;
    window None gives the thesis's cumulative rows (t_skip, t_k) of eq. 4.14."""
    if window is None:
        return np.full(max(0, n - 2 * skip), skip), np.arange(2 * skip, n)
    L = max(2, int(round(window / Ts)))
    S = max(1, int(round((stride if stride else window / 4.0) / Ts)))
    a = np.arange(skip, n - L, S)
    return a, a + L


def friction_columns(dq: np.ndarray, Ts: float, friction_eps: float) -> np.ndarray:
    """(N, 4) cumulative friction work per unit coefficient at each sample, the columns of
    fv1, fv2 (int dq_i^2 dt) and fc1, fc2 (int tanh(dq_i / eps) dq_i dt), App. A."""
    return np.column_stack([_cumtrapz(dq * dq, Ts), _cumtrapz(np.tanh(dq / friction_eps) * dq, Ts)])


def energy_system(run: Run, gravity: float, *, friction: bool = False,
                  friction_eps: float = 0.01, window: Optional[float] = 1.0,
                  stride: Optional[float] = None, skip: int = 10):
    """A (rows, 5 [+4]) and b (rows,) of the energy equations, one row per window."""
    if run.dq is None:
        prepare(run)
    DL = energy_regressors(run.q_s, run.dq, gravity)
    # exact work of the ZOH input: sum u_k (q1[k+1] - q1[k])
    W = np.zeros(len(run.t))
    W[1:] = np.cumsum(run.u[:-1] * np.diff(run.q[:, 0]))
    cols = [DL]
    if friction:
        cols.append(friction_columns(run.dq, run.Ts, friction_eps))
    # cumulative quantities, Z[k] = value at sample k. Input work = energy change + work
    # dissipated by friction: W = dE + fv . int dq^2 + fc . int tanh(dq/eps) dq (all >= 0)
    Z = np.column_stack(cols)
    a, b = _gap_free_windows(run, window, stride, skip, Z.shape[1] + 1)
    if len(a) < Z.shape[1] + 1:
        raise ValueError("record too short for the requested windows")
    A = Z[b] - Z[a]
    # cumulative friction columns are already integrals; DL columns are state functions
    rhs = W[b] - W[a]
    return A, rhs


def gap_free(run: Run, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Which windows [a, b] hold no gap of the record, nor come within the smoothing's reach
    of one (their work would be of an input the record does not have): all of them when
    ``run.valid`` is None."""
    if run.valid is None:
        return np.ones(len(a), dtype=bool)
    hw = max(run.sg_window, 1) // 2 + 1
    bad = np.concatenate([[0], np.cumsum(~run.valid)])
    lo, hi = np.clip(a - hw, 0, len(run.t)), np.clip(b + hw + 1, 0, len(run.t))
    return bad[hi] == bad[lo]


def _gap_free_windows(run: Run, window: Optional[float], stride: Optional[float], skip: int,
                      need: int):
    """window_rows without the windows over a gap (``gap_free``); the window is halved, at
    most three times, while fewer than ``need`` remain."""
    for _ in range(4):
        a, b = window_rows(len(run.t), run.Ts, window, stride, skip)
        keep = gap_free(run, a, b)
        if keep.sum() >= need or window is None or run.valid is None:
            break
        window = window / 2
    return a[keep], b[keep]


def column_scale(A: np.ndarray) -> np.ndarray:
    """Column norms of A (1 for a zero column): the fits solve on A / scale."""
    scale = np.sqrt(np.sum(A * A, axis=0))
    scale[scale == 0] = 1.0
    return scale


def _nnls_scaled(A: np.ndarray, b: np.ndarray):
    """(x, rnorm, scale): non-negative least squares on the normalised columns."""
    from scipy.optimize import nnls
    scale = column_scale(A)
    x, rnorm = nnls(A / scale, b)
    return x / scale, rnorm, scale


# contiguous blocks of windows the jackknife leaves out in turn
JACKKNIFE_BLOCKS = 8


def jackknife_se(A: np.ndarray, rhs: np.ndarray, blocks: int = JACKKNIFE_BLOCKS) -> np.ndarray:
    """Delete-a-block jackknife standard errors of the least-squares solution of A x = rhs,
    leaving out each of ``blocks`` contiguous blocks of rows in turn:
        se_i^2 = (K - 1) / K * sum_k (x_(k),i - mean_k x_(k),i)^2.
    Why not the textbook sigma^2 (A'A)^-1: the rows are windows that overlap 4 x, and their
    errors are not noise but the smoothed velocities' error, which follows the trajectory.
    On Block's rig (200 Hz) with the graph's transport jitter, 1 s of swing-up put theta2
    and theta5 12 % off at a textbook standard error of 1.5 % (adaptation.energy_fit);
    the jackknife says 8-14 % there, and still 1-3 % where the record does pin a theta
    down. The replicates are unbounded least squares (the fits' bounds are rarely active)."""
    n = len(rhs)
    K = max(2, min(blocks, n))
    edges = np.linspace(0, n, K + 1).astype(int)
    reps = []
    for k in range(K):
        keep = np.r_[0:edges[k], edges[k + 1]:n]
        reps.append(np.linalg.lstsq(A[keep], rhs[keep], rcond=None)[0])
    reps = np.array(reps)
    return np.sqrt((K - 1) / K * np.sum((reps - reps.mean(axis=0)) ** 2, axis=0))


# ---------------------------------------------------------------------------------------
# results
# ---------------------------------------------------------------------------------------
@dataclass
class FitResult:
    """Identified parameters (native unit), residual statistics and the re-simulation.

    theta (5,), fv (2,), fc (2,) (zeros when friction was not fitted), gravity, plant
    (a Plant built on the reference plant's rig data with the fitted values), method,
    stats (dict: rms_q1, rms_q2 [rad] of the re-simulation, energy_rms/energy_rel for the
    energy method, cost, nfev, ...), t (N,), q (N, 2) measured, q_sim (N, 2) re-simulated,
    u (N,), segments (list of (start, stop) sample indices of the re-simulation);
    std_errors: the parameters' standard errors in the order of ``params`` (energy method:
    ``jackknife_se`` over its windows; None otherwise)."""

    method: str
    theta: np.ndarray
    fv: np.ndarray
    fc: np.ndarray
    gravity: float
    friction: bool
    plant: Plant
    stats: Dict[str, float] = field(default_factory=dict)
    t: Optional[np.ndarray] = None
    q: Optional[np.ndarray] = None
    q_sim: Optional[np.ndarray] = None
    u: Optional[np.ndarray] = None
    segments: List[Tuple[int, int]] = field(default_factory=list)
    friction_eps: float = 0.01
    notes: List[str] = field(default_factory=list)
    std_errors: Optional[np.ndarray] = None

    @property
    def params(self) -> Dict[str, float]:
        d = {n: float(v) for n, v in zip(THETA_NAMES, self.theta)}
        if self.friction:
            d.update({n: float(v) for n, v in zip(FRICTION_NAMES, np.r_[self.fv, self.fc])})
        return d

    @property
    def residuals(self) -> np.ndarray:
        return self.q - self.q_sim

    def relative_errors(self, true: Plant) -> Dict[str, float]:
        """(fitted - true) / true per parameter (friction only when fitted and true != 0)."""
        out = {n: float(v / t - 1.0) for n, v, t in zip(THETA_NAMES, self.theta, true.theta)}
        if self.friction:
            for n, v, t in zip(FRICTION_NAMES, np.r_[self.fv, self.fc], true.fv + true.fc):
                if t:
                    out[n] = float(v / t - 1.0)
        return out

    def summary(self) -> str:
        lines = [f"method: {self.method}" + (" (with friction)" if self.friction else "")]
        unit = self.plant.input_unit
        se = list(self.std_errors) if self.std_errors is not None else []

        def pm(i: int) -> str:
            return f" +- {se[i]:.2g}" if i < len(se) else ""

        for i, (n, v) in enumerate(zip(THETA_NAMES, self.theta)):
            u = f"{unit}*s^2" + ("/m" if n in ("theta4", "theta5") else "")
            lines.append(f"  {n:7s} = {v:.6g}{pm(i)} {u}")
        if self.friction:
            for i, (n, v) in enumerate(zip(FRICTION_NAMES, np.r_[self.fv, self.fc]), start=5):
                u = f"{unit}*s/rad" if n.startswith("fv") else unit
                lines.append(f"  {n:7s} = {v:.6g}{pm(i)} {u}")
        if se:
            lines.append("  (+- : jackknife standard errors over the energy windows)")
        lines.append(f"  gravity = {self.gravity:.6g} m/s^2")
        for k, v in self.stats.items():
            lines.append(f"  {k} = {v:.6g}" if isinstance(v, float) else f"  {k} = {v}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _base_plant(reference: Optional[Plant], gravity: float) -> Plant:
    if reference is not None:
        return reference.replace(u_max=math.inf)
    return Plant(name="identified", theta=(1.0, 1.0, 0.0, 0.0, 0.0), gravity=gravity)


def _plant_with(base: Plant, theta, fv=(0.0, 0.0), fc=(0.0, 0.0), eps=None, name=None) -> Plant:
    ch = dict(theta=tuple(float(v) for v in theta), fv=tuple(float(max(v, 0.0)) for v in fv),
              fc=tuple(float(max(v, 0.0)) for v in fc))
    if eps is not None:
        ch["friction_eps"] = float(eps)
    if name is not None:
        ch["name"] = name
    return base.replace(**ch)


# ---------------------------------------------------------------------------------------
# re-simulation (shared by both methods)
# ---------------------------------------------------------------------------------------
def segment_bounds(n: int, Ts: float, segment: Optional[float],
                   valid: Optional[np.ndarray] = None) -> List[Tuple[int, int]]:
    """[(start, stop)) sample index pairs covering 0..n, each ``segment`` seconds long
    (None: one segment); a short tail is merged into the previous segment. With ``valid``
    (Run.valid) a segment also starts at the first real sample after each gap (the gap's
    points end the segment before it)."""
    pieces = [(0, n)]
    if valid is not None:
        v = np.asarray(valid, dtype=bool)
        starts = [0] + [int(k) for k in np.nonzero(v[1:] & ~v[:-1])[0] + 1]
        pieces = list(zip(starts, starts[1:] + [n]))
    if segment is None:
        return pieces
    L = max(10, int(round(segment / Ts)))
    out = []
    for a, b in pieces:
        bounds = [(s, min(s + L, b)) for s in range(a, b, L)]
        if len(bounds) > 1 and bounds[-1][1] - bounds[-1][0] < L // 2:
            bounds.pop()
            bounds[-1] = (bounds[-1][0], b)
        out += bounds
    return out


def resimulate(plant: Plant, u: np.ndarray, Ts: float, x0s: Sequence, bounds, substeps: int = 5,
               integrator: Optional[Integrator] = None) -> np.ndarray:
    """Positions (N, 2) at the samples: for each segment (a, b) start at x0s[i] and integrate
    u[k] held over [t_k, t_k+1) with ``substeps`` RK4 steps of the pendubot_model
    Integrator. A diverging segment is filled with its last finite value + 10 rad."""
    integ = integrator or Integrator(plant)
    h = Ts / substeps
    out = np.empty((bounds[-1][1], 2))
    step = integ.step
    for (a, b), x0 in zip(bounds, x0s):
        x = tuple(float(v) for v in x0)
        for k in range(a, b):
            out[k, 0] = x[0]
            out[k, 1] = x[1]
            uk = float(u[k])
            try:
                for _ in range(substeps):
                    x = step(x, uk, h)
                ok = abs(x[0]) < 1e3 and abs(x[1]) < 1e3 and abs(x[2]) < 1e3 and abs(x[3]) < 1e3
            except (ValueError, OverflowError, ZeroDivisionError):
                ok = False
            if not ok:
                out[k + 1:b] = out[k] + 10.0
                break
    return out


def prediction_rms(run: Run, plants: Sequence[Plant], *, segment: float = 0.1,
                   min_step: float = 0.004, last: Optional[float] = None) -> np.ndarray:
    """Output error of each plant on the record, (plants, pieces): the RMS (rad, both links)
    of the positions ``resimulate``d over each ``segment``-second piece from the piece's
    smoothed state (``prepare``), against the measured ones; over the last ``last`` s
    (None: all).
    Samples closer than ``min_step`` are merged (positions subsampled, the input averaged
    over the merged intervals: it is the work that moves the arm), so a 1250 Hz record costs
    what a 250 Hz one does. The energy method minimises an EQUATION error, whose regressors
    hold differentiated velocities; this is the simulation error of thesis sec. 4.3 without
    the optimisation, a check of a fit against what the model in use predicts."""
    if run.dq is None:
        prepare(run)
    n0 = 0 if last is None else max(0, len(run.t) - int(round(last / run.Ts)) - 1)
    s = max(1, int(round(min_step / run.Ts)))
    m = (len(run.t) - 1 - n0) // s
    if m < 4:
        raise ValueError(f"record too short to predict over: {m} steps")
    idx = n0 + s * np.arange(m + 1)
    u = np.r_[run.u[n0:n0 + s * m].reshape(m, s).mean(axis=1), run.u[idx[-1]]]
    sub = Run(t=run.t[idx], q=run.q[idx], u=u, Ts=s * run.Ts, q_s=run.q_s[idx],
              dq=run.dq[idx])
    bounds = segment_bounds(m + 1, sub.Ts, segment)
    x0s = _initial_states(sub, bounds)
    out = np.empty((len(plants), len(bounds)))
    for i, plant in enumerate(plants):
        e2 = np.sum((resimulate(plant.replace(u_max=math.inf), sub.u, sub.Ts, x0s, bounds,
                                substeps=1) - sub.q) ** 2, axis=1)
        for j, (a, b) in enumerate(bounds):
            out[i, j] = math.sqrt(float(np.mean(e2[a:b])))
    return out


def _initial_states(run: Run, bounds) -> np.ndarray:
    return np.array([[run.q_s[a, 0], run.q_s[a, 1], run.dq[a, 0], run.dq[a, 1]]
                     for a, _ in bounds])


def _position_stats(run: Run, q_sim: np.ndarray) -> Dict[str, float]:
    r = run.q - q_sim
    if run.valid is not None:
        r = r[run.valid]
    return {"rms_q1": float(np.sqrt(np.mean(r[:, 0] ** 2))),
            "rms_q2": float(np.sqrt(np.mean(r[:, 1] ** 2))),
            "max_abs_q1": float(np.max(np.abs(r[:, 0]))),
            "max_abs_q2": float(np.max(np.abs(r[:, 1])))}


# ---------------------------------------------------------------------------------------
# the two methods
# ---------------------------------------------------------------------------------------
def energy_method(run: Run, *, gravity: float = 9.81, friction: bool = False,
                  friction_eps: float = 0.01, window: Optional[float] = 1.0,
                  stride: Optional[float] = None, sg_window: float = 0.1,
                  reference: Optional[Plant] = None, segment: Optional[float] = 1.0,
                  resim: bool = True) -> FitResult:
    """Thesis 4.2 (see module docstring). ``reference`` supplies the rig data (unit, gain,
    encoder, sample period, link lengths, u_max) of the written plant; ``segment`` the
    re-simulation pieces for the report (None: one simulation from the first sample)."""
    if run.dq is None or run.sg_window != max(5, int(round(sg_window / run.Ts)) | 1):
        prepare(run, sg_window)
    A, b = energy_system(run, gravity, friction=friction, friction_eps=friction_eps,
                         window=window, stride=stride)
    x, rnorm, scale = _nnls_scaled(A, b)
    std_errors = jackknife_se(A / scale, b) / scale
    theta = x[:5]
    fv = x[5:7] if friction else np.zeros(2)
    fc = x[7:9] if friction else np.zeros(2)
    resid = A @ x - b
    stats = {"rows": int(len(b)), "energy_rms": float(np.sqrt(np.mean(resid ** 2))),
             "energy_rel": float(np.linalg.norm(resid) / max(np.linalg.norm(b), 1e-300)),
             "cond": float(np.linalg.cond(A / np.maximum(np.linalg.norm(A, axis=0), 1e-300)))}
    notes = []
    th = np.maximum(theta, 1e-12)
    if th[0] * th[1] <= th[2] ** 2:
        notes.append("fitted inertia matrix not positive definite; theta3 clipped")
        th[2] = 0.99 * math.sqrt(th[0] * th[1])
    base = _base_plant(reference, gravity).replace(gravity=gravity)
    plant = _plant_with(base, th, fv, fc, eps=friction_eps)
    res = FitResult(method="energy", theta=th, fv=np.asarray(fv), fc=np.asarray(fc),
                    gravity=gravity, friction=friction, plant=plant, stats=stats, t=run.t,
                    q=run.q, u=run.u, friction_eps=friction_eps, notes=notes,
                    std_errors=std_errors)
    if resim:
        bounds = segment_bounds(len(run.t), run.Ts, segment, run.valid)
        res.q_sim = resimulate(plant, run.u, run.Ts, _initial_states(run, bounds), bounds)
        res.segments = bounds
        res.stats.update(_position_stats(run, res.q_sim))
    return res


def simulation_error_method(run: Run, initial: FitResult, *, friction: Optional[bool] = None,
                            segment: Optional[float] = 2.0, fit_x0: bool = True,
                            substeps: int = 5, max_nfev: int = 60, progress_every: int = 5,
                            ftol: float = 1e-6,
                            log: Optional[Callable[[str], None]] = None,
                            reference: Optional[Plant] = None) -> FitResult:
    """Thesis 4.3 (see module docstring), started from ``initial`` (an energy-method result
    or any FitResult). Unknowns are scaled by their initial values (a zero initial friction
    value gets a small floor). Prints "iter N cost ... rms ..." every ``progress_every``
    residual evaluations through ``log`` (default: stderr when the fit is long)."""
    from scipy.optimize import least_squares

    if run.dq is None:
        prepare(run)
    friction = initial.friction if friction is None else friction
    gravity = initial.gravity
    eps = initial.friction_eps
    base = _base_plant(reference, gravity).replace(gravity=gravity) if reference is not None \
        else initial.plant.replace(u_max=math.inf)
    bounds = segment_bounds(len(run.t), run.Ts, segment, run.valid)
    nseg = len(bounds)
    x0_meas = _initial_states(run, bounds)

    p0 = list(initial.theta)
    if friction:
        fr0 = np.r_[initial.fv, initial.fc]
        floor = np.array([1e-3, 1e-4, 1e-2, 1e-3]) * max(initial.theta[0], 1e-9) / 0.08
        p0 += list(np.maximum(fr0, floor * 0.1))
    p0 = np.asarray(p0, dtype=float)
    npar = len(p0)
    scale = np.where(p0 > 0, p0, 1e-6)
    x_sc = np.array([1e-3, 1e-3, 2e-2, 2e-2])     # rad, rad, rad/s, rad/s
    z0 = np.r_[np.ones(npar), np.zeros(4 * nseg if fit_x0 else 0)]
    lo = np.r_[np.full(npar, 1e-6), np.full(4 * nseg if fit_x0 else 0, -np.inf)]
    lo[5:npar] = 0.0                              # friction may reach zero
    hi = np.r_[np.full(npar, np.inf), np.full(4 * nseg if fit_x0 else 0, np.inf)]
    # weight: residuals in units of the encoder resolution (dimensionless, ~1 at the optimum);
    # the points inside a gap of the record weigh nothing
    res_scale = TWO_PI / np.asarray(base.counts_per_rev, dtype=float)
    if run.valid is not None:
        res_scale = np.where(run.valid[:, None], res_scale, np.inf)

    def unpack(z):
        p = z[:npar] * scale
        th = p[:5]
        fv = p[5:7] if friction else (0.0, 0.0)
        fc = p[7:9] if friction else (0.0, 0.0)
        x0s = x0_meas + (z[npar:].reshape(nseg, 4) * x_sc if fit_x0 else 0.0)
        return th, fv, fc, x0s

    def sim(z):
        th, fv, fc, x0s = unpack(z)
        if th[0] * th[1] <= th[2] ** 2 or min(th[0], th[1]) <= 0:
            return None
        plant = _plant_with(base, th, fv, fc, eps=eps)
        return resimulate(plant, run.u, run.Ts, x0s, bounds, substeps)

    bad = np.full((len(run.t), 2), 1e3)
    state = {"nfev": 0, "t0": time.monotonic(), "last": None}
    if log is None:
        log = (lambda s: print(s, file=sys.stderr, flush=True)) if len(run.t) * substeps > 20000 \
            else (lambda s: None)

    def fun(z):
        qs = sim(z)
        r = ((qs if qs is not None else bad) - run.q) / res_scale
        state["nfev"] += 1
        out = r.ravel()
        if progress_every and state["nfev"] % progress_every == 0:
            th = z[:5] * scale[:5]
            log(f"[identify] iter {state['nfev']:4d}  cost {0.5 * out @ out:.6g}  "
                f"rms {np.sqrt(np.mean(out ** 2)):.3g} counts  theta "
                + " ".join(f"{v:.5g}" for v in th)
                + f"  ({time.monotonic() - state['t0']:.1f} s)")
        state["last"] = out
        return out

    def jac(z):
        """Forward differences; the 4 initial-state columns of all segments are perturbed
        together (segments are independent), so a Jacobian costs npar + 4 simulations."""
        f0 = state["last"] if state["last"] is not None else fun(z)
        J = np.zeros((f0.size, len(z)))
        for j in range(npar):
            dz = 1e-6 * max(1.0, abs(z[j]))
            zp = z.copy()
            zp[j] += dz
            qs = sim(zp)
            J[:, j] = (((qs if qs is not None else bad) - run.q) / res_scale).ravel() - f0
            J[:, j] /= dz
        if fit_x0:
            seg_of = np.empty(len(run.t), dtype=int)
            for i, (a, b) in enumerate(bounds):
                seg_of[a:b] = i
            for c in range(4):
                dz = 1e-4
                zp = z.copy()
                zp[npar + c::4] += dz
                qs = sim(zp)
                d = ((((qs if qs is not None else bad) - run.q) / res_scale).ravel() - f0) / dz
                rows = np.arange(f0.size)
                cols = npar + 4 * seg_of[rows // 2] + c
                J[rows, cols] = d
        return J

    t0 = time.monotonic()
    sol = least_squares(fun, z0, jac=jac, bounds=(lo, hi), method="trf", x_scale="jac",
                        max_nfev=max_nfev, xtol=1e-10, ftol=ftol, gtol=1e-10)
    th, fv, fc, x0s = unpack(sol.x)
    plant = _plant_with(base, th, fv, fc, eps=eps)
    if reference is None and initial.plant is not None:
        plant = plant.replace(u_max=initial.plant.u_max)
    q_sim = resimulate(plant, run.u, run.Ts, x0s, bounds, substeps)
    stats = {"cost": float(sol.cost), "nfev": int(sol.nfev), "njev": int(sol.njev or 0),
             "status": int(sol.status), "segments": nseg, "seconds": time.monotonic() - t0}
    stats.update(_position_stats(run, q_sim))
    res = FitResult(method="simulation-error", theta=np.asarray(th, dtype=float),
                    fv=np.asarray(fv, dtype=float), fc=np.asarray(fc, dtype=float),
                    gravity=gravity, friction=friction, plant=plant, stats=stats, t=run.t,
                    q=run.q, q_sim=q_sim, u=run.u, segments=bounds, friction_eps=eps,
                    notes=[f"least_squares: {sol.message}"])
    return res


def identify(t, q, u, *, method: str = "energy", friction: bool = False,
             reference: Optional[Plant] = None, gravity: Optional[float] = None,
             friction_eps: Optional[float] = None, sg_window: float = 0.1,
             window: Optional[float] = 1.0, segment: Optional[float] = 2.0,
             max_nfev: int = 60, progress_every: int = 5, log=None, substeps: int = 5,
             name: str = "identified") -> FitResult:
    """One call: raw samples (t [s], q (N, 2) [rad], u (N,) NATIVE unit held from each sample
    to the next) -> FitResult. method 'energy' or 'simulation-error' (the latter starts from
    the energy-method estimate). gravity / friction_eps default to the reference plant's
    (else 9.81 and 0.01)."""
    if method not in ("energy", "simulation-error"):
        raise ValueError(f"method must be 'energy' or 'simulation-error', got {method!r}")
    g0 = gravity if gravity is not None else (reference.gravity if reference else 9.81)
    eps = friction_eps if friction_eps is not None else (
        reference.friction_eps if reference else 0.01)
    run = prepare(make_run(t, q, u), sg_window)
    res = energy_method(run, gravity=g0, friction=friction, friction_eps=eps, window=window,
                        sg_window=sg_window, reference=reference,
                        segment=min(segment or 1.0, 1.0), resim=(method == "energy"))
    if method == "simulation-error":
        res = simulation_error_method(run, res, friction=friction, segment=segment,
                                      max_nfev=max_nfev, progress_every=progress_every,
                                      log=log, reference=reference, substeps=substeps)
    res.plant = res.plant.replace(name=name)
    if reference is not None:
        res.plant = res.plant.replace(u_max=reference.u_max)
    return res


# ---------------------------------------------------------------------------------------
# pure-sim excitation runs (tests, offline checks)
# ---------------------------------------------------------------------------------------
def simulate_excitation(plant: Plant, signal: Callable[[float], float], duration: float, *,
                        x0=(0.0, 0.0, 0.0, 0.0), h: float = 1e-3,
                        sample_period: Optional[float] = None, quantised: bool = True,
                        t_start: float = 0.0) -> Dict[str, np.ndarray]:
    """What a bag of the sim graph in excitation mode would hold, without the graph.

    The input signal(t) (native unit) is sampled every sample_period (default the plant's),
    saturated and held (ZOH) while the plant is integrated at step h; each sample is taken
    at the start of its period, like the sim node publishes it (the sim node's plant,
    ``PlantStepper``: positions encoder-quantised when ``quantised``, effort = the held input
    in N*m). Returns a dict with t (N,), q (N, 2), x (N, 4) true state, u (N,) native,
    effort (N,) N*m."""
    Ts = plant.sample_period if sample_period is None else sample_period
    sub = int(round(Ts / h))
    if sub < 1 or abs(sub * h - Ts) > 1e-9:
        raise ValueError("sample_period must be a multiple of h")
    n = int(round(duration / Ts))
    plant_sim = PlantStepper(plant, h, HeldCommand(), sample_every=sub, x0=x0,
                             quantised=quantised, input_gain=1.0)
    X = np.empty((n, 4))
    Q = np.empty((n, 2))
    U = np.empty(n)
    for k in range(n):
        plant_sim.command(plant_sim.t, float(signal(t_start + k * Ts)))
        X[k] = plant_sim.x
        Q[k] = plant_sim.begin_step(True).position
        U[k] = plant_sim.u_applied
        plant_sim.integrate()
        for _ in range(sub - 1):
            plant_sim.begin_step(False)
            plant_sim.integrate()
    return {"t": t_start + Ts * np.arange(n), "q": Q, "x": X, "u": U,
            "effort": U * plant.input_gain}


# ---------------------------------------------------------------------------------------
# plant YAML
# ---------------------------------------------------------------------------------------
def plant_yaml_dict(res: FitResult, *, name: Optional[str] = None, source: str = "",
                    reference: Optional[Plant] = None) -> dict:
    """The config/plants schema (pendubot_model.params) for a fit: lumped theta1..5 per metre
    in the native unit, gravity, friction (when fitted), rig data from ``reference`` (else
    the fit's plant; link lengths then l1 = theta3/theta5, l2 = 2 lc2 (uniform bar), and
    u_max the largest |u| of the record, the least the actuator is known to give, marked
    assumed)."""
    p = res.plant
    rig = reference if reference is not None else p
    assumed = []
    if reference is not None:
        ll = list(reference.link_lengths)
    else:
        l1 = float(res.theta[2] / res.theta[4]) if res.theta[4] > 0 else 0.2
        lc2 = float(res.theta[1] / res.theta[4]) * 0.75 if res.theta[4] > 0 else 0.1
        ll = [l1, 2.0 * lc2]
        assumed = ["link_lengths", "counts_per_rev", "sample_period", "u_max"]
    d = {
        "name": name or p.name,
        "source": source or f"identified by pendubot identify ({res.method})",
        "convention": "down_vertical",
        "input_unit": rig.input_unit,
        "input_gain": float(rig.input_gain),
        "u_max": float(rig.u_max) if math.isfinite(rig.u_max) else _record_u_max(res),
        "lumped": {"gravity": float(res.gravity),
                   **{n: float(v) for n, v in zip(THETA_NAMES, res.theta)}},
        "counts_per_rev": [int(c) for c in rig.counts_per_rev],
        "sample_period": float(rig.sample_period),
        "link_lengths": [float(v) for v in ll],
        "assumed": assumed,
        "notes": "; ".join([f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                            for k, v in res.stats.items()]),
    }
    if res.friction:
        d["friction"] = {"fv": [float(v) for v in res.fv], "fc": [float(v) for v in res.fc],
                         "eps": float(res.friction_eps)}
    return d


def _record_u_max(res: FitResult) -> float:
    u = np.abs(np.asarray(res.u if res.u is not None else [], dtype=float))
    u = u[np.isfinite(u)]
    if not u.size or not u.max() > 0:
        raise ValueError("u_max: no reference plant and no input in the record to bound it: "
                         "pass the rig's plant (--unit-of / reference)")
    return float(u.max())


def write_plant_yaml(res: FitResult, path, **kw) -> dict:
    """Write the fitted plant YAML (loadable with pendubot_model.load_plant(path))."""
    import yaml
    d = plant_yaml_dict(res, **kw)
    header = ("# Identified plant (pendubot_control.identification). Project convention:\n"
              "# q1 from the downward vertical; theta in the native input unit, per metre.\n")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(header)
        yaml.safe_dump(d, fh, sort_keys=False, default_flow_style=None)
    return d
