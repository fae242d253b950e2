"""The controller: modes, switching, setpoint, estimation (pure; no ROS).

    ctl = PendubotController(load_plant("block1996_energy"), {"rate": 500.0})
    r = ctl.step(t, (q1, q2))          # -> StepResult; r.u in the plant's native unit

Modes (``MODES``):
  idle        u = 0
  swingup     swing-up (swingup_method pfl | energy) toward the setpoint; when the catch test
              passes the mode becomes 'balance' (auto); if the arm then leaves the basin it
              returns to 'swingup' (with the PFL method first a 'settle' phase drains the
              energy back to hanging at rest, because the PFL trajectories start from rest)
  balance     u = u_eq - K (x - x_sp) (+ dither); set explicitly it only holds: leaving the
              basin goes to idle
  suboptimal  seed 003's non-switching law, swing-up and balance in one
  excitation  identification input: step / sine / chirp
Every input is saturated at plant.u_max (native unit).

Model adaptation (``model_adapt``; pendubot_control.adaptation): while it swings up, the
controller fits theta1..theta5 to the swing (energy method) and, when the fit differs from
the model in use, rebuilds everything model-based on it (``model``: the plant in use;
``plant``: the parameter file's, restored by reset). ``offload``: None = fit and rebuild
inside ``step`` (the pure simulation), or a callable ``offload(fn, *args) -> Future`` (the
node runs each after a step has published): the fit and then the design on it, two jobs of
5-15 ms, never inside a step.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

from pendubot_model import energy_top

from . import excitation
from .adaptation import ModelAdapter
from .balance import error, law, thesis_gain_to_project
from .estimator import InputHistory, make_estimator, predict
from .parameters import MODES, ControllerConfig, SPECS
from .scheduling import GainScheduler, check_setpoint
from .suboptimal import SubOptimal
from .swingup import EnergySwingup, LyapunovEnergySwingup, PFLSwingup, lift_nearest
LYAP = [6.0, 0.7, 0.8]
from .switching import SwitchLogic, catch_ellipsoid, dither

# gravity torque g0 (theta4 + theta5) of Block's energy-method parameters, V: the reference
# that scales the thesis's balance R = 1 to another rig (balance_R = nan)
# toward mid the energy method cannot start from hanging at rest (q1 = q1d, E = 0 give
# v = 0): it uses the thesis's mid trajectory with this energy-regulating term instead
MID_ENERGY_KE = 10.0
THESIS_GRAVITY_TORQUE_SUM = (0.0107 + 0.0027) * 386.0


def auto_balance_R(plant, R: float) -> float:
    """balance_R, with nan = the thesis's R = 1 scaled by (5.1724 / (g0 (th4 + th5)))^2."""
    if not math.isnan(R):
        return R
    th = plant.theta
    return (THESIS_GRAVITY_TORQUE_SUM / (plant.gravity * (th[3] + th[4]))) ** 2

# applied-input check (step's u_applied): a reported input within this fraction of u_max of
# a command in [sample - APPLIED_WINDOW, sample + input_delay] agrees with the commands
APPLIED_TOLERANCE = 0.02
# after the catch check refused, s before it runs again
ROLLOUT_RETRY = 0.02
APPLIED_WINDOW = 0.005

MODE_IDS = {"idle": 0, "swingup": 1, "balance": 2, "suboptimal": 3, "excitation": 4, "fault": 5}


@dataclass
class StepResult:
    u: float                 # applied (saturated), native unit
    u_unsat: float
    saturated: bool
    mode: str
    x_hat: Tuple[float, float, float, float]
    x_setpoint: Tuple[float, float, float, float]
    u_eq: float
    energy: float
    energy_setpoint: float
    phase: str = ""          # swingup sub-phase: swing | settle | kick ('' otherwise)
    energy_target: float = math.nan  # the energy swing-up's target (setpoint + margin + offset)


