"""The simulated plant, pure: the one home of the plant side's timing rules, driven by the
sim node (pendubot_sim.sim_node, in real time) and by the pure closed loop
(pendubot_control.closed_loop, on its own clock).

- Fixed step h, t = n h on the plant's clock, RK4 (``Integrator``) with the input held over
  each step [t, t + h) (zero-order hold).
- Causal pickup: what reaches the plant (a command, an enable) is queued with its arrival
  time and acts from the first step that starts at or after its arrival, never on a step
  that started before it, also when a lagging caller integrates a burst of steps at once
  (catch-up). The queue is FIFO: an event never overtakes the one queued before it.
- The input of each step: the gate's effort (``TorqueGate``: enable lease, command_timeout,
  checks), converted to the native unit (/ input_gain) and saturated at u_max.
- A sample every ``sample_every`` steps: the positions as the encoders report them
  (``encoder.quantise``), the true velocities, and the effort applied from the sample on
  (N*m, after saturation); the gate checks each sample before the step's input is fixed.
"""
from __future__ import annotations

import math
from collections import deque
from typing import Callable, NamedTuple, Optional, Sequence, Tuple

from .encoder import quantise
from .integrate import Integrator, saturate
from .params import Plant

# s: an arrival this little after a step's start counts as at it (float sums of delays)
ARRIVAL_TOLERANCE = 1e-12

COMMAND, ENABLE = 'command', 'enable'


class Sample(NamedTuple):
    t: float                          # s, plant clock
    stamp: float                      # s, epoch + t: what the plant stamps it with
    position: Tuple[float, float]     # rad, as the encoders report it (NaN: sensor fault)
    velocity: Tuple[float, float]     # rad/s, true
    effort: float                     # N*m, the input applied from t on, after saturation


class HeldCommand:
    """An input path with no gate: each command holds until the next (no enable, no
    timeout, no checks), in the unit it is given. The pure loop's plant, whose only input
    is its controller."""

    def __init__(self):
        self.u = 0.0

    def command(self, t: float, u: float) -> None:
        self.u = u

    def effort(self, t: float) -> float:
        return self.u

    def sample(self, t: float, stamp: float, position: Sequence[float]) -> None:
        return None

    def clear_command(self) -> None:
        self.u = 0.0


