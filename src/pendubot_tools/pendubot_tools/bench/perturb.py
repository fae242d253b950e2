"""Perturbations for the robustness benchmark, as pure functions, and the closed loop that
applies them (no ROS).

The CONTROLLER always keeps the nominal model (it is built on the nominal Plant); only the
simulated plant, the measurement path and the input path are perturbed:

* ``perturb_lumped(plant, i, frac)``      theta_{i+1} * (1 + frac)
* ``perturb_physical(phys, name, frac)``  one of m1 l1 lc1 I1 m2 lc2 I2 * (1 + frac) -> Plant
* ``add_friction(plant, level)``          viscous + Coulomb at both joints, ``level`` times a
                                          reference (Block's assumed friction scaled to the rig)
* actuator gain ``gain``                  applied input = gain * commanded (gain 0 = dead motor)
* velocity-measurement noise              the controller gets measured velocity + N(0, sigma)
                                          (estimator 'measured')
* input noise                             N(0, sigma) added to the applied input
* first-order input lag                   ``lag_step``: tau du/dt = u_cmd - u
* measurement delay                       samples reach the controller d s later than their
                                          stamps say (``sim.run``'s ``extra_delay``)
* random input pulses                     ``pulse_train`` / ``pulse_value``: Gaussian-shaped
                                          torque disturbances at the shoulder (not saturated)

``run(...)`` is ``pendubot_control.sim.run``, the closed loop with the ROS graph's timing (the
rig's sample rate, transport delays, the controller's trigger, encoder quantisation), with
the input path of the perturbation as its ``actuator``.
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

PHYSICAL_NAMES = ("m1", "l1", "lc1", "I1", "m2", "lc2", "I2")
LUMPED_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5")


# -- plant perturbations --------------------------------------------------------------------
def perturb_lumped(plant, index: int, frac: float):
    """The plant with theta[index] scaled by (1 + frac). ValueError if D is no longer
    positive definite (th1 th2 > th3^2 violated)."""
    th = list(plant.theta)
    th[index] *= 1.0 + frac
    return plant.replace(theta=tuple(th), name=f"{plant.name}[{LUMPED_NAMES[index]}{frac:+.0%}]")


def physical_params(plant_name: str) -> Optional[Dict[str, float]]:
    """The ``physical:`` block of config/plants/<name>.yaml, or None for a lumped-only plant."""
    import yaml
    from pendubot_model import config_dir

    path = config_dir() / "plants" / f"{plant_name}.yaml"
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError):
        return None
    ph = (data or {}).get("physical")
    if not isinstance(ph, dict):
        return None
    return {k: float(v) for k, v in ph.items()}


def perturb_physical(plant, phys: Dict[str, float], name: str, frac: float):
    """The plant rebuilt (Block eq. 3.5) from the physical parameters with ``name`` scaled by
    (1 + frac); everything else (u_max, encoders, friction) as ``plant``."""
    v = dict(phys)
    v[name] *= 1.0 + frac
    m1, l1, lc1, I1, m2, lc2, I2 = (v[k] for k in PHYSICAL_NAMES)
    th = (m1 * lc1 ** 2 + m2 * l1 ** 2 + I1, m2 * lc2 ** 2 + I2, m2 * l1 * lc2,
          m1 * lc1 + m2 * l1, m2 * lc2)
    th = tuple(t / plant.input_gain for t in th)
    return plant.replace(theta=th, name=f"{plant.name}[{name}{frac:+.0%}]")


def torque_scale(plant) -> float:
    """Native input per unit of "Block's rig" input for the disturbances (input noise,
    pulses, the shoulder's friction): the ratio of the rigs' gravity torques g (theta4 +
    theta5), the torque it takes to hold the arm out (both in native units: the input gains
    cancel), against Block's 5.1724 V (``laws.balance.THESIS_GRAVITY_TORQUE_SUM``, the
    reference the balance R scaling uses too). Block's rig (block1996_*): 1 (its figures as
    defined). Not u_max: quanser_mck's actuator is 39 x its gravity torque (Block's 1.9 x),
    so a fraction of u_max was a 20 x harder disturbance there than on Block's rig."""
    from pendubot_control.laws.balance import THESIS_GRAVITY_TORQUE_SUM

    return plant.gravity * (plant.theta[3] + plant.theta[4]) / THESIS_GRAVITY_TORQUE_SUM


