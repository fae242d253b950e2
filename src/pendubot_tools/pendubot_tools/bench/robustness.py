"""Robustness sweep on the pure closed loop (no ROS), parallel over processes.

A point = (rig, target, criterion, level); each point runs ``runs_per_point`` times from
hanging down with a small random initial offset (and fresh noise / pulse draws). Success:
after T = 10 s the arm is within 0.35 rad (both angles) and 1 rad/s (both velocities) of the
target, and has been for the last 0.5 s. The controller is always built on the NOMINAL plant.
The loop is ``perturb.run``: ``pendubot_control.sim.run`` with the graph's timing (default) or
``sim.synchronous`` (``timing='synchronous'``).
"""
from __future__ import annotations

import math
import os
import random
import time
import zlib
from typing import Dict, List, Optional, Sequence, Tuple

from . import perturb
from .executor import run_jobs

SEED_RIGS = ("block1996_energy", "kourtikakis2014", "quanser_mck")
PHYSICAL_RIGS = ("kourtikakis2014_physical",)
TARGETS = ("top", "mid")
FRACS = (-0.25, -0.125, 0.125, 0.25)

# criterion -> (levels, unit label)
CRITERIA: Dict[str, Tuple[Tuple[float, ...], str]] = {
    **{n: (FRACS, "fraction") for n in perturb.LUMPED_NAMES},
    **{n: (FRACS, "fraction") for n in perturb.PHYSICAL_NAMES},
    "actuator": ((-1.0, -0.25, -0.125, 0.125, 0.25), "gain error (fraction)"),
    "friction": ((1.0, 2.0, 5.0, 10.0), "x reference friction"),
    "vel_noise": ((0.0, 0.05, 0.1, 0.2, 0.5), "sigma rad/s (estimator measured)"),
    "input_noise": ((0.02, 0.05, 0.1, 0.2), "sigma / u_max (Block's rig; others by torque scale)"),
    "input_lag": ((0.005, 0.01, 0.02, 0.04), "tau s"),
    "delay": ((0.005, 0.01, 0.02, 0.04), "s"),
    "pulses": ((0.5, 1.0, 2.0, 3.5, 5.0), "peak N*m on Block's rig (others by torque scale)"),
}
PULSES_PER_RUN = 3
PULSE_WIDTH = 0.02  # s, sigma of each Gaussian pulse
REF_UMAX = 10.0                    # Block's rig: u_max, V
REF_GAIN = 0.48072                 # N*m per V


def points(rigs: Sequence[str] = SEED_RIGS, targets: Sequence[str] = TARGETS,
           physical_rigs: Sequence[str] = PHYSICAL_RIGS,
           criteria: Optional[Sequence[str]] = None) -> List[Tuple[str, str, str, float]]:
    """All sweep points: (rig, target, criterion, level); criterion 'nominal' level 0."""
    out = []
    want = set(criteria) if criteria else None
    for rig in list(rigs) + [r for r in physical_rigs if r not in rigs]:
        for tgt in targets:
            out.append((rig, tgt, "nominal", 0.0))
            for crit, (levels, _) in CRITERIA.items():
                if want is not None and crit not in want:
                    continue
                is_phys = crit in perturb.PHYSICAL_NAMES
                if is_phys != (rig in physical_rigs):
                    continue
                out += [(rig, tgt, crit, lv) for lv in levels]
    return out


def make_perturbation(plant, criterion: str, level: float, rng: random.Random,
                      T: float, phys=None, p: Optional[perturb.Perturbation] = None,
                      extra: Optional[Dict] = None) -> Tuple[perturb.Perturbation, Dict]:
    """(Perturbation, controller-config overrides) for one point (pure given rng). With
    ``p`` and ``extra`` (a map's second axis) the criterion is added to them: a plant
    perturbation applies to the plant ``p`` already has, a physical one to ``phys`` as the
    first left it (``phys`` is then the caller's copy, changed here)."""
    p = perturb.Perturbation() if p is None else p
    extra = {} if extra is None else extra
    base = p.plant_true if p.plant_true is not None else plant
    if criterion in perturb.LUMPED_NAMES:
        p.plant_true = perturb.perturb_lumped(base, perturb.LUMPED_NAMES.index(criterion), level)
    elif criterion in perturb.PHYSICAL_NAMES:
        p.plant_true = perturb.perturb_physical(base, phys, criterion, level)
        phys[criterion] *= 1.0 + level
    elif criterion == "actuator":
        p.gain = 1.0 + level
    elif criterion == "friction":
        p.plant_true = perturb.add_friction(base, level)
    elif criterion == "torque_limit":  # a map's axis (robustmap.MAP_ONLY)
        p.plant_true = base.replace(u_max=base.u_max * (1.0 + level),
                                    name=f"{base.name}[u_max{level:+.0%}]")
    elif criterion == "vel_noise":
        p.vel_noise = level
        # the sensor's noise is on its datasheet: the controller is told (velocity_noise),
        # as it is told a delay
        extra["estimator"] = "measured"
        extra["velocity_noise"] = level
    elif criterion == "input_noise":
        p.input_noise = level * REF_UMAX * perturb.torque_scale(plant)
    elif criterion == "input_lag":
        p.lag_tau = level
    elif criterion == "delay":
        p.delay = level
        # the delay is a property of the rig the controller is told about (its stamps do
        # not show it): it predicts over it (measurement_delay, delay compensation)
        extra["measurement_delay"] = level
    elif criterion == "pulses":
        amp = level / REF_GAIN * perturb.torque_scale(plant)  # N*m on Block's rig -> native
        p.pulses = perturb.pulse_train(rng, T, PULSES_PER_RUN, amp, PULSE_WIDTH)
    elif criterion != "nominal":
        raise ValueError(f"unknown criterion {criterion!r}")
    return p, extra


