"""Setpoints along the continuum of equilibria with gains per setpoint (pure; no ROS).

Equilibria (Block 6.2-6.3): branch 'up' q1 + q2 = pi, branch 'down' q1 + q2 = 0,
u_eq = th4 g0 sin q1. The linearisation loses controllability where q2 = +-pi/2
(seed 002; Block: q2 = +-pi/2 with q1 = 0 or -pi in his convention), so setpoints whose q2
is within ``margin`` rad of +-pi/2 are refused with a ValueError carrying the reason.

Gains are recomputed by design() per setpoint (about a millisecond) and cached on a grid of
``grid`` rad: the gain at an arbitrary q1 is the linear interpolation of the two neighbouring
grid designs, so a slewing setpoint costs no design in the loop after the first pass.
"""
from __future__ import annotations

import math
from typing import Dict, Optional, Sequence, Tuple

from pendubot_model import equilibrium, wrap

from .design import design
from .output_feedback import METHOD as COMPENSATOR, REGULATOR_METHOD


def check_setpoint(plant, q1: float, branch: str, margin: float):
    """(x_eq, u_eq) or ValueError(reason) when within margin of q2 = +-pi/2 or bad branch."""
    if branch not in ("up", "down"):
        raise ValueError(f"branch: must be 'up' or 'down', got {branch!r}")
    if not math.isfinite(q1):
        raise ValueError("setpoint q1: must be finite")
    x_eq, u_eq = equilibrium(plant, q1, branch)
    d = abs(abs(wrap(x_eq[1])) - math.pi / 2)
    if d < margin:
        raise ValueError(
            f"setpoint q1 = {q1:.4f} rad on branch {branch!r} gives q2 = {x_eq[1]:.4f} rad, "
            f"{d:.3f} rad from the uncontrollable q2 = +-pi/2 (margin {margin:.3f} rad)")
    if abs(u_eq) > plant.u_max:
        raise ValueError(f"setpoint q1 = {q1:.4f}: holding input {u_eq:.3f} exceeds "
                         f"u_max {plant.u_max}")
    return [float(v) for v in x_eq], float(u_eq)


