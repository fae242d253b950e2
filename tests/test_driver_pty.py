"""The driver node against the virtual Arduino over a real pseudo-terminal (real processes).

No performance assertions: rates are checked in loose bands only.  The virtual device's
STATUS lines (what it applies: enabled, out_mv, watchdog flag) are the ground truth for
the output-side assertions.  The probe stands in for the supervisor: commands act only under
the enable it publishes (the driver's torque gate, require_enable on)."""
import os
import signal
import time
import uuid

import pytest

from _driver_common import Proc, Probe, device_time_base, exe, start_driver, start_virtual
from _emulated_common import build as build_emulator, needs_emulator

pytest.importorskip('serial')
pytest.importorskip('rclpy')


@pytest.fixture
def link():
    path = f'/tmp/pendubot-vdev-test-{uuid.uuid4().hex[:8]}'
    yield path
    if os.path.islink(path):
        os.unlink(path)


@pytest.fixture
def probe(ros_env):
    p = Probe()
    yield p
    p.close()


@pytest.fixture
def procs():
    started = []
    yield started
    for p in reversed(started):
        p.stop()


def _active(probe):
    return probe.diag['lifecycle_state'] == 'active' and probe.diag['enabled'] == 'True'


def _start_active(env, link, probe, procs, *va_args, **params):
    """The virtual Arduino and the driver (auto_activate), until the driver is active."""
    va = start_virtual(env, link, *va_args)
    procs.append(va)
    drv = start_driver(env, link, auto_activate=True, **params)
    procs.append(drv)
    assert probe.wait(lambda: probe.diag and _active(probe), 20), drv.log()
    assert probe.standin_matched(), probe.standin.log()
    return va, drv


def _diag_int(probe, key):
    return int(probe.diag[key])


def test_driver_streams_at_configured_rate(ros_env, link, probe, procs):
    va = start_virtual(ros_env, link)
    procs.append(va)
    drv = start_driver(ros_env, link, sample_rate=500, auto_activate=True)
    procs.append(drv)
    assert probe.wait(lambda: probe.diag and _active(probe), 20), drv.log()
    t0 = time.monotonic()
    time.sleep(2.0)
    n = probe.count_js(t0, t0 + 2.0)
    assert 0.6 * 1000 < n < 1.2 * 1000, f'{n} joint_states in 2 s at 500 Hz\n{drv.log()}'
    m = probe.last_js()
    assert list(m.name) == ['shoulder', 'elbow']
    assert abs(m.position[0]) < 0.01 and abs(m.position[1]) < 0.01   # hanging: zero
    assert len(m.velocity) == 0 and len(m.effort) == 2
    assert va.last_status()['rate'] == 500
    assert probe.diag['sample_rate_configured'] == '500'


def test_driver_survives_corruption(ros_env, link, probe, procs):
    va, drv = _start_active(ros_env, link, probe, procs, '--corrupt', '0.01', '--seed', '7')
    t0 = time.monotonic()
    time.sleep(3.0)
    n = probe.count_js(t0, t0 + 3.0)
    assert n > 0.4 * 3000, f'{n} joint_states in 3 s with 1 % corruption\n{drv.log()}'
    assert probe.wait(lambda: _diag_int(probe, 'bad_frames') > 20, 5), probe.diag
    d = probe.diag
    assert int(d['corrupt_crc']) + int(d['corrupt_truncated']) + int(d['corrupt_length']) > 0
    assert int(d['seq_lost']) > 0       # frames lost to corruption show as SEQ gaps
    assert d['link_state'] == 'up' and d['lifecycle_state'] == 'active'


def test_driver_zero_torque_while_unplugged_and_reconnects(ros_env, link, probe, procs):
    va, drv = _start_active(ros_env, link, probe, procs, '--unplug-time', '1.5')
    probe.grant(lease=0.5)
    probe.effort = 0.05  # N*m -> ~0.10 V
    assert probe.wait(lambda: va.last_status()['out_mv'] != 0, 5), va.last_status()
    probe.effort = None  # commands stop with the unplug
    t_unplug = time.monotonic()
    va.signal(signal.SIGUSR1)
    assert va.wait_line('UNPLUGGED', 5)
    time.sleep(1.0)
    down = [s for s in va.status_since(t_unplug + 0.2, at_least=10) if not s['connected']]
    assert down and all(s['out_mv'] == 0 for s in down), down[-3:]
    assert probe.wait(lambda: probe.diag['link_state'] != 'up', 5), probe.diag
    assert va.wait_line('REPLUGGED', 5)
    # reconnect, same device session: the zero is kept and the output re-enabled ...
    assert probe.wait(lambda: probe.diag['link_state'] == 'up' and _active(probe)
                      and int(probe.diag['reconnects']) >= 1, 15), drv.log()
    assert probe.diag['zero_state'] == 'valid'
    # ... but no torque until commands resume
    t_back = time.monotonic()
    time.sleep(0.5)
    after = va.status_since(t_back, at_least=10)
    assert after and all(s['out_mv'] == 0 for s in after), after[-3:]
    probe.effort = 0.05
    assert probe.wait(lambda: va.last_status()['out_mv'] != 0, 5), va.last_status()
    probe.effort = None


