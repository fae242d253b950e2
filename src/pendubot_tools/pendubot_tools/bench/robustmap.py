"""Robustness maps: the success fraction over a grid of one or two perturbations
(``pendubot bench map``; pure closed loop, no ROS).

    pendubot bench map --x theta3=-30%:30%:13 --y delay=0:40ms:9 --runs 4
    pendubot bench map --x theta3=-30%:30%:13 --compare swingup_method=energy \\
                       --compare swingup_method=trajectory

An axis is ``NAME=LO:HI:N``: N values from LO to HI of a perturbation of ``bench
robustness`` (``robustness.CRITERIA``: theta1..theta5, m1..I2 on a rig with physical
parameters, actuator, friction, vel_noise, input_noise, input_lag, delay, pulses) or
``torque_limit`` (the plant's u_max changed by a fraction; the controller keeps the
nominal one). Values in the criterion's unit (``robustness.CRITERIA``), with the suffixes
``%`` (a fraction: -30% = -0.3) and ``ms`` (1e-3 s). 0 on every axis is the nominal plant.
Each cell runs ``runs`` seeded runs (``robustness.run_perturbed``: the x perturbation, then
the y one; success as ``bench robustness`` judges it).

Writes per rig and target: ``map_<rig>_<target>.png`` (a heatmap of the fraction with the
nominal point marked; one axis: the fraction against the value with its 95 % Wilson band;
``--compare A --compare B``: A, B and B - A side by side), and the cells as ``.json`` and
``.csv``.
"""
from __future__ import annotations

import csv
import json
import math
import os
import re
import time
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

from . import perturb, robustness
from .executor import run_jobs

MAP_ONLY = {"torque_limit": "u_max change (fraction)"}
_SUFFIX = {"%": 0.01, "ms": 1e-3, "s": 1.0, "": 1.0}
_NUM = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(%|ms|s)?\s*$")


@dataclass(frozen=True)
class Axis:
    name: str
    values: Tuple[float, ...]

    @property
    def unit(self) -> str:
        if self.name in MAP_ONLY:
            return MAP_ONLY[self.name]
        return robustness.CRITERIA[self.name][1] if self.name in robustness.CRITERIA else \
            "fraction"


def criteria() -> Tuple[str, ...]:
    """Every perturbation an axis may name."""
    return tuple(robustness.CRITERIA) + perturb.PHYSICAL_NAMES + tuple(MAP_ONLY)


def _number(text: str, what: str) -> float:
    m = _NUM.match(text)
    if not m:
        raise ValueError(f"{what}: {text!r} is not a number (suffixes: %, ms)")
    return float(m.group(1)) * _SUFFIX[m.group(2) or ""]


def parse_axis(spec: str) -> Axis:
    """``NAME=LO:HI:N`` (module docstring) -> Axis; ValueError saying what is wrong."""
    name, eq, rng = spec.partition("=")
    name = name.strip()
    if not eq:
        raise ValueError(f"axis {spec!r}: expected NAME=LO:HI:N")
    if name not in criteria():
        raise ValueError(f"axis {spec!r}: unknown perturbation {name!r} (one of "
                         f"{', '.join(criteria())})")
    parts = rng.split(":")
    if len(parts) != 3:
        raise ValueError(f"axis {spec!r}: expected LO:HI:N after '='")
    lo, hi = _number(parts[0], f"axis {name} LO"), _number(parts[1], f"axis {name} HI")
    try:
        n = int(parts[2])
    except ValueError:
        raise ValueError(f"axis {spec!r}: N must be an integer") from None
    if n < 1 or (n == 1 and lo != hi) or hi < lo:
        raise ValueError(f"axis {spec!r}: need HI >= LO and N >= 2 (N = 1: LO = HI)")
    vals = tuple(lo + (hi - lo) * i / (n - 1) for i in range(n)) if n > 1 else (lo,)
    return Axis(name, tuple(round(v, 12) for v in vals))


