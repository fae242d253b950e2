"""Virtual Arduino: the pendubot I/O-module firmware (firmware/src/main.c) emulated on a
pseudo-terminal, with the pendubot model behind it.  A plain process, not a ROS node.

    virtual_arduino [--plant block1996_energy] [--link /tmp/pendubot-vdev] [--corrupt 0.01]

It prints ``PTY <slave path>`` (and ``LINK <path>``) on stdout, then serves the protocol of
docs/serial-protocol.md exactly as the firmware does: PING/PONG, CONFIGURE only while
disabled (NAK NOT_ALLOWED / BAD_VALUE), ENABLE (NAK SUPPLY_LOW when the supply sags) and
DISABLE with ACK, COMMAND applied only while enabled, the command watchdog (no COMMAND for
watchdog_ms while enabled -> 0 V, enable dropped, WATCHDOG_TRIPPED latched until the next
ENABLE), the supply monitor (3-sample debounce), the DAC health monitor (3 failed writes in a
row -> enable dropped, DAC_FAULT latched until the next ENABLE, ENABLE refused with NAK
DAC_FAULT while the last write failed), RX_ERROR / rx_errors, one SEQ counter for
everything it sends (samples it could not send still consume a SEQ), idle flush of the
receiver after 3 sample periods.

Physics: pendubot_model's RK4 at >= 1 kHz (an integer number of steps per sample period),
zero-order hold of the output, encoder counts (pendubot_model.encoder) at the plant's
counts_per_rev (after x4), the 12-bit DAC (mv_to_dac -> code -> volts), torque =
v * ka * kt N*m, converted to the plant's native unit with plant.input_gain.  Starts hanging
down at rest.

Test hooks:
  --corrupt P          flip a random bit pattern in each output byte with probability P
  --status-rate HZ     print ``STATUS {json}`` lines (what the device applies) on stdout
  SIGUSR1              unplug: close the pty (and remove --link) for --unplug-time s, then
                       reappear on a new pty at the same --link; with --replug-reset the
                       device comes back as after a power cycle (counts restart at 0 at
                       the current pose, t_us from 0, defaults, disabled)
  SIGUSR2              toggle supply sag (12 V below the trip threshold)
  --sag-at T --sag-for D   supply sag from T s after start for D s
  --dac-fail-at T --dac-fail-for D   the DAC acknowledges no write from T s after start
                       for D s (it keeps the last output it took)
  --unplug-at T        unplug once at T s after start
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import select
import signal
import sys
import time
import tty
from typing import List, Optional

from pendubot_driver import protocol as P
from pendubot_model.encoder import encoder_count

SUPPLY_DEBOUNCE = 3
RX_IDLE_FLUSH_TICKS = 3
MAX_CATCHUP_S = 0.02

DAC_FAULT_TICKS = 3


class Corrupter:
    """Flips bytes with probability p (geometric skipping: cheap at small p)."""

    def __init__(self, p: float, rng: random.Random) -> None:
        self.p = float(p)
        self.rng = rng
        self.flipped = 0
        self._skip = self._draw()

    def _draw(self) -> int:
        if self.p <= 0:
            return -1
        if self.p >= 1:
            return 0
        u = self.rng.random()
        return int(math.log(1.0 - u) / math.log(1.0 - self.p))

    def apply(self, data: bytes) -> bytes:
        if self._skip < 0:
            return data
        n = len(data)
        if self._skip >= n:
            self._skip -= n
            return data
        buf = bytearray(data)
        i = self._skip
        while i < n:
            buf[i] ^= self.rng.randint(1, 255)
            self.flipped += 1
            i += 1 + self._draw()
        self._skip = i - n
        return bytes(buf)


class Device:
    """Firmware state machine + plant.  ``tick()`` is one sample-timer interrupt."""

    def __init__(self, plant, kt: float, ka: float, cpr, sign, x0) -> None:
        from pendubot_model import Integrator

        self.plant = plant
        self.integ = Integrator(plant)
        self.kt, self.ka = float(kt), float(ka)
        self.enc_cpr = (int(cpr[0]), int(cpr[1]))
        self.enc_sign = (int(sign[0]), int(sign[1]))
        self.x = tuple(float(v) for v in x0)
        self.supply_sag = False
        self.dac_fail = False  # injected: the DAC acknowledges no write
        self.power_up()

    # -- "MCU reset": everything but the physics ---------------------------------------
    def power_up(self) -> None:
        self.cfg = P.Configure()
        self.enabled = False
        self.wd_tripped = False
        self.supply_ok = not self.supply_sag
        self.supply_count = 0
        self.saturated = False
        self.cmd_code = P.DAC_ZERO_CODE
        self.cmd_mv = 0
        self.cmd_seq = 0
        self.ticks_since_cmd = 0
        self.t_us = 0
        self.tx_seq = P.SeqCounter()
        self.decoder = P.FrameDecoder()  # accepts all: device->host types are NAKed
        self.rx_errors_reported = 0
        self.last_rx_tick = 0
        self.tick_n = 0
        self.out_mv = 0
        # the DAC health monitor; the start-up write of 0 V is the first write
        self.dac_last_ok = not self.dac_fail
        self.dac_fault = self.dac_fail
        self.dac_fail_run = DAC_FAULT_TICKS if self.dac_fail else 0
        self.dac_held = (P.DAC_ZERO_CODE, 0)      # (code, mV) the DAC acknowledged last
        self.dac_inflight = (P.DAC_ZERO_CODE, 0)  # the write of the last tick
        self.counts_zero = (self._raw_counts(0), self._raw_counts(1))
        self.commands = 0
        self._set_rate()

    def _set_rate(self) -> None:
        rate = self.cfg.sample_rate_hz
        self.period = 1.0 / rate
        self.period_us = 1_000_000 // rate
        self.wd_ticks = max(1, self.cfg.watchdog_ms * rate // 1000)
        self.substeps = max(1, math.ceil(1000.0 / rate))  # physics >= 1 kHz
        self.h = self.period / self.substeps

    def _raw_counts(self, j: int) -> int:
        return encoder_count(self.enc_sign[j] * self.x[j], self.enc_cpr[j])

    def counts(self):
        c1 = (self._raw_counts(0) - self.counts_zero[0])
        c2 = (self._raw_counts(1) - self.counts_zero[1])
        wrap = lambda c: ((c + (1 << 31)) & 0xFFFFFFFF) - (1 << 31)  # noqa: E731
        return wrap(c1), wrap(c2)

    def rx_errors(self) -> int:
        e = self.decoder.errors
        return min(0xFFFF, e["crc"] + e["length"] + e["unknown_type"] + e["truncated"])

    # -- host frames --------------------------------------------------------------------
    def receive(self, data: bytes) -> List[bytes]:
        out: List[bytes] = []
        if data:
            self.last_rx_tick = self.tick_n
            for fr in self.decoder.feed(data):
                out += self.handle(fr)
        return out

    def idle_flush(self) -> List[bytes]:
        out: List[bytes] = []
        if self.decoder._buf and self.tick_n - self.last_rx_tick >= RX_IDLE_FLUSH_TICKS:
            for fr in self.decoder.flush():
                out += self.handle(fr)
        return out

    def _send(self, msg) -> bytes:
        return msg.encode(self.tx_seq.next())

    def handle(self, fr) -> List[bytes]:
        t, seq, m = fr.type, fr.seq, fr.msg
        if t == P.T_COMMAND:
            code, sat = P.mv_to_dac(m.millivolts)
            self.cmd_seq = seq
            self.saturated = sat
            self.commands += 1
            if self.enabled:
                self.cmd_code = code
                self.cmd_mv = P.dac_to_mv_int(code)
                self.ticks_since_cmd = 0
            return []
        if t == P.T_ENABLE:
            if not self.supply_ok:
                return [self._send(P.Nak(t, seq, P.NAK_SUPPLY_LOW))]
            if self.dac_fail_run:
                return [self._send(P.Nak(t, seq, P.NAK_DAC_FAULT))]
            self.cmd_code, self.cmd_mv = P.DAC_ZERO_CODE, 0
            self.saturated = False
            self.wd_tripped = False
            self.dac_fault = False
            self.ticks_since_cmd = 0
            self.enabled = True
            return [self._send(P.Ack(t, seq))]
        if t == P.T_DISABLE:
            self.enabled = False
            self.cmd_code, self.cmd_mv = P.DAC_ZERO_CODE, 0
            return [self._send(P.Ack(t, seq))]
        if t == P.T_CONFIGURE:
            if self.enabled:
                return [self._send(P.Nak(t, seq, P.NAK_NOT_ALLOWED))]
            if not P.validate_configure(m):
                return [self._send(P.Nak(t, seq, P.NAK_BAD_VALUE))]
            self.cfg = m
            self._set_rate()
            return [self._send(P.Ack(t, seq))]
        if t == P.T_PING:
            c = self.cfg
            return [self._send(P.Pong(P.PROTOCOL_VERSION, *P.FIRMWARE_VERSION,
                                      c.sample_rate_hz, c.watchdog_ms, c.cpr1, c.cpr2,
                                      m.nonce, self.rx_errors()))]
        return [self._send(P.Nak(t, seq, P.NAK_UNKNOWN_TYPE))]

    # -- sample timer -------------------------------------------------------------------
    def tick(self) -> bytes:
        """One timer interrupt: latch counts, supply monitor, DAC health, watchdog, output,
        physics for one period (ZOH); returns the SAMPLE frame (its SEQ is consumed)."""
        c1, c2 = self.counts()
        low = self.supply_sag
        if self.supply_ok:
            self.supply_count = self.supply_count + 1 if low else 0
            if self.supply_count >= SUPPLY_DEBOUNCE:
                self.supply_ok, self.supply_count = False, 0
        else:
            self.supply_count = self.supply_count + 1 if not low else 0
            if self.supply_count >= SUPPLY_DEBOUNCE:
                self.supply_ok, self.supply_count = True, 0
        if self.dac_last_ok:
            self.dac_held = self.dac_inflight
            self.dac_fail_run = 0
        else:
            self.dac_fail_run = min(self.dac_fail_run + 1, DAC_FAULT_TICKS)
        if self.dac_fail_run >= DAC_FAULT_TICKS:
            self.dac_fault = True
        en = self.enabled
        if en:
            if not self.supply_ok or self.dac_fault:
                en = False
            else:
                self.ticks_since_cmd += 1
                if self.ticks_since_cmd > self.wd_ticks:
                    en = False
                    self.wd_tripped = True
            if not en:
                self.enabled = False
        code = self.cmd_code if en else P.DAC_ZERO_CODE
        mv = self.cmd_mv if en else 0
        # the firmware learns this write's outcome next tick: it reports it as applied
        # if the DAC took the last one, else what the DAC holds
        self.out_mv = mv if self.dac_last_ok or not en else self.dac_held[1]
        self.dac_inflight = (code, mv)
        self.dac_last_ok = not self.dac_fail
        if not self.dac_last_ok:
            code = self.dac_held[0] if en else P.DAC_ZERO_CODE
        self.t_us = (self.t_us + self.period_us) & 0xFFFFFFFF
        flags = ((P.FLAG_ENABLED if en else 0) | (P.FLAG_SUPPLY_OK if self.supply_ok else 0)
                 | (P.FLAG_WATCHDOG_TRIPPED if self.wd_tripped else 0)
                 | (P.FLAG_SATURATED if self.saturated else 0)
                 | (P.FLAG_DAC_FAULT if self.dac_fault else 0))
        e = self.rx_errors()
        if e != self.rx_errors_reported:
            flags |= P.FLAG_RX_ERROR
            self.rx_errors_reported = e
        frame = P.encode_sample(self.tx_seq.next(), c1, c2, self.t_us, flags, self.cmd_seq,
                                self.out_mv)
        # physics over the period with the output written this tick
        volts = P.dac_to_mv(code) / 1000.0
        u_native = volts * self.ka * self.kt / self.plant.input_gain
        for _ in range(self.substeps):
            self.x = self.integ.step(self.x, u_native, self.h)
        self.tick_n += 1
        return frame

    def skip_tick(self) -> None:
        """A period whose sample could not be sent (loop late): physics and SEQ advance."""
        self.tick()


class Port:
    """The pty: master side for the device, slave path for the host (optional symlink)."""

    def __init__(self, link: Optional[str]) -> None:
        self.link = link
        self.master = self.slave = -1
        self.path = ""

    def open(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.master)
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        if self.link:
            tmp = f"{self.link}.{os.getpid()}.tmp"
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)  # atomic: the host never sees a dangling link

    def close(self) -> None:
        if self.link:
            try:
                if os.path.islink(self.link) and os.readlink(self.link) == self.path:
                    os.unlink(self.link)
            except OSError:
                pass
        for fd in (self.master, self.slave):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self.slave = -1

    @property
    def is_open(self) -> bool:
        return self.master >= 0


def add_arm_args(ap) -> None:
    """The arm behind a board stand-in (this one and emulated_board), and its pty link."""
    ap.add_argument("--plant", default="block1996_energy", help="plant set behind the device")
    ap.add_argument("--link", default=None, help="symlink to the pty slave, e.g. /tmp/pendubot-vdev")
    ap.add_argument("--kt", type=float, default=None, help="motor N*m/A (default: from the plant)")
    ap.add_argument("--ka", type=float, default=None, help="amplifier A/V (default: from the plant)")
    ap.add_argument("--cpr", type=int, nargs=2, default=None,
                    help="encoder counts/rev after x4 (default: the plant's)")
    ap.add_argument("--joint-sign", type=int, nargs=2, default=[1, 1])
    ap.add_argument("--initial-state", type=float, nargs=4, default=[0.0, 0.0, 0.0, 0.0])


def arm_of(a):
    """(plant, kt, ka, counts_per_rev) for add_arm_args' arguments."""
    from pendubot_model import load_plant
    from pendubot_driver.link import SEED001_KA, SEED001_KT, gains_from_plant

    plant = load_plant(a.plant)
    kt, ka = gains_from_plant(plant, SEED001_KT, SEED001_KA)
    return (plant, kt if a.kt is None else a.kt, ka if a.ka is None else a.ka,
            a.cpr or plant.counts_per_rev)


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="virtual_arduino", description=__doc__.splitlines()[0])
    add_arm_args(ap)
    ap.add_argument("--corrupt", type=float, default=0.0, help="output byte corruption probability")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--status-rate", type=float, default=0.0, help="STATUS lines per second (0: off)")
    ap.add_argument("--unplug-time", type=float, default=1.0, help="s the device stays away after SIGUSR1")
    ap.add_argument("--unplug-at", type=float, default=-1.0)
    ap.add_argument("--replug-reset", action="store_true",
                    help="reappear as after a power cycle (counts restart at 0)")
    ap.add_argument("--sag-at", type=float, default=-1.0)
    ap.add_argument("--sag-for", type=float, default=1.0)
    ap.add_argument("--dac-fail-at", type=float, default=-1.0,
                    help="s after start from which the DAC acknowledges no write")
    ap.add_argument("--dac-fail-for", type=float, default=1.0)
    ap.add_argument("--exit-after", type=float, default=-1.0, help="exit after this many s")
    ap.add_argument("--priority", type=int, default=80,
                    help="SCHED_FIFO priority where permitted (it stands for the hardware, "
                         "whose timing no host load changes, as the sim does); 0 = normal")
    return ap.parse_args(argv)