def reference_friction(plant) -> Tuple[Tuple[float, float], Tuple[float, float]]:
    """(fv, fc) of 'level 1' friction: Block's assumed values (block1996_friction.yaml:
    fv = (0.010, 0.0010), fc = (0.100, 0.0050) on a 10 V rig with th5 g = 1.04) scaled to the
    rig: the shoulder by ``torque_scale`` (its gravity torque against Block's), the elbow by
    th5 g / 1.04 (link 2's). Scaling by the gravity torque, not by u_max, keeps 'x1' the
    same fraction of what the motor must hold on every rig."""
    s1 = torque_scale(plant)
    s2 = plant.theta[4] * plant.gravity / (0.0027 / 0.0254 * 9.8044)
    return (0.010 * s1, 0.0010 * s2), (0.100 * s1, 0.0050 * s2)


def add_friction(plant, level: float):
    """The plant with ``level`` x reference_friction added to its own friction."""
    (v1, v2), (c1, c2) = reference_friction(plant)
    fv = (plant.fv[0] + level * v1, plant.fv[1] + level * v2)
    fc = (plant.fc[0] + level * c1, plant.fc[1] + level * c2)
    return plant.replace(fv=fv, fc=fc, name=f"{plant.name}[friction x{level:g}]")


# -- input / measurement path ---------------------------------------------------------------
def lag_step(y: float, u: float, h: float, tau: float) -> float:
    """One exact ZOH step of tau y' = u - y (tau <= 0: no lag, returns u)."""
    if tau <= 0.0:
        return u
    a = math.exp(-h / tau)
    return a * y + (1.0 - a) * u


def pulse_train(rng: random.Random, T: float, n: int, amplitude: float, width: float = 0.05,
                t_min: float = 0.5) -> List[Tuple[float, float, float]]:
    """``n`` Gaussian pulses (centre, signed peak, sigma) at uniform random times in
    [t_min, T - 3 width], random sign, peak ``amplitude`` (N*m or native, the caller's)."""
    out = []
    for _ in range(n):
        tc = rng.uniform(t_min, max(t_min, T - 3 * width))
        out.append((tc, amplitude * rng.choice((-1.0, 1.0)), width))
    return sorted(out)


def pulse_value(pulses: Sequence[Tuple[float, float, float]], t: float) -> float:
    """Sum of the pulses at time t (each a * exp(-(t - tc)^2 / (2 w^2)), cut at 4 w)."""
    s = 0.0
    for tc, a, w in pulses:
        d = t - tc
        if -4 * w < d < 4 * w:
            s += a * math.exp(-0.5 * (d / w) ** 2)
    return s


@dataclass
class Perturbation:
    """Everything perturbed in one run. Inputs in the plant's native unit."""

    plant_true: object = None        # simulated plant (None = nominal)
    gain: float = 1.0                # actuator gain factor
    vel_noise: Optional[float] = None  # rad/s std; not None -> controller gets measured velocity
    input_noise: float = 0.0         # native-unit std, per control step
    lag_tau: float = 0.0             # s
    delay: float = 0.0               # s, not shown by the stamps
    pulses: List[Tuple[float, float, float]] = field(default_factory=list)  # native unit


class PathActuator:
    """The perturbation's input path, as ``sim.run``'s ``actuator``: gain and noise on each
    command as the plant picks it up; first-order lag and pulses on every plant step."""

    def __init__(self, pert: Perturbation, seed: int = 0):
        self.p = pert
        self._gauss = random.Random(seed ^ 0x5EED).gauss
        self._y = 0.0

    def command(self, u: float, t: float) -> float:
        u = u * self.p.gain
        if self.p.input_noise:
            u += self._gauss(0.0, self.p.input_noise)
        return u

    def torque(self, u: float, t: float, h: float) -> float:
        self._y = lag_step(self._y, u, h, self.p.lag_tau)
        if self.p.pulses:
            return self._y + pulse_value(self.p.pulses, t + 0.5 * h)
        return self._y


def angle_error(x, x_sp) -> float:
    """The larger of the two wrapped angle errors |q_i - q_sp_i| (rad)."""
    return max(abs(math.remainder(x[0] - x_sp[0], 2 * math.pi)),
               abs(math.remainder(x[1] - x_sp[1], 2 * math.pi)))


