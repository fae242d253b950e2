"""Open-loop identification input (``excitation.signal``: step, sine or chirp, Block ch. 4),
mode ``excitation``; the time is that since the mode was entered."""
from __future__ import annotations

import math

from pendubot_model.paramspec import ParamSpec

from .. import excitation
from .base import Law, LawSpec


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, group="excitation", **k)


PARAMS = (
    _P("excitation_type", "step", "string",
       "step (thesis v = 2.5 V), sine (0.5 sin 7.7t), chirp (f0 -> f1 linear)",
       choices=("step", "sine", "chirp")),
    _P("excitation_amplitude", float("nan"), "double",
       "plant unit; nan = excitation.thesis_amplitude: the thesis's 2.5 V (step) / 0.5 V "
       "(sine, chirp) scaled by the rig's gravity torque theta4 g0", range=(0.0, 1e3, 0.0),
       nan_ok=True),
    _P("excitation_frequency", 7.7, "double", "sine angular frequency, rad/s (thesis 7.7)",
       range=(0.0, 1e4, 0.0)),
    _P("chirp_f0", 0.2, "double", "chirp start frequency, Hz", range=(0.0, 500.0, 0.0)),
    _P("chirp_f1", 5.0, "double", "chirp end frequency, Hz", range=(0.0, 500.0, 0.0)),
    _P("chirp_duration", 20.0, "double", "chirp sweep duration, s (then repeats)",
       range=(0.1, 3600.0, 0.0)),
)


class ExcitationLaw(Law):
    def __init__(self, model, p):
        A = p.excitation_amplitude
        if math.isnan(A):
            A = excitation.thesis_amplitude(p.excitation_type, model)
        self.amplitude = A
        self.signal = excitation.signal(
            p.excitation_type, A, u_max=model.u_max, frequency=p.excitation_frequency,
            f0=p.chirp_f0, f1=p.chirp_f1, chirp_duration=p.chirp_duration)

    def __call__(self, t, x, ctx) -> float:
        return self.signal(t - ctx.t_mode)


LAW = LawSpec("excitation", ("excitation",), lambda ctx: ExcitationLaw(ctx.model, ctx.params),
              params=PARAMS)
