"""The stand-in for the controller and the supervisor in the driver's tests, as its own
process (tests/_driver_common.Probe starts it): effort_command at 500 Hz and
supervisor/enable at 25 Hz, as the loop's nodes publish them, with the values the test sets
through stdin, one JSON object a line:

  {"effort": 0.3}        commands of 0.3 N*m from now on; {"effort": null}: none
  {"enable": {...}}      TorqueEnable fields, published from now on; {"enable": null}: none

It runs like those nodes (pendubot_common.run_node: EventsExecutor, SCHED_FIFO at
``thread_priority`` where permitted), so its commands hold their rate whatever the test
process does. On stdout: ``READY``; ``MATCHED a b`` whenever the number of readers matched to
its effort_command (a) or supervisor/enable (b) changes; at exit ``GAPS [[t, s], ...]``:
every pause of its commands over 8 ms (monotonic time of its end, length).
"""
import json
import sys
import threading
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from pendubot_common import qos, run_node
from pendubot_msgs.msg import EffortCommand, TorqueEnable

GAP = 0.008   # s: four periods of the commands


class StandIn(Node):
    def __init__(self):
        super().__init__('driver_test_standin')
        self.effort = None
        self.enable = None
        self.gaps = []
        self._last = None
        self.pub = self.create_publisher(EffortCommand, 'effort_command', qos.COMMAND)
        self.enable_pub = self.create_publisher(TorqueEnable, 'supervisor/enable', qos.ENABLE)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.002, self._tick, clock=steady)
        self.create_timer(0.04, self._tick_enable, clock=steady)
        self._matched = None
        self.create_timer(0.1, self._report_matched, clock=steady)
        threading.Thread(target=self._read, daemon=True).start()
        print('READY', flush=True)

    def _read(self):
        for line in sys.stdin:
            d = json.loads(line)
            if 'effort' in d:
                self.effort = d['effort']
            if 'enable' in d:
                self.enable = d['enable']
                self._tick_enable()   # at once, as a supervisor's grant is

    def _tick(self):
        now = time.monotonic()
        if self._last is not None and now - self._last > GAP:
            self.gaps.append([now, now - self._last])
        self._last = now
        e = self.effort
        if e is not None:
            m = EffortCommand()
            m.header.stamp = self.get_clock().now().to_msg()
            m.effort = float(e)
            self.pub.publish(m)

    def _tick_enable(self):
        e = self.enable
        if e is not None:
            m = TorqueEnable(**e)
            m.header.stamp = self.get_clock().now().to_msg()
            self.enable_pub.publish(m)

    def _report_matched(self):
        m = (self.pub.get_subscription_count(), self.enable_pub.get_subscription_count())
        if m != self._matched:
            self._matched = m
            print(f'MATCHED {m[0]} {m[1]}', flush=True)

    def on_exit(self):
        print('GAPS ' + json.dumps(self.gaps), flush=True)


if __name__ == '__main__':
    sys.exit(run_node(StandIn, name='standin'))
