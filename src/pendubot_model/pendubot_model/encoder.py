"""Incremental encoders: the one quantiser for every place that makes counts from an angle
(the simulated plant's samples, the virtual Arduino, the excitation runs of identification,
the protocol's emulator-side conversion).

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

import numpy as np

TWO_PI = 2.0 * math.pi


def encoder_count(q, counts_per_rev):
    """The count at angle q (rad): floor(q / step + 1/2). A float q gives an int; an array
    (or an array of counts_per_rev, broadcast) gives a float array of whole counts."""
    c = q / (TWO_PI / counts_per_rev) + 0.5
    return math.floor(c) if isinstance(c, float) else np.floor(c)


def quantise(q, counts_per_rev):
    """The angle the encoder reports at q (rad): encoder_count(q) steps."""
    return encoder_count(q, counts_per_rev) * (TWO_PI / counts_per_rev)
