"""Balance gain design at an equilibrium (pure: numpy, scipy, python-control; no ROS).

Control law, project state order x = [q1, q2, dq1, dq2]:

    u = u_eq - K (x - x_eq)                         (Kourtikakis eq. 12; Block's u = -K x)

Methods
- 'dlqr':  zero-order-hold discretisation at Ts, then the discrete Riccati equation with
           per-sample weights Q, R (control.dlqr, method='scipy').
- 'lqrd':  MATLAB ``lqrd``: the CONTINUOUS cost int(x'Qx + u'Ru) dt sampled exactly over one
           ZOH period (Van Loan), giving Qd, Rd and a cross term Nd, then dlqr. This is what
           Block's thesis used (ch. 6) and reproduces its K_top / K_mid.
- 'lqr':   continuous LQR.
- 'place' / 'acker': continuous pole placement (control.place / control.acker).
- 'butterworth' / 'bessel': the canonical placements of seed 002 (3.1.1): the poles of the
           normalised 4th-order prototype (-3 dB at 1 rad/s: Butterworth on the unit circle,
           Bessel scipy's ``norm='mag'``) scaled to ``bandwidth`` rad/s and placed by
           Ackermann's formula K = gamma p*(A) (gamma the last row of the inverse
           controllability matrix; seed 002 writes u = K x, hence its minus sign). Without a
           bandwidth: the LQR design's, ``lqr_bandwidth``.

For continuous designs with Ts given, K_discrete is the average-gain equivalent of
Kourtikakis eq. (13) (Kleinman & Rao 1977):

    K~ = K [ (1/Ts) int_0^Ts exp((A - B K) t) dt ]  ~=  K + (Ts/2) K (A - B K)

computed exactly by default (the bracket via the exponential of an augmented matrix);
``average_gain(..., exact=False)`` gives the first-order form printed in the paper.
Note the closed-loop matrix A - BK (not A) in the exponent.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np
import scipy.linalg

CANONICAL = ("butterworth", "bessel")
METHODS = ("dlqr", "lqrd", "lqr", "place", "acker") + CANONICAL
# Block's thesis orders the state [q1, dq1, q2, dq2]; ours is [q1, q2, dq1, dq2].
THESIS_TO_PROJECT = (0, 2, 1, 3)  # ours[i] = thesis[THESIS_TO_PROJECT[i]]


@dataclass(frozen=True)
class Design:
    """Result of ``design``: u = u_eq - K (x - x_eq); for a sampled controller use
    K_discrete (equal to K for the discrete methods dlqr/lqrd; None if no Ts)."""

    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    K_discrete: Optional[np.ndarray]
    x_eq: np.ndarray
    u_eq: float
    method: str
    Ts: Optional[float]
    Q: Optional[np.ndarray] = None
    R: Optional[np.ndarray] = None
    poles: Optional[np.ndarray] = None

    def closed_loop_poles(self) -> np.ndarray:
        """Eigenvalues of A - B K (continuous closed loop with the continuous-time view of K)."""
        return np.linalg.eigvals(self.A - self.B @ self.K.reshape(1, -1))

    def control(self, x) -> float:
        """u = u_eq - K_used (x - x_eq), with K_used = K_discrete if present else K."""
        K = self.K_discrete if self.K_discrete is not None else self.K
        return float(self.u_eq - K @ (np.asarray(x, dtype=float) - self.x_eq))


def thesis_to_project(v) -> np.ndarray:
    """Reorder a vector (gain row, state) from Block's [q1, dq1, q2, dq2] to [q1, q2, dq1, dq2]."""
    return np.asarray(v, dtype=float)[list(THESIS_TO_PROJECT)]


def thesis_matrix_to_project(M) -> np.ndarray:
    """Similarity permutation of a 4x4 matrix (A, Q) from Block's state order to ours."""
    idx = list(THESIS_TO_PROJECT)
    return np.asarray(M, dtype=float)[np.ix_(idx, idx)]


thesis_gain_to_project = thesis_to_project


def zoh(A, B, Ts: float):
    """Zero-order-hold discretisation (Ad, Bd) via the augmented matrix exponential."""
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * Ts)
    return E[:n, :n], E[:n, n:]


