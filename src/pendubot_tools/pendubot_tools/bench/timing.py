"""Swing-up under the graph's timing randomness: a Monte Carlo on the pure closed loop
(``pendubot bench timing``; no ROS, parallel over processes).

Each run starts from hanging down with a uniform random offset (``x0``, rad, on both angles;
0 = exactly at rest, as the sim node resets), draws the transport delays uniformly from
0.5-3 ms each way, a timer phase, exponential scheduling jitter of mean ``jitter`` s on every
sample, command and timer tick, and drops 1 % of the samples (``pendubot_control.sim.run``).
A run passes as ``pendubot up`` judges a trial: its LAST catch (entry into balance) is within
5 s, it ends in balance with both angles within 0.3 rad, and in balance the shoulder never
leaves the supervisor's 1 rad bound (0.9 rad here, for margin).
"""
from __future__ import annotations

import random
import time
from typing import Dict, List, Optional, Sequence

from .executor import run_jobs

RIGS = ("block1996_energy", "kourtikakis2014", "quanser_mck")


def one(rig: str, rate: float, seed: int, x0: float = 0.02, jitter: float = 0.001,
        trigger: str = "sample", config: Optional[Dict] = None, T: float = 7.0) -> Dict:
    import numpy as np

    from pendubot_control import closed_loop as sim
    from pendubot_control.parameters import ControllerConfig
    from pendubot_control import PendubotController
    from pendubot_model import load_plant

    rnd = random.Random(seed)
    p = load_plant(rig)
    cfg = dict(config or {})
    cfg.update({"rate": float(rate), "trigger": trigger})
    c = PendubotController(p, ControllerConfig.for_plant(rig, cfg))
    start = (rnd.uniform(-x0, x0), rnd.uniform(-x0, x0), 0.0, 0.0)
    r = sim.run(p, c, x0=start, T=T, phase=rnd.uniform(0.0, 0.005),
                meas_delay=rnd.uniform(0.0005, 0.003), input_delay=rnd.uniform(0.0005, 0.003),
                jitter=jitter, drop=0.01 if jitter > 0 else 0.0, seed=seed)
    modes = r["mode"]
    bal = np.array([m == "balance" for m in modes])
    entries = np.nonzero(bal & ~np.concatenate(([False], bal[:-1])))[0]
    last = float(r["t"][entries[-1]]) if len(entries) else None
    xs = c.setpoint[0]
    err = np.abs(np.remainder(r["x"][:, :2] - np.asarray(xs[:2]) + np.pi, 2 * np.pi) - np.pi)
    over = bool((err[bal, 0] > 0.9).any()) if bal.any() else False
    ok = (bool(bal[-1]) and last is not None and last <= 5.0 and not over
          and bool((err[-1] < 0.3).all()))
    return {"rig": rig, "rate": rate, "seed": seed, "ok": ok, "catch_s": last,
            "catches": int(len(entries)), "supervisor_bound": over}


def _one(kw):
    try:
        return one(**kw)
    except Exception as exc:  # a run that raises is a failed run, with the reason kept
        return {"rig": kw["rig"], "rate": kw["rate"], "seed": kw["seed"], "ok": False,
                "catch_s": None, "catches": 0, "supervisor_bound": False, "error": repr(exc)}


def run(rigs: Sequence[str] = RIGS, rates: Sequence[float] = (200.0, 500.0, 1250.0),
        runs: int = 24, x0: float = 0.02, jitter: float = 0.001, trigger: str = "sample",
        workers: int = 2, config: Optional[Dict] = None, executor: str = "local",
        scheduler: Optional[str] = None) -> Dict:
    jobs = [dict(rig=rig, rate=float(rate), seed=s, x0=x0, jitter=jitter, trigger=trigger,
                 config=config) for rig in rigs for rate in rates for s in range(runs)]
    t0 = time.perf_counter()
    results = run_jobs(_one, jobs, workers, executor, scheduler, desc="timing")
    return {"results": results, "wall_s": time.perf_counter() - t0, "runs": len(results),
            "x0": x0, "jitter": jitter, "trigger": trigger, "config": config or {}}


def table(res: Dict) -> str:
    rows: Dict[tuple, List[Dict]] = {}
    for r in res["results"]:
        rows.setdefault((r["rig"], r["rate"]), []).append(r)
    lines = [f"x0 +-{res['x0']:g} rad, jitter mean {1e3 * res['jitter']:g} ms, trigger "
             f"{res['trigger']}, config {res['config'] or 'as pendubot up (defaults + overlay)'}",
             "| rig | rate Hz | pass | last catch median s | max s | runs with > 1 catch |",
             "|---|---|---|---|---|---|"]
    total = ok_all = 0
    for (rig, rate), rr in rows.items():
        ok = [r for r in rr if r["ok"]]
        ts = sorted(r["catch_s"] for r in ok)
        med = f"{ts[len(ts) // 2]:.2f}" if ts else "-"
        mx = f"{ts[-1]:.2f}" if ts else "-"
        multi = sum(1 for r in rr if r["catches"] > 1)
        lines.append(f"| {rig} | {rate:g} | {len(ok)}/{len(rr)} | {med} | {mx} | {multi} |")
        total += len(rr)
        ok_all += len(ok)
    errs = [r for r in res["results"] if r.get("error")]
    lines.append(f"{ok_all}/{total} passed, {res['runs']} runs in {res['wall_s']:.1f} s"
                 + (f"; {len(errs)} raised, e.g. {errs[0]['error']}" if errs else ""))
    return "\n".join(lines)
