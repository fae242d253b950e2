"""Shared helpers for tests/test_driver_*.py: the virtual Arduino and the driver as real
processes on a real pty, and an in-test rclpy probe node."""
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from pendubot_common.realtime import PRIORITIES

LIB = os.path.join(sys.prefix, 'lib')
STANDIN = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'nodes', 'standin.py')


def exe(pkg, name):
    path = os.path.join(LIB, pkg, name)
    if not os.access(path, os.X_OK):
        pytest.skip(f'{pkg}/{name} not installed (run tools/setup.sh)')
    return path


class Proc:
    def __init__(self, cmd, env, stdin=False):
        self.p = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
                                  text=True, start_new_session=True)
        self.lines = []
        self.status = []   # (monotonic, dict) from STATUS lines
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.p.stdout:
            line = line.rstrip('\n')
            if line.startswith('STATUS '):
                self.status.append((time.monotonic(), json.loads(line[7:])))
            else:
                self.lines.append(line)

    def wait_line(self, text, timeout=10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(text in ln for ln in self.lines):
                return True
            time.sleep(0.02)
        return False

    def last_status(self):
        return self.status[-1][1] if self.status else None

    def status_since(self, t, at_least=0, timeout=10.0):
        """STATUS dicts received from monotonic t on; with `at_least`, waits (up to
        `timeout` s: a loaded test process can lag the device) until that many have come,
        or fails."""
        deadline = time.monotonic() + timeout
        while True:
            got = [s for (ts, s) in self.status if ts >= t]
            if len(got) >= at_least:
                return got
            assert time.monotonic() < deadline, f'{len(got)} of {at_least} status lines since t'
            time.sleep(0.02)

    def signal(self, sig):
        os.kill(self.p.pid, sig)

    def stop(self):
        if self.p.poll() is not None:
            return
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self.p.pid, sig)
            except ProcessLookupError:
                return
            try:
                self.p.wait(5)
                return
            except subprocess.TimeoutExpired:
                continue

    def log(self):
        return '\n'.join(self.lines[-60:])


def start_virtual(env, link, *extra):
    p = Proc([exe('pendubot_sim', 'virtual_arduino'), '--link', link, '--status-rate', '50',
              *extra], env)
    assert p.wait_line('LINK', 10), p.log()
    return p


def start_driver(env, link, **params):
    # the priority config/driver.yaml gives it (normal scheduling where not permitted): at
    # normal priority a loaded machine makes it miss the device's 50 ms command watchdog
    base = dict(port=link, plant='block1996_energy', thread_priority=70)
    base.update(params)
    args = []
    for k, v in base.items():
        if isinstance(v, bool):
            v = 'true' if v else 'false'
        args += ['-p', f'{k}:={v}']
    return Proc([exe('pendubot_driver', 'driver'), '--ros-args', *args], env)


def device_time_base(proc):
    """The virtual Arduino's start on this process's monotonic clock, from its STATUS lines
    (their ``t`` is s since its start; the least-delayed line defines it), so a line's
    ``t`` says when the device applied what it reports, however late the line was read."""
    return min(ts - st['t'] for (ts, st) in proc.status)


ENABLE_DEFAULTS = dict(enabled=True, lease=0.3, effort_limit=1.0, max_command_age=1.0,
                       arm_id=1, balance=False, q1_setpoint=float('nan'),
                       max_balance_error=float('inf'), reason='')


