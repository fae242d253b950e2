"""The emulated board for tests: the firmware image on simavr (firmware/emu), its arm the
pendubot_sim.emulated_board process. Needs gcc-avr and simavr (tools/ci-deps.sh); where
either is missing, ``needs_emulator`` skips the test and says which."""
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

FIRMWARE = Path(__file__).resolve().parents[1] / 'firmware'


def missing():
    """Why the emulated board cannot be built here, or None."""
    if shutil.which('avr-gcc') is None:
        return 'avr-gcc not installed (gcc-avr avr-libc binutils-avr; tools/ci-deps.sh)'
    if not Path('/usr/include/simavr/sim_avr.h').is_file():
        return 'simavr not installed (simavr libsimavr-dev libsimavrparts1; tools/ci-deps.sh)'
    return None


needs_emulator = pytest.mark.skipif(missing() is not None, reason=str(missing()))


def build(build_dir):
    """make -C firmware emu into build_dir (the harness and the image)."""
    out = subprocess.run(['make', '-C', str(FIRMWARE), f'BUILD={build_dir}', 'emu'],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    return Path(build_dir)


class Board:
    """An emulated_board process; its stdout lines (AMP, ISR, STATUS) are collected."""

    def __init__(self, build_dir, link, *args):
        self.link = str(link)
        self.lines = []
        self._q = queue.Queue()
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'pendubot_sim.emulated_board', '--build', str(build_dir),
             '--firmware', str(FIRMWARE), '--link', self.link, *args],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        threading.Thread(target=self._pump, daemon=True).start()
        deadline = time.monotonic() + 30
        while not os.path.exists(self.link):
            assert self.proc.poll() is None and time.monotonic() < deadline, self.stderr()
            time.sleep(0.02)

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip('\n'))

    def kind(self, prefix):
        return [ln[len(prefix) + 1:] for ln in list(self.lines) if ln.startswith(prefix + ' ')]

    def amp(self):
        """[(emulated t, on)] of the amplifier enable pin."""
        return [(float(t), v == '1') for t, v in (ln.split() for ln in self.kind('AMP'))]

    def stderr(self):
        if self.proc.poll() is None:
            return '(running)'
        return self.proc.stderr.read()[-2000:]

    def stop(self):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        assert not os.path.islink(self.link) or os.path.exists(self.link)
