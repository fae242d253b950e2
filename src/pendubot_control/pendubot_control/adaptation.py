"""Online re-identification of theta1..theta5 from the swing-up (pure; no ROS).

The balance gain, the catch region, the delay-compensating prediction and the swing-up's
energy are all designed on the plant's theta. When the rig is not the parameter file (a
different payload, a worn belt, a re-built link: the robustness sweep's theta +-25 %), the
nominal design can fail at the top even though the swing-up got there. The swing-up itself
is a rich excitation, so the controller fits theta from it while it swings, with the energy
method of Block's thesis (seed 000, sec. 4.2, eq. 4.8 in windows; ``identification.
energy_system``), and adopts the fit before it tries to catch:

    E(t_b) - E(t_a) = int_a^b u dq1,   E = DL(q, dq) . theta                (4.5), (4.8)

``ModelAdapter`` keeps the samples of the current swing-up and balance (``push``: the
sample time, the positions, the input in force at the sample: the sample's effort, else the
controller's input history), says when a fit is ``due`` (``after`` s of swing, then every
``period`` s, backing off while fits change nothing) and ``fit``s (``energy_fit``: the
thesis's windowed energy equations, with the input's switch instant between samples as one
more unknown). A fit is
accepted only if it is physically sensible (D positive definite, every theta_i within
``bound`` of the nominal value, the energy equations fitted to ``max_residual``); the caller
adopts it when it moves some theta_i by more than ``threshold`` from the model in use AND
by more than 3 standard errors of the fit (a delete-a-block jackknife), AND the fit predicts
the record's positions better than the model in use (open-loop predictions 0.3 s long from
the record's own states: the simulation error of thesis sec. 4.3 as a check, not a fit),
so a rig that is its parameter file keeps the nominal design (neither a poorly excited
direction nor the smoothed velocities' bias is a reason to change it).

With ``friction`` (model_adapt_friction) the joints' viscous and Coulomb friction are four
more unknowns of the same equations (``energy_fit``): a friction the file lacks (an elbow
damping) otherwise leaves them unbalanced, and the fit is refused for its residual. A
fitted friction counts as a change by the share of the input work it dissipates beyond the
model's (``friction_change``), and the adopted model carries it (``Fit.plant``).

In balance (``fit(friction_only=True)``, the controller's model_adapt_balance) theta is held
at the model in use and the friction alone is fitted (``energy_fit(theta=)``): a balance
does not excite theta, but a friction the model lacks drives the balance's own motion.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

import numpy as np
# imported here, not at the first fit: the first import takes ~1 s (scipy.signal), which
# would stall the control loop it runs in
from scipy.optimize import lsq_linear
from scipy.signal import savgol_filter  # noqa: F401 (identification.prepare's, see above)

from . import identification


# a change counts only beyond this many standard errors of the fit
SIGNIFICANCE = 3.0
# ... and only if the fit's position error over the record is at most this fraction of the
# model in use's (``ModelAdapter._predicts_better``), in predictions PREDICTION_SEGMENT s
# long (shorter ones are dominated by the initial velocities' error, the same for both)
PREDICTION_GAIN = 0.8
PREDICTION_SEGMENT = 0.3
# ``energy_fit`` drops a window whose end the smoothed positions miss by more than this many
# times the record's median miss (quantisation: ~0.3 counts): a failed catch's whirl
# biases the fit; much lower leaves too few windows
TRACK_FACTOR = 10.0


@dataclass
class Fit:
    theta: Tuple[float, float, float, float, float]
    change: float           # max_i |theta_i / theta_model_i - 1| over significant changes
    stats: Dict[str, float]
    samples: int
    # fitted joint friction (``friction``: fv, fc per joint, native units), else None
    fv: Optional[Tuple[float, float]] = None
    fc: Optional[Tuple[float, float]] = None
    theta_held: bool = False  # a fit of the friction alone (``friction_only``)

    def plant(self, base):
        """``base`` with the fitted theta (and friction, when fitted)."""
        if self.fv is None:
            return base.replace(theta=self.theta)
        return base.replace(theta=self.theta, fv=self.fv, fc=self.fc)


class ModelAdapter:
    """See module docstring. ``nominal``: the plant of the parameter file (the bounds are
    relative to it); times in s, on the samples' clock."""

    def __init__(self, nominal, *, after: float = 1.0, period: float = 1.0,
                 horizon: float = 5.0, window: float = 0.25, bound: float = 0.5,
                 max_residual: float = 0.1, sg_window: float = 0.05,
                 validate_last: float = 2.0, friction: bool = False):
        self.nominal = nominal
        self.friction = friction  # fit the joints' friction too (``energy_fit``)
        self.after = after
        self.period = period
        self.horizon = horizon
        self.window = window
        self.bound = bound
        self.max_residual = max_residual
        self.sg_window = sg_window
        self.validate_last = validate_last  # s of the record the prediction check covers
        self.fits = 0       # fits computed (accepted or not) since reset
        self.rejected = 0
        self.last_reason = ""
        self.reset()

    def reset(self) -> None:
        """Forget the buffered record (a new swing-up starts)."""
        # rows (t, q1, q2, u in force at t) [_i0:_n]: a push writes a row, a snapshot copies
        # a slice (lists turned into arrays at each snapshot cost the step 0.2-0.4 ms)
        self._rec = np.empty((1024, 4))
        self._i0 = self._n = 0
        self._next_fit = None
        self._backoff = 1.0  # x period: doubles after each fit that changes nothing

    def configure(self, after: float, period: float, bound: float,
                  friction: bool = False) -> None:
        """The schedule, bound and friction fit from the controller's parameters
        (model_adapt_*)."""
        self.after, self.period, self.bound = after, period, bound
        self.friction = friction

    def push(self, t: float, q1: float, q2: float, u: float) -> None:
        """A new sample at t (strictly later than the last one pushed, else ignored)."""
        r, n = self._rec, self._n
        if n > self._i0 and t <= r[n - 1, 0]:
            return
        if n == len(r):  # full: drop what is older than the horizon, or grow
            keep = r[self._i0:n]
            if len(keep) > len(r) // 2:
                r = np.empty((2 * len(r), 4))
            r[:len(keep)] = keep
            self._rec, self._i0, n = r, 0, len(keep)
        r[n] = (t, q1, q2, u)
        self._n = n + 1
        if self._next_fit is None:
            self._next_fit = t + self.after
        if t - r[self._i0, 0] > 1.2 * self.horizon:
            self._i0 += int(np.searchsorted(r[self._i0:self._n, 0], t - self.horizon))

    @property
    def start(self) -> Optional[float]:
        """The stamp of the record's first sample (None: the record is empty)."""
        return float(self._rec[self._i0, 0]) if self._n > self._i0 else None

    def due(self, t: float) -> bool:
        return self._next_fit is not None and t >= self._next_fit

    def snapshot(self):
        """The buffered record as arrays (t, q (N, 2), u (N,) in force at each sample), for
        ``fit`` (which may then run on another thread); schedules the next fit."""
        if self._next_fit is not None and self._n > self._i0:
            self._next_fit = float(self._rec[self._n - 1, 0]) + self.period * self._backoff
        r = self._rec[self._i0:self._n]
        return r[:, 0].copy(), r[:, 1:3].copy(), r[:, 3].copy()

    def outcome(self, adopted: bool) -> None:
        """What came of the last fit: after one that changed nothing the next waits twice as
        long (at most 8 periods), so a swing-up that goes on long costs little; after an
        adopted one the next is due one period on (the new model is worth checking)."""
        self._backoff = 1.0 if adopted else min(8.0, 2.0 * self._backoff)
        if adopted and self._next_fit is not None and self._n > self._i0:
            # the next fit was scheduled with the old back-off
            self._next_fit = min(self._next_fit, float(self._rec[self._n - 1, 0]) + self.period)

    def fit(self, record, model_theta: Sequence[float], model_friction=None,
            friction_only: bool = False) -> Optional[Fit]:
        """The energy-method fit of ``record`` (from ``snapshot``), or None with
        ``last_reason`` saying why it is not usable. ``change`` is against the model in use,
        ``model_theta`` and (with ``friction``) ``model_friction`` = (fv, fc), default none:
        a friction change counts as the share of the record's input work that the fitted
        friction dissipates beyond the model's (``friction_change``). ``friction_only``:
        theta held at ``model_theta``, the friction fitted alone (``energy_fit(theta=)``)."""
        return self.count(*self.fitter().evaluate(record, model_theta, model_friction,
                                                  friction_only))

    def fitter(self) -> "ModelAdapter":
        """A copy with the configuration and no record: what ``evaluate`` needs, small
        enough to hand to another process with the record (``fit_job``)."""
        c = copy.copy(self)
        c._rec, c._i0, c._n = np.empty((0, 4)), 0, 0
        return c

    def count(self, fit: Optional[Fit], reason: str) -> Optional[Fit]:
        """Take a fit's outcome from ``evaluate`` into the counters and ``last_reason``."""
        self.fits += 1
        if fit is None:
            self.rejected += 1
        self.last_reason = reason
        return fit

    def evaluate(self, record, model_theta: Sequence[float], model_friction=None,
                 friction_only: bool = False) -> Tuple[Optional[Fit], str]:
        """``fit``'s computation, changing nothing of this adapter but ``last_reason``:
        (the fit or None, why not usable or not significant, '' otherwise)."""
        t, q, u = record
        self.last_reason = ""
        fit = None
        friction = self.friction or friction_only
        try:
            th, stats, run = energy_fit(t, q, u, self.nominal.gravity, self.window,
                                        self.sg_window, friction=friction,
                                        friction_eps=self.nominal.friction_eps,
                                        theta=model_theta if friction_only else None)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            self.last_reason = f"no fit: {exc}"
        else:
            nom = np.asarray(self.nominal.theta, dtype=float)
            ratio = th / nom
            lo, hi = 1.0 / (1.0 + self.bound), 1.0 + self.bound
            if not np.all(np.isfinite(th)) or np.any(ratio < lo) or np.any(ratio > hi):
                self.last_reason = (f"theta/nominal {np.round(ratio, 3).tolist()} outside "
                                    f"[{lo:.2f}, {hi:.2f}]")
            elif not stats["energy_rel"] <= self.max_residual:
                self.last_reason = (f"energy residual {stats['energy_rel']:.3f} > "
                                    f"{self.max_residual}")
            else:
                # significant changes only: a poorly excited direction (theta2 and theta5
                # together on Block's rig after 1 s: up to +-12 % at an 8-14 % jackknife
                # standard error) must not replace the parameter file
                m = np.asarray(model_theta, float)
                sig = np.abs(th - m) > SIGNIFICANCE * np.asarray(stats["se_rel"]) * th
                change = float(np.max(np.where(sig, np.abs(th / m - 1.0), 0.0)))
                fv = fc = None
                if friction:
                    mf = model_friction or ((0.0, 0.0), (0.0, 0.0))
                    fv, fc = friction_kept(stats, mf)
                    change = max(change, friction_change(stats, fv, fc, mf))
                self.last_reason = ""
                if change > 0.0 and not self._predicts_better(run, th, m, stats, fv, fc,
                                                              model_friction):
                    change = 0.0
                fit = Fit(tuple(float(v) for v in th), change, stats, len(t), fv, fc,
                          friction_only)
        if friction_only and self.last_reason:
            self.last_reason = f"friction alone (balance): {self.last_reason}"
        return fit, self.last_reason


    def _predicts_better(self, run, th, model_theta, stats, fv=None, fc=None,
                         model_friction=None) -> bool:
        """Whether the fit predicts the record's positions better than the model in use
        (``identification.prediction_rms``; ``PREDICTION_GAIN``; the ratio goes to
        ``stats['prediction_ratio']``). The jackknife bounds the equation error's spread,
        not its bias: the four fits on the nominal block rig in the ROS graph with a
        significant change (theta4 +5 % at a 1 % error, its theta2 / theta5 at -18 / -14 %;
        three with theta1 2-3 % off) each predict the positions 1.05-4 x WORSE than the
        parameter file; the fits adopted on rigs really 25 % off predict 2-30 x better."""
        alpha = stats["alpha"]
        ue = run.u.copy()
        ue[:-1] = alpha * run.u[:-1] + (1.0 - alpha) * run.u[1:]
        pred = dataclasses.replace(run, u=ue)
        fitted = self.nominal.replace(theta=tuple(th))
        in_use = self.nominal.replace(theta=tuple(model_theta))
        if fv is not None:
            fitted = fitted.replace(fv=fv, fc=fc)
        if model_friction is not None:
            in_use = in_use.replace(fv=tuple(model_friction[0]), fc=tuple(model_friction[1]))
        try:
            rms = identification.prediction_rms(
                pred, [fitted, in_use],
                segment=PREDICTION_SEGMENT, last=self.validate_last)
        except (ValueError, ArithmeticError) as exc:
            self.last_reason = f"prediction check: {exc}"
            return False
        # per prediction, then the geometric mean: a few pieces through the chaotic top
        # diverge for both models and would decide a plain RMS
        ratio = float(np.exp(np.mean(np.log(np.maximum(rms[0], 1e-300)
                                            / np.maximum(rms[1], 1e-300)))))
        stats["prediction_ratio"] = ratio
        if not ratio <= PREDICTION_GAIN:
            self.last_reason = (f"the fit predicts the motion no better than the model in use "
                                f"(position error {ratio:.2f} x)")
            return False
        return True


