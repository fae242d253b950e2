"""A recorded run as numpy arrays: read from a bag, or write a synthetic one (tests, demos).

``read_run(bag)`` -> dict (the schema ``plot.plot_run`` and ``identify_cli`` take):

    t          (N,)   joint_states header stamps, s since t_origin (computed from the integer
                      sec/nanosec, so no float64 rounding of epoch-sized stamps)
    t_origin   float  absolute stamp of the first joint sample, s
    q          (N, 2) positions [q1, q2], rad (as published: encoder-quantised)
    dq         (N, 2) published velocities, or None (the rig publishes none)
    effort     (N,)   effort[0]: applied shoulder torque after saturation, N*m
    state_t    (M,)   controller/state header stamps, s since t_origin } None when the bag
    mode       (M,)   mode names (str)                             } has no controller/state
    x_hat      (M, 4) estimated state [q1, q2, dq1, dq2]           }
    x_setpoint (M, 4) setpoint                                     }
    u_effort   (M,)   controller effort (N*m, what it published)   }
    saturated  (M,)   bool                                         }

Topics are matched with or without the leading '/' (``joint_states`` or ``/joint_states``).

Bag access goes through ``_messages(bag, types)``, on the project's reader
(pendubot_bag.read_messages: chunk CRCs checked, type names resolved safely).
"""
from __future__ import annotations

from typing import Dict, Iterator, Optional, Tuple

import numpy as np

JOINT_STATES = "joint_states"
CONTROLLER_STATE = "controller/state"


def _norm(topic: str) -> str:
    return topic.lstrip("/")


def _stamp(msg) -> int:
    st = msg.header.stamp
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


JOINT_STATES_TYPE = "sensor_msgs/msg/JointState"
CONTROLLER_STATE_TYPE = "pendubot_msgs/msg/ControllerState"


def open_bag(bag):
    """An open pendubot_bag.BagReader of ``bag`` (a path, or one already open, returned
    as it is): a command opens its bag once, so the bag's warnings come once."""
    from pendubot_bag import BagReader
    return bag if isinstance(bag, BagReader) else BagReader(str(bag))


def _messages(bag, types: Dict[str, str]) -> Iterator[Tuple[str, int, object]]:
    """Yield (normalised topic, log_time_ns, msg) for the wanted topics (names normalised,
    ``types``: name -> the type it must have). A joint topic recorded as another type is a
    ValueError that names both; any other wanted topic of another type is skipped with a
    warning (the plot loses its panels, not the run)."""
    import warnings
    from pendubot_bag import read_messages
    reader = open_bag(bag)
    bag = reader.path
    wanted = {_norm(t): typ for t, typ in types.items()}
    skip = set()
    for name, info in reader.topics().items():
        want = wanted.get(_norm(name))
        if want and info.type_name != want:
            what = f"{bag}: {name} is recorded as {info.type_name or 'an unknown type'}, not {want}"
            if want == JOINT_STATES_TYPE:
                raise ValueError(what)
            warnings.warn(what + "; ignored", RuntimeWarning, stacklevel=3)
            skip.add(name)
    names = sorted(n for w in wanted for n in (w, "/" + w) if n not in skip)
    for topic, _type, log_ns, _pub, msg in read_messages(reader, names, on_missing_type="skip"):
        yield _norm(topic), log_ns, msg


def rig_topics(bag, namespace: Optional[str] = None) -> Tuple[str, str]:
    """(joint_states, controller/state) topic names of the rig in a bag (a path or an open
    BagReader): under ``namespace`` when given; else the bag's one rig, namespaced or not
    (a bag of ``pendubot bag record --namespace NS`` holds /NS/joint_states). ValueError
    when the bag holds several rigs and no namespace says which."""
    if namespace is not None:
        from pendubot_bringup.graph_spec import resolve
        return resolve(JOINT_STATES, namespace), resolve(CONTROLLER_STATE, namespace)
    names = sorted(open_bag(bag).topics())
    rigs = sorted(n[:-len(JOINT_STATES)].rstrip("/") for n in names
                  if _norm(n) == JOINT_STATES or n.endswith("/" + JOINT_STATES))
    if len(rigs) > 1:
        raise ValueError(f"the bag holds several rigs ({', '.join(r or '/' for r in rigs)}): "
                         "give --namespace")
    ns = rigs[0] if rigs else ""
    return f"{ns}/{JOINT_STATES}", f"{ns}/{CONTROLLER_STATE}"


