"""The supervisor's safety checks as a pure class (no rclpy): what the node wraps.

The supervisor sits on the only command path to the plant (docs/interfaces.md,
docs/supervisor.md). ``Safety`` decides, for each controller command, whether it may be
forwarded, and latches a fault (zero torque until re-armed) when

- ``out_of_bounds``           in balance mode, |wrap(q1 - q1_setpoint)| > max_balance_error
- ``stale_joint_states``      no joint_states for more than stale_timeout (after the first one)
- ``stale_controller_state``  no controller/state for more than stale_timeout (after the first)
- ``nonfinite_joint_states``  NaN/inf in a joint_states position, velocity or effort
- ``nonfinite_command``       NaN/inf command
- ``effort_limit``            |command| > effort_limit (N*m)
- ``stale_command``           the command answers a joint sample older than stale_timeout
                              (by stamp, relative to the newest joint sample)

Before the first joint_states / controller/state (``waiting_joint_states``,
``waiting_controller_state``) and while disarmed (``not_armed``) nothing is forwarded but no
fault latches. Faults latch only while armed; ``arm()`` clears a latched fault (a condition
still present latches again at the next check).

Times are seconds on one clock chosen by the caller (the node's ROS clock: wall or sim time);
stamps are seconds on the plant's stamp clock.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional, Sequence

MODE_BALANCE = 2  # pendubot_msgs/ControllerState.MODE_BALANCE

OUT_OF_BOUNDS = 'out_of_bounds'
STALE_JOINT_STATES = 'stale_joint_states'
STALE_CONTROLLER_STATE = 'stale_controller_state'
NONFINITE_JOINT_STATES = 'nonfinite_joint_states'
NONFINITE_COMMAND = 'nonfinite_command'
EFFORT_LIMIT = 'effort_limit'
STALE_COMMAND = 'stale_command'
WAITING_JOINT_STATES = 'waiting_joint_states'
WAITING_CONTROLLER_STATE = 'waiting_controller_state'
NOT_ARMED = 'not_armed'
FAULT_LATCHED = 'fault_latched'

FAULTS = (OUT_OF_BOUNDS, STALE_JOINT_STATES, STALE_CONTROLLER_STATE, NONFINITE_JOINT_STATES,
          NONFINITE_COMMAND, EFFORT_LIMIT, STALE_COMMAND)


def wrap(a: float) -> float:
    """Angle to (-pi, pi]."""
    w = math.remainder(a, 2.0 * math.pi)
    return math.pi if w == -math.pi else w


@dataclass
class SafetyConfig:
    effort_limit: float                 # N*m, |command| above this is a fault
    max_balance_error: float = 1.0      # rad
    stale_timeout: float = 0.05         # s
    require_controller_state: bool = True
    startup_grace: float = 2.0          # s after the first joint sample: stale blocks, not latches

    def validate(self) -> None:
        if not (self.effort_limit > 0 and math.isfinite(self.effort_limit)):
            raise ValueError('effort_limit must be a positive finite number (N*m)')
        if not self.max_balance_error > 0:
            raise ValueError('max_balance_error must be > 0 (rad)')
        if not self.stale_timeout > 0:
            raise ValueError('stale_timeout must be > 0 (s)')


@dataclass
class Safety:
    config: SafetyConfig
    armed: bool = False
    fault: bool = False
    fault_reason: str = ''
    faults_total: int = 0
    js_time: Optional[float] = None       # receive time of the newest joint sample
    js_first: Optional[float] = None      # receive time of the first joint sample
    js_stamp: Optional[float] = None      # its stamp
    cs_time: Optional[float] = None       # receive time of the newest controller state
    cmd_time: Optional[float] = None      # receive time of the newest command
    q1: Optional[float] = None
    balance: bool = False
    q1_setpoint: Optional[float] = None
    _transient: List[str] = field(default_factory=list)
    _suspect: set = field(default_factory=set)

    def __post_init__(self):
        self.config.validate()

    # -- arming -------------------------------------------------------------------------
    def arm(self) -> str:
        was = self.fault_reason
        self.armed = True
        self.fault = False
        self.fault_reason = ''
        self._transient = []
        return f'armed (cleared fault: {was})' if was else 'armed'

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

    # -- inputs -------------------------------------------------------------------------
    def joint_state(self, now: float, stamp: float, position: Sequence[float],
                    velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bool:
        """A joint sample arrived. Returns True if it latched a fault."""
        self.js_time = now
        if self.js_first is None:
            self.js_first = now
        self.js_stamp = stamp
        bad = [v for v in list(position) + list(velocity) + list(effort) if not math.isfinite(v)]
        if bad or len(position) < 1:
            return self._latch(NONFINITE_JOINT_STATES,
                               f'{bad[0]} in joint_states' if bad else 'no position')
        self.q1 = float(position[0])
        return self._check_bounds()

    def controller_state(self, now: float, mode_id: int, x_setpoint: Sequence[float]) -> bool:
        """A controller state arrived. Returns True if it latched a fault."""
        self.cs_time = now
        self.balance = int(mode_id) == MODE_BALANCE
        sp = float(x_setpoint[0]) if len(x_setpoint) else math.nan
        self.q1_setpoint = sp if math.isfinite(sp) else None
        return self._check_bounds()

    def _check_bounds(self) -> bool:
        if not self.balance or self.q1 is None or self.q1_setpoint is None:
            return False
        err = wrap(self.q1 - self.q1_setpoint)
        if abs(err) > self.config.max_balance_error:
            return self._latch(OUT_OF_BOUNDS, f'|q1 - q1_setpoint| = {abs(err):.3f} rad > '
                               f'{self.config.max_balance_error:g}')
        return False

    def command(self, now: float, stamp: Optional[float], effort: float):
        """A controller command arrived: returns (effort to forward or None, newly_latched).

        None means "send zero instead"."""
        self.cmd_time = now
        latched = False
        if not math.isfinite(effort):
            latched = self._latch(NONFINITE_COMMAND, f'{effort}')
        elif abs(effort) > self.config.effort_limit:
            latched = self._latch(EFFORT_LIMIT, f'|{effort:.4g}| N*m > {self.config.effort_limit:.4g}')
        elif (stamp is not None and stamp > 0 and self.js_stamp is not None
              and self.js_stamp - stamp > self.config.stale_timeout):
            latched = self._latch(STALE_COMMAND, f'answers a sample {self.js_stamp - stamp:.3f} s old')
        ok = self.may_forward() and self.fresh(now) and math.isfinite(effort)
        return (float(effort) if ok else None), latched

    def fresh(self, now: float) -> bool:
        """Both inputs younger than stale_timeout (forwarding needs this; the watchdog's
        check() latches the fault)."""
        c = self.config
        if self.js_time is None or now - self.js_time > c.stale_timeout:
            return False
        if c.require_controller_state and (self.cs_time is None or now - self.cs_time > c.stale_timeout):
            return False
        return True

    # -- evaluation ---------------------------------------------------------------------
    def check(self, now: float) -> bool:
        """Evaluate the time-based conditions; True if a fault was newly latched.

        A stale input latches on the SECOND consecutive check that sees it stale: if this
        process itself was descheduled, the first check after waking runs before the queued
        messages are taken, and must not fault on them (costs one watchdog period)."""
        latched = False
        c = self.config
        stale = set()
        if self.js_time is not None and now - self.js_time > c.stale_timeout:
            stale.add(STALE_JOINT_STATES)
            if STALE_JOINT_STATES in self._suspect and now - self.js_first >= c.startup_grace:
                latched = self._latch(STALE_JOINT_STATES, f'{now - self.js_time:.3f} s old') or latched
        if (c.require_controller_state and self.cs_time is not None
                and now - self.cs_time > c.stale_timeout):
            stale.add(STALE_CONTROLLER_STATE)
            if STALE_CONTROLLER_STATE in self._suspect and now - self.js_first >= c.startup_grace:
                latched = self._latch(STALE_CONTROLLER_STATE, f'{now - self.cs_time:.3f} s old') or latched
        if self.js_first is not None and now - self.js_first < c.startup_grace:
            stale = set()  # start-up (discovery, imports): not forwarded, but no latch yet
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
        """Commands pass only while armed, without a latched fault, once both inputs came."""
        return self.armed and not self.fault and not self.waiting()

    def active_conditions(self, now: float) -> List[str]:
        """Conditions failing now (for status): staleness, waiting, disarmed, latched, plus
        event conditions seen since the last call (NaN, limit, bounds)."""
        c = self.config
        out = list(self._transient)
        self._transient = []
        if self.js_time is not None and now - self.js_time > c.stale_timeout:
            out.append(STALE_JOINT_STATES)
        if (c.require_controller_state and self.cs_time is not None
                and now - self.cs_time > c.stale_timeout):
            out.append(STALE_CONTROLLER_STATE)
        if (self.balance and self.q1 is not None and self.q1_setpoint is not None
                and abs(wrap(self.q1 - self.q1_setpoint)) > c.max_balance_error):
            out.append(OUT_OF_BOUNDS)
        out += self.waiting()
        if not self.armed:
            out.append(NOT_ARMED)
        if self.fault:
            out.append(FAULT_LATCHED)
        seen = set()
        return [x for x in out if not (x in seen or seen.add(x))]

    def ages(self, now: float):
        """(joint_state_age, controller_state_age, command_age), inf when never received."""
        a = lambda t: (now - t) if t is not None else math.inf  # noqa: E731
        return a(self.js_time), a(self.cs_time), a(self.cmd_time)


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