def _job(job) -> Dict:
    rig, target, perts, run_idx, T, cfg, timing, label = job
    r = robustness.run_perturbed(rig, target, perts, run_idx, T, cfg, timing)
    r["config"] = label
    return r


def jobs(rigs: Sequence[str], targets: Sequence[str], x: Axis, y: Optional[Axis],
         runs: int, T: float, configs: Sequence[Tuple[str, Dict]],
         timing: str = "graph") -> List[tuple]:
    """Every run of the map: (rig, target, perturbations, run, T, config, timing, label)."""
    out = []
    ys = y.values if y is not None else (None,)
    for label, cfg in configs:
        base = {"rate": 500.0}
        base.update(cfg)
        for rig in rigs:
            for tgt in targets:
                for xv in x.values:
                    for yv in ys:
                        perts = ((x.name, xv),) + (((y.name, yv),) if y is not None else ())
                        out += [(rig, tgt, perts, i, T, base, timing, label)
                                for i in range(runs)]
    return out


def cells(results: List[Dict]) -> Dict:
    """{(label, rig, target): {(x, y or None): (successes, runs)}}."""
    out: Dict = {}
    for r in results:
        p = r["perturbations"]
        key = (p[0][1], p[1][1] if len(p) > 1 else None)
        d = out.setdefault((r["config"], r["rig"], r["target"]), {})
        s, n = d.get(key, (0, 0))
        d[key] = (s + bool(r["success"]), n + 1)
    return out


