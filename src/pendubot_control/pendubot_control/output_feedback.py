"""Balancing by output feedback from the joint positions (seed 002, Lanari & Oriolo,
sec. 3.1.2; pure numpy/scipy, no ROS).

The linearisation at an equilibrium (``pendubot_model.linearize``; x~ = x - x_eq,
u~ = u - u_eq) is observable from y = q~ (C = [I 0]) and, away from the pole-zero
cancellations, from y = q~1 alone. Two ways to balance without measured velocities:

(i) separation principle: an observer's estimate in place of x in u~ = -K x~.

    full order (``luenberger``), current form, per sample interval dt:
        x^- = the model's prediction from x^ over dt with the inputs applied
        x^  = x^- + L (q - q^-)                 error e+ = (I - L C) Ad e,  Ad = exp(A dt)
    reduced order (``reduced``, Luenberger/Gopinath; q measured, only dq estimated):
        (q^-, dq^-) = the prediction from (q, dq^) over dt
        dq^ = dq^- + L (q - q^-),  q^ = q         error e+ = (A22 - L A12) e
    Both gains are placed (``observer_gain``: on the dual, closed form for the reduced
    one) on the ZOH linearisation at the setpoint; the prediction is the model's (at the
    setpoint it is Ad x~ + Bd u~ to first order, so the error dynamics are the linear
    observer's, and the input history between samples, the delays and the fill-in are the
    ones every estimator gets). Poles: ``observer_pole_factor`` x the balance loop's
    closed-loop poles (the sampled loop's, log z / Ts), or ``observer_poles`` given;
    discretised at the intervals between the samples the estimator is updated on (the
    rig's sample period, or the decimated ones), cached per interval.

(ii) the SISO dynamic compensator from y = q~1 alone, u~ = -G(s) y:

        G(s) = (b3 s^3 + b2 s^2 + b1 s + b0) / (s^3 + a2 s^2 + a1 s + a0)

    on P(s) = q1(s) / u(s) = N(s) / D(s) (deg N = 2, D = det(sI - A) monic of degree 4).
    The closed loop's characteristic polynomial a(s) D(s) + b(s) N(s) is set to the
    desired one of degree 7; its 7 lower coefficients are linear in the 7 unknowns, the
    Sylvester matrix of D and N (``diophantine``), singular exactly when D and N share a
    root (a pole-zero cancellation: the 'hidden' dynamics of the seed). At the up
    configurations (q1 + q2 = pi) H_e,22 = -a5 < 0, so N has a real zero in the right half
    plane (``rhp_zero``): P is non-minimum phase, and pole placement still stabilises.
    ``Compensator`` solves the same on the ZOH-sampled plant (with the loop's delay as
    input states) in the delta operator, checks the sampled closed loop, and gives the
    gain K_eff the compensator applies on the invariant subspace of the regulator poles
    (the catch test and region use it) and the map T from a state estimate to the
    compensator state on that subspace (the hand-over at the catch). Default poles
    (``compensator_poles``): the balance LQR's 4 closed-loop poles and
    ``compensator_pole_factor`` x its 3 slowest.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Optional, Sequence

import numpy as np
import scipy.linalg
import scipy.signal

from .design import zoh

C_Q = np.hstack([np.eye(2), np.zeros((2, 2))])   # y = q
C_Q1 = np.array([[1.0, 0.0, 0.0, 0.0]])          # y = q1
ESTIMATORS = ("luenberger", "reduced")
# the delay's 2m poles by default: near deadbeat, z = DELAY_Z, 2 DELAY_Z, ... (distinct:
# the hand-over's eigenvectors); at 2-7 x the fastest pole the gain on q1 was 1.8-340 x
DELAY_Z = 0.05
COND_LIMIT = 1e15  # the Sylvester matrix (columns scaled) counts as singular beyond
METHOD = "compensator"                            # balance_method of (ii)
# the compensator's regulator poles: the LQR's, designed with this method
REGULATOR_METHOD = "lqrd"


def _is_real(s: complex) -> bool:
    return abs(s.imag) <= 1e-9 * max(1.0, abs(s))


def conjugate_closed(poles: Sequence[complex], n: int, fastest: bool = True) -> np.ndarray:
    """``n`` of ``poles``, closed under conjugation, the fastest (largest |s|) first or the
    slowest; where one place is left and only a pair remains, a real pole at the pair's
    modulus (-|s|) takes it."""
    rest = sorted((complex(s) for s in poles), key=abs, reverse=fastest)
    out: list = []
    while len(out) < n and rest:
        s = rest.pop(0)
        if _is_real(s):
            out.append(complex(s.real, 0.0))
        elif len(out) + 2 <= n:
            j = min(range(len(rest)), key=lambda i: abs(rest[i] - s.conjugate()))
            out += [s, rest.pop(j)]
        else:
            out.append(complex(-abs(s), 0.0))
    if len(out) < n:
        raise ValueError(f"poles: need {n}, got {len(poles)}")
    return np.array(out)


def check_poles(poles: Sequence[complex], n: int, name: str) -> np.ndarray:
    """``n`` continuous poles, stable, in conjugate pairs; ValueError(reason) otherwise."""
    p = np.asarray(poles, dtype=complex)
    if p.size != n:
        raise ValueError(f"{name}: need {n} poles, got {p.size}")
    if np.any(p.real >= 0):
        raise ValueError(f"{name}: must all have negative real part")
    if not np.allclose(np.sort_complex(p), np.sort_complex(p.conj())):
        raise ValueError(f"{name}: complex poles must come in conjugate pairs")
    return p


def sampled_poles(Ad, Bd, K, Ts: float) -> np.ndarray:
    """The sampled loop's poles log(z) / Ts of Ad - Bd K (1/s); a real z < 0 (a pole
    beyond the Nyquist rate, which no real continuous pole samples to) as log |z| / Ts,
    so that the set stays conjugate-closed."""
    z = np.linalg.eigvals(Ad - Bd @ np.asarray(K, float).reshape(1, -1)).astype(complex)
    s = np.log(z)
    real = np.abs(z.imag) <= 1e-12 * np.maximum(1.0, np.abs(z))
    s[real] = np.log(np.abs(z[real]))
    return s / Ts


def _place(A, B, poles) -> np.ndarray:
    """F with eig(A - B F) = poles, B of two columns: scipy's robust placement (Kautsky,
    Nichols & Van Dooren; both outputs' innovations, the least sensitive eigenvectors)."""
    return np.asarray(scipy.signal.place_poles(A, B, poles).gain_matrix, dtype=float)


