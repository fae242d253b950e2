"""thread_priority (pendubot_common.realtime): SCHED_FIFO for every thread of a node process
when permitted, a clear reason otherwise; a node started with it really runs FIFO."""
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pendubot_common.realtime import set_fifo
from pendubot_model.paramspec import node_section

ROOT = Path(__file__).resolve().parents[1]


def _policies(pid):
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out[int(tid)] = (os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority)
        except ProcessLookupError:
            pass
    return out


def _permitted(priority: int) -> bool:
    import resource

    return os.geteuid() == 0 or resource.getrlimit(resource.RLIMIT_RTPRIO)[0] >= priority


@pytest.mark.process
def test_set_fifo_applies_to_every_thread_or_says_why():
    # a child with a few threads
    child = subprocess.Popen([sys.executable, "-c",
                              "import threading, time\n"
                              "for _ in range(3):\n"
                              "    threading.Thread(target=time.sleep, args=(30,), daemon=True).start()\n"
                              "print('ready', flush=True)\n"
                              "time.sleep(30)"], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"   # its threads are running
        assert set_fifo(0, child.pid) is None  # 0 = off: nothing changes
        assert all(p == os.SCHED_OTHER for p, _ in _policies(child.pid).values())
        why = set_fifo(5, child.pid)
        pol = _policies(child.pid)
        assert len(pol) >= 4
        if _permitted(5):
            assert why is None
            assert all(p == (os.SCHED_FIFO, 5) for p in pol.values()), pol
        else:
            assert "not permitted" in why
            assert all(p == os.SCHED_OTHER for p, _ in pol.values())
    finally:
        child.kill()
        child.wait()


def test_controller_process_runs_fifo_with_thread_priority(ros_env, tmp_path):
    exe = ROOT / ".venv" / "lib" / "pendubot_control" / "controller"
    if not exe.exists():
        pytest.skip("controller not installed")
    log = open(tmp_path / "controller.log", "w+")
    proc = subprocess.Popen([str(exe), "--ros-args", "-p", "thread_priority:=7"],
                            env=ros_env, stdout=log, stderr=subprocess.STDOUT)
    try:
        end = time.monotonic() + 30
        text = ""
        while time.monotonic() < end and "thread_priority 7" not in text:
            time.sleep(0.2)
            log.seek(0)
            text = log.read()
        assert "thread_priority 7" in text, text[-2000:]
        pol = _policies(proc.pid)
        if _permitted(7):
            # every thread of the process: the executor's and the middleware's
            assert len(pol) > 1 and all(p == (os.SCHED_FIFO, 7) for p in pol.values()), pol
        else:
            assert "normal scheduling" in text
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        log.close()


def test_node_configs_carry_the_priorities():
    """config/<node>.yaml (what `ros2 run`, the launch file and `pendubot up` read) give the
    loop's nodes their real-time priorities: the plant first, the controller last."""
    import yaml

    from pendubot_common.realtime import PARAM, PRIORITIES

    for node, prio in PRIORITIES.items():
        data = yaml.safe_load((ROOT / "config" / f"{node}.yaml").read_text())
        assert node_section(data, node)[PARAM] == prio, node
    assert PRIORITIES["sim"] > PRIORITIES["supervisor"] > PRIORITIES["controller"]


def test_permitted_probe_changes_nothing_and_agrees_with_set_fifo():
    from pendubot_common.realtime import permitted

    before = _policies(os.getpid())
    why = permitted(5)
    assert _policies(os.getpid()) == before  # the probe thread is gone, nothing else moved
    assert (why is None) == _permitted(5)


def test_a_realtime_node_drops_to_normal_scheduling_before_teardown(tmp_path, ros_env):
    # a teardown that spins at SCHED_FIFO would starve its core: run_node reverts first
    if not _permitted(9):
        pytest.skip("SCHED_FIFO not permitted here")
    code = ("import os, sys\n"
            "from rclpy.node import Node\n"
            "from pendubot_common import run_node\n"
            "class N(Node):\n"
            "    def __init__(self):\n"
            "        super().__init__('teardown_probe')\n"
            "        self.create_timer(0.05, self.tick)\n"
            "        self.n = 0\n"
            "    def tick(self):\n"
            "        self.n += 1\n"
            "        if self.n == 3:\n"
            "            print('running', os.sched_getscheduler(0), flush=True)\n"
            "            os.kill(os.getpid(), 2)\n"
            "    def on_exit(self):\n"
            "        print('exit', os.sched_getscheduler(0), flush=True)\n"
            "sys.exit(run_node(N, ['x', '--ros-args', '-p', 'thread_priority:=9']))\n")
    r = subprocess.run([sys.executable, "-c", code], env=ros_env, capture_output=True,
                       text=True, timeout=60)
    lines = dict(ln.split() for ln in r.stdout.splitlines() if ln.split()[0] in ("running", "exit"))
    assert lines == {"running": str(os.SCHED_FIFO), "exit": str(os.SCHED_OTHER)}, r.stdout + r.stderr


@pytest.mark.process
def test_exit_deadline_ends_a_process_whose_teardown_hangs():
    # the last step of every node process and bag tool (node destruction) runs under it:
    # a teardown that spins for good (seen: a bag player in destroy_when_not_in_use) exits
    # with the code given, after the deadline, saying why; a cancelled one changes nothing
    import subprocess
    import sys
    import time

    code = ("import time, sys\n"
            "from pendubot_common import exit_deadline\n"
            "w = exit_deadline(3, 'demo', seconds=0.5)\n"
            "if sys.argv[1] == 'cancel':\n"
            "    w.cancel()\n"
            "    time.sleep(1.0)\n"
            "    sys.exit(0)\n"
            "time.sleep(30)\n")
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", code, "hang"], capture_output=True, text=True,
                       timeout=20)
    assert r.returncode == 3 and time.monotonic() - t0 < 15
    assert "demo: node destruction did not finish within 0.5 s" in r.stderr
    r = subprocess.run([sys.executable, "-c", code, "cancel"], capture_output=True, text=True,
                       timeout=20)
    assert r.returncode == 0 and r.stderr == ""
    # the form the node processes and bag tools use: a destroy_node() that never returns
    code = ("import time\n"
            "from pendubot_common import destroy_under_deadline\n"
            "class Stuck:\n"
            "    def destroy_node(self):\n"
            "        time.sleep(30)\n"
            "destroy_under_deadline(Stuck(), 4, 'stuck', shutdown=False, seconds=0.5)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=20)
    assert r.returncode == 4 and "stuck: node destruction did not finish" in r.stderr
