"""The supervisor's view as a pure class (no rclpy): what the node wraps.

The supervisor is not on the command path (docs/interfaces.md, "The safe command path"): the
controller's effort_command goes straight to the plant, whose ``TorqueGate`` checks every
command and every sample. The supervisor decides the leased enable it publishes, from
``may_forward() and fresh(now)``, i.e. from what ``Safety`` holds:

- the staleness of its inputs: the plant's samples (plant/status, fed to ``joint_state``) and
  controller/state (``controller_state``);
- standing conditions of the newest inputs: a non-finite sample, out of bounds in balance;
- faults the plant reports latched in its gate (``plant_fault``);
- arming.

It latches a fault (no enable until re-armed) when

- ``out_of_bounds``           in balance mode, |wrap(q1 - q1_setpoint)| > max_balance_error,
                              or the setpoint is missing or non-finite (no bound to check)
- ``stale_joint_states``      no joint sample for more than stale_timeout (after the first one)
- ``stale_controller_state``  no controller/state for more than stale_timeout (after the first)
- ``nonfinite_joint_states``  NaN/inf (or no) position, NaN/inf velocity, effort or stamp
- ``clock_backwards``         the caller's clock went backwards (ages on it mean nothing)
- any fault the plant reports (``plant_fault``): the gate's ``nonfinite_command``,
  ``effort_limit``, ``bad_command_stamp``, ``nonfinite_joint_states``, ``out_of_bounds``

Before the first joint sample / controller/state (``waiting_joint_states``,
``waiting_controller_state``) and while disarmed (``not_armed``) the enable is withheld but no
fault latches. Faults latch only while armed; ``arm()`` clears a latched fault and latches
again at once if the newest inputs still violate a condition (non-finite joint sample, out of
bounds); staleness is judged by the next check.

Times are seconds on one monotonic clock chosen by the caller (the node: time.monotonic());
stamps are seconds on the plant's stamp clock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

from pendubot_model import wrap
# the faults the plant's torque gate latches itself (and reports): one name each
from pendubot_model.torque_gate import (EFFORT_LIMIT, NONFINITE_COMMAND,
                                        NONFINITE_JOINT_STATES, OUT_OF_BOUNDS, BAD_COMMAND_STAMP)

from .modes import MODE_IDS

MODE_BALANCE = MODE_IDS['balance']


STALE_JOINT_STATES = 'stale_joint_states'
STALE_CONTROLLER_STATE = 'stale_controller_state'
CLOCK_BACKWARDS = 'clock_backwards'
WAITING_JOINT_STATES = 'waiting_joint_states'
WAITING_CONTROLLER_STATE = 'waiting_controller_state'
NOT_ARMED = 'not_armed'
FAULT_LATCHED = 'fault_latched'

FAULTS = (OUT_OF_BOUNDS, STALE_JOINT_STATES, STALE_CONTROLLER_STATE, NONFINITE_JOINT_STATES,
          NONFINITE_COMMAND, EFFORT_LIMIT, BAD_COMMAND_STAMP, CLOCK_BACKWARDS)


def _finite_in(lo: float, hi: float, lo_closed: bool = False, hi_closed: bool = False):
    def ok(v) -> bool:
        return (math.isfinite(v) and (v >= lo if lo_closed else v > lo)
                and (v <= hi if hi_closed else v < hi))
    return ok


# field -> (accepts the value, refusal)
_LIMITS = {
    'effort_limit': (_finite_in(0.0, math.inf), 'effort_limit must be a positive finite number (N*m)'),
    'max_balance_error': (_finite_in(0.0, math.pi),
                          'max_balance_error must be in (0, pi) rad: |wrap(q1 - q1_setpoint)| '
                          'is at most pi, so pi or more would never fault'),
    'stale_timeout': (_finite_in(0.0, math.inf), 'stale_timeout must be a positive finite number (s)'),
    'startup_grace': (_finite_in(0.0, math.inf, lo_closed=True),
                      'startup_grace must be a finite number >= 0 (s)'),
}


@dataclass
class SafetyConfig:
    effort_limit: float                 # N*m, sent in the enable: the gate faults above it
    max_balance_error: float = 1.0      # rad, in (0, pi)
    stale_timeout: float = 0.05         # s
    require_controller_state: bool = True
    startup_grace: float = 2.0          # s after each input's first arrival: stale blocks, not latches

    def validate(self) -> None:
        """Raise ValueError naming the first field out of its range. Once this has passed,
        every later assignment is checked too and refused (value kept) if out of range, so
        a live parameter change cannot bypass it."""
        for name, (ok, refusal) in _LIMITS.items():
            if not ok(getattr(self, name)):
                raise ValueError(refusal)
        object.__setattr__(self, '_validated', True)

    def __setattr__(self, name, value):
        if not self.__dict__.get('_validated') or name not in _LIMITS:
            object.__setattr__(self, name, value)
            return
        ok, refusal = _LIMITS[name]
        if not ok(value):
            raise ValueError(refusal)
        object.__setattr__(self, name, value)


@dataclass
class Safety:
    config: SafetyConfig
    armed: bool = False
    fault: bool = False
    fault_reason: str = ''
    faults_total: int = 0
    js_time: Optional[float] = None       # receive time of the newest joint sample
    js_first: Optional[float] = None      # receive time of the first joint sample
    js_stamp: Optional[float] = None      # its stamp (None if it had no finite stamp)
    js_bad: str = ''                      # why the newest joint sample is unusable, '' if it is not
    cs_time: Optional[float] = None       # receive time of the newest controller state
    cs_first: Optional[float] = None      # receive time of the first controller state
    t_newest: Optional[float] = None      # newest time passed in by the caller
    q1: Optional[float] = None
    balance: bool = False
    q1_setpoint: Optional[float] = None   # None when missing or non-finite
    _setpoint_raw: float = math.nan
    _transient: List[str] = field(default_factory=list)
    _suspect: set = field(default_factory=set)

    def __post_init__(self):
        self.config.validate()

    # -- arming -------------------------------------------------------------------------
    def arm(self) -> str:
        """Arm and clear a latched fault; a standing condition of the newest inputs
        (non-finite joint sample, out of bounds) latches again at once."""
        was = self.fault_reason
        self.armed = True
        self.fault = False
        self.fault_reason = ''
        self._transient = []
        msg = f'armed (cleared fault: {was})' if was else 'armed'
        if self._latch_standing():
            msg += f'; fault again: {self.fault_reason}'
        return msg

    def disarm(self) -> str:
        self.armed = False
        return 'disarmed'

    def _latch(self, reason: str, detail: str = '') -> bool:
        """Latch a fault (only while armed and none latched yet). True if newly latched."""
        if reason not in self._transient:
            self._transient.append(reason)
        if not self.armed or self.fault:
            return False
        self.fault = True
        self.fault_reason = reason + (f': {detail}' if detail else '')
        self.faults_total += 1
        return True

    def _standing(self) -> Optional[Tuple[str, str]]:
        """(reason, detail) of a condition the newest inputs violate, or None: a non-finite
        joint sample; in balance a missing/non-finite setpoint or q1 out of bounds."""
        if self.js_bad:
            return NONFINITE_JOINT_STATES, self.js_bad
        if not self.balance:
            return None
        if self.q1_setpoint is None:
            return OUT_OF_BOUNDS, f'non-finite setpoint {self._setpoint_raw}'
        if self.q1 is None:
            return None
        err = abs(wrap(self.q1 - self.q1_setpoint))
        if err > self.config.max_balance_error:
            return OUT_OF_BOUNDS, (f'|q1 - q1_setpoint| = {err:.3f} rad > '
                                   f'{self.config.max_balance_error:g}')
        return None

    def _latch_standing(self) -> bool:
        s = self._standing()
        return self._latch(*s) if s else False

    def _observe(self, now: float) -> bool:
        """Track the newest caller time. If ``now`` went backwards, latch clock_backwards and
        shift the stored receive times by the step, so ages continue from where they were
        (as if no time had passed) instead of being negative, i.e. forever fresh."""
        if self.t_newest is None or now >= self.t_newest:
            self.t_newest = now
            return False
        step = now - self.t_newest
        for name in ('js_time', 'js_first', 'cs_time', 'cs_first'):
            t = getattr(self, name)
            if t is not None:
                setattr(self, name, t + step)
        self.t_newest = now
        return self._latch(CLOCK_BACKWARDS, f'stepped {step:.6f} s')

    # -- inputs -------------------------------------------------------------------------
    def joint_state(self, now: float, stamp: Optional[float], position: Sequence[float],
                    velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bool:
        """A joint sample arrived. Returns True if it latched a fault."""
        latched = self._observe(now)
        self.js_time = now
        if self.js_first is None:
            self.js_first = now
        stamp_ok = stamp is not None and math.isfinite(stamp)
        self.js_stamp = float(stamp) if stamp_ok else None
        bad = [v for v in list(position) + list(velocity) + list(effort) if not math.isfinite(v)]
        if bad:
            self.js_bad = f'{bad[0]} in joint_states'
        elif len(position) < 1:
            self.js_bad = 'no position'
        elif not stamp_ok:
            self.js_bad = f'stamp {stamp}'
        else:
            self.js_bad = ''
            self.q1 = float(position[0])
        return self._latch_standing() or latched

    def controller_state(self, now: float, mode_id: int, x_setpoint: Sequence[float]) -> bool:
        """A controller state arrived. Returns True if it latched a fault."""
        latched = self._observe(now)
        self.cs_time = now
        if self.cs_first is None:
            self.cs_first = now
        self.balance = int(mode_id) == MODE_BALANCE
        sp = float(x_setpoint[0]) if len(x_setpoint) else math.nan
        self._setpoint_raw = sp
        self.q1_setpoint = sp if math.isfinite(sp) else None
        return self._latch_standing() or latched

    def plant_fault(self, now: float, fault: str) -> bool:
        """The plant's torque gate latched ``fault`` ('reason: detail', a name of FAULTS):
        latch it here too (the plant zeroed the torque already). True if newly latched."""
        latched = self._observe(now)
        reason, _, detail = fault.partition(': ')
        return self._latch(reason, detail) or latched

    def fresh(self, now: float) -> bool:
        """Both inputs younger than stale_timeout, and ``now`` not before the newest time
        seen (the enable needs this; the watchdog's check() latches the fault)."""
        c = self.config
        if self.t_newest is not None and now < self.t_newest:
            return False
        if self.js_time is None or now - self.js_time > c.stale_timeout:
            return False
        if c.require_controller_state and (self.cs_time is None or now - self.cs_time > c.stale_timeout):
            return False
        return True

    # -- evaluation ---------------------------------------------------------------------
    def _stale_inputs(self, now: float):
        """(condition, age, first arrival) of each input older than stale_timeout."""
        c = self.config
        inputs = [(STALE_JOINT_STATES, self.js_time, self.js_first)]
        if c.require_controller_state:
            inputs.append((STALE_CONTROLLER_STATE, self.cs_time, self.cs_first))
        return [(name, now - t, first) for name, t, first in inputs
                if t is not None and now - t > c.stale_timeout]

    def check(self, now: float) -> bool:
        """Evaluate the time-based conditions; True if a fault was newly latched.

        A stale input latches on the SECOND consecutive check that sees it stale: if this
        process itself was descheduled, the first check after waking runs before the queued
        messages are taken, and must not fault on them (costs one watchdog period).
        Start-up grace is per input: within startup_grace of an input's own first arrival
        its staleness withholds the enable (fresh() is False) but does not latch."""
        latched = self._observe(now)
        stale = set()
        for name, age, first in self._stale_inputs(now):
            if now - first < self.config.startup_grace:
                continue  # start-up (discovery, imports): no enable, but no latch yet
            stale.add(name)
            if name in self._suspect:
                latched = self._latch(name, f'{age:.3f} s old') or latched
        self._suspect = stale
        return latched

    def waiting(self) -> List[str]:
        out = []
        if self.js_time is None:
            out.append(WAITING_JOINT_STATES)
        if self.config.require_controller_state and self.cs_time is None:
            out.append(WAITING_CONTROLLER_STATE)
        return out

    def may_forward(self) -> bool:
        """The enable may be granted only while armed, without a latched fault, once both
        inputs came (and, with fresh(), while they are fresh)."""
        return self.armed and not self.fault and not self.waiting()

    def active_conditions(self, now: float) -> List[str]:
        """Conditions failing now (for status): staleness, standing conditions of the newest
        inputs, waiting, disarmed, latched, plus event conditions seen since the last call
        (NaN, bounds, clock, faults the plant reported)."""
        out = list(self._transient)
        self._transient = []
        out += [name for name, _, _ in self._stale_inputs(now)]
        s = self._standing()
        if s:
            out.append(s[0])
        if self.t_newest is not None and now < self.t_newest:
            out.append(CLOCK_BACKWARDS)
        out += self.waiting()
        if not self.armed:
            out.append(NOT_ARMED)
        if self.fault:
            out.append(FAULT_LATCHED)
        seen = set()
        return [x for x in out if not (x in seen or seen.add(x))]

    def ages(self, now: float):
        """(joint_state_age, controller_state_age), inf when never received."""
        a = lambda t: (now - t) if t is not None else math.inf  # noqa: E731
        return a(self.js_time), a(self.cs_time)


class SetpointCycler:
    """Setpoint cycling (seed 001's push button, Block's 5-degrees-every-2-s demo), pure.

    ``setpoints`` are q1 values on one branch. Index 0 is the controller's own initial
    setpoint; k >= 1 targets setpoints[k-1] and wraps to 1 after the last. A new target is
    approached in steps of ``step`` rad every ``step_period`` s (step 0: one jump). With
    ``cycle_period`` > 0 the next target is taken after the current one has been reached and
    held in balance for cycle_period; with 0 only ``next()`` (the Trigger service) cycles.
    ``update()`` returns a q1 to send to the controller now, or None.
    """

    def __init__(self, setpoints: Sequence[float], cycle_period: float = 0.0,
                 step: float = 0.0, step_period: float = 0.5):
        self.setpoints = [float(s) for s in setpoints]
        if not all(math.isfinite(s) for s in self.setpoints):
            raise ValueError('setpoints must be finite')
        if cycle_period < 0 or step < 0 or step_period <= 0:
            raise ValueError('cycle_period, setpoint_step must be >= 0, setpoint_step_period > 0')
        self.cycle_period = float(cycle_period)
        self.step = float(step)
        self.step_period = float(step_period)
        self.index = 0
        self.target: Optional[float] = None
        self.current: Optional[float] = None   # last q1 sent
        self.held_since: Optional[float] = None
        self.last_move: Optional[float] = None

    def next(self, current_setpoint: Optional[float]) -> float:
        if not self.setpoints:
            raise ValueError('no setpoints configured')
        self.index = self.index % len(self.setpoints) + 1
        self.target = self.setpoints[self.index - 1]
        if self.current is None:
            self.current = current_setpoint
        self.held_since = None
        self.last_move = None
        return self.target

    @property
    def ramping(self) -> bool:
        return self.target is not None and self.current != self.target

    def update(self, now: float, balanced: bool, current_setpoint: Optional[float]):
        if not balanced:
            self.held_since = None
            return None
        if self.ramping:
            if self.step <= 0 or self.current is None:
                self.current = self.target
                return self.current
            if self.last_move is None or now - self.last_move >= self.step_period - 1e-9:
                d = self.target - self.current
                self.current = self.target if abs(d) <= self.step else self.current + math.copysign(self.step, d)
                self.last_move = now
                return self.current
            return None
        if self.held_since is None:
            self.held_since = now
        if self.cycle_period > 0 and self.setpoints and now - self.held_since >= self.cycle_period:
            self.next(current_setpoint)
            return self.update(now, balanced, current_setpoint)
        return None
