"""``pendubot design``: balance gain at an equilibrium of a configured plant.

    pendubot design --plant NAME (--q1 RAD [--branch up|down] | --at top|mid|down)
                    --method dlqr|lqrd|lqr|place|acker|compensator [--Ts S] [--Q d1,d2,d3,d4]
                    [--R r] [--poles p1,p2,p3,p4] [--output-feedback]
                    [--observer-factor F] [--compensator-factor F]
                    [--compensator-delay S] [--json]

Prints a human summary; with --json the LAST line is one JSON object with keys plant,
state_order, q_eq, u_eq, A, B, K (for u = u_eq - K (x - x_eq)), input_unit, method, Ts,
closed_loop_poles, controllability_margin and, when a continuous design is given --Ts,
K_discrete (average-gain method). Matrices are in the plant's native input unit.
--output-feedback (implied by --method compensator, which designs the regulator by lqrd;
both need --Ts) adds seed 002 sec. 3.1.2's output feedback at the equilibrium
(pendubot_control.output_feedback), key output_feedback: P(s) = q1/u (num, den, poles,
zeros, rhp_zero), the observers' poles and gains at Ts (luenberger L 4x2, reduced L 2x2),
the compensator's poles, G(s) (b_s, a_s), the delta-operator G(d) that runs (b, a), the
sampled loop's poles and K_eff, and the observability margins from q and from q1.
Errors print "pendubot design: error: ..." on stderr and exit with code 2.
``pendubot design --trajectory ...``: an optimised swing-up trajectory (trajectory_cli).
"""
from __future__ import annotations

import argparse
import cmath
import json
import math
import sys
from typing import List, Optional

import numpy as np


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse already exits 2; keep one message format
        self.print_usage(sys.stderr)
        raise _CliError(message)


class _CliError(Exception):
    pass


def _floats(text: str, name: str, n: Optional[int]) -> List[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip() != ""]
    except ValueError:
        raise _CliError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    if n is not None and len(vals) != n:
        raise _CliError(f"{name}: expected {n} numbers, got {len(vals)}")
    if any(not math.isfinite(v) for v in vals):
        raise _CliError(f"{name}: values must be finite")
    return vals


def _complexes(text: str) -> List[complex]:
    try:
        vals = [complex(v.strip().replace(" ", "").replace("i", "j")) for v in text.split(",") if v.strip()]
    except ValueError:
        raise _CliError(f"--poles: expected comma-separated complex numbers such as "
                        f"-7.5+2j,-7.5-2j,-8.5,-8, got {text!r}") from None
    if len(vals) != 4:
        raise _CliError(f"--poles: expected 4 poles, got {len(vals)}")
    if not all(cmath.isfinite(v) for v in vals):
        raise _CliError(f"--poles: must be finite, got {text!r}")
    return vals


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="pendubot design", description=__doc__.split("\n\n")[0])
    ap.add_argument("--plant", required=True, help="plant name in config/plants or a YAML path")
    where = ap.add_mutually_exclusive_group(required=True)
    where.add_argument("--q1", type=float, help="shoulder angle of the equilibrium (rad, project convention)")
    where.add_argument("--at", choices=("top", "mid", "down"), help="named equilibrium")
    ap.add_argument("--branch", choices=("up", "down"), default="up",
                    help="with --q1: link 2 up (q1+q2=pi) or down (q1+q2=0)")
    ap.add_argument("--method", required=True,
                    choices=("dlqr", "lqrd", "lqr", "place", "acker", "compensator"))
    ap.add_argument("--Ts", type=float, help="sample period (s); required for dlqr/lqrd")
    ap.add_argument("--Q", help="diagonal of Q in state order q1,q2,dq1,dq2 (default 1,1,1,1)")
    ap.add_argument("--R", help="R (scalar, default 1)")
    ap.add_argument("--poles", help="4 continuous poles, e.g. --poles=-7.5+2j,-7.5-2j,-8.5,-8")
    ap.add_argument("--output-feedback", action="store_true",
                    help="also the observers, P(s) = q1/u and the q1 compensator (needs --Ts)")
    ap.add_argument("--observer-factor", type=float, default=3.0,
                    help="observer poles = this x the closed-loop poles (default 3)")
    ap.add_argument("--compensator-factor", type=float, default=2.0,
                    help="compensator's 3 extra poles = this x the 3 slowest (default 2)")
    ap.add_argument("--compensator-delay", type=float, default=0.0,
                    help="the loop's delay from a sample to its input acting, s (default 0: "
                         "the seed's third order; the controller's compensator_delay)")
    ap.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    return ap


