"""Incremental encoders: the one quantiser for every place that makes counts from an angle
(the simulated plant's samples, hence the sim node, the pure closed loop and the excitation
runs of identification; the virtual Arduino; the protocol's emulator-side conversion).

A count is the nearest whole number of encoder steps, step = 2*pi / counts_per_rev (counts
after x4 decoding); an angle exactly half-way between two counts goes to the upper one:

    count = floor(q / step + 1/2)

The rule is "half up", not Python's round() (half to even): the two differ only where
q / step is an odd multiple of 1/2 to the last bit (or within half an ulp below one), which
a state integrated by RK4 practically never is, and the start poses (multiples of pi/2)
are whole counts for any counts_per_rev divisible by 4 (x4 decoding).
"""
from __future__ import annotations

import math

TWO_PI = 2.0 * math.pi


def encoder_count(q: float, counts_per_rev: int) -> int:
    """The count at angle q (rad): floor(q / step + 1/2)."""
    return math.floor(q / (TWO_PI / counts_per_rev) + 0.5)


def quantise(q: float, counts_per_rev: int) -> float:
    """The angle the encoder reports at q (rad): encoder_count(q) steps."""
    return encoder_count(q, counts_per_rev) * (TWO_PI / counts_per_rev)
