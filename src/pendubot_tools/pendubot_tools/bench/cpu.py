"""CPU the whole node graph costs, against the least rclpy needs for the same traffic.

Per rig, two measurements, each in an isolated ROS domain of its own, ``repeat`` rounds of
both in turn (with ``side_by_side``: both running at once, ``repeat`` windows back to back,
each measuring both; see below):

  graph  ``pendubot up --plant P --headless --duration D`` as a child process, exactly what a
         user runs. Once it logs that the trial started, skip ``skip`` s (the swing-up), then
         read utime + stime (/proc/<pid>/stat) of every process in its tree - the launcher
         (which is also the monitor node) and all its descendants - over ``window`` s.
         Processes are named by their ROS node (``__node:=``) or executable when they take
         ``--ros-args``, else by their command line. With ``--view`` the graph includes the
         live view (``up --view``) and a Foxglove client in this process subscribes to all
         of it: the view's row is what watching the rig costs (the ratio then includes it).
  pair   ``ros_probe stimulus`` (a timer node publishing JointState at the rig's rate) and
         ``ros_probe echo --mode event`` (an EventsExecutor node answering each sample with one
         EffortCommand, which the stimulus receives); CPU of both over a window as long.
         Where the graph runs real-time (``pendubot up``'s default, when permitted) the pair
         does too, each at the priority of the node it stands for (stimulus: the sim's,
         echo: the controller's, ``PAIR_PRIORITIES``): SCHED_FIFO has a price of its own
         (every wake-up preempts at once), 15-20 % of the graph's CPU here, and the least
         rclpy needs for the same loop pays it too. ``pair_normal``: the pair at normal
         scheduling (the graph still real-time).

rate = 1 / plant.sample_period; ratio = graph / pair; target ratio <= 1.5 up to 300 Hz, else
<= 1.2. ``pendubot up`` prints a summary when it ends: the window counts as in balance when the
arm entered balance (``swingup_s``) no later than ``skip`` s into the trial and was still
balanced at the end; otherwise the rig is an error row (its figures stay in the JSON).
The other load on the machine during each window (busy CPU of /proc/stat minus the measured
processes) is reported beside the figures: the pair in the same round is what keeps the ratio
fair, and the median round over several is what keeps it from one lucky or unlucky minute.

``side_by_side``: this machine's speed drifts by a factor of two to three within minutes, so
rounds in turn still scatter (ratios 1.1-2.0 for one rig in one run). Side by side, the graph
and the pair run at the same time and every window measures both over the same seconds: a
drift slows both alike and cancels in the ratio. The two compete for the cores, which a
window in turn does not have (the pair at the same priorities as in turn: the graph's
nodes' where real-time scheduling is permitted, else normal).
"""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from typing import Dict, List, Optional

from pendubot_common.realtime import PRIORITIES

from . import procs
from .ros_probe import PRIORITY_ENV

RIGS = ("block1996_energy", "kourtikakis2014")
LAUNCHER = "launcher/monitor"
NODE_ORDER = ("sim", "controller", "supervisor", LAUNCHER, "view")
TRIAL_STARTED = "[up] trial started"
PAIR_PRIORITIES = {"stimulus": PRIORITIES["sim"], "echo": PRIORITIES["controller"]}
TAIL_S = 2.0          # s of `pendubot up` run after the window (its end is not measured)
STARTUP_S = 120.0     # s to wait for the trial to start (discovery on a loaded machine)
SHUTDOWN_S = 60.0     # s to wait for `pendubot up` to stop its graph and print its summary


# -- pure parts ------------------------------------------------------------------------
def target_ratio(rate: float) -> float:
    """The graph/pair CPU ratio a rig must stay within, by its sample rate."""
    return 1.5 if rate <= 300.0 else 1.2


