"""The switching's regions (``switching.SwitchLogic``): the catch test swing-up -> balance
and the fall-back balance -> swing-up, about the commanded setpoint and its gain."""
from __future__ import annotations

from ..switching import SwitchLogic, catch_ellipsoid
from .base import LawSpec


def build(ctx) -> SwitchLogic:
    p, model = ctx.params, ctx.model
    sp, K = ctx.parts["setpoint"], ctx.parts["design"].K
    win = p.catch_window if sp.kind == "top" else p.catch_window_mid
    switch = SwitchLogic(win, p.catch_q1, p.catch_q2, p.catch_u_fraction, model.u_max,
                         p.fall_q1, p.fall_q2)
    if win == "lqr":
        try:
            P, lev = catch_ellipsoid(model, sp.x, sp.u_eq, K, 1.0 / p.rate, p.catch_angle,
                                     p.catch_velocity, p.catch_u_fraction * model.u_max)
        except (ValueError, ArithmeticError) as exc:
            raise ValueError(f"catch_window lqr: {exc}") from exc
        switch.set_ellipsoid(P, p.catch_level * lev, p.catch_level)
    return switch


PART = LawSpec("catch", ("catch", "rate"), build, needs=("setpoint", "design"))
