"""Swing-up by non-collocated partial feedback linearisation (seed 002, 2.3.2, eq. 6),
swing-up method ``noncollocated``, toward the top.

The inner loop linearises the ELBOW: u of eq. (6) (``swingup.noncollocated_input``) gives
q2'' = a2 exactly, and link 1 follows the residual dynamics

    q1'' = -(h2 + theta2 a2) / d12,    d12 = theta2 + theta3 cos q2.

It needs d12 != 0 wherever q2 goes, for every q2 iff theta2 > theta3: seed 002's "strong
inertial coupling" a3 > a2, its M(q) being the project's D(q) with a2 = theta3,
a3 = theta2 (docs/conventions.md). block1996_* and quanser_mck have it; kourtikakis2014
(theta2 0.0019 < theta3 0.0024, d12 = 0 at q2 = +-2.48 rad) has not, and the method is
refused there with that reason (``check``: at start-up and as a live change).

The outer loop pumps link 1's ZERO dynamics. With q2 held at the setpoint's q2c (0 at the
top), link 1 moves as the pendulum a q1'' + G sin(q1 + q2c) = 0, a = d12(q2c),
G = g theta5, whose energy

    Ez = a q1'^2 / 2 + G (1 - cos(q1 + q2c))

is 2 G on its homoclinic orbit, the one that ends at the setpoint (link 2 upright). So
the elbow's reference is q2c offset against that pendulum's swing,

    a2 = -kp (e2 + A sat(ke Ez~ q1' (theta3 q1'^2 + G cos(q1 + q2c)) / G)) - kd q2',
    Ez~ = (2 G - Ez) / (2 G),

which moves Ez toward 2 G: with the offset d = q2 - q2c small,
dEz/dt = -q1' (theta3 q1'^2 + G cos(q1 + q2c)) d - theta2 q1' q2'' to first order in d (the
sign of link 1's gravity lever changes over the top, hence the factor). Once Ez is at 2 G
the offset is gone, the elbow is held at q2c and link 1 swings up its homoclinic orbit;
within RISE_ANGLE of the setpoint the catch test hands over to balance like every method
(farther off, phase ``rise``: no catch test). From hanging at
rest (Ez < REST of 2 G, q1' = 0, where the pump is zero) a kick of the elbow reference by A
for a quarter period of the zero dynamics starts the swing (phase ``kick``).

Toward mid it is refused: the elbow would have to fold over from hanging (q2 0 -> pi), and
where d12 is small on the way (theta2 - theta3 at q2 = pi: 0.0039 of 0.045 V s^2 on Block's
rig, 0.00021 of 0.0018 on quanser_mck) the zero dynamics' centrifugal term
-theta3 sin q2 q1'^2 / d12 runs link 1 away (tried: 0-5 of 6 starts caught, link 1 whirling
at hundreds of rad/s in the others); and with the elbow held at pi, link 1's swing needs
g theta4 + G (theta1 - theta3) / (theta2 - theta3) of torque, 20 V of the 10 V on
block1996_energy.
"""
from __future__ import annotations

import math

from pendubot_model import scalar_params
from pendubot_model.paramspec import ParamSpec

from ..swingup import noncollocated_input
from .base import Law, LawSpec


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="noncollocated", **k)


PARAMS = (
    _P("noncollocated_kp", 100.0, "double",
       "non-collocated PFL swing-up: PD Kp on the elbow's error to its reference, 1/s^2",
       range=(0.0, 1e5, 0.0)),
    _P("noncollocated_kd", 16.0, "double",
       "non-collocated PFL swing-up: PD Kd on the elbow's velocity, 1/s",
       range=(0.0, 1e4, 0.0)),
    _P("noncollocated_amplitude", 0.4, "double",
       "non-collocated PFL swing-up: largest offset A of the elbow's reference from the "
       "setpoint's q2 while pumping link 1's zero dynamics, rad (also the start's kick)",
       range=(0.0, 1.5, 0.0)),
    _P("noncollocated_margin", 0.0, "double",
       "non-collocated PFL swing-up: the zero dynamics' energy is pumped to (1 + this) x its "
       "homoclinic value 2 g theta5", range=(-0.5, 0.5, 0.0)),
    _P("noncollocated_ke", 2.0, "double",
       "non-collocated PFL swing-up: pump gain ke of the offset A sat(ke Ez~ q1' (theta3 "
       "q1'^2 + g theta5 cos(q1 + q2c)) / (g theta5)), Ez~ the zero dynamics' relative "
       "energy error to its homoclinic orbit (laws/noncollocated.py)", range=(0.0, 1e4, 0.0)),
)

REST = 0.01  # Ez below this fraction of 2 G with link 1 still (< REST_VELOCITY): kick first
REST_VELOCITY = 0.05  # rad/s
# rad: link 1 farther than this from the setpoint is rising (phase ``rise``, no catch test:
# controller.NO_CATCH_PHASES); on its orbit it comes fast, and the lqr catch region admits it
# up to the fall-back bound of 1 rad off
RISE_ANGLE = 0.5