def _real_block(z: Sequence[complex]) -> np.ndarray:
    """A real 2x2 matrix with the eigenvalues z (two reals, or a conjugate pair)."""
    a, b = complex(z[0]), complex(z[1])
    if _is_real(a):
        return np.diag([a.real, b.real])
    return np.array([[a.real, abs(a.imag)], [-abs(a.imag), a.real]])


class ObserverDesign:
    """The observers at an equilibrium: continuous poles (``poles[kind]``) and the discrete
    gains per sample interval (``gain(kind, dt)``), made for the intervals ``prepare``
    gets (those the estimator will see) and for another interval only when it is more than
    INTERVAL_TOLERANCE off every one made (a dropped sample; stamps that jitter take the
    nearest). ``A``: the linearisation."""

    INTERVAL_TOLERANCE = 0.25

    def __init__(self, A, poles_full: Sequence[complex], poles_reduced: Sequence[complex]):
        self.A = np.asarray(A, dtype=float)
        self.poles = {"luenberger": np.asarray(poles_full, complex),
                      "reduced": np.asarray(poles_reduced, complex)}
        self._gains: Dict[str, Dict[float, np.ndarray]] = {k: {} for k in ESTIMATORS}

    def prepare(self, intervals: Sequence[float]) -> "ObserverDesign":
        """Make the gains for ``intervals`` now (the build's job, not the loop's)."""
        for dt in intervals:
            for kind in ESTIMATORS:
                if dt not in self._gains[kind]:
                    self._make(kind, float(dt))
        return self

    def _make(self, kind: str, dt: float) -> np.ndarray:
        g = self._gains[kind]
        if len(g) > 16:
            g.clear()
        L = g[dt] = observer_gain(self.A, kind, dt, self.poles[kind])
        return L

    def gain(self, kind: str, dt: float) -> np.ndarray:
        """L (4x2 for luenberger, 2x2 for reduced) for the sample interval dt, s."""
        g = self._gains[kind]
        if g:
            near = min(g, key=lambda d: abs(d - dt))
            if abs(near - dt) <= self.INTERVAL_TOLERANCE * near:
                return g[near]
        return self._make(kind, float(dt))

    def error_poles(self, kind: str, dt: float) -> np.ndarray:
        """The discrete observer error's eigenvalues z at dt (to check a design)."""
        Ad = scipy.linalg.expm(self.A * dt)
        L = self.gain(kind, dt)
        if kind == "luenberger":
            M = (np.eye(4) - L @ C_Q) @ Ad
        else:
            M = Ad[2:, 2:] - L @ Ad[:2, 2:]
        return np.linalg.eigvals(M)


