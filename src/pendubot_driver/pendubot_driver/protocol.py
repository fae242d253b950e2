"""Pendubot serial protocol: framing, CRC-16, frame codecs and unit scaling.

Pure Python (no rclpy), used by both ends of the link: the host driver node and the
Python device emulator (the "virtual Arduino").  The normative definition is
docs/serial-protocol.md; firmware/src/protocol.c implements the same frames in C and
firmware/test/vectors.txt (generated from this module) keeps the two in agreement.

Frame layout (all multi-byte fields little-endian)::

    +------+------+-----+------+-----+---------------+-------+-------+
    | 0xA5 | 0x5A | LEN | TYPE | SEQ | PAYLOAD[LEN]  | CRC_L | CRC_H |
    +------+------+-----+------+-----+---------------+-------+-------+

CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0; check value
crc16(b"123456789") == 0x29B1) over LEN, TYPE, SEQ and PAYLOAD.
"""
from __future__ import annotations

import binascii
import dataclasses
import math
import struct
from dataclasses import dataclass
from typing import ClassVar, Dict, Iterable, List, NamedTuple, Optional, Type, Union

# --------------------------------------------------------------------------------------
# Constants
# --------------------------------------------------------------------------------------
PROTOCOL_VERSION = 1

SYNC0 = 0xA5
SYNC1 = 0x5A
SYNC = bytes((SYNC0, SYNC1))
HEADER_SIZE = 5  # sync0 sync1 len type seq
CRC_SIZE = 2
OVERHEAD = HEADER_SIZE + CRC_SIZE  # 7 bytes around every payload
MAX_PAYLOAD = 32
MAX_FRAME = OVERHEAD + MAX_PAYLOAD

# Host -> device
T_PING = 0x01
T_COMMAND = 0x02
T_ENABLE = 0x03
T_DISABLE = 0x04
T_CONFIGURE = 0x05
# Device -> host
T_SAMPLE = 0x81
T_PONG = 0x82
T_ACK = 0x83
T_NAK = 0x84

HOST_TO_DEVICE = frozenset({T_PING, T_COMMAND, T_ENABLE, T_DISABLE, T_CONFIGURE})
DEVICE_TO_HOST = frozenset({T_SAMPLE, T_PONG, T_ACK, T_NAK})

# SAMPLE.flags bits
FLAG_ENABLED = 0x01           # output stage enabled, DAC follows COMMAND
FLAG_SUPPLY_OK = 0x02         # 12 V rail above threshold (with hysteresis)
FLAG_WATCHDOG_TRIPPED = 0x04  # command watchdog fired (latched until next ENABLE)
FLAG_SATURATED = 0x08         # last COMMAND was clamped to the DAC range
FLAG_WDT_RESET = 0x10         # last MCU reset was by the AVR hardware watchdog (sticky)
FLAG_RX_ERROR = 0x20          # device dropped >= 1 bad host frame since the previous SAMPLE
FLAG_DAC_FAULT = 0x40         # DAC writes failed: amplifier disabled (latched until next ENABLE)

# NAK codes
NAK_UNKNOWN_TYPE = 1   # type not handled by the device (e.g. a device->host type)
NAK_BAD_LENGTH = 2     # reserved: length errors are normally caught by the framing
NAK_BAD_VALUE = 3      # CONFIGURE value out of range
NAK_NOT_ALLOWED = 4    # CONFIGURE while enabled
NAK_SUPPLY_LOW = 5     # ENABLE refused: 12 V supply low
NAK_DAC_FAULT = 6      # ENABLE refused: the DAC's last write failed

# Output scaling (see docs/serial-protocol.md, "Analog output")
VOUT_LIMIT_MV = 10000         # +-10 V amplifier command
DAC_BITS = 12
DAC_MAX_CODE = (1 << DAC_BITS) - 1   # 4095
DAC_ZERO_CODE = 1 << (DAC_BITS - 1)  # 2048 -> 0 V
DAC_MV_PER_LSB = 20000.0 / 4096.0    # 4.8828125 mV: v = (code - 2048) * 20 V / 4096