class Probe:
    """In-test node: counts joint_states, keeps the driver's last diagnostics and its
    plant/status, calls the lifecycle services; ``effort``, ``grant()`` and ``withdraw()``
    drive the stand-in for the controller and the supervisor (tests/nodes/standin.py), which
    publishes effort_command at 500 Hz and supervisor/enable at 25 Hz.

    The stand-in is its own process, as the loop's nodes are: in this one (pytest, the stock
    ``ros2`` commands it starts) its commands paused for about 0.34 s every few seconds, past
    the driver's command_timeout, and the device then rightly applied zero. This node keeps
    the last joint_states message and the arrival times, not every message."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from lifecycle_msgs.srv import ChangeState, GetState
        from pendubot_common import qos
        from pendubot_msgs.msg import PlantStatus
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node('driver_test_probe', context=self.ctx)
        self.js_t = []        # monotonic arrival times
        self.js_last = None
        self.diag = None
        self.lock = threading.Lock()
        self.node.create_subscription(JointState, 'joint_states', self._on_js, 50)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.plant_status = []   # (monotonic, PlantStatus)
        self.node.create_subscription(PlantStatus, 'plant/status', self._on_status, qos.COMMAND)
        self.cs = self.node.create_client(ChangeState, 'driver/change_state')
        self.gs = self.node.create_client(GetState, 'driver/get_state')
        self.ChangeState, self.GetState = ChangeState, GetState
        self._effort = None
        self.enable = None    # the TorqueEnable fields the stand-in publishes, or None
        self.standin = Proc([sys.executable, STANDIN, '--ros-args', '-p',
                             f"thread_priority:={PRIORITIES['controller']}"],
                            dict(os.environ), stdin=True)
        assert self.standin.wait_line('READY', 30), self.standin.log()
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.ex.spin()
        except Exception:  # noqa: BLE001 - shutdown
            pass

    def _on_js(self, msg):
        with self.lock:
            self.js_t.append(time.monotonic())
            self.js_last = msg

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name == 'driver':
                d = {kv.key: kv.value for kv in st.values}
                d['_level'] = st.level
                d['_message'] = st.message
                self.diag = d

    def _on_status(self, msg):
        with self.lock:
            self.plant_status.append((time.monotonic(), msg))

    def grant(self, **fields):
        """Publish an enable (ENABLE_DEFAULTS with ``fields``) at 25 Hz from now on, as the
        supervisor does; ``withdraw()`` stops publishing (the enable then lapses)."""
        self.enable = dict(ENABLE_DEFAULTS, **fields)
        self._tell(enable=self.enable)

    def withdraw(self):
        self.enable = None
        self._tell(enable=None)

    @property
    def effort(self):
        """The stand-in controller's command, N*m (published at 500 Hz), or None: none."""
        return self._effort

    @effort.setter
    def effort(self, value):
        self._effort = value
        self._tell(effort=value)

    def _tell(self, **what):
        self.standin.p.stdin.write(json.dumps(what) + '\n')
        self.standin.p.stdin.flush()

    def standin_matched(self, timeout=30.0) -> bool:
        """Until a reader (the driver) is matched to both of the stand-in's streams: a driver
        just started may not have discovered it yet."""
        def matched():
            last = [ln for ln in self.standin.lines if ln.startswith('MATCHED ')]
            return bool(last) and min(int(v) for v in last[-1].split()[1:]) >= 1
        return self.wait(matched, timeout)

    def standin_gaps(self, since: float):
        """The stand-in's pauses over 8 ms after monotonic ``since`` (stops it: call last)."""
        self.standin.stop()
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            for ln in self.standin.lines:
                if ln.startswith('GAPS '):
                    return [(round(a - since, 3), round(g, 3)) for a, g in json.loads(ln[5:])
                            if a > since]
            time.sleep(0.05)
        return None

    def statuses(self):
        with self.lock:
            return [m for (_, m) in self.plant_status]

    def count_js(self, t0, t1):
        with self.lock:
            return sum(1 for t in self.js_t if t0 <= t < t1)

    def last_js(self):
        with self.lock:
            return self.js_last

    def wait(self, pred, timeout=10.0, period=0.02):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                if pred():
                    return True
            except (KeyError, TypeError, IndexError):
                pass
            time.sleep(period)
        return False

    def _call(self, client, req, timeout=10.0):
        if not client.wait_for_service(timeout_sec=timeout):
            raise AssertionError(f'service {client.srv_name} not available')
        # wait_for_service only sees the request channel matched; a reply sent before the
        # response channel matches is lost (DDS discovery), so ask again, idempotent calls only
        for _attempt in range(3):
            fut = client.call_async(req)
            deadline = time.monotonic() + timeout / 3
            while not fut.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            if fut.done():
                return fut.result()
            if not self._idempotent(req):
                break
        raise AssertionError(f'{client.srv_name}: no answer')

    def _idempotent(self, req):
        return isinstance(req, self.GetState.Request)

    def transition(self, label):
        req = self.ChangeState.Request()
        req.transition.label = label
        return self._call(self.cs, req).success

    def state(self):
        return self._call(self.gs, self.GetState.Request()).current_state.label

    def close(self):
        self.standin.stop()
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)
