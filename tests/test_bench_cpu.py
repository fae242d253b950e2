"""`pendubot bench cpu`'s pure parts: process trees of real child processes, their names,
the ratio verdict, the table. No test asserts a CPU or timing figure."""
import math
import os
import subprocess
import sys
import time

import pytest

from pendubot_tools.bench import cpu, procs

pytestmark = pytest.mark.process  # compiles / starts processes


def _spawn(script: str) -> subprocess.Popen:
    return subprocess.Popen(["sh", "-c", script], stdin=subprocess.DEVNULL)


def _tree_when(root: int, n: int, timeout: float = 10.0):
    """The tree of ``root`` once it has ``n`` processes (the shell forks them after start)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        tree = procs.process_tree(root)
        if len(tree) >= n:
            return tree
        time.sleep(0.02)
    return procs.process_tree(root)


def _kill_tree(tree):
    for pid in reversed(tree):
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass


def test_process_tree_finds_children_and_grandchildren():
    p = _spawn("sleep 5 & sleep 5 & sh -c 'sleep 5 & wait' & wait")
    try:
        tree = _tree_when(p.pid, 5)
        assert tree[0] == p.pid
        names = [procs.cmdline(pid) for pid in tree[1:]]
        assert names.count(["sleep", "5"]) == 3, names
        inner = [pid for pid, argv in zip(tree[1:], names) if argv[:1] == ["sh"]]
        assert len(inner) == 1
        # the grandchild is in the tree, after its parent
        grand = procs.process_tree(inner[0])
        assert len(grand) == 2 and grand[1] in tree and tree.index(grand[1]) > tree.index(inner[0])
    finally:
        _kill_tree(procs.process_tree(p.pid))
        p.wait()


def test_process_tree_of_a_gone_process_is_empty():
    p = subprocess.Popen(["true"])
    p.wait()
    assert procs.process_tree(p.pid) == []
    assert procs.cmdline(p.pid) == []
    assert math.isnan(procs.cpu_seconds(p.pid))


def test_names_of_ros_nodes_helpers_and_the_launcher(tmp_path):
    # a script as colcon installs a node (interpreter + script path + --ros-args), one
    # remapped by __node, and a helper that is no ROS node
    script = tmp_path / "controller"
    script.write_text(f"#!{sys.executable}\nimport time\ntime.sleep(10)\n")
    script.chmod(0o755)
    q = str(script).replace("'", "")
    p = _spawn(f"'{q}' --ros-args -p plant:=x & "
               f"'{q}' --ros-args -r __node:=sim & "
               f"'{q}' --ros-args -p a:=1 & sleep 7 & wait")
    try:
        tree = _tree_when(p.pid, 5)
        names = cpu.label_processes(tree, p.pid)
        assert names[p.pid] == cpu.LAUNCHER
        got = sorted(names[pid] for pid in tree[1:])
        ctl = sorted(n for n in got if n.startswith("controller"))
        assert len(ctl) == 2 and all(n.startswith("controller (pid ") for n in ctl)
        assert "sim" in got and "sleep 7" in got
    finally:
        _kill_tree(procs.process_tree(p.pid))
        p.wait()


def test_name_from_argv():
    py = "/venv/bin/python3.11"
    assert cpu.name_from_argv([py, "/venv/lib/pendubot_sim/sim", "--ros-args", "-p", "a:=1"]) == "sim"
    assert cpu.name_from_argv(["/opt/ros/lib/pendubot_control/controller", "--ros-args"]) == "controller"
    assert cpu.name_from_argv([py, "/x/driver", "--ros-args", "-r", "__node:=rig"]) == "rig"
    assert cpu.name_from_argv(["ros2", "bag", "record", "-a"]) == "ros2 bag record -a"
    long = cpu.name_from_argv(["helper"] + ["--flag"] * 30)
    assert len(long) == 60 and long.endswith("...")
    assert cpu.name_from_argv([]) == "?"


def test_measure_tree_covers_every_process_and_lists_the_gone():
    p = _spawn("sleep 0.3 & sleep 5 & wait")
    try:
        tree = _tree_when(p.pid, 3)
        assert len(tree) == 3
        long_sleep = [pid for pid in tree if procs.cmdline(pid) == ["sleep", "5"]]
        m = cpu.measure_tree(p.pid, 1.5)
        assert m["gone"] == ["sleep 0.3"]
        assert {r["pid"] for r in m["processes"]} == {p.pid, *long_sleep}
        assert {r["name"] for r in m["processes"]} == {cpu.LAUNCHER, "sleep 5"}
        assert all(math.isfinite(r["cpu_pct"]) for r in m["processes"])
        assert math.isfinite(m["total_pct"]) and math.isfinite(m["others_pct"])
        assert len(m["loadavg"]) == 3
    finally:
        _kill_tree(procs.process_tree(p.pid))
        p.wait()


def test_measure_trees_measures_each_tree_over_the_same_window():
    """Side by side: a busy tree and an idle one measured in one window, each its own
    figure, and "others" is the machine minus both."""
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL)
    idle = _spawn("sleep 5 & wait")
    try:
        _tree_when(idle.pid, 2)
        t0 = time.monotonic()
        b, i = cpu.measure_trees([busy.pid, idle.pid], 1.0)
        assert 1.0 <= time.monotonic() - t0 < 3.0
        assert b["window_s"] == i["window_s"] and b["others_pct"] == i["others_pct"]
        assert b["total_pct"] > 30.0, b      # a core's worth, less what a loaded machine takes
        assert i["total_pct"] < 5.0, i
        assert {r["name"] for r in i["processes"]} == {cpu.LAUNCHER, "sleep 5"}
    finally:
        busy.kill()
        busy.wait()
        _kill_tree(procs.process_tree(idle.pid))
        idle.wait()


@pytest.mark.parametrize("rate,graph,pair,target,met", [
    (200.0, 14.0, 10.0, 1.5, True),
    (200.0, 15.0, 10.0, 1.5, True),      # the target itself is met
    (200.0, 16.0, 10.0, 1.5, False),
    (300.0, 15.0, 10.0, 1.5, True),      # up to 300 Hz the 1.5 target
    (301.0, 15.0, 10.0, 1.2, False),
    (1250.0, 48.0, 40.0, 1.2, True),
    (1250.0, 50.0, 40.0, 1.2, False),
])
def test_verdict(rate, graph, pair, target, met):
    v = cpu.verdict(graph, pair, rate)
    assert v["target"] == target
    assert v["ratio"] == pytest.approx(graph / pair)
    assert v["met"] is met


def test_the_verdict_is_the_median_round_never_the_more_flattering_one():
    r = [{"ratio": 2.0}, {"ratio": 1.4}, {"ratio": 1.7}]
    assert cpu.median_round(r) == 2
    assert cpu.median_round(r[:2]) == 0          # two rounds: the upper of the middle pair
    assert cpu.median_round([{"ratio": 1.2}]) == 0
    # a round without a ratio (a graph that fell) is the worst, not left out
    assert cpu.median_round([{"ratio": 1.3}, {"ratio": None}, {"ratio": 1.4}]) == 2
    assert cpu.median_round([{"ratio": None}, {"ratio": 1.3}]) == 0


def test_verdict_without_a_figure():
    for g, p in ((None, 10.0), (20.0, None), (20.0, 0.0), (math.nan, 10.0)):
        v = cpu.verdict(g, p, 200.0)
        assert v["ratio"] is None and v["met"] is None and v["target"] == 1.5


def _rig(plant, rate, graph, pair, extra_nodes=(), error=None):
    per = {"launcher/monitor": 10.0, "supervisor": 20.0, "sim": 15.0, "controller": 30.0,
           **dict(extra_nodes)}
    r = {"plant": plant, "rate": rate,
         "graph": {"total_pct": graph, "per_node_pct": per, "others_pct": 12.0,
                   "loadavg": [1.5, 1.0, 1.0], "swingup_s": 1.2},
         "pair": {"total_pct": pair, "stimulus_pct": pair / 2, "echo_pct": pair / 2,
                  "stimulus_rate": rate, "reply_rate": rate, "others_pct": 3.0,
                  "loadavg": [1.4, 1.0, 1.0]},
         "verdict": cpu.verdict(graph, pair, rate)}
    if error:
        r["error"] = error
    return r


def test_table():
    res = {"skip_s": 5.0, "window_s": 8.0, "nproc": 2, "rigs": [
        _rig("block1996_energy", 200.0, 75.0, 20.0, [("bag_recorder", 4.0)]),
        _rig("kourtikakis2014", 1250.0, 57.5, 50.0),
        {"plant": "nowhere", "rate": None, "error": "plant nowhere: no such file"},
        _rig("quanser_mck", 200.0, 75.0, 50.0, error="graph: not in balance through the window"),
    ]}
    res["rigs"][1]["graph"]["failed_attempts"] = ["graph: not in balance"]
    res["rigs"][1]["rounds"] = [{"ratio": 1.3}, {"ratio": 1.15}, {"ratio": None}]
    text = cpu.table(res)
    assert "rounds (graph/pair, in turn; the median's figures shown): 1.30, 1.15, -" in text
    side = cpu.table(dict(res, side_by_side=True))
    assert "rounds (graph/pair, side by side, window by window; the median's figures " \
        "shown): 1.30, 1.15, -" in side
    assert "pair at normal scheduling" in text
    rt = cpu.table(dict(res, pair_priorities=cpu.PAIR_PRIORITIES))
    assert "pair at stimulus SCHED_FIFO 80, echo SCHED_FIFO 60 (the sim's and the " \
        "controller's)" in rt
    res["rigs"][0]["pair"]["stimulus_rate"] = None   # side by side: no rates of its own
    assert "pair: stimulus 10.0, echo 10.0; others" in cpu.table(res)
    lines = text.splitlines()
    block = next(l for l in lines if l.startswith("block1996_energy"))
    assert "75.0" in block and "20.0" in block and "3.75" in block and block.endswith("NOT MET")
    kour = next(l for l in lines if l.startswith("kourtikakis2014"))
    assert "1250" in kour and "1.15" in kour and "<= 1.2" in kour and kour.endswith("| MET")
    assert next(l for l in lines if l.startswith("nowhere")).split("| ", 2)[2].startswith("ERROR plant")
    q = next(l for l in lines if l.startswith("quanser_mck"))
    assert "ERROR graph: not in balance" in q and "MET" not in q
    nodes = lines[lines.index(block) + 1]
    order = [nodes.index(n) for n in ("sim", "controller", "supervisor", "launcher/monitor",
                                      "bag_recorder")]
    assert order == sorted(order), nodes
    assert "load 1.50" in nodes and "swing-up 1.20 s" in nodes
    assert "stimulus 10.0, echo 10.0" in lines[lines.index(block) + 2]
    assert lines[lines.index(kour) + 2].strip() == \
        "graph attempt 1 failed (run again): graph: not in balance"
    # the error row keeps its measured figures below it
    assert lines[lines.index(q) + 1].lstrip().startswith("graph: sim 15.0")


def test_summary_is_the_last_json_line():
    log = 'noise\n{"not": "this"}\n[up] trial started: swingup toward top\n{"balanced": true}\n'
    assert cpu._summary(log) == {"balanced": True}
    assert cpu._summary("no summary\n") is None


def test_pendubot_command_is_installed():
    cmd = cpu.pendubot_command()
    r = subprocess.run(cmd + ["up", "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "--headless" in r.stdout
