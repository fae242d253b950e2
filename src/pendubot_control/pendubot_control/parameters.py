"""The controller's parameter table, the one source of the pure configuration check
(``ControllerConfig``), the node's descriptors, docs/controller.md's table and
config/controller.yaml (``pendubot_model.paramspec``; the node declares it with
``pendubot_common.params``, whose command line prints the table and the YAML:
``python -m pendubot_common.params yaml pendubot_control.parameters:PARAMETERS``).

Every key of ``ControllerConfig`` is a parameter name of the controller node. Each
parameter has a group (``ParamSpec.group``): the table holds the groups of the controller
itself (loop, setpoint, estimator, prediction, adaptation, swingup, catch) and those of the
registered laws (``pendubot_control.laws``), in this order; a live change rebuilds the
parts built from the changed groups. Units: angles rad, rates Hz, inputs in the plant's
NATIVE input unit (volts for the thesis rigs, N*m otherwise; the node converts with
plant.input_gain at the ROS edge). ``nan`` for a double means "automatic" where the
description says so.

Pure Python: no rclpy.
"""
from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Dict, Mapping, Optional

from pendubot_model.integrate import backend_parameter
from pendubot_model.paramspec import ParamSpec, ParamTable, coerce, node_section

from . import laws
from .modes import MODES

PI = math.pi


def _group(name: str):
    def make(*a, **k) -> ParamSpec:
        return ParamSpec(*a, group=name, **k)
    return make


# one maker per group of the controller's own parameters
_L, _R, _S = _group("loop"), _group("rate"), _group("setpoint")
_E, _D, _A = _group("estimator"), _group("prediction"), _group("adaptation")
_W, _C = _group("swingup"), _group("catch")


