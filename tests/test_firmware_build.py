"""The Arduino firmware cross-compiles for the ATmega2560 and fits, and its sample ISR's
worst-case cycle count fits the 0.8 ms period (seed 001's 1.25 kHz). CI installs gcc-avr
(tools/ci-deps.sh); where the toolchain is missing these tests say so and skip. The host
tests (codec vectors, the device logic with the hardware faked) run clean under ASan and
UBSan."""
import re
import shutil
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.process  # compiles / starts processes

FIRMWARE = Path(__file__).resolve().parents[1] / 'firmware'
needs_avr = pytest.mark.skipif(shutil.which('avr-gcc') is None, reason='avr-gcc not installed')


def make(tmp_path, target):
    out = subprocess.run(['make', '-C', str(FIRMWARE), f'BUILD={tmp_path}', target],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    print(out.stdout)
    return out.stdout


@needs_avr
def test_firmware_cross_compiles_and_fits(tmp_path):
    text = make(tmp_path, 'avr')
    m = re.search(r'flash (\d+) B .* RAM (\d+) B', text)
    assert m, text
    flash, ram = int(m.group(1)), int(m.group(2))
    assert 1000 < flash < 262144 and 0 < ram < 8192 - 1024  # leave room for the stack
    assert (tmp_path / 'pendubot.hex').stat().st_size > 0


@needs_avr
def test_sample_isr_fits_the_period(tmp_path):
    text = make(tmp_path, 'cycles')
    cycles = [int(c) for c in re.findall(r'(\d+)\s*cycles', text)]
    assert cycles, text
    assert max(cycles) < 0.8e-3 * 16e6 / 4  # under a quarter of the 800 us period at 16 MHz


@pytest.mark.skipif(shutil.which('gcc') is None, reason='gcc not installed')
def test_host_tests_under_sanitisers(tmp_path):
    text = make(tmp_path, 'host-test-san')
    assert text.count(' 0 failures') == 2, text


def test_clean_removes_only_what_the_build_made(tmp_path):
    """BUILD may be any folder (an absolute one here, as CI passes): ``make clean`` removes
    the build's own outputs, never another file in it."""
    if shutil.which('gcc') is None:
        pytest.skip('gcc not installed')
    make(tmp_path, 'host-test')
    assert (tmp_path / 'test_device').is_file()
    (tmp_path / 'notes.txt').write_text('mine')
    make(tmp_path, 'clean')
    assert [p.name for p in tmp_path.iterdir()] == ['notes.txt']
    assert (tmp_path / 'notes.txt').read_text() == 'mine'
