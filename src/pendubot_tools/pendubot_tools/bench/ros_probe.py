"""Helper processes of the graph benchmarks (run as ``python -m pendubot_tools.bench.ros_probe``).

  stimulus  publish joint_states at --rate with header.stamp = publish time (a held state),
            collect replies on --reply-topic (EffortCommand, stamp = the sample answered):
            latency = receive time - stamp (same clock, same machine); optionally
            controller/state (period, compute_time, latency); CPU of itself and of --pids
            over the window, and the machine's busy CPU seconds in it (all cores).
            Prints one JSON line.
  echo      the bare pair's other half: answers each joint_states sample at once (--mode event)
            or from a timer at --rate with the newest sample (--mode timer, like the
            controller); the timer period it measured goes in ``effort``.
  simwatch  count joint_states and read /diagnostics of the sim node for a window.
  record    record joint_states and controller/state for a window into a JSON file
            (--start-mode: start the idle controller's trial once it is discovered).

Every node uses the EventsExecutor and depth-10 reliable QoS, as the project's nodes do.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

from .procs import cpu_seconds, machine_busy_seconds


def _executor():
    try:
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    except Exception:  # pragma: no cover
        from rclpy.executors import SingleThreadedExecutor
        return SingleThreadedExecutor()


def _now_s(node) -> float:
    return node.get_clock().now().nanoseconds * 1e-9


def _stamp_s(st) -> float:
    return st.sec + st.nanosec * 1e-9


def _spin_until(ex, pred, timeout, node=None):
    """Spin ``ex`` until pred() or timeout s. Uses spin_until_future_complete with a 100 Hz
    check timer (spin_once on the EventsExecutor handles one event per call and starves
    the other timers)."""
    from rclpy.task import Future

    node = node or _NODES[0]
    fut = Future()
    deadline = time.monotonic() + timeout

    def check():
        if not fut.done() and (pred() or time.monotonic() >= deadline):
            fut.set_result(True)

    tm = node.create_timer(0.01, check)
    try:
        ex.spin_until_future_complete(fut, timeout_sec=timeout + 5.0)
    finally:
        node.destroy_timer(tm)
    return pred()


_NODES: list = []


def stimulus(a) -> dict:
    import rclpy
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from pendubot_msgs.msg import EffortCommand, ControllerState

    rclpy.init()
    node = Node(f"bench_stimulus_{a.tag}", start_parameter_services=False)
    _NODES.append(node)
    pub = node.create_publisher(JointState, "joint_states", 10)
    q = [float(v) for v in a.state.split(",")]
    lat, periods, compute, st_lat, replies_t = [], [], [], [], []
    state = {"measuring": False, "first": None, "sent": 0, "replies": 0}

    def on_reply(msg):
        t = _now_s(node)
        if state["first"] is None:
            state["first"] = t
        if state["measuring"]:
            lat.append(t - _stamp_s(msg.header.stamp))
            replies_t.append(t)
            if a.echo_period:
                periods.append(msg.effort)

    def on_state(msg):
        if state["measuring"]:
            periods.append(msg.period)
            compute.append(msg.compute_time)
            st_lat.append(msg.latency)

    node.create_subscription(EffortCommand, a.reply_topic, on_reply, 10)
    if a.controller_state:
        node.create_subscription(ControllerState, "controller/state", on_state, 10)
    msg = JointState()
    msg.name = ["shoulder", "elbow"]
    msg.position = q[:2]
    msg.velocity = q[2:4] if a.velocity else []
    msg.effort = [0.0, 0.0]
    pub_t = []

    def tick():
        msg.header.stamp = node.get_clock().now().to_msg()
        pub.publish(msg)
        state["sent"] += 1
        if state["measuring"]:
            pub_t.append(time.monotonic())

    steady = Clock(clock_type=ClockType.STEADY_TIME)
    node.create_timer(1.0 / a.rate, tick, clock=steady)
    ex = _executor()
    ex.add_node(node)
    ok = _spin_until(ex, lambda: state["first"] is not None, a.discovery_timeout)
    out = {"rate": a.rate, "reply_topic": a.reply_topic}
    if not ok:
        out["error"] = f"no reply on {a.reply_topic} within {a.discovery_timeout} s"
    else:
        _spin_until(ex, lambda: False, 0.5)  # past the discovery losses
        pids = [int(p) for p in a.pids.split(",") if p] if a.pids else []
        import os
        pids_all = [os.getpid()] + pids
        c0 = [cpu_seconds(p) for p in pids_all]
        busy0 = machine_busy_seconds()
        w0 = time.monotonic()
        state["measuring"] = True
        _spin_until(ex, lambda: False, a.seconds)
        state["measuring"] = False
        w1 = time.monotonic()
        busy1 = machine_busy_seconds()
        c1 = [cpu_seconds(p) for p in pids_all]
        win = w1 - w0
        out.update({
            "window_s": win,
            "latency": lat, "period": periods, "compute_time": compute, "state_latency": st_lat,
            "sent": len(pub_t), "stimulus_rate": len(pub_t) / win,
            "replies": len(lat), "reply_rate": len(lat) / win,
            "cpu": {str(p): (b - a_) / win for p, a_, b in zip(pids_all, c0, c1)},
            "stimulus_pid": os.getpid(), "machine_busy_s": busy1 - busy0,
        })
    node.destroy_node()
    rclpy.try_shutdown()
    return out


def echo(a) -> None:
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from pendubot_msgs.msg import EffortCommand

    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    rclpy.init()
    node = Node("bench_echo", start_parameter_services=False)
    _NODES.append(node)
    # the controller node's QoS: joint_states best-effort keep_last 5, command reliable 10
    js_qos = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST,
                        reliability=ReliabilityPolicy.BEST_EFFORT)
    pub = node.create_publisher(EffortCommand, a.reply_topic, 10)
    last = {"stamp": None, "t": None}
    out = EffortCommand()

    if a.mode == "event":
        def on_js(msg):
            out.header.stamp = msg.header.stamp
            out.effort = 0.0 * msg.position[0]
            pub.publish(out)
        node.create_subscription(JointState, "joint_states", on_js, js_qos)
    else:
        def on_js(msg):
            last["stamp"] = msg.header.stamp

        def tick():
            t = time.monotonic()
            per = 0.0 if last["t"] is None else t - last["t"]
            last["t"] = t
            if last["stamp"] is None:
                return
            out.header.stamp = last["stamp"]
            out.effort = per
            pub.publish(out)
        node.create_subscription(JointState, "joint_states", on_js, js_qos)
        node.create_timer(1.0 / a.rate, tick)  # default (ROS) clock, as the controller
    ex = _executor()
    ex.add_node(node)
    try:
        while rclpy.ok():
            _spin_until(ex, lambda: False, 3600.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def simwatch(a) -> dict:
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from diagnostic_msgs.msg import DiagnosticArray

    rclpy.init()
    node = Node("bench_simwatch", start_parameter_services=False)
    _NODES.append(node)
    st = {"measuring": False, "n": 0, "stamps": [], "diag": []}

    def on_js(msg):
        st["n"] += 1
        if st["measuring"]:
            st["stamps"].append(_stamp_s(msg.header.stamp))

    def on_diag(msg):
        for s in msg.status:
            if s.name == "sim":
                d = {kv.key: kv.value for kv in s.values}
                d["_level"] = int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else int(s.level)
                d["_message"] = s.message
                if st["measuring"]:
                    st["diag"].append(d)

    node.create_subscription(JointState, "joint_states", on_js, 10)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 10)
    ex = _executor()
    ex.add_node(node)
    out = {}
    if not _spin_until(ex, lambda: st["n"] > 0, a.discovery_timeout):
        out["error"] = "no joint_states"
    else:
        _spin_until(ex, lambda: False, 1.0)
        c0 = cpu_seconds(a.pid)
        w0 = time.monotonic()
        st["measuring"] = True
        _spin_until(ex, lambda: False, a.seconds)
        st["measuring"] = False
        win = time.monotonic() - w0
        c1 = cpu_seconds(a.pid)
        s = st["stamps"]
        gaps = [b - a_ for a_, b in zip(s, s[1:])]
        med = sorted(gaps)[len(gaps) // 2] if gaps else math.nan
        missed = sum(max(0, int(round(g / med)) - 1) for g in gaps) if gaps else 0
        out = {"window_s": win, "samples": len(s), "sample_rate": len(s) / win,
               "stamp_span_s": (s[-1] - s[0]) if len(s) > 1 else 0.0,
               "median_sample_period": med, "missed_samples": missed,
               "max_gap": max(gaps) if gaps else math.nan,
               "cpu_sim": (c1 - c0) / win, "diagnostics": st["diag"]}
    node.destroy_node()
    rclpy.try_shutdown()
    return out


def record(a) -> dict:
    """Record joint_states (t, q, dq, effort) and controller/state for a window. With
    --start-mode: once the controller's state has come (the controller started idle), ask
    it for that mode (controller/set_mode) and record from its answer on, so the record
    holds the whole trial whenever the controller was discovered."""
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from pendubot_msgs.msg import ControllerState
    from pendubot_msgs.srv import SetMode

    rclpy.init()
    node = Node("bench_record", start_parameter_services=False)
    _NODES.append(node)
    js, cs = [], []

    def on_js(m):
        js.append([_stamp_s(m.header.stamp)] + list(m.position)[:2] + (list(m.velocity)[:2] or [math.nan, math.nan])
                  + [list(m.effort)[0] if len(m.effort) else math.nan])

    def on_cs(m):
        cs.append([_stamp_s(m.header.stamp), m.mode] + [float(v) for v in m.x_hat]
                  + [float(v) for v in m.x_setpoint] + [m.u, m.effort])

    node.create_subscription(JointState, "joint_states", on_js, 100)
    node.create_subscription(ControllerState, "controller/state", on_cs, 100)
    ex = _executor()
    ex.add_node(node)
    _spin_until(ex, lambda: len(js) > 0, a.discovery_timeout)
    js.clear()
    cs.clear()
    if a.ready:
        open(a.ready, "w").write("ready")
    out = {}
    if a.start_mode:
        if not _spin_until(ex, lambda: len(cs) > 0, a.discovery_timeout):
            out["error"] = f"no controller/state within {a.discovery_timeout} s"
        else:
            client = node.create_client(SetMode, "controller/set_mode")
            answer = None
            if client.wait_for_service(timeout_sec=a.discovery_timeout):
                fut = client.call_async(SetMode.Request(mode=a.start_mode))
                _spin_until(ex, fut.done, a.discovery_timeout)
                answer = fut.result() if fut.done() else None
            if answer is None or not answer.success:
                out["error"] = (f"controller/set_mode {a.start_mode}: "
                                + (answer.message if answer is not None else "no answer"))
            js.clear()
            cs.clear()
    if "error" not in out:
        _spin_until(ex, lambda: False, a.seconds)
    node.destroy_node()
    rclpy.try_shutdown()
    with open(a.out, "w") as fh:
        json.dump({"joint_states": js, "controller_state": cs, **out}, fh)
    return {"joint_states": len(js), "controller_state": len(cs), "out": a.out, **out}


def node_workaround(argv) -> None:
    """Run a project node class (``module:Class``) on the EventsExecutor spun by
    spin_until_future_complete instead of spin(): with the rclpy wheels on this machine
    (7.1.5/7.1.6) EventsExecutor.spin() runs no timers (0 ticks in 3 s; docs/benchmarks.md),
    which stops the controller and sim nodes as installed."""
    import importlib

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.task import Future

    target, ros_args = argv[0], argv[1:]
    mod, cls = target.split(":")
    rclpy.init(args=["node"] + ros_args)
    node = getattr(importlib.import_module(mod), cls)()
    ex = _executor()
    ex.add_node(node)
    never = Future()
    try:
        while rclpy.ok():
            ex.spin_until_future_complete(never, timeout_sec=3600.0)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


PRIORITY_ENV = "PENDUBOT_BENCH_PRIORITY"  # SCHED_FIFO priority for every probe process


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    prio = int(os.environ.get(PRIORITY_ENV, "0") or 0)
    if prio > 0:  # before rclpy starts its threads: they inherit the policy
        from pendubot_common.realtime import set_fifo

        why = set_fifo(prio)
        if why:
            print(f"ros_probe: {PRIORITY_ENV}={prio}: {why}", file=sys.stderr)
    if argv and argv[0] == "node":
        node_workaround(argv[1:])
        return 0
    # the transport the graph's nodes use (run_node does the same): the pair it is held
    # against must carry its traffic the same way
    from pendubot_common.spin import discovery_scope, transport_scope
    discovery_scope()
    transport_scope()
    ap = argparse.ArgumentParser(prog="ros_probe")
    sub = ap.add_subparsers(dest="cmd", required=True)
    s = sub.add_parser("stimulus")
    s.add_argument("--rate", type=float, default=1000.0)
    s.add_argument("--seconds", type=float, default=5.0)
    s.add_argument("--reply-topic", default="effort_command")
    s.add_argument("--state", default="3.141592653589793,0,0,0")
    s.add_argument("--velocity", action="store_true")
    s.add_argument("--controller-state", action="store_true")
    s.add_argument("--echo-period", action="store_true")
    s.add_argument("--pids", default="")
    s.add_argument("--tag", default="0")
    s.add_argument("--discovery-timeout", type=float, default=20.0)
    e = sub.add_parser("echo")
    e.add_argument("--mode", choices=("event", "timer"), default="event")
    e.add_argument("--rate", type=float, default=1000.0)
    e.add_argument("--reply-topic", default="bench/echo")
    w = sub.add_parser("simwatch")
    w.add_argument("--seconds", type=float, default=5.0)
    w.add_argument("--pid", type=int, default=0)
    w.add_argument("--discovery-timeout", type=float, default=20.0)
    r = sub.add_parser("record")
    r.add_argument("--seconds", type=float, default=10.0)
    r.add_argument("--out", required=True)
    r.add_argument("--ready", default="")
    r.add_argument("--discovery-timeout", type=float, default=30.0)
    r.add_argument("--start-mode", default="",
                   help="switch the (idle) controller to this mode once it is discovered")
    a = ap.parse_args(argv)
    if a.cmd == "echo":
        echo(a)
        return 0
    res = {"stimulus": stimulus, "simwatch": simwatch, "record": record}[a.cmd](a)
    print(json.dumps(res), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