def observer_gain(A, kind: str, dt: float, poles: Sequence[complex]) -> np.ndarray:
    """The discrete gain of ``kind`` at interval dt with error poles exp(poles dt).
    luenberger: eig((I - L C) Ad) = eig(Ad' - (C Ad)' L'), placed on the dual
    (``_place``); reduced: eig(A22 - L A12) with
    A12 invertible (about dt I), L = (A22 - Phi) A12^-1 for the real Phi with those
    eigenvalues (``_real_block``: each joint's velocity error on its own mode or one
    rotating pair)."""
    Ad = scipy.linalg.expm(np.asarray(A, float) * dt)
    z = np.exp(np.asarray(poles, complex) * dt)
    if kind == "luenberger":
        return _place(Ad.T, (C_Q @ Ad).T, z).T
    if kind == "reduced":
        return (Ad[2:, 2:] - _real_block(z)) @ np.linalg.inv(Ad[:2, 2:])
    raise ValueError(f"observer: must be one of {ESTIMATORS}, got {kind!r}")


def observer_poles(closed_loop: Sequence[complex], factor: float,
                   explicit: Optional[Sequence[complex]] = None):
    """(full-order poles (4), reduced-order poles (2)): ``explicit`` (4) else ``factor`` x
    the balance loop's closed-loop poles; the reduced observer takes the fastest
    conjugate-closed pair of the four."""
    if explicit is not None:
        p4 = check_poles(explicit, 4, "observer_poles")
    else:
        p4 = factor * np.asarray(closed_loop, complex)
    return p4, conjugate_closed(p4, 2, fastest=True)


def q1_transfer(A, B, discrete: bool = False):
    """q1 / u of the linearisation (A, B), or of its ZOH sampling (Ad, Bd) with
    ``discrete``: (num, den), coefficients highest power first, den = det(sI - A) (or
    det(zI - Ad)), monic of degree 4. Continuous: num has degree 2, since C B = C A B = 0
    (the input reaches q1 through its acceleration), so the higher coefficients ss2tf
    returns are structurally zero and dropped; sampled: degree 3 (C Bd != 0)."""
    num, den = scipy.signal.ss2tf(np.asarray(A, float), np.asarray(B, float).reshape(4, 1),
                                  C_Q1, np.zeros((1, 1)))
    return np.asarray(num[0][-(4 if discrete else 3):], float), np.asarray(den, float)


def rhp_zero(num) -> Optional[float]:
    """The largest real zero of P(s) with positive real part (the non-minimum phase zero),
    or None."""
    z = np.roots(np.trim_zeros(np.asarray(num, float), "f"))
    rz = [float(s.real) for s in z if _is_real(complex(s)) and s.real > 0]
    return max(rz) if rz else None