def verdict(graph_pct: Optional[float], pair_pct: Optional[float], rate: float) -> Dict:
    """{"ratio", "target", "met"}; ratio and met are None when a figure is missing."""
    target = target_ratio(rate)
    if graph_pct is None or pair_pct is None or not pair_pct > 0 or not math.isfinite(graph_pct):
        return {"ratio": None, "target": target, "met": None}
    ratio = graph_pct / pair_pct
    return {"ratio": ratio, "target": target, "met": bool(ratio <= target)}


def name_from_argv(argv: List[str]) -> str:
    """A ROS node process (``--ros-args`` in argv): its ``__node:=`` remap, else the basename of
    its executable (after the interpreter of a script). Anything else: its command line."""
    if "--ros-args" in argv:
        i = argv.index("--ros-args")
        for a in argv[i + 1:]:
            if a.startswith("__node:="):
                return a.split(":=", 1)[1]
        words = argv[:i]
        if words and os.path.basename(words[0]).startswith("python") and len(words) > 1:
            words = words[1:]
        if words:
            return os.path.basename(words[0])
    text = " ".join(argv) or "?"
    return text if len(text) <= 60 else text[:57] + "..."


def label_processes(pids: List[int], root: int) -> Dict[int, str]:
    """{pid: name}: ``root`` is the launcher/monitor; names that repeat get their pid."""
    names = {pid: LAUNCHER if pid == root else name_from_argv(procs.cmdline(pid)) for pid in pids}
    repeated = {n for n in names.values() if list(names.values()).count(n) > 1}
    return {pid: f"{n} (pid {pid})" if n in repeated else n for pid, n in names.items()}


def ordered_nodes(per_node: Dict[str, float]) -> List[str]:
    """The known node names first (sim, controller, supervisor, launcher), then the rest."""
    known = [n for n in NODE_ORDER if n in per_node]
    return known + sorted(n for n in per_node if n not in NODE_ORDER)


def table(res: Dict) -> str:
    def pct(v):
        return "     -" if v is None else f"{v:6.1f}"

    lines = [f"windows {res['window_s']:g} s, graph window from {res['skip_s']:g} s after the "
             f"trial start; CPU in % of one core; 'others' = the rest of the machine's busy "
             f"CPU in the window (of {res.get('nproc', '?')} cores x 100 %)",
             "pair at " + (", ".join(f"{k} SCHED_FIFO {v}" for k, v in res["pair_priorities"].items())
                           + " (the sim's and the controller's)"
                           if res.get("pair_priorities") else "normal scheduling"),
             "rig              |  rate Hz | graph % | pair % | graph/pair | target  | verdict"]
    for r in res["rigs"]:
        g, p, v = r.get("graph", {}), r.get("pair", {}), r.get("verdict", {})
        rate = r.get("rate")
        head = f"{r['plant']:<16} | {'-' if rate is None else f'{rate:.0f}':>8} | "
        if r.get("error"):
            lines.append(head + f"ERROR {r['error'][:160]}")
        else:
            ratio = "-" if v.get("ratio") is None else f"{v['ratio']:.2f}"
            met = {True: "MET", False: "NOT MET", None: "-"}[v.get("met")]
            lines.append(head + f"{pct(g.get('total_pct')):>7} | {pct(p.get('total_pct')):>6} | "
                         f"{ratio:>10} | <= {v.get('target', 0):<4g} | {met}")
        if g.get("per_node_pct"):
            nodes = ", ".join(f"{n} {g['per_node_pct'][n]:.1f}"
                              for n in ordered_nodes(g["per_node_pct"]))
            extra = f"; swing-up {g['swingup_s']:.2f} s" if g.get("swingup_s") is not None else ""
            lines.append(f"    graph: {nodes}; others {pct(g.get('others_pct')).strip()}, "
                         f"load {g.get('loadavg', [math.nan])[0]:.2f}{extra}")
        if g.get("view_rates"):
            lines.append("    view client (messages/s): " + ", ".join(
                f"{t} {r:.1f}" for t, r in g["view_rates"].items()))
        for i, why in enumerate(g.get("failed_attempts") or [], 1):
            lines.append(f"    graph attempt {i} failed (run again): {why[:140]}")
        if p.get("total_pct") is not None:
            rates = ("" if p.get("stimulus_rate") is None else
                     f"{p['stimulus_rate']:.1f} samples/s sent, {p['reply_rate']:.1f} replies/s; ")
            lines.append(f"    pair: stimulus {p['stimulus_pct']:.1f}, echo {p['echo_pct']:.1f}; "
                         f"{rates}others {pct(p.get('others_pct')).strip()}, "
                         f"load {p.get('loadavg', [math.nan])[0]:.2f}")
        elif p.get("error"):
            lines.append(f"    pair ERROR {p['error'][:160]}")
        if len(r.get("rounds") or []) > 1:
            how = "side by side, window by window" if res.get("side_by_side") else "in turn"
            lines.append(f"    rounds (graph/pair, {how}; the median's figures shown): " + ", ".join(
                "-" if x["ratio"] is None else f"{x['ratio']:.2f}" for x in r["rounds"]))
    return "\n".join(lines)


