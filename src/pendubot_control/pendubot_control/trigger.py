"""When the controller steps (pure; the controller node and ``closed_loop.run`` both use it,
so the pure closed loop has the graph's step timing).

``trigger = 'sample'`` (default): the step runs when a new joint sample arrives, so the
command answers the sample it was computed from without waiting for a timer (latency =
transport + compute). Samples faster than ``rate`` are decimated on their stamps: a sample
steps when its stamp reaches the next due time and the due time advances by 1 / rate (1250 Hz
samples at rate 500 step every 2 or 3 samples, 500 per second on average). Samples slower than
``rate`` (200 Hz samples, rate 500) step once each; with ``fill_in`` each such step also
plans the steps of the rest of the sample period (``fill_offsets``: at 1 / rate, 2 / rate,
... after it, on the held sample predicted to each step's time by the model: what a timer
stepping between samples would compute, since no new information arrives in between) and the
node sends them with the sample's command, one message per sample, for the plant to apply at
their offsets.

``trigger = 'timer'``: a free-running timer at ``rate`` steps on the newest sample (one period
of phase between a sample and its answer, at worst).
"""
from __future__ import annotations

from typing import List, Optional

TRIGGERS = ("sample", "timer")


class StepTrigger:
    def __init__(self, rate: float, mode: str = "sample", fill_in: bool = False):
        if mode not in TRIGGERS:
            raise ValueError(f"trigger: must be one of {', '.join(TRIGGERS)}; got {mode!r}")
        self.mode = mode
        self.fill = bool(fill_in)
        self.Ts = 1.0 / float(rate)
        self._due: Optional[float] = None      # stamp at which the next sample steps
        self._last: Optional[float] = None     # stamp of the previous sample
        self.sample_period: Optional[float] = None  # running estimate of the sample spacing

    @property
    def fill_in(self) -> bool:
        """Whether steps are planned between samples (fill_in, and samples slower than
        1.5 / rate)."""
        return (self.mode == "sample" and self.fill and self.sample_period is not None
                and self.sample_period > 1.5 * self.Ts)

    def fill_offsets(self) -> List[float]:
        """Offsets (s) after a sample's step of the steps planned with it: k / rate while
        earlier than the next sample (a quarter period of margin); [] without fill-in."""
        if not self.fill_in:
            return []
        end = self.sample_period - 0.25 * self.Ts
        out, k = [], 1
        while k * self.Ts < end and k < 64:
            out.append(k * self.Ts)
            k += 1
        return out

    def sample(self, stamp: float) -> bool:
        """A new sample with this stamp (s) arrived: step now?"""
        if self._last is not None:
            d = stamp - self._last
            if d < 0.0:
                self._due = None  # the stamps went back (a clock reset): a new schedule
            elif 0.0 < d < 1.0:
                self.sample_period = d if self.sample_period is None else \
                    0.9 * self.sample_period + 0.1 * d
        self._last = stamp
        if self.mode == "timer":
            return False
        tol = 0.25 * min(self.Ts, self.sample_period or self.Ts)
        if self._due is not None and stamp < self._due - tol:
            return False
        nxt = (self._due + self.Ts) if self._due is not None else stamp + self.Ts
        # after a gap (or far behind) restart the schedule from this sample
        self._due = nxt if stamp - tol <= nxt <= stamp + self.Ts + tol else stamp + self.Ts
        return True

    def timer(self) -> bool:
        """The timer fired: step now? (Only trigger 'timer' runs a timer.)"""
        return self.mode == "timer"

    def reset(self) -> None:
        self._due = self._last = self.sample_period = None
