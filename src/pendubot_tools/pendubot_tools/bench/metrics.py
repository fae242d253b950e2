"""Pure trajectory metrics for the quality benchmark (no ROS; numpy only).

All functions take sampled arrays: t (N,), x (N, 4) = [q1, q2, dq1, dq2], u (N,) where u[k]
is the input held from t[k] to t[k+1] (zero-order hold; the last sample's hold time is the
median step). Inputs are in whatever unit the caller passes (the bench passes N*m).
Angle errors against the target are wrapped into (-pi, pi].
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

import numpy as np


def wrap(a):
    """Angles wrapped into [-pi, pi)."""
    return np.remainder(np.asarray(a, dtype=float) + np.pi, 2 * np.pi) - np.pi


def hold_times(t) -> np.ndarray:
    """Duration each sample is held: t[k+1] - t[k], the last one the median step."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return np.zeros(len(t))
    d = np.diff(t)
    return np.append(d, np.median(d))


def in_region(x, x_sp, tol_q1: float, tol_q2: float, tol_dq: float = math.inf) -> np.ndarray:
    """Boolean per sample: |wrapped q1 - q1_sp| < tol_q1, |q2 - q2_sp| < tol_q2 and both
    |dq| < tol_dq."""
    x = np.asarray(x, dtype=float)
    e1 = np.abs(wrap(x[:, 0] - x_sp[0]))
    e2 = np.abs(wrap(x[:, 1] - x_sp[1]))
    ok = (e1 < tol_q1) & (e2 < tol_q2)
    if math.isfinite(tol_dq):
        ok &= (np.abs(x[:, 2] - x_sp[2]) < tol_dq) & (np.abs(x[:, 3] - x_sp[3]) < tol_dq)
    return ok


def entry_time_staying(t, ok) -> Optional[float]:
    """First time from which ``ok`` holds for every later sample (to the end); None if the
    last sample is not ok."""
    ok = np.asarray(ok, dtype=bool)
    if len(ok) == 0 or not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    i = 0 if len(bad) == 0 else bad[-1] + 1
    return float(np.asarray(t)[i])


def swingup_time(t, x, x_sp, tol_q1: float = 0.35, tol_q2: float = 0.45) -> Optional[float]:
    """Time (from t[0]) after which the arm STAYS in the balance region until the end
    (seed 001's window by default); None if it is not there at the end."""
    te = entry_time_staying(t, in_region(x, x_sp, tol_q1, tol_q2))
    return None if te is None else te - float(np.asarray(t)[0])


# rad/s: the velocity band of the settling time. The estimate's chatter in balance from the
# encoders' quantisation alone reaches 0.42-0.63 rad/s on dq2 in the ROS graph (Block's rig),
# so a 0.5 rad/s band would time chatter peaks, not the settling; 1 rad/s is the robustness
# suite's end criterion too
SETTLE_DQ = 1.0


def settling_time(t, x, x_sp, tol_q: float = 0.05, tol_dq: float = SETTLE_DQ) -> Optional[float]:
    """Time (from t[0]) after which |angle errors| < tol_q and |dq| < tol_dq until the end."""
    te = entry_time_staying(t, in_region(x, x_sp, tol_q, tol_q, tol_dq))
    return None if te is None else te - float(np.asarray(t)[0])


def max_abs_u(u) -> float:
    u = np.asarray(u, dtype=float)
    return float(np.max(np.abs(u))) if len(u) else 0.0