_CACHE: Dict = {}
_PLANTS: Dict = {}


def _plant(rig: str):
    """The rig's plant file and its ``physical:`` block, read once per process (a Plant is
    immutable; a sweep's runs read the same few files hundreds of times)."""
    got = _PLANTS.get(rig)
    if got is None:
        from pendubot_model import load_plant

        got = _PLANTS[rig] = (load_plant(rig), perturb.physical_params(rig))
    return got


def _controller(rig: str, cfg: Dict):
    from pendubot_control import PendubotController

    key = (rig, tuple(sorted((k, repr(v)) for k, v in cfg.items())))
    ctl = _CACHE.get(key)
    if ctl is None:
        from pendubot_control.parameters import ControllerConfig

        plant = _plant(rig)[0]
        # the configuration pendubot up runs: defaults, the per-plant overlay, then cfg
        ctl = PendubotController(plant, ControllerConfig.for_plant(rig, cfg))
        _CACHE[key] = ctl
    ctl.reset()
    return ctl


def run_point(job) -> Dict:
    """One run (picklable job tuple); returns a result dict."""
    rig, target, criterion, level, run_idx, T, base_cfg = job[:7]
    timing = job[7] if len(job) > 7 else "graph"
    settle_stop = job[8] if len(job) > 8 else True
    res = run_perturbed(rig, target, ((criterion, level),), run_idx, T, base_cfg, timing,
                        settle_stop)
    res.update(criterion=criterion, level=level)
    return res


def run_perturbed(rig: str, target: str, perturbations: Sequence[Tuple[str, float]],
                  run_idx: int, T: float, base_cfg: Dict, timing: str = "graph",
                  settle_stop: bool = True) -> Dict:
    """One run under the ``perturbations`` (criterion, level), applied in order; its seed
    is a function of the rig, target, perturbations and run index alone."""
    key = "|".join(f"{c}|{lv}" for c, lv in perturbations)
    seed = zlib.crc32(f"{rig}|{target}|{key}|{run_idx}".encode())
    rng = random.Random(seed)
    t0 = time.perf_counter()
    cfg = dict(base_cfg)
    cfg["target"] = target
    try:
        plant, phys = _plant(rig)
        # make_perturbation scales its own copy of the physical parameters
        phys = (dict(phys) if phys is not None and
                any(c in perturb.PHYSICAL_NAMES for c, _ in perturbations) else None)
        pert, extra = None, None
        for criterion, level in perturbations:
            pert, extra = make_perturbation(plant, criterion, level, rng, T, phys, pert, extra)
        cfg.update(extra)
        ctl = _controller(rig, cfg)
        x0 = (rng.gauss(0.0, 0.02), rng.gauss(0.0, 0.02), 0.0, 0.0)
        res = perturb.run(plant, ctl, pert, x0=x0, T=T, seed=seed, timing=timing,
                          settle_stop=settle_stop, record=False)
        x_sp = ctl.setpoint[0]
        ok = perturb.success(res, x_sp)
        xe = res["x_end"]
        stopped = res["stopped"]
        err = None
    except Exception as exc:  # a perturbed plant can be invalid (e.g. D not pos. def.)
        ok, xe, stopped, err = False, None, None, f"{type(exc).__name__}: {exc}"
    return {"rig": rig, "target": target, "perturbations": [list(v) for v in perturbations],
            "run": run_idx, "success": bool(ok), "x_end": list(xe) if xe else None,
            "settled_at": stopped, "error": err, "seconds": time.perf_counter() - t0}


