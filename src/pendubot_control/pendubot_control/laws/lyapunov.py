"""Fantoni, Lozano & Spong (2000) energy-based swing-up (``swingup.LyapunovEnergySwingup``),
swing-up method ``lyapunov`` (experimental; no parameters of its own)."""
from __future__ import annotations

from ..swingup import LyapunovEnergySwingup
from .base import Law, LawSpec

# wp (rad/s), zeta, c_e of LyapunovEnergySwingup
GAINS = (6.0, 0.7, 0.8)


class LyapunovLaw(Law):
    phase = "swing"

    def __init__(self, model, q1: float):
        self.sw = LyapunovEnergySwingup(model, *GAINS)
        self.q1 = q1

    def __call__(self, t, x, ctx) -> float:
        self.sw.q1f = self.q1
        return self.sw(t, x, ctx.E, ctx.E_sp)[0]


LAW = LawSpec("lyapunov", (), lambda ctx: LyapunovLaw(ctx.model, ctx.parts["setpoint"].q1),
              needs=("setpoint",))