# -- measurements ----------------------------------------------------------------------
def pair_priorities(pair_normal: bool = False) -> Optional[Dict[str, int]]:
    """The pair's SCHED_FIFO priorities: the nodes' it stands for (``PAIR_PRIORITIES``) when
    this machine permits real-time scheduling (so the graph has it), else None (normal)."""
    from pendubot_common.realtime import permitted
    if pair_normal or permitted(max(PAIR_PRIORITIES.values())) is not None:
        return None
    return dict(PAIR_PRIORITIES)


def _env_at(env: Dict[str, str], prio: Optional[Dict[str, int]], who: str) -> Dict[str, str]:
    """``env`` for the pair's ``who`` (stimulus, echo) at its priority (ros_probe sets it)."""
    return dict(env, **{PRIORITY_ENV: str(prio[who])}) if prio else env


def _others_pct(busy0: float, busy1: float, own_s: float, window: float) -> float:
    return 100.0 * max(0.0, busy1 - busy0 - own_s) / window


def measure_tree(root: int, window: float) -> Dict:
    """CPU of every process in ``root``'s tree over ``window`` s: {"window_s", "processes":
    [{"pid", "name", "cpu_pct"}], "total_pct", "others_pct", "gone"}. A process that appears
    during the window counts with its whole CPU time; one that goes is listed in "gone"."""
    return measure_trees([root], window)[0]


def measure_trees(roots: List[int], window: float) -> List[Dict]:
    """``measure_tree`` of each root over the same ``window`` s; "others" is the machine's
    busy CPU minus all of them."""
    pids0 = [procs.process_tree(r) for r in roots]
    names = [label_processes(p, r) for p, r in zip(pids0, roots)]
    busy0 = procs.machine_busy_seconds()
    c0 = [{pid: procs.cpu_seconds(pid) for pid in p} for p in pids0]
    t0 = time.monotonic()
    time.sleep(window)
    pids1 = [procs.process_tree(r) for r in roots]
    c1 = [{pid: procs.cpu_seconds(pid) for pid in p} for p in pids1]
    win = time.monotonic() - t0
    busy1 = procs.machine_busy_seconds()
    out = []
    for root, p0, p1, n, a, b in zip(roots, pids0, pids1, names, c0, c1):
        n.update({pid: x for pid, x in label_processes(p1, root).items() if pid not in n})
        rows, gone = [], []
        for pid in dict.fromkeys(p0 + p1):
            end = b.get(pid, math.nan)
            start = a.get(pid, 0.0)
            if not (math.isfinite(end) and math.isfinite(start)):
                gone.append(n[pid])
                continue
            rows.append({"pid": pid, "name": n[pid], "cpu_pct": 100.0 * (end - start) / win})
        out.append({"window_s": win, "processes": rows,
                    "total_pct": sum(r["cpu_pct"] for r in rows), "gone": gone,
                    "loadavg": list(os.getloadavg())})
    own = sum(m["total_pct"] for m in out) * win / 100.0
    for m in out:
        m["others_pct"] = _others_pct(busy0, busy1, own, win)
    return out


