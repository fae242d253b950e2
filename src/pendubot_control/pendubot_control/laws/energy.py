"""Energy-pumping swing-up (Spong-style outer loop on the collocated PFL inner loop;
``swingup.EnergySwingup``), swing-up method ``energy``.

Toward top it pumps the energy to E_sp + energy_margin E_top plus the learnt offset; toward
mid it is the thesis's mid trajectory with an energy term and the link-2 pump
(``laws.pfl`` with ``mid_pump``).
"""
from __future__ import annotations

import math

from pendubot_model.paramspec import ParamSpec

from ..swingup import EnergySwingup
from . import pfl
from .base import Law, LawSpec


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="energy", **k)


PARAMS = (
    _P("energy_kp", 60.0, "double", "energy swing-up: PD Kp on q1 - q1d", range=(0.0, 1e4, 0.0)),
    _P("energy_kd", 8.0, "double", "energy swing-up: PD Kd on dq1", range=(0.0, 1e3, 0.0)),
    _P("energy_ke", 0.0, "double",
       "energy swing-up: pumping gain on (E_sp - E) dq1 with E normalised by E_sp (Spong's "
       "term; it stalls once the PD holds link 1, so the default pumps with energy_pump)",
       range=(0.0, 1e4, 0.0)),
    _P("energy_margin", 0.01, "double",
       "energy swing-up toward top: pump to E_sp + energy_margin * E_top (> 0: link 2 goes "
       "over the top slowly instead of creeping toward it, so it passes through the catch "
       "region every revolution even with a model error in E)", range=(-0.5, 1.0, 0.0)),
    _P("energy_pump", 200.0, "double",
       "energy swing-up: link-2 pump gain, rad/s^2 per unit (E_sp - E) / E_top: adds "
       "-energy_pump (E_sp - E) / E_top sat(cos q2 (dq1 + dq2) / energy_pump_velocity) to "
       "q1'' (moves the elbow against link 2's swing, like a pendulum with a driven pivot, "
       "so energy enters even while the PD holds link 1 still; 0 = off)",
       range=(0.0, 1e4, 0.0)),
    _P("energy_mid_pump", 150.0, "double",
       "toward mid (swingup_method energy): once the PFL mid trajectory is over, the same "
       "driven-pivot pump on link 2's OWN energy, rad/s^2 per unit (E2_sp - E2) / E2_sp "
       "with E2 = theta2 (dq1 + dq2)^2 / 2 + g theta5 (1 - cos(q1 + q2)) and E2_sp = "
       "2 g theta5 (link 2 upright): a missed first pass is pumped up again while the PD "
       "holds link 1 down (0 = off: the thesis shot and its energy term only)",
       range=(0.0, 1e4, 0.0)),
    _P("energy_pump_velocity", 1.0, "double",
       "energy swing-up: link-2 absolute velocity, rad/s, at which the pump term saturates",
       range=(0.01, 100.0, 0.0)),
    _P("energy_brake", 0.5, "double",
       "energy swing-up: above E_sp + energy_brake * E_top the input is -u_max sat(dq1 / 2 rad/s) "
       "(removes energy whatever the model error; until E is under half that band again). "
       "Guards against the pump spinning link 1 up when the model is off (0 = off)",
       range=(0.0, 10.0, 0.0)),
    _P("energy_adapt", 1.0, "double",
       "energy swing-up: gain of the energy-target adaptation (raise the target by the "
       "potential link 2 misses at an apex short of upright, lower it by the kinetic energy "
       "of an uncaught pass above the margin's; within +-0.3 E_top; 0 = off, the model's "
       "energy only)", range=(0.0, 2.0, 0.0)),
    _P("energy_stall_boost", 1.0, "double",
       "energy swing-up and mid pump: once the pumped energy, > 3 % of its scale (E_top; "
       "2 g theta5 while link 1 is held) below its target (2 % above), has come no 1 % closer "
       "for 1 s, the pump gain grows by this x its "
       "value per s (at most 10 x; back at twice the rate once within 1.5 % below / 1 % "
       "above; 0 = off)", range=(0.0, 20.0, 0.0)),
    _P("energy_whirl", 0.0, "double",
       "energy swing-up toward top: while link 2's own energy theta2 (dq1 + dq2)^2 / 2 + "
       "g theta5 (1 - cos(q1 + q2)) is above energy_whirl x its upright value 2 g theta5 "
       "(link 2 whirling round, which the total energy at its target does not show while "
       "link 1 wanders), the pump acts on the energy with link 1 at rest at the setpoint, "
       "as while link 1 is held (0 = off; block1996_energy's overlay 1.5)",
       range=(0.0, 100.0, 0.0)),
    _P("energy_held_angle", 0.3, "double",
       "energy swing-up toward top: link 1 within this of the setpoint, rad, and slower than "
       "1 rad/s counts as held: the pump then regulates the energy with link 1 at rest there, "
       "and the energy-target adaptation reads link 2's apexes and passes (a rig whose link 1 "
       "answers link 2's swing more moves further at its apexes; kourtikakis2014's overlay "
       "0.4)", range=(0.05, 1.5, 0.0)),
)

# toward mid from hanging at rest the energy law cannot start (q1 = q1d, E = 0 give v = 0):
# the thesis mid trajectory with this energy-regulating term (pfl_energy_ke = 0)
MID_ENERGY_KE = 10.0


class EnergyLaw(Law):
    """Toward top: EnergySwingup to E_sp + margin E_top (+ its learnt offset)."""

    phase = "swing"

    def __init__(self, model, q1: float, p):
        self.sw = EnergySwingup(model, p.energy_kp, p.energy_kd, p.energy_ke, p.energy_pump,
                                p.energy_pump_velocity, brake=p.energy_brake or math.inf,
                                adapt=p.energy_adapt, margin=p.energy_margin,
                                stall_boost=p.energy_stall_boost, whirl=p.energy_whirl,
                                held_angle=p.energy_held_angle)
        self.q1 = q1
        self.margin = p.energy_margin

    def reset(self) -> None:
        self.sw.reset()

    def carry(self, old) -> None:
        # the learnt offset and the averages are in the old model's energy: they start again
        if isinstance(old, EnergyLaw):
            self.sw.braking, self.sw.stall = old.sw.braking, old.sw.stall

    def energy_target(self, ctx) -> float:
        return ctx.E_sp + self.margin * ctx.E_top + self.sw.offset

    def __call__(self, t, x, ctx) -> float:
        self.sw.q1f = self.q1
        return self.sw(t, x, ctx.E, ctx.E_sp + self.margin * ctx.E_top)[0]


def build(ctx):
    sp = ctx.parts["setpoint"]
    if sp.kind != "top":
        return pfl.build(ctx, mid_pump=True)
    law = EnergyLaw(ctx.model, sp.q1, ctx.params)
    old = ctx.old
    # a retune on the same model keeps the learnt offset: it is the rig's
    if isinstance(old, EnergyLaw) and ctx.same_model and old.sw.adapt and law.sw.adapt:
        law.sw.offset = old.sw.offset
    return law


LAW = LawSpec("energy", ("energy", "pfl"), build, needs=("setpoint",), params=PARAMS)
