"""The controller: switching between the modes' laws, dispatch and saturation (pure; no ROS).

    ctl = PendubotController(load_plant("block1996_energy"), {"rate": 500.0})
    r = ctl.step(t, (q1, q2))          # -> StepResult; r.u in the plant's native unit

Modes (``modes.MODES``):
  idle        u = 0
  swingup     the swing-up law named by swingup_method (``laws.SWINGUP``) toward the
              setpoint; when the catch test passes the mode becomes 'balance' (auto); if
              the arm then leaves the basin it returns to 'swingup'
  balance     u = u_eq - K (x - x_sp) (+ dither); set explicitly it only holds: leaving the
              basin goes to idle
  suboptimal  the non-switching sub-optimal law, swing-up and balance in one
  excitation  identification input: step / sine / chirp
Every input is saturated at plant.u_max (native unit). The laws and what they share are
built by ``laws.build_parts`` (a live change rebuilds the parts of the changed parameter
groups); the state estimate comes from the ``Observer``.

Model adaptation (``model_adapt``; pendubot_control.adaptation): while it swings up, the
controller fits theta1..theta5 to the swing (energy method) and, when the fit differs from
the model in use, rebuilds everything model-based on it (``model``: the plant in use;
``plant``: the parameter file's, restored by reset); the jobs are ``adoption.Adoption``'s.
``offload``: None = fit and rebuild inside ``step`` (the pure simulation), or a callable
``offload(fn, *args) -> Future`` (the node runs each after a step has published).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

from pendubot_model import Integrator, energy_top, total_scalar

from . import laws, parameters
from .adoption import Adoption
from .balance import error, law
from .laws.balance import Setpoint
from .laws.base import StepContext, rebuilt, same_value
from .laws.trajectory import TRACKING_PHASES
from .modes import MODES
from .observer import Observer
from .output_feedback import rollout
from .parameters import ControllerConfig
from .scheduling import check_setpoint

# after the catch check refused, s before it runs again
ROLLOUT_RETRY = 0.02
# swing-up phases without the catch test: pfl's settle (draining to rest first) and
# trajectory's track (the TVLQR flies the trajectory to its end, where its gain is a
# balance LQR: a catch half-way would step the input) and noncollocated's rise (link 1
# coming up fast along its zero dynamics, inside the lqr region up to 1 rad off)
NO_CATCH_PHASES = ("settle", "track", "rise")
# the parameters that make the setpoint (checked when a change is asked for: ``target``)
SETPOINT_KEYS = ("target", "setpoint_q1", "setpoint_branch", "setpoint_margin")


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
    energy_target: float = math.nan  # the energy the swing-up law drives to
    t_act: float = math.nan  # when the input acts (stamps' clock): what the estimate predicts to


class _Built:
    """A configuration on a model with every part built on it (built fully before it
    replaces the old one; ``old``'s parts whose groups did not change are taken over)."""

    def __init__(self, model, cfg: ControllerConfig, old: Optional["_Built"] = None):
        self.model = model
        self.cfg = cfg
        self.parts: Dict[str, Any] = laws.build_parts(
            laws.specs(), parameters.PARAMETERS.groups(), model, cfg,
            None if old is None else (old.model, old.cfg, old.parts))
        self._derive()

    def _derive(self) -> None:
        sp = self.parts["setpoint"]
        self.sp_q1, self.sp_branch, self.kind = sp.q1, sp.branch, sp.kind
        self.x_sp, self.u_eq = sp.x, sp.u_eq
        self.sched = self.parts["design"].sched
        self.K = self.parts["design"].K
        self.switch = self.parts["catch"]
        self.Ts = 1.0 / self.cfg.rate

    def taken_over(self, old: "_Built") -> list:
        """The names of the parts that are ``old``'s own (taken over, not rebuilt)."""
        return [n for n, p in self.parts.items() if old.parts.get(n) is p]

    def relink(self, old: "_Built", names) -> None:
        """Take ``old``'s parts ``names`` (built elsewhere from a copy of ``old``, these
        parts are copies: the live ones go on with their state)."""
        for n in names:
            self.parts[n] = old.parts[n]
        self._derive()


def build_job(model, cfg: ControllerConfig, old: Optional[_Built], slew=None):
    """A configuration's build as a job for another process (``worker``): (built, the
    names of the parts taken over from ``old``, for ``_Built.relink``), or ValueError.
    ``slew`` = (q1 from, branch): the gains of the grid points from there to the new
    setpoint are designed too (``GainScheduler.prime``), so that the slew designs
    nothing in the loop."""
    nb = _Built(model, cfg, old)
    if slew is not None and slew[1] == nb.sp_branch:
        nb.sched.prime(slew[0], nb.sp_q1, nb.sp_branch)
        nb.parts["observers"].prime(nb.sched)
    return nb, ([] if old is None else nb.taken_over(old))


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
        self.adoption = Adoption(plant, _Built, lambda: self._b, self._adopt)
        self.adaptations = 0             # models adopted since reset
        self.adapted_fit = None          # adaptation.Fit of the model in use (None: nominal)
        self._entries = 0                # mode entries (StepContext.entry)
        self._mode: Optional[str] = None
        nb = _Built(plant, cfg)
        self.observer = Observer(plant, cfg, plant,
                                 parameters.PARAMETERS.groups().get("estimator", ()))
        self._install(plant, nb)
        self.adoption.configure(cfg)
        self.reset()

    def _install(self, model, nb: _Built) -> None:
        """Make ``model`` (built as ``nb``) the model in use: design, prediction, energy."""
        self.model = model
        self.E_top = energy_top(model)
        self._integ = Integrator(model.replace(u_max=math.inf))  # the catch check's model
        self._b = nb
        self.observer.set_model(model)

    # -- properties -----------------------------------------------------------------------
    @property
    def config(self) -> ControllerConfig:
        return self._b.cfg

    @property
    def built(self) -> _Built:
        """The configuration in use with its parts (``build_job``'s ``old``)."""
        return self._b

    @property
    def parts(self) -> Mapping[str, Any]:
        """The built laws and shared parts by name (laws.specs())."""
        return dict(self._b.parts)

    @property
    def adapter(self):
        """The model adaptation's ``adaptation.ModelAdapter`` (its counters, last reason)."""
        return self.adoption.adapter

    @property
    def offload(self):
        """None, or ``offload(fn, *args) -> Future`` (see the module docstring)."""
        return self.adoption.offload

    @offload.setter
    def offload(self, fn) -> None:
        self.adoption.offload = fn

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def applied_corrections(self) -> int:
        """Samples whose reported applied input corrected the input history."""
        return self.observer.applied_corrections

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
        """Forget the estimator and the laws' state and any adapted model; enter
        start_mode."""
        self.adoption.cancel()  # a fit still running is dropped when it ends
        self.adapter.reset()
        self.adaptations = 0
        self.adapted_fit = None
        if self.model is not self.plant:
            self._install(self.plant, _Built(self.plant, self._b.cfg, self._b))
        for part in self._b.parts.values():
            if isinstance(part, laws.Law):
                part.reset()
        self.observer.reset()
        self._rollout_retry = -math.inf
        self._t_last = None
        self._lead = None  # command_latency: t_act - t_now, set at each new sample
        self._cur_q1 = self._b.sp_q1  # slewing setpoint
        self._set_cur(self._b.x_sp, self._b.u_eq, self._b.K)
        self._enter(self._b.cfg.start_mode)

    def _enter(self, mode: str, auto: bool = False) -> None:
        # the record must be continuous swing-up / balance; a balance that falls back to the
        # swing-up clears it too: the fall's motion misleads the fits (docs/controller.md,
        # model adaptation)
        if mode not in ("swingup", "balance") or (
                mode == "swingup" and self._mode == "balance"):
            self.adapter.reset()
        self._mode = mode
        self._t_mode = None  # set on the next step
        self._entries += 1
        self._phase = ""
        self._auto = auto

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

    def target(self, changes: Mapping[str, Any], cfg: Optional[ControllerConfig] = None):
        """(model, configuration) that ``changes`` on ``cfg`` (default: the one in use) ask
        for, checked without building anything (names, read-only, values, the cross-checks
        and the setpoint's margin); ValueError(reason) if refused. A change's design is
        checked only when built (``build_job``)."""
        base = self._b.cfg if cfg is None else cfg
        specs = parameters.SPECS
        for k in changes:
            if k not in specs:
                raise ValueError(f"unknown parameter {k!r}")
            if specs[k].read_only and changes[k] != base[k]:
                raise ValueError(f"{k}: read-only (fixed at start-up)")
        cfg = base.replaced(changes)
        # switching the adaptation off goes back to the parameter file's plant
        model = self.model if cfg.model_adapt else self.plant
        if any(not same_value(cfg[k], base[k]) for k in SETPOINT_KEYS):
            Setpoint(model, cfg)  # ValueError(reason): uncontrollable, beyond u_max
        check = laws.SWINGUP[cfg.swingup_method].check
        if check is not None:
            check(model, cfg)  # ValueError(reason): the method cannot work here
        return model, cfg

    def needs_build(self, model, cfg: ControllerConfig) -> bool:
        """Whether installing ``cfg`` on ``model`` builds any part anew (else it is a
        matter of microseconds: ``build_job`` can run in the loop)."""
        b = self._b
        return bool(rebuilt(laws.specs(), parameters.PARAMETERS.groups(), model, cfg,
                            (b.model, b.cfg, b.parts)))

    def _prepare(self, changes: Mapping[str, Any]) -> _Built:
        return _Built(*self.target(changes), self._b)

    def slew_from(self):
        """(q1, branch) of the setpoint in use, where a slew to a new setpoint starts."""
        return self._cur_q1, self._b.sp_branch

    def update(self, changes: Mapping[str, Any]) -> None:
        """Validate ALL changes and apply them atomically, or raise ValueError(reason)
        leaving everything unchanged."""
        self.install(self._prepare(changes))

    def install(self, nb: _Built) -> None:
        """Put a configuration's build into use (``update``'s second half; the node builds
        with ``build_job`` in its worker and installs at a step boundary)."""
        old = self._b
        self.observer.configure(nb.cfg, nb.model)
        if nb.model is not self.model:
            self._install(nb.model, nb)
            self.adapted_fit = None
        self._b = nb
        self.adoption.cancel()  # built on the old configuration
        self.adoption.configure(nb.cfg)
        if nb.sp_q1 != old.sp_q1 or nb.sp_branch != old.sp_branch or nb.sched is not old.sched:
            # a new scheduler while the setpoint holds (a retuned gain) takes effect at once
            if nb.cfg.setpoint_slew <= 0 or nb.sp_branch != old.sp_branch \
                    or self._cur_q1 == nb.sp_q1:
                self._cur_q1 = nb.sp_q1
                self._set_cur(nb.x_sp, nb.u_eq, nb.K)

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
        """E of the model in use (zero hanging)."""
        return total_scalar(self.model, x)

    def step(self, t: float, q: Sequence[float], dq: Optional[Sequence[float]] = None,
             t_now: Optional[float] = None, u_applied: Optional[float] = None) -> StepResult:
        """One control step with the joint sample (t = its stamp, q[, dq]); returns the input
        to hold until the next step. ``t_now``: the time of this step on the stamps' clock
        (default t). A sample already seen (same stamp: no new joint_states since the last
        step) is not filtered again; the estimate is predicted with the model over the real
        elapsed time instead.

        ``u_applied``: the input the plant reports applying at the sample (joint_states
        effort / input_gain; None = unknown); see ``Observer``: the model-based estimate
        follows what the arm really got, not what was asked. Delay compensation
        (``delay_compensation``): the estimate at the sample time (t - measurement_delay)
        is predicted to t_now + input_delay, when this step's input acts; with
        ``command_latency`` L > 0 to max(t_now + input_delay, t + L) at a new sample, and the
        steps on it after (the fill-in, timer steps) keep that lead over t_now
        (``StepResult.t_act``: the command's act_delay is t_act - t).

        ``dq`` (measured velocities) is used only by estimator ``measured``; with another
        estimator passing it is an error (ValueError), not silently ignored. A sample with a
        non-finite position or velocity is dropped and counted (``Observer.sample``); while
        there is no estimate (none yet, or the last good sample more than max_prediction
        back) the input is 0 and x_hat nan."""
        if dq is not None and self._b.cfg.estimator != "measured":
            raise ValueError(f"dq: given, but estimator {self._b.cfg.estimator!r} estimates the "
                             "velocities from q; pass dq=None, or set estimator: measured")
        if t_now is None:
            t_now = t
        obs = self.observer
        obs.estimate_disturbance(self._mode == "balance")
        obs.set_model_error(self._model_error())
        # the output feedback at the setpoint in use (seed 002 sec. 3.1.2): the observers
        # run on it in balance, the compensator is the balance law's
        b = self._b
        od = b.sched.output_at(self._cur_q1, b.sp_branch)
        obs.linearise(b.parts["observers"].at(b.sched, self._cur_q1, b.sp_branch)
                      if self._mode == "balance" else None)
        y = (t, q[0], q[1])
        ts, new = obs.sample(t, q, dq, u_applied)
        if new and self._b.cfg.model_adapt and self._mode in ("swingup", "balance"):
            self.adoption.sample(ts, q, obs.applied(ts, u_applied), self._mode)
        b = self._b
        cfg = b.cfg
        if cfg.command_latency > 0:
            if new or self._lead is None:
                self._lead = max(cfg.input_delay, t + cfg.command_latency - t_now)
            t_act = t_now + self._lead
        else:
            t_act = t_now + cfg.input_delay
        x = obs.estimate(ts, t_act)
        known = x is not None  # else no input: the samples are non-finite (Observer.sample)
        if not known:
            x = (math.nan,) * 4
        dt = 0.0 if self._t_last is None else max(0.0, t_now - self._t_last)
        self._t_last = t_now
        self._slew(dt)
        x_sp, u_eq, K, E_sp = self._cur
        E = self._energy(x)
        t = t_now
        if self._t_mode is None:
            self._t_mode = t
        ctx = StepContext(self._t_mode, self._entries, x_sp, u_eq, K, error(x, x_sp), E, E_sp,
                          self.E_top, obs.shoulder_disturbance(x), y, od)
        u = self._dispatch(t, x, ctx, b) if known else math.nan
        m = self.plant.u_max
        us = m if u > m else (-m if u < -m else u)
        if not math.isfinite(us):
            us = 0.0
        obs.push(t_act, us)
        E_target = b.parts[cfg.swingup_method].energy_target(ctx)
        return StepResult(u=us, u_unsat=u, saturated=us != u, mode=self._mode, x_hat=x,
                          x_setpoint=tuple(x_sp), u_eq=u_eq, energy=E, energy_setpoint=E_sp,
                          phase=self._phase if self._mode == "swingup" else "",
                          energy_target=E_target, t_act=t_act)

    def _model_error(self) -> float:
        """The estimator's relative model error for this step: trajectory_model_error while
        the trajectory law tracks (its phase in the last step), adapted_model_error in
        balance on an adopted model, else kalman_model_error."""
        cfg = self._b.cfg
        if self._mode == "swingup" and self._phase in TRACKING_PHASES \
                and math.isfinite(cfg.trajectory_model_error):
            return cfg.trajectory_model_error
        if self._mode == "balance" and self.adaptations \
                and math.isfinite(cfg.adapted_model_error):
            return cfg.adapted_model_error
        return cfg.kalman_model_error

    def _switch(self, mode: str, t: float, ctx: StepContext, auto: bool = False) -> None:
        """Enter ``mode`` within a step (its law runs in this step)."""
        self._enter(mode, auto)
        self._t_mode = ctx.t_mode = t
        ctx.entry = self._entries

    def _dispatch(self, t: float, x, ctx: StepContext, b: _Built) -> float:
        """The switching between the modes and the call of the mode's law."""
        mode = self._mode
        e = ctx.e
        u = 0.0
        if mode == "swingup":
            if self._phase not in NO_CATCH_PHASES and b.switch.can_catch(e, law(ctx.u_eq, ctx.K, e)) \
                    and self._rollout_ok(t, x, ctx, b):
                self._switch("balance", t, ctx, auto=True)
                mode = "balance"
            else:
                u = self._swingup(t, x, ctx, b)
        if mode == "balance":
            if not b.switch.has_fallen(e):
                return b.parts["balance"](t, x, ctx)
            if self._auto:
                self._switch("swingup", t, ctx)
                return self._swingup(t, x, ctx, b)
            self._enter("idle")
            return 0.0
        if mode in laws.MODE_LAWS:
            u = b.parts[mode](t, x, ctx)
        return u

    def _swingup(self, t: float, x, ctx: StepContext, b: _Built) -> float:
        swing = b.parts[b.cfg.swingup_method]
        u = swing(t, x, ctx)
        self._phase = swing.phase
        return u

    def _rollout_ok(self, t: float, x, ctx: StepContext, b: _Built) -> bool:
        """The catch check (catch_rollout), at most once per ROLLOUT_RETRY s after a refusal:
        a pass through the catch region would otherwise run the ~1 ms simulation on every
        step, and at real-time priority that starves the rest of the graph."""
        horizon = b.cfg.catch_rollout
        if horizon <= 0.0:
            return True
        if t < self._rollout_retry:
            return False
        comp = ctx.output.compensator if ctx.output is not None else None
        if b.switch.holds(self._integ, x, ctx.x_sp, ctx.u_eq, ctx.K, self.model.u_max,
                          b.Ts if comp is None else comp.Ts, horizon,
                          control=None if comp is None else rollout(comp)):
            return True
        self._rollout_retry = t + ROLLOUT_RETRY
        return False

    # -- model adaptation -------------------------------------------------------------------
    def _adopt(self, fit, old: _Built, nb: _Built) -> None:
        """Install ``nb``, built on an adopted fit; the laws go on with the swing."""
        for name, part in nb.parts.items():
            prev = old.parts.get(name)
            if prev is not part and isinstance(part, laws.Law):
                part.carry(prev)
        self._install(nb.model, nb)
        self.adaptations += 1
        self.adapted_fit = fit
        if self._cur_q1 == nb.sp_q1:
            self._set_cur(nb.x_sp, nb.u_eq, nb.K)
        else:
            x, ue = check_setpoint(self.model, self._cur_q1, nb.sp_branch, 0.0)
            self._set_cur(x, ue, nb.sched.gain(self._cur_q1, nb.sp_branch))
