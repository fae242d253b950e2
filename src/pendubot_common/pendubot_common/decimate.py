"""Decimation on a stream's stamps (pure): the controller's controller/state and the plant's
plant/status both publish every ``period`` s of their sample stamps, and at once on a change
that must not wait."""
from __future__ import annotations

import math


class StampDecimator:
    """``due(stamp, now=False)``: whether the item stamped ``stamp`` goes out. Every
    ``period`` s on the stamps (0: every item); ``now`` forces it; stamps that go back by more
    than two periods (a reset, a new sim clock) restart the schedule."""

    def __init__(self, period: float = 0.0):
        self.period = float(period)
        self._due = -math.inf

    def due(self, stamp: float, now: bool = False) -> bool:
        p = self.period
        if now or p <= 0 or stamp >= self._due - 1e-6 or stamp < self._due - 2.0 * p:
            self._due = stamp + p
            return True
        return False