class GainScheduler:
    """Gains K(q1, branch) for u = u_eq - K (x - x_eq); explicit K overrides the design.
    ``output`` (an ``output_feedback.OutputFeedback``): the observers and (method
    ``compensator``: the LQR of REGULATOR_METHOD, then the compensator, whose K_eff is the
    gain) are designed with each gain, ``output_at``."""

    def __init__(self, plant, method: str = "lqrd", Ts: Optional[float] = None, Q=None, R=None,
                 poles=None, margin: float = 0.35, grid: float = 0.01,
                 K_explicit: Optional[Sequence[float]] = None,
                 max_pole: Optional[float] = None, bandwidth: Optional[float] = None,
                 output=None):
        self.plant = plant
        self.bandwidth = bandwidth  # butterworth / bessel (design); None or nan = automatic
        self.output = output
        self._out: Dict[Tuple[float, str], object] = {}  # (q1, branch) -> OutputDesign
        self.max_pole = max_pole
        self._R_used: Dict[str, float] = {}  # per branch: the R of the last bounded design
        self.method, self.Ts, self.Q, self.R, self.poles = method, Ts, Q, R, poles
        self.margin = margin
        self.grid = grid
        self.K_explicit = None if K_explicit is None else [float(k) for k in K_explicit]
        self._cache: Dict[Tuple[int, str], list] = {}

    def _design(self, q1: float, branch: str) -> list:
        x_eq, u_eq = equilibrium(self.plant, q1, branch)
        method = REGULATOR_METHOD if self.method == COMPENSATOR else self.method
        d = design(self.plant, x_eq, u_eq, method=method, Ts=self.Ts, Q=self.Q, R=self.R,
                   poles=self.poles, max_pole=self.max_pole,
                   R_hint=self._R_used.get(branch), bandwidth=self.bandwidth)
        if d.R is not None and self.R is not None and float(d.R[0, 0]) != float(self.R):
            self._R_used[branch] = float(d.R[0, 0])
        K = d.K_discrete if d.K_discrete is not None else d.K
        if self.output is not None:
            od = self._out[(q1, branch)] = self.output.build(d.A, d.B, K, self.Ts)
            if od.compensator is not None:
                K = od.compensator.K_eff
        return [float(k) for k in K]

    def outputs(self) -> list:
        """The OutputDesigns made so far."""
        return list(self._out.values())

    def output_at(self, q1: float, branch: str):
        """The OutputDesign at q1 (designed exactly there with its gain, else at the
        nearest grid point), or None without ``output``."""
        if self.output is None:
            return None
        od = self._out.get((q1, branch))
        return od if od is not None else self._grid_output(round(q1 / self.grid), branch)

    def _grid_output(self, i: int, branch: str):
        key = (i * self.grid, branch)
        od = self._out.get(key)
        if od is None:
            if self.K_explicit is not None:
                self._explicit_output(key[0], branch)
            else:
                self._grid_gain(i, branch)
            od = self._out[key]
        return od

    def _explicit_output(self, q1: float, branch: str) -> None:
        """The OutputDesign of the explicit gain at q1 (what ``_design`` makes with a
        designed one)."""
        from pendubot_model import linearize

        x_eq, _ = equilibrium(self.plant, q1, branch)
        A, B = linearize(self.plant, x_eq)
        self._out[(q1, branch)] = self.output.build(A, B, self.K_explicit, self.Ts)

    def exact(self, q1: float, branch: str) -> list:
        """Gain designed exactly at q1 (no cache; with ``output`` its OutputDesign too)."""
        if self.K_explicit is not None:
            if self.output is not None and (q1, branch) not in self._out:
                self._explicit_output(q1, branch)
            return list(self.K_explicit)
        return self._design(q1, branch)

    def _grid_gain(self, i: int, branch: str) -> list:
        key = (i, branch)
        K = self._cache.get(key)
        if K is None:
            K = self._design(i * self.grid, branch)
            self._cache[key] = K
        return K

    def gain(self, q1: float, branch: str) -> list:
        """Gain at q1: exact on grid points, else interpolated between grid designs."""
        if self.K_explicit is not None:
            return list(self.K_explicit)
        s = q1 / self.grid
        i = math.floor(s)
        w = s - i
        if w < 1e-9:
            return list(self._grid_gain(i, branch))
        a, b = self._grid_gain(i, branch), self._grid_gain(i + 1, branch)
        return [(1 - w) * ka + w * kb for ka, kb in zip(a, b)]

    def prime(self, q_from: float, q_to: float, branch: str) -> None:
        """Design the grid gains a slew from q_from to q_to needs, in the order the slew
        asks for them (``gain`` along the way; with an explicit gain the output feedback's
        grid designs, which ``output_at`` takes), so that the slew itself designs nothing."""
        if not (math.isfinite(q_from) and math.isfinite(q_to)):
            return
        if self.K_explicit is not None and self.output is None:
            return
        n = int(math.ceil(abs(q_to - q_from) / (0.5 * self.grid)))
        for k in range(n + 1):
            q1 = q_from + (q_to - q_from) * k / max(n, 1)
            if self.K_explicit is not None:  # the gain is given: its output feedback
                self._grid_output(round(q1 / self.grid), branch)
            else:
                self.gain(q1, branch)

    def gain_at(self, q1: float, branch: str) -> list:
        """The gain designed exactly at q1; ValueError(reason) if the design fails."""
        try:
            return self.exact(q1, branch)
        except ValueError as exc:
            raise ValueError(f"setpoint q1 = {q1:.4f} ({branch}): design failed: {exc}") from exc

    def setpoint(self, q1: float, branch: str):
        """(x_eq, u_eq, K) after the margin check; ValueError(reason) if refused."""
        x_eq, u_eq = check_setpoint(self.plant, q1, branch, self.margin)
        return x_eq, u_eq, self.gain_at(q1, branch)