# the controller's own groups before the laws' (the swing-up selector last) ...
CORE = (
    _L("plant", "block1996_energy", "string",
       "plant parameter set (config/plants/<name>.yaml); fixed at start-up", read_only=True),
    _R("rate", 500.0, "double",
       "control rate, Hz (200, 500, 1250 tested); changing it live re-creates the timer and "
       "redesigns the discrete gains", range=(20.0, 2000.0, 0.0)),
    backend_parameter(group="loop"),
    _L("trigger", "sample", "string",
       "when a step runs: sample = on each new joint sample (decimated to rate), timer = "
       "free-running timer at rate (pendubot_control.trigger)", choices=("sample", "timer")),
    _L("fill_in", True, "bool",
       "trigger sample, samples slower than rate: plan the steps of the rest of the sample "
       "period (at 1 / rate, on the held sample predicted to each step) and send them with "
       "the sample's command (effort_next), one message per sample; false = one input per "
       "sample"),
    _L("state_rate", 25.0, "double",
       "controller/state rate, Hz (decimated on the step stamps; a mode or setpoint change "
       "is published at once); 0 = every step", range=(0.0, 2000.0, 0.0)),
    _L("start_mode", "swingup", "string", "mode entered at start-up and on reset",
       choices=MODES),
    _S("target", "top", "string",
       "swing-up target equilibrium: top (pi, 0) or mid (0, pi); also the setpoint while "
       "setpoint_q1 is nan", choices=("top", "mid")),
    _S("setpoint_q1", float("nan"), "double",
       "balance setpoint shoulder angle, rad, on branch setpoint_branch; nan = the target's "
       "equilibrium. Kept in sync with the controller/set_setpoint service",
       range=(-2 * PI, 2 * PI, 0.0), nan_ok=True),
    _S("setpoint_branch", "up", "string",
       "branch of the setpoint: up (q1 + q2 = pi) or down (q1 + q2 = 0)", choices=("up", "down")),
    _S("setpoint_margin", 0.35, "double",
       "refuse setpoints whose q2 is within this many rad of +-pi/2 (uncontrollable)",
       range=(0.01, 1.0, 0.0)),
    _S("setpoint_slew", 0.0, "double",
       "rad/s the balance setpoint moves toward a new one (0 = step, as the thesis)",
       range=(0.0, 10.0, 0.0)),
    _E("estimator", "kalman", "string",
       "velocity estimate from positions: fd3 (thesis 7.1-7.2), kalman (model-aided Kalman "
       "filter), measured (use joint_states velocity when present, else kalman); luenberger "
       "/ reduced: seed 002's full-order / reduced-order (velocities only) observer in "
       "balance, placed at the setpoint (observer_pole_factor), the Kalman filter in the "
       "swing-up (docs/controller.md 'Output feedback')",
       choices=("fd3", "kalman", "measured", "luenberger", "reduced")),
    _E("kalman_accel_noise", 1.0, "double",
       "Kalman filter process noise floor: std of the acceleration the model misses at rest, "
       "rad/s^2 (with kalman_model_error 0.3 the balance input's roughness std(du) drops "
       "3.7-6x against 10 alone; docs/controller.md 'Estimator')",
       range=(0.01, 1e5, 0.0)),
    _E("kalman_model_error", 0.3, "double",
       "Kalman filter: relative model error; the process noise's acceleration std per joint "
       "is sqrt(kalman_accel_noise^2 + (kalman_model_error a)^2) with a the model's predicted "
       "acceleration over the sample interval (0 = kalman_accel_noise alone)",
       range=(0.0, 10.0, 0.0)),
    _E("kalman_bias_noise", 0.0, "double",
       "Kalman filter: std of the random walk of a per-joint acceleration bias (the "
       "acceleration the model misses: friction, a torque offset), rad/s^2 per sqrt(s); "
       "0 = no bias state. Its torque D(q) bias is the shoulder disturbance that "
       "disturbance_compensation cancels in balance", range=(0.0, 1e4, 0.0)),
    _E("kalman_use_model", True, "bool",
       "Kalman prediction integrates the model with the inputs applied between samples"),
    _E("velocity_noise", 0.0, "double",
       "estimator measured: std of the measured velocities, rad/s; 0 = use them as measured, "
       "> 0 = fuse them with the positions in the Kalman filter at that variance",
       range=(0.0, 100.0, 0.0)),
    _D("delay_compensation", True, "bool",
       "predict the estimate with the nominal model and the applied-input history from the "
       "sample time (stamp - measurement_delay) to the time the input acts (step time + "
       "input_delay); also covers steps without a new sample"),
    _D("measurement_delay", 0.0, "double",
       "known delay of the measurement not shown by its stamp, s (the sample with stamp t "
       "was taken at t - measurement_delay)", range=(0.0, 0.5, 0.0)),
    _D("input_delay", 0.002, "double",
       "expected time from a control step to its input acting on the plant, s (transport + "
       "the plant's next step: about 1-3 ms in the ROS graph)", range=(0.0, 0.5, 0.0)),
    _D("command_latency", 0.0, "double",
       "fixed time from a sample's stamp to the input answering it acting, s: each command "
       "carries act_delay and the plant holds it until stamp + command_latency (on arrival "
       "when later), and the delay compensation predicts to then; the transport's and the "
       "scheduling's jitter leave the loop at the price of the latency (docs/controller.md "
       "'Timed commands'); 0 = on arrival (step time + input_delay)", range=(0.0, 0.05, 0.0)),
    _D("max_prediction", 0.1, "double",
       "longest prediction horizon of the delay compensation, s (a stale stamp beyond it is "
       "not extrapolated further)", range=(0.0, 1.0, 0.0)),
    _D("prediction_step", 0.002, "double",
       "RK4 step of the delay-compensation prediction, s", range=(1e-5, 0.05, 0.0)),
    _A("model_adapt", True, "bool",
       "re-identify theta1..theta5 from the swing-up (energy method, thesis 4.2) and, when "
       "the fit moves some theta_i by more than model_adapt_threshold and more than 3 "
       "standard errors, and predicts the recorded motion better than the model in use, "
       "redesign everything model-based on it (balance gain, catch region, prediction, "
       "swing-up energy); reset goes back to the parameter file's plant "
       "(pendubot_control.adaptation). false: the design stays the parameter file's (a "
       "course, comparable runs)"),
    _A("model_adapt_after", 1.0, "double",
       "model adaptation: s of swing-up before the first fit (the record must hold some "
       "swings)", range=(0.2, 10.0, 0.0)),
    _A("model_adapt_period", 1.0, "double",
       "model adaptation: s between later fits during the same swing-up (each on up to the "
       "last 5 s)", range=(0.1, 10.0, 0.0)),
    _A("model_adapt_threshold", 0.05, "double",
       "model adaptation: adopt a fit only if some theta_i differs from the model in use by "
       "more than this fraction and by more than 3 standard errors of the fit, and the fit "
       "predicts the record's positions better (a rig that is its parameter file keeps the "
       "nominal design)",
       range=(0.0, 1.0, 0.0)),
    _A("model_adapt_bound", 0.5, "double",
       "model adaptation: refuse a fit with some theta_i outside [1/(1+b), 1+b] x the "
       "parameter file's value", range=(0.05, 4.0, 0.0)),
    _A("model_adapt_friction", False, "bool",
       "model adaptation: fit each joint's viscous and Coulomb friction too (four more "
       "unknowns of the energy equations); a fitted friction counts as a change when it is "
       "significant and dissipates more than model_adapt_threshold of the record's input work "
       "beyond the model's, and the adopted model's friction goes into every design (the "
       "balance gain on the friction of both joints, the friction compensation)"),
    _A("model_adapt_balance", True, "bool",
       "model adaptation in balance: go on fitting, on the joints' friction alone (theta "
       "held at the model in use; a balance moves too little to pin theta down), every "
       "model_adapt_period as in the swing-up; a friction the model lacks shows in the "
       "balance's own motion (the shoulder's Coulomb friction: a slow swing of link 1) and "
       "is adopted, and compensated, by the rules of model_adapt_friction; false: fits in "
       "the swing-up only"),
    _A("adapted_model_error", 0.1, "double",
       "Kalman filter: the relative model error (kalman_model_error) in balance once "
       "model_adapt has adopted a re-identified model, which has shown that it predicts the "
       "recorded motion: where link 2 answers the input strongly (an inertia matrix near "
       "singular) the process noise of 0.3 follows the input's own jitter, opens the filter "
       "to the encoders' quantisation and so sustains the jitter (docs/controller.md "
       "'Estimator'); nan = kalman_model_error throughout", range=(0.0, 10.0, 0.0),
       nan_ok=True),
    _W("swingup_method", "energy", "string",
       "pfl: collocated PFL + trajectory (thesis ch. 5); energy: PFL with an energy-pumping "
       "outer loop (Spong-style; toward mid: the thesis mid trajectory + energy term); "
       "lyapunov: Fantoni-Lozano-Spong 2000 energy law (experimental); trajectory: TVLQR "
       "along an optimised trajectory, the energy method outside its funnel; noncollocated: "
       "non-collocated PFL of the elbow (seed 002 eq. 6) pumping link 1's zero dynamics, "
       "refused without strong inertial coupling theta2 > theta3 (kourtikakis2014)",
       choices=("energy",)),  # (build_table: the registered methods)
)


