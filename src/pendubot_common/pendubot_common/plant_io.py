"""The plant side's ROS ends of the torque gate, shared by the sim and the driver.

``PlantIO`` subscribes ``supervisor/enable`` (handing each one, as a pure
``pendubot_model.torque_gate.Enable``, to the plant, which applies it to its ``TorqueGate``
at the time it chooses) and publishes ``plant/status`` (PlantStatus): at ``status_rate`` on
the sample stamps, and at once when the gate latches a fault. The math is the gate's.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

from pendubot_model.torque_gate import (FOREIGN_COMMAND, GATE_FAULTS, STALE_COMMAND, Enable,
                                        TorqueGate)
from pendubot_msgs.msg import EffortCommand, PlantStatus, TorqueEnable

from . import qos
from .decimate import StampDecimator


def enable_from_msg(m: TorqueEnable) -> Enable:
    return Enable(enabled=bool(m.enabled), lease=float(m.lease),
                  effort_limit=float(m.effort_limit), max_command_age=float(m.max_command_age),
                  arm_id=int(m.arm_id), balance=bool(m.balance),
                  q1_setpoint=float(m.q1_setpoint), max_balance_error=float(m.max_balance_error),
                  reason=m.reason, command_token=int(m.command_token))


def command_args(m: EffortCommand) -> tuple:
    """``TorqueGate.command``'s arguments after the receive time, from a command."""
    st = m.header.stamp
    return (float(m.effort), st.sec + 1e-9 * st.nanosec, tuple(m.effort_next), float(m.period),
            int(m.token), float(m.act_delay))


class PlantIO:
    def __init__(self, node, gate: TorqueGate, status_rate: float,
                 on_enable: Callable[[Enable], None]):
        self.node, self.gate = node, gate
        self._decimate = StampDecimator(1.0 / status_rate if status_rate > 0 else 0.0)
        self._on_enable = on_enable
        self._effort_max = 0.0
        self._last = None               # (stamp_msg, position, effort)
        self._fault = ''
        self.samples = 0
        self.enables_received = 0
        self.pub = node.create_publisher(PlantStatus, 'plant/status', qos.COMMAND)
        node.create_subscription(TorqueEnable, 'supervisor/enable', self._enable, qos.ENABLE)

    def _enable(self, msg: TorqueEnable) -> None:
        self.enables_received += 1
        self._on_enable(enable_from_msg(msg))

    def check(self, t: float, stamp: float, position: Sequence[float]) -> None:
        """A joint sample taken at t (the gate's clock), before the input from it on is
        chosen: the gate checks it."""
        self.gate.sample(t, stamp, position)

    def published(self, t: float, stamp_msg, stamp: float, position: Sequence[float],
                  effort: float) -> None:
        """The sample went out with the effort applied from it on: the status goes out when
        due, or at once when a fault latched."""
        self.samples += 1
        if math.isfinite(effort):
            self._effort_max = max(self._effort_max, abs(effort))
        self._last = (stamp_msg, position, effort)
        if self._decimate.due(stamp, now=self.gate.fault != self._fault):
            self.publish(t)

    def after_command(self, t: float) -> None:
        """Call after gate.command(): a fault it latched is reported at once."""
        if self.gate.fault != self._fault:
            self.publish(t)

    def publish(self, t: float) -> None:
        g = self.gate
        m = PlantStatus()
        if self._last is not None:
            stamp_msg, position, effort = self._last
            m.header.stamp = stamp_msg
            m.position = [float(position[0]), float(position[1])] if len(position) >= 2 \
                else [math.nan, math.nan]
            m.effort_applied = float(effort)
        else:
            m.position = [math.nan, math.nan]
        m.effort_applied_max = self._effort_max
        self._effort_max = 0.0
        m.torque_enabled = g.open_at(t)
        m.fault = g.fault
        m.arm_id = max(0, g.fault_arm_id if g.fault else (g.grant.arm_id if g.grant else 0))
        m.samples = self.samples
        m.commands_refused = sum(g.refused[k] for k in GATE_FAULTS)
        m.commands_late = g.refused[STALE_COMMAND]
        m.commands_foreign = g.refused[FOREIGN_COMMAND]
        m.samples_starved = g.starved
        m.command_gap_max = g.take_gap_max()
        self._fault = g.fault
        self.pub.publish(m)


__all__ = ['GATE_FAULTS', 'PlantIO', 'command_args', 'enable_from_msg']