def pendubot_command() -> List[str]:
    """The installed ``pendubot`` command beside this interpreter (else on PATH, else the
    module)."""
    here = os.path.join(os.path.dirname(sys.executable), "pendubot")
    exe = here if os.access(here, os.X_OK) else shutil.which("pendubot")
    return [exe] if exe else procs.python_module("pendubot_tools.cli")


def _read(path: str) -> str:
    try:
        with open(path, errors="replace") as fh:
            return fh.read()
    except OSError:
        return ""


def _summary(log_text: str) -> Optional[Dict]:
    for line in reversed(log_text.splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except ValueError:
                return None
    return None


def run_graph(plant: str, skip: float, window: float, log: str, view: bool = False,
              measure=None) -> Dict:
    """``pendubot up`` for ``skip + window + TAIL_S`` s of trial; the tree's CPU over the
    window from ``skip`` s after the trial start; {"error": ...} when it failed or the window
    was not in balance (with whatever was measured). ``view``: with ``--view`` and a client
    subscribed to every channel of it through the window (``view_rates``: messages/s).
    ``measure(pid)``: instead of ``measure_tree(pid, window)``, the measurement over
    ``window`` s of the launcher ``pid``'s tree (a dict as measure_tree's)."""
    env = procs.isolated_env()
    cmd = pendubot_command() + ["up", "--plant", plant, "--headless",
                                "--duration", f"{skip + window + TAIL_S:g}"]
    cmd += ["--view", "0"] if view else []
    p = procs.start(cmd, env, log)
    out: Dict = {"command": " ".join(cmd[-7:]), "log": log}
    client = None
    try:
        deadline = time.monotonic() + STARTUP_S
        while TRIAL_STARTED not in _read(log) and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if TRIAL_STARTED not in _read(log):
            why = f"exited with {p.returncode}" if p.poll() is not None else \
                f"no trial start within {STARTUP_S:g} s"
            out["error"] = f"pendubot up {why}: {_read(log)[-300:].strip()}"
            return out
        if view:
            from .view_client import ViewClient, port_in
            client = ViewClient(port_in(_read(log)) or 0)
            client.start()
        time.sleep(skip)
        if p.poll() is not None:
            out["error"] = f"pendubot up exited with {p.returncode} during the skip"
            return out
        if client is not None:
            client.reset()
        m = measure(p.pid) if measure is not None else measure_tree(p.pid, window)
        if client is not None:
            out["view_rates"] = client.rates()
            out["view_error"] = client.error
        out.update(m, per_node_pct=_per_node(m["processes"]))
        try:
            p.wait(skip + window + TAIL_S + SHUTDOWN_S)
        except subprocess.TimeoutExpired:
            procs.stop(p)
    finally:
        if client is not None:
            client.stop()
        procs.stop(p)
    s = _summary(_read(log))
    out["summary"] = s
    if s is None:
        out["error"] = f"pendubot up printed no summary (exit {p.returncode})"
        return out
    out["swingup_s"] = s.get("swingup_s")
    problems = []
    if m["gone"]:
        problems.append(f"processes gone during the window: {', '.join(m['gone'])}")
    if s.get("dead"):
        problems.append(f"dead children {s['dead']}")
    if s.get("swingup_s") is None or s["swingup_s"] > skip or not s.get("balanced"):
        problems.append(f"not in balance through the window (swing-up {s.get('swingup_s')} s, "
                        f"skip {skip:g} s, balanced at the end: {s.get('balanced')}, "
                        f"stop: {s.get('stop')}, faults {s.get('faults')})")
    if view and (out.get("view_error") or not out.get("view_rates")):
        problems.append(f"the view's client received nothing ({out.get('view_error')})")
    if problems:
        out["error"] = "; ".join(problems)
    return out


def _per_node(processes: List[Dict]) -> Dict[str, float]:
    """{name: % of one core} of a measured tree's processes (a name that repeats sums)."""
    per_node: Dict[str, float] = {}
    for row in processes:
        per_node[row["name"]] = per_node.get(row["name"], 0.0) + row["cpu_pct"]
    return per_node


def _round(g: Dict, p: Dict, rate: float) -> Dict:
    """One round of a rig: its graph and pair figures, their verdict and the errors."""
    v = verdict(g.get("total_pct"), p.get("total_pct"), rate)
    errs = [f"graph: {g['error']}"] if "error" in g else []
    errs += [f"pair: {p['error']}"] if "error" in p else []
    return {"graph": g, "pair": p, "verdict": v, "ratio": v["ratio"],
            "error": "; ".join(errs) or None}


def _start_echo(env: Dict[str, str], prio: Optional[Dict[str, int]], log: str):
    """The pair's event echo, answering on ``bench/echo``."""
    return procs.start(procs.python_module("pendubot_tools.bench.ros_probe", "echo",
                                           "--mode", "event", "--reply-topic", "bench/echo"),
                       _env_at(env, prio, "echo"), log)


def _pair_figures(stim: float, ech: float, window: float, stimulus_rate: float,
                  reply_rate: float, others: float, loadavg: List[float]) -> Dict:
    return {"window_s": window, "stimulus_pct": stim, "echo_pct": ech, "total_pct": stim + ech,
            "stimulus_rate": stimulus_rate, "reply_rate": reply_rate, "loadavg": loadavg,
            "others_pct": others}


def side_by_side(plant: str, rate: float, skip: float, window: float, repeat: int,
                 log_dir: str, prio: Optional[Dict[str, int]] = None) -> List[Dict]:
    """The graph (``run_graph``) and the pair running at the same time, each in its own
    domain; ``repeat`` windows back to back from ``skip`` s after the trial start, each
    measuring both trees. Returns the rounds, one per window, as ``bench_rig``'s."""
    env = procs.isolated_env()
    total = skip + repeat * window
    echo = _start_echo(env, prio, os.path.join(log_dir, f"echo_{plant}_side.log"))
    stim_log = os.path.join(log_dir, f"stimulus_{plant}_side.log")
    stim = procs.start(procs.python_module(
        "pendubot_tools.bench.ros_probe", "stimulus", "--rate", str(rate), "--seconds",
        f"{total + STARTUP_S:g}", "--reply-topic", "bench/echo", "--pids", str(echo.pid)),
        _env_at(env, prio, "stimulus"), stim_log)
    windows: List = []

    def measure(pid: int) -> Dict:
        for _ in range(repeat):
            windows.append(measure_trees([pid, stim.pid, echo.pid], window))
        return windows[0][0]

    try:
        g = run_graph(plant, skip, repeat * window, os.path.join(log_dir, f"up_{plant}_side.log"),
                      measure=measure)
    finally:
        procs.stop(stim)
        procs.stop(echo)
    rounds = []
    for gm, sm, em in windows:
        gw = dict(g)
        gw.update(gm, per_node_pct=_per_node(gm["processes"]))
        if gm["gone"] and "error" not in g:  # run_graph checks the first window only
            gw["error"] = f"processes gone during the window: {', '.join(gm['gone'])}"
        # the rates: the stimulus reports them only for a window of its own
        pair = _pair_figures(sm["total_pct"], em["total_pct"], sm["window_s"], None, None,
                             gm["others_pct"], gm["loadavg"])
        if sm["gone"] or em["gone"] or not sm["processes"] or not em["processes"]:
            pair = {"error": "the pair ended during the window"}
        rounds.append(_round(gw, pair, rate))
    if not rounds:
        rounds.append({"graph": g, "pair": {}, "verdict": verdict(None, None, rate),
                       "ratio": None, "error": f"graph: {g.get('error', 'no window')}"})
    return rounds


def run_pair(rate: float, window: float, log: str,
             prio: Optional[Dict[str, int]] = None) -> Dict:
    """The stimulus and the event echo for one ``window``: CPU of both (the stimulus measures
    itself and the echo over the same window); ``prio``: their SCHED_FIFO priorities."""
    env = procs.isolated_env()
    echo = _start_echo(env, prio, log)
    try:
        res = procs.stimulus(_env_at(env, prio, "stimulus"), rate, window, "bench/echo",
                             [echo.pid])
    finally:
        procs.stop(echo)
    if "error" in res:
        return {"error": res["error"]}
    stim = 100.0 * res["cpu"][str(res["stimulus_pid"])]
    ech = 100.0 * res["cpu"][str(echo.pid)]
    own = (stim + ech) * res["window_s"] / 100.0
    return _pair_figures(stim, ech, res["window_s"], res["stimulus_rate"], res["reply_rate"],
                         _others_pct(0.0, res["machine_busy_s"], own, res["window_s"]),
                         list(os.getloadavg()))


def median_round(rounds: List[Dict]) -> int:
    """Index of the round whose ratio is the median of the rounds' (the upper of the two
    middle ones for an even count: never the more flattering); a round without a ratio
    counts as the worst."""
    order = sorted(range(len(rounds)),
                   key=lambda i: (rounds[i].get("ratio") is None, rounds[i].get("ratio") or 0.0))
    return order[len(order) // 2]


def bench_rig(plant: str, skip: float, window: float, log_dir: str, attempts: int = 1,
              view: bool = False, repeat: int = 1, side: bool = False,
              prio: Optional[Dict[str, int]] = None) -> Dict:
    """Graph, then pair, of one rig, ``repeat`` rounds in turn (the machine's speed drifts
    over minutes: each round's pair is measured beside its graph, and the figures shown are
    the round with the median ratio, ``median_round``; every round's in ``rounds``). With
    ``attempts`` > 1 a graph run that failed or was not in balance is run again (its errors
    kept in ``failed_attempts``), up to that many runs per round."""
    from pendubot_model import load_plant

    out: Dict = {"plant": plant, "rate": None}
    try:
        out["rate"] = rate = 1.0 / load_plant(plant).sample_period
    except (OSError, ValueError, KeyError) as exc:
        out["error"] = f"plant {plant}: {exc}"
        return out
    rounds = side_by_side(plant, rate, skip, window, max(1, repeat), log_dir, prio) \
        if side else []
    for k in range(0 if side else max(1, repeat)):
        failed = []
        for i in range(max(1, attempts)):
            log = os.path.join(log_dir, f"up_{plant}_r{k + 1}_{i + 1}.log")
            g = run_graph(plant, skip, window, log, view)
            if "error" not in g or i + 1 == max(1, attempts):
                break
            failed.append(g["error"])
        g["failed_attempts"] = failed
        p = run_pair(rate, window, os.path.join(log_dir, f"echo_{plant}_r{k + 1}.log"), prio)
        rounds.append(_round(g, p, rate))
    errors = [f"round {k + 1}: {r['error']}" for k, r in enumerate(rounds) if r["error"]]
    m = rounds[median_round(rounds)]
    out.update(graph=m["graph"], pair=m["pair"], verdict=m["verdict"],
               rounds=[{"graph_pct": r["graph"].get("total_pct"),
                        "pair_pct": r["pair"].get("total_pct"), "ratio": r["ratio"],
                        "error": r["error"]} for r in rounds])
    if errors:
        out["error"] = "; ".join(errors)
    return out


def run(plants: List[str], skip: float = 5.0, window: float = 8.0, attempts: int = 1,
        view: bool = False, repeat: int = 1, side: bool = False,
        pair_normal: bool = False) -> Dict:
    log_dir = tempfile.mkdtemp(prefix="pendubot_bench_cpu_")
    prio = pair_priorities(pair_normal)
    return {"skip_s": skip, "window_s": window, "log_dir": log_dir, "nproc": os.cpu_count(),
            "attempts": attempts, "view": view, "repeat": repeat, "side_by_side": side,
            "pair_priorities": prio,
            "rigs": [bench_rig(p, skip, window, log_dir, attempts, view, repeat, side, prio)
                     for p in plants]}
