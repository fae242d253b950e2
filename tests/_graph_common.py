"""Helpers for the graph tests: start nodes as processes, a test-side rclpy node."""
import json
import math
import os
import subprocess
import sys
import time

import pytest
import rclpy  # noqa: E402

from pendubot_bringup.graph import Graph, config_files  # noqa: E402,F401 - Graph re-exported
from pendubot_common import make_executor, spin_for  # noqa: E402



def executable_or_skip(package, name):
    """The installed executable ``ros2 run PACKAGE NAME`` runs, or skip the test saying it
    is not installed."""
    from pendubot_bringup.paths import find_executable
    try:
        return str(find_executable(package, name))
    except FileNotFoundError as exc:
        pytest.skip(str(exc))


def sec(stamp):
    return stamp.sec + 1e-9 * stamp.nanosec


class GraphProbe:
    """Test-side node (spun by ``spin``/``call``; its timers run only while it spins).

    Records:
      ``js``            joint_states as (stamp, receive_time, position, velocity, effort)
      ``status``        SupervisorStatus messages
      ``plant_status``  PlantStatus messages (the plant's gate: fault, torque_enabled, ...)
    Plays:
      ``fake``          a fake controller: not None = every 5 ms an ``effort_command`` of
                        this effort (N*m), stamped with the newest joint_states stamp, and
                        (``fake_state`` true, the default) a ``controller/state`` (swingup,
                        setpoint the top) the supervisor watches; ``fake_state`` false = a
                        bare effort_command publisher (a stray node). None = silent.
      ``enable(...)``   a fake supervisor: publishes ``supervisor/enable`` (TorqueEnable,
                        QoS pendubot_common.qos.ENABLE) at once and then at 25 Hz with these
                        fields; call again to change them, ``enable(None)`` to stop (the
                        plant's lease then lapses, as with a dead supervisor).
    """

    ENABLE_RATE = 25.0  # Hz, the supervisor's default watchdog_rate

    def __init__(self):
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from pendubot_common import qos
        from pendubot_msgs.msg import (ControllerState, EffortCommand, PlantStatus,
                                       SupervisorStatus, TorqueEnable)
        from sensor_msgs.msg import JointState
        rclpy.init()
        self.node = Node(f'graph_test_{os.getpid()}')
        self.executor = make_executor()
        self.executor.add_node(self.node)
        rel = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.js = []        # (stamp, receive_time, position, velocity, effort)
        self.status = []
        self.plant_status = []
        self.node.create_subscription(JointState, 'joint_states', lambda m: self.js.append(
            (sec(m.header.stamp), time.time(), list(m.position), list(m.velocity), list(m.effort))), rel)
        self.node.create_subscription(SupervisorStatus, 'supervisor/status', self.status.append, rel)
        self.node.create_subscription(PlantStatus, 'plant/status', self.plant_status.append, rel)
        self.EffortCommand, self.ControllerState = EffortCommand, ControllerState
        self.TorqueEnable = TorqueEnable
        self.cs_pub = self.node.create_publisher(ControllerState, 'controller/state', rel)
        self.eff_pub = self.node.create_publisher(EffortCommand, 'effort_command', qos.COMMAND)
        self.enable_pub = self.node.create_publisher(TorqueEnable, 'supervisor/enable', qos.ENABLE)
        self.fake = None        # effort of the fake controller (None = silent)
        self.fake_state = True  # the fake controller also publishes controller/state
        self.fake_lag = 0.0     # s: its commands answer a sample this much older than the newest
        self.fake_token = None  # its commands' token (None: the newest enable's, as the controller)
        self.token = 0          # command_token of the newest supervisor/enable received
        self.node.create_subscription(TorqueEnable, 'supervisor/enable',
                                      lambda m: setattr(self, 'token', m.command_token), qos.ENABLE)
        self._enable = None     # TorqueEnable fields of the heartbeat (None = silent)
        self._enables_sent = 0
        self.node.create_timer(0.005, self._fake_tick)
        self.node.create_timer(1.0 / self.ENABLE_RATE, self._enable_tick)

    def enable(self, enabled=True, arm_id=1, effort_limit=5.0, lease=0.1, balance=False,
               q1_setpoint=math.nan, max_balance_error=1.0, max_command_age=0.05, reason=''):
        """Act as the supervisor: publish this TorqueEnable now and at 25 Hz from now on
        (until the next call); ``enable(None)`` stops publishing."""
        if enabled is None:
            self._enable = None
            return
        self._enable = dict(enabled=bool(enabled), arm_id=int(arm_id),
                            effort_limit=float(effort_limit), lease=float(lease),
                            balance=bool(balance), q1_setpoint=float(q1_setpoint),
                            max_balance_error=float(max_balance_error),
                            max_command_age=float(max_command_age),
                            reason=str(reason))
        self._enable_tick()

    def _enable_tick(self):
        if self._enable is None:
            return
        m = self.TorqueEnable(**self._enable)
        m.header.stamp = self.node.get_clock().now().to_msg()
        self._enables_sent += 1
        m.sequence = self._enables_sent
        self.enable_pub.publish(m)

    def _fake_tick(self):
        if self.fake is None:
            return
        m = self.EffortCommand()
        if self.js:
            s = self.js[-1][0] - self.fake_lag
            m.header.stamp.sec, m.header.stamp.nanosec = int(s), int((s % 1) * 1e9)
        m.effort = float(self.fake)
        m.token = self.token if self.fake_token is None else self.fake_token
        self.eff_pub.publish(m)
        if self.fake_state:
            cs = self.ControllerState()
            cs.header.stamp = m.header.stamp
            cs.mode_id, cs.mode = 1, 'swingup'
            cs.x_setpoint = [math.pi, 0.0, 0.0, 0.0]
            self.cs_pub.publish(cs)

    def spin(self, seconds, until=None):
        return spin_for(self.executor, seconds, until, slice_s=0.005)

    def call(self, srv_type, name, request, timeout=20.0, attempts=3):
        """Call a service and return its response. wait_for_service sees the client's
        channels matched, but the server may not yet have matched the client's reply reader
        (DDS discovery), and then drops its reply: so the request is sent again, up to
        ``attempts`` times within ``timeout``. Every caller's request is one that may run
        twice (arm, reset to a state, set a flag or a mode)."""
        cli = self.node.create_client(srv_type, name)
        assert cli.wait_for_service(timeout_sec=timeout), f'{name} not available'
        futures = []
        for _ in range(attempts):
            futures.append(cli.call_async(request))
            if self.spin(timeout / attempts, until=lambda: any(f.done() for f in futures)):
                return next(f for f in futures if f.done()).result()
        raise AssertionError(f'{name}: no answer to {attempts} requests in {timeout:g} s')

    def close(self):
        self.executor.remove_node(self.node)
        self.node.destroy_node()
        rclpy.try_shutdown()


