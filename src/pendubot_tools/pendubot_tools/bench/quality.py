"""Control-quality metrics per rig and target, from the pure closed loop and from the ROS
graph, side by side.

pure: pendubot_control.sim.run (the controller library's own closed loop), T s from hanging
      down, metrics on (t, x_hat, u in N*m) per control step.
ROS:  the sim node + the controller node in an isolated domain (both run by
      ros_probe.node_workaround; the sim without the supervisor's enable, require_enable
      false, so the controller drives it alone), recorded by ros_probe record; the
      controller starts idle and the recorder switches it to the trial's mode once it hears
      it; metrics on controller/state (stamp, x_hat, effort; state_rate 0: every step) from
      that switch on. The sim publishes joint_states at the rig's sample rate (as pendubot up).
Both build the controller as pendubot up does: defaults, the per-rig overlay, then ``config``.
Both use the state ESTIMATE x_hat (the only velocity the graph has) and u in N*m.
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from typing import Dict, List, Optional

import numpy as np

from . import metrics, procs


def pure(rig: str, target: str, T: float = 10.0, config: Optional[Dict] = None) -> Dict:
    from pendubot_control import closed_loop as sim
    from pendubot_control.parameters import ControllerConfig
    from pendubot_control import PendubotController
    from pendubot_model import load_plant

    p = load_plant(rig)
    cfg = {"rate": 500.0, "target": target}
    cfg.update(config or {})
    ctl = PendubotController(p, ControllerConfig.for_plant(rig, cfg))
    t0 = time.perf_counter()
    r = sim.run(p, ctl, T=T)
    x_sp = ctl.setpoint[0]
    m = metrics.all_metrics(r["t"], r["x_hat"], np.asarray(r["u"]) * p.input_gain, x_sp,
                            modes=r["mode"])
    m["score"] = metrics.composite_score(m, rig, target)
    m["_true_state_swingup_time"] = metrics.swingup_time(r["t"], r["x"], x_sp)
    m["_final_mode"] = r["mode"][-1]
    m["_seconds"] = time.perf_counter() - t0
    return m


def ros(rig: str, target: str, T: float = 10.0, config: Optional[Dict] = None,
        log_dir: Optional[str] = None) -> Dict:
    log_dir = log_dir or tempfile.mkdtemp(prefix="pendubot_bench_quality_")
    env = procs.isolated_env()
    cfg = {"rate": 500.0, "target": target, "plant": rig}
    cfg.update(config or {})
    out_json = os.path.join(log_dir, f"rec_{rig}_{target}.json")
    ready = out_json + ".ready"
    # the controller starts idle and the recorder starts its trial once it has heard it, as
    # pendubot up does: a controller/state discovered late would cut the swing-up off the
    # record
    start_mode = str(cfg.pop("start_mode", "swingup"))
    rec_cmd = procs.python_module("pendubot_tools.bench.ros_probe", "record", "--seconds",
                                  str(T + 1.0), "--out", out_json, "--ready", ready,
                                  "--start-mode", start_mode)
    rec = subprocess.Popen(rec_cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, start_new_session=True)
    sim = procs.start(procs.python_module(
        "pendubot_tools.bench.ros_probe", "node", "pendubot_sim.sim_node:SimNode",
        "--ros-args", "-p", f"plant:={rig}", "-p", "command_timeout:=0.05",
        "-p", "require_enable:=false"), env, os.path.join(log_dir, f"sim_{rig}_{target}.log"))
    ctl = None
    try:
        deadline = time.monotonic() + 40
        while not os.path.exists(ready) and time.monotonic() < deadline and rec.poll() is None:
            time.sleep(0.05)
        from pendubot_control.parameters import overlay_path

        args = ["--ros-args"]
        ov = overlay_path(rig)
        if ov is not None:  # the per-rig overlay, as pendubot up passes it
            args += ["--params-file", str(ov)]
        for k, v in {**cfg, "start_mode": "idle", "state_rate": 0.0}.items():
            args += ["-p", f"{k}:={v}"]
        ctl = procs.start(procs.python_module("pendubot_tools.bench.ros_probe", "node",
                                              "pendubot_control.controller_node:ControllerNode",
                                              *args), env,
                          os.path.join(log_dir, f"controller_{rig}_{target}.log"))
        rec.wait(timeout=T + 60)
    finally:
        for p in (ctl, sim):
            if p is not None:
                procs.stop(p)
        if rec.poll() is None:
            procs.stop(rec)
    try:
        data = json.load(open(out_json))
    except (OSError, ValueError):
        return {"error": f"no recording ({rec.stderr.read()[-300:] if rec.stderr else ''})"}
    if "error" in data:
        return {"error": f"{data['error']} (logs in {log_dir})"}
    cs = data["controller_state"]
    while cs and cs[0][1] == "idle":  # published before the mode switch was served
        cs = cs[1:]
    if cs and cs[0][1] != start_mode:
        return {"error": f"the record starts in {cs[0][1]}, not {start_mode} (logs in {log_dir})"}
    if len(cs) < 10:
        return {"error": f"only {len(cs)} controller/state messages (logs in {log_dir})"}
    t = np.array([c[0] for c in cs])
    t = t - t[0]
    keep = t <= T
    xh = np.array([c[2:6] for c in cs])[keep]
    x_sp = cs[-1][6:10]
    u = np.array([c[11] for c in cs])[keep]
    m = metrics.all_metrics(t[keep], xh, u, x_sp, modes=[c[1] for c in cs][:int(keep.sum())])
    m["score"] = metrics.composite_score(m, rig, target)
    m["_first_mode"], m["_final_mode"] = cs[0][1], cs[-1][1]
    m["_steps"] = int(keep.sum())
    m["_step_rate"] = float(keep.sum() / max(t[keep][-1], 1e-9))
    return m


def run(rigs: List[str], targets: List[str], T: float = 10.0, with_ros: bool = True,
        config: Optional[Dict] = None) -> Dict:
    rows = []
    log_dir = tempfile.mkdtemp(prefix="pendubot_bench_quality_")
    for rig in rigs:
        for tgt in targets:
            row = {"rig": rig, "target": tgt, "pure": pure(rig, tgt, T, config)}
            if with_ros:
                row["ros"] = ros(rig, tgt, T, config, log_dir)
                if "error" not in row["ros"]:
                    row["agreement"] = {k: metrics.agreement(row["pure"][k], row["ros"][k])
                                        for k in metrics.METRIC_NAMES}
            rows.append(row)
    return {"T": T, "rows": rows, "log_dir": log_dir}


def table(res: Dict) -> str:
    def f(v):
        if v is None:
            return "  never"
        if isinstance(v, str):
            return f"{v:>7}"
        return f"{v:7.3f}"
    head = ("rig/target               src  | swingup settle  max|u|  Σ|Δq1u|  ∫|u|dt  Σu²Δt  "
            "std(Δu) bal.std  Σq̇²Δt |  score | mode")
    lines = [head]
    for r in res["rows"]:
        for src in ("pure", "ros", "agreement"):
            m = r.get(src)
            if m is None:
                continue
            name = f"{r['rig']}/{r['target']}"
            if "error" in m:
                lines.append(f"{name:<24} {src:<4} | ERROR {m['error'][:90]}")
                continue
            vals = " ".join(f(m.get(k)) for k in metrics.METRIC_NAMES)
            score = f(m.get("score")) if src != "agreement" else "       "
            lines.append(f"{name:<24} {src[:4]:<4} | {vals} | {score} | "
                         f"{m.get('_final_mode', '')}")
    lines.append("(agreement rows: |pure - ros| / max(|pure|, |ros|); 1.0 = one of them never got there;"
                 " bal.std: std(Δu) over the final balance phase; score: metrics.composite_score,"
                 " 1.0 = the default swing-up's reference figures, lower is better)")
    return "\n".join(lines)
