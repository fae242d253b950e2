"""Time-varying LQR along a trajectory, at the controller's rate (pure: numpy, scipy).

On the grid tau_k = k Ts, k = 0..n (n Ts >= T), the model is linearised about the nominal
(x0_k, u0_k) (``trajopt.jacobians``) and discretised by zero-order hold, to third order in
Ts (A Ts is at most ~0.3 at the rates used: the rest is < 1e-4):
e_k+1 = A_k e_k + B_k du_k with e = x - x0, du = u - u0. The weights are those of the
continuous cost int e' Q e + R du^2 dt taken over one step (Q Ts, R Ts), so that S and the
funnel's level do not depend on the rate. The discrete Riccati recursion runs backwards
from S_n, the infinite-horizon solution at the goal (the DARE of the sampled linearisation
there, so that the gain at the end is a balance LQR):

    K_k = (R + B_k' S_k+1 B_k)^-1 B_k' S_k+1 A_k
    S_k = Q + A_k' S_k+1 (A_k - B_k K_k)                 (Tedrake, Underactuated Robotics,
                                                          "Linear quadratic regulators")
and the tracking law is u = u0(tau) - K(tau) (x - x0(tau)). e' S(tau) e is the cost-to-go
of an error e at tau: the funnel test of ``laws.trajectory``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .trajopt import dynamics, jacobians


@dataclass(frozen=True)
class Plan:
    """The tracking plan on the grid tau (n+1,): nominal x0 (n+1, 4), u0 (n+1,), gains
    K (n+1, 4), cost-to-go S (n+1, 4, 4); Ts the grid step."""

    tau: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    K: np.ndarray
    S: np.ndarray
    Ts: float

    @property
    def T(self) -> float:
        return float(self.tau[-1])


def discretise(A, B, Ts: float):
    """(Ad (n, 4, 4), Bd (n, 4, 1)) of the rows A (n, 4, 4), B (n, 4): the zero-order hold's
    exp(A Ts) and int_0^Ts exp(A s) ds B to third order in Ts."""
    I = np.eye(4)
    A2 = A @ A
    Ad = I + A * Ts + A2 * (Ts ** 2 / 2) + A2 @ A * (Ts ** 3 / 6)
    G = I * Ts + A * (Ts ** 2 / 2) + A2 * (Ts ** 3 / 6)
    return Ad, G @ B[:, :, None]


def plan(plant, traj, Ts: float, Q, R: float) -> Plan:
    """The TVLQR plan along ``traj`` (trajopt.Trajectory) on ``plant`` at step Ts, state
    weight Q (4 diagonal entries) and input weight R of the continuous cost (module
    docstring)."""
    n = int(np.ceil(traj.T / Ts - 1e-9))
    tau = np.arange(n + 1) * Ts
    x0, u0 = traj.sample(plant, tau)
    x0[-1], u0[-1] = traj.x[-1], traj.u[-1]
    A, B = jacobians(dynamics(plant), x0, u0)
    Qm = np.diag(np.asarray(Q, dtype=float)) * Ts
    Rm = np.array([[float(R) * Ts]])
    Ads, Bds = discretise(A, B, Ts)
    S = np.empty((n + 1, 4, 4))
    K = np.empty((n + 1, 4))
    Ad, Bd = Ads[-1], Bds[-1]
    S[-1] = scipy.linalg.solve_discrete_are(Ad, Bd, Qm, Rm)
    K[-1] = np.linalg.solve(Rm + Bd.T @ S[-1] @ Bd, Bd.T @ S[-1] @ Ad).ravel()
    for k in range(n - 1, -1, -1):
        Ad, Bd = Ads[k], Bds[k]
        Sn = S[k + 1]
        Kk = np.linalg.solve(Rm + Bd.T @ Sn @ Bd, Bd.T @ Sn @ Ad)
        Sk = Qm + Ad.T @ Sn @ (Ad - Bd @ Kk)
        S[k] = 0.5 * (Sk + Sk.T)
        K[k] = Kk.ravel()
    return Plan(tau, x0, u0, K, S, float(Ts))
