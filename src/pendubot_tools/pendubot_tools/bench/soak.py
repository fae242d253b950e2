"""Loop health over a long balance: ``pendubot bench soak``.

Per rig and condition, ``pendubot up --plant P --duration D`` (exactly what a user runs, in
an isolated ROS domain), and from the trial's start a load beside it:

  quiet   nothing
  busy    one core busy: a plain Python busy loop at normal priority
  tools   the stock ``ros2 topic hz /joint_states``, ``ros2 topic echo /controller/state``
          and ``ros2 param dump /controller``, one after the other in a loop (the stock
          tools from ../shared/ros2-tools, tools/ros2-tools.sh; skipped where missing)

A monitor node in this process reads what the graph says of itself, at 25 Hz, so that it
loads the machine no more than a dashboard: ``plant/status`` (the plant's gate:
``samples_starved``, samples taken while it was open but the newest command had timed out
= torque dropouts; ``command_gap_max``, the longest gap between two accepted commands),
``controller/state`` (mode; ``compute_stats``, the step's compute time p50/p99/max over the
last 1000 steps) and ``pendubot up``'s summary (faults, balanced). Everything is counted
over the balance: from 1 s after the controller entered it to the controller's last report
(the plant outlives the controller by a moment as the graph stops).

Figures per run: dropouts per minute, the worst command gap in the controller's periods
(``command_period``: 1 / rate, or the sample period where samples come slower and each
command carries the steps of its sample period), the compute p99 and max, faults (the
supervisor's latch, the plant's late commands), balanced. A run passes with no dropout, no
fault, a worst gap of at most 2 periods, and the arm balanced. (At 1250 Hz samples and
rate 500 a sample steps every 2 or 3 samples: commands 1.6 or 2.4 ms apart, 0.8 or 1.2
periods, on time.)

Beside each run (unless ``--no-probe``) the jitter probes (``bench.jitter``, one pinned to
each CPU) at a priority above the graph's record the machine's own stalls, and the monitor
reads the sim's ``tick_late_max_ms``; each gap over the limit is put down to the machine,
the sim or the graph (``attribute``).
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Dict, List, Optional

from . import jitter, procs
from .cpu import TRIAL_STARTED, _read, _summary, pendubot_command

RIGS = ("block1996_energy", "kourtikakis2014")
CONDITIONS = ("quiet", "busy", "tools")
SETTLE_S = 1.0       # s after the controller entered balance before counting
STARTUP_S = 120.0
MAX_GAP_PERIODS = 2.0


def ros2_command() -> Optional[str]:
    exe = os.path.join(sys.prefix, "bin", "ros2")
    return exe if os.access(exe, os.X_OK) else None


class Load:
    """A condition's load, started and stopped around the measured run."""

    def __init__(self, condition: str, env: Dict[str, str]):
        self.condition, self.env = condition, env
        self.procs: List[subprocess.Popen] = []
        self._stop = threading.Event()
        self._thread = None
        self.cycles = 0

    def start(self) -> None:
        if self.condition == "busy":
            self.procs.append(subprocess.Popen([sys.executable, "-c", "while True: pass"],
                                               start_new_session=True))
        elif self.condition == "tools":
            self._thread = threading.Thread(target=self._tools, daemon=True)
            self._thread.start()

    def _tools(self) -> None:
        exe = ros2_command()
        runs = [(["topic", "hz", "/joint_states"], 6.0, signal.SIGINT),
                (["topic", "echo", "/controller/state"], 3.0, signal.SIGINT),
                (["param", "dump", "/controller"], 20.0, signal.SIGTERM)]
        while not self._stop.is_set():
            for args, seconds, sig in runs:
                if self._stop.is_set():
                    return
                p = subprocess.Popen([exe, *args], env=self.env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL, start_new_session=True)
                self.procs.append(p)
                if self._stop.wait(seconds) or p.poll() is None:
                    _signal(p, sig)
                self.procs.remove(p)
            self.cycles += 1

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(30.0)
        for p in list(self.procs):
            _signal(p, signal.SIGKILL if self.condition == "busy" else signal.SIGINT)
        if self.condition == "tools":  # the daemon the commands started for the domain
            subprocess.run([ros2_command(), "daemon", "stop"], env=self.env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60)