def test_driver_device_reset_loses_zero_until_rest(ros_env, link, probe, procs):
    va, drv = _start_active(ros_env, link, probe, procs, '--unplug-time', '0.8',
                            '--replug-reset', auto_rezero=True, rest_time=0.5)
    va.signal(signal.SIGUSR1)
    assert va.wait_line('REPLUGGED', 5)
    assert probe.wait(lambda: int(probe.diag['device_resets']) >= 1, 10), drv.log()
    # auto_rezero: the arm hangs at rest -> re-zeroed, then auto_activate brings it back
    assert probe.wait(lambda: probe.diag['zero_state'] == 'valid' and _active(probe), 15), \
        drv.log()
    assert any('device RESET' in ln for ln in drv.lines), drv.log()


def test_device_watchdog_zeroes_output_when_host_stalls(ros_env, link, probe, procs):
    va, drv = _start_active(ros_env, link, probe, procs, watchdog_timeout=0.05)
    probe.grant()
    probe.effort = 0.05
    assert probe.wait(lambda: va.last_status()['out_mv'] != 0, 5), va.last_status()
    os.kill(drv.p.pid, signal.SIGSTOP)
    try:
        t_stop = time.monotonic()
        assert probe.wait(lambda: va.last_status()['wd_tripped'], 2), (
            [st for _, st in va.status[-8:]], drv.log())
        s = va.last_status()
        assert s['out_mv'] == 0 and not s['enabled']
        # tripped within a few watchdog periods
        trip = next(ts for (ts, st) in va.status if ts >= t_stop and st['wd_tripped'])
        assert trip - t_stop < 0.5
    finally:
        os.kill(drv.p.pid, signal.SIGCONT)
    # the host is back: the driver counts the trip, re-enables, commands flow again
    assert probe.wait(lambda: int(probe.diag['watchdog_trips']) >= 1, 10), probe.diag
    assert probe.wait(lambda: va.last_status()['enabled'] and va.last_status()['out_mv'] != 0,
                      10), va.last_status()
    probe.effort = None


@needs_emulator
def test_the_image_drops_the_amplifier_when_the_driver_stalls(ros_env, link, probe, procs,
                                                               tmp_path):
    """The same stall on the emulated board: the firmware image's command watchdog drops
    the amplifier-enable pin (the arm then gets no torque); the driver, back, counts the
    trip and re-enables, and torque flows again."""
    emu = Proc([exe('pendubot_sim', 'emulated_board'), '--link', link, '--status-rate', '200',
                '--build', str(build_emulator(tmp_path / 'emu'))], ros_env)
    procs.append(emu)
    assert emu.wait_line('LINK', 30), emu.log()
    drv = start_driver(ros_env, link, auto_activate=True, watchdog_timeout=0.05)
    procs.append(drv)
    assert probe.wait(lambda: probe.diag and _active(probe), 20), drv.log()
    probe.grant()
    probe.effort = 0.05

    def driven():
        s = emu.last_status()
        return s['amp'] and s['volts'] != 0
    assert probe.wait(driven, 5), emu.last_status()
    os.kill(drv.p.pid, signal.SIGSTOP)
    try:
        t_stop = time.monotonic()
        assert probe.wait(lambda: not emu.last_status()['amp'], 2), (
            [st for _, st in emu.status[-8:]], drv.log())
        off = next(ts for (ts, st) in emu.status if ts >= t_stop and not st['amp'])
        assert off - t_stop < 0.5
        assert emu.last_status()['volts'] == 0
    finally:
        os.kill(drv.p.pid, signal.SIGCONT)
    assert probe.wait(lambda: int(probe.diag['watchdog_trips']) >= 1, 10), probe.diag
    assert probe.wait(driven, 10), emu.last_status()
    probe.effort = None


def test_driver_lifecycle_transitions(ros_env, link, probe, procs):
    va = start_virtual(ros_env, link)
    procs.append(va)
    drv = start_driver(ros_env, link)
    procs.append(drv)
    assert probe.state() == 'unconfigured'
    assert probe.transition('configure'), drv.log()
    assert probe.state() == 'inactive'
    assert probe.wait(lambda: probe.last_js() is not None, 5)       # streams while inactive
    probe.grant()
    probe.effort = 0.05
    time.sleep(0.3)
    assert not va.last_status()['enabled'] and va.last_status()['out_mv'] == 0
    assert probe.transition('activate'), drv.log()
    assert probe.wait(lambda: va.last_status()['enabled'] and va.last_status()['out_mv'] != 0, 5)
    assert probe.transition('deactivate')
    assert probe.state() == 'inactive'
    assert probe.wait(lambda: not va.last_status()['enabled'], 2)
    t = time.monotonic()
    time.sleep(0.3)
    assert all(s['out_mv'] == 0 and not s['enabled'] for s in va.status_since(t, at_least=10))
    probe.effort = None
    assert probe.transition('cleanup')
    assert probe.state() == 'unconfigured'
    assert probe.transition('configure')
    assert probe.transition('activate')
    assert probe.wait(lambda: va.last_status()['enabled'], 5)
    assert probe.transition('shutdown')
    assert probe.state() == 'finalized'
    assert probe.wait(lambda: not va.last_status()['enabled'], 2)


