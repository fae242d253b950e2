"""``pendubot plot``: one figure of a run, the way Block's thesis shows its runs (figs. 8.1,
9.1: stacked panels on a shared time axis).

    pendubot plot BAG [-o run.png] [--title TEXT] [--t0 S] [--t1 S] [--dpi N]

Panels, top to bottom (all share the time axis, s from the first sample):
  1. joint angles q1, q2 (rad) and the setpoint's q1, q2 (dashed, from controller/state);
  2. joint velocities dq1, dq2 (rad/s): controller/state x_hat when recorded, else the
     published velocities, else Savitzky-Golay-differentiated positions (label says which);
  3. shoulder input (N*m): joint_states effort[0] (applied, after saturation) and, when
     recorded, the controller's command (dotted), saturated samples marked;
  4. a thin strip with the controller mode; the same mode colours shade every panel.

``plot_run(arrays, path=None)`` is the pure entry point (arrays as ``rundata.read_run``
returns them; only t, q, effort are required) and returns the matplotlib Figure, whose axes
carry ``ax.get_label()`` names 'angles', 'velocities', 'input', 'mode'.
"""
from __future__ import annotations

import argparse
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

MODE_COLOURS = {
    "idle": "#d9d9d9", "swingup": "#fdd49e", "balance": "#c7e9c0", "suboptimal": "#c6dbef",
    "excitation": "#dadaeb", "fault": "#fcbba1",
}
PANELS = ("angles", "velocities", "input", "mode")


def mode_intervals(t: np.ndarray, modes: Sequence[str], t_end: Optional[float] = None
                   ) -> List[Tuple[str, float, float]]:
    """[(mode, start, stop)] runs of equal mode; each run lasts until the next one starts."""
    out: List[Tuple[str, float, float]] = []
    if t is None or len(t) == 0:
        return out
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or modes[i] != modes[start]:
            stop = t[i] if i < len(t) else (t_end if t_end is not None else t[-1])
            out.append((str(modes[start]), float(t[start]), float(stop)))
            start = i
    return out


def _velocity(arrays: Dict, t: np.ndarray, q: np.ndarray):
    if arrays.get("x_hat") is not None and arrays.get("state_t") is not None \
            and len(arrays["state_t"]):
        return arrays["state_t"], np.asarray(arrays["x_hat"])[:, 2:4], "x_hat"
    dq = arrays.get("dq")
    if dq is not None and not np.all(np.isnan(dq)):
        return t, np.asarray(dq), "measured"
    if len(t) >= 7:
        from scipy.signal import savgol_filter
        Ts = float(np.median(np.diff(t)))
        n = max(5, int(round(0.05 / Ts)) | 1)
        n = min(n, len(t) if len(t) % 2 else len(t) - 1)
        if n > 3:
            return t, savgol_filter(np.unwrap(q, axis=0), n, 3, deriv=1, delta=Ts, axis=0), \
                "differentiated q"
    return t, np.gradient(q, t, axis=0), "differentiated q"