def diophantine(num, den, poles: Sequence[complex]):
    """(b, a) of G = b / a, deg b = deg a = n - 1 (n = deg den; the seed's third order for
    n = 4: b = [b3, b2, b1, b0], a = [1, a2, a1, a0]), such that a den + b num has the
    2n - 1 roots ``poles``: the Sylvester-matrix solution. ValueError(reason) where den
    and num share a root (the matrix is singular)."""
    poles = np.asarray(poles, complex)
    n = len(den) - 1
    # in sigma = s / w, w the poles' geometric mean modulus, the coefficients are of one
    # scale (the Sylvester matrix is otherwise ill-conditioned by powers of w alone):
    # den(w sigma) / w^n, num(w sigma) / w^n; back: a_i = a'_i w^i, b_i = b'_i w^i
    w = float(np.exp(np.mean(np.log(np.abs(poles)))))
    den = np.asarray(den, float) * w ** -np.arange(n + 1.0)
    num = np.asarray(num, float)
    num = num * w ** (len(num) - 1.0 - np.arange(len(num)) - n)
    poles = poles / w
    target = np.real(np.poly(poles))                                # degree 2n - 1, monic
    if len(target) != 2 * n:
        raise ValueError(f"compensator_poles: need {2 * n - 1}, got {len(target) - 1}")
    rhs = target - np.polymul(np.eye(1, n, 0).ravel(), den)        # minus s^(n-1) den
    cols = [np.polymul(den, np.eye(1, k + 1, 0).ravel()) for k in range(n - 2, -1, -1)]
    cols += [np.polymul(num, np.eye(1, k + 1, 0).ravel()) for k in range(n - 1, -1, -1)]
    S = np.zeros((2 * n, 2 * n - 1))
    for j, c in enumerate(cols):
        S[2 * n - len(c):, j] = c
    S, rhs = S[1:], np.asarray(rhs, float)[1:]                     # s^(2n-2) .. s^0
    scale = np.linalg.norm(S, axis=0)
    Sn = S / scale
    cond = np.linalg.cond(Sn)
    if cond > COND_LIMIT:
        common = [complex(r) for r in np.roots(den)
                  if abs(np.polyval(num, r)) < 1e-6 * max(1.0, abs(np.polyval(num, 0.0)))]
        if common:
            raise ValueError(f"P = q1/u has a pole-zero cancellation at {common[0]:.4g} "
                             "(Sylvester matrix singular): the linearisation is not "
                             "observable from q1 alone")
        raise ValueError(f"compensator: the Sylvester matrix of order {2 * n - 1} is too "
                         f"ill-conditioned to solve (cond {cond:.1e}; each sample of "
                         "compensator_delay adds a state: a lower rate or delay)")
    x = np.linalg.solve(Sn, rhs) / scale
    b, a = x[n - 1:], np.concatenate([[1.0], x[:n - 1]])
    return b * w ** np.arange(n), a * w ** np.arange(n)


def delayed_plant(A, B, Ts: float, delay: float):
    """The ZOH sampling at Ts of x' = A x + B u with the input acting ``delay`` s after
    its step (0 <= delay): (Ad, Bd) of the state [x, u_k-1, ..., u_k-m], m = ceil(delay /
    Ts): x+ = Ad x + B0 u_k-m + B1 u_k-m+1 (the input switches tau' = delay - (m - 1) Ts
    into the interval; B0 = e^(A (Ts - tau')) Gamma(tau'), B1 = Gamma(Ts - tau'))."""
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(4, 1)
    m = int(math.ceil(delay / Ts - 1e-9)) if delay > 0 else 0
    if m == 0:
        return zoh(A, B, Ts)
    tp = delay - (m - 1) * Ts
    E1, G1 = zoh(A, B, Ts - tp)
    _, Gp = zoh(A, B, tp)
    n = 4 + m
    Aa, Ba = np.zeros((n, n)), np.zeros((n, 1))
    Aa[:4, :4] = zoh(A, B, Ts)[0]
    Aa[:4, n - 1:n] += E1 @ Gp                       # u_k-m
    if m == 1:
        Ba[:4] += G1                                 # u_k-m+1 = u_k
    else:
        Aa[:4, n - 2:n - 1] += G1                    # u_k-m+1 from the history
    Ba[4, 0] = 1.0
    for i in range(1, m):
        Aa[4 + i, 3 + i] = 1.0
    return Aa, Ba