class _Built:
    """Everything derived from a config (built fully before it replaces the old one)."""

    def __init__(self, plant, cfg: ControllerConfig, old: Optional["_Built"] = None):
        p = plant
        self.model = p
        self.cfg = cfg
        prev = old
        if old is not None and old.model is not p:
            old = None  # another model: nothing model-based is reused (but see the estimator)
        Ts = 1.0 / cfg.rate
        self.Ts = Ts
        # setpoint
        if math.isnan(cfg.setpoint_q1):
            q1s, br = (math.pi, "up") if cfg.target == "top" else (0.0, "up")
        else:
            q1s, br = cfg.setpoint_q1, cfg.setpoint_branch
        self.sp_q1, self.sp_branch = q1s, br
        poles = [complex(a, b) for a, b in zip(cfg.balance_poles_real, cfg.balance_poles_imag)]
        K_exp = None
        if any(cfg.balance_K):
            K_exp = (thesis_gain_to_project(cfg.balance_K)
                     if cfg.balance_K_convention == "thesis" else list(cfg.balance_K))
        same_design = (old is not None and all(
            old.cfg[k] == cfg[k] for k in ("balance_method", "balance_Q", "balance_R",
                                           "balance_poles_real", "balance_poles_imag",
                                           "balance_K", "balance_K_convention", "rate")))
        if same_design:
            self.sched = old.sched
            self.sched.margin = cfg.setpoint_margin
        else:
            self.sched = GainScheduler(p, method=cfg.balance_method, Ts=Ts, Q=cfg.balance_Q,
                                       R=auto_balance_R(p, cfg.balance_R), poles=poles, margin=cfg.setpoint_margin,
                                       K_explicit=K_exp)
        # raises ValueError (uncontrollable / design failure) -> update refused
        self.x_sp, self.u_eq, self.K = self.sched.setpoint(q1s, br)
        self.kind = "top" if abs(math.remainder(q1s - math.pi, 2 * math.pi)) < \
            abs(math.remainder(q1s, 2 * math.pi)) else "mid"
        if self.kind == "top":
            self.pfl = PFLSwingup(p, "top", cfg.pfl_top_kp, cfg.pfl_top_kd,
                                  kick_duration=cfg.kick_duration,
                                  kick_amplitude=cfg.kick_amplitude, ke=cfg.pfl_energy_ke)
        else:
            energy = cfg.swingup_method == "energy"
            self.pfl = PFLSwingup(p, "mid", cfg.pfl_mid_kp, cfg.pfl_mid_kd,
                                  cfg.pfl_mid_amplitude, cfg.pfl_mid_frequency,
                                  ke=cfg.pfl_energy_ke or (MID_ENERGY_KE if energy else 0.0),
                                  pump=cfg.energy_mid_pump if energy else 0.0,
                                  pump_velocity=cfg.energy_pump_velocity,
                                  stall_boost=cfg.energy_stall_boost)
        self.energy_sw = EnergySwingup(p, cfg.energy_kp, cfg.energy_kd, cfg.energy_ke,
                                       cfg.energy_pump, cfg.energy_pump_velocity,
                                       brake=cfg.energy_brake or math.inf,
                                       adapt=cfg.energy_adapt, margin=cfg.energy_margin,
                                       stall_boost=cfg.energy_stall_boost)
        if old is not None and old.energy_sw.adapt and cfg.energy_adapt:
            # the learnt offset is the rig's: a gain retune does not throw it away
            self.energy_sw.offset = old.energy_sw.offset
        self.lyap = LyapunovEnergySwingup(p, LYAP[0], LYAP[1], LYAP[2])
        self.settle = EnergySwingup(p, 16.0, 6.0, 4.0)  # toward hanging at rest, E_sp = 0
        win = cfg.catch_window if self.kind == "top" else cfg.catch_window_mid
        self.switch = SwitchLogic(win, cfg.catch_q1, cfg.catch_q2,
                                  cfg.catch_u_fraction, p.u_max, cfg.fall_q1, cfg.fall_q2)
        if win == "lqr":
            try:
                P, lev = catch_ellipsoid(p, self.x_sp, self.u_eq, self.K, Ts, cfg.catch_angle,
                                         cfg.catch_velocity, cfg.catch_u_fraction * p.u_max)
            except (ValueError, ArithmeticError) as exc:
                raise ValueError(f"catch_window lqr: {exc}") from exc
            self.switch.set_ellipsoid(P, cfg.catch_level * lev, cfg.catch_level)
        same_sub = (old is not None and old.sp_q1 == q1s and old.sp_branch == br and all(
            old.cfg[k] == cfg[k] for k in ("suboptimal_Q", "suboptimal_R", "suboptimal_kE")))
        if same_sub:
            self.sub = old.sub
        else:
            try:
                self.sub = SubOptimal(p, self.x_sp, self.u_eq, cfg.suboptimal_Q,
                                      cfg.suboptimal_R, cfg.suboptimal_kE)
            except (ValueError, ArithmeticError, Exception) as exc:  # Riccati failure
                raise ValueError(f"suboptimal_Q/R: Riccati solution failed: {exc}") from exc
        # the estimator's state survives a model change (the controller tells it the new
        # model when it installs this; this may be built on another thread)
        same_est = (prev is not None and all(prev.cfg[k] == cfg[k] for k in (
            "estimator", "kalman_accel_noise", "kalman_use_model", "velocity_noise")))
        self.est = prev.est if same_est else make_estimator(
            cfg.estimator, p, cfg.kalman_accel_noise, cfg.kalman_use_model, cfg.velocity_noise)
        A = cfg.excitation_amplitude
        if math.isnan(A):
            A = excitation.thesis_amplitude(cfg.excitation_type, p)
        self.exc_amp = A
        self.exc_signal = excitation.signal(
            cfg.excitation_type, A, u_max=p.u_max, frequency=cfg.excitation_frequency,
            f0=cfg.chirp_f0, f1=cfg.chirp_f1, chirp_duration=cfg.chirp_duration)