def energy_abs_work(x, u) -> float:
    """Sum over steps of |u_k (q1_{k+1} - q1_k)|: the actuator's absolute mechanical work
    (N*m * rad = J when u is in N*m)."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if len(u) < 2:
        return 0.0
    dq1 = np.diff(x[:, 0])
    return float(np.sum(np.abs(dq1 * u[:-1])))


def integral_abs_u(t, u) -> float:
    """Integral of |u| dt (ZOH)."""
    return float(np.sum(np.abs(np.asarray(u, dtype=float)) * hold_times(t)))


def integral_u2(t, u) -> float:
    """Sum of u^2 dt (ZOH)."""
    u = np.asarray(u, dtype=float)
    return float(np.sum(u * u * hold_times(t)))


def torque_smoothness(u) -> float:
    """Standard deviation of the per-step input change du_k = u_{k+1} - u_k."""
    u = np.asarray(u, dtype=float)
    if len(u) < 3:
        return 0.0
    return float(np.std(np.diff(u)))


def velocity_cost(t, x) -> float:
    """Sum of (dq1^2 + dq2^2) dt."""
    x = np.asarray(x, dtype=float)
    return float(np.sum((x[:, 2] ** 2 + x[:, 3] ** 2) * hold_times(t)))


def balance_phase(modes) -> slice:
    """The samples of the last stretch in mode ``balance`` that lasts to the end (empty
    when the run does not end balancing)."""
    i = len(modes)
    while i > 0 and modes[i - 1] == "balance":
        i -= 1
    return slice(i, len(modes))


METRIC_NAMES = ("swingup_time", "settling_time", "max_abs_u", "energy_abs_work",
                "integral_abs_u", "integral_u2", "torque_smoothness",
                "balance_torque_smoothness", "velocity_cost")

# the composite score's terms and each one's reference: the default configuration's pure
# figures of `bench quality` (docs/benchmarks.md), per rig and target; test_bench_metrics
# checks that the default still scores about 1.0
SCORE_TERMS = ("swingup_time", "energy_abs_work", "integral_u2", "torque_smoothness",
               "velocity_cost")
SCORE_REFERENCE = {
    ("block1996_energy", "top"): (0.647, 6.637, 3.349, 0.02676, 74.96),
    ("block1996_energy", "mid"): (1.887, 3.691, 1.256, 0.02141, 129.4),
    ("kourtikakis2014", "top"): (0.56, 0.8976, 0.05782, 0.008705, 56.1),
    ("kourtikakis2014", "mid"): (2.31, 1.591, 0.2882, 0.008433, 411),
    ("quanser_mck", "top"): (1.175, 1.012, 0.05155, 0.006363, 250.9),
    ("quanser_mck", "mid"): (2.864, 0.6409, 0.03517, 0.003883, 318),
}


def composite_score(m: Dict[str, Optional[float]], rig: str, target: str) -> Optional[float]:
    """Mean over SCORE_TERMS of metric / its SCORE_REFERENCE (1.0: the default swing-up's
    figures, lower is better); None when the rig has no reference or the swing-up failed."""
    ref = SCORE_REFERENCE.get((rig, target))
    if ref is None or any(m.get(k) is None for k in SCORE_TERMS):
        return None
    return float(np.mean([m[k] / r for k, r in zip(SCORE_TERMS, ref)]))


def all_metrics(t, x, u, x_sp, region=(0.35, 0.45), modes=None) -> Dict[str, Optional[float]]:
    """Every metric of METRIC_NAMES for one run (``modes``: the controller's mode per
    sample, for the balance phase's std(du); None: not computed)."""
    bal = balance_phase(modes) if modes is not None else None
    return {
        "swingup_time": swingup_time(t, x, x_sp, *region),
        "settling_time": settling_time(t, x, x_sp),
        "max_abs_u": max_abs_u(u),
        "energy_abs_work": energy_abs_work(x, u),
        "integral_abs_u": integral_abs_u(t, u),
        "integral_u2": integral_u2(t, u),
        "torque_smoothness": torque_smoothness(u),
        "balance_torque_smoothness": (None if bal is None or bal.stop - bal.start < 3
                                      else torque_smoothness(np.asarray(u)[bal])),
        "velocity_cost": velocity_cost(t, x),
    }


def agreement(a: Optional[float], b: Optional[float]) -> Optional[float]:
    """Relative difference |a - b| / max(|a|, |b|) (0 = identical); None when one is None
    and the other is not (1.0 is returned for that case as 'total disagreement')."""
    if a is None and b is None:
        return 0.0
    if a is None or b is None:
        return 1.0
    m = max(abs(a), abs(b))
    return 0.0 if m == 0 else abs(a - b) / m


def percentiles(values: Sequence[float]) -> Dict[str, float]:
    """p50, p99, max, mean, n of a sample (nan when empty)."""
    v = np.asarray(list(values), dtype=float)
    if len(v) == 0:
        return {"n": 0, "p50": math.nan, "p99": math.nan, "max": math.nan, "mean": math.nan}
    return {"n": int(len(v)), "p50": float(np.percentile(v, 50)),
            "p99": float(np.percentile(v, 99)), "max": float(np.max(v)),
            "mean": float(np.mean(v))}
