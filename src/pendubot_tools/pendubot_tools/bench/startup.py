"""``pendubot bench startup``: how long a user waits on the graph around a run.

Each run is ``pendubot up --plant P --headless --duration D`` as a child process in a fresh
isolated domain, exactly as a user runs it, timed from its start to what it prints:

- ``spawned``: ``[up] started ...``, the processes launched;
- ``trial``: ``[up] trial started``, every process discovered by every other, the sim reset,
  the supervisor armed and the controller switched (``Monitor.start_trial``): the first
  moment of the run;
- ``exit``: the process ended; ``teardown`` = exit - trial - D, the stop of the processes
  after the trial (``Graph.stop``) and the launcher's own exit.

The figures go with the machine and its load (docs/benchmarks.md); nothing here asserts a
time.
"""
from __future__ import annotations

import statistics
import subprocess
import threading
import time
from typing import Dict, List

from . import procs
from .cpu import pendubot_command

SPAWNED = "[up] started "
TRIAL = "[up] trial started"
TIMEOUT_S = 120.0


def run_once(plant: str, duration: float) -> Dict:
    """One ``pendubot up``; the seconds from its start to each milestone, or "error"."""
    cmd = pendubot_command() + ["up", "--plant", plant, "--headless",
                                "--duration", f"{duration:g}"]
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, env=procs.isolated_env(), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True,
                         start_new_session=True)
    out: Dict = {"plant": plant}
    tail: List[str] = []

    def read():
        for line in p.stdout:
            now = time.monotonic() - t0
            if line.startswith(SPAWNED) and "spawned_s" not in out:
                out["spawned_s"] = now
            elif line.startswith(TRIAL) and "trial_s" not in out:
                out["trial_s"] = now
            tail.append(line)
            del tail[:-5]

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    try:
        p.wait(TIMEOUT_S + duration)
    except subprocess.TimeoutExpired:
        procs.stop(p)
    out["exit_s"] = time.monotonic() - t0
    reader.join(5.0)
    if p.returncode != 0 or "trial_s" not in out:
        out["error"] = f"pendubot up exited with {p.returncode}: {''.join(tail).strip()[-300:]}"
    else:
        out["teardown_s"] = out["exit_s"] - out["trial_s"] - duration
    return out


def run(plants: List[str], repeat: int, duration: float) -> Dict:
    runs = [run_once(plant, duration) for plant in plants for _ in range(repeat)]
    return {"duration_s": duration, "repeat": repeat, "runs": runs}


FIELDS = (("spawned_s", "spawned"), ("trial_s", "trial started"),
          ("teardown_s", "teardown"), ("exit_s", "exit"))


def table(res: Dict) -> str:
    """Per rig the median (min-max) of each milestone over the runs without an error."""
    lines = [f"pendubot up --duration {res['duration_s']:g}, s from its start "
             f"(median, min-max over {res['repeat']} runs)",
             f"{'rig':24s} " + " ".join(f"{label:>18s}" for _, label in FIELDS) + "  errors"]
    for plant in dict.fromkeys(r["plant"] for r in res["runs"]):
        mine = [r for r in res["runs"] if r["plant"] == plant]
        ok = [r for r in mine if "error" not in r]
        cells = []
        for key, _ in FIELDS:
            v = [r[key] for r in ok]
            cells.append(f"{statistics.median(v):5.2f} ({min(v):.2f}-{max(v):.2f})"
                         if v else "-")
        lines.append(f"{plant:24s} " + " ".join(f"{c:>18s}" for c in cells)
                     + f"  {len(mine) - len(ok)}")
    for r in res["runs"]:
        if "error" in r:
            lines.append(f"  {r['plant']}: {r['error']}")
    return "\n".join(lines)