def lqrd_weights(A, B, Q, R, Ts: float):
    """Discrete weights (Qd, Rd, Nd) equivalent to the continuous cost over one ZOH sample
    (Van Loan 1978), as MATLAB's lqrd."""
    n, m = B.shape
    F = np.zeros((n + m, n + m))
    F[:n, :n], F[:n, n:] = A, B
    W = scipy.linalg.block_diag(Q, R)
    big = np.block([[-F.T, W], [np.zeros_like(F), F]]) * Ts
    E = scipy.linalg.expm(big)
    phi22 = E[n + m:, n + m:]
    Wd = phi22.T @ E[:n + m, n + m:]
    Wd = 0.5 * (Wd + Wd.T)
    return Wd[:n, :n], Wd[n:, n:], Wd[:n, n:]


def dlqr_gain(Ad, Bd, Q, R, N=None) -> np.ndarray:
    """Discrete LQR gain for u_k = -K x_k (scipy DARE; no slycot)."""
    n, m = Bd.shape
    N = np.zeros((n, m)) if N is None else N
    P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, R, s=N)
    return np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad + N.T)


def average_gain(A, B, K, Ts: float, exact: bool = True) -> np.ndarray:
    """Kourtikakis eq. (13): K~ = K (1/Ts) int_0^Ts exp((A-BK)t) dt (exact), or the
    first-order form K + Ts/2 K (A - B K) with exact=False."""
    K = np.asarray(K, dtype=float).reshape(1, -1)
    Acl = A - B @ K
    if not exact:
        return (K + 0.5 * Ts * K @ Acl).ravel()
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:] = Acl, np.eye(n)
    integral = scipy.linalg.expm(M * Ts)[:n, n:]  # int_0^Ts exp(Acl t) dt
    return (K @ integral / Ts).ravel()


def _diag_or_matrix(M, n, name):
    M = np.atleast_1d(np.asarray(M, dtype=float))
    if M.ndim == 1:
        if M.size != n:
            raise ValueError(f"{name}: need {n} diagonal entries, got {M.size}")
        M = np.diag(M)
    if M.shape != (n, n):
        raise ValueError(f"{name}: need shape ({n}, {n}), got {M.shape}")
    return M


def design(plant, x_eq, u_eq: float, method: str = "dlqr", Ts: Optional[float] = None,
           Q=None, R=None, poles: Optional[Sequence[complex]] = None,
           min_margin: float = 1e-3, exact_average: bool = True,
           max_pole: Optional[float] = None, R_hint: Optional[float] = None,
           bandwidth: Optional[float] = None) -> Design:
    """Design a balance gain K for u = u_eq - K (x - x_eq) at the equilibrium (x_eq, u_eq).

    Q (4 diagonal entries or 4x4, project state order; default identity) and R (default 1)
    for the LQR methods; poles (4 continuous-time poles) for place/acker. Ts is required
    for dlqr/lqrd and optional otherwise (gives K_discrete by the average-gain method).
    Raises ValueError for bad arguments or when the linearisation's controllability margin
    is below min_margin (the margin grows ~0.4 * |q2 -+ pi/2| near the singular points, so
    the default 1e-3 refuses setpoints within a few mrad of q2 = +-pi/2).

    max_pole (rad/s, LQR methods): when the design puts a closed-loop pole faster than this,
    R is raised until none is (``bounded_R``, starting from ``R_hint`` if given), as far as R
    can move them.

    bandwidth (rad/s, butterworth/bessel): the prototype's; None or nan = ``lqr_bandwidth``
    of the LQR design with Q, R (and max_pole) at the same equilibrium.
    """
    from pendubot_model import controllability_margin, linearize

    if method not in METHODS:
        raise ValueError(f"method: must be one of {METHODS}, got {method!r}")
    x_eq = np.asarray(x_eq, dtype=float)
    A, B = linearize(plant, x_eq, u_eq)
    margin = controllability_margin(A, B)
    if margin < min_margin:
        raise ValueError(f"equilibrium q = ({x_eq[0]:.4f}, {x_eq[1]:.4f}) is (nearly) "
                         f"uncontrollable: margin {margin:.2e} < {min_margin:.0e}")
    if Ts is not None and not Ts > 0:
        raise ValueError("Ts: must be positive")
    try:
        if method in CANONICAL:
            if bandwidth is None or math.isnan(bandwidth):
                lqr = design(plant, x_eq, u_eq, "lqrd" if Ts else "lqr", Ts, Q, R,
                             min_margin=min_margin, max_pole=max_pole, R_hint=R_hint)
                bandwidth = lqr_bandwidth(lqr)
            poles = canonical_poles(method, bandwidth)
        d = _design(A, B, x_eq, u_eq, method, Ts, Q, R, poles, exact_average)
        if max_pole is not None and d.R is not None and _fastest(d) > max_pole:
            d = bounded_R(lambda r: _design(A, B, x_eq, u_eq, method, Ts, Q, r, poles,
                                            exact_average), float(d.R[0, 0]), max_pole,
                          hint=R_hint)
        return d
    except (np.linalg.LinAlgError, ValueError) as exc:
        if isinstance(exc, ValueError) and str(exc).split(":")[0] in ("Q", "R", "Ts", "poles", "bandwidth"):
            raise
        raise ValueError(f"{method}: design failed at q = ({x_eq[0]:.4f}, {x_eq[1]:.4f}): {exc}") from exc


