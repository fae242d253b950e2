"""Process helpers for the graph benchmarks: isolated ROS environment, starting installed
executables and the ros_probe stimulus, process trees and CPU time from /proc."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from typing import Dict, List, Optional

from pendubot_bringup.graph import isolated_env  # noqa: F401  (the benches' procs.isolated_env)

CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process (/proc/<pid>/stat), s; nan if gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            s = fh.read()
    except OSError:
        return float("nan")
    fields = s[s.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def executable(package: str, name: str) -> Optional[str]:
    from pendubot_bringup.paths import find_executable

    try:
        return str(find_executable(package, name))
    except FileNotFoundError:
        return None


def start(cmd: List[str], env: Dict[str, str], log: Optional[str] = None) -> subprocess.Popen:
    out = open(log, "w") if log else subprocess.DEVNULL
    return subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, start_new_session=True)


def stop(p: subprocess.Popen, timeout: float = 5.0) -> None:
    """SIGINT, then SIGTERM, then SIGKILL that one process (group of its own)."""
    if p.poll() is not None:
        return
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            return
        try:
            p.wait(timeout)
            return
        except subprocess.TimeoutExpired:
            continue


def python_module(module: str, *args: str) -> List[str]:
    return [sys.executable, "-m", module, *args]


def stimulus(env: Dict[str, str], rate: float, seconds: float, reply_topic: str,
             pids: List[int], extra=()) -> Dict:
    """Run ``ros_probe stimulus`` (joint_states at ``rate`` for a ``seconds`` window, replies on
    ``reply_topic``, CPU of ``pids`` and of itself); its JSON result, or {"error": ...}."""
    cmd = python_module("pendubot_tools.bench.ros_probe", "stimulus",
                        "--rate", str(rate), "--seconds", str(seconds),
                        "--reply-topic", reply_topic, "--pids", ",".join(map(str, pids)),
                        *extra)
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=seconds + 90)
    lines = [l for l in r.stdout.splitlines() if l.startswith("{")]
    if not lines:
        return {"error": f"stimulus failed (rc {r.returncode}): {r.stderr[-800:]}"}
    return json.loads(lines[-1])


def _ppid(pid: int) -> Optional[int]:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            s = fh.read()
    except OSError:
        return None
    return int(s[s.rindex(")") + 2:].split()[1])


def process_tree(root: int) -> List[int]:
    """``root`` and all its descendants alive now (by the parent pid in /proc/<pid>/stat),
    root first, then breadth first; [] if root is gone."""
    children: Dict[int, List[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            pp = _ppid(int(entry))
            if pp is not None:
                children.setdefault(pp, []).append(int(entry))
    if _ppid(root) is None:
        return []
    out, todo = [], [root]
    while todo:
        pid = todo.pop(0)
        out.append(pid)
        todo += sorted(children.get(pid, []))
    return out


def cmdline(pid: int) -> List[str]:
    """argv of a process ([] if gone or a kernel thread)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            raw = fh.read()
    except OSError:
        return []
    return [a.decode(errors="replace") for a in raw.split(b"\0") if a]


def machine_busy_seconds() -> float:
    """CPU seconds all cores have spent not idle since boot (/proc/stat)."""
    with open("/proc/stat") as fh:
        f = [int(v) for v in fh.readline().split()[1:9]]
    return (sum(f) - f[3] - f[4]) / CLK_TCK
