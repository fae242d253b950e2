"""``pendubot design --trajectory``: an optimised swing-up trajectory for a plant.

    pendubot design --trajectory --plant NAME --target top|mid -o FILE.json
                    [--time S] [--knots N] [--coarse-knots M[,M2...]] [--guesses 0,1]
                    [--w-du W] [--arrive-by S] [--png FILE.png]

Writes the trajectory (``pendubot_control.trajopt.Trajectory``: times, states, inputs in the
plant's native unit, the model it was made for, the cost) as JSON, and a plot beside it
(FILE.png unless --png). Prints one line: cost, largest defect, knot miss
(``Trajectory.knot_miss``: the model integrated from each knot misses the next by this
much; a warning on stderr above 0.01 rad says the knots are too few), largest |u|. Errors
print "pendubot design: error: ..." on stderr and exit with code 2.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import List, Optional

import numpy as np

# rad: above this, knot_miss says the grid does not resolve the motion
KNOT_MISS_WARN = 0.01


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pendubot design --trajectory",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--trajectory", action="store_true", required=True)
    ap.add_argument("--plant", required=True, help="plant name in config/plants or a YAML path")
    ap.add_argument("--target", choices=("top", "mid"), required=True)
    ap.add_argument("-o", "--output", required=True, help="the trajectory file (.json)")
    ap.add_argument("--time", type=float, default=1.5, help="duration T, s (default 1.5)")
    ap.add_argument("--knots", type=int, default=30, help="collocation intervals (default 30)")
    ap.add_argument("--coarse-knots", default="0",
                    help="solve on this many intervals first (or on each of a comma-separated "
                         "list in turn) and start the --knots solve from the result (mesh "
                         "refinement, trajopt.refine; 0 = solve directly)")
    ap.add_argument("--w-du", type=float, default=3e-3,
                    help="weight of the input rate (du/dt)^2 in the cost, relative to "
                         "(u / theta4 g0)^2 (default 0.003): higher = a smoother, costlier input")
    ap.add_argument("--arrive-by", type=float, default=None,
                    help="s: from then on every knot within (0.3, 0.4) rad of the goal "
                         "(trajopt.ARRIVE_BOX): a long --time spends less torque, this keeps "
                         "the arrival early (default: no bound)")
    ap.add_argument("--guesses", default="0,1",
                    help="link-1 swings of the initial guesses, each solved (default 0,1)")
    ap.add_argument("--png", help="the plot (default: the output with .png)")
    return ap


def plot(traj, path, title: str) -> None:
    """States and input of ``traj`` over time, as a PNG (Agg)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 6))
    FigureCanvasAgg(fig)
    ax = fig.subplots(3, 1, sharex=True)
    ax[0].plot(traj.t, traj.x[:, 0], label="q1")
    ax[0].plot(traj.t, traj.x[:, 1], label="q2")
    ax[0].set_ylabel("rad")
    ax[1].plot(traj.t, traj.x[:, 2], label="dq1")
    ax[1].plot(traj.t, traj.x[:, 3], label="dq2")
    ax[1].set_ylabel("rad/s")
    ax[2].plot(traj.t, traj.u, "k.-", label="u")
    ax[2].set_ylabel(traj.model.get("input_unit", "u"))
    ax[2].set_xlabel("t, s")
    for a in ax:
        a.legend(loc="upper right")
        a.grid(True, alpha=0.3)
    ax[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main(argv: Optional[List[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    from pendubot_control.trajopt import optimise, refine
    from pendubot_model import load_plant

    try:
        plant = load_plant(args.plant)
        if not args.output.endswith(".json"):
            raise ValueError(f"-o: a trajectory file is a .json, got {args.output!r}")
        try:
            swings = tuple(int(v) for v in args.guesses.split(","))
        except ValueError:
            raise ValueError(f"--guesses: comma-separated integers, got {args.guesses!r}") from None
        why = f"--coarse-knots: 0, or intervals of at least 4 each, got {args.coarse_knots!r}"
        try:
            coarse = [int(v) for v in args.coarse_knots.split(",")]
        except ValueError:
            raise ValueError(why) from None
        if coarse != [0] and min(coarse) < 4:
            raise ValueError(why)
        kw = {"T": args.time, "swings": swings, "w_du": args.w_du, "arrive_by": args.arrive_by}
        if coarse != [0]:
            traj = refine(plant, args.target, N=args.knots, coarse=coarse, **kw)
        else:
            traj = optimise(plant, args.target, N=args.knots, **kw)
    except (FileNotFoundError, ValueError) as exc:
        msg = str(exc)
        if len(msg) > 1 and msg[0] == msg[-1] == "'":  # a message quoted whole
            msg = msg[1:-1]
        print(f"pendubot design: error: {msg}", file=sys.stderr)
        return 2
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    traj.save(out)
    png = Path(args.png) if args.png else out.with_suffix(".png")
    plot(traj, png, f"{plant.name} -> {args.target}: cost {traj.cost:.4g} "
                    f"{plant.input_unit}^2 s, T {traj.T:g} s")
    miss = traj.knot_miss(plant)
    print(f"{out}: cost {traj.cost:.6g} {plant.input_unit}^2 s, max defect "
          f"{traj.defect:.2e}, knot miss {miss:.2g} rad, max |u| "
          f"{float(np.max(np.abs(traj.u))):.4g} {plant.input_unit} (plot {png})")
    if miss > KNOT_MISS_WARN:
        print(f"pendubot design: warning: the model integrated from knot to knot misses the "
              f"next by up to {miss:.2g} rad: {args.knots} knots are too few for this motion "
              f"(the TVLQR then tracks with feedback torque); try --knots "
              f"{2 * args.knots} --coarse-knots {args.knots}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