def read_run(bag, joint_topic: str = JOINT_STATES,
             state_topic: str = CONTROLLER_STATE) -> Dict[str, Optional[np.ndarray]]:
    """The arrays of one run (see module docstring; ``bag``: a path or an open BagReader).
    Raises ValueError without joint_states."""
    bag = open_bag(bag)
    js_t, js_q, js_dq, js_e = [], [], [], []
    st = {"state_t": [], "mode": [], "x_hat": [], "x_setpoint": [], "u_effort": [],
          "saturated": []}
    jt, stt = _norm(joint_topic), _norm(state_topic)
    for topic, _log, msg in _messages(bag, {jt: JOINT_STATES_TYPE, stt: CONTROLLER_STATE_TYPE}):
        if topic == jt:
            pos = list(msg.position)
            if len(pos) < 2:
                continue
            js_t.append(_stamp(msg))
            js_q.append(pos[:2])
            vel = list(msg.velocity)
            js_dq.append(vel[:2] if len(vel) >= 2 else [np.nan, np.nan])
            eff = list(msg.effort)
            js_e.append(eff[0] if eff else np.nan)
        elif topic == stt:
            st["state_t"].append(_stamp(msg))
            st["mode"].append(str(msg.mode))
            st["x_hat"].append(list(msg.x_hat))
            st["x_setpoint"].append(list(msg.x_setpoint))
            st["u_effort"].append(float(msg.effort))
            st["saturated"].append(bool(msg.saturated))
    if not js_t:
        raise ValueError(f"{bag.path}: no {jt} messages with two positions")
    order = np.argsort(js_t, kind="stable")
    dq = np.asarray(js_dq, dtype=float)[order]
    ns = np.asarray(js_t, dtype=np.int64)[order]
    origin = int(ns[0])
    out: Dict[str, Optional[np.ndarray]] = {
        "t": (ns - origin) * 1e-9, "t_origin": origin * 1e-9,
        "q": np.asarray(js_q, dtype=float)[order],
        "dq": None if np.all(np.isnan(dq)) else dq,
        "effort": np.asarray(js_e, dtype=float)[order]}
    if st["state_t"]:
        o = np.argsort(st["state_t"], kind="stable")
        out.update({"state_t": (np.asarray(st["state_t"], dtype=np.int64)[o] - origin) * 1e-9,
                    "mode": np.asarray(st["mode"], dtype=object)[o],
                    "x_hat": np.asarray(st["x_hat"], dtype=float)[o],
                    "x_setpoint": np.asarray(st["x_setpoint"], dtype=float)[o],
                    "u_effort": np.asarray(st["u_effort"], dtype=float)[o],
                    "saturated": np.asarray(st["saturated"], dtype=bool)[o]})
    else:
        out.update({k: None for k in st})
    return out


def crop(run: Dict, t0: Optional[float] = None, t1: Optional[float] = None) -> Dict:
    """The part of a run with t0 <= t <= t1 (s, same origin as run["t"])."""
    lo = -np.inf if t0 is None else t0
    hi = np.inf if t1 is None else t1
    out = dict(run)
    m = (run["t"] >= lo) & (run["t"] <= hi)
    for k in ("t", "q", "effort", "dq"):
        if run.get(k) is not None:
            out[k] = run[k][m]
    if run.get("state_t") is not None:
        ms = (run["state_t"] >= lo) & (run["state_t"] <= hi)
        for k in ("state_t", "mode", "x_hat", "x_setpoint", "u_effort", "saturated"):
            out[k] = run[k][ms]
    return out


def mode_span(run: Dict, mode: str) -> Optional[Tuple[float, float]]:
    """(first, last) controller/state stamp with this mode, or None."""
    if run.get("state_t") is None:
        return None
    m = run["mode"] == mode
    if not np.any(m):
        return None
    ts = run["state_t"][m]
    return float(ts[0]), float(ts[-1])


# ---------------------------------------------------------------------------------------
# writing synthetic runs
# ---------------------------------------------------------------------------------------
def _time(ns: int):
    from builtin_interfaces.msg import Time
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def write_run_bag(path, t, q, effort, *, dq=None, state: Optional[Dict] = None,
                  epoch: float = 1_700_000_000.0) -> None:
    """Write a bag folder with ``/joint_states`` (and ``/controller/state`` when ``state`` =
    dict(t, mode, x_hat, x_setpoint, u [native], effort [N*m], saturated?) is given), stamps
    epoch + t, with the project's BagWriter (rosbag2 layout)."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from pendubot_msgs.msg import ControllerState

    e_ns = int(round(epoch * 1e9))

    def at(tk: float, offset_ns: int = 0) -> int:   # integer ns: no float64 rounding
        return e_ns + int(round(float(tk) * 1e9)) + offset_ns

    from pendubot_control.modes import MODE_IDS as modes
    msgs = []
    for k in range(len(t)):
        m = JointState()
        m.header.stamp = _time(at(t[k]))
        m.name = ["shoulder", "elbow"]
        m.position = [float(q[k][0]), float(q[k][1])]
        m.velocity = [] if dq is None else [float(dq[k][0]), float(dq[k][1])]
        m.effort = [float(effort[k]), 0.0]
        msgs.append(("/joint_states", "sensor_msgs/msg/JointState", at(t[k]), m))
    if state is not None:
        for k in range(len(state["t"])):
            s = ControllerState()
            s.header.stamp = _time(at(state["t"][k]))
            s.mode = str(state["mode"][k])
            s.mode_id = modes.get(s.mode, 0)
            s.x_hat = [float(v) for v in state["x_hat"][k]]
            s.x_setpoint = [float(v) for v in state["x_setpoint"][k]]
            s.u = float(state.get("u", state["effort"])[k])
            s.effort = float(state["effort"][k])
            sat = state.get("saturated")
            s.saturated = bool(sat[k]) if sat is not None else False
            s.step = k
            msgs.append(("/controller/state", "pendubot_msgs/msg/ControllerState",
                         at(state["t"][k], 100_000), s))
    msgs.sort(key=lambda m: m[2])
    from pendubot_bag import BagWriter
    w = BagWriter(path)
    try:
        for topic, typ, _, _ in msgs:
            w.add_topic(topic, typ)
        for topic, _typ, ts, m in msgs:
            w.write(topic, serialize_message(m), ts)
    finally:
        w.close()
