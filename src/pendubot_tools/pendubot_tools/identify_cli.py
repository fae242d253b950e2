"""``pendubot identify``: fit theta1..theta5 (and friction) from a recorded run.

    pendubot identify BAG --method energy|simulation-error [--friction]
                      [--unit-of PLANT] [--plant-name NAME] [-o plant.yaml] [--report DIR]
                      [--mode excitation] [--t0 S] [--t1 S] [--window S] [--segment S]
                      [--sg-window S] [--max-nfev N] [--progress N]
    pendubot identify --simulate PLANT --excitation step|sine|chirp --duration S
                      [--amplitude A] [--no-quantise] [--write-bag BAG] (same fit options)

Reads joint_states (positions, effort[0] = applied shoulder torque in N*m) from the bag, or
(--simulate) makes the same arrays with the pure model (pendubot_control.identification.
simulate_excitation) instead of the graph. The effort is converted to the native unit of
the reference plant ``--unit-of`` (default: N*m, i.e. thetas in N*m*s^2); that plant also
gives the rig data written into the YAML (encoder counts, sample period, u_max, link
lengths, gravity, Coulomb band) - without it they are estimated / marked ``assumed``.
Methods (Block 1996 ch. 4): ``energy`` (4.2, non-negative least squares on the energy
equations) and ``simulation-error`` (4.3, least_squares on the re-simulated positions,
started from the energy estimate). Writes the plant YAML (-o, loadable with load_plant and
every --plant option) and, with --report DIR, DIR/fit.txt and DIR/fit.png (measured vs
re-simulated q1, q2 and the residuals). Errors: "pendubot identify: error: ..." on stderr,
exit code 2.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np


class _CliError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        raise _CliError(message)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="pendubot identify", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", nargs="?", help="bag folder or .mcap file with joint_states")
    ap.add_argument("--method", choices=("energy", "simulation-error"), default="energy")
    ap.add_argument("--friction", action="store_true",
                    help="also fit viscous fv1, fv2 and Coulomb fc1, fc2")
    ap.add_argument("--unit-of", metavar="PLANT", default=None,
                    help="reference plant: its native input unit and rig data (default N*m)")
    ap.add_argument("--plant-name", default="identified", help="name written into the YAML")
    ap.add_argument("-o", "--output", default=None, help="plant YAML to write")
    ap.add_argument("--report", metavar="DIR", default=None, help="write fit.txt + fit.png here")
    ap.add_argument("--mode", default=None,
                    help="use only the span where controller/state mode == MODE (e.g. excitation)")
    ap.add_argument("-n", "--namespace", default=None, metavar="NS",
                    help="the rig's namespace in a bag of several rigs (default: the bag's one rig)")
    ap.add_argument("--t0", type=float, default=None, help="start, s from the first sample")
    ap.add_argument("--t1", type=float, default=None, help="end, s from the first sample")
    ap.add_argument("--window", type=float, default=1.0,
                    help="energy-equation window, s (0 = thesis cumulative rows, eq. 4.14)")
    ap.add_argument("--segment", type=float, default=2.0,
                    help="re-simulation segment length, s (0 = one simulation)")
    ap.add_argument("--sg-window", type=float, default=0.1,
                    help="Savitzky-Golay differentiator window, s")
    ap.add_argument("--max-nfev", type=int, default=60)
    ap.add_argument("--progress", type=int, default=5, help="print progress every N iterations")
    sim = ap.add_argument_group("pure-sim input instead of a bag")
    sim.add_argument("--simulate", metavar="PLANT", default=None)
    sim.add_argument("--excitation", choices=("step", "sine", "chirp"), default="chirp")
    sim.add_argument("--amplitude", type=float, default=math.nan,
                     help="native unit; default: the thesis value scaled by th4 g0")
    sim.add_argument("--duration", type=float, default=6.0)
    sim.add_argument("--no-quantise", action="store_true")
    sim.add_argument("--write-bag", metavar="BAG", default=None,
                     help="also write the simulated run as a bag")
    return ap


def fit_report_png(res, path, title: str = "identification fit") -> None:
    """Measured vs re-simulated q1, q2 and the residuals (encoder counts if known)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    t = res.t
    fig = Figure(figsize=(10, 7.5), dpi=110)
    FigureCanvasAgg(fig)
    axs = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 3, 2]})
    for j, (ax, name) in enumerate(zip(axs[:2], ("q1", "q2"))):
        ax.plot(t, res.q[:, j], color="k", lw=1.2, label=f"{name} measured")
        ax.plot(t, res.q_sim[:, j], color="#d62728", lw=1.0, ls="--", label=f"{name} re-simulated")
        ax.set_ylabel(f"{name} (rad)")
        ax.legend(loc="upper left", fontsize=8)
        ax.grid(True, lw=0.4, alpha=0.6)
        for a, _b in res.segments[1:]:
            ax.axvline(t[a], color="0.7", lw=0.6, ls=":")
    cpr = np.asarray(res.plant.counts_per_rev, dtype=float)
    r = (res.q - res.q_sim) / (2 * math.pi / cpr)
    axs[2].plot(t, r[:, 0], lw=0.8, label="q1")
    axs[2].plot(t, r[:, 1], lw=0.8, label="q2")
    axs[2].set_ylabel("residual (counts)")
    axs[2].set_xlabel("time (s)")
    axs[2].legend(loc="upper left", fontsize=8, ncol=2)
    axs[2].grid(True, lw=0.4, alpha=0.6)
    fig.suptitle(f"{title}: {res.method}{' + friction' if res.friction else ''}; "
                 f"rms q1 {res.stats.get('rms_q1', float('nan')):.2e} rad, "
                 f"q2 {res.stats.get('rms_q2', float('nan')):.2e} rad", fontsize=10)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.94, bottom=0.07, hspace=0.08)
    fig.savefig(str(path))


