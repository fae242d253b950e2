"""The balance setpoint, its gain design and the balance law (Block 6.2-6.3, ch. 7).

    u = u_eq - K (x - x_sp) + a sin(w t)                       (balance.law, + dither)

Parts: ``setpoint`` (the commanded equilibrium, refused near q2 = +-pi/2), ``design`` (the
gain scheduler of balance_method and the gain at the setpoint) and the law ``balance``,
which uses the setpoint in use (a slewing setpoint moves it) from the step context.
"""
from __future__ import annotations

import math

from pendubot_model.paramspec import ParamSpec

from ..balance import law, thesis_gain_to_project
from ..design import METHODS as DESIGN_METHODS
from ..output_feedback import METHOD as COMPENSATOR, CompensatorState
from ..scheduling import GainScheduler, check_setpoint
from ..switching import dither
from . import output_feedback
from .base import Law, LawSpec

# gravity torque g0 (theta4 + theta5) of Block's energy-method parameters, V: the reference
# that scales the thesis's balance R = 1 to another rig (balance_R = nan)
THESIS_GRAVITY_TORQUE_SUM = (0.0107 + 0.0027) * 386.0


def _dither(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="dither", **k)


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="balance", **k)


def _F(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="balance_friction", **k)


PARAMS = (
    _dither("dither_amplitude", 0.0, "double",
       "dither added in balance, plant unit (thesis 0.25 V; 0 = off)", range=(0.0, 1e3, 0.0)),
    _dither("dither_frequency", 40.0, "double", "dither angular frequency, rad/s (thesis 40)",
       range=(0.0, 1e4, 0.0)),
    _dither("dither_gate", 0.0, "double",
       "the dither starts once the elbow's speed in balance, RMS over 1 s from 2 s after "
       "the catch, exceeds this, rad/s (a limit cycle of the elbow's Coulomb friction; a "
       "balance that settles never has it), and stays on until balance is left; 0 = from "
       "the catch on, as the thesis", range=(0.0, 100.0, 0.0)),
    _F("friction_compensation", 1.0, "double",
       "balance: fraction of the model's shoulder friction added to the input, fv1 dq1 + "
       "fc1 tanh(dq1 / friction_compensation_velocity) on the estimated dq1 (the plant "
       "file's fv, fc; with none there is nothing to add; 0 = off)", range=(0.0, 2.0, 0.0)),
    _F("friction_compensation_velocity", 0.05, "double",
       "balance: rad/s over which the Coulomb compensation goes from -fc1 to +fc1 (wider "
       "than the model's tanh band: the estimate's noise near rest would flip it)",
       range=(1e-4, 10.0, 0.0)),
    _F("disturbance_compensation", 0.0, "double",
       "balance: fraction of the estimated shoulder torque disturbance (kalman_bias_noise > 0) "
       "subtracted from the input, a disturbance observer's integral action; 0 = off",
       range=(0.0, 2.0, 0.0)),
    _F("disturbance_limit", 0.1, "double",
       "balance: bound of the disturbance compensation, fraction of u_max (anti-windup: a "
       "bias the estimate runs up while the arm is held is not followed further)",
       range=(0.0, 1.0, 0.0)),
    _P("balance_method", "lqrd", "string",
       "gain design: lqrd (thesis, continuous cost sampled), dlqr, lqr, place, acker, "
       "butterworth, bessel (seed 002 3.1.1: the 4th-order prototype's poles at "
       "balance_bandwidth, by Ackermann); compensator: the SISO third-order compensator "
       "from q1 alone (seed 002 sec. 3.1.2, compensator_poles; docs/controller.md 'Output "
       "feedback')", choices=DESIGN_METHODS + (COMPENSATOR,)),
    _P("balance_bandwidth", float("nan"), "double",
       "butterworth/bessel: bandwidth of the prototype (-3 dB), rad/s; nan = automatic: the "
       "natural frequency |p1 p2 p3 p4|^(1/4) of the LQR design (balance_Q, balance_R) at "
       "each setpoint (7.4 rad/s on block1996_energy)", range=(1e-3, 1e4, 0.0), nan_ok=True),
    _P("balance_Q", [1.0, 1.0, 0.5, 0.0], "double_array",
       "LQR state weights, project order [q1, q2, dq1, dq2]: the thesis's diag(1,0,1,0) "
       "reordered ([1, 1, 0, 0]) plus 0.5 on dq1, which damps link 1's swing under mid "
       "(docs/controller.md 'Balance weights')",
       length=(4,), range=(0.0, 1e6, 0.0)),
    _P("balance_R", float("nan"), "double",
       "LQR input weight; nan = automatic: the thesis's R = 1 (V^-2, Block's rig) scaled by "
       "(5.1724 V / (g0 (theta4 + theta5)))^2, i.e. the same weight relative to each rig's "
       "gravity torque (1.0 on block1996_*)", range=(1e-9, 1e9, 0.0), nan_ok=True),
    _P("balance_sampling_ratio", 20.0, "double",
       "LQR methods: least ratio of the sampling frequency 2 pi rate to the fastest "
       "closed-loop pole, rad/s over rad/s (Franklin, Powell & Workman: sample at 20 x the "
       "closed-loop bandwidth); where the design puts a pole faster, R is raised until none "
       "is (an inertia matrix near singular makes the input cheap and the LQR fast, and a "
       "fast loop feeds the encoder's quantisation back as torque jitter); 0 = off",
       range=(0.0, 1e3, 0.0)),
    _P("balance_poles_real", [-7.5, -7.5, -8.5, -8.0], "double_array",
       "place/acker: real parts of the 4 continuous poles (seed 001)", length=(4,),
       range=(-1e4, -1e-6, 0.0)),
    _P("balance_poles_imag", [2.0, -2.0, 0.0, 0.0], "double_array",
       "place/acker: imaginary parts (complex poles in conjugate pairs)", length=(4,),
       range=(-1e4, 1e4, 0.0)),
    _P("balance_K", [0.0, 0.0, 0.0, 0.0], "double_array",
       "explicit gain, used as given at every setpoint; all zeros = design it "
       "(balance_method)", length=(4,)),
    _P("balance_K_convention", "project", "string",
       "order of balance_K: project [q1, q2, dq1, dq2] or thesis [q1, dq1, q2, dq2] "
       "(Block; same signs, u = u_eq - K dx)", choices=("project", "thesis")),
)