def _design(A, B, x_eq, u_eq, method, Ts, Q, R, poles, exact_average) -> Design:
    Qm = Rm = P = None
    K_discrete = None
    if method in ("dlqr", "lqrd", "lqr"):
        Qm = _diag_or_matrix(np.ones(4) if Q is None else Q, 4, "Q")
        Rm = _diag_or_matrix(1.0 if R is None else R, 1, "R")
        if method == "lqr":
            S = scipy.linalg.solve_continuous_are(A, B, Qm, Rm)
            K = np.linalg.solve(Rm, B.T @ S).ravel()
        else:
            if Ts is None:
                raise ValueError(f"Ts: required for method {method!r}")
            Ad, Bd = zoh(A, B, Ts)
            if method == "dlqr":
                K = dlqr_gain(Ad, Bd, Qm, Rm).ravel()
            else:
                Qd, Rd, Nd = lqrd_weights(A, B, Qm, Rm, Ts)
                K = dlqr_gain(Ad, Bd, Qd, Rd, Nd).ravel()
            K_discrete = K
    else:
        if poles is None:
            raise ValueError(f"poles: required for method {method!r}")
        P = np.asarray(poles, dtype=complex)
        if P.size != 4:
            raise ValueError(f"poles: need 4 poles, got {P.size}")
        if np.any(P.real >= 0):
            raise ValueError("poles: must all have negative real part")
        import control

        fn = control.place if method == "place" else control.acker  # canonical: Ackermann
        K = np.real(np.asarray(fn(A, B, P), dtype=complex)).ravel()
    if K_discrete is None and Ts is not None:
        K_discrete = average_gain(A, B, K, Ts, exact=exact_average)
    return Design(A=A, B=B, K=K, K_discrete=K_discrete, x_eq=x_eq, u_eq=float(u_eq),
                  method=method, Ts=Ts, Q=Qm, R=Rm, poles=P)


def loop_poles(d: Design) -> np.ndarray:
    """The closed-loop poles, rad/s: of the sampled loop (log z / Ts) when the design has a
    sampled gain, else of A - B K."""
    if d.K_discrete is None or d.Ts is None:
        return d.closed_loop_poles()
    Ad, Bd = zoh(d.A, d.B, d.Ts)
    z = np.linalg.eigvals(Ad - Bd @ d.K_discrete.reshape(1, -1)).astype(complex)
    return np.log(z) / d.Ts


def _fastest(d: Design) -> float:
    """|s| of the fastest closed-loop pole, rad/s (``loop_poles``)."""
    return float(np.abs(loop_poles(d)).max())


def canonical_poles(kind: str, bandwidth: float) -> np.ndarray:
    """The 4 poles of the normalised 4th-order Butterworth or Bessel prototype (-3 dB at
    1 rad/s) times ``bandwidth`` rad/s (seed 002, 3.1.1: "canonical placements")."""
    from scipy.signal import besselap, buttap

    if kind not in CANONICAL:
        raise ValueError(f"kind: must be one of {CANONICAL}, got {kind!r}")
    if not (math.isfinite(bandwidth) and bandwidth > 0):
        raise ValueError(f"bandwidth: must be positive, got {bandwidth}")
    proto = buttap(4)[1] if kind == "butterworth" else besselap(4, norm="mag")[1]
    return bandwidth * np.asarray(proto, dtype=complex)


