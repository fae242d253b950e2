"""``pendubot bench {loop,sim,quality,robustness,map,timing,cpu,soak,jitter,startup,all}``:
print tables; ``--json`` adds one JSON line (the full result). See docs/benchmarks.md."""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
from typing import Dict, List


def machine() -> Dict:
    cpu = ""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"nproc": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "loadavg": os.getloadavg()}


def _kv(items: List[str]) -> Dict:
    out = {}
    for it in items or []:
        k, _, v = it.partition("=")
        try:
            out[k] = json.loads(v)
        except ValueError:
            out[k] = v
    return out


def _check_set(a) -> "str | None":
    """Why the command's ``--set`` values are refused, or None: the configuration built once
    up front for each rig and target the command runs, as the controller builds it
    (defaults, the rig's overlay, the target unless ``--set`` gives one, the values;
    ``ControllerConfig`` checks names, types and ranges, ``PendubotController`` what needs
    the model), so a bad value stops the command before anything runs instead of failing
    every run that uses it."""
    if not getattr(a, "set", None):
        return None
    from pendubot_control import PendubotController
    from pendubot_control.parameters import ControllerConfig
    from pendubot_model import load_plant

    values = _kv(a.set)
    try:
        ControllerConfig(values)   # names, types, ranges: the same for every rig
    except ValueError as exc:
        return f"--set: {exc}"
    rigs = [r for r in (getattr(a, "plants", "") or "").split(",") if r]
    if not rigs:
        from .robustness import SEED_RIGS

        rigs = list(SEED_RIGS)
    targets = [None]
    if hasattr(a, "targets") and "target" not in values:
        from .robustness import TARGETS

        # a bad --targets is the command's to report, not --set's
        targets = [t for t in (a.targets or "").split(",") if t in TARGETS] or list(TARGETS)
    for rig in rigs:
        try:
            plant = load_plant(rig)
        except Exception:  # noqa: BLE001 - a bad plant is the command's to report, not --set's
            continue
        for target in targets:
            each = values if target is None else {**values, "target": target}
            try:
                PendubotController(plant, ControllerConfig.for_plant(rig, each))
            except ValueError as exc:
                where = ([f"plant {rig}"] if len(rigs) > 1 else []) + \
                    ([f"target {target}"] if len(targets) > 1 else [])
                return f"--set: {exc}" + (f" ({', '.join(where)})" if where else "")
    return None


def _emit(name: str, text: str, result: Dict, as_json: bool) -> None:
    m = machine()
    print(f"== pendubot bench {name}  ({m['nproc']} x {m['cpu']}, Python {m['python']}, "
          f"{m['date']}, load {m['loadavg'][0]:.2f})")
    print(text)
    if as_json:
        print(json.dumps({"bench": name, "machine": m, "result": result}, default=str))


def cmd_loop(a) -> int:
    from . import loopbench

    rates = [float(r) for r in a.rates.split(",")]
    res = loopbench.run(rates, a.seconds, a.thread_priority)
    _emit("loop", loopbench.table(res), res, a.json)
    return 0


def cmd_sim(a) -> int:
    from . import simbench

    p = simbench.pure(a.plant, seconds=a.pure_seconds)
    lines = [f"pure model, h = 1 ms, plant {p['plant']}:",
             f"  Integrator.step (scalar RK4): {p['integrator_steps_per_s']:10.0f} steps/s = "
             f"{p['integrator_rtf']:6.1f} x real time",
             f"  plain numpy RK4 (linalg.solve): {p['numpy_steps_per_s']:8.0f} steps/s = "
             f"{p['numpy_rtf']:6.1f} x real time   (speed-up {p['speedup']:.1f}x)",
             f"  target >= 200 x real time: {'MET' if p['met'] else 'NOT MET'}"]
    res = {"pure": p}
    if not a.no_node:
        n = simbench.node(a.plant, seconds=a.seconds)
        res["node"] = n
        if "error" in n:
            lines.append(f"sim node: ERROR {n['error']}")
        else:
            d = n["diagnostics"][-1] if n["diagnostics"] else {}
            lines += [f"sim node ({n.get('mode', '')}), {n['window_s']:.1f} s window:",
                      f"  joint_states {n['sample_rate']:.1f} Hz (median period "
                      f"{1e3 * n['median_sample_period']:.3f} ms), missed samples "
                      f"{n['missed_samples']}, max gap {1e3 * n['max_gap']:.2f} ms, CPU "
                      f"{100 * n['cpu_sim']:.1f} %",
                      f"  /diagnostics: step_rate_achieved {d.get('step_rate_achieved', '-')} of "
                      f"{d.get('step_rate_nominal', '-')}, late_steps {d.get('late_steps', '-')}, "
                      f"dropped_steps {d.get('dropped_steps', '-')}, rtf "
                      f"{d.get('real_time_factor_achieved', '-')}"]
    _emit("sim", "\n".join(lines), res, a.json)
    return 0


