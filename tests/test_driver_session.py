"""pendubot_driver.session.Session against the firmware model, in-process and on a
simulated clock (tests/_session_world.py): handshake, commands, reconnect, device reset,
watchdog and re-enable, auto-rezero, corrupt frames, and zero torque on every fault."""
import pytest

from _session_world import Rig
from pendubot_driver import link as L
from pendubot_driver import protocol as P
from pendubot_driver.session import LinkError

EFFORT = 0.2   # N*m: well inside the rig's range and the grant's effort_limit


def test_handshake_configures_the_device_and_zeroes_at_the_first_sample():
    rig = Rig(x0=(0.0, 0.3, 0.0, 0.0))
    first = rig.configure()
    s, dev = rig.session, rig.world.device
    assert s.health.state == L.UP
    assert (dev.cfg.sample_rate_hz, dev.cfg.watchdog_ms) == (500, 50)
    assert (dev.cfg.cpr1, dev.cfg.cpr2) == rig.world.cpr
    assert (s.pong.fw_major, s.pong.fw_minor, s.pong.fw_patch) == P.FIRMWARE_VERSION
    assert s.pong.protocol_version == P.PROTOCOL_VERSION
    assert s.zero.valid and s.zero.zero == (first.count1, first.count2)
    assert not dev.enabled
    rig.run(0.2)
    # inactive: joint samples stream at the device rate, nothing is commanded
    assert 95 <= len(rig.owner.samples) <= 101
    assert rig.owner.samples[0].position[1] == pytest.approx(0.0, abs=0.05)
    assert dev.commands == 0 and dev.out_mv == 0
    assert s.health.c.samples == len(rig.owner.samples) == s.health.c.published


def test_a_rigs_zero_pose_offsets_every_sample():
    # the rig's zero_pose parameter: the pose it zeroes in reads as these angles
    rig = Rig(x0=(0.0, 0.0, 0.0, 0.0), zero_pose=(0.0, 0.012))
    rig.configure()
    rig.run(0.1)
    assert rig.owner.samples
    assert all(js.position[0] == pytest.approx(0.0, abs=0.01)
               and js.position[1] == pytest.approx(0.012, abs=0.01) for js in rig.owner.samples)
    assert rig.owner.samples[0].position[1] == pytest.approx(0.012, abs=1e-9)


def test_handshake_failures_are_link_errors():
    rig = Rig()
    rig.world.plugged = False
    with pytest.raises(LinkError, match='cannot open sim'):
        rig.configure()
    assert rig.session.health.state == L.DOWN
    rig = Rig()
    rig.world.mute = True
    t0 = rig.world.t
    with pytest.raises(LinkError, match='no PONG from sim within 1 s'):
        rig.configure()
    assert rig.world.t - t0 == pytest.approx(1.0, abs=0.11)   # handshake_timeout
    assert not rig.session.is_open and rig.session.health.c.handshake_failures == 1


def test_active_answers_every_sample_with_the_gates_effort():
    rig = Rig()
    rig.applying(EFFORT)
    dev, s = rig.world.device, rig.session
    assert dev.enabled and dev.out_mv == rig.expected_mv(EFFORT)
    n0, c0, k0 = s.health.c.samples, dev.commands, s.health.c.commands_sent
    rig.run(0.5)
    assert s.health.c.samples - n0 == pytest.approx(250, abs=1)
    assert dev.commands - c0 == s.health.c.commands_sent - k0 == s.health.c.samples - n0
    assert s.latency.window.take()['n'] > 200
    rig.run(0.5)                        # ping_period 1 s: one PING/PONG round trip
    assert s.ping_rtt.take()['n'] == 1
    # deactivate: zero, DISABLE acknowledged
    s.deactivate()
    assert not dev.enabled and dev.cmd_mv == 0 and not s.active
    rig.run(0.01)
    assert dev.out_mv == 0 and dev.commands == s.health.c.commands_sent + 1   # + the zero