class PendubotController:
    """See module docstring. ``config``: a ControllerConfig or a flat dict of parameters
    (keys exactly the node's parameter names; missing keys take their defaults)."""

    def __init__(self, plant, config: Optional[Mapping[str, Any] | ControllerConfig] = None):
        if isinstance(plant, str):
            from pendubot_model import load_plant

            plant = load_plant(plant)
        if isinstance(config, ControllerConfig):
            config = config.as_dict()
        config = dict(config or {})
        if config.get("plant", plant.name) != plant.name:
            raise ValueError(f"plant: config names {config['plant']!r}, plant is {plant.name!r}")
        config["plant"] = plant.name
        cfg = ControllerConfig(config)
        self.plant = plant               # the parameter file's
        self._hist = InputHistory()      # inputs as applied (corrected by u_applied)
        self._cmd_hist = InputHistory()  # inputs as commanded
        self.offload = None              # see the module docstring (model adaptation)
        self.adapter = ModelAdapter(plant)
        self.adaptations = 0             # models adopted since reset
        self.adapted_fit = None          # adaptation.Fit of the model in use (None: nominal)
        self._adapt_job = None
        self._install(plant, _Built(plant, cfg))
        self._configure_adapter()
        self.reset()

    def _configure_adapter(self) -> None:
        c = self._b.cfg
        self.adapter.configure(c.model_adapt_after, c.model_adapt_period, c.model_adapt_bound)

    def _install(self, model, nb: _Built) -> None:
        """Make ``model`` (built as ``nb``) the model in use: design, prediction, energy."""
        from pendubot_model import Integrator

        self.model = model
        self.E_top = energy_top(model)
        self._integ = Integrator(model.replace(u_max=math.inf))  # the prediction's model
        self._b = nb
        nb.est.set_model(model)
        self._pred = None

    # -- properties -----------------------------------------------------------------------
    @property
    def config(self) -> ControllerConfig:
        return self._b.cfg

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def setpoint_gain(self) -> list:
        """The balance gain K in use (of the current, possibly slewing, setpoint)."""
        return list(self._cur[2])

    @property
    def setpoint(self) -> Tuple[list, float]:
        """(x_setpoint commanded, u_eq)."""
        return list(self._b.x_sp), self._b.u_eq

    # -- commands -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the estimator and swing-up state and any adapted model; enter
        start_mode."""
        self._adapt_job = None  # a fit still running is dropped when it ends
        self.adapter.reset()
        self.adaptations = 0
        self.adapted_fit = None
        if self.model is not self.plant:
            self._install(self.plant, _Built(self.plant, self._b.cfg, self._b))
        self._b.est.reset()
        self._b.energy_sw.reset()
        self._hist.reset()
        self._cmd_hist.reset()
        self.applied_corrections = 0
        self._u_held = None  # input the plant reports while commands do not reach it
        self._rollout_retry = -math.inf
        self._u_prev = 0.0
        self._t_last = None
        self._t_sample = None  # stamp of the last sample filtered
        self._x_meas = None    # estimate at that sample's time
        self._pred = None      # (sample stamp, t, x): the last delay-compensated prediction
        self._cur_q1 = self._b.sp_q1  # slewing setpoint
        self._set_cur(self._b.x_sp, self._b.u_eq, self._b.K)
        self._enter(self._b.cfg.start_mode)

    def _enter(self, mode: str, auto: bool = False) -> None:
        if mode not in ("swingup", "balance"):
            self.adapter.reset()  # the record must be continuous swing-up / balance
        self._mode = mode
        self._t_mode = None  # set on the next step
        self._phase = ""
        self._auto = auto
        self._swing_started = False

    def set_mode(self, name: str) -> None:
        """Change mode; ValueError for an unknown name."""
        if name not in MODES:
            raise ValueError(f"mode: must be one of {', '.join(MODES)}; got {name!r}")
        self._enter(name)

    def set_setpoint(self, q1: float, branch: str = "up") -> Tuple[list, float]:
        """Move the balance setpoint along the equilibria; ValueError(reason) if refused.
        Returns (x_setpoint, u_eq)."""
        self.update({"setpoint_q1": float(q1), "setpoint_branch": branch})
        return self.setpoint

    def validate(self, changes: Mapping[str, Any]) -> None:
        """Raise ValueError(reason) if ``update(changes)`` would be refused."""
        self._prepare(changes)

    def _prepare(self, changes: Mapping[str, Any]) -> _Built:
        for k in changes:
            if k not in SPECS:
                raise ValueError(f"unknown parameter {k!r}")
            if SPECS[k].read_only and changes[k] != self._b.cfg[k]:
                raise ValueError(f"{k}: read-only (fixed at start-up)")
        cfg = self._b.cfg.replaced(changes)
        # switching the adaptation off goes back to the parameter file's plant
        model = self.model if cfg.model_adapt else self.plant
        return _Built(model, cfg, self._b)

    def update(self, changes: Mapping[str, Any]) -> None:
        """Validate ALL changes and apply them atomically, or raise ValueError(reason)
        leaving everything unchanged."""
        nb = self._prepare(changes)
        old = self._b
        self._b = nb
        if nb.model is not self.model:
            self._install(nb.model, nb)
            self.adapted_fit = None
        self._adapt_job = None  # built on the old configuration
        self._configure_adapter()
        if nb.sp_q1 != old.sp_q1 or nb.sp_branch != old.sp_branch or nb.sched is not old.sched:
            if nb.cfg.setpoint_slew <= 0 or nb.sp_branch != old.sp_branch:
                self._cur_q1 = nb.sp_q1
                self._set_cur(nb.x_sp, nb.u_eq, nb.K)
        if nb.est is not old.est:
            nb.est.reset()
            self._t_sample = None

    # -- the loop -------------------------------------------------------------------------
    def _slew(self, dt: float) -> None:
        b = self._b
        if self._cur_q1 == b.sp_q1:
            return
        step = b.cfg.setpoint_slew * dt
        d = b.sp_q1 - self._cur_q1
        if abs(d) <= step:
            self._cur_q1 = b.sp_q1
            self._set_cur(b.x_sp, b.u_eq, b.K)
            return
        self._cur_q1 += math.copysign(step, d)
        x, ue = check_setpoint(self.model, self._cur_q1, b.sp_branch, 0.0)
        self._set_cur(x, ue, b.sched.gain(self._cur_q1, b.sp_branch))

    def _set_cur(self, x_sp, u_eq, K) -> None:
        """The setpoint in use (x, u_eq, K) with its energy, computed once per setpoint."""
        x_sp = list(x_sp)
        self._cur = (x_sp, u_eq, list(K), self._energy(x_sp))

    def _energy(self, x) -> float:
        th1, th2, th3, th4, th5 = self.model.theta
        q1, q2, w1, w2 = x
        c2 = math.cos(q2)
        d11 = th1 + th2 + 2 * th3 * c2
        d12 = th2 + th3 * c2
        return (0.5 * (d11 * w1 * w1 + 2 * d12 * w1 * w2 + th2 * w2 * w2)
                + self.model.gravity * (th4 * (1 - math.cos(q1)) + th5 * (1 - math.cos(q1 + q2))))

    def step(self, t: float, q: Sequence[float], dq: Optional[Sequence[float]] = None,
             t_now: Optional[float] = None, u_applied: Optional[float] = None) -> StepResult:
        """One control step with the joint sample (t = its stamp, q[, dq]); returns the input
        to hold until the next step. ``t_now``: the time of this step on the stamps' clock
        (default t). A sample already seen (same stamp: no new joint_states since the last
        step) is not filtered again; the estimate is predicted with the model over the real
        elapsed time instead.

        ``u_applied``: the input the plant reports applying at the sample (joint_states
        effort / input_gain; None = unknown). When it matches none of the commands that may
        have been acting then (the supervisor held zero, a device limit clipped it), the input
        history is corrected to it since the previous sample and the prediction holds it
        until a sample agrees again, so the model-based estimate follows what the arm really
        got, not what was asked.

        Delay compensation (``delay_compensation``): the estimate at the sample time
        (t - measurement_delay) is predicted with the nominal model and the inputs applied
        since (the input history) to t_now + input_delay, when this step's input acts."""
        b = self._b
        cfg = b.cfg
        if t_now is None:
            t_now = t
        ts = t - cfg.measurement_delay
        if self._t_sample is None or t > self._t_sample:
            if (u_applied is not None and self._t_sample is not None
                    and math.isfinite(u_applied)):
                tol = APPLIED_TOLERANCE * self.plant.u_max
                t_prev = self._t_sample - cfg.measurement_delay
                # against what was COMMANDED (not the corrected history): a command still in
                # transport stays a match, and a hold that goes on is seen on every sample
                if self._cmd_hist.agrees(ts - APPLIED_WINDOW, ts + cfg.input_delay,
                                         u_applied, tol):
                    self._u_held = None
                else:
                    self._hist.override(t_prev, ts, u_applied)
                    self._u_held = u_applied  # predict with it until a sample agrees again
                    self.applied_corrections += 1
            self._t_sample = t
            qe, dqe = b.est.update(ts, q, self._hist, dq)
            self._x_meas = (qe[0], qe[1], dqe[0], dqe[1])
            if cfg.model_adapt and self._mode in ("swingup", "balance"):
                ua = (u_applied if u_applied is not None and math.isfinite(u_applied)
                      else self._hist.value(ts))
                self._adapt_sample(ts, q, ua)
                b = self._b
                cfg = b.cfg
        x = self._x_meas
        t_act = t_now + cfg.input_delay
        if cfg.delay_compensation:
            t1 = min(t_act, ts + cfg.max_prediction)
            inputs = self._hist if self._u_held is None else self._u_held
            # re-stepping the same sample (samples slower than the rate): go on from the last
            # prediction; the inputs before its time have not changed since (a new command
            # acts from its own t_act, later; corrections come only with a new sample)
            pc = self._pred
            t0, x0 = ((pc[1], pc[2]) if pc is not None and pc[0] == self._t_sample
                      and ts <= pc[1] <= t1 else (ts, x))
            xp = predict(self._integ, x0, t0, t1, inputs, cfg.prediction_step)
            if xp is not None:
                self._pred = (self._t_sample, t1, xp)
                x = xp
            else:
                self._pred = None
        dt = 0.0 if self._t_last is None else max(0.0, t_now - self._t_last)
        self._t_last = t_now
        self._slew(dt)
        x_sp, u_eq, K, E_sp = self._cur
        E = self._energy(x)
        t = t_now
        if self._t_mode is None:
            self._t_mode = t
        e = error(x, x_sp)


        mode = self._mode
        u = 0.0
        if mode == "swingup":
            ub = law(u_eq, K, e)
            if self._phase != "settle" and b.switch.can_catch(e, ub) and self._rollout_ok(
                    t, x, x_sp, u_eq, K, b):
                self._enter("balance", auto=True)
                self._t_mode = t
                mode = "balance"
            else:
                u = self._swingup(t, x, E, E_sp, b)
        if mode == "balance":
            if b.switch.has_fallen(e):
                if self._auto:
                    self._enter("swingup")
                    self._t_mode = t
                    u = self._swingup(t, x, E, E_sp, b)
                    mode = "swingup"
                else:
                    self._enter("idle")
                    mode = "idle"
                    u = 0.0
            else:
                u = law(u_eq, K, e) + dither(t, cfg.dither_amplitude, cfg.dither_frequency)
        elif mode == "suboptimal":
            u = b.sub(x, E)
        elif mode == "excitation":
            u = self._excitation(t - self._t_mode, b)
        m = self.plant.u_max
        us = m if u > m else (-m if u < -m else u)
        if not math.isfinite(us):
            us = 0.0
        self._u_prev = us
        self._hist.push(t_act, us)
        self._cmd_hist.push(t_act, us)
        E_target = E_sp
        if cfg.swingup_method == "energy" and b.kind == "top":
            E_target = self._swing_energy(E_sp, cfg) + b.energy_sw.offset
        return StepResult(u=us, u_unsat=u, saturated=us != u, mode=self._mode, x_hat=x,
                          x_setpoint=tuple(x_sp), u_eq=u_eq, energy=E, energy_setpoint=E_sp,
                          phase=self._phase if self._mode == "swingup" else "",
                          energy_target=E_target)

    # -- model adaptation -------------------------------------------------------------------
    def _adapt_sample(self, ts: float, q, u: float) -> None:
        """Record the sample (u: the input in force at ts) for the adaptation; start a due
        fit, adopt a finished one."""
        ad = self.adapter
        ad.push(ts, q[0], q[1], u)
        job = self._adapt_job
        if job is not None:
            if not job.done():
                return
            self._adapt_job = None
            try:
                result = job.result()
            except Exception as exc:  # noqa: BLE001 - a failed fit changes nothing
                ad.rejected += 1
                ad.last_reason = f"fit failed: {type(exc).__name__}: {exc}"
                return
            if len(result) == 2:  # a fit: the design on it is the second job
                self._after_fit(*result, lambda *a: self.offload(self._adapt_build, *a))
            else:
                self._adopt(*result)
        elif self._mode == "swingup" and ad.due(ts):
            args = (ad.snapshot(), self._b)
            if self.offload is None:
                self._after_fit(*self._adapt_fit(*args),
                                lambda *a: self._adopt(*self._adapt_build(*a)))
            else:
                # two jobs (fit, then the design), each 5-15 ms: the node runs each after a
                # step, so that no gap between steps is the two together
                self._adapt_job = self.offload(self._adapt_fit, *args)

    def _after_fit(self, fit, old: _Built, build) -> None:
        """A finished fit: ``build(fit, old)`` (the design on it, now or as the second job;
        it returns the job or None) if it is wanted, else the outcome 'nothing adopted'."""
        if self._wanted(fit, old):
            self._adapt_job = build(fit, old)
        else:
            self._adopt(fit, old, None)

    def _adapt_fit(self, record, old: _Built):
        """The fit (reads ``old``, changes nothing of the controller's but the adapter's
        counters)."""
        return self.adapter.fit(record, old.model.theta), old

    def _wanted(self, fit, old: _Built) -> bool:
        return (fit is not None and fit.change > old.cfg.model_adapt_threshold
                and old is self._b)

    def _adapt_build(self, fit, old: _Built):
        """The design on an adopted fit (reads ``old``, changes nothing of the controller's)."""
        model = self.plant.replace(theta=fit.theta, name=f"{self.plant.name}[adapted]")
        try:
            nb = _Built(model, old.cfg, old)
        except ValueError as exc:
            self.adapter.last_reason = f"design on the fit failed: {exc}"
            self.adapter.rejected += 1
            return fit, old, None
        return fit, old, nb

    def _adopt(self, fit, old: _Built, nb: Optional[_Built]) -> None:
        adopted = nb is not None and old is self._b  # (else the configuration changed)
        self.adapter.outcome(adopted)
        if not adopted:
            return
        # the swing in progress goes on: the PFL trajectory keeps its start and target, the
        # energy swing-up and the mid pump their brake and boost state (the learnt offset
        # and the averages are in the old model's energy, so they start again)
        if nb.pfl.kind == old.pfl.kind:
            nb.pfl.t0, nb.pfl.q1f, nb.pfl.stall = old.pfl.t0, old.pfl.q1f, old.pfl.stall
        es, es_old = nb.energy_sw, old.energy_sw
        es.braking, es.stall = es_old.braking, es_old.stall
        self._install(nb.model, nb)
        self.adaptations += 1
        self.adapted_fit = fit
        if self._cur_q1 == nb.sp_q1:
            self._set_cur(nb.x_sp, nb.u_eq, nb.K)
        else:
            x, ue = check_setpoint(self.model, self._cur_q1, nb.sp_branch, 0.0)
            self._set_cur(x, ue, nb.sched.gain(self._cur_q1, nb.sp_branch))

    def _rollout_ok(self, t, x, x_sp, u_eq, K, b: _Built) -> bool:
        """The catch check (catch_rollout), at most once per ROLLOUT_RETRY s after a refusal:
        a pass through the catch region would otherwise run the ~1 ms simulation on every
        step, and at real-time priority that starves the rest of the graph."""
        horizon = b.cfg.catch_rollout
        if horizon <= 0.0:
            return True
        if t < self._rollout_retry:
            return False
        if b.switch.holds(self._integ, x, x_sp, u_eq, K, self.model.u_max, b.Ts, horizon):
            return True
        self._rollout_retry = t + ROLLOUT_RETRY
        return False

    def _swing_energy(self, E_sp: float, cfg) -> float:
        """The energy swing-up's target before its learnt offset: setpoint + margin."""
        return E_sp + cfg.energy_margin * self.E_top

    def _swingup(self, t, x, E, E_sp, b: _Built) -> float:
        cfg = b.cfg
        if cfg.swingup_method == "energy" and b.kind == "top":
            self._phase = "swing"
            b.energy_sw.q1f = b.sp_q1
            return b.energy_sw(t, x, E, self._swing_energy(E_sp, cfg))[0]
        if cfg.swingup_method == "lyapunov":
            self._phase = "swing"
            b.lyap.q1f = b.sp_q1
            return b.lyap(t, x, E, E_sp)[0]
        # PFL: starts from hanging at rest; otherwise settle first
        at_rest = (E < 0.01 * self.E_top and abs(math.remainder(x[0], 2 * math.pi)) < 0.15
                   and abs(x[2]) < 0.5 and abs(x[3]) < 0.5)
        if not self._swing_started:
            if at_rest:
                self._swing_started = True
                self._phase = "swing"
                b.pfl.start(t, x, b.sp_q1)
            else:
                self._phase = "settle"
                b.settle.q1f = lift_nearest(0.0, x[0])
                return b.settle(t, x, E, 0.0)[0]
        u, _ = b.pfl(t, x, E, E_sp)
        self._phase = "kick" if (b.pfl.kind == "top" and t - b.pfl.t0 < b.pfl.kick_duration) \
            else "swing"
        # a swing that has clearly failed (trajectory done long ago): settle and retry
        if t - b.pfl.t0 > 15.0 + b.pfl.kick_duration:
            self._swing_started = False
        return u

    def _excitation(self, tau: float, b: _Built) -> float:
        return b.exc_signal(tau)