def cmd_quality(a) -> int:
    from . import quality

    res = quality.run(a.plants.split(","), a.targets.split(","), a.seconds,
                      with_ros=not a.no_ros, config=_kv(a.set))
    _emit("quality", quality.table(res), res, a.json)
    return 0


def robustness_table(summary: Dict) -> str:
    from .robustness import CRITERIA

    lines = []
    for (rig, tgt), crits in sorted(summary["fractions"].items()):
        lines.append(f"{rig} / {tgt}: score {summary['scores'][(rig, tgt)]:.2f}")
        for crit in ["nominal"] + list(CRITERIA):
            if crit not in crits:
                continue
            cells = "  ".join(f"{lv:g}:{f:.2f}" for lv, f in crits[crit].items())
            fails = [lv for lv, f in crits[crit].items() if f < 1.0]
            lines.append(f"  {crit:<12} {cells}" + (f"   <- fails at {fails}" if fails else ""))
    lines.append(f"OVERALL SCORE (mean success fraction over all points): {summary['overall']:.3f}")
    return "\n".join(lines)


def cmd_robustness(a) -> int:
    from . import robustness

    kw = {}
    if a.plants:
        kw["rigs"] = a.plants.split(",")
        kw["physical_rigs"] = [r for r in robustness.PHYSICAL_RIGS if r in kw["rigs"]]
    if a.targets:
        kw["targets"] = a.targets.split(",")
    if a.criteria:
        kw["criteria"] = a.criteria.split(",")
    res = robustness.sweep(a.runs_per_point, a.workers, a.seconds, _kv(a.set),
                           timing=a.timing, full_runs=a.full_runs, executor=a.executor,
                           scheduler=a.scheduler, **kw)
    summary = robustness.summarise(res["results"])
    files = robustness.plot(summary, a.plot_dir) if a.plot_dir else []
    text = robustness_table(summary)
    verdicts = robustness.targets(summary)
    for v in verdicts:
        text += (f"\ntarget, {v['name']} (seed rigs, every run): {v['passed']}/{v['points']} "
                 f"points: {'MET' if v['met'] else 'NOT MET'}"
                 + (f" ({'; '.join(v['fails'])})" if v["fails"] else "")
                 + f"; {v['failed_runs']} of {v['runs']} runs failed")
    text += (f"\n{res['runs']} runs ({a.timing} timing) on {res['workers']} workers "
             f"({a.executor}) in "
             f"{res['wall_s']:.1f} s "
             f"(CPU {res['cpu_s']:.1f} s; target < 120 s: "
             f"{'MET' if res['wall_s'] < 120 else 'NOT MET'}); plots: {a.plot_dir or '-'}")
    text += (f"\n{res['settled_early']} runs settled at the target before {a.seconds:g} s and "
             f"ended there" + (" (--full-runs: none ended early)" if a.full_runs else
                               " (--full-runs simulates every second)"))
    errs = [r for r in res["results"] if r["error"]]
    if errs:
        text += f"\n{len(errs)} runs raised, e.g. {errs[0]['rig']} {errs[0]['criterion']} " \
                f"{errs[0]['level']}: {errs[0]['error']}"
    out = {"summary": {"fractions": {f"{k[0]}/{k[1]}": v for k, v in summary["fractions"].items()},
                       "scores": {f"{k[0]}/{k[1]}": v for k, v in summary["scores"].items()},
                       "overall": summary["overall"]},
           "wall_s": res["wall_s"], "runs": res["runs"], "config": res["config"],
           "timing": a.timing, "full_runs": a.full_runs,
           "settled_early": res["settled_early"], "plots": files, "targets": verdicts,
           "outcomes": [[r["rig"], r["target"], r["criterion"], r["level"], r["run"],
                         r["success"]] for r in res["results"]]}
    _emit("robustness", text, out, a.json)
    return 0