def main(args=None) -> int:
    a = parse_args(sys.argv[1:] if args is None else args)
    if a.priority > 0:
        from pendubot_common.realtime import enter
        why, _ = enter(a.priority)
        if why is not None:
            print(f"virtual_arduino: priority {a.priority}: {why}; normal scheduling",
                  file=sys.stderr, flush=True)
    plant, kt, ka, cpr = arm_of(a)
    dev = Device(plant, kt, ka, cpr, a.joint_sign, a.initial_state)
    rng = random.Random(a.seed)
    from pendubot_common.realtime import freeze_startup_objects
    freeze_startup_objects()
    corrupt = Corrupter(a.corrupt, rng)
    port = Port(a.link)
    port.open()

    def say(line: str) -> None:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()

    say(f"PTY {port.path}")
    if a.link:
        say(f"LINK {a.link}")

    flags = {"unplug": False, "sag_toggle": False, "stop": False}
    signal.signal(signal.SIGUSR1, lambda *_: flags.__setitem__("unplug", True))
    signal.signal(signal.SIGUSR2, lambda *_: flags.__setitem__("sag_toggle", True))
    signal.signal(signal.SIGTERM, lambda *_: flags.__setitem__("stop", True))
    signal.signal(signal.SIGINT, lambda *_: flags.__setitem__("stop", True))

    t_start = time.monotonic()
    next_tick = t_start + dev.period
    next_status = t_start
    replug_at: Optional[float] = None
    unplugged_once = False
    stats = {"tx_dropped": 0, "late_ticks": 0, "unplugs": 0}
    pending = bytearray()  # bytes the pty did not take yet (kept small: like the TX ring)

    def write(data: bytes) -> None:
        nonlocal pending
        if not port.is_open:
            return
        data = corrupt.apply(data)
        if pending:
            if len(pending) + len(data) > 256:
                stats["tx_dropped"] += 1
                return
            pending += data
            data = b""
            buf = bytes(pending)
            pending = bytearray()
        else:
            buf = data
        try:
            n = os.write(port.master, buf)
        except BlockingIOError:
            n = 0
        except OSError:
            n = 0
        if n < len(buf):
            rest = buf[n:]
            if len(rest) > 256:
                stats["tx_dropped"] += 1
                rest = rest[:0]
            pending = bytearray(rest)

    def status(now: float) -> None:
        d = dev
        st = {"t": round(now - t_start, 4), "connected": port.is_open, "enabled": d.enabled,
              "out_mv": d.out_mv, "wd_tripped": d.wd_tripped, "supply_ok": d.supply_ok,
              "saturated": d.saturated, "dac_fault": d.dac_fault,
              "rate": d.cfg.sample_rate_hz,
              "watchdog_ms": d.cfg.watchdog_ms, "counts": list(d.counts()),
              "x": [round(v, 5) for v in d.x], "tx_seq": d.tx_seq.value,
              "cmd_seq": d.cmd_seq, "commands": d.commands, "rx_errors": d.rx_errors(),
              "corrupted_bytes": corrupt.flipped, **stats}
        say("STATUS " + json.dumps(st))

    try:
        while not flags["stop"]:
            now = time.monotonic()
            el = now - t_start
            if a.exit_after >= 0 and el >= a.exit_after:
                break
            if flags["sag_toggle"]:
                flags["sag_toggle"] = False
                dev.supply_sag = not dev.supply_sag
                say(f"SAG {int(dev.supply_sag)}")
            if a.sag_at >= 0:
                dev.supply_sag = a.sag_at <= el < a.sag_at + a.sag_for
            if a.dac_fail_at >= 0:
                dev.dac_fail = a.dac_fail_at <= el < a.dac_fail_at + a.dac_fail_for
            if (a.unplug_at >= 0 and not unplugged_once and el >= a.unplug_at):
                unplugged_once = True
                flags["unplug"] = True
            if flags["unplug"]:
                flags["unplug"] = False
                if port.is_open:
                    port.close()
                    pending = bytearray()
                    stats["unplugs"] += 1
                    replug_at = now + a.unplug_time
                    say("UNPLUGGED")
                    if a.replug_reset:
                        dev.enabled = False  # power is gone with the cable
            if replug_at is not None and now >= replug_at:
                replug_at = None
                if a.replug_reset:
                    dev.power_up()
                    next_tick = now + dev.period
                port.open()
                say(f"PTY {port.path}")
                say("REPLUGGED")
            # sample timer
            if now >= next_tick:
                due = int((now - next_tick) / dev.period) + 1
                if due > MAX_CATCHUP_S / dev.period:
                    # far behind (process stopped): physics continues, samples lost (SEQ gap)
                    lost = due - 1
                    for _ in range(lost):
                        dev.skip_tick()
                    stats["late_ticks"] += lost
                    due = 1
                    next_tick += lost * dev.period
                for _ in range(due):
                    # a few periods late (scheduling): send them all, as the real device
                    # would have sent them on time
                    frame = dev.tick()
                    if port.is_open:
                        write(frame)
                        for r in dev.idle_flush():
                            write(r)
                next_tick += due * dev.period
            if a.status_rate > 0 and now >= next_status:
                next_status = now + 1.0 / a.status_rate
                status(now)
            # wait for host bytes until the next tick
            timeout = max(0.0, next_tick - time.monotonic())
            if port.is_open:
                try:
                    r, _, _ = select.select([port.master], [], [], timeout)
                except (OSError, ValueError):
                    r = []
                if r:
                    try:
                        data = os.read(port.master, 4096)
                    except (BlockingIOError, InterruptedError):
                        data = b""
                    except OSError:
                        # EIO: no host has the slave open (only our own fd): fine
                        data = b""
                        time.sleep(min(timeout, 0.0005))
                    for reply in dev.receive(data):
                        write(reply)
                if pending:
                    write(b"")
            else:
                time.sleep(min(timeout, 0.001) if timeout > 0 else 0)
    finally:
        port.close()
        # stopped: a second SIGINT or SIGTERM (a terminal's Ctrl-C reaches this process and
        # its launcher, which sends its own) must not kill it while the interpreter exits,
        # which puts the default handlers back
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
    return 0


if __name__ == "__main__":
    sys.exit(main())