class PlantStepper:
    """One simulated plant (see the module docstring).

    ``gate``: a ``TorqueGate`` (efforts in N*m) or a ``HeldCommand``; ``input_gain``: the
    gate's effort per native input unit (default plant.input_gain; 1 for a gate fed native
    inputs). ``counts_per_rev``: the encoders (default the plant's); ``quantised=False``:
    exact positions. ``epoch``: sample stamps are epoch + t (the gate checks commands against
    them).

    Per step the caller runs ``begin_step`` (pickup, sample, input), then ``integrate``. A
    caller that takes its sample before the step's pickups reads ``measure()`` and
    ``u_applied`` (then the input applied up to the sample) before ``begin_step(False)``.
    """

    def __init__(self, plant: Plant, h: float, gate, *, sample_every: int = 1,
                 x0: Sequence[float] = (0.0, 0.0, 0.0, 0.0), quantised: bool = True,
                 counts_per_rev: Optional[Sequence[int]] = None,
                 input_gain: Optional[float] = None, epoch: float = 0.0):
        if not (math.isfinite(h) and h > 0) or sample_every < 1:
            raise ValueError('PlantStepper: h must be > 0 and sample_every >= 1')
        self.plant = plant
        self.h = float(h)
        self.gate = gate
        self.sample_every = int(sample_every)
        self.cpr = (None if not quantised
                    else plant.counts_per_rev if counts_per_rev is None else counts_per_rev)
        self.input_gain = plant.input_gain if input_gain is None else float(input_gain)
        self.epoch = float(epoch)
        # saturation is begin_step's; the torque of integrate(torque) is not clamped again
        self.integ = Integrator(plant.replace(u_max=math.inf))
        self.x = tuple(float(v) for v in x0)
        self.n = 0                  # steps integrated (and skipped)
        self.t = 0.0                # s, the time of x
        self.u_applied = 0.0        # native, saturated: the input over the step begun at t
        self.picked = 0             # commands picked up at the start of this step
        self.nan_positions = False  # sensor fault: the samples' positions read NaN
        self.on_command: Optional[Callable[[float], None]] = None
        self._queue = deque()       # (due time, kind, arrival, args)
        self._last_due = -math.inf

    # -- what reaches the plant ---------------------------------------------------------
    def command(self, arrival: float, *args) -> float:
        """A command arriving at ``arrival`` (``gate.command(arrival, *args)`` when picked
        up, then ``on_command(arrival)``). Returns when it is due (>= arrival:
        FIFO)."""
        return self._queue_event(arrival, COMMAND, args)

    def enable(self, arrival: float, e) -> float:
        """An enable arriving at ``arrival`` (``gate.enable`` when picked up)."""
        return self._queue_event(arrival, ENABLE, (e,))

    def _queue_event(self, arrival: float, kind: str, args) -> float:
        due = max(arrival, self._last_due)
        self._last_due = due
        self._queue.append((due, kind, arrival, args))
        return due

    def reset(self, x: Sequence[float]) -> None:
        """Set the state; the commands still queued and the one in force are dropped."""
        self.x = tuple(float(v) for v in x)
        self._queue = deque(e for e in self._queue if e[1] != COMMAND)
        self.gate.clear_command()

    # -- the step [t, t + h) --------------------------------------------------------------
    @property
    def sample_due(self) -> bool:
        return self.n % self.sample_every == 0

    def measure(self) -> Tuple[Tuple[float, float], Tuple[float, float]]:
        """(positions as the encoders report them, true velocities) at t."""
        q1, q2, dq1, dq2 = self.x
        if self.nan_positions:
            pos = (math.nan, math.nan)
        elif self.cpr is None:
            pos = (q1, q2)
        else:
            pos = (quantise(q1, self.cpr[0]), quantise(q2, self.cpr[1]))
        return pos, (dq1, dq2)

    def begin_step(self, sample: bool) -> Optional[Sample]:
        """Start the step at t: take up the commands and enables that arrived by t, take
        the sample (``sample``: the gate checks it), fix the input over the step. Returns
        the sample (None without one)."""
        q, gate, lim = self._queue, self.gate, self.t + ARRIVAL_TOLERANCE
        self.picked = 0
        while q and q[0][0] <= lim:
            _, kind, arrival, args = q.popleft()
            if kind == ENABLE:
                gate.enable(arrival, *args)
                continue
            gate.command(arrival, *args)
            self.picked += 1
            if self.on_command is not None:
                self.on_command(arrival)
        if sample:
            pos, vel = self.measure()
            stamp = self.epoch + self.t
            gate.sample(self.t, stamp, pos)
        self.u_applied = saturate(self.plant, gate.effort(self.t) / self.input_gain)
        if not sample:
            return None
        return Sample(self.t, stamp, pos, vel, self.u_applied * self.input_gain)

    def integrate(self, torque: Optional[float] = None) -> None:
        """Integrate the step begun: x(t + h) with u_applied held (``torque``, native, in
        its place: what an actuator model makes of it, not clamped again)."""
        u = self.u_applied if torque is None else torque
        self.x = self.integ.step(self.x, u, self.h)
        self.n += 1
        self.t = self.n * self.h

    def skip(self, steps: int) -> None:
        """Let ``steps`` steps pass without physics (a caller too far behind its clock):
        the state holds, t jumps."""
        self.n += int(steps)
        self.t = self.n * self.h

    def steps_due(self, now: float) -> int:
        """Steps that start at or before ``now`` (plant clock) and are not integrated yet."""
        return int(now / self.h + 1e-6) - self.n
