"""Swing-up by collocated partial feedback linearisation on the thesis trajectories
(Block 5.3-5.9; ``swingup.PFLSwingup``), swing-up method ``pfl``. Toward top the thesis's
negative kick precedes the step; with ``pfl_aim`` the kick's amplitude (top) or the sine's
(mid) is tuned on the model at build time so that the shot leaves the setpoint's energy
(``swingup.aim_shot``: the thesis tuned its shot on its rig by hand).

The trajectories start from hanging at rest: from anywhere else the law first settles the
arm there (an energy law toward E = 0), then swings; a swing whose trajectory ended
RETRY_AFTER s ago without a catch has failed and starts again the same way. The energy
method's mid swing-up (``mid_pump``) is the exception: from anywhere but rest it pumps at
once (phase ``pump``, the phase its trajectory ends in).
"""
from __future__ import annotations

import math

from pendubot_model import total_scalar
from pendubot_model.paramspec import ParamSpec

from ..swingup import EnergySwingup, PFLSwingup, aim_shot, lift_nearest
from .base import Law, LawSpec


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="pfl", **k)


PARAMS = (
    _P("pfl_top_kp", 150.0, "double", "PFL outer-loop Kp toward top (thesis 150)",
       range=(0.0, 1e4, 0.0)),
    _P("pfl_top_kd", 21.7, "double", "PFL outer-loop Kd toward top (thesis 21.7)",
       range=(0.0, 1e3, 0.0)),
    _P("pfl_mid_kp", 32.0, "double", "PFL outer-loop Kp toward mid (thesis 32)",
       range=(0.0, 1e4, 0.0)),
    _P("pfl_mid_kd", 4.85, "double", "PFL outer-loop Kd toward mid (thesis 4.85)",
       range=(0.0, 1e3, 0.0)),
    _P("pfl_mid_amplitude", 1.4, "double", "mid trajectory q1d = A sin(w t), rad (thesis 1.4)",
       range=(0.0, 3.0, 0.0)),
    _P("pfl_mid_frequency", 5.0, "double", "mid trajectory w, rad/s (thesis 5)",
       range=(0.1, 50.0, 0.0)),
    _P("kick_duration", 0.4, "double",
       "open-loop negative kick before the top step trajectory, s (0 = none; thesis ch. 5: "
       "'a small open loop step that sent the link in the negative direction')",
       range=(0.0, 1.0, 0.0)),
    _P("kick_amplitude", 0.0, "double",
       "kick input magnitude, plant unit (applied as -kick_amplitude; with pfl_aim the "
       "aimed value replaces it)", range=(0.0, 1e3, 0.0)),
    _P("pfl_aim", True, "bool",
       "swingup_method pfl: aim the thesis shot on the model at build time so that it "
       "leaves the arm with the setpoint's energy (top: the kick amplitude for "
       "kick_duration; mid: the sine amplitude nearest pfl_mid_amplitude; "
       "swingup.aim_shot); false: the configured values as they are"),
    _P("pfl_energy_ke", 0.0, "double",
       "PFL: energy-regulating term ke (E_sp - E)/E_top * dq1 added to the outer loop "
       "(0 = the thesis law exactly)", range=(0.0, 1e4, 0.0)),
)

# hanging at rest: E below this fraction of E_top, |q1| (rad) and both velocities (rad/s)
# below these
REST_ENERGY, REST_ANGLE, REST_VELOCITY = 0.01, 0.15, 0.5
RETRY_AFTER = 15.0  # s after the trajectory (and kick)
# the settling law toward hanging at rest (EnergySwingup kp, kd, ke with E_sp = 0)
SETTLE_GAINS = (16.0, 6.0, 4.0)


class PFLLaw(Law):
    """Settle, then the PFL trajectory toward the setpoint (phases settle | kick | swing)."""

    def __init__(self, model, q1: float, pfl: PFLSwingup):
        self.pfl = pfl
        self.settle = EnergySwingup(model, *SETTLE_GAINS)
        self.q1 = q1
        self.reset()

    def reset(self) -> None:
        self.started = False
        self.entry = None
        self.phase = ""
        self.pfl.reset()

    def carry(self, old) -> None:
        if not isinstance(old, PFLLaw):
            return
        self.started, self.entry = old.started, old.entry
        if old.pfl.kind == self.pfl.kind:
            self.pfl.t0, self.pfl.q1f, self.pfl.stall = old.pfl.t0, old.pfl.q1f, old.pfl.stall

    def __call__(self, t, x, ctx) -> float:
        if ctx.entry != self.entry:  # the mode was entered again: start from rest again
            self.entry, self.started = ctx.entry, False
        E = ctx.E
        if not self.started:
            if (E < REST_ENERGY * ctx.E_top and abs(math.remainder(x[0], 2 * math.pi)) < REST_ANGLE
                    and abs(x[2]) < REST_VELOCITY and abs(x[3]) < REST_VELOCITY):
                self.started = True
                self.phase = "swing"
                self.pfl.start(t, x, self.q1)
            elif self.pfl.pumps_mid:
                # the mid pump works from any motion (a fall from the mid balance leaves link 2
                # swinging): no settling first, which a frictionless elbow never ends
                # with link 1 held, and no trajectory, which starts from rest
                self.started = True
                self.pfl.start(t - self.pfl.pump_from, x, self.q1)
            else:
                self.phase = "settle"
                self.settle.q1f = lift_nearest(0.0, x[0])
                return self.settle(t, x, E, 0.0)[0]
        pfl = self.pfl
        u, _ = pfl(t, x, E, ctx.E_sp)
        tau = t - pfl.t0
        self.phase = ("kick" if (pfl.kind == "top" and tau < pfl.kick_duration)
                      else "pump" if pfl.pumping(t) else "swing")
        if tau > RETRY_AFTER + pfl.kick_duration:
            self.started = False
        return u


def build(ctx, *, mid_pump: bool = False) -> PFLLaw:
    """The law toward the setpoint's kind; ``mid_pump``: toward mid with the energy method's
    energy term and link-2 pump (``energy`` group, see laws.energy). With ``pfl_aim`` and
    ``swingup_method`` pfl the shot is aimed on the model (``swingup.aim_shot``)."""
    p, model, sp = ctx.params, ctx.model, ctx.parts["setpoint"]
    if sp.kind == "top":
        pfl = PFLSwingup(model, "top", p.pfl_top_kp, p.pfl_top_kd,
                         kick_duration=p.kick_duration, kick_amplitude=p.kick_amplitude,
                         ke=p.pfl_energy_ke)
    elif mid_pump:
        from .energy import MID_ENERGY_KE

        pfl = PFLSwingup(model, "mid", p.pfl_mid_kp, p.pfl_mid_kd, p.pfl_mid_amplitude,
                         p.pfl_mid_frequency, ke=p.pfl_energy_ke or MID_ENERGY_KE,
                         pump=p.energy_mid_pump, pump_velocity=p.energy_pump_velocity,
                         stall_boost=p.energy_stall_boost, adapt=p.energy_adapt)
    else:
        pfl = PFLSwingup(model, "mid", p.pfl_mid_kp, p.pfl_mid_kd, p.pfl_mid_amplitude,
                         p.pfl_mid_frequency, ke=p.pfl_energy_ke)
    if not mid_pump and p.pfl_aim and p.swingup_method == "pfl":
        aim_shot(model, pfl, sp.q1, total_scalar(model, sp.x), p.rate)
    return PFLLaw(model, sp.q1, pfl)


LAW = LawSpec("pfl", ("pfl", "swingup", "rate"), build, needs=("setpoint",), params=PARAMS)
