"""The machine's own wake-up latency: ``pendubot bench jitter``, and the probe that
``bench soak`` runs beside the graph.

One process per CPU, each pinned to its CPU, at SCHED_FIFO priority ``priority`` (default
90, above every node of the graph: sim 80, supervisor and driver 70, controller 60), memory
locked, sleeps to absolute deadlines ``period`` apart and records how late it woke. Nothing
else at that priority competes with it, so what it sees is the floor of its CPU: the
kernel's non-preemptible sections, interrupts and, on a virtual machine, the hypervisor
taking the vCPU away. No node of the graph can wake more punctually than this; a command
gap that coincides with a stall of a probe was the machine's, not the graph's. One probe
per CPU because a hypervisor stalls one vCPU at a time: an unpinned probe on the other
vCPU sees nothing while the sim's or the controller's vCPU is taken away.

A probe prints one JSON line per wake-up later than ``threshold`` (``{"t": monotonic s,
"late": s, "cpu": n}``, CLOCK_MONOTONIC being system-wide so that another process can match
it) and, when it stops (``duration`` over, or SIGINT/SIGTERM), a summary line with the count
of wake-ups per lateness bin and the worst. ``merge`` sums the CPUs' summaries.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

PRIORITY = 90
PERIOD = 1e-3
THRESHOLD = 0.5e-3
BINS_MS = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)    # upper edges; the last bin is >= 4 ms


def bin_label(i: int) -> str:
    return f"<{BINS_MS[i]:g}ms" if i < len(BINS_MS) else f">={BINS_MS[-1]:g}ms"


def probe(period: float, duration: float, threshold: float, out=sys.stdout,
          stop: Sequence[bool] = (False,), cpu: Optional[int] = None) -> Dict:
    """Sleep to deadlines ``period`` apart for ``duration`` s or until ``stop[0]`` is set
    (a plain flag: a signal handler sets it), write the late wake-ups as they come and
    return the summary (module docstring). A wake-up later than a whole period skips the
    deadlines it missed. ``cpu``: the CPU the caller pinned it to, written with each line."""
    tag = {} if cpu is None else {"cpu": cpu}
    counts = [0] * (len(BINS_MS) + 1)
    edges = [b * 1e-3 for b in BINS_MS]
    worst, worst_t = 0.0, math.nan
    start = time.monotonic()
    deadline, end = start + period, start + duration
    while not stop[0] and deadline < end:
        rest = deadline - time.monotonic()
        if rest > 0:
            time.sleep(rest)
        now = time.monotonic()
        late = now - deadline
        i = 0
        while i < len(edges) and late >= edges[i]:
            i += 1
        counts[i] += 1
        if late > worst:
            worst, worst_t = late, now - start
        if late >= threshold:
            out.write(json.dumps({"t": now, "late": late, **tag}) + "\n")
            out.flush()
        deadline += period
        if now > deadline:
            deadline += period * math.ceil((now - deadline) / period)
    summary = {"summary": True, "seconds": time.monotonic() - start, "period_s": period,
               "wakeups": sum(counts), "worst_s": worst, "worst_at_s": worst_t,
               "bins": {bin_label(i): n for i, n in enumerate(counts)}, "affinity": cpus(),
               **tag}
    out.write(json.dumps(summary) + "\n")
    out.flush()
    return summary


def read(lines: Sequence[str]) -> Tuple[List[Tuple[float, float]], Optional[Dict]]:
    """The probe's output: the late wake-ups [(monotonic t, lateness s)] and its summary
    (None if it did not get to write one)."""
    stalls, summary = [], None
    for line in lines:
        if not line.startswith("{"):
            continue
        d = json.loads(line)
        if d.get("summary"):
            summary = d
        else:
            stalls.append((float(d["t"]), float(d["late"])))
    return stalls, summary


def merge(summaries: Sequence[Dict]) -> Dict:
    """One summary of the probes of several CPUs: wake-ups and bins summed, the worst of
    all (and on which CPU), and in ``per_cpu`` each CPU's own worst and count over 1 ms."""
    worst = max(summaries, key=lambda s: s["worst_s"])
    bins: Dict[str, int] = {}
    for s in summaries:
        for k, n in s["bins"].items():
            bins[k] = bins.get(k, 0) + n
    return {"summary": True, "seconds": max(s["seconds"] for s in summaries),
            "period_s": summaries[0]["period_s"], "wakeups": sum(s["wakeups"] for s in summaries),
            "worst_s": worst["worst_s"], "worst_at_s": worst["worst_at_s"],
            "worst_cpu": worst.get("cpu"), "bins": bins,
            "per_cpu": [{"cpu": s.get("cpu"), "wakeups": s["wakeups"], "worst_s": s["worst_s"],
                         "worst_at_s": s["worst_at_s"], "over_1ms": over(s["bins"], 1.0)}
                        for s in summaries]}


