"""Closed-loop pure simulation of a PendubotController (no ROS), modelling the ROS graph
(sim -> joint_states -> controller -> effort_command -> sim). The plant is
``pendubot_model.PlantStepper``, the sim node's own:

* integrated by RK4 at step h <= h_max (the sim node's step; a divisor of the sample
  period), with the applied input held over each step;
* a measurement (with the input applied up to that instant) is taken every
  ``sample_period`` (default ``plant.sample_period``: what the sim node publishes, 200 Hz
  for block1996/quanser, 1250 Hz for kourtikakis), encoder quantised, stamped with its
  sample time, and reaches the controller ``meas_delay`` s later;
* the controller steps when ``pendubot_control.trigger.StepTrigger`` says so, as the node
  does: on sample arrival (``trigger: sample``, decimated to the rate; with ``fill_in`` the
  steps planned between samples slower than the rate travel with the sample's command and
  act at their offsets after its arrival) or on a free-running timer (ticks
  k / rate + ``phase``, on the LATEST sample that has arrived), with ``t_now`` = the step time;
* its input reaches the plant ``input_delay`` s later and acts from the plant's first step
  that starts at or after its arrival (with ``command_latency``, at or after the later of
  its arrival and its ``t_act``: the gate's timed command) (zero-order hold until the next command), saturated
  at the rig's u_max (the driver's clamp; this is also the ``u_applied`` the next samples
  carry). The plant has no torque gate here (``HeldCommand``: no enable, no command
  timeout): the controller is its only input;
* an optional ``actuator`` stands for what happens after the clamp and is hidden from the
  controller: ``actuator.command(u, t)`` once per command as it is picked up (gain error,
  noise), ``actuator.torque(u, t, h)`` on every plant step (lag, disturbance pulses; NOT
  saturated again).

``synchronous(...)`` is the idealised loop (sampled at the controller rate, no delays).
Used by the regression tests, the benchmarks and docs/controller.md.
"""
from __future__ import annotations

import math
from typing import Callable, Optional, Sequence

import numpy as np

from pendubot_model.plant_stepper import HeldCommand, PlantStepper

from .trigger import StepTrigger

# transport delays of the ROS graph used by default (docs/benchmarks.md: 1-3 ms)
MEAS_DELAY = 0.0015
INPUT_DELAY = 0.0015


