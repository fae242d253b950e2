"""Sensor -> command latency of the real controller node against a bare rclpy echo pair.

For each rate R, three windows in fresh isolated domains, one after the other (never
concurrently: the machine has 2 cores):

  bare-event  stimulus -> echo answering each sample at once      (transport + rclpy floor)
  bare-timer  stimulus -> echo answering from a timer at R with the newest sample
              (the same structure as the controller: includes the timer phase)
  real        stimulus -> the INSTALLED controller executable (rate R, start_mode balance,
              the held state at its setpoint, so it stays in balance); its reply is the
              effort_command the plant takes, so this is the whole path from a sample to
              the torque command at the plant (one hop after the sample: the design's least)

latency = receive time of the reply - header.stamp of the sample it answers (both ROS system
time on one machine). The real and bare-timer figures include up to one period of timer
phase (the sample waits for the next tick). Phase-free for the real node: controller/state
gives latency_in (sample receipt - stamp, measured in the node's callback) and compute_time
(step + command publish); phase_free = latency_in + compute_time + one bare return leg
(bare-event p50 / 2) - an estimate, labelled as such.
"""
from __future__ import annotations

import math
import os
import tempfile
from typing import Dict, List

import numpy as np

from . import procs
from .metrics import percentiles

PLANT = "block1996_energy"


def _ms(d: Dict) -> Dict:
    return {k: (v * 1e3 if k != "n" else v) for k, v in d.items()}


def _summary(res: Dict, rate: float, fresh_only: bool = False) -> Dict:
    if "error" in res:
        return {"error": res["error"]}
    lat = res["latency"]
    per = [p for p in res.get("period", []) if p > 0]
    Ts = 1.0 / rate
    jit = [abs(p - Ts) for p in per]
    out = {
        "latency_ms": _ms(percentiles(lat)),
        "period_ms": _ms(percentiles(per)) if per else None,
        "jitter_ms": _ms(percentiles(jit)) if jit else None,
        "period_std_ms": float(np.std(per)) * 1e3 if per else None,
        "stimulus_rate": res["stimulus_rate"], "reply_rate": res["reply_rate"],
        "cpu": res["cpu"], "stimulus_pid": res["stimulus_pid"],
    }
    if res.get("compute_time"):
        out["compute_ms"] = _ms(percentiles(res["compute_time"]))
        out["latency_in_ms"] = _ms(percentiles(res["state_latency"]))
    return out


def bench_rate(rate: float, seconds: float, log_dir: str, priority: int = 0) -> Dict:
    out: Dict = {"rate": rate}
    # bare pair, event and timer
    for mode in ("event", "timer"):
        env = procs.isolated_env()
        echo = procs.start(procs.python_module("pendubot_tools.bench.ros_probe", "echo",
                                               "--mode", mode, "--rate", str(rate),
                                               "--reply-topic", "bench/echo"), env,
                           os.path.join(log_dir, f"echo_{mode}_{rate:g}.log"))
        try:
            res = procs.stimulus(env, rate, seconds, "bench/echo", [echo.pid],
                            ("--echo-period",) if mode == "timer" else ())
        finally:
            procs.stop(echo)
        s = _summary(res, rate)
        if "cpu" in s:
            s["cpu_echo"] = s["cpu"].get(str(echo.pid))
            s["cpu_stimulus"] = s["cpu"].get(str(s["stimulus_pid"]))
        out[f"bare_{mode}"] = s
    # the real controller: as installed, and the same node class with the spin workaround
    exe = procs.executable("pendubot_control", "controller")
    if exe is None:
        out["real_installed"] = {"error": "controller executable not installed (tools/setup.sh)"}
    ros_args = ["--ros-args", "-p", f"plant:={PLANT}", "-p", f"rate:={float(rate)}",
                "-p", "start_mode:=balance", "-p", "estimator:=kalman", "-p", "state_rate:=100.0",
                "-p", f"thread_priority:={int(priority)}"]
    for key, cmd in (("real_installed", [exe] + ros_args if exe else None),
                     ("real", procs.python_module("pendubot_tools.bench.ros_probe", "node",
                                                  "pendubot_control.controller_node:ControllerNode",
                                                  *ros_args))):
        if cmd is None:
            continue
        env = procs.isolated_env()
        ctl = procs.start(cmd, env, os.path.join(log_dir, f"controller_{key}_{rate:g}.log"))
        try:
            res = procs.stimulus(env, rate, seconds, "effort_command", [ctl.pid],
                            ("--controller-state", "--state", f"{math.pi},0,0,0",
                             "--discovery-timeout", "8" if key == "real_installed" else "20"))
        finally:
            procs.stop(ctl)
        if key == "real_installed":
            s = _summary(res, rate)
            if "cpu" in s:
                s["cpu_controller"] = s["cpu"].get(str(ctl.pid))
            out[key] = s
    s = _summary(res, rate)
    if "cpu" in s:
        s["cpu_controller"] = s["cpu"].get(str(ctl.pid))
        s["cpu_stimulus"] = s["cpu"].get(str(s["stimulus_pid"]))
        be = out["bare_event"].get("latency_ms", {}).get("p50", math.nan)
        if res.get("compute_time"):
            lin = np.asarray(res["state_latency"])
            ct = np.asarray(res["compute_time"])
            n = min(len(lin), len(ct))
            pf = lin[:n] + ct[:n] + be * 1e-3 / 2
            s["phase_free_estimate_ms"] = _ms(percentiles(pf))
    out["real"] = s
    # figures of merit
    def ratio(a, b, key):
        try:
            return out[a]["latency_ms"][key] / out[b]["latency_ms"][key]
        except (KeyError, TypeError, ZeroDivisionError):
            return None
    out["ratio_real_over_bare_event_p99"] = ratio("real", "bare_event", "p99")
    out["ratio_real_over_bare_timer_p99"] = ratio("real", "bare_timer", "p99")
    try:
        pf99 = out["real"]["phase_free_estimate_ms"]["p99"]
        out["ratio_phase_free_over_bare_event_p99"] = pf99 / out["bare_event"]["latency_ms"]["p99"]
    except (KeyError, TypeError, ZeroDivisionError):
        out["ratio_phase_free_over_bare_event_p99"] = None
    if rate == 1000.0:
        real99 = out["real"].get("latency_ms", {}).get("p99", math.nan)
        r = out["ratio_real_over_bare_event_p99"]
        out["target"] = {"p99_lt_0.5ms": bool(real99 < 0.5),
                         "within_1.2x_bare": bool(r is not None and r <= 1.2)}
    return out


