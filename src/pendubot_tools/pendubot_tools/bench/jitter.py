"""The machine's own wake-up latency: ``pendubot bench jitter``, and the probe that
``bench soak`` runs beside the graph.

A process at SCHED_FIFO priority ``priority`` (default 90, above every node of the graph:
sim 80, supervisor and driver 70, controller 60), memory locked, sleeps to absolute
deadlines ``period`` apart and records how late it woke. Nothing else at that priority
competes with it, so what it sees is the floor of this machine: the kernel's non-preemptible
sections, interrupts and, on a virtual machine, the hypervisor taking the vCPU away. No
node of the graph can wake more punctually than this; a command gap that coincides with a
stall of the probe was the machine's, not the graph's.

The probe prints one JSON line per wake-up later than ``threshold`` (``{"t": monotonic s,
"late": s}``, CLOCK_MONOTONIC being system-wide so that another process can match it) and,
when it stops (``duration`` over, or SIGINT/SIGTERM), a summary line with the count of
wake-ups per lateness bin and the worst.
"""
from __future__ import annotations

import argparse
import json
import math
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
          stop: Sequence[bool] = (False,)) -> Dict:
    """Sleep to deadlines ``period`` apart for ``duration`` s or until ``stop[0]`` is set
    (a plain flag: a signal handler sets it), write the late wake-ups as they come and
    return the summary (module docstring). A wake-up later than a whole period skips the
    deadlines it missed."""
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
            out.write(json.dumps({"t": now, "late": late}) + "\n")
            out.flush()
        deadline += period
        if now > deadline:
            deadline += period * math.ceil((now - deadline) / period)
    summary = {"summary": True, "seconds": time.monotonic() - start, "period_s": period,
               "wakeups": sum(counts), "worst_s": worst, "worst_at_s": worst_t,
               "bins": {bin_label(i): n for i, n in enumerate(counts)}}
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


def command(priority: int = PRIORITY, period: float = PERIOD, duration: float = math.inf,
            threshold: float = THRESHOLD) -> List[str]:
    return [sys.executable, "-m", "pendubot_tools.bench.jitter", "--priority", str(priority),
            "--period", repr(period), "--duration", repr(duration),
            "--threshold", repr(threshold)]


class Probe:
    """The probe as a child process for the length of a measurement (``bench soak``)."""

    def __init__(self, priority: int = PRIORITY, period: float = PERIOD):
        self.p = subprocess.Popen(command(priority, period), stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                                  start_new_session=True)
        self.stalls: List[Tuple[float, float]] = []
        self.summary: Optional[Dict] = None
        self.error: Optional[str] = None

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGTERM)
        try:
            out, err = self.p.communicate(timeout=10.0)
        except subprocess.TimeoutExpired:
            self.p.kill()
            out, err = self.p.communicate()
        self.stalls, self.summary = read(out.splitlines())
        notes = [l for l in err.splitlines() if l.strip()]
        if self.summary is None or notes:
            self.error = "; ".join(notes[-2:]) or f"probe exited {self.p.returncode}"


def table(s: Dict) -> str:
    bins = "  ".join(f"{k} {v}" for k, v in s["bins"].items())
    return (f"jitter: {s['wakeups']} wake-ups {1e3 * s['period_s']:g} ms apart over "
            f"{s['seconds']:.0f} s at SCHED_FIFO {s.get('priority', PRIORITY)}\n"
            f"worst {1e3 * s['worst_s']:.2f} ms late ({s['worst_at_s']:.1f} s in)\n{bins}"
            + (f"\n{s['fifo']}" if s.get("fifo") else ""))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pendubot_tools.bench.jitter",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--priority", type=int, default=PRIORITY)
    ap.add_argument("--period", type=float, default=PERIOD)
    ap.add_argument("--duration", type=float, default=math.inf)
    ap.add_argument("--threshold", type=float, default=THRESHOLD)
    a = ap.parse_args(argv)
    from pendubot_common.realtime import enter
    why, mem = enter(a.priority)
    if why or mem:
        print(f"jitter probe: {why or mem}", file=sys.stderr)
    stop = [False]

    def _stop(*_):
        stop[0] = True
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _stop)
    probe(a.period, a.duration, a.threshold, stop=stop)
    return 0


if __name__ == "__main__":
    sys.exit(main())