def test_a_timed_command_is_written_at_the_first_sample_at_or_after_its_time():
    # the controller answers each 2 ms device sample at once with act_delay 5 ms (EffortCommand
    # act_delay, the gate's timed command): the device gets each answer at the third sample
    # after the one it answers (receive time >= 5 ms on), not at the next, and not earlier
    rig = Rig()
    rig.applying(EFFORT)
    s, owner = rig.session, rig.owner
    values = [0.05 * (1 + k) for k in range(7)]
    seen = []   # (index of the sample, the value the device was given at it)

    def answer(js, effort):
        owner.answers.append((js.now, effort))
        k = len(owner.answers)
        seen.append((k, min(range(7), key=lambda i: abs(values[i] - effort))))
        with s.glock:
            s.gate.command(js.now, values[k % 7], js.stamp, act_delay=0.005)

    owner.applied = answer
    rig.run(0.3)
    assert len(seen) > 100
    # from the fourth on: the value answered three samples back (6 ms >= 5 ms)
    assert all(i == (k - 3) % 7 for k, i in seen[4:]), seen[:12]


def test_activate_fails_safe_while_the_supply_is_low():
    rig = Rig()
    rig.configure()
    rig.world.device.supply_sag = True
    rig.run(0.02)
    assert not rig.session.activate() and not rig.session.active
    assert rig.owner.logged('activate: ENABLE failed: NAK code 5 (supply low)', 'error')
    assert rig.session.health.c.naks == 1 and not rig.world.device.enabled
    assert rig.session.activate_refusal() is None   # it may be tried again


def test_reconnect_after_the_device_disappears_keeps_the_zero():
    rig = Rig()
    rig.applying(EFFORT)
    s, w, o = rig.session, rig.world, rig.owner
    zero = s.zero.zero
    w.unplug()
    rig.run(0.6)
    assert s.health.state == L.DOWN and o.logged('link lost: port vanished', 'error')
    assert w.device.out_mv == 0 and w.device.wd_tripped   # the device watchdog
    w.replug()
    rig.run(1.0)
    assert s.health.state == L.UP and o.logged('same device session: zero kept')
    assert s.zero.valid and s.zero.zero == zero
    assert (s.health.c.disconnects, s.health.c.reconnects, s.health.c.device_resets) == (1, 1, 0)
    # still active: re-enabled, and the torque is back with the fresh commands
    assert w.device.enabled and w.device.out_mv == rig.expected_mv(EFFORT)


def test_device_reset_loses_the_zero_until_rezeroed_at_rest():
    rig = Rig()
    rig.applying(EFFORT)
    s, w, o = rig.session, rig.world, rig.owner
    w.unplug(reset=True)
    rig.run(0.3)
    w.device.x = (0.0, 0.0, 0.0, 0.0)   # hanging still when the power comes back
    w.replug(reset=True)
    rig.run(0.1)
    assert s.health.state == L.UP and s.health.c.device_resets == 1
    assert s.zero.state == L.ZERO_LOST and o.zero_losses == 1
    assert o.logged('the device RESET', 'error')
    n = len(o.samples)
    assert s.activate_refusal().startswith('activate refused: encoder zero unknown')
    s.deactivate()                      # what the node does on zero_lost
    ok, msg = s.rezero()
    assert not ok and msg.startswith('arm not at rest (still for 0.1')
    rig.run(0.3)
    assert len(o.samples) == n          # no joint samples without a zero
    assert not w.device.enabled and w.device.out_mv == 0
    ok, msg = s.rezero()
    assert ok and msg == 'zero set at counts (0, 0)' and s.zero.valid
    assert s.activate() and w.device.enabled
    rig.run(0.1)
    assert w.device.out_mv == rig.expected_mv(EFFORT) and len(o.samples) > n


def test_auto_rezero_waits_for_rest_after_a_reset():
    rig = Rig()
    rig.session.auto_rezero = True
    rig.configure()
    s, w, o = rig.session, rig.world, rig.owner
    w.unplug(reset=True)
    rig.run(0.3)
    w.replug(reset=True)
    w.device.x = (0.0, 0.4, 0.0, 0.0)   # the elbow swings after the reset
    rig.run(0.5)
    assert s.zero.state == L.ZERO_LOST and o.rezeros == 0 and not s.rest.at_rest
    assert o.logged('(auto_rezero on)', 'error')
    w.device.x = (0.0, 0.0, 0.0, 0.0)   # hanging still
    c1, c2 = w.device.counts()
    rig.run(0.15)
    assert not s.zero.valid             # at rest for less than rest_time
    rig.run(0.15)
    assert s.zero.valid and s.zero.zero == (c1, c2) and o.rezeros == 1
    assert o.logged('auto_rezero: arm at rest for 0.2 s', 'warn')


