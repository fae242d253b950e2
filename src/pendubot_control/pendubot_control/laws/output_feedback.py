"""The parameters of balancing by output feedback (seed 002 sec. 3.1.2;
``pendubot_control.output_feedback``): the observers' poles (``estimator: luenberger |
reduced``) and the compensator's (``balance_method: compensator``). Group
``output_feedback``, built with the balance gain (laws.balance ``DESIGN``), so that they
are designed on the gain scheduler's setpoints as the gain is."""
from __future__ import annotations

import math

from pendubot_model.paramspec import ParamSpec

from ..output_feedback import ESTIMATORS, METHOD, ObserverDesign, OutputFeedback
from .base import LawSpec


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="output_feedback", **k)


def _poles_params(prefix: str, n: int, what: str) -> tuple:
    """``<prefix>_real`` and ``<prefix>_imag``: n continuous poles given explicitly."""
    return (_P(f"{prefix}_real", [0.0] * n, "double_array", f"{what}: real parts of the {n} "
               f"continuous poles, 1/s; all zeros = from the pole factor", length=(n,),
               range=(-1e4, 0.0, 0.0)),
            _P(f"{prefix}_imag", [0.0] * n, "double_array", f"imaginary parts of "
               f"{prefix}_real (complex poles in conjugate pairs)", length=(n,),
               range=(-1e4, 1e4, 0.0)))


PARAMS = (
    _P("observer_pole_factor", 3.0, "double",
       "estimator luenberger / reduced (in balance): unless observer_poles_real is given, "
       "the observer's continuous poles are this x the balance loop's closed-loop poles (the "
       "sampled loop's, log z / Ts); the reduced observer takes the fastest conjugate-closed "
       "two of the four", range=(0.1, 100.0, 0.0)),
    *_poles_params("observer_poles", 4, "estimator luenberger / reduced (the reduced one "
                   "takes the fastest conjugate-closed two)"),
    _P("compensator_pole_factor", 2.0, "double",
       "balance_method compensator: unless compensator_poles_real is given, its 7 "
       "closed-loop poles are the balance LQR's 4 (lqrd on balance_Q, balance_R) and this x "
       "the LQR's 3 slowest (conjugate-closed; a faster set raises the compensator's gain on "
       "q1, and with it the encoder's quantisation in the input, docs/controller.md 'Output "
       "feedback')", range=(0.05, 100.0, 0.0)),
    _P("compensator_delay", 0.0035, "double",
       "balance_method compensator: the delay from a sample's time to its input acting, s "
       "(the sample's transport, about 1.5 ms in the graph, and input_delay); the compensator "
       "is designed on the plant with it (m = ceil(delay / Ts) more states: order 3 + m, "
       "the 2 m more poles near deadbeat, z = 0.05, 0.1, ...); 0 = the seed's third order",
       range=(0.0, 0.05, 0.0)),
    *_poles_params("compensator_poles", 7, "balance_method compensator (the 4 slowest, "
                   "conjugate-closed, are the regulator's: the catch test uses the gain the "
                   "compensator applies on their subspace)"),
)


def _poles(re, im):
    """The poles given (complex), or None when all zeros (automatic)."""
    if not any(re) and not any(im):
        return None
    return [complex(a, b) for a, b in zip(re, im)]


def intervals(rate: float, sample_period: float) -> tuple:
    """The intervals between the samples the estimator is updated on: the sample period
    where samples come slower than the rate, else the decimated ones (every k-th sample,
    k = floor and ceil of the ratio: trigger.StepTrigger)."""
    Ts = 1.0 / rate
    if sample_period >= Ts * (1 - 1e-9):
        return (float(sample_period),)
    k = Ts / sample_period
    return tuple(sorted({max(1, math.floor(k + 1e-9)) * sample_period,
                         max(1, math.ceil(k - 1e-9)) * sample_period}))


def spec(p, model) -> OutputFeedback:
    """The output-feedback design of the parameters ``p`` (the design part's) on
    ``model``."""
    return OutputFeedback(p.observer_pole_factor,
                          _poles(p.observer_poles_real, p.observer_poles_imag),
                          p.balance_method == METHOD, p.compensator_pole_factor,
                          _poles(p.compensator_poles_real, p.compensator_poles_imag),
                          p.compensator_delay, max(1.0 / p.rate, model.sample_period))


class Observers:
    """The observers of ``estimator: luenberger | reduced`` at the setpoint, their gains made
    for the estimator's sample intervals with the build (in the worker for a live change;
    each placement of the full-order gain is a few ms, so not in the loop, nor in every
    gain design when the estimator is not an observer). ``at(sched, q1, branch)``: the
    ObserverDesign for the setpoint in use (a slewing setpoint: the scheduler's grid
    design, whose gains ``prime`` makes along the slew), or None when the estimator is not
    an observer."""

    def __init__(self, ctx):
        p, sp = ctx.params, ctx.parts["setpoint"]
        self.q1, self.branch = sp.q1, sp.branch
        self.intervals = intervals(p.rate, ctx.model.sample_period)
        self.design = None
        if p.estimator in ESTIMATORS:
            od = ctx.parts["design"].output.observer
            self.design = ObserverDesign(od.A, od.poles["luenberger"],
                                         od.poles["reduced"]).prepare(self.intervals)

    def at(self, sched, q1: float, branch: str):
        if self.design is None:
            return None
        if q1 == self.q1 and branch == self.branch:
            return self.design
        return sched.output_at(q1, branch).observer

    def prime(self, sched) -> None:
        """Make the gains of the scheduler's grid designs (after ``GainScheduler.prime``)."""
        if self.design is not None:
            for od in sched.outputs():
                od.observer.prepare(self.intervals)


PART = LawSpec("observers", ("estimator", "rate"), Observers, needs=("setpoint", "design"))