def run(rates: List[float], seconds: float, priority: int = 0) -> Dict:
    """``priority`` > 0: every process of the bench (stimulus, echoes, controller) runs
    SCHED_FIFO at it (thread_priority / ros_probe's PENDUBOT_BENCH_PRIORITY), when permitted."""
    from .ros_probe import PRIORITY_ENV

    log_dir = tempfile.mkdtemp(prefix="pendubot_bench_loop_")
    old = os.environ.get(PRIORITY_ENV)
    os.environ[PRIORITY_ENV] = str(int(priority))
    try:
        res = {"plant": PLANT, "seconds": seconds, "log_dir": log_dir, "priority": priority,
               "rates": [bench_rate(r, seconds, log_dir, priority) for r in rates]}
    finally:
        if old is None:
            os.environ.pop(PRIORITY_ENV, None)
        else:
            os.environ[PRIORITY_ENV] = old
    return res


def table(res: Dict) -> str:
    def f(d, k="p50"):
        try:
            v = d[k]
            return f"{v:6.3f}"
        except (KeyError, TypeError):
            return "   -  "
    lines = ["rate  | path        | lat p50  p99    max   (ms) | jitter p99 (ms) | rx rate | CPU node % | CPU stim %"]
    for r in res["rates"]:
        for key, cpu_key in (("bare_event", "cpu_echo"), ("bare_timer", "cpu_echo"),
                             ("real_installed", "cpu_controller"), ("real", "cpu_controller")):
            if key not in r:
                continue
            s = r.get(key, {})
            if "error" in s:
                lines.append(f"{r['rate']:5g} | {key:<11} | ERROR {s['error'][:80]}")
                continue
            L = s.get("latency_ms", {})
            J = s.get("jitter_ms") or {}
            lines.append(f"{r['rate']:5g} | {key:<11} | {f(L)} {f(L, 'p99')} {f(L, 'max')} | "
                         f"{f(J, 'p99'):>15} | {s.get('reply_rate', 0):7.1f} | "
                         f"{100 * (s.get(cpu_key) or 0):10.1f} | {100 * (s.get('cpu_stimulus') or 0):9.1f}")
        s = r.get("real", {})
        if "compute_ms" in s:
            lines.append(f"      | real: compute p50 {f(s['compute_ms'])} p99 {f(s['compute_ms'], 'p99')} ms; "
                         f"latency_in p50 {f(s['latency_in_ms'])} p99 {f(s['latency_in_ms'], 'p99')} ms; "
                         f"phase-free est. p50 {f(s.get('phase_free_estimate_ms'))} p99 "
                         f"{f(s.get('phase_free_estimate_ms'), 'p99')} ms")
        def g(v):
            return "-" if v is None else f"{v:.2f}"
        lines.append(f"      | ratio p99 real/bare-event {g(r.get('ratio_real_over_bare_event_p99'))}, "
                     f"real/bare-timer {g(r.get('ratio_real_over_bare_timer_p99'))}, "
                     f"phase-free/bare-event {g(r.get('ratio_phase_free_over_bare_event_p99'))}")
        if "target" in r:
            lines.append(f"      | TARGET 1 kHz: p99 < 0.5 ms: {r['target']['p99_lt_0.5ms']}; "
                         f"within 1.2x bare: {r['target']['within_1.2x_bare']}")
    return "\n".join(lines)