def test_watchdog_trip_when_commands_stop_and_the_reenable_policy():
    rig = Rig()
    rig.applying(EFFORT)
    s, w, o = rig.session, rig.world, rig.owner
    w.advance(0.1)                      # the host stalls for twice the watchdog
    assert not w.device.enabled and w.device.wd_tripped and w.device.out_mv == 0
    rig.run(0.01)
    assert s.health.c.watchdog_trips == 1 and s.health.state == L.UP
    assert o.logged('device watchdog tripped', 'error')
    rig.run(0.5)                        # re-ENABLE (0.3 s after the last try), then commands
    assert o.logged('output not enabled while active: sending ENABLE', 'warn')
    assert w.device.enabled and not w.device.wd_tripped
    assert w.device.out_mv == rig.expected_mv(EFFORT)

    rig = Rig()
    rig.session.reenable_after_trip = False
    rig.applying(EFFORT)
    w = rig.world
    w.advance(0.1)
    rig.run(1.0)
    assert rig.session.active and rig.session.health.c.watchdog_trips == 1
    assert not w.device.enabled and w.device.wd_tripped and w.device.out_mv == 0


def test_a_corrupt_frame_is_dropped_and_counted():
    rig = Rig()
    rig.applying(EFFORT)
    s, w = rig.session, rig.world
    n0, ticks0 = s.health.c.samples, w.ticks
    w.corrupt_samples = 1
    rig.run(0.2)
    assert s.dec.errors['crc'] == 1 and s.dec.bad_frames == 1
    assert s.dec.seq_gaps == 1 and s.dec.seq_lost == 1
    assert s.health.c.samples - n0 == w.ticks - ticks0 - 1
    assert s.health.state == L.UP and w.device.out_mv == rig.expected_mv(EFFORT)


def _lapse(rig):
    rig.withdraw()


def _over_limit(rig):
    rig.owner.effort = 2.0              # above the grant's effort_limit: latched


def _silent_controller(rig):
    rig.owner.effort = None             # the command timeout


def _unplug(rig):
    rig.world.unplug()


def _reset(rig):
    rig.world.unplug(reset=True)
    rig.run(0.3)
    rig.world.replug(reset=True)


def _supply_sag(rig):
    rig.world.device.supply_sag = True


def _stall(rig):
    rig.world.advance(0.1)


def _dac_fault(rig):
    rig.world.device.dac_fail = True    # the DAC acknowledges no write any more


@pytest.mark.parametrize('fault', [_lapse, _over_limit, _silent_controller, _unplug, _reset,
                                   _supply_sag, _stall, _dac_fault], ids=lambda f: f.__name__[1:])
def test_every_fault_leads_to_zero_torque(fault):
    rig = Rig()
    rig.applying(EFFORT)
    assert rig.world.device.out_mv == rig.expected_mv(EFFORT)
    fault(rig)
    t = rig.world.t
    rig.run(0.08)
    assert rig.world.device.out_mv == 0
    if fault is _stall:
        return   # re-enabled later: test_watchdog_trip_when_commands_stop_...
    rig.run(0.3)
    assert rig.world.device.out_mv == 0
    assert all(u == 0.0 for (now, u) in rig.owner.answers if now > t + 0.015)


def test_the_session_is_deterministic():
    def scenario():
        rig = Rig()
        rig.applying(EFFORT)
        rig.world.advance(0.1)
        rig.world.corrupt_samples = 2
        rig.run(0.5)
        s = rig.session
        return (rig.owner.logs, [(js.now, js.position) for js in rig.owner.samples],
                rig.owner.answers, s.health.c, s.dec.errors, rig.world.device.x)
    assert scenario() == scenario()


def test_a_dac_fault_is_counted_reported_and_refuses_the_reenable():
    rig = Rig()
    rig.applying(EFFORT)
    rig.world.device.dac_fail = True
    rig.run(0.5)
    s = rig.session
    assert s.health.c.dac_fault_events == 1
    assert rig.owner.logged('device DAC fault: writes not acknowledged, amplifier disabled',
                            'error')
    assert rig.world.device.out_mv == 0 and not rig.world.device.enabled
    # the session's re-enable is refused while the DAC fails (NAK DAC_FAULT)
    assert s.health.c.naks >= 1
    assert rig.owner.logged('ENABLE refused: DAC fault', 'warn')