def sweep(runs_per_point: int = 2, workers: int = 2, T: float = 10.0,
          config: Optional[Dict] = None, rigs=SEED_RIGS, targets=TARGETS,
          physical_rigs=PHYSICAL_RIGS, criteria=None, timing: str = "graph",
          full_runs: bool = False, executor: str = "local",
          scheduler: Optional[str] = None) -> Dict:
    """Every point ``runs_per_point`` times. A run that has ``perturb.Settled`` at its
    target ends there unless ``full_runs`` (same outcomes, a fraction of the time).
    ``executor``, ``scheduler``: where the runs go (``executor.run_jobs``)."""
    base = {"rate": 500.0}
    base.update(config or {})
    jobs = [(r, t, c, lv, i, T, base, timing, not full_runs)
            for (r, t, c, lv) in points(rigs, targets, physical_rigs, criteria)
            for i in range(runs_per_point)]
    t0 = time.perf_counter()
    results = run_jobs(run_point, jobs, workers, executor, scheduler, desc="robustness")
    wall = time.perf_counter() - t0
    return {"results": results, "wall_s": wall, "runs": len(jobs), "workers": workers,
            "config": base, "T": T, "timing": timing, "full_runs": full_runs,
            "executor": executor,
            "settled_early": sum(r["settled_at"] is not None for r in results),
            "cpu_s": sum(r["seconds"] for r in results)}


def summarise(results: List[Dict]) -> Dict:
    """{(rig, target): {criterion: {level: fraction}}} plus per-(rig, target) scores and
    ``runs``: {(rig, target): {criterion: {level: runs made}}}."""
    table: Dict = {}
    for r in results:
        d = table.setdefault((r["rig"], r["target"]), {}).setdefault(r["criterion"], {})
        d.setdefault(r["level"], []).append(r["success"])
    frac = {k: {c: {lv: sum(v) / len(v) for lv, v in sorted(levels.items())}
                for c, levels in crits.items()} for k, crits in table.items()}
    runs = {k: {c: {lv: len(v) for lv, v in sorted(levels.items())}
                for c, levels in crits.items()} for k, crits in table.items()}
    scores = {}
    for k, crits in frac.items():
        allv = [f for c in crits.values() for f in c.values()]
        scores[k] = sum(allv) / len(allv) if allv else math.nan
    allf = [f for crits in frac.values() for c in crits.values() for f in c.values()]
    overall = sum(allf) / len(allf) if allf else math.nan
    return {"fractions": frac, "scores": scores, "overall": overall, "runs": runs}


# the robustness targets: on every seed rig, at both targets, every point of these passes every run
# (name, criteria, levels)
TARGET_GROUPS = (
    ("every theta +-25 %", perturb.LUMPED_NAMES, (-0.25, 0.25)),
    ("every theta +-12.5 %", perturb.LUMPED_NAMES, (-0.125, 0.125)),
    ("delay >= 20 ms", ("delay",), (0.02, 0.04)),
)


def targets(summary: Dict, rigs: Sequence[str] = SEED_RIGS) -> List[Dict]:
    """The part-5 verdicts (``TARGET_GROUPS``) over the points the sweep ran: per group the
    points at success fraction 1, the points run and the ones below 1 ("rig/target
    criterion level fraction"), and the group's runs and failed runs (a point that fails one
    run in 50 passes 2 runs at most sweeps: the runs say how near the verdict is); a group
    with no point run is left out."""
    out = []
    for name, crits, levels in TARGET_GROUPS:
        ran, fails, runs, failed = 0, [], 0, 0
        for (rig, tgt), table in sorted(summary["fractions"].items()):
            if rig not in rigs:
                continue
            for crit in crits:
                for lv in levels:
                    f = table.get(crit, {}).get(lv)
                    if f is None:
                        continue
                    ran += 1
                    n = summary["runs"][(rig, tgt)][crit][lv]
                    runs += n
                    failed += round((1.0 - f) * n)
                    if f < 1.0:
                        fails.append(f"{rig}/{tgt} {crit} {lv:+g} {f:.2f}")
        if ran:
            out.append({"name": name, "passed": ran - len(fails), "points": ran,
                        "met": not fails, "fails": fails, "runs": runs,
                        "failed_runs": failed})
    return out


def plot(summary: Dict, outdir: str) -> List[str]:
    """One PNG per criterion: success fraction vs level, a line per (rig, target)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(outdir, exist_ok=True)
    files = []
    frac = summary["fractions"]
    for crit, (_levels, unit) in CRITERIA.items():
        fig, ax = plt.subplots(figsize=(6, 3.5))
        any_line = False
        for (rig, tgt), crits in sorted(frac.items()):
            if crit not in crits:
                continue
            d = dict(crits[crit])
            nominal = crits.get("nominal", {}).get(0.0)
            if crit not in ("actuator", "vel_noise", "pulses") and nominal is not None:
                d.setdefault(0.0, nominal)
            xs = sorted(d)
            ax.plot(xs, [d[v] for v in xs], marker="o", label=f"{rig} {tgt}")
            any_line = True
        if not any_line:
            plt.close(fig)
            continue
        ax.set_xlabel(f"{crit} ({unit})")
        ax.set_ylabel("success fraction")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"robustness: {crit}")
        fig.tight_layout()
        path = os.path.join(outdir, f"robustness_{crit}.png")
        fig.savefig(path, dpi=90)
        plt.close(fig)
        files.append(path)
    return files