def auto_balance_R(plant, R: float) -> float:
    """balance_R, with nan = the thesis's R = 1 scaled by (5.1724 / (g0 (th4 + th5)))^2."""
    if not math.isnan(R):
        return R
    th = plant.theta
    return (THESIS_GRAVITY_TORQUE_SUM / (plant.gravity * (th[3] + th[4]))) ** 2


class Setpoint:
    """The commanded equilibrium: shoulder angle ``q1`` on ``branch``, ``kind`` top | mid
    (the nearer of the two), state ``x`` and holding input ``u_eq``."""

    def __init__(self, model, p):
        if math.isnan(p.setpoint_q1):
            self.q1, self.branch = (math.pi if p.target == "top" else 0.0), "up"
        else:
            self.q1, self.branch = p.setpoint_q1, p.setpoint_branch
        # raises ValueError (uncontrollable, beyond u_max) -> the change is refused
        self.x, self.u_eq = check_setpoint(model, self.q1, self.branch, p.setpoint_margin)
        self.kind = "top" if abs(math.remainder(self.q1 - math.pi, 2 * math.pi)) < \
            abs(math.remainder(self.q1, 2 * math.pi)) else "mid"


class Design:
    """The gain scheduler of balance_method and ``K``, the gain at the setpoint (and the
    output feedback designed with each gain: laws.output_feedback)."""

    def __init__(self, ctx):
        p, model, sp = ctx.params, ctx.model, ctx.parts["setpoint"]
        K_exp = None
        if any(p.balance_K):
            K_exp = (thesis_gain_to_project(p.balance_K)
                     if p.balance_K_convention == "thesis" else list(p.balance_K))
        poles = [complex(a, b) for a, b in zip(p.balance_poles_real, p.balance_poles_imag)]
        ratio = p.balance_sampling_ratio
        self.args = dict(method=p.balance_method, Ts=1.0 / p.rate, Q=p.balance_Q,
                         R=auto_balance_R(model, p.balance_R), poles=poles, K_explicit=K_exp,
                         max_pole=2 * math.pi * p.rate / ratio if ratio > 0 else None,
                         bandwidth=None if math.isnan(p.balance_bandwidth) else p.balance_bandwidth,
                         output=output_feedback.spec(p, model))
        if ctx.old is not None and ctx.same_model and ctx.old.args == self.args:
            self.sched = ctx.old.sched  # only the setpoint moved: keep the cached grid gains
        else:
            self.sched = GainScheduler(model, **self.args)
        self.K = self.sched.gain_at(sp.q1, sp.branch)
        self.output = self.sched.output_at(sp.q1, sp.branch)