class Settled:
    """``sim.run``'s ``stop``: the run has settled at the target for good, so the rest of it
    need not be simulated (the robustness bench: most of a sweep's time is spent holding an
    arm that has long been balanced).

    Only where nothing random or scheduled is left to come: no velocity or input noise, and
    after the last pulse. Settled = in balance, within ``q_tol`` rad and ``dq_tol`` rad/s
    of ``x_sp`` (true state; success allows 0.35 rad and 1 rad/s; the encoder quantisation
    keeps a balanced arm in a limit cycle of about 0.01 rad and 0.3 rad/s) for ``hold`` s,
    and the largest error of the last half of that not above the first half's (a slowly
    growing mode is not settled). What is left then is
    a deterministic closed loop at a stable equilibrium: it stays there (the mode logic
    cannot leave balance from within ``q_tol``, the adaptation fits only while swinging up,
    and the setpoint is fixed); ``bench robustness --full-runs`` simulates every second to
    check (docs/benchmarks.md: the same 740 outcomes)."""

    def __init__(self, x_sp, pert: "Perturbation", q_tol: float = 0.05, dq_tol: float = 0.5,
                 hold: float = 0.5):
        self.x_sp = (float(x_sp[0]), float(x_sp[1]))
        self.q_tol, self.dq_tol, self.hold = q_tol, dq_tol, hold
        random_path = pert.vel_noise is not None or pert.input_noise > 0
        self.t_from = (math.inf if random_path else
                       max((tc + 4.0 * w for tc, _, w in pert.pulses), default=0.0))
        self._since = None   # start of the current settled stretch
        self._hist: list = []  # (t, error) within it

    def __call__(self, t: float, x, mode: str) -> bool:
        if t < self.t_from:
            return False
        e = angle_error(x, self.x_sp)
        if mode != "balance" or e >= self.q_tol or max(abs(x[2]), abs(x[3])) >= self.dq_tol:
            self._since = None
            self._hist = []
            return False
        if self._since is None:
            self._since = t
        self._hist.append((t, e))
        if t - self._since < self.hold:
            return False
        mid = t - 0.5 * self.hold
        first = max(v for tk, v in self._hist if tk < mid)
        last = max(v for tk, v in self._hist if tk >= mid)
        if last <= first:
            return True
        # growing: keep only the second half and look again later
        self._hist = [(tk, v) for tk, v in self._hist if tk >= mid]
        self._since = mid
        return False


def run(plant, ctl, pert: Perturbation, x0=(0.0, 0.0, 0.0, 0.0), T: float = 10.0,
        h_max: float = 1e-3, seed: int = 0, timing: str = "graph", settle_stop: bool = False,
        record: bool = True):
    """Closed loop with the perturbation (``sim.run``; see the module docstring; timing
    'synchronous': ``sim.synchronous``, sampled at the controller rate without transport
    delays). ``settle_stop``: end the run once it has ``Settled`` at the controller's
    setpoint. Returns sim.run's dict (t, x, u, mode at each control step, x_end, diverged,
    stopped, T; ``record=False``: what ``success`` reads only, ``sim.run``'s)."""
    from pendubot_control import closed_loop as sim

    loop = {"graph": sim.run, "synchronous": sim.synchronous}[timing]
    stop = Settled(ctl.setpoint[0], pert) if settle_stop else None
    return loop(plant, ctl, x0=x0, T=T, h_max=h_max, plant_true=pert.plant_true,
                measured_velocity=pert.vel_noise is not None,
                velocity_noise=pert.vel_noise or 0.0, extra_delay=pert.delay, seed=seed,
                actuator=PathActuator(pert, seed), stop=stop, record=record)


def success(res, x_sp, tol_q: float = 0.35, tol_dq: float = 1.0, hold: float = 0.5) -> bool:
    """Ends within tol_q (both wrapped angles) and tol_dq (both velocities) of the target,
    and stays there for the last ``hold`` s of the run (of what was simulated, for a run
    that ``Settled`` early: it has been within far tighter bounds for longer)."""
    t, X = res["t"], res["x"]
    if res["diverged"] or len(t) == 0:
        return False
    if res.get("stopped") is None and t[-1] < res["T"] - hold:
        return False
    t_end = t[-1]
    for tk, xk in zip(reversed(t), reversed(X)):
        if t_end - tk > hold:
            break
        if angle_error(xk, x_sp) >= tol_q or abs(xk[2]) >= tol_dq or abs(xk[3]) >= tol_dq:
            return False
    xe = res["x_end"]
    return angle_error(xe, x_sp) < tol_q and abs(xe[2]) < tol_dq and abs(xe[3]) < tol_dq