def test_driver_configure_fails_cleanly_without_device(ros_env, link, probe, procs):
    drv = start_driver(ros_env, link + '-missing')
    procs.append(drv)
    assert not probe.transition('configure')
    assert probe.state() == 'unconfigured'
    assert drv.wait_line('cannot open', 5), drv.log()


# -- the torque gate (pendubot_model.TorqueGate): the supervisor's enable holds the output --
def _zero_from(va, t, seconds=1.0, at_least=20):
    """The STATUS lines the device made from t (this process's monotonic clock) over
    `seconds`: every one must show 0 output."""
    time.sleep(max(0.0, t + seconds - time.monotonic()))
    va.status_since(t, at_least=at_least)
    base = device_time_base(va)
    made = [st for (_, st) in va.status if t <= base + st['t'] <= t + seconds]
    assert len(made) >= at_least, f'{len(made)} status lines made in [t, t + {seconds}]'
    bad = [st for st in made if st['out_mv'] != 0]
    assert not bad, f'{len(bad)} of {len(made)} status lines with torque: {bad[:3]}'
    return made


def test_no_enable_no_torque(ros_env, link, probe, procs):
    va, drv = _start_active(ros_env, link, probe, procs)
    probe.effort = 0.05            # commands flow, but no supervisor enable
    made = _zero_from(va, time.monotonic() + 0.2)
    assert all(st['enabled'] for st in made)      # the device is enabled: the gate holds it
    assert int(probe.diag['refused_disabled']) > 50, probe.diag
    assert probe.diag['torque_enabled'] == 'False'
    assert probe.diag['gate_closed_reason'] == 'no enable received'
    assert probe.wait(lambda: probe.statuses() and not probe.statuses()[-1].torque_enabled, 5)
    probe.grant()                  # the same commands act once the enable holds
    assert probe.wait(lambda: va.last_status()['out_mv'] != 0, 5), va.last_status()
    assert probe.wait(lambda: probe.statuses()[-1].torque_enabled, 5)
    probe.effort = None


def test_enable_lapse_zeroes_output(ros_env, link, probe, procs):
    lease = 0.2
    va, drv = _start_active(ros_env, link, probe, procs)
    probe.grant(lease=lease)
    probe.effort = 0.05
    assert probe.wait(lambda: va.last_status()['out_mv'] != 0, 5), va.last_status()
    time.sleep(0.3)
    probe.withdraw()               # the supervisor dies: no renewal
    t_stop = time.monotonic()
    # zero within the lease + one sample (+ one STATUS period and scheduling slack)
    _zero_from(va, t_stop + lease + 0.1)
    base = device_time_base(va)
    first_zero = min(base + st['t'] for (_, st) in va.status
                     if base + st['t'] >= t_stop and st['out_mv'] == 0)
    assert first_zero - t_stop <= lease + 0.1, first_zero - t_stop
    assert probe.wait(lambda: int(probe.diag['enable_lapses']) >= 1
                      and 'lapsed' in probe.diag['gate_closed_reason'], 5), probe.diag
    probe.grant(lease=lease)       # renewed: the commands act again
    assert probe.wait(lambda: va.last_status()['out_mv'] != 0, 5), va.last_status()
    probe.effort = None


def test_gate_fault_latches_until_later_arming(ros_env, link, probe, procs):
    va, drv = _start_active(ros_env, link, probe, procs)
    probe.grant(effort_limit=0.2, arm_id=1)
    probe.effort = 0.05
    assert probe.wait(lambda: va.last_status()['out_mv'] != 0, 5), va.last_status()
    probe.effort = 0.5             # above the enable's effort_limit: a fault at the plant
    time.sleep(0.2)
    probe.effort = 0.05            # good commands again, same arming: still latched
    made = _zero_from(va, time.monotonic())
    assert all(st['enabled'] for st in made)
    assert any(m.fault.startswith('effort_limit') for m in probe.statuses()), \
        probe.statuses()[-1:]
    assert probe.diag['gate_closed_reason'].startswith('fault: effort_limit'), probe.diag
    assert int(probe.diag['refused_effort_limit']) >= 1
    m = probe.statuses()[-1]
    assert m.fault.startswith('effort_limit') and not m.torque_enabled and m.arm_id == 1
    probe.grant(effort_limit=0.2, arm_id=2)   # a later arming clears it
    assert probe.wait(lambda: va.last_status()['out_mv'] != 0, 5), va.last_status()
    assert probe.wait(lambda: probe.statuses()[-1].fault == '', 5)
    probe.effort = None