# ... and after the swing-up laws'
SWITCHING = (
    _C("catch_window", "lqr", "string",
       "swing-up -> balance test: lqr (cost-to-go e'Pe of the sampled balance loop below the "
       "level set where the law stays unsaturated and |angle errors| < catch_angle, times "
       "catch_level), thesis (|q1e|<0.10, |q2e|<0.20 rad, ch. 7), kourtikakis (0.35, 0.45), "
       "custom (catch_q1, catch_q2)", choices=("lqr", "thesis", "kourtikakis", "custom")),
    _C("catch_level", 6.0, "double",
       "lqr catch: multiple of that level set used (> 1 reaches past the guaranteed "
       "region; the |u| < catch_u_fraction u_max test still applies)", range=(0.0, 100.0, 0.0)),
    _C("catch_angle", 0.6, "double",
       "lqr catch: angle-error bound of the level set, rad (also the weight 1/angle^2)",
       range=(0.01, 1.5, 0.0)),
    _C("catch_velocity", 3.0, "double",
       "lqr catch: velocity weight 1/velocity^2 of the cost-to-go, rad/s",
       range=(0.01, 100.0, 0.0)),
    _C("catch_window_mid", "kourtikakis", "string",
       "catch test used when the setpoint is on the mid side (the PFL mid trajectory arrives "
       "with more residual motion than the thesis window admits)",
       choices=("lqr", "thesis", "kourtikakis", "custom")),
    _C("catch_q1", 0.10, "double", "custom window |q1 - q1_sp| bound, rad", range=(0.0, 3.2, 0.0)),
    _C("catch_q2", 0.20, "double", "custom window |q2 - q2_sp| bound, rad", range=(0.0, 3.2, 0.0)),
    _C("catch_rollout", 0.4, "double",
       "catch check, s (0 = off): when the catch test passes, the balance law is simulated "
       "that long on the nominal model (saturated, sampled at rate) from the estimate; the "
       "catch is taken only if the arm stays within fall_q1/fall_q2 and ends inside the "
       "catch region (lqr: the unscaled level set; windows: the window)",
       range=(0.0, 2.0, 0.0)),
    _C("catch_u_fraction", 0.9, "double",
       "catch only while |u_balance| < this * u_max (thesis 9 of 10 V)", range=(0.0, 10.0, 0.0)),
    _C("fall_q1", 1.0, "double",
       "balance -> swing-up when |q1 - q1_sp| exceeds this, rad (seed 001 motor-off 1 rad)",
       range=(0.05, 6.3, 0.0)),
    _C("fall_q2", 1.0, "double", "balance -> swing-up when |q2 - q2_sp| exceeds this, rad",
       range=(0.05, 6.3, 0.0)),
)