def _load_input(args, reference):
    """(t, q, u_native, source text)."""
    from pendubot_control import excitation, identification
    if args.simulate:
        from pendubot_model import load_plant
        plant = load_plant(args.simulate)
        amp = args.amplitude
        if math.isnan(amp):
            amp = excitation.thesis_amplitude(args.excitation, plant)
        sig = excitation.signal(args.excitation, amp, chirp_duration=max(args.duration, 0.1))
        d = identification.simulate_excitation(plant, sig, args.duration,
                                               quantised=not args.no_quantise)
        if args.write_bag:
            from .rundata import write_run_bag
            write_run_bag(args.write_bag, d["t"], d["q"], d["effort"])
        t, q, effort = d["t"], d["q"], d["effort"]
        src = f"pure simulation of {plant.name}, {args.excitation} {amp:.4g} {plant.input_unit}"
    else:
        if not args.bag:
            raise _CliError("give a BAG (or --simulate PLANT)")
        from .rundata import crop, mode_span, open_bag, read_run, rig_topics
        bag = open_bag(args.bag)
        run = read_run(bag, *rig_topics(bag, args.namespace))
        if args.mode:
            span = mode_span(run, args.mode)
            if span is None:
                raise _CliError(f"no controller/state samples with mode {args.mode!r}")
            run = crop(run, span[0], span[1])
        if args.t0 is not None or args.t1 is not None:
            run = crop(run, args.t0, args.t1)
        t, q, effort = run["t"], run["q"], run["effort"]
        ok = np.isfinite(effort) & np.all(np.isfinite(q), axis=1)
        t, q, effort = t[ok], q[ok], effort[ok]
        src = f"bag {args.bag}"
    gain = reference.input_gain if reference is not None else 1.0
    return t, q, np.asarray(effort, dtype=float) / gain, src


def run(args) -> int:
    from pendubot_control import identification
    from pendubot_model import load_plant
    reference = load_plant(args.unit_of) if args.unit_of else None
    t, q, u, src = _load_input(args, reference)
    if len(t) < 50:
        raise _CliError(f"only {len(t)} usable samples")
    res = identification.identify(
        t, q, u, method=args.method, friction=args.friction, reference=reference,
        sg_window=args.sg_window, window=args.window or None, segment=args.segment or None,
        max_nfev=args.max_nfev, progress_every=args.progress,
        log=lambda s: print(s, file=sys.stderr, flush=True), name=args.plant_name)
    text = (f"source: {src}\nsamples: {len(t)} over {t[-1] - t[0]:.3f} s\n"
            f"input unit: {res.plant.input_unit}"
            + (f" (effort / {reference.input_gain} N*m per unit)" if reference else "")
            + "\n" + res.summary() + "\n")
    if args.simulate:
        true = load_plant(args.simulate)
        if (reference.input_unit if reference else "N*m") == true.input_unit:
            errs = res.relative_errors(true)
            text += "relative error vs " + true.name + ": " + ", ".join(
                f"{k} {100 * v:+.2f} %" for k, v in errs.items()) + "\n"
    print(text, end="")
    if args.output:
        identification.write_plant_yaml(res, args.output, name=args.plant_name,
                                        source=f"pendubot identify --method {args.method} ({src})",
                                        reference=reference)
        load_plant(args.output)  # round trip: refuse to leave an unloadable file unnoticed
        print(f"wrote {args.output}")
    if args.report:
        out = Path(args.report)
        out.mkdir(parents=True, exist_ok=True)
        (out / "fit.txt").write_text(text, encoding="utf-8")
        fit_report_png(res, out / "fit.png", title=args.plant_name)
        print(f"wrote {out / 'fit.txt'}, {out / 'fit.png'}")
    return 0


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return run(args)
    except _CliError as exc:
        print(f"pendubot identify: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError, RuntimeError) as exc:   # incl. the bag reader's BagError
        print(f"pendubot identify: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