def run(plant, ctl, x0: Sequence[float] = (0.0, 0.0, 0.0, 0.0), T: float = 5.0,
        h_max: float = 1e-3, quantised: bool = True, measured_velocity: bool = False,
        plant_true=None, events: Optional[Callable] = None,
        sample_period: Optional[float] = None, meas_delay: float = MEAS_DELAY,
        input_delay: float = INPUT_DELAY, phase: float = 0.0, extra_delay: float = 0.0,
        jitter: float = 0.0, drop: float = 0.0, seed: Optional[int] = None,
        actuator=None, velocity_noise: float = 0.0,
        stop: Optional[Callable] = None, record: bool = True):
    """Simulate T s (see the module docstring). ``events(t, ctl)`` is called before each
    control step (change setpoints, modes ...). ``plant_true`` (default plant) is the
    simulated plant, for model-mismatch runs. ``extra_delay``: a measurement delay NOT shown
    by the stamps (the sample stamped t was taken at t - extra_delay). ``jitter``: mean (s) of
    an exponentially distributed extra delay on every sample's and every command's transport
    and on every timer tick (scheduling on a loaded machine; arrival order kept); ``drop``:
    probability that a sample is lost (best-effort QoS); ``velocity_noise``: std (rad/s) of
    Gaussian noise on the measured velocities (with ``measured_velocity``); ``seed`` for all.
    ``stop(t, x, mode)`` (optional), asked after each control step with the true state:
    True ends the run there (``stopped`` = t; the robustness bench's settled runs).
    Returns dict of arrays t (control step times), x (true state at each step), x_hat, u
    (commanded), mode; x_end (the state at T, or where the run diverged or stopped),
    diverged, stopped (None unless ``stop`` ended it), T. ``record=False`` (a sweep that
    reads only the verdict): t and x are the plain lists (x of 4-tuples), x_hat, u and mode
    None; the run is the same to the last bit."""
    import random

    rnd = random.Random(seed)

    def late() -> float:
        return rnd.expovariate(1.0 / jitter) if jitter > 0 else 0.0

    Tsm = float(sample_period if sample_period is not None else plant.sample_period)
    n_pub = max(1, math.ceil(Tsm / h_max - 1e-9))
    h = Tsm / n_pub
    # the commands are native (input_gain 1); the encoders are the controller's plant's
    plant_sim = PlantStepper(plant_true or plant, h, HeldCommand(), sample_every=n_pub, x0=x0,
                             quantised=quantised, counts_per_rev=plant.counts_per_rev,
                             input_gain=1.0)
    ts, X, XH, U, modes = [], [], [], [], []
    s_arr, s_val = [], []      # sample arrival times and (stamp, q, dq, u_applied)
    last_arr = None            # when the newest command acts (arrival order is kept)
    u_motor = 0.0              # what the actuator makes of the command in force
    si = 0                     # next sample to deliver
    latest = None
    trig_cfg = ctl.config
    trig_key = (trig_cfg.rate, trig_cfg.trigger, trig_cfg.fill_in)
    trig = StepTrigger(*trig_key)
    k_tick = 1
    t_timer = phase + trig.Ts + late() if trig.mode == "timer" else math.inf

    def control_step(te: float, arr: Optional[float] = None) -> None:
        """A step at te; its command acts at arr (default: te + transport); the steps
        planned with a sample (trigger.fill_offsets) come in the sample's message, at their
        offsets after its arrival."""
        nonlocal last_arr
        stamp, q, dq, ua = latest
        r = ctl.step(stamp, q, dq if measured_velocity else None, t_now=te, u_applied=ua)
        ts.append(te)
        X.append(plant_sim.x)
        if record:
            U.append(r.u)
            XH.append(r.x_hat)
            modes.append(r.mode)
        if arr is None:
            arr = te + input_delay + late()
            if ctl.config.command_latency > 0:  # a timed command: the plant holds it till t_act
                arr = max(arr, r.t_act)
        last_arr = plant_sim.command(arr, r.u)
        return stop is not None and stop(te, plant_sim.x, r.mode)

    n_end = int(math.floor(T / h + 1e-9))
    stopped = None
    for _ in range(n_end + 1):
        tn = plant_sim.t
        if plant_sim.sample_due and not (drop > 0 and rnd.random() < drop):
            # taken before this step's pickups: it carries the input applied up to it
            q, dq = plant_sim.measure()
            arr = tn + meas_delay + extra_delay + late()
            s_arr.append(max(arr, s_arr[-1] if s_arr else arr))
            if velocity_noise > 0:
                dq = (dq[0] + rnd.gauss(0.0, velocity_noise), dq[1] + rnd.gauss(0.0, velocity_noise))
            s_val.append((tn + extra_delay, q, dq, plant_sim.u_applied))
        # controller events up to now, in time order: sample arrivals and timer ticks
        while True:
            t_s = s_arr[si] if si < len(s_arr) else math.inf
            te = min(t_s, t_timer)
            if te > tn + 1e-12:
                break
            if events is not None:
                events(te, ctl)
            cfg = ctl.config
            if cfg is not trig_cfg:  # a configuration is immutable: only a new one can differ
                trig_cfg = cfg
                key = (cfg.rate, cfg.trigger, cfg.fill_in)
                if key != trig_key:
                    trig_key, trig = key, StepTrigger(*key)
                    t_timer = te + trig.Ts if trig.mode == "timer" else math.inf
            if t_s <= t_timer:
                latest = s_val[si]
                si += 1
                if trig.sample(latest[0]):
                    if control_step(te):
                        stopped = te
                    arr0 = last_arr
                    for off in trig.fill_offsets():
                        if stopped is None and control_step(te + off, arr0 + off):
                            stopped = te + off
            else:
                if latest is not None and trig.timer() and control_step(te):
                    stopped = te
                k_tick += 1
                t_timer = phase + k_tick * trig.Ts + late()
            if stopped is not None:
                break
        if stopped is not None:
            diverged = False
            break
        plant_sim.begin_step(False)
        if actuator is None:
            plant_sim.integrate()
        else:
            if plant_sim.picked:
                u_motor = actuator.command(plant_sim.u_applied, tn)
            plant_sim.integrate(actuator.torque(u_motor, tn, h))
        x = plant_sim.x
        if not (abs(x[0]) < 1e6 and abs(x[1]) < 1e6 and abs(x[2]) < 1e6 and abs(x[3]) < 1e6):
            diverged = True  # (NaN compares false)
            break
    else:
        diverged = False
    if not record:
        return {"t": ts, "x": X, "x_hat": None, "u": None, "mode": None,
                "x_end": plant_sim.x, "diverged": diverged, "stopped": stopped, "T": T}
    return {"t": np.array(ts), "x": np.array(X).reshape(-1, 4),
            "x_hat": np.array(XH).reshape(-1, 4), "u": np.array(U), "mode": modes,
            "x_end": plant_sim.x, "diverged": diverged, "stopped": stopped, "T": T}


def synchronous(plant, ctl, **kw):
    """The idealised loop: sample at the controller rate, no transport delays."""
    kw.setdefault("sample_period", 1.0 / ctl.config.rate)
    kw.setdefault("meas_delay", 0.0)
    kw.setdefault("input_delay", 0.0)
    return run(plant, ctl, **kw)


def settled_time(res, x_sp, tol_q=0.05, tol_dq=0.5, hold=0.5):
    """First time after which |wrapped angle errors| < tol_q and |dq| < tol_dq for `hold`
    s until the end; None if never."""
    t, X = res["t"], res["x"]
    e1 = np.abs(np.remainder(X[:, 0] - x_sp[0] + np.pi, 2 * np.pi) - np.pi)
    e2 = np.abs(np.remainder(X[:, 1] - x_sp[1] + np.pi, 2 * np.pi) - np.pi)
    ok = (e1 < tol_q) & (e2 < tol_q) & (np.abs(X[:, 2]) < tol_dq) & (np.abs(X[:, 3]) < tol_dq)
    bad = np.nonzero(~ok)[0]
    if len(bad) == 0:
        return float(t[0])
    i = bad[-1] + 1
    if i >= len(t) or t[-1] - t[i] < hold:
        return None
    return float(t[i])