# Configuration limits and defaults
RATE_MIN_HZ = 50
RATE_MAX_HZ = 2000
WATCHDOG_MIN_MS = 1
WATCHDOG_MAX_MS = 5000
DEFAULT_RATE_HZ = 1000
DEFAULT_WATCHDOG_MS = 50
DEFAULT_CPR1 = 8192  # shoulder: 2048 cpr x4 (seed 001)
DEFAULT_CPR2 = 4096  # elbow: 1024 cpr x4 (seed 001)

FIRMWARE_VERSION = (0, 1, 0)


# --------------------------------------------------------------------------------------
# CRC-16/CCITT-FALSE
# --------------------------------------------------------------------------------------
def _make_table() -> List[int]:
    table = []
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        table.append(c & 0xFFFF)
    return table


CRC_TABLE = tuple(_make_table())
CRC_INIT = 0xFFFF
CRC_CHECK = 0x29B1  # crc16(b"123456789")


def crc16_table(data: Union[bytes, bytearray, memoryview], crc: int = CRC_INIT) -> int:
    """Table-driven reference implementation (the C code uses the equivalent shift form)."""
    t = CRC_TABLE
    for b in bytes(data):
        crc = ((crc << 8) & 0xFF00) ^ t[(crc >> 8) ^ b]
    return crc


