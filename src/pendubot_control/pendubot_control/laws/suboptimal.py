"""The non-switching sub-optimal law (Ordaz-Oliver et al. 2011, eq. 13;
``suboptimal.SubOptimal``), mode ``suboptimal``: swing-up and balance in one.
``suboptimal_variant``: ``paper`` (13)-(14) as derived, or ``nearest``, the nearest law that
swings quanser_mck up (docs/controller.md, "The nearest law")."""
from __future__ import annotations

import math

from pendubot_model.paramspec import ParamSpec

from ..suboptimal import VARIANTS, SubOptimal
from .base import Law, LawSpec


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="suboptimal", **k)


PARAMS = (
    _P("suboptimal_Q", [8.0, 11.5, 5.0, 5.0], "double_array",
       "sub-optimal law Riccati weights, project order (seed 003 simulation values)",
       length=(4,), range=(0.0, 1e6, 0.0)),
    _P("suboptimal_R", 2.5, "double", "sub-optimal law input weight r11", range=(1e-9, 1e9, 0.0)),
    _P("suboptimal_kE", 49.8, "double", "sub-optimal law energy gain kE", range=(0.0, 1e6, 0.0)),
    _P("suboptimal_variant", "paper", "string",
       "paper: seed 003's eq. (13)-(14) as derived; nearest: the nearest law that swings "
       "quanser_mck up (r11 raised to the balance_sampling_ratio bound, E~ per E_top, P-bar "
       "with p13 = p23 = p33 = 0, linear term limited in torque and power; docs/controller.md "
       "'The nearest law')",
       choices=VARIANTS),
    _P("suboptimal_linear_limit", float("nan"), "double",
       "nearest: limit of the linear term k(x) xb, plant unit; nan = the gravity torque "
       "(theta4 + theta5) g0", range=(0.0, 1e6, 0.0), nan_ok=True),
    _P("suboptimal_power_limit", 19.0, "double",
       "nearest: the linear term also limited to w kE / (r11 |dq1|), i.e. its power to "
       "the energy term's at E~ = -E_top and |dq1| = sqrt(w); w in (rad/s)^2; nan = no such "
       "limit (docs/controller.md 'The nearest law')", range=(0.0, 1e6, 0.0), nan_ok=True),
)


class SubOptimalLaw(Law):
    """u = u_eq - (kE E~ / r11) dq1 - k(x) (x - x_eq) about the commanded setpoint."""

    def __init__(self, ctx):
        p, sp = ctx.params, ctx.parts["setpoint"]
        ratio = p.balance_sampling_ratio
        try:
            self.sub = SubOptimal(ctx.model, sp.x, sp.u_eq, p.suboptimal_Q, p.suboptimal_R,
                                  p.suboptimal_kE, variant=p.suboptimal_variant,
                                  max_pole=2 * math.pi * p.rate / ratio if ratio > 0 else None,
                                  linear_limit=p.suboptimal_linear_limit,
                                  power_limit=p.suboptimal_power_limit)
        except Exception as exc:  # noqa: BLE001 - any Riccati failure refuses the change
            raise ValueError(f"suboptimal_Q/R: Riccati solution failed: {exc}") from exc

    def __call__(self, t, x, ctx) -> float:
        return self.sub(x, ctx.E)


LAW = LawSpec("suboptimal", ("suboptimal", "rate", "balance"), SubOptimalLaw, needs=("setpoint",),
              params=PARAMS)
