"""Process helpers for the graph benchmarks: isolated ROS environment, starting installed
executables, CPU time from /proc."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional

CLK_TCK = os.sysconf("SC_CLK_TCK")


def isolated_env(domain: Optional[int] = None) -> Dict[str, str]:
    """os.environ with a unique ROS_DOMAIN_ID (100..230) and localhost-only discovery."""
    env = dict(os.environ)
    if domain is None:
        domain = random.Random(os.getpid() ^ time.time_ns()).randint(100, 230)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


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
