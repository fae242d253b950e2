"""Swing-up by collocated partial feedback linearisation (Block's thesis 5.3-5.9; pure).

From D q'' + h = [u, 0] with h = C q' + g + F (friction included when the plant has it):
the second row gives q2'' = -(d21 q1'' + h2) / d22, and substituting into the first,

    u = (d11 - d12 d21 / d22) v + h1 - d12 h2 / d22            (thesis 5.6-5.9)

makes q1'' = v exactly (up to saturation and model error). Outer loops v:

* ``PFLSwingup`` (method 'pfl'), PD + feedforward on a trajectory q1d(t):
      v = q1d'' + Kd (q1d' - q1') + Kp (q1d - q1)
  - top: a step q1d = pi (thesis pi/2 in its horizontal convention), Kp = 150, Kd = 21.7,
    optionally preceded by an open-loop negative kick u = -kick_amplitude for kick_duration;
  - mid: q1d = 1.4 sin(5 t) for t < 2 pi / 5, then 0 (thesis -pi/2 + 1.4 sin 5t), Kp = 32,
    Kd = 4.85.
  The law is an open-loop shot (link 1 follows the PD exactly), so its outcome is the energy
  it leaves once link 1 has settled: ``aim_shot`` tunes the kick amplitude (top) or the sine
  amplitude (mid) on the model so that this is the setpoint's energy (``shot_energy``).
  ``ke`` (pfl_energy_ke; 0 = the thesis law) adds the energy term ke (E_sp - E) / E_top q1'
  so that the open-loop shot need not deliver exactly the right energy. The final q1d is
  the setpoint's q1 lifted by 2 pi n to the copy reached counter-clockwise.
  ``pump`` (toward mid, method 'energy'): once the trajectory is over, the driven-pivot
  pump below acts on link 2's own energy E2 = th2 w2^2 / 2 + g th5 (1 - cos(q1 + q2)),
  w2 = q1' + q2', toward E2_sp = 2 g th5 (upright): v -= pump (E2_sp - E2) / E2_sp
  sat(cos q2 w2 / pump_velocity). With link 1 nearly still, dE2/dt = -th3 cos q2 q1'' w2
  (second row of 3.1), so the term moves E2 toward E2_sp; the total energy cannot tell
  link 2 upright from both links swinging in anti-phase. Its target E2_sp adapts as the top's
  (``adapt``, ``PFLSwingup._adapt_mid``: stalled apexes raise it, uncaught passes lower it).

* ``EnergySwingup`` (method 'energy'), Spong-style: same inner loop, outer loop
      v = -Kd q1' - Kp (q1 - q1d) + Ke (E_sp - E) / E_sp * q1'
  (dE/dt = u q1': the last term pumps below E_sp and removes energy above). It stalls once
  the PD holds link 1 still, so ``pump`` adds the driven-pivot pump
      v -= pump (E_sp - E) / E_top sat(cos q2 (q1' + q2') / pump_velocity)
  which moves the elbow against link 2's swing. While link 1 is held at the setpoint the
  pump regulates the energy of the arm with link 1 at rest there, g th4 (1 - cos q1d) +
  ``link2_energy``: the total also counts link 1's wobble, and the same total can put
  link 2 through upright too fast to catch.
  Three guards against a model that is not the plant, each acting on what the true plant
  does:
  - brake (energy_brake): above E_sp + brake E_top, u = -u_max sat(q1' / w), which removes
    energy whatever the parameters (dE/dt = u q1'), until E is under E_sp + brake E_top / 2;
  - adapt (energy_adapt): "E = E_sp" in the model can leave link 2 short of upright or
    passing it too fast. At each apex of link 2 short of upright (d rad) the target rises
    by g th5 (1 - cos d); at each uncaught pass it falls by the link-2 kinetic energy above
    the margin's; only with link 1 held and the pump settled (or, at an apex, when it is
    no higher than the one before: friction the model lacks), in steps of at most
    ADAPT_STEP E_top, the total within +-ADAPT_LIMIT E_top (kept across catches, cleared
    by ``reset()``);
  - stall boost (energy_stall_boost, ``StallBoost``): friction the model lacks can hold
    link 1 against a small pump input; once the energy error has made no progress for a
    second the pump gain grows (at most 10 x) and falls back once within the band.
  And one against a state the total energy cannot tell from the swing it wants:
  - whirl (energy_whirl): with link 2's own energy ``link2_energy`` above ``whirl`` x its
    upright value 2 g th5, link 2 would go over the top even on a still elbow. The total
    can sit at its target then, link 2 whirling round while a saturated link 1 wanders (the
    energy in the wrong link), and the pump would rest. So the pump acts on the energy of
    the arm with link 1 at rest at the setpoint, as while link 1 is held, which is over its
    target by link 2's excess. A model within +-25 % of the plant in one theta reads a
    homoclinic link 2 at most 1/0.75 = 1.33 x upright (th2 over by a third at the bottom),
    so 1.5 is not reached by a model error alone.

Both saturate at the plant limit in the controller (u_max, native unit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Optional, Sequence, Tuple

from pendubot_model import scalar_params

# s: link 2's energy swings with link 1's wobble; a stall boost on it watches its average
# (unaveraged, every swing counted as progress)
LINK2_AVERAGE = 0.5
# rad: an apex of link 2 closer to upright than the one before by more than this is progress
# (the pump is at work: the energy-target adaptations wait for it to settle)
APEX_PROGRESS = 0.01


def link2_energy(k: tuple, x: Sequence[float]) -> float:
    """Link 2's energy as a pendulum on a still elbow, th2 w2^2 / 2 + g th5 (1 - cos(q1 +
    q2)) with w2 = q1' + q2' (zero hanging; 2 g th5 upright); k = scalar_params(plant).
    With link 1 at rest at q1 the total energy is g th4 (1 - cos q1) plus exactly this."""
    w2 = x[2] + x[3]
    return 0.5 * k[1] * w2 * w2 + k[4] * (1.0 - math.cos(x[0] + x[1]))


def pivot_pump(x: Sequence[float], err: float, velocity: float) -> float:
    """The driven-pivot pump's q1'' per unit gain, err sat(cos q2 (q1' + q2') / velocity)
    (subtracted from v: see the module docstring; err > 0 pumps energy in)."""
    s = math.cos(x[1]) * (x[2] + x[3]) / velocity
    return err * (1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))


def _rows(k: tuple, x: Sequence[float]) -> Tuple[float, float, float, float]:
    """(d11, d12, h1, h2) of D q'' + h = [u, 0] (d22 = theta2); k = scalar_params(plant)."""
    th1, th2, th3, a, b, fv1, fv2, fc1, fc2, ieps = k
    q1, q2, dq1, dq2 = x
    c2 = math.cos(q2)
    hs = th3 * math.sin(q2)
    s12 = b * math.sin(q1 + q2)
    h1 = -hs * dq2 * (2.0 * dq1 + dq2) + a * math.sin(q1) + s12 + fv1 * dq1
    h2 = hs * dq1 * dq1 + s12 + fv2 * dq2
    if fc1:
        h1 += fc1 * math.tanh(dq1 * ieps)
    if fc2:
        h2 += fc2 * math.tanh(dq2 * ieps)
    return th1 + th2 + 2.0 * th3 * c2, th2 + th3 * c2, h1, h2


def _collocated(k: tuple, x: Sequence[float]) -> Tuple[float, float, float]:
    """(d_bar, h1, d12 h2 / d22) of the collocated reduction (thesis 5.6-5.9), so that
    u = d_bar q1'' + h1 - d12 h2 / d22; k = pendubot_model.scalar_params(plant)."""
    d11, d12, h1, h2 = _rows(k, x)
    th2 = k[1]
    return d11 - d12 * d12 / th2, h1, d12 * h2 / th2


def noncollocated_input(k: tuple, x: Sequence[float], a2: float) -> float:
    """Input giving q2'' = a2, the non-collocated partial feedback linearisation of seed 002
    (eq. 6, its M = D, c + e = h): u = (d12 - d11 d22 / d12) a2 + h1 - d11 h2 / d12, and then
    q1'' = -(h2 + d22 a2) / d12. Defined while d12 = theta2 + theta3 cos q2 != 0, for every
    q2 iff theta2 > theta3 (strong inertial coupling, seed 002's a3 > a2);
    k = pendubot_model.scalar_params(plant)."""
    d11, d12, h1, h2 = _rows(k, x)
    th2 = k[1]
    return (d12 - d11 * th2 / d12) * a2 + h1 - d11 * h2 / d12


def pfl_input(k: tuple, x: Sequence[float], v: float) -> float:
    """Input giving q1'' = v; k = pendubot_model.scalar_params(plant)."""
    d_bar, h1, r = _collocated(k, x)
    return d_bar * v + h1 - r


def lift_ccw(q1_final: float, q1_now: float) -> float:
    """The copy q1_final + 2 pi n that is the first at or above q1_now (counter-clockwise)."""
    n = math.ceil((q1_now - q1_final) / (2 * math.pi) - 1e-9)
    return q1_final + 2 * math.pi * n


def lift_nearest(q1_final: float, q1_now: float) -> float:
    return q1_final + 2 * math.pi * round((q1_now - q1_final) / (2 * math.pi))


class StallBoost:
    """The stall boost's pump gain factor (module docstring, energy_stall_boost): once the
    energy error, more than BAND below its target or EXCESS_BAND above it (fractions of
    the pump's energy scale), has come no PROGRESS closer for AFTER s, the factor grows by
    ``rate`` per second up to MAX; it falls back at twice that rate once within CLEAR below
    (EXCESS_CLEAR above): with link 1 held the pump has little authority at a few per
    cent of error.

    One factor, several energies it may watch (``taus``: name -> s the energy is averaged
    over, 0: as given): each step passes the one that is pumped now, and each keeps its own
    average and progress (its energies are on different scales)."""

    BAND, CLEAR, AFTER, MAX = 0.03, 0.015, 1.0, 10.0
    EXCESS_BAND, EXCESS_CLEAR = 0.02, 0.01
    PROGRESS = 0.01

    @dataclass
    class _Watched:
        tau: float
        t: Optional[float] = None          # time of the last update
        level: Optional[float] = None      # the (averaged) energy, / scale
        t_deficit: Optional[float] = None  # since when it has made no progress to its target
        best: float = 0.0                  # ... from this energy (/ scale)
        sign: int = 0                      # +1 short of the target, -1 over it

    def __init__(self, rate: float, taus: Mapping[str, float]):
        self.rate = rate
        self.taus = dict(taus)
        self.reset()

    def reset(self) -> None:
        self.value = 1.0
        self._watched = {name: self._Watched(tau) for name, tau in self.taus.items()}

    def update(self, t: float, level: float, target: float, watch: str) -> float:
        """The factor after one step; level = E / scale, target = E's target / scale, for the
        energy named `watch`."""
        w = self._watched[watch]
        dt = 0.0 if w.t is None else max(0.0, min(t - w.t, 0.1))
        w.t = t
        if w.level is None or not w.tau:
            w.level = level
        else:
            w.level += min(1.0, dt / w.tau) * (level - w.level)
        level = w.level
        deficit = target - level
        if deficit > self.BAND or deficit < -self.EXCESS_BAND:
            sign = 1 if deficit > 0 else -1
            if w.t_deficit is None or sign != w.sign or sign * (level - w.best) > self.PROGRESS:
                w.t_deficit, w.best, w.sign = t, level, sign
            elif t - w.t_deficit > self.AFTER:
                self.value = min(self.MAX, self.value + self.rate * dt)
        else:
            w.t_deficit = None
            if -self.EXCESS_CLEAR < deficit < self.CLEAR:
                self.value = max(1.0, self.value - 2.0 * self.rate * dt)
        return self.value


class PFLSwingup:
    """Collocated PFL with the thesis trajectories (see module docstring)."""

    # the mid pump starts this long after the trajectory: a shot that works catches within
    # it, and pumping earlier only moves that catch later
    PUMP_AFTER = 0.75

    def __init__(self, plant, kind: str, kp: float, kd: float, mid_amplitude: float = 1.4,
                 mid_frequency: float = 5.0, kick_duration: float = 0.0,
                 kick_amplitude: float = 0.0, ke: float = 0.0, pump: float = 0.0,
                 pump_velocity: float = 1.0, stall_boost: float = 0.0, adapt: float = 0.0):
        from pendubot_model import energy_top

        self.ke = ke
        self.pump, self.pump_velocity = pump, pump_velocity
        self.stall_boost = stall_boost
        self.stall = StallBoost(stall_boost, {'link2': LINK2_AVERAGE})
        self.adapt = adapt
        self.reset()
        self.E_scale = energy_top(plant)
        if kind not in ("top", "mid"):
            raise ValueError(f"kind: top or mid, got {kind!r}")
        self.k = scalar_params(plant)
        self.kind, self.kp, self.kd = kind, kp, kd
        self.A, self.w = mid_amplitude, mid_frequency
        self.kick_duration, self.kick_amplitude = kick_duration, kick_amplitude
        self.t0 = None
        self.q1f = 0.0

    def reset(self) -> None:
        """Forget the mid pump's learnt target offset."""
        self.offset = 0.0      # added to the mid pump's target, / (2 g theta5)
        self._prev = None      # (link-2 absolute velocity, wrapped error to upright)
        self._apex = None      # |error to upright| at the last apex short of it
        self.adaptations = 0

    def _adapt_mid(self, x: Sequence[float]) -> None:
        """The mid pump's target adaptation (module docstring, energy_adapt): at an apex of
        link 2 short of upright by d that is no higher than the apex before it, the target
        rises by the missing potential g th5 (1 - cos d); at a pass through upright (uncaught:
        a catch ends the swing-up) it falls by link 2's kinetic energy th2 w2^2 / 2; in steps
        of at most ADAPT_STEP and within +-ADAPT_LIMIT (of 2 g th5)."""
        w = x[2] + x[3]
        d = math.remainder(x[0] + x[1] - math.pi, 2 * math.pi)
        prev, self._prev = self._prev, (w, d)
        if prev is None or abs(math.remainder(x[0] - self.q1f, 2 * math.pi)) > EnergySwingup.ADAPT_Q1 \
                or abs(x[2]) > EnergySwingup.ADAPT_DQ1:
            return
        E2_sp = 2.0 * self.k[4]
        step = 0.0
        if (prev[0] > 0.0) != (w > 0.0) and abs(d) > 0.02:  # apex short of upright
            if self._apex is not None and abs(d) >= self._apex - APEX_PROGRESS:
                step = self.k[4] * (1.0 - math.cos(d)) / E2_sp
            self._apex = abs(d)
        elif (prev[1] > 0.0) != (d > 0.0) and abs(d) < 0.5:  # through upright
            step = -0.5 * self.k[1] * w * w / E2_sp
            self._apex = None
        if step:
            cap = EnergySwingup.ADAPT_STEP
            step = max(-cap, min(cap, self.adapt * step))
            lim = EnergySwingup.ADAPT_LIMIT
            self.offset = max(-lim, min(lim, self.offset + step))
            self.adaptations += 1

    @property
    def pumps_mid(self) -> bool:
        """Toward mid with the link-2 pump (the energy method's mid swing-up)."""
        return self.kind == "mid" and bool(self.pump)

    @property
    def pump_from(self) -> float:
        """s after ``start`` at which the mid pump takes over (the trajectory's period +
        PUMP_AFTER)."""
        return 2 * math.pi / self.w + self.PUMP_AFTER

    def pumping(self, t: float) -> bool:
        """Whether the mid pump acts at t (``pumps_mid``, from ``pump_from`` after start)."""
        return self.pumps_mid and t - self.t0 >= self.pump_from

    def start(self, t: float, x: Sequence[float], q1_final: float) -> None:
        self.t0 = t
        self.stall.reset()
        self.q1f = (lift_ccw(q1_final, x[0]) if self.kind == "top"
                    else lift_nearest(q1_final, x[0]))

    def trajectory(self, t: float) -> Tuple[float, float, float]:
        """(q1d, dq1d, ddq1d) at time t."""
        tau = t - self.t0
        if self.kind == "mid" and 0.0 <= tau < 2 * math.pi / self.w:
            s, c = math.sin(self.w * tau), math.cos(self.w * tau)
            return (self.q1f + self.A * s, self.A * self.w * c, -self.A * self.w * self.w * s)
        return self.q1f, 0.0, 0.0

    def __call__(self, t: float, x: Sequence[float], E: float = 0.0,
                 E_sp: float = 0.0) -> Tuple[float, float]:
        """(u, q1d)."""
        if self.t0 is None:
            self.start(t, x, self.q1f)
        tau = t - self.t0
        if self.kind == "top" and tau < self.kick_duration:
            return -self.kick_amplitude, x[0]
        qd, dqd, ddqd = self.trajectory(t - (self.kick_duration if self.kind == "top" else 0.0))
        v = ddqd + self.kd * (dqd - x[2]) + self.kp * (qd - x[0])
        if self.ke:
            v += self.ke * (E_sp - E) / self.E_scale * x[2]
        if self.pumping(t):
            E2_sp = 2.0 * self.k[4]
            E2 = link2_energy(self.k, x) / E2_sp
            if self.adapt:
                self._adapt_mid(x)
            target = 1.0 + self.offset
            gain = self.stall.update(t, E2, target, 'link2') if self.stall_boost else 1.0
            v -= gain * self.pump * pivot_pump(x, target - E2, self.pump_velocity)
        return pfl_input(self.k, x, v), qd


def shot_energy(plant, pfl: "PFLSwingup", q1_final: float, rate: float, settle: float,
                h_max: float = 1e-3) -> float:
    """The total energy ``settle`` s after the open-loop part of ``pfl``'s shot (the kick and
    the step toward top, the sine toward mid), flown from hanging at rest on ``plant`` at the
    controller's ``rate`` (input held over each period, saturated at u_max; RK4 at <= h_max).
    With link 1 settled at the setpoint and a frictionless elbow this is the energy link 2
    keeps: the setpoint's energy puts it on its homoclinic orbit through upright."""
    from pendubot_model import Integrator, total_scalar

    Ts = 1.0 / rate
    n = max(1, math.ceil(Ts / h_max - 1e-9))
    step, h = Integrator(plant).step, Ts / n
    x = (0.0, 0.0, 0.0, 0.0)
    pfl.start(0.0, x, q1_final)
    T = (pfl.kick_duration if pfl.kind == "top" else 2 * math.pi / pfl.w) + settle
    for k in range(int(round(T * rate))):
        u = pfl(k * Ts, x)[0]
        for _ in range(n):
            x = step(x, u, h)
    return total_scalar(plant, x)


def aim_shot(plant, pfl: "PFLSwingup", q1_final: float, E_sp: float, rate: float,
             grid: int = 20, iterations: int = 24) -> Optional[float]:
    """Aim the thesis shot (5.9 with its trajectories) so that it leaves the arm with the
    setpoint's energy E_sp (``shot_energy``): toward top the kick's amplitude (its first
    upward crossing of E_sp between 0 and u_max, for the configured kick_duration), toward
    mid the sine's amplitude (the crossing nearest the configured one, within +-50 %). Block
    tuned his shot on his rig by hand ("correct gains were found that swing the second link
    slowly into its equilibrium position", ch. 5); this is the same tuning on the model.
    Sets the amplitude on ``pfl`` and returns it, or None (``pfl`` unchanged) without a
    crossing."""
    top = pfl.kind == "top"
    if top and pfl.kick_duration <= 0.0:
        return None
    attr = "kick_amplitude" if top else "A"
    a0 = getattr(pfl, attr)
    settle = 1.0 if top else 1.5

    def miss(a: float) -> float:
        setattr(pfl, attr, a)
        return shot_energy(plant, pfl, q1_final, rate, settle) - E_sp

    lo_a, hi_a = (0.0, plant.u_max) if top else (0.5 * a0, min(3.0, 1.5 * a0))
    pts = [lo_a + (hi_a - lo_a) * i / grid for i in range(grid + 1)]
    vals = [miss(a) for a in pts]
    brackets = [(pts[i], pts[i + 1], vals[i]) for i in range(grid)
                if (vals[i] < 0.0) != (vals[i + 1] < 0.0) and (not top or vals[i] < 0.0)]
    if not brackets:
        setattr(pfl, attr, a0)
        return None
    lo, hi, v_lo = (brackets[0] if top else
                    min(brackets, key=lambda b: abs(0.5 * (b[0] + b[1]) - a0)))
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if (miss(mid) < 0.0) == (v_lo < 0.0):
            lo = mid
        else:
            hi = mid
    setattr(pfl, attr, 0.5 * (lo + hi))
    pfl.t0 = None
    return 0.5 * (lo + hi)


class EnergySwingup:
    """PFL inner loop + energy-pumping outer loop (see module docstring)."""

    # adapt: E within this fraction of E_top of its target counts as "at the target"; link 1
    # within ADAPT_Q1 of the setpoint (rad; ``held_angle``, energy_held_angle), moving slower
    # than ADAPT_DQ1 (rad/s), counts as "at the setpoint" (link 2 alone then carries the
    # energy the apex / pass measures, and the pump regulates it); the offset's bound
    ADAPT_BAND, ADAPT_Q1, ADAPT_DQ1, ADAPT_LIMIT = 0.05, 0.3, 1.0, 0.3
    # ... and only once the pump has settled: E averaged over ADAPT_TAU s within
    # ADAPT_SETTLED of the target (while E still climbs, a short apex is the pump's business)
    ADAPT_TAU, ADAPT_SETTLED = 0.3, 0.02
    # a pass lowers the target only with E this close to it (else the pump is still at work);
    # one apex or pass moves the target by at most ADAPT_STEP E_top
    PASS_BAND, ADAPT_STEP = 0.02, 0.03
    # each uncaught pass halves the pass speed the next one is aimed at: the margin's pass
    # is not catchable on every rig and model
    PASS_DECAY = 0.5
    BRAKE_VELOCITY = 2.0  # rad/s of q1' at which the brake reaches u_max

    def __init__(self, plant, kp: float, kd: float, ke: float, pump: float = 0.0,
                 pump_velocity: float = 1.0, brake: float = math.inf, adapt: float = 0.0,
                 margin: float = 0.0, stall_boost: float = 0.0, whirl: float = 0.0,
                 held_angle: float = ADAPT_Q1):
        from pendubot_model import energy_top

        self.plant = plant
        self.k = scalar_params(plant)
        self.kp, self.kd, self.ke = kp, kd, ke
        self.pump, self.pump_velocity = pump, pump_velocity
        self.brake, self.adapt, self.margin = brake, adapt, margin
        self.stall_boost = stall_boost
        self.whirl = whirl
        self.held_angle = held_angle
        self.E_scale = energy_top(plant)
        self.q1f = 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the learnt energy offset (and the braking state)."""
        self.offset = 0.0        # model energy units, added to the energy target
        self.braking = False
        self._prev = None        # (link-2 absolute velocity, wrapped error to upright)
        self._E_avg = None       # E averaged over ~ADAPT_TAU s
        self._t_avg = None
        self._apex = None        # |error to upright| at link 2's last apex, link 1 held
        self.adaptations = 0
        self.pass_margin = self.margin  # pass kinetic energy aimed at, / E_top
        # on E / E_top; with link 1 held, on link 2's energy / 2 theta5 g
        self.stall = StallBoost(self.stall_boost, {'total': 0.0, 'held': LINK2_AVERAGE})

    def start(self, t: float, x: Sequence[float], q1_final: float) -> None:
        self.q1f = lift_nearest(q1_final, x[0])

    def _adapt(self, t: float, x: Sequence[float], q1f: float, E: float, E_sp: float) -> None:
        """One step of the energy-target adaptation (see the module docstring)."""
        if self._E_avg is None:
            self._E_avg, self._t_avg = E, t
        else:
            a = min(1.0, max(0.0, t - self._t_avg) / self.ADAPT_TAU)
            self._E_avg += a * (E - self._E_avg)
            self._t_avg = t
        th2, th5 = self.plant.theta[1], self.plant.theta[4]
        w = x[2] + x[3]
        d = math.remainder(x[0] + x[1] - math.pi, 2 * math.pi)  # link 2 vs upright
        prev, self._prev = self._prev, (w, d)
        if prev is None or abs(x[0] - q1f) > self.held_angle or abs(x[2]) > self.ADAPT_DQ1:
            return
        apex = (prev[0] > 0.0) != (w > 0.0) and abs(d) > 0.02
        stalled = False
        if apex:
            # an apex no higher than the one before: the pump alone no longer gets there
            # (friction the model lacks); adapt without waiting for the target
            stalled = self._apex is not None and abs(d) >= self._apex - APEX_PROGRESS
            self._apex = abs(d)
        elif (prev[1] > 0.0) != (d > 0.0) and abs(d) < 0.5:  # through upright
            self._apex = None
        if not stalled and (abs(E - E_sp) > self.ADAPT_BAND * self.E_scale
                            or abs(self._E_avg - E_sp) > self.ADAPT_SETTLED * self.E_scale):
            return
        step = 0.0
        if apex:                                                   # apex short of upright
            step = self.plant.gravity * th5 * (1.0 - math.cos(d))
        elif ((prev[1] > 0.0) != (d > 0.0) and abs(d) < 0.5
              and abs(E - E_sp) < self.PASS_BAND * self.E_scale):  # through upright
            step = min(0.0, self.pass_margin * self.E_scale - 0.5 * th2 * w * w)
            self.pass_margin *= self.PASS_DECAY
        if step:
            lim = self.ADAPT_LIMIT * self.E_scale
            cap = self.ADAPT_STEP * self.E_scale
            step = max(-cap, min(cap, self.adapt * step))
            self.offset = max(-lim, min(lim, self.offset + step))
            self.adaptations += 1

    @property
    def boost(self) -> float:
        """The pump gain factor of the stall boost (1: none)."""
        return self.stall.value

    def __call__(self, t: float, x: Sequence[float], E: float, E_sp: float) -> Tuple[float, float]:
        q1f = lift_nearest(self.q1f, x[0])
        if self.adapt:
            self._adapt(t, x, q1f, E, E_sp + self.offset)
            E_sp = E_sp + self.offset
        if math.isfinite(self.brake):
            over = (E - E_sp) / self.E_scale
            if over > self.brake or (self.braking and over > 0.5 * self.brake):
                self.braking = True
                s = x[2] / self.BRAKE_VELOCITY
                um = self.plant.u_max
                return -um * (1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)), q1f
            self.braking = False
        v = -self.kd * x[2] - self.kp * (x[0] - q1f) + self.ke * (E_sp - E) / self.E_scale * x[2]
        if self.pump:
            held = abs(x[0] - q1f) < self.held_angle and abs(x[2]) < self.ADAPT_DQ1
            E2 = link2_energy(self.k, x) if held or self.whirl else 0.0
            if held or (self.whirl and E2 > self.whirl * 2.0 * self.k[4]):
                # link 1 held at the setpoint, or link 2 whirling: pump what decides the
                # catch, the energy with link 1 at rest there
                E = self.k[3] * (1.0 - math.cos(q1f)) + E2
            Et = (E_sp - E) / self.E_scale
            gain = 1.0
            if self.stall_boost:
                # the boost of what is pumped: held, link 2's shortfall on ITS scale (a few
                # per cent of E_top would be inside the total's band)
                watch, sc = ('held', 2.0 * self.k[4]) if held else ('total', self.E_scale)
                gain = self.stall.update(t, E / sc, E_sp / sc, watch)
            v -= gain * self.pump * pivot_pump(x, Et, self.pump_velocity)
        return pfl_input(self.k, x, v), q1f


def pfl_terms(k: tuple, x: Sequence[float]) -> Tuple[float, float]:
    """(d_bar, h_bar) with u = d_bar q1'' + h_bar (collocated reduction; pfl_input)."""
    d_bar, h1, r = _collocated(k, x)
    return d_bar, h1 - r


class LyapunovEnergySwingup:
    """Fantoni, Lozano & Spong (2000) energy-based Pendubot swing-up, PFL form.

    V = kE/2 (E - E_sp)^2 + kD/2 q1'^2 + kP/2 (q1 - q1d)^2. With u = d_bar v + h_bar (the
    collocated reduction), dV/dt = q1' [kE E~ u + kD v + kP q1~]; choosing
        v = (-kV q1' - kP q1~ - kE E~ h_bar) / (kD + kE E~ d_bar)
    gives dV/dt = -kV q1'^2 <= 0: the closed loop converges to q1 = q1d, q1' = 0, E = E_sp,
    i.e. link 2 on its homoclinic orbit through upright (catch it there). Normalised here:
    kE = c_e kD / (E_top * d_bar_max) with d_bar_max = theta1 so the denominator stays
    >= kD (1 - c_e) > 0 for E >= 0; kP = wp^2 kD, kV = 2 zeta wp kD.
    """

    def __init__(self, plant, wp: float, zeta: float, c_e: float):
        from pendubot_model import energy_top

        self.k = scalar_params(plant)
        self.th1 = plant.theta[0]
        self.E_scale = energy_top(plant)
        self.wp, self.zeta, self.c_e = wp, zeta, c_e
        self.q1f = 0.0

    def __call__(self, t: float, x: Sequence[float], E: float, E_sp: float) -> Tuple[float, float]:
        q1f = lift_nearest(self.q1f, x[0])
        db, hb = pfl_terms(self.k, x)
        en = self.c_e * (E - E_sp) / self.E_scale / self.th1
        num = -2.0 * self.zeta * self.wp * x[2] - self.wp ** 2 * (x[0] - q1f) - en * hb
        den = 1.0 + en * db
        if den < 0.05:
            den = 0.05
        v = num / den
        return db * v + hb, q1f