class Compensator:
    """The compensator at an equilibrium. ``num``, ``den``: P(s) = q1/u; ``b_s``, ``a_s``:
    G(s) of the seed's 7 poles on P(s) (printed by ``pendubot design``). What runs is the
    same Diophantine on the ZOH-sampled plant at Ts with the loop's ``delay`` (sample to
    input acting; ``delayed_plant``: m = ceil(delay / Ts) more states, so the compensator
    has order 3 + m and 7 + 2m poles: the 2m more at ``delay_poles``, by default near
    deadbeat at z = DELAY_Z (k + 1)), in the delta
    operator d = (z - 1) / Ts (Middleton & Goodwin): ``b``, ``a`` of G(d), the poles
    (exp(p Ts) - 1) / Ts, exact for the sampled loop. In z the poles crowd about z = 1 and
    polynomial coefficients fix them badly (at 2 ms the z-domain solve, and G(s)
    discretised by Tustin, put the loop's poles 1-3 1/s from the design, some far slower);
    in d they stay near the s-plane's.

    xc+ = xc + Ts (Ac xc + Bc y~), u~ = -(Cc xc + Dc y~) (``Ad``, ``Bd``, ``Cd``, ``Dd``);
    ``sampled``: the sampled closed loop's poles log z / Ts; ``T``: the hand-over map from
    [e, the m last inputs] to xc on the invariant subspace of the regulator poles (the
    4 given and the first m delay poles), on which the compensator applies u~ = -K_aug
    [e, inputs]; ``K_eff``: its gain on e where the last inputs equal the present one (the
    catch test's). ValueError(reason) when it cannot be built or the sampled loop is not
    stable."""

    def __init__(self, A, B, poles: Sequence[complex], Ts: float,
                 regulator: Optional[Sequence[complex]] = None, delay: float = 0.0,
                 delay_poles: Optional[Sequence[complex]] = None):
        A = np.asarray(A, float)
        B = np.asarray(B, float).reshape(4, 1)
        self.poles = check_poles(poles, 7, "compensator_poles")
        self.Ts = Ts = float(Ts)
        self.num, self.den = q1_transfer(A, B)
        self.b_s, self.a_s = diophantine(self.num, self.den, self.poles)
        Pa, Ba = delayed_plant(A, B, Ts, delay)
        n = Pa.shape[0]
        self.m = m = n - 4
        dp = np.asarray(delay_poles if delay_poles is not None else
                        [np.log(DELAY_Z * (k + 1)) / Ts for k in range(2 * m)], complex)[:2 * m]
        if len(dp) < 2 * m:
            raise ValueError(f"compensator: {2 * m} delay poles needed, got {len(dp)}")
        all_poles = np.concatenate([self.poles, dp])
        Ca = np.eye(1, n)
        Pdel, Bdel = (Pa - np.eye(n)) / Ts, Ba / Ts           # delta-operator plant
        num_d, den_d = scipy.signal.ss2tf(Pdel, Bdel, Ca, np.zeros((1, 1)))
        # the relative degree r (first Markov parameter C A^(r-1) B that is not a structural
        # zero: the input reaches q1 through the m history states) fixes deg num = n - r
        r, v = 1, Bdel
        while r < n and not np.any((Ca @ v) != 0.0):
            r, v = r + 1, Pdel @ v
        self.b, self.a = diophantine(num_d[0][-(n - r + 1):], den_d,
                                     np.expm1(all_poles * Ts) / Ts)
        Ac, Bc, Cc, Dc = scipy.signal.tf2ss(self.b, self.a)
        nc = n - 1
        self.Ad, self.Bd, self.Cd, self.Dd = np.eye(nc) + Ts * Ac, Ts * Bc, Cc, Dc
        Acl = np.block([[Pdel - Bdel @ Dc @ Ca, -Bdel @ Cc], [Bc @ Ca, Ac]])
        d, V = np.linalg.eig(Acl)
        z = 1.0 + Ts * d.astype(complex)
        self.sampled = np.log(z) / Ts
        if np.max(np.abs(z)) >= 1.0:
            raise ValueError(f"compensator: the sampled loop at Ts = {Ts:g} s is "
                             f"unstable (|z| = {np.max(np.abs(z)):.4f}; poles "
                             f"{np.round(self.sampled, 2).tolist()})")
        reg = (conjugate_closed(self.poles, 4, fastest=False) if regulator is None
               else np.asarray(regulator, complex))
        reg = np.concatenate([reg, dp[:m]])
        idx: list = []
        for r in reg:
            i = min((i for i in range(len(z)) if i not in idx),
                    key=lambda i: abs(self.sampled[i] - r))
            idx.append(i)
        Vs = V[:, idx]
        T = Vs[n:] @ np.linalg.inv(Vs[:n])
        self.T = np.real(T)
        K_aug = np.real(Dc @ Ca + Cc @ T).ravel()
        self.K_eff = K_aug[:4] / (1.0 + K_aug[4:].sum())

    def zeros(self) -> np.ndarray:
        """P(s)'s zeros."""
        return np.roots(np.trim_zeros(self.num, "f"))

    def plant_poles(self) -> np.ndarray:
        """P(s)'s poles."""
        return np.roots(self.den)


def compensator_poles(closed_loop: Sequence[complex], factor: float,
                      explicit: Optional[Sequence[complex]] = None):
    """(the 7 closed-loop poles, the regulator's 4 among them, the delay poles): ``explicit``
    (its 4 slowest conjugate-closed are the regulator's), else the 4 ``closed_loop`` poles
    and ``factor`` x the slowest conjugate-closed three of them; the delay poles None (the
    Compensator's default, ``delay_poles``)."""
    if explicit is not None:
        p = check_poles(explicit, 7, "compensator_poles")
        reg = conjugate_closed(p, 4, fastest=False)
    else:
        reg = np.asarray(closed_loop, complex)
        p = np.concatenate([reg, factor * conjugate_closed(reg, 3, fastest=False)])
    return p, reg, None


