"""Pure-model integration speed and the sim node's achieved rate."""
from __future__ import annotations

import json
import os
import tempfile
import time
from typing import Dict

import numpy as np


def numpy_rk4_step(p, x: np.ndarray, u: float, h: float) -> np.ndarray:
    """Plain numpy RK4 on pendubot_model.dynamics.f (np arrays, np.linalg.solve)."""
    from pendubot_model.dynamics import f

    k1 = f(p, x, u)
    k2 = f(p, x + 0.5 * h * k1, u)
    k3 = f(p, x + 0.5 * h * k2, u)
    k4 = f(p, x + h * k3, u)
    return x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def pure(plant_name: str = "block1996_energy", h: float = 1e-3, seconds: float = 2.0) -> Dict:
    """Steps/s of Integrator.step and of numpy RK4, each for about ``seconds``."""
    from pendubot_model import Integrator, load_plant

    p = load_plant(plant_name)
    integ = Integrator(p)
    x = (0.3, -0.2, 0.0, 0.0)
    n = 0
    t0 = time.perf_counter()
    while True:
        for _ in range(2000):
            x = integ.step(x, 0.5, h)
        n += 2000
        dt = time.perf_counter() - t0
        if dt > seconds:
            break
    fast = n / dt
    xn = np.array([0.3, -0.2, 0.0, 0.0])
    m = 0
    t0 = time.perf_counter()
    while True:
        for _ in range(200):
            xn = numpy_rk4_step(p, xn, 0.5, h)
        m += 200
        dt2 = time.perf_counter() - t0
        if dt2 > seconds / 2:
            break
    slow = m / dt2
    return {"plant": plant_name, "h": h, "integrator_steps_per_s": fast,
            "integrator_rtf": fast * h, "numpy_steps_per_s": slow, "numpy_rtf": slow * h,
            "speedup": fast / slow, "target_rtf": 200.0, "met": fast * h >= 200.0}


def node(plant_name: str = "block1996_energy", seconds: float = 5.0, step_rate: float = 1000.0) -> Dict:
    """Start the installed sim node in an isolated domain; count joint_states and read its
    /diagnostics over a window."""
    from . import procs

    exe = procs.executable("pendubot_sim", "sim")
    if exe is None:
        return {"error": "sim executable not installed (tools/setup.sh)"}
    env = procs.isolated_env()
    log = os.path.join(tempfile.gettempdir(), f"bench_sim_{os.getpid()}.log")
    # the same node class in a bench process (ros_probe node), which spins it in slices as
    # run_node does (EventsExecutor.spin() runs no timers with these rclpy wheels)
    sim = procs.start(procs.python_module("pendubot_tools.bench.ros_probe", "node",
                                          "pendubot_sim.sim_node:SimNode", "--ros-args",
                                          "-p", f"plant:={plant_name}",
                                          "-p", f"step_rate:={step_rate}"), env, log)
    try:
        import subprocess
        r = subprocess.run(procs.python_module("pendubot_tools.bench.ros_probe", "simwatch",
                                               "--seconds", str(seconds), "--pid", str(sim.pid)),
                           env=env, capture_output=True, text=True, timeout=seconds + 60)
        line = [l for l in r.stdout.splitlines() if l.startswith("{")]
        if not line:
            return {"error": f"probe failed: {r.stderr[-500:]}"}
        res = json.loads(line[-1])
    finally:
        procs.stop(sim)
    res["plant"] = plant_name
    res["mode"] = "SimNode class, spin workaround"
    res["step_rate_nominal"] = step_rate
    return res
