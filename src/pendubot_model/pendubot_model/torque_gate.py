"""The plant side of the command path, pure: which shoulder torque to apply now.

The sim and the driver both hold a ``TorqueGate`` (docs/interfaces.md, "The safe command
path"). The controller's ``effort_command`` goes straight to the plant; the supervisor is not
on that path but decides whether it is open, through a leased ``Enable`` (the
``supervisor/enable`` topic). The gate applies the newest accepted command (and the inputs
the controller planned with it for the rest of the sample period, each at its offset) only
while

- the newest enable says enabled and was received less than its ``lease`` ago (a dead or
  stuck supervisor withdraws the enable by silence);
- the command was received less than ``command_timeout`` ago (a dead controller);
- no fault is latched in the gate.

It checks what only the plant sees at its own rate, and on a violation applies zero at once
and latches the fault until an enable of a later arming (``arm_id``) arrives; the plant
reports the fault (``plant/status``) and the supervisor latches it too:

- ``nonfinite_command``       a non-finite effort
- ``effort_limit``            |effort| above the enable's effort_limit (N*m)
- ``bad_command_stamp``       unstamped, or stamped more than max_command_age after the
                              plant's newest sample (a command cannot answer a sample not
                              yet taken: a clock or wiring error)
- ``nonfinite_joint_states``  a sample with a non-finite position
- ``out_of_bounds``           while the enable says balance: |wrap(q1 - q1_setpoint)| above
                              max_balance_error

A command answering a sample older than the plant's newest by more than max_command_age
(``stale_command``) is refused and counted, and zeroes the command in force, but latches
nothing: a late answer is what a burst of samples (a USB transfer, a plant catching up after
a stall) produces for every sample but the newest, and the controller's answer to the
newest is good. A controller that stays late applies zero (every command refused, then the
command timeout), and in balance the bounds check latches as the arm leaves them.

An enable may carry a ``command_token`` (the supervisor draws one at each arming and the
controller copies it into its commands). While the gate holds such an enable, a command with
another token (``foreign_command``: a teleop node, another rig's controller, a bag replayed
onto the live graph) is refused, counted and otherwise ignored: it neither acts nor zeroes the
command in force, so a stray publisher can neither drive nor stop the arm.

A command may carry an ``act_delay``: it then acts from its sample's stamp + act_delay (put
on the receive clock by the newest sample's receive time and stamp), or on arrival if that
is later, so that the time from a sample to the input answering it does not vary with the
transport and the controller's scheduling (docs/interfaces.md, "Timed commands"). Until
then the command before it stays in force; its freshness (``command_timeout``) counts from
its arrival, as every command's.

Times are seconds on the caller's receive clock (the sim's sim time, the driver's monotonic
clock); stamps are seconds on the plant's sample-stamp clock. Efforts are N*m.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Dict, Optional, Sequence, Tuple

from .equilibria import wrap

NONFINITE_COMMAND = 'nonfinite_command'
EFFORT_LIMIT = 'effort_limit'
BAD_COMMAND_STAMP = 'bad_command_stamp'
NONFINITE_JOINT_STATES = 'nonfinite_joint_states'
OUT_OF_BOUNDS = 'out_of_bounds'
GATE_FAULTS = (NONFINITE_COMMAND, EFFORT_LIMIT, BAD_COMMAND_STAMP, NONFINITE_JOINT_STATES,
               OUT_OF_BOUNDS)
# refused, not faults
STALE_COMMAND = 'stale_command'   # answers a sample older than max_command_age
DISABLED = 'disabled'             # a command while not enabled
FOREIGN_COMMAND = 'foreign_command'   # a token that is not the enable's

DEFAULT_MAX_COMMAND_AGE = 0.05  # s: the supervisor's stale_timeout, until an enable says


@dataclass(frozen=True)
class Enable:
    """What the supervisor grants (pendubot_msgs/TorqueEnable, pure)."""
    enabled: bool
    lease: float                          # s
    effort_limit: float = math.inf        # N*m
    max_command_age: float = DEFAULT_MAX_COMMAND_AGE   # s
    arm_id: int = 0                       # counts the supervisor's armings
    balance: bool = False                 # bounds active
    q1_setpoint: float = math.nan         # rad
    max_balance_error: float = math.inf   # rad
    reason: str = ''
    command_token: int = 0                # commands must carry it (0: not checked)

    def problem(self) -> Optional[str]:
        """Why this enable cannot open the gate (None if it can)."""
        if not self.enabled:
            return self.reason or 'disabled'
        if not (math.isfinite(self.lease) and self.lease > 0):
            return f'enable with lease {self.lease}'
        if not self.effort_limit > 0:
            return f'enable with effort_limit {self.effort_limit}'
        if not (math.isfinite(self.max_command_age) and self.max_command_age > 0):
            return f'enable with max_command_age {self.max_command_age}'
        if self.balance and not (math.isfinite(self.q1_setpoint)
                                 and 0 < self.max_balance_error < math.pi):
            return 'enable in balance without a finite setpoint and bound'
        return None


@dataclass
class TorqueGate:
    command_timeout: float = 0.012       # s
    require_enable: bool = True          # False: no supervisor (a bench, a lab's own gate)
    grant: Optional[Enable] = None       # the newest usable enable
    lease_until: float = -math.inf
    reason: str = 'no enable received'   # why closed, when it is
    fault: str = ''                      # latched in the gate: reason[: detail]
    fault_arm_id: int = -1               # the arming it latched under
    effort_in_force: Tuple[float, ...] = (0.0,)   # the command in force and its plan
    period: float = 0.0                  # s between the planned values
    cmd_time: Optional[float] = None     # receive time of the newest accepted command
    plan_time: Optional[float] = None    # when the command in force began to act
    sample_stamp: Optional[float] = None  # the plant's newest sample
    sample_time: Optional[float] = None  # its receive time
    refused: Dict[str, int] = field(default_factory=lambda: {
        r: 0 for r in GATE_FAULTS + (STALE_COMMAND, DISABLED, FOREIGN_COMMAND)})
    timeouts: int = 0
    lapses: int = 0                      # enables that ran out with no renewal
    starved: int = 0                     # samples while open with the command timed out
    gap_max: float = 0.0                 # longest gap between accepted commands (take_gap_max)
    _was_applying: bool = False
    # accepted timed commands not acting yet: (start, values, period), starts increasing
    _pending: deque = field(default_factory=deque)

    def __post_init__(self):
        if not (math.isfinite(self.command_timeout) and self.command_timeout > 0):
            raise ValueError('command_timeout must be a positive finite number (s)')

    # -- inputs -------------------------------------------------------------------------
    def enable(self, t: float, e: Enable) -> None:
        """An enable received at t. One that cannot open the gate closes it and zeroes the
        command in force; one of a later arming clears a fault latched in the gate."""
        why = e.problem()
        if self.fault and e.arm_id > self.fault_arm_id:
            self.fault, self.fault_arm_id = '', -1
        if why is not None:
            self.grant, self.lease_until, self.reason = None, -math.inf, why
            self.clear_command()
            return
        self.grant, self.lease_until, self.reason = e, t + e.lease, ''

    def sample(self, t: float, stamp: float, position: Sequence[float]) -> Optional[str]:
        """The plant took a sample at t: checks it while the gate is open (closed, there is
        nothing to protect and nothing latches); returns the violation, if any."""
        self.sample_stamp, self.sample_time = stamp, t
        if not self.open_at(t):
            return None
        if self.cmd_time is not None and not self._fresh(t):
            self.starved += 1
        if len(position) < 2 or not all(math.isfinite(v) for v in position):
            return self._latch(NONFINITE_JOINT_STATES, f'position {list(position)}')
        g = self.grant
        if g is not None and g.balance:
            err = wrap(position[0] - g.q1_setpoint)
            if abs(err) > g.max_balance_error:
                return self._latch(OUT_OF_BOUNDS, f'|q1 - q1_setpoint| = {abs(err):.3f} rad > '
                                   f'{g.max_balance_error:g}')
        return None

    def command(self, t: float, effort: float, stamp: Optional[float],
                effort_next: Sequence[float] = (), period: float = 0.0,
                token: int = 0, act_delay: float = 0.0) -> Optional[str]:
        """A command received at t answering the sample stamped ``stamp``: ``effort`` from
        t on (``act_delay`` > 0: from ``stamp + act_delay``, if that is later), then each of
        ``effort_next`` ``period`` s after the one before (the inputs the controller planned
        for the rest of the sample period). Returns None if accepted,
        else the refusal: FOREIGN_COMMAND for a token that is not the enable's (nothing else
        changes), DISABLED while closed, STALE_COMMAND for a late answer, or the fault it
        latched; the command in force is zeroed in the last three. Every value is
        checked."""
        g = self.grant
        if self.require_enable and g is not None and g.command_token and token != g.command_token:
            self.refused[FOREIGN_COMMAND] += 1
            return FOREIGN_COMMAND
        if not self.open_at(t):
            self.refused[DISABLED] += 1
            self.clear_command()
            return DISABLED
        values = (effort,) + tuple(effort_next)
        bad = [v for v in values if not math.isfinite(v)]
        if bad or (effort_next and not (math.isfinite(period) and period > 0)):
            return self._latch(NONFINITE_COMMAND, f'{bad[0] if bad else f"period {period}"}')
        age = self.grant.max_command_age if self.grant is not None else DEFAULT_MAX_COMMAND_AGE
        if not 0.0 <= act_delay <= age:  # (NaN too)
            return self._latch(BAD_COMMAND_STAMP,
                               f'act_delay {act_delay:g} s outside [0, max_command_age {age:g}]')
        limit = self.grant.effort_limit if self.grant is not None else math.inf
        peak = max(values, key=abs)
        if abs(peak) > limit:
            return self._latch(EFFORT_LIMIT, f'|{peak:.4g}| N*m > {limit:.4g}')
        if stamp is None or not math.isfinite(stamp) or (stamp <= 0 and stamp != self.sample_stamp):
            # (a stamp of 0 is "unset" in ROS, but also the first sample of sim time)
            return self._latch(BAD_COMMAND_STAMP, 'unstamped')
        if self.sample_stamp is not None:
            if stamp - self.sample_stamp > age:
                return self._latch(BAD_COMMAND_STAMP,
                                   f'stamped {stamp - self.sample_stamp:.3f} s ahead')
            if self.sample_stamp - stamp > age:
                self.refused[STALE_COMMAND] += 1
                self.clear_command()
                return STALE_COMMAND
        if self.cmd_time is not None:
            self.gap_max = max(self.gap_max, t - self.cmd_time)
        self.cmd_time = t
        period = float(period) if effort_next else 0.0
        start = t
        if act_delay > 0 and self.sample_time is not None:
            start = max(t, self.sample_time + (stamp + act_delay - self.sample_stamp))
        pending = self._pending
        while pending and pending[-1][0] >= start:  # superseded by this newer command
            pending.pop()
        if start > t:
            pending.append((start, values, period))
        else:
            self.effort_in_force, self.period, self.plan_time = values, period, t
        return None

    def take_gap_max(self) -> float:
        """The longest gap between two accepted commands since the last call (s), reset."""
        g, self.gap_max = self.gap_max, 0.0
        return g

    # -- output -------------------------------------------------------------------------
    def open_at(self, t: float) -> bool:
        """Whether commands may act at t: no fault, and (require_enable) a live enable."""
        if self.fault:
            return False
        return (not self.require_enable) or (self.grant is not None and t < self.lease_until)

    def effort(self, t: float) -> float:
        """The torque to apply from t on (N*m): the command in force while open and
        fresh, else 0."""
        if self.require_enable and self.grant is not None and t >= self.lease_until:
            self.lapses += 1
            self.grant, self.reason = None, 'enable lapsed (no renewal within its lease)'
            self.clear_command()
        is_open = self.open_at(t)
        applying = is_open and self.cmd_time is not None and self._fresh(t)
        if self._was_applying and not applying and is_open:
            self.timeouts += 1
        self._was_applying = applying
        if not applying:
            return 0.0
        pending = self._pending
        while pending and pending[0][0] <= t + 1e-9:
            self.plan_time, self.effort_in_force, self.period = pending.popleft()
        plan = self.effort_in_force
        k = int((t - self.plan_time) / self.period + 1e-6) if self.period > 0 else 0
        return plan[min(k, len(plan) - 1)]

    def _fresh(self, t: float) -> bool:
        """The command in force (there is one) was received within command_timeout."""
        return t - self.cmd_time <= self.command_timeout + 1e-9

    def closed_reason(self, t: float) -> str:
        """'' while open, else why not."""
        if self.fault:
            return f'fault: {self.fault}'
        return '' if self.open_at(t) else self.reason

    def report(self, t: float) -> Dict[str, str]:
        """The gate's state for /diagnostics (key -> text)."""
        age = (t - self.cmd_time) if self.cmd_time is not None else math.inf
        out = {'torque_enabled': str(self.open_at(t)), 'gate_closed_reason': self.closed_reason(t),
               'command_age': f'{age:.4f}', 'command_timeouts': str(self.timeouts),
               'enable_lapses': str(self.lapses)}
        out.update({f'refused_{k}': str(v) for k, v in self.refused.items()})
        return out

    def _latch(self, reason: str, detail: str) -> str:
        """Zero, count, and latch (the first fault only; without require_enable nothing
        could clear a latch, so the refusal is per command there)."""
        self.refused[reason] += 1
        self.clear_command()
        if not self.fault and self.require_enable:
            self.fault = f'{reason}: {detail}'
            self.fault_arm_id = self.grant.arm_id if self.grant is not None else -1
        return reason

    def clear_command(self) -> None:
        """Zero the command in force and its plan (a refusal, a disable, a reset of the
        plant)."""
        self.effort_in_force = (0.0,)
        self.period = 0.0
        self.cmd_time = self.plan_time = None
        self._pending.clear()