class OutputDesign:
    """The output feedback at one equilibrium: ``observer`` (ObserverDesign) and
    ``compensator`` (Compensator, or None where balance_method is not compensator)."""

    def __init__(self, observer: ObserverDesign, compensator: Optional[Compensator] = None):
        self.observer = observer
        self.compensator = compensator


@dataclass(frozen=True)
class OutputFeedback:
    """How to design the output feedback at an equilibrium (the parameters of group
    ``output_feedback``): ``build(A, B, K, Ts)`` -> OutputDesign, on the linearisation
    (A, B) and the balance gain K of the sampled loop at Ts (1 / rate); ValueError(reason)
    where it cannot be built. The observers' gains are made when asked for
    (``ObserverDesign.prepare``: laws.output_feedback ``Observers``, with the build)."""

    observer_factor: float = 3.0
    observer_poles: Optional[tuple] = None
    compensator: bool = False
    compensator_factor: float = 2.0
    compensator_poles: Optional[tuple] = None
    compensator_delay: float = 0.0     # s, from a sample to its input acting
    compensator_interval: float = 0.0  # s, between new samples (at least 1 / rate)

    def build(self, A, B, K, Ts: float) -> OutputDesign:
        A = np.asarray(A, float)
        m = observability(A, C_Q)
        if m < 1e-6:
            raise ValueError(f"observer: the linearisation is not observable from q "
                             f"(margin {m:.1e})")
        Ad, Bd = zoh(A, B, Ts)
        cl = sampled_poles(Ad, Bd, K, Ts)
        obs = ObserverDesign(A, *observer_poles(cl, self.observer_factor, self.observer_poles))
        comp = None
        if self.compensator:
            poles, reg, dp = compensator_poles(cl, self.compensator_factor,
                                               self.compensator_poles)
            Tc = max(Ts, self.compensator_interval)
            comp = Compensator(A, B, poles, Tc, reg, self.compensator_delay, dp)
        return OutputDesign(obs, comp)


class CompensatorState:
    """The compensator's runtime: ``step(comp, t_sample, y, e_hat, entry)`` -> u~ (the
    input about u_eq) from y = q1 - q1_sp of the newest sample, stamped t_sample: it steps
    once per new sample (its Ts is the interval between them) and holds its output in
    between (the fill-in's steps). At each balance entry the state starts at T [e_hat,
    u~ ...] (the estimate at the hand-over, on the regulator poles' subspace, the last
    inputs taken as the present one: as if the compensator had been running, the loop
    then moves on the regulator's modes)."""

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.entry = None
        self.xc = None
        self.t = None
        self.v = 0.0

    def step(self, comp: "Compensator", t_sample, y: float, e_hat, entry: int) -> float:
        if entry != self.entry or self.xc is None or len(self.xc) != comp.Ad.shape[0]:
            self.entry, self.t = entry, None
            e = np.asarray(e_hat, float)
            u = -float(comp.K_eff @ e)
            self.xc = comp.T @ np.concatenate([e, np.full(comp.m, u)])
        if t_sample != self.t:
            self.t = t_sample
            self.v = float(comp.Cd[0] @ self.xc + comp.Dd[0, 0] * y)
            self.xc = comp.Ad @ self.xc + comp.Bd[:, 0] * y
        return -self.v


def rollout(comp: "Compensator"):
    """``control(e) -> u~`` for the catch check (``SwitchLogic.holds``, stepped at the
    compensator's Ts): the compensator from its hand-over at the first error e, fed e[0]
    (q1) only after it, its input acting the m steps of its delay later (before them: the
    hand-over's input)."""
    st = CompensatorState()
    queue: list = []

    def control(e):
        u = st.step(comp, len(queue), e[0], e, 0)
        if not queue:
            queue.extend([u] * comp.m)
        queue.append(u)
        return queue[-1 - comp.m]
    return control


def observability(A, C) -> float:
    """The observability margin of (A, C) in [0, 1] (0: unobservable): the controllability
    margin of the dual (A', C')."""
    from pendubot_model import controllability_margin

    return controllability_margin(np.asarray(A, float).T, np.asarray(C, float).T)