def fit_job(fitter: ModelAdapter, record, model_theta, model_friction, friction_only: bool):
    """The fit as a job for another process (``worker``): ``fitter.evaluate(...)``."""
    return fitter.evaluate(record, model_theta, model_friction, friction_only)


def energy_fit(t, q, u, gravity: float, window: float = 0.25, sg_window: float = 0.05,
               skip: int = 10, friction: bool = False, friction_eps: float = 0.01,
               theta: Optional[Sequence[float]] = None):
    """(theta (5,), stats, run) from samples t, q (N, 2) and u (N,) = the input in force AT
    each sample (the samples' effort); run: the ``identification.Run`` it fitted on.

    Thesis eq. 4.8 in windows of ``window`` s (every window / 4), E = DL . theta (4.5) from
    Savitzky-Golay positions and velocities (``identification.prepare``). Between two
    samples the input switches from u[k] to u[k+1] at an instant the samples do not show
    (the command's transport), and at 200 Hz with a swing-up's bang-bang-like input that
    instant moves theta2/theta5 by tens of per cent. So the work over [t_k, t_k+1) is
    (alpha u[k] + (1 - alpha) u[k+1]) (q1[k+1] - q1[k]) with alpha in [0, 1] (the fraction
    of the interval the old input still acts) a sixth unknown: the equations stay linear,
        DL(b) - DL(a)) . theta - alpha (Wa - Wb) = Wb,
    Wa / Wb the work sums with u[k] / u[k+1]. Bounded least squares (theta >= 0,
    0 <= alpha <= 1) on normalised columns; theta3 clipped to 0.99 sqrt(theta1 theta2) if
    the fit's inertia matrix is not positive definite (kept: a rig can be that close).
    Windows with an end where the filter does not follow the positions (``TRACK_FACTOR``),
    and windows over a gap of the record (``identification.gap_free``), are left out
    (``stats['rows_dropped']``).

    ``friction``: four more unknowns >= 0, each joint's viscous and Coulomb friction, whose
    work the input also does (``identification.energy_system``'s columns, App. A):
        ... + fv_i int dq_i^2 dt + fc_i int tanh(dq_i / eps) dq_i dt;
    stats then holds ``fv``, ``fc`` (native units), their jackknife standard errors
    ``se_fv``, ``se_fc``, and each term's dissipated work over the record as a share of the
    input's, ``friction_share`` [fv1, fv2, fc1, fc2].

    ``theta`` given: theta is held there and only alpha and the friction are fitted (the
    energy change DL . theta goes to the right-hand side; ``friction`` implied, ``se_rel``
    zeros): a balance's record moves too little to pin theta down, but the motion a
    friction the model lacks causes (a limit cycle) shows that friction's work."""
    run = identification.make_run(t, q, u)
    identification.prepare(run, sg_window)
    DL = identification.energy_regressors(run.q_s, run.dq, gravity)
    # where the cubic filter does not follow the positions (a whirl after a failed catch)
    # its velocities are biased, and every window ending there is wrong: those are dropped
    miss = np.max(np.abs(run.q - run.q_s), axis=1)
    tracked = miss <= TRACK_FACTOR * max(float(np.median(miss)), 1e-9)
    dq1 = np.diff(run.q[:, 0])
    Wa = np.zeros(len(run.t))
    Wb = np.zeros(len(run.t))
    Wa[1:] = np.cumsum(run.u[:-1] * dq1)
    Wb[1:] = np.cumsum(run.u[1:] * dq1)
    a, b = identification.window_rows(len(run.t), run.Ts, window, skip=skip)
    keep = tracked[a] & tracked[b] & identification.gap_free(run, a, b)
    dropped = int(len(a) - np.count_nonzero(keep))
    a, b = a[keep], b[keep]
    if len(a) < 8:
        raise ValueError(f"record too short: {len(a)} windows"
                         + (f" ({dropped} more the filter does not follow)" if dropped else ""))
    fixed = theta is not None
    friction = friction or fixed
    k = 0 if fixed else 5  # the column of alpha; the friction's follow it
    cols = [] if fixed else [DL[b] - DL[a]]
    cols.append(-((Wa[b] - Wa[a]) - (Wb[b] - Wb[a])))
    if friction:
        F = identification.friction_columns(run.dq, run.Ts, friction_eps)
        cols.append(F[b] - F[a])
    A = np.column_stack(cols)
    work_rhs = Wb[b] - Wb[a]
    rhs = work_rhs - (DL[b] - DL[a]) @ np.asarray(theta, float) if fixed else work_rhs
    scale = identification.column_scale(A)
    As = A / scale
    upper = np.full(A.shape[1], np.inf)
    upper[k] = scale[k]   # alpha <= 1
    sol = lsq_linear(As, rhs, bounds=(np.zeros(A.shape[1]), upper))
    x = sol.x / scale
    resid = A @ x - rhs
    se = identification.jackknife_se(As, rhs) / scale
    if fixed:
        th = np.asarray(theta, float).copy()
        se_rel = [0.0] * 5
    else:
        th = x[:5].copy()
        if th[0] * th[1] <= th[2] ** 2:
            th[2] = 0.99 * math.sqrt(th[0] * th[1])
        se_rel = [float(v) for v in se[:5] / np.maximum(th, 1e-300)]
    stats = {"rows": int(len(rhs)), "rows_dropped": dropped, "alpha": float(x[k]),
             "energy_rel": float(np.linalg.norm(resid)
                                 / max(np.linalg.norm(work_rhs), 1e-300)),
             "se_rel": se_rel}
    if friction:
        work = max(float(np.sum(np.abs(work_rhs))), 1e-300)
        f, sf = x[k + 1:k + 5], se[k + 1:k + 5]
        stats["fv"], stats["fc"] = [float(v) for v in f[:2]], [float(v) for v in f[2:]]
        stats["se_fv"], stats["se_fc"] = [float(v) for v in sf[:2]], [float(v) for v in sf[2:]]
        stats["friction_share"] = [float(np.sum(np.abs(A[:, k + 1 + i] * f[i]))) / work
                                   for i in range(4)]
    return th, stats, run