def plot_run(arrays: Dict, path=None, *, title: Optional[str] = None, dpi: int = 120):
    """Draw the run; save a PNG to ``path`` when given. Returns the Figure (Agg backend)."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    t_abs = np.asarray(arrays["t"], dtype=float)
    if t_abs.size == 0:
        raise ValueError("run has no joint samples")
    t0 = float(t_abs[0])
    st_abs = arrays.get("state_t")
    if st_abs is not None and len(st_abs):
        t0 = min(t0, float(st_abs[0]))
    t = t_abs - t0
    q = np.asarray(arrays["q"], dtype=float)
    effort = np.asarray(arrays["effort"], dtype=float) if arrays.get("effort") is not None \
        else np.full(len(t), np.nan)
    has_state = st_abs is not None and len(st_abs) > 0
    st = np.asarray(st_abs, dtype=float) - t0 if has_state else None
    a2 = dict(arrays)
    if has_state:
        a2["state_t"] = st
    vt, v, vsrc = _velocity(a2, t, q)
    t_end = float(max(t[-1], st[-1] if has_state else t[-1]))

    fig = Figure(figsize=(10, 8.5), dpi=dpi)
    gs = fig.add_gridspec(4, 1, height_ratios=[3, 3, 2.4, 0.45], hspace=0.08)
    ax_q = fig.add_subplot(gs[0], label="angles")
    ax_v = fig.add_subplot(gs[1], sharex=ax_q, label="velocities")
    ax_u = fig.add_subplot(gs[2], sharex=ax_q, label="input")
    ax_m = fig.add_subplot(gs[3], sharex=ax_q, label="mode")
    c1, c2 = "#1f77b4", "#d62728"

    ax_q.plot(t, q[:, 0], color=c1, lw=1.2, label="q1")
    ax_q.plot(t, q[:, 1], color=c2, lw=1.2, label="q2")
    if has_state and arrays.get("x_setpoint") is not None:
        xs = np.asarray(arrays["x_setpoint"], dtype=float)
        ax_q.step(st, xs[:, 0], where="post", color=c1, ls="--", lw=1.0, alpha=0.8,
                  label="q1 setpoint")
        ax_q.step(st, xs[:, 1], where="post", color=c2, ls="--", lw=1.0, alpha=0.8,
                  label="q2 setpoint")
    ax_q.set_ylabel("angle (rad)")
    ax_q.legend(loc="upper left", ncol=4, fontsize=8, framealpha=0.85)

    ax_v.plot(vt, v[:, 0], color=c1, lw=1.0, label=f"dq1 ({vsrc})")
    ax_v.plot(vt, v[:, 1], color=c2, lw=1.0, label=f"dq2 ({vsrc})")
    ax_v.set_ylabel("velocity (rad/s)")
    ax_v.legend(loc="upper left", ncol=2, fontsize=8, framealpha=0.85)

    ax_u.plot(t, effort, color="k", lw=1.0, drawstyle="steps-post", label="applied (joint_states)")
    if has_state and arrays.get("u_effort") is not None:
        ue = np.asarray(arrays["u_effort"], dtype=float)
        ax_u.plot(st, ue, color="#ff7f0e", lw=0.9, ls=":", drawstyle="steps-post",
                  label="controller command")
        sat = arrays.get("saturated")
        if sat is not None and np.any(sat):
            sat = np.asarray(sat, dtype=bool)
            ax_u.plot(st[sat], ue[sat], "|", color="#e6550d", ms=4, label="saturated")
    ax_u.axhline(0.0, color="0.6", lw=0.6)
    ax_u.set_ylabel("input (N·m)")
    ax_u.legend(loc="upper left", ncol=3, fontsize=8, framealpha=0.85)

    intervals = mode_intervals(st, list(arrays["mode"]), t_end) if has_state \
        and arrays.get("mode") is not None else []
    for mode, a, b in intervals:
        col = MODE_COLOURS.get(mode, "#eeeeee")
        for ax in (ax_q, ax_v, ax_u):
            ax.axvspan(a, b, color=col, alpha=0.35, lw=0, zorder=0)
        ax_m.axvspan(a, b, color=col, alpha=1.0, lw=0)
        if b - a > 0.04 * max(t_end, 1e-9):
            ax_m.text(0.5 * (a + b), 0.5, mode, ha="center", va="center", fontsize=8)
    if not intervals:
        ax_m.text(0.5, 0.5, "no controller/state in this run", transform=ax_m.transAxes,
                  ha="center", va="center", fontsize=8, color="0.4")
    ax_m.set_yticks([])
    ax_m.set_ylabel("mode", rotation=0, ha="right", va="center")
    ax_m.set_xlabel("time (s)")
    for ax in (ax_q, ax_v, ax_u):
        ax.grid(True, lw=0.4, alpha=0.6)
        ax.tick_params(labelbottom=False)
    ax_q.set_xlim(0.0, t_end if t_end > 0 else 1.0)
    fig.suptitle(title or "pendubot run", fontsize=11)
    fig.subplots_adjust(left=0.09, right=0.98, top=0.95, bottom=0.07)
    if path is not None:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        FigureCanvasAgg(fig)
        fig.savefig(str(path), dpi=dpi)
    return fig


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="pendubot plot", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="bag folder or .mcap file")
    ap.add_argument("-o", "--output", default="run.png", help="PNG path (default run.png)")
    ap.add_argument("--title", default=None)
    ap.add_argument("--t0", type=float, default=None, help="start, s from the first sample")
    ap.add_argument("--t1", type=float, default=None, help="end, s from the first sample")
    ap.add_argument("--dpi", type=int, default=120)
    ap.add_argument("-n", "--namespace", default=None, metavar="NS",
                    help="the rig's namespace in a bag of several rigs (default: the bag's one rig)")
    return ap


def main(argv=None) -> int:
    import os

    from .rundata import crop, open_bag, read_run, rig_topics
    args = build_parser().parse_args(argv)

    def error(msg: str) -> int:
        print(f"pendubot plot: error: {msg}", file=sys.stderr)
        return 2
    if args.dpi <= 0:
        return error(f"--dpi: must be a positive integer, got {args.dpi}")
    folder = os.path.dirname(os.path.abspath(args.output))
    if not os.path.isdir(folder):
        return error(f"-o {args.output}: folder {folder} does not exist")
    try:
        bag = open_bag(args.bag)
        run = read_run(bag, *rig_topics(bag, args.namespace))
    except (ValueError, OSError, RuntimeError) as exc:
        return error(str(exc))
    if args.t0 is not None or args.t1 is not None:
        t = run["t"]
        run = crop(run, args.t0, args.t1)
        if not len(run["t"]):
            span = f"0 to {float(t[-1]):.3f} s" if len(t) else "no samples"
            return error(f"--t0/--t1: no joint sample in [{args.t0}, {args.t1}] (the run spans "
                         f"{span})")
    try:
        plot_run(run, args.output, title=args.title or f"pendubot run: {args.bag}", dpi=args.dpi)
    except (ValueError, OSError) as exc:
        return error(str(exc))
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