def cmd_timing(a) -> int:
    from . import timing

    res = timing.run(a.plants.split(","), [float(r) for r in a.rates.split(",")], a.runs,
                     a.x0, a.jitter, a.trigger, a.workers, _kv(a.set), a.executor,
                     a.scheduler)
    _emit("timing", timing.table(res), res, a.json)
    return 0 if all(r["ok"] for r in res["results"]) or not a.check else 1


def cmd_map(a) -> int:
    from . import robustmap

    try:
        x = robustmap.parse_axis(a.x)
        y = robustmap.parse_axis(a.y) if a.y else None
    except ValueError as exc:
        print(f"pendubot bench map: {exc}", file=sys.stderr)
        return 2
    if a.compare and len(a.compare) != 2:
        print("pendubot bench map: --compare takes exactly two configurations "
              "(--compare K=V[,K=V...] --compare K=V[,K=V...])", file=sys.stderr)
        return 2
    common = _kv(a.set)
    configs = [("", common)]
    if a.compare:
        configs = []
        for c in a.compare:
            cfg = dict(common)
            cfg.update(_kv([kv for kv in c.split(",") if kv]))
            configs.append((c, cfg))
        for label, cfg in configs:
            why = _check_set(argparse.Namespace(
                set=[f"{k}={json.dumps(v)}" for k, v in cfg.items()], plants=a.plants))
            if why is not None:
                print(f"pendubot bench map: --compare {label}: {why}", file=sys.stderr)
                return 2
    res = robustmap.run(a.plants.split(","), a.targets.split(","), x, y, a.runs, a.seconds,
                        configs, a.workers, a.executor, a.scheduler, a.timing)
    files = robustmap.write(res, a.out_dir) if a.out_dir else []
    text = robustmap.table(res) + f"\nfiles: {', '.join(files) or '-'}"
    out = {"rows": robustmap.rows(res), "files": files, "wall_s": res["wall_s"],
           "runs": len(res["results"]), "executor": a.executor}
    _emit("map", text, out, a.json)
    return 0


def _executor_args(p) -> None:
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local: a process pool of --workers (default); dask: a Dask "
                        "cluster (a LocalCluster of --workers, or --scheduler's)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (--executor dask)")


def cmd_cpu(a) -> int:
    from . import cpu

    if a.side_by_side and a.view:
        print("bench cpu: --side-by-side and --view do not go together", file=sys.stderr)
        return 2
    res = cpu.run(a.plant or list(cpu.RIGS), a.skip, a.window, a.attempts, a.view, a.repeat,
                  a.side_by_side, a.pair_normal)
    _emit("cpu", cpu.table(res), res, a.json)
    return 0 if not any(r.get("error") for r in res["rigs"]) else 1


def cmd_soak(a) -> int:
    from . import soak

    res = soak.run(a.plant or list(soak.RIGS), a.conditions.split(","), a.duration,
                   not a.no_probe)
    _emit("soak", soak.table(res), res, a.json)
    return 0 if all(r.get("ok") or r.get("skipped") for r in res["runs"]) else 1


def cmd_jitter(a) -> int:
    from . import jitter

    probe = jitter.Probe(a.priority, a.period, a.duration, a.threshold)
    probe.wait()
    if probe.summary is None:
        print(f"pendubot bench jitter: the probe failed: {probe.error}", file=sys.stderr)
        return 1
    stalls = probe.stalls
    summary = dict(probe.summary, priority=a.priority, fifo=probe.error or "",
                   late_wakeups=stalls,
                   stalls_over_1ms=sum(1 for _, late in stalls if late >= 1e-3))
    _emit("jitter", jitter.table(summary), summary, a.json)
    return 0