def over(bins: Dict[str, int], ms: float) -> int:
    """Wake-ups at least ``ms`` late, from a summary's bins (``ms`` one of BINS_MS)."""
    first = BINS_MS.index(ms) + 1
    return sum(bins.get(bin_label(i), 0) for i in range(first, len(BINS_MS) + 1))


def cpus() -> List[int]:
    """The CPUs this process may run on (a probe goes on each)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return [0]


def command(priority: int = PRIORITY, period: float = PERIOD, duration: float = math.inf,
            threshold: float = THRESHOLD, cpu: Optional[int] = None) -> List[str]:
    return [sys.executable, "-m", "pendubot_tools.bench.jitter", "--priority", str(priority),
            "--period", repr(period), "--duration", repr(duration),
            "--threshold", repr(threshold)] + ([] if cpu is None else ["--cpu", str(cpu)])


class Probe:
    """The probes, one child process pinned to each CPU (``on``: default every CPU this
    process may use), for the length of a measurement (``bench soak``) or ``duration``
    (``bench jitter``). After ``stop()`` or ``wait()``: ``stalls``, every CPU's late
    wake-ups in time order; ``by_cpu``, the same per CPU; ``summary``, ``merge`` of theirs;
    ``error``, what a probe said on stderr (no SCHED_FIFO, memory not locked) or that it
    gave no summary."""

    def __init__(self, priority: int = PRIORITY, period: float = PERIOD,
                 duration: float = math.inf, threshold: float = THRESHOLD,
                 on: Optional[Sequence[int]] = None):
        self.on = list(cpus() if on is None else on)
        self.duration = duration
        self.ps = [subprocess.Popen(command(priority, period, duration, threshold, c),
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    stdin=subprocess.DEVNULL, text=True, start_new_session=True)
                   for c in self.on]
        self.by_cpu: Dict[int, List[Tuple[float, float]]] = {}
        self.summary: Optional[Dict] = None
        self.error: Optional[str] = None

    @property
    def stalls(self) -> List[Tuple[float, float]]:
        """Every CPU's late wake-ups, merged in time order."""
        return sorted(x for each in self.by_cpu.values() for x in each)

    def stop(self) -> None:
        for p in self.ps:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        self._collect(10.0)

    def wait(self) -> None:
        self._collect(self.duration + 60.0)

    def _collect(self, timeout: float) -> None:
        summaries, notes = [], []
        for c, p in zip(self.on, self.ps):
            try:
                out, err = p.communicate(timeout=timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                out, err = p.communicate()
            stalls, summary = read(out.splitlines())
            self.by_cpu[c] = stalls
            if summary is None:
                notes.append(f"probe on CPU {c} exited {p.returncode} without a summary")
            else:
                summaries.append(summary)
            notes += [f"CPU {c}: {line}" for line in err.splitlines() if line.strip()][-2:]
        self.summary = merge(summaries) if summaries else None
        if notes:
            self.error = "; ".join(notes)


def table(s: Dict) -> str:
    bins = "  ".join(f"{k} {v}" for k, v in s["bins"].items())
    each = "".join(f"\n  CPU {c['cpu']}: worst {1e3 * c['worst_s']:.2f} ms "
                   f"({c['worst_at_s']:.1f} s in), {c['over_1ms']} over 1 ms"
                   for c in s.get("per_cpu", ()))
    where = f"on each of {len(s['per_cpu'])} CPUs " if s.get("per_cpu") else ""
    return (f"jitter: {s['wakeups']} wake-ups {1e3 * s['period_s']:g} ms apart {where}over "
            f"{s['seconds']:.0f} s at SCHED_FIFO {s.get('priority', PRIORITY)}\n"
            f"worst {1e3 * s['worst_s']:.2f} ms late ({s['worst_at_s']:.1f} s in){each}\n{bins}"
            + (f"\n{s['fifo']}" if s.get("fifo") else ""))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pendubot_tools.bench.jitter",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--priority", type=int, default=PRIORITY)
    ap.add_argument("--period", type=float, default=PERIOD)
    ap.add_argument("--duration", type=float, default=math.inf)
    ap.add_argument("--threshold", type=float, default=THRESHOLD)
    ap.add_argument("--cpu", type=int, default=None, help="pin the probe to this CPU")
    a = ap.parse_args(argv)
    if a.cpu is not None:
        os.sched_setaffinity(0, {a.cpu})
    from pendubot_common.realtime import enter
    why, mem = enter(a.priority)
    if why or mem:
        print(f"jitter probe: {why or mem}", file=sys.stderr)
    stop = [False]

    def _stop(*_):
        stop[0] = True
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
    probe(a.period, a.duration, a.threshold, stop=stop, cpu=a.cpu)
    return 0


if __name__ == "__main__":
    sys.exit(main())