def check(model, cfg) -> None:
    """``LawSpec.check``: ValueError(reason) unless the rig has strong inertial coupling,
    theta2 > theta3 (seed 002's a3 > a2), and the setpoint is on the top's side."""
    from .balance import Setpoint

    refuse(model, Setpoint(model, cfg).kind)


def refuse(model, kind: str) -> None:
    """ValueError(reason) where the method cannot work (``check``): on a rig without strong
    inertial coupling, and toward mid (module docstring)."""
    th2, th3 = model.theta[1], model.theta[2]
    if not th2 > th3:
        q2 = math.acos(-th2 / th3)
        raise ValueError(
            f"swingup_method noncollocated: needs strong inertial coupling theta2 > theta3 "
            f"(seed 002's a3 > a2), and {model.name} has theta2 = {th2:g} <= theta3 = "
            f"{th3:g}: d12 = theta2 + theta3 cos q2 vanishes at q2 = +-{q2:.2f} rad, where "
            f"the linearising input (seed 002 eq. 6) is undefined")
    if kind != "top":
        raise ValueError(
            "swingup_method noncollocated: swings up toward the top only: toward mid the "
            "elbow must fold over from hanging (q2 0 -> pi) through where d12 = theta2 + "
            "theta3 cos q2 is small, and there link 1's zero dynamics q1'' = -(theta3 sin q2 "
            "q1'^2 + ...) / d12 run away (docs/controller.md)")


class NoncollocatedLaw(Law):
    """Kick from rest, then the zero-dynamics energy pump (module docstring). ``k`` None:
    the method is not selected (nothing was built)."""

    def __init__(self, model, q2c: float, p):
        self.k = scalar_params(model) if model is not None else None
        self.q2c = q2c
        self.kp, self.kd = p.noncollocated_kp, p.noncollocated_kd
        self.A, self.ke = p.noncollocated_amplitude, p.noncollocated_ke
        self.margin = p.noncollocated_margin
        if self.k is not None:
            self.G = self.k[4]
            self.kick_for = 0.5 * math.pi * math.sqrt(self._a(q2c) / self.G)
        self.reset()

    def reset(self) -> None:
        self.entry = None
        self.t_kick = None
        self.phase = ""

    def carry(self, old) -> None:
        if isinstance(old, NoncollocatedLaw):
            self.entry, self.t_kick = old.entry, old.t_kick

    def _a(self, q2: float) -> float:
        return self.k[1] + self.k[2] * math.cos(q2)

    def zero_dynamics_energy(self, x) -> float:
        """Ez of link 1's zero dynamics with the elbow held at q2c (module docstring); 2 G
        on the homoclinic orbit through link 2 upright."""
        return (0.5 * self._a(self.q2c) * x[2] * x[2]
                + self.G * (1.0 - math.cos(x[0] + self.q2c)))

    def elbow_reference(self, t: float, x) -> float:
        """The elbow's reference, rad: q2c offset by the kick, then by the pump."""
        if self.t_kick is not None and t - self.t_kick < self.kick_for:
            self.phase = "kick"
            return self.q2c + self.A
        near = abs(math.remainder(x[0] + self.q2c - math.pi, 2.0 * math.pi)) < RISE_ANGLE
        self.phase = "swing" if near else "rise"
        G = self.G
        err = 1.0 + self.margin - self.zero_dynamics_energy(x) / (2.0 * G)
        dq1 = x[2]
        s = self.ke * err * dq1 * (self.k[2] * dq1 * dq1 + G * math.cos(x[0] + self.q2c)) / G
        return self.q2c - self.A * (1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))

    def __call__(self, t, x, ctx) -> float:
        if ctx.entry != self.entry:  # a new swing-up: from rest it starts with the kick
            self.entry = ctx.entry
            rest = (abs(x[2]) < REST_VELOCITY
                    and self.zero_dynamics_energy(x) < REST * 2.0 * self.G)
            self.t_kick = t if rest else None
        e2 = math.remainder(x[1] - self.elbow_reference(t, x), 2.0 * math.pi)
        a2 = -self.kp * e2 - self.kd * x[3]
        return noncollocated_input(self.k, x, a2)


def build(ctx) -> NoncollocatedLaw:
    p, sp = ctx.params, ctx.parts["setpoint"]
    if p.swingup_method != "noncollocated":
        return NoncollocatedLaw(None, sp.x[1], p)
    refuse(ctx.model, sp.kind)  # ValueError(reason): the start-up is refused
    return NoncollocatedLaw(ctx.model, sp.x[1], p)


LAW = LawSpec("noncollocated", ("noncollocated", "swingup"), build, needs=("setpoint",),
              params=PARAMS, check=check)
