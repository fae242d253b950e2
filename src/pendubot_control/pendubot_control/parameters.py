"""The controller's parameter table: ONE list, the single source for the pure config
validation (``ControllerConfig``) and for the node's ROS ParameterDescriptors.

Every key of ``ControllerConfig`` is exactly a parameter name of the controller node.
Units: angles rad, rates Hz, inputs in the plant's NATIVE input unit (volts for the thesis
rigs, N*m otherwise; the node converts with plant.input_gain at the ROS edge).
``nan`` for a double means "automatic" where the description says so.

Pure Python: no rclpy.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Tuple

MODES = ("idle", "swingup", "balance", "suboptimal", "excitation")
DESIGN_METHODS = ("dlqr", "lqrd", "lqr", "place", "acker")


@dataclass(frozen=True)
class ParamSpec:
    """One parameter. type: 'double' | 'integer' | 'string' | 'bool' | 'double_array'.

    range: (min, max, step) for numbers (step 0 = continuous; for arrays applied to every
    element); choices: allowed strings; length: allowed array lengths; read_only: cannot
    change after start-up; validator(value) -> None or raises ValueError(reason).
    """

    name: str
    default: Any
    type: str
    description: str
    range: Optional[Tuple[float, float, float]] = None
    choices: Optional[Tuple[str, ...]] = None
    length: Optional[Tuple[int, ...]] = None
    read_only: bool = False
    nan_ok: bool = False
    validator: Optional[Callable[[Any], None]] = None


def _P(*a, **k) -> ParamSpec:
    return ParamSpec(*a, **k)


_INF = float("inf")
PI = math.pi

PARAMETERS: Tuple[ParamSpec, ...] = (
    # --- plant and loop -------------------------------------------------------------------
    _P("plant", "block1996_energy", "string",
       "plant parameter set (config/plants/<name>.yaml); fixed at start-up", read_only=True),
    _P("rate", 500.0, "double",
       "control rate, Hz (200, 500, 1250 tested); changing it live re-creates the timer and "
       "redesigns the discrete gains", range=(20.0, 2000.0, 0.0)),
    _P("trigger", "sample", "string",
       "when a step runs: sample = on each new joint sample (decimated to rate), timer = "
       "free-running timer at rate (pendubot_control.trigger)", choices=("sample", "timer")),
    _P("fill_in", True, "bool",
       "trigger sample, samples slower than rate: plan the steps of the rest of the sample "
       "period (at 1 / rate, on the held sample predicted to each step) and send them with "
       "the sample's command (effort_next), one message per sample; false = one input per "
       "sample"),
    _P("state_rate", 25.0, "double",
       "controller/state rate, Hz (decimated on the step stamps; a mode or setpoint change "
       "is published at once); 0 = every step", range=(0.0, 2000.0, 0.0)),
    _P("start_mode", "swingup", "string", "mode entered at start-up and on reset",
       choices=MODES),
    _P("target", "top", "string",
       "swing-up target equilibrium: top (pi, 0) or mid (0, pi); also the setpoint while "
       "setpoint_q1 is nan", choices=("top", "mid")),
    _P("setpoint_q1", float("nan"), "double",
       "balance setpoint shoulder angle, rad, on branch setpoint_branch; nan = the target's "
       "equilibrium. Kept in sync with the controller/set_setpoint service",
       range=(-2 * PI, 2 * PI, 0.0), nan_ok=True),
    _P("setpoint_branch", "up", "string",
       "branch of the setpoint: up (q1 + q2 = pi) or down (q1 + q2 = 0)", choices=("up", "down")),
    _P("setpoint_margin", 0.35, "double",
       "refuse setpoints whose q2 is within this many rad of +-pi/2 (uncontrollable)",
       range=(0.01, 1.0, 0.0)),
    _P("setpoint_slew", 0.0, "double",
       "rad/s the balance setpoint moves toward a new one (0 = step, as the thesis)",
       range=(0.0, 10.0, 0.0)),
    # --- velocity estimation -------------------------------------------------------------
    _P("estimator", "kalman", "string",
       "velocity estimate from positions: fd3 (thesis 7.1-7.2), kalman (model-aided Kalman "
       "filter), measured (use joint_states velocity when present, else kalman)",
       choices=("fd3", "kalman", "measured")),
    _P("kalman_accel_noise", 10.0, "double",
       "Kalman filter process noise: std of unmodelled acceleration, rad/s^2 (10: the balance "
       "input chatter from encoder quantisation drops ~4x against 50)",
       range=(0.01, 1e5, 0.0)),
    _P("kalman_use_model", True, "bool",
       "Kalman prediction integrates the model with the inputs applied between samples"),
    _P("velocity_noise", 0.0, "double",
       "estimator measured: std of the measured velocities, rad/s; 0 = use them as measured, "
       "> 0 = fuse them with the positions in the Kalman filter at that variance",
       range=(0.0, 100.0, 0.0)),
    _P("delay_compensation", True, "bool",
       "predict the estimate with the nominal model and the applied-input history from the "
       "sample time (stamp - measurement_delay) to the time the input acts (step time + "
       "input_delay); also covers steps without a new sample"),
    _P("measurement_delay", 0.0, "double",
       "known delay of the measurement not shown by its stamp, s (the sample with stamp t "
       "was taken at t - measurement_delay)", range=(0.0, 0.5, 0.0)),
    _P("input_delay", 0.002, "double",
       "expected time from a control step to its input acting on the plant, s (transport + "
       "the plant's next step: about 1-3 ms in the ROS graph)", range=(0.0, 0.5, 0.0)),
    _P("max_prediction", 0.1, "double",
       "longest prediction horizon of the delay compensation, s (a stale stamp beyond it is "
       "not extrapolated further)", range=(0.0, 1.0, 0.0)),
    _P("prediction_step", 0.002, "double",
       "RK4 step of the delay-compensation prediction, s", range=(1e-5, 0.05, 0.0)),
    # --- model adaptation ----------------------------------------------------------------
    _P("model_adapt", True, "bool",
       "re-identify theta1..theta5 from the swing-up (energy method, thesis 4.2) and, when "
       "the fit moves some theta_i by more than model_adapt_threshold and more than 3 "
       "standard errors, and predicts the recorded motion better than the model in use, "
       "redesign everything model-based on it (balance gain, catch region, prediction, "
       "swing-up energy); reset goes back to the parameter file's plant "
       "(pendubot_control.adaptation). false: the design stays the parameter file's (a "
       "course, comparable runs)"),
    _P("model_adapt_after", 1.0, "double",
       "model adaptation: s of swing-up before the first fit (the record must hold some "
       "swings)", range=(0.2, 10.0, 0.0)),
    _P("model_adapt_period", 1.0, "double",
       "model adaptation: s between later fits during the same swing-up (each on up to the "
       "last 5 s)", range=(0.1, 10.0, 0.0)),
    _P("model_adapt_threshold", 0.05, "double",
       "model adaptation: adopt a fit only if some theta_i differs from the model in use by "
       "more than this fraction and by more than 3 standard errors of the fit, and the fit "
       "predicts the record's positions better (a rig that is its parameter file keeps the "
       "nominal design)",
       range=(0.0, 1.0, 0.0)),
    _P("model_adapt_bound", 0.5, "double",
       "model adaptation: refuse a fit with some theta_i outside [1/(1+b), 1+b] x the "
       "parameter file's value", range=(0.05, 4.0, 0.0)),
    # --- swing-up ------------------------------------------------------------------------
    _P("swingup_method", "energy", "string",
       "pfl: collocated PFL + trajectory (thesis ch. 5); energy: PFL with an energy-pumping "
       "outer loop (Spong-style; toward mid: the thesis mid trajectory + energy term); "
       "lyapunov: Fantoni-Lozano-Spong 2000 energy law (experimental)",
       choices=("pfl", "energy", "lyapunov")),
    _P("pfl_top_kp", 150.0, "double", "PFL outer-loop Kp toward top (thesis 150)",
       range=(0.0, 1e4, 0.0)),
    _P("pfl_top_kd", 21.7, "double", "PFL outer-loop Kd toward top (thesis 21.7)",
       range=(0.0, 1e3, 0.0)),
    _P("pfl_mid_kp", 32.0, "double", "PFL outer-loop Kp toward mid (thesis 32)",
       range=(0.0, 1e4, 0.0)),
    _P("pfl_mid_kd", 4.85, "double", "PFL outer-loop Kd toward mid (thesis 4.85)",
       range=(0.0, 1e3, 0.0)),
    _P("pfl_mid_amplitude", 1.4, "double", "mid trajectory q1d = A sin(w t), rad (thesis 1.4)",
       range=(0.0, 3.0, 0.0)),
    _P("pfl_mid_frequency", 5.0, "double", "mid trajectory w, rad/s (thesis 5)",
       range=(0.1, 50.0, 0.0)),
    _P("kick_duration", 0.0, "double",
       "open-loop negative kick before the top step trajectory, s (0 = none)",
       range=(0.0, 1.0, 0.0)),
    _P("kick_amplitude", 0.0, "double",
       "kick input magnitude, plant unit (applied as -kick_amplitude)", range=(0.0, 1e3, 0.0)),
    _P("pfl_energy_ke", 0.0, "double",
       "PFL: energy-regulating term ke (E_sp - E)/E_top * dq1 added to the outer loop "
       "(0 = the thesis law exactly)", range=(0.0, 1e4, 0.0)),
    _P("energy_kp", 60.0, "double", "energy swing-up: PD Kp on q1 - q1d", range=(0.0, 1e4, 0.0)),
    _P("energy_kd", 8.0, "double", "energy swing-up: PD Kd on dq1", range=(0.0, 1e3, 0.0)),
    _P("energy_ke", 0.0, "double",
       "energy swing-up: pumping gain on (E_sp - E) dq1 with E normalised by E_sp (Spong's "
       "term; it stalls once the PD holds link 1, so the default pumps with energy_pump)",
       range=(0.0, 1e4, 0.0)),
    _P("energy_margin", 0.01, "double",
       "energy swing-up toward top: pump to E_sp + energy_margin * E_top (> 0: link 2 goes "
       "over the top slowly instead of creeping toward it, so it passes through the catch "
       "region every revolution even with a model error in E)", range=(-0.5, 1.0, 0.0)),
    _P("energy_pump", 200.0, "double",
       "energy swing-up: link-2 pump gain, rad/s^2 per unit (E_sp - E) / E_top: adds "
       "-energy_pump (E_sp - E) / E_top sat(cos q2 (dq1 + dq2) / energy_pump_velocity) to "
       "q1'' (moves the elbow against link 2's swing, like a pendulum with a driven pivot, "
       "so energy enters even while the PD holds link 1 still; 0 = off)",
       range=(0.0, 1e4, 0.0)),
    _P("energy_mid_pump", 150.0, "double",
       "toward mid (swingup_method energy): once the PFL mid trajectory is over, the same "
       "driven-pivot pump on link 2's OWN energy, rad/s^2 per unit (E2_sp - E2) / E2_sp "
       "with E2 = theta2 (dq1 + dq2)^2 / 2 + g theta5 (1 - cos(q1 + q2)) and E2_sp = "
       "2 g theta5 (link 2 upright): a missed first pass is pumped up again while the PD "
       "holds link 1 down (0 = off: the thesis shot and its energy term only)",
       range=(0.0, 1e4, 0.0)),
    _P("energy_pump_velocity", 1.0, "double",
       "energy swing-up: link-2 absolute velocity, rad/s, at which the pump term saturates",
       range=(0.01, 100.0, 0.0)),
    _P("energy_brake", 0.5, "double",
       "energy swing-up: above E_sp + energy_brake * E_top the input is -u_max sat(dq1 / 2 rad/s) "
       "(removes energy whatever the model error; until E is under half that band again). "
       "Guards against the pump spinning link 1 up when the model is off (0 = off)",
       range=(0.0, 10.0, 0.0)),
    _P("energy_adapt", 1.0, "double",
       "energy swing-up: gain of the energy-target adaptation (raise the target by the "
       "potential link 2 misses at an apex short of upright, lower it by the kinetic energy "
       "of an uncaught pass above the margin's; within +-0.3 E_top; 0 = off, the model's "
       "energy only)", range=(0.0, 2.0, 0.0)),
    _P("energy_stall_boost", 1.0, "double",
       "energy swing-up and mid pump: once the pumped energy, > 3 % of its scale (E_top; "
       "2 g theta5 while link 1 is held) below its target (2 % above), has come no 1 % closer "
       "for 1 s, the pump gain grows by this x its "
       "value per s (at most 10 x; back at twice the rate once within 1.5 % below / 1 % "
       "above; 0 = off)", range=(0.0, 20.0, 0.0)),
    # --- switching -----------------------------------------------------------------------
    _P("catch_window", "lqr", "string",
       "swing-up -> balance test: lqr (cost-to-go e'Pe of the sampled balance loop below the "
       "level set where the law stays unsaturated and |angle errors| < catch_angle, times "
       "catch_level), thesis (|q1e|<0.10, |q2e|<0.20 rad, ch. 7), kourtikakis (0.35, 0.45), "
       "custom (catch_q1, catch_q2)", choices=("lqr", "thesis", "kourtikakis", "custom")),
    _P("catch_level", 6.0, "double",
       "lqr catch: multiple of that level set used (> 1 reaches past the guaranteed "
       "region; the |u| < catch_u_fraction u_max test still applies)", range=(0.0, 100.0, 0.0)),
    _P("catch_angle", 0.6, "double",
       "lqr catch: angle-error bound of the level set, rad (also the weight 1/angle^2)",
       range=(0.01, 1.5, 0.0)),
    _P("catch_velocity", 3.0, "double",
       "lqr catch: velocity weight 1/velocity^2 of the cost-to-go, rad/s",
       range=(0.01, 100.0, 0.0)),
    _P("catch_window_mid", "kourtikakis", "string",
       "catch test used when the setpoint is on the mid side (the PFL mid trajectory arrives "
       "with more residual motion than the thesis window admits)",
       choices=("lqr", "thesis", "kourtikakis", "custom")),
    _P("catch_q1", 0.10, "double", "custom window |q1 - q1_sp| bound, rad", range=(0.0, 3.2, 0.0)),
    _P("catch_q2", 0.20, "double", "custom window |q2 - q2_sp| bound, rad", range=(0.0, 3.2, 0.0)),
    _P("catch_rollout", 0.4, "double",
       "catch check, s (0 = off): when the catch test passes, the balance law is simulated "
       "that long on the nominal model (saturated, sampled at rate) from the estimate; the "
       "catch is taken only if the arm stays within fall_q1/fall_q2 and ends inside the "
       "catch region (lqr: the unscaled level set; windows: the window)",
       range=(0.0, 2.0, 0.0)),
    _P("catch_u_fraction", 0.9, "double",
       "catch only while |u_balance| < this * u_max (thesis 9 of 10 V)", range=(0.0, 10.0, 0.0)),
    _P("fall_q1", 1.0, "double",
       "balance -> swing-up when |q1 - q1_sp| exceeds this, rad (seed 001 motor-off 1 rad)",
       range=(0.05, 6.3, 0.0)),
    _P("fall_q2", 1.0, "double", "balance -> swing-up when |q2 - q2_sp| exceeds this, rad",
       range=(0.05, 6.3, 0.0)),
    _P("dither_amplitude", 0.0, "double",
       "dither added in balance, plant unit (thesis 0.25 V; 0 = off)", range=(0.0, 1e3, 0.0)),
    _P("dither_frequency", 40.0, "double", "dither angular frequency, rad/s (thesis 40)",
       range=(0.0, 1e4, 0.0)),
    # --- balance -------------------------------------------------------------------------
    _P("balance_method", "lqrd", "string",
       "gain design: lqrd (thesis, continuous cost sampled), dlqr, lqr, place, acker",
       choices=DESIGN_METHODS),
    _P("balance_Q", [1.0, 1.0, 0.5, 0.0], "double_array",
       "LQR state weights, project order [q1, q2, dq1, dq2]: the thesis's diag(1,0,1,0) "
       "reordered ([1, 1, 0, 0]) plus 0.5 on dq1, which damps link 1's swing under mid "
       "(docs/controller.md 'Balance weights')",
       length=(4,), range=(0.0, 1e6, 0.0)),
    _P("balance_R", float("nan"), "double",
       "LQR input weight; nan = automatic: the thesis's R = 1 (V^-2, Block's rig) scaled by "
       "(5.1724 V / (g0 (theta4 + theta5)))^2, i.e. the same weight relative to each rig's "
       "gravity torque (1.0 on block1996_*)", range=(1e-9, 1e9, 0.0), nan_ok=True),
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
    # --- sub-optimal law -----------------------------------------------------------------
    _P("suboptimal_Q", [8.0, 11.5, 5.0, 5.0], "double_array",
       "sub-optimal law Riccati weights, project order (seed 003 simulation values)",
       length=(4,), range=(0.0, 1e6, 0.0)),
    _P("suboptimal_R", 2.5, "double", "sub-optimal law input weight r11", range=(1e-9, 1e9, 0.0)),
    _P("suboptimal_kE", 49.8, "double", "sub-optimal law energy gain kE", range=(0.0, 1e6, 0.0)),
    # --- excitation ----------------------------------------------------------------------
    _P("excitation_type", "step", "string",
       "step (thesis v = 2.5 V), sine (0.5 sin 7.7t), chirp (f0 -> f1 linear)",
       choices=("step", "sine", "chirp")),
    _P("excitation_amplitude", float("nan"), "double",
       "plant unit; nan = excitation.thesis_amplitude: the thesis's 2.5 V (step) / 0.5 V "
       "(sine, chirp) scaled by the rig's gravity torque theta4 g0", range=(0.0, 1e3, 0.0), nan_ok=True),
    _P("excitation_frequency", 7.7, "double", "sine angular frequency, rad/s (thesis 7.7)",
       range=(0.0, 1e4, 0.0)),
    _P("chirp_f0", 0.2, "double", "chirp start frequency, Hz", range=(0.0, 500.0, 0.0)),
    _P("chirp_f1", 5.0, "double", "chirp end frequency, Hz", range=(0.0, 500.0, 0.0)),
    _P("chirp_duration", 20.0, "double", "chirp sweep duration, s (then repeats)",
       range=(0.1, 3600.0, 0.0)),
)

SPECS: Dict[str, ParamSpec] = {p.name: p for p in PARAMETERS}


def defaults() -> Dict[str, Any]:
    return {p.name: (list(p.default) if isinstance(p.default, list) else p.default)
            for p in PARAMETERS}


def _check_number(spec: ParamSpec, v: float, what: str) -> None:
    if math.isnan(v):
        if spec.nan_ok:
            return
        raise ValueError(f"{what}: nan not allowed")
    if spec.range is not None:
        lo, hi, _ = spec.range
        if not lo <= v <= hi:
            raise ValueError(f"{what}: {v} outside [{lo}, {hi}]")


def coerce(name: str, value: Any) -> Any:
    """Check one value against its spec; return it normalised (float, list of floats ...).
    Raises ValueError(reason)."""
    spec = SPECS.get(name)
    if spec is None:
        raise ValueError(f"unknown parameter {name!r}")
    t = spec.type
    if t == "double":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name}: expected a number, got {value!r}")
        value = float(value)
        _check_number(spec, value, name)
    elif t == "integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{name}: expected an integer, got {value!r}")
        _check_number(spec, float(value), name)
    elif t == "bool":
        if not isinstance(value, bool):
            raise ValueError(f"{name}: expected true/false, got {value!r}")
    elif t == "string":
        if not isinstance(value, str):
            raise ValueError(f"{name}: expected a string, got {value!r}")
        if spec.choices is not None and value not in spec.choices:
            raise ValueError(f"{name}: must be one of {', '.join(spec.choices)}; got {value!r}")
    elif t == "double_array":
        try:
            value = [float(v) for v in value]
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a list of numbers, got {value!r}") from None
        if spec.length is not None and len(value) not in spec.length:
            want = " or ".join(str(n) for n in spec.length)
            raise ValueError(f"{name}: need {want} values, got {len(value)}")
        for i, v in enumerate(value):
            _check_number(spec, v, f"{name}[{i}]")
    else:  # pragma: no cover
        raise AssertionError(t)
    if spec.validator is not None:
        spec.validator(value)
    return value


class ControllerConfig:
    """Validated flat configuration; keys exactly the node's parameter names.

    ``ControllerConfig(d)`` fills defaults for missing keys and raises ValueError for an
    unknown key or a bad value. Attribute access: ``cfg.rate``; ``cfg.as_dict()``;
    ``cfg.replaced(changes)`` returns a new validated config (self unchanged).
    """

    __slots__ = ("_v",)

    def __init__(self, values: Optional[Mapping[str, Any]] = None):
        v = defaults()
        for k, val in (values or {}).items():
            v[k] = coerce(k, val)
        _cross_check(v)
        object.__setattr__(self, "_v", v)

    def __getattr__(self, name: str) -> Any:
        try:
            return self._v[name]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):
        raise AttributeError("ControllerConfig is immutable; use replaced()")

    def __getitem__(self, name: str) -> Any:
        return self._v[name]

    def as_dict(self) -> Dict[str, Any]:
        return {k: (list(v) if isinstance(v, list) else v) for k, v in self._v.items()}

    def replaced(self, changes: Mapping[str, Any]) -> "ControllerConfig":
        d = self.as_dict()
        d.update(changes)
        return ControllerConfig(d)

    def __repr__(self) -> str:
        return f"ControllerConfig({self._v!r})"

    @classmethod
    def for_plant(cls, name: str, values: Optional[Mapping[str, Any]] = None
                  ) -> "ControllerConfig":
        """The node's configuration for plant ``name`` as ``pendubot up`` runs it: the defaults,
        then the per-plant overlay config/controller/<name>.yaml (if any; the same file the
        node gets as a second --params-file), then ``values``."""
        d = dict(overlay(name))
        d.update(values or {})
        d["plant"] = name
        return cls(d)


def overlay_path(name: str):
    """config/controller/<name>.yaml (installed share dir first, then the source tree), or
    None when the plant has no overlay."""
    from pathlib import Path

    cands = []
    try:
        from pendubot_model.params import config_dir

        cands.append(config_dir() / "controller" / f"{name}.yaml")
    except Exception:
        pass
    for parent in Path(__file__).resolve().parents:
        if (parent / "config" / "plants").is_dir():
            cands.append(parent / "config" / "controller" / f"{name}.yaml")
            break
    for c in cands:
        if c.is_file():
            return c
    return None


def overlay(name: str) -> Dict[str, Any]:
    """The ros__parameters of the per-plant overlay (``{}`` when there is none)."""
    import yaml

    path = overlay_path(name)
    if path is None:
        return {}
    with open(path) as fh:
        data = yaml.safe_load(fh) or {}
    params = dict(data.get("controller", {}).get("ros__parameters", {}))
    for k in params:
        if k not in SPECS:
            raise ValueError(f"{path}: unknown parameter {k!r}")
    return params


def _cross_check(v: Dict[str, Any]) -> None:
    im = v["balance_poles_imag"]
    re = v["balance_poles_real"]
    poles = sorted((a, b) for a, b in zip(re, im) if b != 0)
    conj = sorted((a, -b) for a, b in zip(re, im) if b != 0)
    if poles != conj:
        raise ValueError("balance_poles_imag: complex poles must come in conjugate pairs")
    if v["chirp_f1"] < v["chirp_f0"]:
        raise ValueError("chirp_f1: must be >= chirp_f0")


# ---------------------------------------------------------------------------------------
# documentation
# ---------------------------------------------------------------------------------------
def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return str(v)


def markdown_table() -> str:
    """The parameter table as Markdown (docs/parameters.md, section "controller")."""
    rows = ["| name | type | default | allowed | description |", "|---|---|---|---|---|"]
    for p in PARAMETERS:
        allowed = []
        if p.choices:
            allowed.append(" \\| ".join(p.choices))
        if p.range:
            allowed.append(f"[{_fmt(float(p.range[0]))}, {_fmt(float(p.range[1]))}]")
        if p.length:
            allowed.append("length " + " or ".join(str(n) for n in p.length))
        if p.nan_ok:
            allowed.append("nan")
        if p.read_only:
            allowed.append("read-only")
        rows.append(f"| `{p.name}` | {p.type} | `{_fmt(p.default)}` | {'; '.join(allowed)} | "
                    f"{p.description} |")
    return "\n".join(rows) + "\n"


def yaml_defaults(node_name: str = "controller") -> str:
    """config/controller.yaml text with every default."""
    lines = [f"{node_name}:", "  ros__parameters:"]
    for p in PARAMETERS:
        d = p.default
        if isinstance(d, float) and math.isnan(d):
            s = ".nan"
        elif isinstance(d, str):
            s = f"'{d}'"
        else:
            s = _fmt(d)
            if isinstance(d, list) and not d:
                s = "[]"
        lines.append(f"    {p.name}: {s}")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    """``python -m pendubot_control.parameters [table|yaml]``: print the docs table or the
    defaults YAML (docs/parameters.md section "controller", config/controller.yaml)."""
    import sys

    what = (argv if argv is not None else sys.argv[1:]) or ["table"]
    print(markdown_table() if what[0] == "table" else yaml_defaults(), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