class Balance(Law):
    """u = u_eq - K e + F1(dq1) (+ dither a sin(w t), thesis ch. 7) about the setpoint in
    use; F1 = c (fv1 dq1 + fc1 tanh(dq1 / v_c)), the model's shoulder friction (Block App. A,
    dynamics.friction) scaled by c = friction_compensation."""

    # dither_gate: s after the catch the elbow's speed is watched from, and the s its mean
    # square is averaged over
    GATE_AFTER, GATE_TAU = 2.0, 1.0

    def __init__(self, model, p):
        self.amplitude, self.frequency = p.dither_amplitude, p.dither_frequency
        self.gate = p.dither_gate
        self.reset()
        c = p.friction_compensation
        self.fv1, self.fc1 = c * model.fv[0], c * model.fc[0]
        self.v_c = p.friction_compensation_velocity
        self.dob = p.disturbance_compensation
        self.dob_limit = p.disturbance_limit * model.u_max

    def reset(self) -> None:
        self._entry = None      # the balance entry the gate watches
        self._ms = 0.0          # elbow speed^2 averaged over GATE_TAU
        self._t = None
        self.dithering = not self.gate
        self.compensator = CompensatorState()

    def carry(self, old) -> None:
        if isinstance(old, Balance):
            self._entry, self._ms, self._t = old._entry, old._ms, old._t
            self.dithering = self.dithering or old.dithering
            self.compensator = old.compensator

    def _gate(self, t: float, dq2: float, ctx) -> bool:
        """Whether the dither acts (dither_gate): open for good within this balance once
        the elbow's mean square speed over GATE_TAU, from GATE_AFTER s after the catch, is
        above gate^2."""
        if not self.gate:
            return True
        if ctx.entry != self._entry:
            self._entry, self._ms, self._t, self.dithering = ctx.entry, 0.0, None, False
        if not self.dithering and t - ctx.t_mode >= self.GATE_AFTER:
            if self._t is not None:
                a = min(1.0, max(0.0, t - self._t) / self.GATE_TAU)
                self._ms += a * (dq2 * dq2 - self._ms)
                # the average starts from 0: it has had GATE_TAU to rise
                if t - ctx.t_mode >= self.GATE_AFTER + self.GATE_TAU \
                        and self._ms > self.gate * self.gate:
                    self.dithering = True
            self._t = t
        return self.dithering

    def disturbance(self, d: float) -> float:
        """The input that cancels the estimated shoulder disturbance d, within the limit."""
        if not self.dob:
            return 0.0
        m = self.dob_limit
        v = -self.dob * d
        return m if v > m else (-m if v < -m else v)

    def friction(self, dq1: float) -> float:
        """The shoulder friction compensated at the estimated velocity dq1."""
        if not (self.fv1 or self.fc1):
            return 0.0
        return self.fv1 * dq1 + self.fc1 * math.tanh(dq1 / self.v_c)

    def __call__(self, t, x_hat, ctx) -> float:
        comp = ctx.output.compensator if ctx.output is not None else None
        if comp is None:
            u = (law(ctx.u_eq, ctx.K, ctx.e) + self.friction(x_hat[2])
                 + self.disturbance(ctx.disturbance))
        else:  # balance_method compensator: from the sampled q1 alone (no estimate)
            u = ctx.u_eq + self.compensator.step(comp, ctx.y[0], math.remainder(
                ctx.y[1] - ctx.x_sp[0], 2 * math.pi), ctx.e, ctx.entry)
        if self.amplitude and self._gate(t, x_hat[3], ctx):
            u += dither(t, self.amplitude, self.frequency)
        return u


SETPOINT = LawSpec("setpoint", ("setpoint",), lambda ctx: Setpoint(ctx.model, ctx.params))
DESIGN = LawSpec("design", ("balance", "rate", "output_feedback"), Design, needs=("setpoint",))
LAW = LawSpec("balance", ("dither", "balance_friction"),
              lambda ctx: Balance(ctx.model, ctx.params), params=PARAMS + output_feedback.PARAMS)