def _cross_check(v: Dict[str, Any]) -> Optional[str]:
    im = v["balance_poles_imag"]
    re = v["balance_poles_real"]
    poles = sorted((a, b) for a, b in zip(re, im) if b != 0)
    conj = sorted((a, -b) for a, b in zip(re, im) if b != 0)
    if poles != conj:
        return "balance_poles_imag: complex poles must come in conjugate pairs"
    if v["chirp_f1"] < v["chirp_f0"]:
        return "chirp_f1: must be >= chirp_f0"
    return None


def build_table() -> ParamTable:
    """The table of the controller and the laws registered now."""
    core = tuple(replace(s, choices=tuple(laws.SWINGUP)) if s.name == "swingup_method" else s
                 for s in CORE)
    return ParamTable("controller", core + laws.swingup_params() + SWITCHING
                      + laws.mode_params(), check=_cross_check)


PARAMETERS: ParamTable = build_table()
SPECS: Dict[str, ParamSpec] = PARAMETERS.by_name


def rebuild() -> None:
    """Rebuild the table after a law was registered (``laws.register``)."""
    global PARAMETERS, SPECS
    table = build_table()
    _check_names(table.by_name)
    PARAMETERS = table
    SPECS = PARAMETERS.by_name


def defaults() -> Dict[str, Any]:
    return PARAMETERS.defaults()


def _restore_config(values: Dict[str, Any]) -> "ControllerConfig":
    cfg = object.__new__(ControllerConfig)
    _fill(cfg, dict(values))
    return cfg


def _fill(cfg: "ControllerConfig", values: Dict[str, Any]) -> None:
    """The values, and each as an instance attribute (``cfg.rate`` is a dict lookup: the
    controller reads a dozen of them on every step)."""
    object.__setattr__(cfg, "_v", values)
    cfg.__dict__.update(values)


def _check_names(specs) -> None:
    """A parameter must not shadow an attribute of ControllerConfig (its attributes are
    the instance's)."""
    clash = sorted(set(specs) & set(dir(ControllerConfig)))
    if clash:
        raise ValueError(f"parameter names clash with ControllerConfig: {', '.join(clash)}")


class ControllerConfig:
    """Validated flat configuration; keys exactly the node's parameter names.

    ``ControllerConfig(d)`` fills defaults for missing keys and raises ValueError for an
    unknown key or a bad value. Attribute access: ``cfg.rate``; ``cfg.as_dict()``;
    ``cfg.replaced(changes)`` returns a new validated config (self unchanged).
    """

    __slots__ = ("_v", "__dict__")

    def __init__(self, values: Optional[Mapping[str, Any]] = None):
        v = defaults()
        for k, val in (values or {}).items():
            spec = SPECS.get(k)
            if spec is None:
                raise ValueError(f"unknown parameter {k!r}")
            v[k] = coerce(spec, val)
        why = _cross_check(v)
        if why:
            raise ValueError(why)
        _fill(self, v)

    def __setattr__(self, name, value):
        raise AttributeError("ControllerConfig is immutable; use replaced()")

    def __reduce__(self):
        # checked when it was made: handed to another process as it is
        return (_restore_config, (self._v,))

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


_check_names(SPECS)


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
    params = node_section(data, "controller")
    for k in params:
        if k not in SPECS:
            raise ValueError(f"{path}: unknown parameter {k!r}")
    return params
