"""Controller node as a separate process: commands (effort_command) answer joint samples with
their stamps; controller/state comes at state_rate on the step stamps and at once on a change
of mode or setpoint; parameters set through AsyncParameterClient (what `ros2 param set` does)
are validated."""
import math
import signal
import subprocess
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXE = ROOT / ".venv" / "lib" / "pendubot_control" / "controller"

rclpy = pytest.importorskip("rclpy")


@pytest.fixture
def graph(ros_env):
    proc = subprocess.Popen(
        [str(EXE), "--ros-args", "--params-file", str(ROOT / "config" / "controller.yaml"),
         "-p", "plant:=block1996_energy", "-p", "rate:=500.0", "-p", "start_mode:=balance"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    import rclpy
    from rclpy.node import Node

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = Node("test_controller_node", context=ctx)
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    yield node, ex, proc
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    node.destroy_node()
    ex.shutdown()
    rclpy.shutdown(context=ctx)


def _spin_until(ex, cond, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
        if cond():
            return True
    return False


def _param_setter(node, ex):
    """set_parameters on the controller over its parameter service (as `ros2 param set`)."""
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(node, "controller")
    assert client.wait_for_services(timeout_sec=10)

    def set_params(params):
        fut = client.set_parameters(params)
        assert _spin_until(ex, fut.done, 10)
        return fut.result().results

    return client, set_params


def test_commands_and_parameters(graph):
    from builtin_interfaces.msg import Time
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pendubot_msgs.msg import ControllerState, EffortCommand
    from pendubot_msgs.srv import SetSetpoint

    node, ex, proc = graph
    cmds, states = [], []
    node.create_subscription(EffortCommand, "effort_command", cmds.append, 10)
    node.create_subscription(ControllerState, "controller/state", states.append, 10)
    pub = node.create_publisher(JointState, "joint_states", 10)

    def send(k, q1=math.pi + 0.02, q2=-0.01):
        m = JointState()
        m.header.stamp = Time(sec=1000 + k // 500, nanosec=(k % 500) * 2_000_000)
        m.name = ["elbow", "shoulder"]  # order must not matter
        m.position = [q2, q1]
        pub.publish(m)

    # wait for discovery: keep sending until commands come back
    k = 0
    end = time.monotonic() + 20
    while not cmds and time.monotonic() < end:
        send(k)
        k += 1
        ex.spin_once(timeout_sec=0.01)
    assert cmds, proc.stdout.read1().decode() if proc.poll() is not None else "no command"
    # stamps of commands are stamps of samples we sent
    sent = {(1000 + i // 500, (i % 500) * 2_000_000) for i in range(k + 200)}
    for _ in range(100):
        send(k)
        k += 1
        ex.spin_once(timeout_sec=0.003)
    _spin_until(ex, lambda: False, 0.2)
    assert all((c.header.stamp.sec, c.header.stamp.nanosec) in sent for c in cmds)
    last = cmds[-1]
    assert (last.header.stamp.sec, last.header.stamp.nanosec) == (1000 + (k - 1) // 500,
                                                                  ((k - 1) % 500) * 2_000_000)
    # balance at top with q1 error +0.02: effort finite, in N*m within the plant limit
    assert abs(last.effort) <= 10.0 * 0.48072 + 1e-9
    st = states[-1]
    assert st.mode == "balance" and st.period > 0 and st.compute_time > 0
    # the step's compute time over the last steps: p50 <= p99 <= max, the newest within
    p50, p99, mx = st.compute_stats
    assert 0 < p50 <= p99 <= mx and st.compute_time <= mx and st.jobs_pending <= 2
    assert abs(st.x_setpoint[0] - math.pi) < 1e-9
    assert abs(st.effort - st.u * 0.48072) < 1e-9
    # the model in use is the parameter file's (block1996_energy), nothing adopted yet
    from pendubot_model import load_plant
    assert list(st.model_theta) == list(load_plant("block1996_energy").theta)
    assert st.model_adaptations == 0

    client, set_params = _param_setter(node, ex)

    def get(names):
        fut = client.get_parameters(names)
        assert _spin_until(ex, fut.done, 10)
        return [v for v in fut.result().values]

    # the energy swing-up's target: the setpoint's energy (the top: E_top) + the margin
    margin = get(["energy_margin"])[0].double_value
    assert st.energy_target == pytest.approx(st.energy_setpoint * (1.0 + margin), rel=1e-9)

    # good value
    r = set_params([Parameter("balance_R", Parameter.Type.DOUBLE, 2.0)])
    assert r[0].successful, r[0].reason
    assert get(["balance_R"])[0].double_value == 2.0
    # bad: wrong vector length
    r = set_params([Parameter("balance_Q", Parameter.Type.DOUBLE_ARRAY, [1.0, 2.0])])
    assert not r[0].successful and "4" in r[0].reason
    # the old value stays in force: the default
    from pendubot_control.parameters import defaults
    assert list(get(["balance_Q"])[0].double_array_value) == list(defaults()["balance_Q"])
    # bad: out of range
    r = set_params([Parameter("rate", Parameter.Type.DOUBLE, 1e6)])
    assert not r[0].successful and r[0].reason
    assert get(["rate"])[0].double_value == 500.0
    # bad: uncontrollable setpoint (q1 = pi/2 on the up branch gives q2 = pi/2)
    r = set_params([Parameter("setpoint_q1", Parameter.Type.DOUBLE, math.pi / 2)])
    assert not r[0].successful and "uncontrollable" in r[0].reason
    assert math.isnan(get(["setpoint_q1"])[0].double_value)
    # read-only
    r = set_params([Parameter("plant", Parameter.Type.STRING, "quanser_mck")])
    assert not r[0].successful

    # good setpoint through the parameter: visible in behaviour (state's x_setpoint) once
    # built in the worker, a few steps on; until then the old setpoint holds (state_rate
    # 25 Hz: one state per 20 steps, and one at once when the setpoint changes)
    r = set_params([Parameter("setpoint_q1", Parameter.Type.DOUBLE, math.pi + 0.1)])
    assert r[0].successful, r[0].reason
    n0 = len(states)

    def moved():
        return any(abs(s.x_setpoint[0] - (math.pi + 0.1)) < 1e-9 for s in states[n0:])

    # the build queues behind what the worker has in hand (the start-up's designs): allow
    # a loaded machine 30 s
    end = time.monotonic() + 30.0
    while time.monotonic() < end:
        send(k)
        k += 1
        ex.spin_once(timeout_sec=0.003)
        if moved():
            break
    assert moved(), "the setpoint's build was not installed within 30 s"
    first = next(i for i in range(n0, len(states))
                 if abs(states[i].x_setpoint[0] - (math.pi + 0.1)) < 1e-9)
    assert all(abs(s.x_setpoint[0] - math.pi) < 1e-9 for s in states[n0:first])
    for _ in range(30):
        send(k)
        k += 1
        ex.spin_once(timeout_sec=0.003)
    for s in (states[first], states[-1]):
        assert abs(s.x_setpoint[0] - (math.pi + 0.1)) < 1e-9
        assert abs(s.x_setpoint[1] + 0.1) < 1e-9

    # the service keeps the parameters in sync, refuses with a reason
    cli = node.create_client(SetSetpoint, "controller/set_setpoint")
    assert cli.wait_for_service(timeout_sec=5)
    fut = cli.call_async(SetSetpoint.Request(q1=math.pi - 0.1, branch="up"))
    assert _spin_until(ex, fut.done, 5)
    assert fut.result().success, fut.result().message
    assert abs(get(["setpoint_q1"])[0].double_value - (math.pi - 0.1)) < 1e-12
    fut = cli.call_async(SetSetpoint.Request(q1=3 * math.pi / 2, branch="up"))
    assert _spin_until(ex, fut.done, 5)
    assert not fut.result().success and "uncontrollable" in fut.result().message
    assert abs(get(["setpoint_q1"])[0].double_value - (math.pi - 0.1)) < 1e-12

    # rate retunable live (timer re-created)
    r = set_params([Parameter("rate", Parameter.Type.DOUBLE, 200.0)])
    assert r[0].successful, r[0].reason
    assert proc.poll() is None


def _held_sample_sender(pub, sec0, per_second):
    """send(k): the held state just off the top, stamped sec0 + k / per_second s."""
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState

    step_ns = 1_000_000_000 // per_second

    def send(k):
        m = JointState()
        m.header.stamp = Time(sec=sec0 + k // per_second, nanosec=(k % per_second) * step_ns)
        m.name = ["shoulder", "elbow"]
        m.position = [math.pi + 0.01, -0.01]
        pub.publish(m)
    return send


def test_trigger_sample_decimates_on_stamps_and_timer_repeats(graph):
    """trigger sample (default): a command per due sample, decided on the samples' stamps
    (rate 20 Hz, samples stamped every 10 ms: every 5th answers), none once samples stop;
    fill_in (set live, samples slower than rate: rate 200 Hz): one command per sample, with
    the step planned for the rest of its period; fill_in false again: nothing planned;
    trigger timer (set live): the timer keeps answering the last sample."""
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pendubot_msgs.msg import EffortCommand

    node, ex, proc = graph
    cmds = []
    node.create_subscription(EffortCommand, "effort_command", cmds.append, 50)
    pub = node.create_publisher(JointState, "joint_states", 50)
    _, set_params = _param_setter(node, ex)
    r = set_params([Parameter("rate", Parameter.Type.DOUBLE, 20.0)])
    assert r[0].successful, r[0].reason

    send = _held_sample_sender(pub, 2000, 100)

    def stamp_of(k):
        return (2000 + k // 100, (k % 100) * 10_000_000)

    def key(c):
        return (c.header.stamp.sec, c.header.stamp.nanosec)

    k = 0

    def send_until(cond, failure):
        """Samples every 10 ms until ``cond()`` (discovery; a live change, which takes
        effect once its build is in, and a loaded machine can hold that for several
        samples); returns the index of the first sample sent after it held."""
        nonlocal k
        end = time.monotonic() + 20
        while not cond() and time.monotonic() < end:
            send(k)
            k += 1
            _spin_until(ex, lambda: False, 0.01)
        assert cond(), failure
        return k

    def new_command(pred):
        """A condition: a command from now on satisfies pred."""
        n = len(cmds)
        return lambda: any(pred(c) for c in cmds[n:])

    def at_new_rate():
        s = [c.header.stamp.sec + 1e-9 * c.header.stamp.nanosec for c in cmds[-3:]]
        return len(s) == 3 and min(b - a for a, b in zip(s, s[1:])) >= 0.0375

    send_until(lambda: bool(cmds), "no command")
    send_until(at_new_rate, "rate 20 Hz never took effect")
    del cmds[:]
    for _ in range(100):
        send(k)
        k += 1
        _spin_until(ex, lambda: False, 0.01)
    _spin_until(ex, lambda: False, 0.3)
    stamps = [c.header.stamp.sec + 1e-9 * c.header.stamp.nanosec for c in cmds]
    assert len(stamps) >= 10, stamps
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert len(set(stamps)) == len(stamps), "a sample answered twice"
    assert all(0.0375 <= g <= 0.1 + 1e-6 for g in gaps), gaps  # 50 ms (60+ ms if one was lost)
    n_stopped = len(cmds)
    _spin_until(ex, lambda: False, 0.4)
    assert len(cmds) == n_stopped, "sample trigger answered without a new sample"

    # fill_in, samples (every 10 ms) slower than rate (200 Hz): every sample is answered by
    # ONE command that carries the step planned for 5 ms later (effort_next, period 1/rate)
    r = set_params([Parameter("rate", Parameter.Type.DOUBLE, 200.0),
                    Parameter("fill_in", Parameter.Type.BOOL, True)])
    assert all(x.successful for x in r), [x.reason for x in r]
    k0 = send_until(new_command(lambda c: len(c.effort_next) > 0),
                    "rate 200 Hz with fill_in never took effect")
    n0 = len(cmds)
    for _ in range(30):
        send(k)
        k += 1
        _spin_until(ex, lambda: False, 0.01)
    last_sent = stamp_of(k - 1)
    _spin_until(ex, lambda: any(key(c) == last_sent for c in cmds[n0:]), 2.0)
    # an answer to a sample sent before k0 may still land after n0
    filled = [c for c in cmds[n0:] if key(c) >= stamp_of(k0)]
    answered = [key(c) for c in filled]
    n_done = len(cmds)
    assert set(answered) <= {stamp_of(i) for i in range(k0, k)}, answered
    assert len(answered) == len(set(answered)) >= 25, answered   # one message per sample
    planned = [c for c in filled if len(c.effort_next)]
    assert len(planned) >= 20, [(len(c.effort_next), c.period) for c in filled]
    assert all(len(c.effort_next) == 1 and c.period == pytest.approx(0.005) for c in planned)
    _spin_until(ex, lambda: False, 0.3)
    assert len(cmds) == n_done, "a command without a new sample"
    # fill_in false again: one input per sample, nothing planned
    r = set_params([Parameter("fill_in", Parameter.Type.BOOL, False)])
    assert r[0].successful, r[0].reason
    k1 = send_until(new_command(lambda c: len(c.effort_next) == 0),
                    "fill_in false never took effect")
    n1 = len(cmds)
    for _ in range(5):
        send(k)
        k += 1
        _spin_until(ex, lambda: False, 0.01)
    _spin_until(ex, lambda: len(cmds) >= n1 + 5, 2.0)
    after = [c for c in cmds[n1:] if key(c) >= stamp_of(k1)]
    assert after and all(len(c.effort_next) == 0 and c.period == 0.0 for c in after)
    last_sent = stamp_of(k - 1)
    n_stopped = len(cmds)

    r = set_params([Parameter("rate", Parameter.Type.DOUBLE, 20.0),
                    Parameter("trigger", Parameter.Type.STRING, "timer")])
    assert all(x.successful for x in r), [x.reason for x in r]
    r = set_params([Parameter("trigger", Parameter.Type.STRING, "whenever")])
    assert not r[0].successful and "sample, timer" in r[0].reason
    _spin_until(ex, lambda: len(cmds) >= n_stopped + 4, 3.0)
    repeated = [key(c) for c in cmds[n_stopped:]]
    assert len(repeated) >= 4 and set(repeated) == {last_sent}, (repeated, last_sent)


def test_state_comes_at_state_rate_and_at_once_on_a_mode_change(graph):
    """controller/state at state_rate (default 25 Hz) on the step stamps, whatever the step
    rate (500 Hz here), and at once, from the first step in the new mode, on a mode change;
    state_rate 0: one per step."""
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pendubot_msgs.msg import ControllerState, EffortCommand
    from pendubot_msgs.srv import SetMode

    node, ex, proc = graph
    cmds, states = [], []
    node.create_subscription(EffortCommand, "effort_command", cmds.append, 50)
    node.create_subscription(ControllerState, "controller/state", states.append, 50)
    pub = node.create_publisher(JointState, "joint_states", 50)
    _, set_params = _param_setter(node, ex)

    send = _held_sample_sender(pub, 3000, 500)

    def sec(m):
        return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec

    def run(n, k):
        for _ in range(n):
            send(k)
            k += 1
            _spin_until(ex, lambda: False, 0.002)
        _spin_until(ex, lambda: False, 0.3)
        return k

    k = 0
    end = time.monotonic() + 20
    while not states and time.monotonic() < end:  # discovery
        send(k)
        k += 1
        _spin_until(ex, lambda: False, 0.01)
    assert states, "no state"
    k = run(10, k)
    del cmds[:], states[:]
    # 1 s of samples stamped every 2 ms, each one a step (rate 500): 25 states
    k = run(500, k)
    steps = [sec(c) for c in cmds]
    assert len(steps) >= 450, len(steps)
    st = [sec(m) for m in states]
    assert 23 <= len(st) <= 26, (len(st), st)
    gaps = [b - a for a, b in zip(st, st[1:])]
    assert all(0.04 - 1e-6 <= g for g in gaps), gaps           # never faster than state_rate
    assert sorted(gaps)[len(gaps) // 2] == pytest.approx(0.04, abs=0.0021), gaps
    assert all(m.mode == "balance" for m in states)

    # a mode change: published from the first step in the new mode, not at the next due time
    cli = node.create_client(SetMode, "controller/set_mode")
    assert cli.wait_for_service(timeout_sec=5)
    def t_of(k):
        return 3000 + k // 500 + (k % 500) * 0.002

    while t_of(k) - sec(states[-1]) > 0.03:   # the next sample's state is not due
        k = run(2, k)
    n0 = len(states)
    fut = cli.call_async(SetMode.Request(mode="idle"))
    assert _spin_until(ex, fut.done, 5) and fut.result().success, fut.result()
    t_first = t_of(k)
    k = run(5, k)
    new = states[n0:]
    assert new and new[0].mode == "idle", [(sec(m), m.mode) for m in new]
    assert sec(new[0]) == pytest.approx(t_first, abs=1e-6), (sec(new[0]), t_first)
    assert t_first - sec(states[n0 - 1]) < 0.04 - 1e-3     # before the next due time
    assert len(new) == 1, [(sec(m), m.mode) for m in new]   # then decimated again

    # state_rate 0: one state per step
    r = set_params([Parameter("state_rate", Parameter.Type.DOUBLE, 0.0)])
    assert r[0].successful, r[0].reason
    n0, c0 = len(states), len(cmds)
    k = run(50, k)
    assert len(states) - n0 == len(cmds) - c0 and len(cmds) - c0 >= 45, (
        len(states) - n0, len(cmds) - c0)


def test_a_change_whose_build_fails_goes_back_and_says_why(graph):
    """Accepted when checked, built in the worker; a build that fails (a trajectory file
    that does not exist) puts the values in use back and logs the reason; the worker and
    the loop go on (the next change is built and takes effect)."""
    from rclpy.parameter import Parameter

    node, ex, proc = graph
    client, set_params = _param_setter(node, ex)

    def get(names):
        fut = client.get_parameters(names)
        assert _spin_until(ex, fut.done, 10)
        return [v for v in fut.result().values]

    # one parameter at a time (as `ros2 param set`): the method builds (the rig's shipped
    # trajectory), the file does not
    r = set_params([Parameter("swingup_method", Parameter.Type.STRING, "trajectory"),
                    Parameter("trajectory_file", Parameter.Type.STRING, "/no/such/plan.json")])
    assert all(x.successful for x in r), [x.reason for x in r]

    def back():
        v = get(["swingup_method", "trajectory_file"])
        return v[0].string_value == "trajectory" and v[1].string_value == ""

    assert _spin_until(ex, back, 20), [v.string_value for v in get(["swingup_method",
                                                                     "trajectory_file"])]
    r = set_params([Parameter("balance_R", Parameter.Type.DOUBLE, 3.0)])
    assert r[0].successful and get(["balance_R"])[0].double_value == 3.0
    proc.send_signal(signal.SIGINT)
    out = proc.communicate(timeout=20)[0].decode(errors="replace")
    assert "parameter change not built" in out and "/no/such/plan.json" in out, out[-2000:]
    assert "back to trajectory_file = " in out and "swingup_method =" not in out, out[-2000:]