def zero_after(js, t_event):
    """Stamp of the first sample after t_event with effort exactly 0 from which every later
    sample is 0 too; None if there is none."""
    later = [(s, e[0]) for s, _, _, _, e in js if s >= t_event and e]
    first = None
    for s, u in later:
        if u != 0.0:
            first = None
        elif first is None:
            first = s
    return first


def wait_zero(probe, t_event, timeout=3.0, hold=0.3):
    """Spin `probe` until its joint_states show the effort at zero for good after t_event,
    then `hold` s more to make sure it stays; returns zero_after's stamp (None if never).
    A loaded probe can lag the graph by a second: the wait is for the evidence, the
    deadline itself is judged on the samples' stamps."""
    probe.spin(timeout, until=lambda: zero_after(probe.js, t_event) is not None)
    probe.spin(hold)
    return zero_after(probe.js, t_event)


def after(js, t_event, n=40):
    """(stamp - t_event, effort) of the first n samples stamped after t_event: an assert's
    message."""
    return [(round(s - t_event, 4), e[0]) for s, _, _, _, e in js if s >= t_event and e][:n]


def start(graph, name, params=None):
    pkg = {'sim': 'pendubot_sim', 'supervisor': 'pendubot_control',
           'controller': 'pendubot_control'}[name]
    plant = (params or {}).get('plant')
    return graph.start_node(name, pkg, name, params_file=config_files(name, plant), params=params or {})


def run_up(args, env, timeout):
    """Run `pendubot up ARGS` as a process; returns (summary dict, stderr text)."""
    cmd = [sys.executable, '-m', 'pendubot_tools.cli', 'up', '--headless'] + list(args)
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    assert lines, f'no output; stderr:\n{p.stderr[-4000:]}'
    return json.loads(lines[-1]), p.stderr
