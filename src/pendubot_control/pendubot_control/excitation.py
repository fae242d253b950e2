"""Open-loop excitation signals for identification (pure: math only, no ROS, no numpy needed).

Block's thesis (seed 000) ch. 4: a step v = 2.5 V "works best" for the energy-equation method
(sec. 4.2) and v = 0.5 sin(7.7 t) for the simulation-error minimisation (sec. 4.3); both on a
rig whose DAC limit is 10 V. A linear chirp is added as a broadband alternative.

Every function returns the input in the plant's NATIVE unit (volts for the thesis rig, N*m
otherwise). Amplitudes:

* ``default_amplitude(kind, u_max)`` - the rule of the controller parameters
  (``excitation_amplitude`` = nan): 0.25 u_max for the step, 0.05 u_max for sine / chirp,
  i.e. the thesis's 2.5 V and 0.5 V of its 10 V.
* ``thesis_amplitude(kind, plant)`` - the thesis values scaled to another plant by its
  gravity torque th4 g0 (Block: 0.42126 V*s^2/m * 9.8044 = 4.130 V): step 0.605 th4 g0,
  sine/chirp 0.121 th4 g0. This keeps the motion similar on a plant whose u_max is far
  from its gravity torque (quanser_mck: u_max 9.5 N*m vs th4 g0 = 0.18 N*m), where the
  u_max rule would spin link 1 over the top.

The controller's ``excitation`` mode should call ``signal(...)`` (or the three functions) so the
graph and the pure-sim identification tests drive the plant with the same signal.
"""
from __future__ import annotations

import functools
import math
from typing import Callable

KINDS = ("step", "sine", "chirp")

THESIS_STEP = 2.5          # V, sec. 4.2
THESIS_SINE = 0.5          # V, sec. 4.3
THESIS_OMEGA = 7.7         # rad/s, sec. 4.3
THESIS_U_MAX = 10.0        # V, DAC limit
# gravity torque th4 g0 of the thesis's energy-method parameters, V (0.42126 V s^2/m * 9.8044)
THESIS_GRAVITY_TORQUE = 0.42126 * 9.8044

CHIRP_F0 = 0.2             # Hz (controller parameter chirp_f0)
CHIRP_F1 = 5.0             # Hz (chirp_f1)
CHIRP_DURATION = 20.0      # s  (chirp_duration)


def step(t: float, amplitude: float, t_on: float = 0.0) -> float:
    """amplitude for t >= t_on, else 0 (thesis 4.2: v = 2.5 V)."""
    return float(amplitude) if t >= t_on else 0.0


def sine(t: float, amplitude: float, omega: float = THESIS_OMEGA) -> float:
    """amplitude sin(omega t), omega in rad/s (thesis 4.3: 0.5 sin(7.7 t) V)."""
    return float(amplitude) * math.sin(omega * t)


def chirp(t: float, amplitude: float, f0: float = CHIRP_F0, f1: float = CHIRP_F1,
          duration: float = CHIRP_DURATION) -> float:
    """Linear chirp amplitude sin(2 pi (f0 tau + (f1 - f0) tau^2 / (2 duration))),
    tau = t mod duration (the sweep repeats). f0, f1 in Hz."""
    if duration <= 0:
        raise ValueError("chirp duration must be positive")
    tau = math.fmod(t, duration) if t >= 0 else 0.0
    phase = 2.0 * math.pi * (f0 * tau + 0.5 * (f1 - f0) * tau * tau / duration)
    return float(amplitude) * math.sin(phase)


def default_amplitude(kind: str, u_max: float) -> float:
    """The controller parameter rule: 0.25 u_max (step), 0.05 u_max (sine, chirp)."""
    _check(kind)
    return (0.25 if kind == "step" else 0.05) * float(u_max)


def thesis_amplitude(kind: str, plant) -> float:
    """The thesis amplitude (2.5 V step, 0.5 V sine/chirp) scaled by gravity torque th4 g0
    to ``plant`` (native unit). For Block's own parameters this returns 2.5 / 0.5 V."""
    _check(kind)
    ref = THESIS_STEP if kind == "step" else THESIS_SINE
    return ref / THESIS_GRAVITY_TORQUE * plant.theta[3] * plant.gravity


def signal(kind: str, amplitude: float = math.nan, *, u_max: float = THESIS_U_MAX,
           frequency: float = THESIS_OMEGA, f0: float = CHIRP_F0, f1: float = CHIRP_F1,
           chirp_duration: float = CHIRP_DURATION, t_on: float = 0.0
           ) -> Callable[[float], float]:
    """u(t) for one excitation ``kind`` (step | sine | chirp), parameters named as the
    controller's (excitation_amplitude, excitation_frequency [rad/s], chirp_f0/f1 [Hz],
    chirp_duration). amplitude nan -> default_amplitude(kind, u_max). t is the time since
    the excitation started."""
    _check(kind)
    a = default_amplitude(kind, u_max) if math.isnan(amplitude) else float(amplitude)
    # partials, not closures: a built controller is handed between processes (pickled)
    if kind == "step":
        return functools.partial(_step_at, a=a, t_on=t_on)
    if kind == "sine":
        return functools.partial(_sine_at, a=a, frequency=frequency)
    return functools.partial(_chirp_at, a=a, f0=f0, f1=f1, duration=chirp_duration)


def _step_at(t, a, t_on):
    return step(t, a, t_on)


def _sine_at(t, a, frequency):
    return sine(t, a, frequency)


def _chirp_at(t, a, f0, f1, duration):
    return chirp(t, a, f0, f1, duration)


def _check(kind: str) -> None:
    if kind not in KINDS:
        raise ValueError(f"excitation kind must be one of {KINDS}, got {kind!r}")