def _fmt(M) -> str:
    return np.array2string(np.asarray(M), precision=5, suppress_small=True, max_line_width=100)


def run(args):
    """Compute the design; returns (json_dict, Design). Raises _CliError on user errors."""
    from pendubot_model import controllability_margin, equilibrium, load_plant, named_equilibrium
    from pendubot_control.design import design

    try:
        plant = load_plant(args.plant)
    except (FileNotFoundError, ValueError) as exc:
        raise _CliError(str(exc).strip("'\"")) from None
    if args.q1 is not None and not math.isfinite(args.q1):
        raise _CliError(f"--q1: must be a finite angle (rad), got {args.q1}")
    if args.Ts is not None and not (math.isfinite(args.Ts) and args.Ts > 0):
        raise _CliError(f"--Ts: must be a positive finite sample period (s), got {args.Ts}")
    if args.q1 is not None:
        x_eq, u_eq = equilibrium(plant, args.q1, args.branch)
    else:
        x_eq, u_eq = named_equilibrium(plant, args.at)
    Q = _floats(args.Q, "--Q", 4) if args.Q else None
    R = _floats(args.R, "--R", 1) if args.R else None
    poles = _complexes(args.poles) if args.poles else None
    # the weights the controller node would refuse, refused here with its reasons
    from pendubot_control.parameters import PARAMETERS
    for flag, key, value in (("--Q", "balance_Q", Q), ("--R", "balance_R", R and R[0])):
        why = PARAMETERS.validate({key: value}) if value is not None else None
        if why:
            raise _CliError(f"{flag}: {why.replace(key, 'weights', 1)}")
    if args.method in ("dlqr", "lqrd", "lqr") and poles is not None:
        raise _CliError(f"--poles: not used by method {args.method}")
    if args.method in ("place", "acker") and (Q is not None or R is not None):
        raise _CliError(f"--Q/--R: not used by method {args.method}")
    comp = args.method == "compensator"
    if (comp or args.output_feedback) and args.Ts is None:
        raise _CliError("--Ts: required for the output feedback (the observers and the "
                        "compensator run at the controller's interval)")
    try:
        d = design(plant, x_eq, u_eq, method="lqrd" if comp else args.method, Ts=args.Ts,
                   Q=Q, R=R, poles=poles)
        of = _output_feedback(d, comp, args) if comp or args.output_feedback else None
    except ValueError as exc:
        raise _CliError(str(exc)) from None
    out = {
        "plant": plant.name,
        "state_order": ["q1", "q2", "dq1", "dq2"],
        "q_eq": [float(x_eq[0]), float(x_eq[1])],
        "u_eq": float(u_eq),
        "input_unit": plant.input_unit,
        "input_gain": plant.input_gain,
        "method": args.method,
        "Ts": args.Ts,
        "A": d.A.tolist(),
        "B": d.B.ravel().tolist(),
        "K": d.K.tolist(),
        "closed_loop_poles": [[float(z.real), float(z.imag)] for z in d.closed_loop_poles()],
        "controllability_margin": controllability_margin(d.A, d.B),
    }
    if d.K_discrete is not None and args.method in ("place", "acker", "lqr"):
        out["K_discrete"] = d.K_discrete.tolist()
    if of is not None:
        out["output_feedback"] = of
    return out, d


def _pairs(v) -> list:
    return [[float(complex(z).real), float(complex(z).imag)] for z in np.ravel(v)]