def cmd_startup(a) -> int:
    from . import startup

    res = startup.run(a.plant or ["block1996_energy"], a.repeat, a.duration)
    _emit("startup", startup.table(res), res, a.json)
    return 0 if not any("error" in r for r in res["runs"]) else 1


def cmd_all(a) -> int:
    rc = 0
    for argv in (["sim"], ["loop"], ["cpu"], ["quality"],
                 ["robustness", "--plot-dir", a.plot_dir]):
        rc |= main(argv + (["--json"] if a.json else []))
    return rc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pendubot bench", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)

    def add(name, fn, help_):
        p = sub.add_parser(name, help=help_)
        p.add_argument("--json", action="store_true", help="also print one JSON line")
        p.set_defaults(fn=fn)
        return p

    p = add("loop", cmd_loop, "sensor -> command latency and jitter: controller vs bare echo")
    p.add_argument("--rates", default="200,500,1000,1250")
    p.add_argument("--seconds", type=float, default=5.0, help="measurement window per path")
    p.add_argument("--thread-priority", type=int, default=0,
                   help="SCHED_FIFO priority for every process of the bench (0 = normal)")
    p = add("sim", cmd_sim, "RK4 speed vs numpy; sim node achieved rate")
    p.add_argument("--plant", default="block1996_energy")
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--pure-seconds", type=float, default=2.0)
    p.add_argument("--no-node", action="store_true")
    p = add("quality", cmd_quality, "swing-up/settling/effort metrics, pure and ROS graph")
    p.add_argument("--plants", default="block1996_energy,kourtikakis2014,quanser_mck")
    p.add_argument("--targets", default="top,mid")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--no-ros", action="store_true")
    p.add_argument("--set", action="append", help="controller parameter KEY=VALUE")
    p = add("robustness", cmd_robustness, "success fraction under perturbations (pure, parallel)")
    p.add_argument("--runs-per-point", type=int, default=2)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--plants", default="")
    p.add_argument("--targets", default="")
    p.add_argument("--criteria", default="")
    p.add_argument("--plot-dir", default="runs/bench")
    p.add_argument("--set", action="append", help="controller parameter KEY=VALUE")
    p.add_argument("--timing", choices=("graph", "synchronous"), default="graph",
                   help="graph: the ROS graph's sampling and transport (sim.run, default); "
                        "synchronous: sampled at the controller rate, no delays (faster)")
    p.add_argument("--full-runs", action="store_true",
                   help="simulate every run to the end (by default a run that has settled "
                        "at its target for good ends there: perturb.Settled)")
    _executor_args(p)
    p = add("map", cmd_map, "robustness map: success fraction over a grid of one or two "
                            "perturbations (pure, parallel; PNG, JSON, CSV)")
    p.add_argument("--x", required=True, metavar="NAME=LO:HI:N",
                   help="first axis, e.g. theta3=-30%%:30%%:13 (bench robustness's "
                        "perturbations, or torque_limit)")
    p.add_argument("--y", default=None, metavar="NAME=LO:HI:N",
                   help="second axis, e.g. delay=0:40ms:9 (none: a curve)")
    p.add_argument("--runs", type=int, default=4, help="seeded runs per cell")
    p.add_argument("--plants", default="block1996_energy,kourtikakis2014,quanser_mck")
    p.add_argument("--targets", default="top")
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--set", action="append", help="controller parameter KEY=VALUE (both "
                                                  "configurations with --compare)")
    p.add_argument("--compare", action="append", metavar="K=V[,K=V...]",
                   help="twice: two controller configurations, mapped side by side with "
                        "their difference")
    p.add_argument("--timing", choices=("graph", "synchronous"), default="graph")
    p.add_argument("--out-dir", default="runs/map", help="where the PNG/JSON/CSV go "
                                                         "('' = none)")
    _executor_args(p)
    p = add("timing", cmd_timing, "swing-up success under randomised graph timing (pure, parallel)")
    p.add_argument("--plants", default="block1996_energy,kourtikakis2014,quanser_mck")
    p.add_argument("--rates", default="200,500,1250")
    p.add_argument("--runs", type=int, default=24, help="runs per rig and rate")
    p.add_argument("--x0", type=float, default=0.02, help="start offset bound, rad")
    p.add_argument("--jitter", type=float, default=0.001, help="mean scheduling jitter, s")
    p.add_argument("--trigger", default="sample", choices=("sample", "timer"))
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--check", action="store_true", help="exit 1 unless every run passed")
    p.add_argument("--set", action="append", help="controller parameter KEY=VALUE")
    _executor_args(p)
    p = add("cpu", cmd_cpu, "CPU of the whole `pendubot up` graph vs a bare rclpy pair")
    p.add_argument("--plant", action="append",
                   help="rig (repeatable; default block1996_energy and kourtikakis2014)")
    p.add_argument("--skip", type=float, default=5.0,
                   help="s after the trial start before the graph's window (the swing-up)")
    p.add_argument("--window", type=float, default=8.0, help="measurement window, s")
    p.add_argument("--attempts", type=int, default=1,
                   help="graph runs per rig until one is in balance through its window")
    p.add_argument("--repeat", type=int, default=1,
                   help="rounds of graph then pair per rig; the median round's ratio is the "
                        "verdict")
    p.add_argument("--side-by-side", action="store_true",
                   help="graph and pair at the same time, --repeat windows each measuring both "
                        "(the machine's drift cancels in the ratio)")
    p.add_argument("--pair-normal", action="store_true",
                   help="the pair at normal scheduling (default: at the sim's and the "
                        "controller's SCHED_FIFO priorities where permitted, as the graph)")
    p.add_argument("--view", action="store_true",
                   help="with `up --view` and a Foxglove client subscribed to all of it")
    p = add("soak", cmd_soak, "loop health over a long balance: torque dropouts, command "
                              "gaps, compute time; quiet, one core busy, stock ros2 tools beside")
    p.add_argument("--plant", action="append",
                   help="rig (repeatable; default block1996_energy and kourtikakis2014)")
    p.add_argument("--conditions", default="quiet,busy,tools")
    p.add_argument("--duration", type=float, default=60.0, help="s of trial per run")
    p.add_argument("--no-probe", action="store_true",
                   help="without the jitter probe beside each run (bench jitter)")
    p = add("jitter", cmd_jitter, "the machine's own wake-up latency: a SCHED_FIFO process "
                                  "sleeping to deadlines, how late it wakes")
    p.add_argument("--duration", type=float, default=60.0, help="s")
    p.add_argument("--period", type=float, default=1e-3, help="s between deadlines")
    p.add_argument("--priority", type=int, default=90, help="SCHED_FIFO priority (0: normal)")
    p.add_argument("--threshold", type=float, default=0.5e-3,
                   help="wake-ups later than this (s) are listed")
    p = add("startup", cmd_startup, "how long pendubot up takes to start a trial and to "
                                    "stop after it")
    p.add_argument("--plant", action="append", help="rig (repeatable; default block1996_energy)")
    p.add_argument("--repeat", type=int, default=5, help="runs per rig")
    p.add_argument("--duration", type=float, default=1.0, help="s of trial per run")
    p = add("all", cmd_all, "sim, loop, cpu, quality, robustness with defaults")
    p.add_argument("--plot-dir", default="runs/bench")
    a = ap.parse_args(argv)
    if getattr(a, "scheduler", None) and a.executor != "dask":
        print(f"pendubot bench {a.cmd}: --scheduler needs --executor dask", file=sys.stderr)
        return 2
    why = _check_set(a)
    if why is not None:
        print(f"pendubot bench {a.cmd}: {why}", file=sys.stderr)
        return 2
    return a.fn(a)


if __name__ == "__main__":
    sys.exit(main())