def crc16(data: Union[bytes, bytearray, memoryview], crc: int = CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE.  binascii.crc_hqx is the same polynomial, unreflected, in C."""
    return binascii.crc_hqx(data, crc)


# --------------------------------------------------------------------------------------
# Messages
# --------------------------------------------------------------------------------------
class Message:
    TYPE: ClassVar[int]
    FMT: ClassVar[struct.Struct]

    def pack_payload(self) -> bytes:
        return self.FMT.pack(*self._fields())

    def _fields(self) -> tuple:
        return tuple(getattr(self, f.name) for f in dataclasses.fields(self))  # type: ignore[arg-type]

    @classmethod
    def unpack_payload(cls, payload: Union[bytes, memoryview]) -> "Message":
        return cls(*cls.FMT.unpack(payload))  # type: ignore[call-arg]

    def encode(self, seq: int) -> bytes:
        return encode_frame(self.TYPE, seq, self.pack_payload())


@dataclass(frozen=True)
class Ping(Message):
    """Host -> device.  The device answers with PONG echoing ``nonce``."""
    TYPE: ClassVar[int] = T_PING
    FMT: ClassVar[struct.Struct] = struct.Struct("<H")
    nonce: int = 0


@dataclass(frozen=True)
class Command(Message):
    """Host -> device.  Amplifier command in millivolts (clamped to the DAC range)."""
    TYPE: ClassVar[int] = T_COMMAND
    FMT: ClassVar[struct.Struct] = struct.Struct("<h")
    millivolts: int = 0


@dataclass(frozen=True)
class Enable(Message):
    TYPE: ClassVar[int] = T_ENABLE
    FMT: ClassVar[struct.Struct] = struct.Struct("<")


@dataclass(frozen=True)
class Disable(Message):
    TYPE: ClassVar[int] = T_DISABLE
    FMT: ClassVar[struct.Struct] = struct.Struct("<")


@dataclass(frozen=True)
class Configure(Message):
    TYPE: ClassVar[int] = T_CONFIGURE
    FMT: ClassVar[struct.Struct] = struct.Struct("<HHII")
    sample_rate_hz: int = DEFAULT_RATE_HZ
    watchdog_ms: int = DEFAULT_WATCHDOG_MS
    cpr1: int = DEFAULT_CPR1
    cpr2: int = DEFAULT_CPR2


@dataclass(frozen=True)
class Sample(Message):
    """Device -> host, one per sample period."""
    TYPE: ClassVar[int] = T_SAMPLE
    FMT: ClassVar[struct.Struct] = struct.Struct("<iiIBBh")
    count1: int = 0      # shoulder encoder, raw x4 counts (signed 32 bit)
    count2: int = 0      # elbow encoder
    t_us: int = 0        # device timestamp, microseconds, wraps at 2**32
    flags: int = 0       # FLAG_*
    cmd_seq: int = 0     # SEQ of the last COMMAND applied
    out_mv: int = 0      # output actually applied (after clamp/watchdog/disable/DAC fault), mV

    @property
    def enabled(self) -> bool:
        return bool(self.flags & FLAG_ENABLED)

    @property
    def supply_ok(self) -> bool:
        return bool(self.flags & FLAG_SUPPLY_OK)

    @property
    def watchdog_tripped(self) -> bool:
        return bool(self.flags & FLAG_WATCHDOG_TRIPPED)

    @property
    def saturated(self) -> bool:
        return bool(self.flags & FLAG_SATURATED)

    @property
    def dac_fault(self) -> bool:
        return bool(self.flags & FLAG_DAC_FAULT)


@dataclass(frozen=True)
class Pong(Message):
    """Device -> host answer to PING: versions and the configuration in effect."""
    TYPE: ClassVar[int] = T_PONG
    FMT: ClassVar[struct.Struct] = struct.Struct("<BBBBHHIIHH")
    protocol_version: int = PROTOCOL_VERSION
    fw_major: int = FIRMWARE_VERSION[0]
    fw_minor: int = FIRMWARE_VERSION[1]
    fw_patch: int = FIRMWARE_VERSION[2]
    sample_rate_hz: int = DEFAULT_RATE_HZ
    watchdog_ms: int = DEFAULT_WATCHDOG_MS
    cpr1: int = DEFAULT_CPR1
    cpr2: int = DEFAULT_CPR2
    nonce: int = 0
    rx_errors: int = 0  # bad host frames dropped by the device (saturating u16)


@dataclass(frozen=True)
class Ack(Message):
    """Device -> host: ENABLE / DISABLE / CONFIGURE accepted."""
    TYPE: ClassVar[int] = T_ACK
    FMT: ClassVar[struct.Struct] = struct.Struct("<BB")
    acked_type: int = 0
    acked_seq: int = 0


@dataclass(frozen=True)
class Nak(Message):
    """Device -> host: a well-formed frame was refused (``code`` is NAK_*)."""
    TYPE: ClassVar[int] = T_NAK
    FMT: ClassVar[struct.Struct] = struct.Struct("<BBB")
    rejected_type: int = 0
    rejected_seq: int = 0
    code: int = 0


MESSAGE_TYPES: Dict[int, Type[Message]] = {
    m.TYPE: m for m in (Ping, Command, Enable, Disable, Configure, Sample, Pong, Ack, Nak)
}
PAYLOAD_SIZE: Dict[int, int] = {t: m.FMT.size for t, m in MESSAGE_TYPES.items()}
FRAME_SIZE: Dict[int, int] = {t: OVERHEAD + n for t, n in PAYLOAD_SIZE.items()}
TYPE_NAMES: Dict[int, str] = {t: m.__name__.upper() for t, m in MESSAGE_TYPES.items()}


# --------------------------------------------------------------------------------------
# Encoding
# --------------------------------------------------------------------------------------
def encode_frame(msg_type: int, seq: int, payload: bytes = b"") -> bytes:
    """Frame an arbitrary payload (also used by tests to build unknown/bad frames)."""
    n = len(payload)
    if n > MAX_PAYLOAD:
        raise ValueError(f"payload of {n} bytes exceeds MAX_PAYLOAD={MAX_PAYLOAD}")
    body = bytes((n, msg_type & 0xFF, seq & 0xFF)) + payload
    return SYNC + body + struct.pack("<H", binascii.crc_hqx(body, CRC_INIT))


def encode(msg: Message, seq: int) -> bytes:
    return encode_frame(msg.TYPE, seq, msg.pack_payload())


_SAMPLE_HDR = bytes((SYNC0, SYNC1, PAYLOAD_SIZE[T_SAMPLE], T_SAMPLE))
_SAMPLE_FMT = Sample.FMT


def encode_sample(seq: int, count1: int, count2: int, t_us: int, flags: int,
                  cmd_seq: int, out_mv: int = 0) -> bytes:
    """Fast path for the emulator's hot loop (no dataclass allocation)."""
    body = bytes((PAYLOAD_SIZE[T_SAMPLE], T_SAMPLE, seq & 0xFF)) + _SAMPLE_FMT.pack(
        count1, count2, t_us & 0xFFFFFFFF, flags, cmd_seq & 0xFF, out_mv)
    return SYNC + body + struct.pack("<H", binascii.crc_hqx(body, CRC_INIT))


def encode_command(seq: int, millivolts: int) -> bytes:
    """Fast path for the driver's hot loop.  ``millivolts`` is clamped to int16."""
    mv = max(-32768, min(32767, int(millivolts)))
    body = bytes((2, T_COMMAND, seq & 0xFF)) + struct.pack("<h", mv)
    return SYNC + body + struct.pack("<H", binascii.crc_hqx(body, CRC_INIT))


def encode_ping(seq: int, nonce: int = 0) -> bytes:
    return encode(Ping(nonce), seq)


def encode_enable(seq: int) -> bytes:
    return encode(Enable(), seq)


def encode_disable(seq: int) -> bytes:
    return encode(Disable(), seq)


def encode_configure(seq: int, sample_rate_hz: int = DEFAULT_RATE_HZ,
                     watchdog_ms: int = DEFAULT_WATCHDOG_MS, cpr1: int = DEFAULT_CPR1,
                     cpr2: int = DEFAULT_CPR2) -> bytes:
    return encode(Configure(sample_rate_hz, watchdog_ms, cpr1, cpr2), seq)


def encode_pong(seq: int, **fields) -> bytes:
    return encode(Pong(**fields), seq)


def encode_ack(seq: int, acked_type: int, acked_seq: int) -> bytes:
    return encode(Ack(acked_type, acked_seq), seq)


def encode_nak(seq: int, rejected_type: int, rejected_seq: int, code: int) -> bytes:
    return encode(Nak(rejected_type, rejected_seq, code), seq)


class SeqCounter:
    """The sender's 8-bit sequence number: one counter per direction, +1 per frame."""

    __slots__ = ("value",)

    def __init__(self, start: int = 0) -> None:
        self.value = start & 0xFF

    def next(self) -> int:
        v = self.value
        self.value = (v + 1) & 0xFF
        return v


# --------------------------------------------------------------------------------------
# Decoding
# --------------------------------------------------------------------------------------
class Frame(NamedTuple):
    type: int
    seq: int
    msg: Message


def validate_configure(cfg: Configure) -> bool:
    """The device's acceptance rule for CONFIGURE (NAK_BAD_VALUE otherwise)."""
    r = cfg.sample_rate_hz
    return (RATE_MIN_HZ <= r <= RATE_MAX_HZ and 1_000_000 % r == 0
            and WATCHDOG_MIN_MS <= cfg.watchdog_ms <= WATCHDOG_MAX_MS
            and cfg.cpr1 > 0 and cfg.cpr2 > 0)


ERROR_REASONS = ("crc", "length", "unknown_type", "truncated")


class FrameDecoder:
    """Incremental decoder: ``feed(bytes) -> list[Frame]``.

    Resynchronisation rule (docs/serial-protocol.md): a candidate frame starts at every
    0xA5 0x5A pair.  A candidate is accepted only if LEN <= MAX_PAYLOAD and the CRC
    matches; on any failure exactly one byte (the 0xA5) is discarded and the search
    restarts from the next byte, so a good frame hidden inside a bad candidate is
    never lost.  Bytes skipped while hunting for a sync pair are counted in
    ``skipped_bytes``; rejected candidates are counted once each in ``errors``:

    * ``length``       LEN > MAX_PAYLOAD, or CRC ok but LEN wrong for the type
    * ``unknown_type`` CRC ok but TYPE not in ``accept``
    * ``crc``          CRC mismatch
    * ``truncated``    CRC mismatch and another sync pair starts inside the candidate
                       (a frame cut short by the next one), or an incomplete frame
                       given up at ``flush()``

    A candidate whose LEN points past the bytes received so far holds back the frames
    behind it until enough bytes arrive to check its CRC (at most MAX_FRAME bytes, 0.4 ms
    at 1 Mbit/s on a streaming link) or until ``flush()`` is called on an idle line.

    Sequence tracking over accepted frames: ``seq_gaps`` (events), ``seq_lost``
    (frames missing, assuming < 128 lost in a row), ``seq_repeats`` (same or older SEQ:
    replay / reorder).
    """

    def __init__(self, accept: Optional[Iterable[int]] = None) -> None:
        self.accept = frozenset(accept) if accept is not None else frozenset(MESSAGE_TYPES)
        self._buf = bytearray()
        self.errors: Dict[str, int] = {r: 0 for r in ERROR_REASONS}
        self.skipped_bytes = 0
        self.frames_ok = 0
        self.bytes_in = 0
        self.last_seq: Optional[int] = None
        self.seq_gaps = 0
        self.seq_lost = 0
        self.seq_repeats = 0

    @property
    def bad_frames(self) -> int:
        return sum(self.errors.values())

    def reset(self) -> None:
        """Forget buffered bytes and the sequence history (counters are kept)."""
        self._buf.clear()
        self.last_seq = None

    def flush(self) -> List[Frame]:
        """End of stream / idle line: give up on the incomplete candidate at the head of
        the buffer (counted as ``truncated``), rescan what follows it and return any
        complete frames that were hidden behind it.  Leaves the buffer empty."""
        out: List[Frame] = []
        buf = self._buf
        while buf:
            if buf[0] == SYNC0:
                self.errors["truncated"] += 1
            else:  # not reached: feed() never leaves a non-sync byte at the head
                self.skipped_bytes += 1
            del buf[:1]
            out += self.feed(b"")
        return out

    def _track_seq(self, seq: int) -> None:
        last = self.last_seq
        if last is not None:
            d = (seq - last - 1) & 0xFF
            if d:
                if d < 128:
                    self.seq_gaps += 1
                    self.seq_lost += d
                else:
                    self.seq_repeats += 1
        self.last_seq = seq

    def feed(self, data: Union[bytes, bytearray, memoryview]) -> List[Frame]:
        buf = self._buf
        buf += data
        self.bytes_in += len(data)
        out: List[Frame] = []
        errors = self.errors
        accept = self.accept
        crc_hqx = binascii.crc_hqx
        pos = 0
        n = len(buf)
        mv = memoryview(buf)
        try:
            while True:
                i = buf.find(SYNC, pos)
                if i < 0:
                    # keep a trailing 0xA5: it may be the start of the next sync pair
                    keep = n - 1 if n > pos and buf[n - 1] == SYNC0 else n
                    self.skipped_bytes += keep - pos
                    pos = keep
                    break
                self.skipped_bytes += i - pos
                pos = i
                if n - i < 3:
                    break
                ln = buf[i + 2]
                if ln > MAX_PAYLOAD:
                    errors["length"] += 1
                    pos = i + 1
                    continue
                end = i + OVERHEAD + ln
                if end > n:
                    break  # wait for more bytes
                crc_rx = buf[end - 2] | (buf[end - 1] << 8)
                if crc_hqx(mv[i + 2:end - 2], CRC_INIT) != crc_rx:
                    if buf.find(SYNC, i + 2, end) >= 0:
                        errors["truncated"] += 1
                    else:
                        errors["crc"] += 1
                    pos = i + 1
                    continue
                t = buf[i + 3]
                cls = MESSAGE_TYPES.get(t)
                if cls is None or t not in accept:
                    errors["unknown_type"] += 1
                    pos = end
                    continue
                if ln != PAYLOAD_SIZE[t]:
                    errors["length"] += 1
                    pos = end
                    continue
                seq = buf[i + 4]
                msg = cls(*cls.FMT.unpack_from(buf, i + 5))  # type: ignore[call-arg]
                self._track_seq(seq)
                self.frames_ok += 1
                out.append(Frame(t, seq, msg))
                pos = end
        finally:
            mv.release()
        if pos:
            del buf[:pos]
        return out


def decode_one(frame: bytes) -> Frame:
    """Decode exactly one complete frame or raise ValueError (tests, tools)."""
    d = FrameDecoder()
    frames = d.feed(frame)
    frames += d.flush()
    if len(frames) != 1 or d.bad_frames or d.skipped_bytes:
        raise ValueError(f"not exactly one valid frame: errors={d.errors} "
                         f"skipped={d.skipped_bytes} frames={len(frames)}")
    return frames[0]


# --------------------------------------------------------------------------------------
# Unit scaling (pure functions called by the driver node and the emulator)
# --------------------------------------------------------------------------------------
TWO_PI = 2.0 * math.pi


def counts_to_rad(counts: int, counts_per_rev: int, sign: int = 1,
                  offset_rad: float = 0.0) -> float:
    """Encoder counts (already x4-decoded: ``counts_per_rev`` = 4 * lines) to radians.

    ``sign`` (+1/-1) maps the encoder direction onto the model's positive direction;
    ``offset_rad`` is the angle at count 0 (e.g. -pi/2 for q1 when the arm is zeroed
    hanging down, seed 001 start-up procedure).
    """
    return sign * TWO_PI * counts / counts_per_rev + offset_rad


def rad_to_counts(angle_rad: float, counts_per_rev: int, sign: int = 1,
                  offset_rad: float = 0.0) -> int:
    """Inverse of counts_to_rad, to the nearest count (emulator side; the rule of
    pendubot_model.encoder)."""
    # imported here: the codec imports alone (firmware/test/gen_vectors.py)
    from pendubot_model.encoder import encoder_count
    return encoder_count(sign * (angle_rad - offset_rad), counts_per_rev)


def wrap_count_delta(new: int, old: int) -> int:
    """Signed difference of two int32 counter readings, robust to 32-bit wrap."""
    d = (new - old) & 0xFFFFFFFF
    return d - (1 << 32) if d & 0x80000000 else d


def volts_to_mv(volts: float, limit_v: float = VOUT_LIMIT_MV / 1000.0) -> int:
    """Volts to the COMMAND field (int16 mV), clamped to +-limit_v; NaN -> 0."""
    if volts != volts:  # NaN
        return 0
    v = max(-limit_v, min(limit_v, volts))
    return int(round(v * 1000.0))


def mv_to_volts(mv: int) -> float:
    return mv / 1000.0


def torque_to_volts(u: float, kt: float, ka: float, limit_v: float = 10.0) -> float:
    """Shoulder torque u [N*m] to amplifier command v = u / (kt * ka) [V], clamped.

    kt [N*m/A] motor torque constant, ka [A/V] amplifier transconductance
    (seed 001: kt = 0.141, ka = 1.25; seed 000: kt = 0.4006, ka = 1.2).
    """
    if u != u:
        return 0.0
    v = u / (kt * ka)
    return max(-limit_v, min(limit_v, v))


def volts_to_torque(v: float, kt: float, ka: float) -> float:
    return v * kt * ka


def mv_to_dac(mv: int) -> tuple:
    """COMMAND millivolts -> (MCP4725 code, saturated); the firmware's exact integer rule.

    The DAC (Vref = 5 V) drives a bipolar stage v = 4 * (Vdac - 2.5 V), so
    code = 2048 + mv * 4096 / 20000 = 2048 + mv * 128 / 625, rounded half away from zero,
    then clamped to 0..4095.  ``saturated`` means the request was outside +-10 V
    (|mv| > VOUT_LIMIT_MV); +10.000 V itself maps to code 4095 = +9.995 V (1 LSB short).
    """
    mv = int(mv)
    num = mv * 128
    q = (num + 312) // 625 if num >= 0 else -((-num + 312) // 625)
    code = min(DAC_MAX_CODE, max(0, DAC_ZERO_CODE + q))
    return code, (mv > VOUT_LIMIT_MV or mv < -VOUT_LIMIT_MV)


def dac_to_mv(code: int) -> float:
    """MCP4725 code -> amplifier command in mV (exact, not rounded)."""
    return (code - DAC_ZERO_CODE) * DAC_MV_PER_LSB


def dac_to_mv_int(code: int) -> int:
    """As the firmware reports it in SAMPLE.out_mv: round((code-2048)*625/128)."""
    num = (code - DAC_ZERO_CODE) * 625
    return (num + 64) // 128 if num >= 0 else -((-num + 64) // 128)


# --------------------------------------------------------------------------------------
# Line budget
# --------------------------------------------------------------------------------------
BITS_PER_BYTE = 10  # 8N1


def line_load(rate_hz: float, baud: int, frame_bytes: int = FRAME_SIZE[T_SAMPLE]) -> float:
    """Fraction of one direction's capacity used by ``frame_bytes`` at ``rate_hz``."""
    return rate_hz * frame_bytes * BITS_PER_BYTE / baud


def max_rate_hz(baud: int, frame_bytes: int = FRAME_SIZE[T_SAMPLE],
                budget: float = 1.0) -> float:
    return budget * baud / (frame_bytes * BITS_PER_BYTE)