def friction_kept(stats, model_friction=((0.0, 0.0), (0.0, 0.0))
                  ) -> Tuple[Tuple[float, float], Tuple[float, float]]:
    """(fv, fc) of a friction fit where each coefficient the record does not pin down (its
    difference from the model in use's, ``model_friction`` = (fv, fc), within SIGNIFICANCE
    standard errors) is the model's."""
    vals = stats["fv"] + stats["fc"]
    ses = stats["se_fv"] + stats["se_fc"]
    model = list(model_friction[0]) + list(model_friction[1])
    kept = [v if abs(v - m) > SIGNIFICANCE * s else m for v, s, m in zip(vals, ses, model)]
    return (kept[0], kept[1]), (kept[2], kept[3])


def friction_change(stats, fv, fc, model_friction) -> float:
    """The share of the record's input work that the kept friction (fv, fc) dissipates
    beyond the model in use's (model_friction = (fv, fc)): per coefficient, the fit's share
    scaled by |kept - model| / kept, the largest of the four."""
    fitted = list(fv) + list(fc)
    model = list(model_friction[0]) + list(model_friction[1])
    share = stats["friction_share"]
    out = 0.0
    for f, m, s in zip(fitted, model, share):
        if f > 0.0:
            out = max(out, s * abs(f - m) / f)
    return out