def lqr_bandwidth(d: Design) -> float:
    """The natural frequency of an LQR design's closed loop, |p1 p2 p3 p4|^(1/4) rad/s
    (``loop_poles``): a 4th-order prototype of this bandwidth has the same constant term
    of its characteristic polynomial, det(A - B K). Its slowest pole would not do: on the
    seed rigs it is below the open loop's unstable pole at the top (block1996_energy 4.0
    against 9.4 rad/s)."""
    return float(np.prod(np.abs(loop_poles(d))) ** 0.25)


def bounded_R(design_at, R: float, max_pole: float, span: float = 1e6,
              iterations: int = 30, hint: Optional[float] = None) -> Design:
    """The design of the least R' in [R, span R] whose closed-loop poles are all within
    max_pole rad/s (bisection on log R' to 1 %; the fastest pole falls as R' grows), or of
    span R when none is: as R' grows the LQR's poles go to the stable open-loop poles and
    the mirror images of the unstable ones, so a bound below those cannot be met.
    ``design_at(R')`` designs with input weight R'. ``hint``: an R' found nearby (the
    neighbouring setpoint's): steps of HINT_STEP from it down (or up) to where the bound
    starts to hold, within HINT_STEP of the least R', in two or three designs where the
    bisection takes a dozen (about 20 ms: inside the control loop when a slewing setpoint
    reaches a new grid point); after HINT_STEPS steps the bisection goes on from there."""
    lo, hi = math.log(R), math.log(R * span)
    best = None
    if hint is not None and R < hint < R * span:
        d = design_at(hint)
        meets = _fastest(d) <= max_pole
        step = 1.0 / HINT_STEP if meets else HINT_STEP
        r = hint
        for i in range(HINT_STEPS + 1):
            if meets:
                best, hi = d, math.log(r)
            else:
                lo = math.log(r)
            r_next = r * step
            if i == HINT_STEPS or not R < r_next < R * span:
                break
            d_next = design_at(r_next)
            meets_next = _fastest(d_next) <= max_pole
            if meets_next != meets:  # bracketed: the lower end fails, the upper meets
                return d_next if meets_next else d
            r, d, meets = r_next, d_next, meets_next
    if best is None:
        best = design_at(math.exp(hi))
        if _fastest(best) > max_pole:
            return best
    for _ in range(iterations):
        if hi - lo < 0.01:
            break
        mid = 0.5 * (lo + hi)
        d = design_at(math.exp(mid))
        if _fastest(d) > max_pole:
            lo = mid
        else:
            hi, best = mid, d
    return best


# bounded_R: the steps from a hint (a factor of R), and how many before it bisects
HINT_STEP, HINT_STEPS = 1.05, 4


def slowest_mode(plant, x_eq, K, Ts: Optional[float] = None) -> float:
    """Real part (1/s) of the slowest closed-loop mode of u = u_eq - K (x - x_eq) on
    ``plant`` linearised at x_eq (its viscous friction included, ``linearize``): of
    A - B K, or with Ts of the sampled loop Ad - Bd K as log(z) / Ts."""
    from pendubot_model import linearize

    A, B = linearize(plant, np.asarray(x_eq, dtype=float))
    K = np.asarray(K, dtype=float).reshape(1, -1)
    if Ts is None:
        return float(np.linalg.eigvals(A - B @ K).real.max())
    Ad, Bd = zoh(A, B, Ts)
    z = np.linalg.eigvals(Ad - Bd @ K).astype(complex)
    return float((np.log(z) / Ts).real.max())


def friction_margin(plant, x_eq, K, b2_range: Sequence[float], Ts: Optional[float] = None,
                    points: int = 21) -> float:
    """The worst ``slowest_mode`` of the gain K over elbow viscous friction fv2 in
    [b2_range[0], b2_range[1]] (``points`` values; the shoulder's as the plant's): the
    closed loop's margin against a friction range, not only at its nominal point (< 0:
    stable over all of it)."""
    lo, hi = float(b2_range[0]), float(b2_range[1])
    worst = -math.inf
    for b2 in np.linspace(lo, hi, points):
        p = plant.replace(fv=(plant.fv[0], float(b2)))
        worst = max(worst, slowest_mode(p, x_eq, K, Ts))
    return worst