def wilson(successes: int, n: int, z: float = 1.96) -> Tuple[float, float]:
    """The 95 % Wilson score interval of a success fraction."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    d = 1.0 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def run(rigs: Sequence[str], targets: Sequence[str], x: Axis, y: Optional[Axis],
        runs: int = 4, T: float = 10.0, configs: Sequence[Tuple[str, Dict]] = (("", {}),),
        workers: int = 2, executor: str = "local", scheduler: Optional[str] = None,
        timing: str = "graph") -> Dict:
    js = jobs(rigs, targets, x, y, runs, T, configs, timing)
    t0 = time.perf_counter()
    results = run_jobs(_job, js, workers, executor, scheduler, desc="map")
    return {"results": results, "cells": cells(results), "x": x, "y": y, "runs": runs,
            "configs": [c for c, _ in configs], "wall_s": time.perf_counter() - t0,
            "T": T, "timing": timing, "executor": executor}


def rows(res: Dict) -> List[Dict]:
    """The cells as flat rows (the CSV's and the JSON's)."""
    x, y = res["x"], res["y"]
    out = []
    for (label, rig, tgt), d in sorted(res["cells"].items()):
        for (xv, yv), (s, n) in sorted(d.items(), key=lambda kv: (kv[0][0], kv[0][1] or 0)):
            lo, hi = wilson(s, n)
            out.append({"config": label, "rig": rig, "target": tgt, "x_name": x.name, "x": xv,
                        "y_name": y.name if y else "", "y": yv if y else "",
                        "runs": n, "successes": s, "fraction": s / n,
                        "ci_low": lo, "ci_high": hi})
    return out


def write(res: Dict, out_dir: str) -> List[str]:
    """PNG, JSON and CSV per rig and target (module docstring); returns the paths."""
    os.makedirs(out_dir, exist_ok=True)
    files = []
    allrows = rows(res)
    for rig, tgt in sorted({(r["rig"], r["target"]) for r in allrows}):
        mine = [r for r in allrows if r["rig"] == rig and r["target"] == tgt]
        stem = os.path.join(out_dir, f"map_{rig}_{tgt}")
        with open(stem + ".csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(mine[0]))
            w.writeheader()
            w.writerows(mine)
        with open(stem + ".json", "w") as f:
            json.dump({"rig": rig, "target": tgt, "x": res["x"].name,
                       "y": res["y"].name if res["y"] else None, "runs_per_cell": res["runs"],
                       "T": res["T"], "timing": res["timing"], "configs": res["configs"],
                       "cells": mine}, f, indent=1)
        _plot(res, rig, tgt, stem + ".png")
        files += [stem + ".png", stem + ".json", stem + ".csv"]
    return files


def _grid(res: Dict, label: str, rig: str, tgt: str):
    import numpy as np

    x, y = res["x"], res["y"]
    d = res["cells"][(label, rig, tgt)]
    F = np.full((len(y.values), len(x.values)), np.nan)
    for i, yv in enumerate(y.values):
        for j, xv in enumerate(x.values):
            s, n = d.get((xv, yv), (0, 0))
            F[i, j] = s / n if n else np.nan
    return F


def _edges(vals):
    import numpy as np

    v = np.asarray(vals, float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _plot(res: Dict, rig: str, tgt: str, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, y, labels = res["x"], res["y"], res["configs"]
    title = f"{rig} {tgt}: success fraction, {res['runs']} runs per point"
    if y is None:
        fig, ax = plt.subplots(figsize=(6.5, 3.8))
        for label in labels:
            d = res["cells"][(label, rig, tgt)]
            xs = list(x.values)
            f = [d[(v, None)][0] / d[(v, None)][1] for v in xs]
            band = [wilson(*d[(v, None)]) for v in xs]
            line, = ax.plot(xs, f, marker="o", label=label or "default")
            ax.fill_between(xs, [b[0] for b in band], [b[1] for b in band], alpha=0.2,
                            color=line.get_color())
        if x.values[0] <= 0.0 <= x.values[-1]:
            ax.axvline(0.0, color="k", lw=0.8, ls=":", label="nominal")
        ax.set_xlabel(f"{x.name} ({x.unit})")
        ax.set_ylabel("success fraction (95 % band)")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_title(title, fontsize=9)
    else:
        panels = [(lb or "default", _grid(res, lb, rig, tgt), "RdYlGn", 0.0, 1.0)
                  for lb in labels]
        if len(labels) == 2:
            panels.append((f"{labels[1]} - {labels[0]}", panels[1][1] - panels[0][1],
                           "coolwarm_r", -1.0, 1.0))
        fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.2),
                                 squeeze=False)
        xe, ye = _edges(x.values), _edges(y.values)
        for ax, (name, F, cmap, lo, hi) in zip(axes[0], panels):
            m = ax.pcolormesh(xe, ye, F, cmap=cmap, vmin=lo, vmax=hi, shading="flat")
            if F.size <= 400:
                for i, yv in enumerate(y.values):
                    for j, xv in enumerate(x.values):
                        if F[i, j] == F[i, j]:
                            ax.text(xv, yv, f"{F[i, j]:.2f}", ha="center", va="center",
                                    fontsize=6)
            nominal = x.values[0] <= 0.0 <= x.values[-1] and y.values[0] <= 0.0 <= y.values[-1]
            if nominal:
                ax.plot([0.0], [0.0], marker="*", ms=13, mfc="white", mec="k")
            ax.set_xlabel(f"{x.name} ({x.unit})")
            ax.set_ylabel(f"{y.name} ({y.unit})")
            ax.set_title(name + ("  (star: nominal)" if nominal else ""), fontsize=9)
            fig.colorbar(m, ax=ax, fraction=0.046, pad=0.04)
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def table(res: Dict) -> str:
    """A text summary: per configuration, rig and target, the fraction over the map and
    the cells below 1."""
    lines = [f"map: {res['x'].name} x {res['y'].name if res['y'] else '-'}, {res['runs']} "
             f"runs per cell, {len(res['results'])} runs in {res['wall_s']:.1f} s "
             f"({len(res['results']) / max(res['wall_s'], 1e-9):.1f} runs/s, "
             f"{res['executor']})"]
    for (label, rig, tgt), d in sorted(res["cells"].items()):
        s = sum(v[0] for v in d.values())
        n = sum(v[1] for v in d.values())
        bad = sum(1 for v in d.values() if v[0] < v[1])
        lines.append(f"  {label or 'default':<28} {rig:<18} {tgt:<4} mean {s / n:.3f}, "
                     f"{len(d) - bad}/{len(d)} cells at 1")
    return "\n".join(lines)
