"""The emulated board: the real firmware image on simavr's ATmega2560, with the shield and
the arm around it (docs/firmware-emulator.md). A plain process, not a ROS node.

    emulated_board [--plant block1996_energy] [--link /tmp/pendubot-emu] [--sag-at 2]

It builds and starts ``firmware/build/pendubot_emu`` (``make -C firmware emu``: the C
harness over libsimavr, running ``build/pendubot.elf``) and is its arm: the harness asks for
the encoder counts whenever the HCTL-2032s latch and says when the amplifier's input (the
MCP4725's code, the enable pin) changes; this process integrates pendubot_model's equations
of motion between those instants, on the emulated clock, so there is one model of the
physics. Prints ``PTY <path>`` (and ``LINK <path>``) like virtual_arduino; the driver opens
that pty as it opens /dev/ttyACM0.

Other lines on stdout: ``AMP <t> <0|1>`` when the amplifier enable pin changes (t: emulated
seconds since power-up), ``RESET <t>`` when the MCU is reset (by its watchdog), ``ISR
{json}`` once a second (the sample interrupt's cycles as the emulator counts them; how far
the emulated clock is, and was at most, behind the wall clock: behind, it runs flat out
until it has caught up; the bytes on the UART each way), ``STATUS {json}`` at
--status-rate.

Fault injection, in emulated seconds after power-up: --sag-at T --sag-for D (the 12 V supply
at --sag-volts), --dac-nak-at / --dac-nak-for (the MCP4725 acknowledges nothing),
--dac-hang-at / --dac-hang-for (it holds the bus: no transfer completes), --timer-stop-at
(the sample timer's interrupt is switched off: the AVR watchdog resets the MCU); SIGUSR2
toggles the sag.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional, Sequence, Tuple

from pendubot_common.realtime import freeze_startup_objects
from pendubot_driver import protocol as P
from pendubot_model.encoder import encoder_count
from pendubot_sim.virtual_arduino import add_arm_args, arm_of

F_CPU = 16_000_000
MAX_STEP = 1e-3   # the integrator's longest step between two events, s


class Arm:
    """The plant behind the amplifier: ZOH of the torque between the instants it changes."""

    def __init__(self, plant, kt: float, ka: float, cpr: Sequence[int], sign: Sequence[int],
                 x0: Sequence[float]) -> None:
        from pendubot_model import Integrator
        self.plant = plant
        self.integ = Integrator(plant)
        self.gain = float(kt) * float(ka) / plant.input_gain   # native units per volt
        self.cpr = (int(cpr[0]), int(cpr[1]))
        self.sign = (int(sign[0]), int(sign[1]))
        self.x = tuple(float(v) for v in x0)
        self.t = 0.0
        self.code, self.on = P.DAC_ZERO_CODE, False

    @property
    def volts(self) -> float:
        return P.dac_to_mv(self.code) / 1000.0 if self.on else 0.0

    def advance(self, t: float) -> None:
        dt = t - self.t
        if dt <= 0:
            return
        n = max(1, math.ceil(dt / MAX_STEP))
        u = self.volts * self.gain
        for _ in range(n):
            self.x = self.integ.step(self.x, u, dt / n)
        self.t = t

    def set_input(self, t: float, code: int, on: bool) -> None:
        self.advance(t)
        self.code, self.on = int(code), bool(on)

    def counts(self, t: float) -> Tuple[int, int]:
        self.advance(t)
        return (encoder_count(self.sign[0] * self.x[0], self.cpr[0]),
                encoder_count(self.sign[1] * self.x[1], self.cpr[1]))


def window(at: float, length: float, t: float) -> bool:
    return at >= 0 and at <= t < at + length


def firmware_dir(given: Optional[str]) -> Path:
    """The firmware folder: --firmware, $PENDUBOT_FIRMWARE, or firmware/ in the checkout
    this package or the current directory is in."""
    for c in (given, os.environ.get('PENDUBOT_FIRMWARE')):
        if c:
            return Path(c)
    for start in (Path(__file__).resolve(), Path.cwd().resolve()):
        for d in (start, *start.parents):
            if (d / 'firmware' / 'emu' / 'board_emu.c').is_file():
                return d / 'firmware'
    raise SystemExit('emulated_board: no firmware/ folder found: give --firmware DIR '
                     '(or set PENDUBOT_FIRMWARE)')


def build(fw: Path, build_dir: Optional[str]) -> Tuple[Path, Path]:
    """``make -C firmware emu``: the harness and the image (up to date in well under 1 s)."""
    out = Path(build_dir) if build_dir else fw / 'build'
    try:
        r = subprocess.run(['make', '-s', '-C', str(fw), 'emu', f'BUILD={out.resolve()}'],
                           capture_output=True, text=True)
    except FileNotFoundError:
        raise SystemExit('emulated_board: make is not installed') from None
    if r.returncode != 0:
        raise SystemExit('emulated_board: make -C firmware emu failed (needs gcc-avr, '
                         'avr-libc, simavr, libsimavr-dev):\n' + r.stdout + r.stderr)
    return out / 'pendubot_emu', out / 'pendubot.elf'


def parse_args(argv):
    ap = argparse.ArgumentParser(prog='emulated_board', description=__doc__.splitlines()[0])
    add_arm_args(ap)
    ap.add_argument('--supply', type=float, default=12.0, help='12 V rail, V')
    ap.add_argument('--sag-at', type=float, default=-1.0)
    ap.add_argument('--sag-for', type=float, default=1.0)
    ap.add_argument('--sag-volts', type=float, default=9.0)
    ap.add_argument('--dac-nak-at', type=float, default=-1.0)
    ap.add_argument('--dac-nak-for', type=float, default=1.0)
    ap.add_argument('--dac-hang-at', type=float, default=-1.0)
    ap.add_argument('--dac-hang-for', type=float, default=1.0)
    ap.add_argument('--timer-stop-at', type=float, default=-1.0,
                    help='switch the sample timer\'s interrupt off at this time (a dead timer: '
                         'the AVR watchdog resets the MCU)')
    ap.add_argument('--status-rate', type=float, default=0.0, help='STATUS lines per emulated s')
    ap.add_argument('--no-pace', action='store_true',
                    help='run the emulated clock as fast as it goes (not held to the wall clock)')
    ap.add_argument('--priority', type=int, default=80,
                    help='SCHED_FIFO priority of this process and the emulator, where permitted '
                         '(they stand for the hardware, as virtual_arduino does); 0 = normal')
    ap.add_argument('--firmware', default=None, help='the firmware folder (default: found)')
    ap.add_argument('--build', default=None, help='build folder (default: firmware/build)')
    a = ap.parse_args(argv)
    for name in ('supply', 'sag_volts'):
        v = getattr(a, name)
        if not 0.0 <= v <= 20.0:   # the divider puts 5 V (the ADC's reference) at 20 V
            ap.error(f'--{name.replace("_", "-")} {v}: want 0..20 V')
    return a


def main(args=None) -> int:
    a = parse_args(sys.argv[1:] if args is None else args)
    arm = Arm(*arm_of(a), a.joint_sign, a.initial_state)
    emu, elf = build(firmware_dir(a.firmware), a.build)
    if a.priority > 0:   # before the emulator starts: it inherits the policy
        from pendubot_common.realtime import enter
        why, _ = enter(a.priority)
        if why is not None:
            print(f'emulated_board: priority {a.priority}: {why}; normal scheduling',
                  file=sys.stderr, flush=True)
    freeze_startup_objects()
    cmd = [str(emu), '--elf', str(elf), *(['--link', a.link] if a.link else []),
           *(['--no-pace'] if a.no_pace else [])]
    board = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, bufsize=0)
    rd, wr = board.stdout, board.stdin

    def say(line: str) -> None:
        sys.stdout.write(line + '\n')
        sys.stdout.flush()

    flags = {'stop': False, 'sag': False}
    signal.signal(signal.SIGTERM, lambda *_: flags.__setitem__('stop', True))
    signal.signal(signal.SIGINT, lambda *_: flags.__setitem__('stop', True))
    signal.signal(signal.SIGUSR2, lambda *_: flags.__setitem__('sag', not flags['sag']))
    wall0 = time.monotonic()
    next_status = 0.0
    amp = None
    try:
        while not flags['stop']:
            line = rd.readline()
            if not line:
                break
            kind, *f = line.split()
            if kind == b'Q':
                t = int(f[0]) / F_CPU
                c1, c2 = arm.counts(t)
                sag = flags['sag'] or window(a.sag_at, a.sag_for, t)
                mv = int(round(1000 * (a.sag_volts if sag else a.supply)))
                nak = int(window(a.dac_nak_at, a.dac_nak_for, t))
                hang = int(window(a.dac_hang_at, a.dac_hang_for, t))
                stop = int(0 <= a.timer_stop_at <= t)
                wr.write(b'C %d %d %d %d %d %d\n' % (c1, c2, mv, nak, hang, stop))
                if a.status_rate > 0 and t >= next_status:
                    next_status = t + 1.0 / a.status_rate
                    say('STATUS ' + json.dumps({
                        't': round(t, 6), 'wall': round(time.monotonic() - wall0, 4),
                        'amp': arm.on, 'code': arm.code, 'volts': round(arm.volts, 4),
                        'counts': [c1, c2], 'supply': mv / 1000, 'dac_nak': bool(nak),
                        'dac_hang': bool(hang), 'x': [round(v, 5) for v in arm.x]}))
            elif kind == b'U':
                t = int(f[0]) / F_CPU
                arm.set_input(t, int(f[1]), f[2] == b'1')
                if arm.on != amp:
                    amp = arm.on
                    say(f'AMP {t:.6f} {int(amp)}')
            elif kind == b'R':
                say(f'RESET {int(f[0]) / F_CPU:.6f}')
            elif kind == b'P':
                say(f'PTY {f[0].decode()}')
                if a.link:
                    say(f'LINK {a.link}')
            elif kind == b'I':
                n, worst, typical, worst_own, typical_own, lag_us, lag_max_us, tx, rx = (
                    int(v) for v in f)
                say('ISR ' + json.dumps({
                    't': round(arm.t, 3), 'wall': round(time.monotonic() - wall0, 3),
                    'isr_count': n, 'cycles_max': worst, 'cycles_median': typical,
                    'own_cycles_max': worst_own, 'own_cycles_median': typical_own,
                    'lag_ms': lag_us / 1000, 'lag_max_ms': lag_max_us / 1000,
                    'uart_tx_bytes': tx, 'uart_rx_bytes': rx}))
    except (BrokenPipeError, KeyboardInterrupt):
        pass
    finally:
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
        if board.poll() is None:
            board.terminate()
            try:
                board.wait(timeout=2)
            except subprocess.TimeoutExpired:
                board.kill()
                board.wait()
    return 0 if flags['stop'] or board.returncode in (0, -signal.SIGTERM) else 1


if __name__ == '__main__':
    sys.exit(main())