def _signal(p: subprocess.Popen, sig) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        return
    try:
        p.wait(10.0)
    except subprocess.TimeoutExpired:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        p.wait()


class Monitor:
    """The graph's own reports, from an rclpy node spun in a thread of this process."""

    def __init__(self, env: Dict[str, str]):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from pendubot_common import qos
        from diagnostic_msgs.msg import DiagnosticArray
        from pendubot_msgs.msg import ControllerState, PlantStatus

        for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE"):
            os.environ[k] = env[k]
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = Node(f"bench_soak_{os.getpid()}", context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.plant: List = []   # (wall, samples_starved, command_gap_max, commands_late)
        self.state: List = []   # (wall, mode, p99, max)
        self.balance_since: Optional[float] = None
        self.sim_late: List = []  # (wall, the sim's latest tick over its report's window, s)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 10)
        self.node.create_subscription(PlantStatus, "plant/status", self._on_plant, qos.COMMAND)
        self.node.create_subscription(ControllerState, "controller/state", self._on_state,
                                      qos.COMMAND)
        self._run = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self._run:
            self.ex.spin_once(timeout_sec=0.1)

    def _on_plant(self, m) -> None:
        self.plant.append((time.monotonic(), int(m.samples_starved), float(m.command_gap_max),
                           int(m.commands_late)))

    def _on_diag(self, m) -> None:
        for st in m.status:
            for kv in st.values:
                if kv.key == "tick_late_max_ms":
                    self.sim_late.append((time.monotonic(), 1e-3 * float(kv.value)))

    def _on_state(self, m) -> None:
        now = time.monotonic()
        if m.mode == "balance" and self.balance_since is None:
            self.balance_since = now
        cs = list(m.compute_stats)
        self.state.append((now, m.mode, cs[1] if cs else math.nan, cs[2] if cs else math.nan))

    def close(self) -> None:
        self._run = False
        self._thread.join(5.0)
        self.node.destroy_node()
        self.ex.shutdown()
        import rclpy
        rclpy.shutdown(context=self.ctx)


def command_period(plant: str) -> float:
    """The controller's period on rig ``plant`` as ``pendubot up`` runs it: the interval
    its commands are due at (module docstring)."""
    from pendubot_control.parameters import ControllerConfig
    from pendubot_model import load_plant
    cfg = ControllerConfig.for_plant(plant)
    sample = load_plant(plant).sample_period
    return sample if cfg.trigger == "sample" and sample > 1.0 / cfg.rate else 1.0 / cfg.rate


def analyse(plant_rows: List, state_rows: List, balance_since: Optional[float],
            period: float) -> Dict:
    """The figures over the balance (pure: the monitor's rows in, see module docstring)."""
    if balance_since is None:
        return {"balance_s": 0.0}
    t0 = balance_since + SETTLE_S
    # up to the controller's last report: as `pendubot up` stops the graph, the plant
    # outlives the controller by a moment, its gate open until the enable's lease runs out,
    # and those samples are the stop, not dropouts
    t1 = max((r[0] for r in state_rows), default=t0)
    pl = [r for r in plant_rows if t0 <= r[0] <= t1]
    st = [r for r in state_rows if r[0] >= t0]
    if len(pl) < 2:
        return {"balance_s": 0.0}
    minutes = (pl[-1][0] - pl[0][0]) / 60.0
    starved = pl[-1][1] - pl[0][1]
    gap = max(r[2] for r in pl[1:])
    late = pl[-1][3] - pl[0][3]
    p99 = [r[2] for r in st if math.isfinite(r[2])]
    mx = [r[3] for r in st if math.isfinite(r[3])]
    left = [r[1] for r in st if r[1] != "balance"]
    return {"balance_s": 60.0 * minutes, "dropouts": starved,
            "dropouts_per_min": starved / minutes if minutes > 0 else math.nan,
            "worst_gap_s": gap, "worst_gap_periods": gap / period,
            "commands_late": late, "left_balance": len(left),
            "compute_p99_ms": 1e3 * max(p99) if p99 else math.nan,
            "compute_max_ms": 1e3 * max(mx) if mx else math.nan}


def attribute(plant_rows: List, t0: float, t1: float, period: float,
              stalls: Optional[List], sim_late: List, report_lag: float = 0.05,
              by_cpu: Optional[Dict[int, List]] = None) -> Dict:
    """Where each command gap over the limit in [t0, t1] came from, by what was held up
    inside it for at least the gap's excess over the limit: ``machine``, a jitter probe
    (``bench.jitter``, one per CPU, their stalls merged: nothing at its priority competes
    with it, so a stall of a probe is the kernel's or the hypervisor's), by one stall as
    long, or (``by_cpu``, each CPU's stalls) by a storm, one CPU's late wake-ups inside the
    gap summing to as much (a vCPU run in slices, each wake-up a millisecond or two late);
    else ``sim``, the sim's own tick (its diagnostics' ``tick_late_max_ms``, reported each
    second for the second before); else ``graph``, the controller or the transport between.
    Also the probes' worst wake-up over the balance, and ``machine_storms``, the machine's
    gaps that only a storm accounts for.
    ``stalls`` None: no probe ran, nothing is put down to the machine."""
    limit = MAX_GAP_PERIODS * period
    rows = [r for r in plant_rows if t0 <= r[0] <= t1]
    over = [(a[0] - b[2], b[0] + report_lag, b[2] - limit)
            for a, b in zip(rows, rows[1:]) if b[2] > limit]
    cause = {"machine": 0, "sim": 0, "graph": 0}
    storms = 0
    for lo, hi, need in over:
        if any(lo <= t <= hi and late >= need for t, late in stalls or ()):
            cause["machine"] += 1
        elif stalls is not None and by_cpu and max(
                sum(late for t, late in each if lo <= t <= hi) for each in by_cpu.values()
        ) >= need:
            cause["machine"] += 1
            storms += 1
        elif any(lo < t < hi + 1.0 and late >= need for t, late in sim_late):
            cause["sim"] += 1
        else:
            cause["graph"] += 1
    out = {"sim_tick_late_max_ms": 1e3 * max((late for t, late in sim_late if t0 <= t <= t1),
                                             default=0.0),
           "gaps_over_limit": len(over), "gap_causes": cause, "machine_storms": storms}
    if stalls is not None:
        inside = [late for t, late in stalls if t0 <= t <= t1]
        out.update(probe_worst_ms=1e3 * max(inside, default=0.0),
                   probe_stalls_over_1ms=sum(1 for late in inside if late >= 1e-3))
    return out


def verdict(fig: Dict, summary: Optional[Dict]) -> Dict:
    problems = []
    if not fig.get("balance_s"):
        problems.append("never balanced")
    else:
        if fig["dropouts"]:
            problems.append(f"{fig['dropouts']} torque dropouts")
        if fig["worst_gap_periods"] > MAX_GAP_PERIODS:
            problems.append(f"a command gap of {fig['worst_gap_periods']:.1f} periods")
        if fig["commands_late"]:
            problems.append(f"{fig['commands_late']} late commands")
        if fig["left_balance"]:
            problems.append("left balance")
    if summary is None:
        problems.append("no summary from pendubot up")
    else:
        if summary.get("faults"):
            problems.append(f"faults {summary['faults']}")
        if not summary.get("balanced"):
            problems.append("not balanced at the end")
    return {"ok": not problems, "problems": problems}


def run_one(plant: str, condition: str, duration: float, log_dir: str,
            with_probe: bool = True) -> Dict:
    out: Dict = {"plant": plant, "condition": condition, "duration_s": duration}
    if condition == "tools" and ros2_command() is None:
        out["skipped"] = ("the stock ros2 tools are not installed (tools/ros2-tools.sh, from "
                          "../shared/ros2-tools)")
        return out
    period = command_period(plant)
    env = procs.isolated_env()
    log = os.path.join(log_dir, f"up_{plant}_{condition}.log")
    cmd = pendubot_command() + ["up", "--plant", plant, "--headless",
                                "--duration", f"{duration + 5.0:g}"]
    mon = Monitor(env)
    p = procs.start(cmd, env, log)
    load = Load(condition, env)
    probe = None
    try:
        deadline = time.monotonic() + STARTUP_S
        while TRIAL_STARTED not in _read(log) and p.poll() is None \
                and time.monotonic() < deadline:
            time.sleep(0.1)
        if TRIAL_STARTED not in _read(log):
            out["error"] = f"no trial start: {_read(log)[-300:].strip()}"
            return out
        if with_probe:
            probe = jitter.Probe()
        load.start()
        p.wait(duration + 5.0 + STARTUP_S)
    except subprocess.TimeoutExpired:
        out["error"] = "pendubot up did not stop"
    finally:
        load.stop()
        procs.stop(p)
        mon.close()
        if probe is not None:
            probe.stop()
    summary = _summary(_read(log))
    fig = analyse(mon.plant, mon.state, mon.balance_since, period)
    if fig.get("balance_s"):
        t1 = max(r[0] for r in mon.state)
        fig.update(attribute(mon.plant, mon.balance_since + SETTLE_S, t1, period,
                             probe.stalls if probe is not None else None, mon.sim_late,
                             by_cpu=probe.by_cpu if probe is not None else None))
        if probe is not None and probe.summary is not None:
            fig["probe_per_cpu"] = probe.summary["per_cpu"]
        if probe is not None and probe.error:
            fig["probe_note"] = probe.error
    out.update(fig, summary=summary, tool_cycles=load.cycles, command_period=period, log=log)
    out.update(verdict(fig, summary))
    return out


def run(plants: List[str], conditions: List[str], duration: float,
        with_probe: bool = True) -> Dict:
    log_dir = tempfile.mkdtemp(prefix="pendubot_bench_soak_")
    rows = [run_one(p, c, duration, log_dir, with_probe) for p in plants for c in conditions]
    return {"duration_s": duration, "log_dir": log_dir, "runs": rows}


def table(res: Dict) -> str:
    lines = [f"soak: {res['duration_s']:g} s per run (logs {res['log_dir']})",
             f"{'rig':<18} {'load':<6} {'balance':>8} {'dropouts':>9} {'/min':>6} "
             f"{'gap':>5} {'p99 ms':>7} {'max ms':>7} {'floor':>6} {'over:m/s/g':>10}  verdict"]
    for r in res["runs"]:
        head = f"{r['plant']:<18} {r['condition']:<6}"
        if r.get("skipped") or r.get("error"):
            lines.append(f"{head} {'SKIPPED' if r.get('skipped') else 'ERROR'}: "
                         f"{r.get('skipped') or r.get('error')}")
            continue
        if not r.get("balance_s"):
            lines.append(f"{head} never balanced: {'; '.join(r['problems'])}")
            continue
        lines.append(
            f"{head} {r['balance_s']:>7.0f}s {r['dropouts']:>9d} {r['dropouts_per_min']:>6.2f} "
            f"{r['worst_gap_periods']:>5.2f} {r['compute_p99_ms']:>7.2f} "
            f"{r['compute_max_ms']:>7.2f} {_probe_cols(r)}  "
            f"{'ok' if r['ok'] else '; '.join(r['problems'])}")
    lines.append("floor: the jitter probes' worst wake-up in the balance (ms, one per CPU at "
                 f"SCHED_FIFO {jitter.PRIORITY}); over:m/s/g: gaps over {MAX_GAP_PERIODS:g} "
                 "periods, and of them those the machine, the sim's tick, or the graph accounts "
                 "for")
    return "\n".join(lines)


def _probe_cols(r: Dict) -> str:
    if "gap_causes" not in r:
        return f"{'-':>6} {'-':>10}"
    c = r["gap_causes"]
    expl = f"{r['gaps_over_limit']}:{c['machine']}/{c['sim']}/{c['graph']}"
    if "probe_worst_ms" not in r:  # no probe: nothing is put down to the machine
        return f"{'-':>6} {expl:>10}"
    worst = f"{r['probe_worst_ms']:.2f}" if r["probe_worst_ms"] else f"<{1e3 * jitter.THRESHOLD:g}"
    return f"{worst:>6} {expl:>10}"


if __name__ == "__main__":
    print(json.dumps(run(list(RIGS), list(CONDITIONS), 30.0), default=str))