def _output_feedback(d, comp: bool, args) -> dict:
    """The output-feedback design at d's equilibrium, as JSON-ready lists."""
    from pendubot_control import output_feedback as ofb

    K = d.K_discrete if d.K_discrete is not None else d.K
    od = ofb.OutputFeedback(args.observer_factor, None, comp, args.compensator_factor,
                            None, args.compensator_delay).build(d.A, d.B, K, args.Ts)
    num, den = ofb.q1_transfer(d.A, d.B)
    out = {"P_num": num.tolist(), "P_den": den.tolist(),
           "P_poles": _pairs(np.roots(den)),
           "P_zeros": _pairs(np.roots(np.trim_zeros(num, "f"))),
           "rhp_zero": ofb.rhp_zero(num),
           "observability_margin_q": ofb.observability(d.A, ofb.C_Q),
           "observability_margin_q1": ofb.observability(d.A, ofb.C_Q1),
           "observer_factor": args.observer_factor}
    for kind in ofb.ESTIMATORS:
        out[kind] = {"poles": _pairs(od.observer.poles[kind]),
                     "L": od.observer.gain(kind, args.Ts).tolist()}
    c = od.compensator
    if c is not None:
        out["compensator"] = {"poles": _pairs(c.poles), "b_s": c.b_s.tolist(),
                              "a_s": c.a_s.tolist(), "b_delta": c.b.tolist(),
                              "a_delta": c.a.tolist(), "sampled_poles": _pairs(c.sampled),
                              "K_eff": c.K_eff.tolist(), "delay_states": c.m,
                              "compensator_factor": args.compensator_factor}
    return out


def _print_output_feedback(of: dict) -> None:
    c = lambda v: ", ".join(f"{a:.4g}{b:+.4g}j" if b else f"{a:.4g}" for a, b in v)  # noqa: E731
    print(f"P(s) = q1/u: num {_fmt(of['P_num'])}, den {_fmt(of['P_den'])}")
    print(f"  poles {c(of['P_poles'])}; zeros {c(of['P_zeros'])}"
          + (f"  (right-half-plane zero at {of['rhp_zero']:.4g}: non-minimum phase)"
             if of["rhp_zero"] is not None else ""))
    print(f"observability margin from q {of['observability_margin_q']:.3g}, "
          f"from q1 {of['observability_margin_q1']:.3g}")
    for kind in ("luenberger", "reduced"):
        print(f"observer {kind}: poles {c(of[kind]['poles'])}; L at Ts =\n"
              + _fmt(of[kind]["L"]))
    if "compensator" in of:
        k = of["compensator"]
        print(f"compensator (u - u_eq = -G y, y = q1 - q1_eq): poles {c(k['poles'])}")
        print(f"  G(s): b {_fmt(k['b_s'])} / a {_fmt(k['a_s'])}")
        print(f"  runs as G(d), d = (z - 1)/Ts: b {_fmt(k['b_delta'])} / a {_fmt(k['a_delta'])}")
        print(f"  sampled closed loop poles {c(k['sampled_poles'])}; K_eff {_fmt(k['K_eff'])}")


def main(argv: Optional[List[str]] = None) -> int:
    """Entry point; returns the exit code (0 ok, 2 on any user error). With --trajectory:
    ``trajectory_cli`` (an optimised swing-up trajectory)."""
    if "--trajectory" in (sys.argv[1:] if argv is None else argv):
        from . import trajectory_cli

        return trajectory_cli.main(argv)
    try:
        args = build_parser().parse_args(argv)
        out, d = run(args)
    except _CliError as exc:
        print(f"pendubot design: error: {exc}", file=sys.stderr)
        return 2
    unit = out["input_unit"]
    print(f"plant {out['plant']}  method {out['method']}"
          + (f"  Ts {out['Ts']} s" if out["Ts"] else ""))
    print(f"equilibrium q = ({out['q_eq'][0]:.6f}, {out['q_eq'][1]:.6f}) rad, "
          f"u_eq = {out['u_eq']:.6g} {unit}  (controllability margin {out['controllability_margin']:.3g})")
    print("state order [q1, q2, dq1, dq2]; law u = u_eq - K (x - x_eq)")
    print("A =\n" + _fmt(d.A))
    print("B = " + _fmt(d.B.ravel()))
    print("K = " + _fmt(d.K) + f"   ({unit} per rad, rad/s)")
    if "K_discrete" in out:
        print("K_discrete (average gain) = " + _fmt(d.K_discrete))
    print("closed-loop poles (continuous, A - B K): " + _fmt(d.closed_loop_poles()))
    if "output_feedback" in out:
        _print_output_feedback(out["output_feedback"])
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
