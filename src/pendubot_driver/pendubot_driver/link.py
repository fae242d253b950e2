"""Pure helpers of the driver session, session.py (no rclpy, no serial): encoder zeroing and scaling,
torque <-> command scaling, the device-enable rule of the command path, rest detection,
device-session continuity, latency and link statistics.  Everything here is unit-tested
in tests/test_driver_link.py.

See docs/driver.md for how the session uses them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

from . import protocol as P

# Link states (LinkHealth.state)
DOWN = "down"                # no port / port vanished: retrying open + handshake
HANDSHAKE = "handshake"      # port open, PING/PONG + CONFIGURE in progress
UP = "up"                    # streaming samples
STATES = (DOWN, HANDSHAKE, UP)

# Zero states (EncoderZero.state)
ZERO_UNSET = "unset"         # waiting for the first sample after configure
ZERO_VALID = "valid"         # counts are referenced to the hanging pose
ZERO_LOST = "lost"           # the device reset: counts restarted at an unknown pose


# --------------------------------------------------------------------------------------
# Gains
# --------------------------------------------------------------------------------------
SEED001_KT = 0.141   # N*m/A, seed 001 motor
SEED001_KA = 1.25    # A/V, seed 001 amplifier


def gains_from_plant(plant, kt: float, ka: float) -> Tuple[float, float]:
    """(kt, ka) to use with ``plant``: for a plant whose native input is volts the product
    kt*ka must equal plant.input_gain (N*m per V), so (input_gain, 1.0) is returned; for an
    N*m plant the given kt, ka are kept (the plant says nothing about the amplifier)."""
    if plant is not None and getattr(plant, "input_unit", "N*m") == "V":
        return float(plant.input_gain), 1.0
    return float(kt), float(ka)


def effort_to_mv(u_nm: float, kt: float, ka: float, v_limit: float = 10.0) -> int:
    """Shoulder torque [N*m] -> COMMAND millivolts: v = u/(kt*ka) clamped to +-v_limit."""
    if not math.isfinite(u_nm):
        return 0
    return P.volts_to_mv(P.torque_to_volts(u_nm, kt, ka, v_limit), v_limit)


def mv_to_effort(mv: int, kt: float, ka: float) -> float:
    """Applied output (SAMPLE.out_mv) -> shoulder torque [N*m]."""
    return P.volts_to_torque(mv / 1000.0, kt, ka)


# --------------------------------------------------------------------------------------
# Encoder zero and scaling
# --------------------------------------------------------------------------------------
class EncoderZero:
    """Counts -> joint angles relative to a zero pose (the arm hanging down, seed 001).

    ``set(c1, c2)`` declares the counts of the zero pose; ``angles(c1, c2)`` returns
    (q1, q2) in rad with per-joint counts per rev (after x4) and sign, plus ``pose``: the
    joint angles of the zero pose (a rig's calibration: (0, 0) when it is the arm hanging
    straight down). Differences are taken with 32-bit wrap (wrap_count_delta), so the
    counter may wrap.
    """

    def __init__(self, counts_per_rev: Sequence[int], sign: Sequence[int],
                 pose: Sequence[float] = (0.0, 0.0)) -> None:
        if len(counts_per_rev) != 2 or any(int(c) <= 0 for c in counts_per_rev):
            raise ValueError("counts_per_rev: need 2 positive integers")
        if len(sign) != 2 or any(int(s) not in (1, -1) for s in sign):
            raise ValueError("joint_sign: need 2 values, each +1 or -1")
        self.cpr = (int(counts_per_rev[0]), int(counts_per_rev[1]))
        self.sign = (int(sign[0]), int(sign[1]))
        if len(pose) != 2 or not all(math.isfinite(float(v)) for v in pose):
            raise ValueError("zero_pose: need 2 finite angles")
        self.pose = (float(pose[0]), float(pose[1]))
        self.zero: Optional[Tuple[int, int]] = None
        self.state = ZERO_UNSET
        self.rezero_count = 0

    @property
    def valid(self) -> bool:
        return self.state == ZERO_VALID

    def set(self, c1: int, c2: int) -> None:
        self.zero = (int(c1), int(c2))
        self.state = ZERO_VALID
        self.rezero_count += 1

    def invalidate(self, state: str = ZERO_LOST) -> None:
        self.state = state

    def angles(self, c1: int, c2: int) -> Tuple[float, float]:
        z = self.zero if self.zero is not None else (0, 0)
        d1 = P.wrap_count_delta(int(c1), z[0])
        d2 = P.wrap_count_delta(int(c2), z[1])
        return (self.pose[0] + P.counts_to_rad(d1, self.cpr[0], self.sign[0]),
                self.pose[1] + P.counts_to_rad(d2, self.cpr[1], self.sign[1]))


class RestDetector:
    """The arm is 'at rest' when neither counter moved by more than ``tolerance`` counts
    from a reference for ``rest_time`` seconds (device time).  With no torque applied the
    only pose where a pendubot stays at rest is hanging down (within friction)."""

    def __init__(self, rest_time: float = 1.0, tolerance: int = 2) -> None:
        self.rest_time = float(rest_time)
        self.tolerance = int(tolerance)
        self.ref: Optional[Tuple[int, int]] = None
        self.since: Optional[float] = None
        self.last_t: Optional[float] = None

    def reset(self) -> None:
        self.ref = self.since = self.last_t = None

    def update(self, c1: int, c2: int, t: float) -> bool:
        """Feed one sample (t in s, monotonic); returns at_rest."""
        self.last_t = t
        if (self.ref is None
                or abs(P.wrap_count_delta(c1, self.ref[0])) > self.tolerance
                or abs(P.wrap_count_delta(c2, self.ref[1])) > self.tolerance):
            self.ref = (int(c1), int(c2))
            self.since = t
            return False
        return t - self.since >= self.rest_time

    @property
    def at_rest(self) -> bool:
        if self.since is None or self.last_t is None:
            return False
        return self.last_t - self.since >= self.rest_time

    def rest_for(self) -> float:
        if self.since is None or self.last_t is None:
            return 0.0
        return self.last_t - self.since


# --------------------------------------------------------------------------------------
# Device time
# --------------------------------------------------------------------------------------
class DeviceClock:
    """Unwraps SAMPLE.t_us (u32 microseconds) and maps device time onto host time.

    Host stamp of a sample = device time + offset, where offset follows the lower envelope
    of (receive time - device time): the least-delayed samples define it (transport delay
    only adds), and it creeps up by ``slew`` s per sample so clock drift between the two
    crystals is followed.  ``offset`` is re-learned after ``reset()`` (new session).
    """

    def __init__(self, slew: float = 2e-6) -> None:
        self.slew = slew
        self.reset()

    def reset(self) -> None:
        self.last_us: Optional[int] = None
        self.unwrapped_us = 0
        self.offset: Optional[float] = None

    def device_seconds(self, t_us: int) -> float:
        if self.last_us is None:
            self.unwrapped_us = int(t_us)
        else:
            self.unwrapped_us += (int(t_us) - self.last_us) & 0xFFFFFFFF
        self.last_us = int(t_us)
        return self.unwrapped_us * 1e-6

    def stamp(self, t_us: int, recv_time: float) -> float:
        dev = self.device_seconds(t_us)
        off = recv_time - dev
        if self.offset is None or off < self.offset:
            self.offset = off
        else:
            self.offset += self.slew
        return dev + self.offset


def same_session(last_t_us: Optional[int], last_host: Optional[float], new_t_us: int,
                 new_host: float, tolerance: float = 0.25, rel: float = 0.1) -> bool:
    """True when the device kept running across a link outage: its clock advanced by about
    the host time elapsed (a reset device restarts t_us from 0).  Used to decide whether
    the encoder zero survived a reconnect."""
    if last_t_us is None or last_host is None:
        return False
    elapsed = new_host - last_host
    if elapsed < 0:
        return False
    dev = ((int(new_t_us) - int(last_t_us)) & 0xFFFFFFFF) * 1e-6
    return abs(dev - elapsed) <= tolerance + rel * elapsed


# --------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------
class Window:
    """min / mean / max / p99 over the values added since the last ``take()``."""

    def __init__(self) -> None:
        self.values: List[float] = []
        self.total_n = 0

    def add(self, v: float) -> None:
        self.values.append(v)
        self.total_n += 1
        if len(self.values) > 20000:
            del self.values[:10000]

    def take(self) -> Dict[str, float]:
        v = sorted(self.values)
        self.values = []
        if not v:
            return {"n": 0}
        return {"n": len(v), "min": v[0], "mean": sum(v) / len(v), "max": v[-1],
                "p99": v[min(len(v) - 1, int(0.99 * len(v)))]}


class LatencyTracker:
    """Round trip host COMMAND -> device -> SAMPLE.cmd_seq echo.

    ``sent(seq, t)`` when a COMMAND with SEQ ``seq`` is written; ``echo(cmd_seq, t)`` for
    every SAMPLE: the first SAMPLE echoing a new cmd_seq gives one latency value (includes
    up to one sample period of waiting for the device's next sample)."""

    def __init__(self) -> None:
        self._sent: List[Optional[float]] = [None] * 256
        self._last_echo: Optional[int] = None
        self.window = Window()

    def reset(self) -> None:
        self._sent = [None] * 256
        self._last_echo = None

    def sent(self, seq: int, t: float) -> None:
        self._sent[seq & 0xFF] = t

    def echo(self, cmd_seq: int, t: float) -> Optional[float]:
        if cmd_seq == self._last_echo:
            return None
        self._last_echo = cmd_seq
        t0 = self._sent[cmd_seq & 0xFF]
        if t0 is None:
            return None
        self._sent[cmd_seq & 0xFF] = None
        lat = t - t0
        if 0.0 <= lat < 1.0:
            self.window.add(lat)
            return lat
        return None


FLAG_NAMES = (
    (P.FLAG_ENABLED, "enabled"), (P.FLAG_SUPPLY_OK, "supply_ok"),
    (P.FLAG_WATCHDOG_TRIPPED, "watchdog_tripped"), (P.FLAG_SATURATED, "saturated"),
    (P.FLAG_WDT_RESET, "wdt_reset"), (P.FLAG_RX_ERROR, "rx_error"),
    (P.FLAG_DAC_FAULT, "dac_fault"),
)


def flag_names(flags: int) -> List[str]:
    return [n for m, n in FLAG_NAMES if flags & m]


@dataclass
class LinkCounters:
    samples: int = 0
    published: int = 0
    commands_sent: int = 0
    commands_received: int = 0
    disconnects: int = 0
    reconnects: int = 0
    handshake_failures: int = 0
    device_resets: int = 0
    watchdog_trips: int = 0
    supply_low_events: int = 0
    dac_fault_events: int = 0
    rx_error_samples: int = 0
    naks: int = 0
    saturated_samples: int = 0
    write_errors: int = 0


class LinkHealth:
    """The link-health state machine (DOWN -> HANDSHAKE -> UP -> DOWN ...) plus counters.

    Events: ``opening()``, ``up(t)``, ``down(t, reason)``, ``sample(t)``; ``check(t)``
    returns True when no SAMPLE has arrived for ``timeout`` s while UP (the caller then
    declares the link down)."""

    def __init__(self, timeout: float = 0.25) -> None:
        self.timeout = float(timeout)
        self.state = DOWN
        self.reason = "not opened"
        self.last_sample_t: Optional[float] = None
        self.since: Optional[float] = None
        self.c = LinkCounters()
        self.ever_up = False

    def opening(self) -> None:
        self.state = HANDSHAKE

    def up(self, t: float) -> None:
        if self.ever_up:
            self.c.reconnects += 1
        self.ever_up = True
        self.state = UP
        self.reason = ""
        self.since = t
        self.last_sample_t = t

    def down(self, t: float, reason: str) -> None:
        if self.state == UP:
            self.c.disconnects += 1
        elif self.state == HANDSHAKE:
            self.c.handshake_failures += 1
        self.state = DOWN
        self.reason = reason
        self.since = t

    def sample(self, t: float) -> None:
        self.last_sample_t = t
        self.c.samples += 1

    def check(self, t: float) -> bool:
        return (self.state == UP and self.last_sample_t is not None
                and t - self.last_sample_t > self.timeout)


class CommandGate:
    """The device side of the command path: the torque gate (pendubot_model.TorqueGate)
    decides the torque and its command timeout; this adds the rule only the driver knows,
    that a command received before the device's output stage was last (re)enabled never
    acts.  ``output(effort, cmd_time)`` passes the gate's effort while the output is open
    and the command in force (received at ``cmd_time``) came after the (re)enable, else 0."""

    def __init__(self) -> None:
        self.gate_t = math.inf

    def open(self, t: float) -> None:
        """Output (re)enabled at t: only commands received after t count."""
        self.gate_t = t

    def close(self) -> None:
        self.gate_t = math.inf

    def output(self, effort: float, cmd_time: Optional[float]) -> float:
        if cmd_time is None or cmd_time < self.gate_t:
            return 0.0
        return effort


def check_config(sample_rate: int, watchdog_ms: int, cpr: Sequence[int]) -> Optional[str]:
    """The device's CONFIGURE rule, checked on the host first: None if fine, else why."""
    cfg = P.Configure(int(sample_rate), int(watchdog_ms), int(cpr[0]), int(cpr[1]))
    if not P.validate_configure(cfg):
        return (f"invalid device configuration: sample_rate {sample_rate} Hz (50..2000, "
                f"1e6/rate integral), watchdog {watchdog_ms} ms (1..5000), cpr {list(cpr)} (> 0)")
    return None
