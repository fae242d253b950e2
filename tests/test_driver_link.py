"""Pure unit tests of pendubot_driver.link (no ROS, no serial)."""
import math

import pytest

from _serial_common import P  # noqa: F401  (sets up the import path)
from pendubot_driver import link as L


def test_encoder_zero_and_scaling():
    z = L.EncoderZero([8192, 4096], [1, -1])
    assert z.state == L.ZERO_UNSET
    z.set(100, -50)
    assert z.valid
    q1, q2 = z.angles(100 + 2048, -50 + 1024)
    assert q1 == pytest.approx(math.pi / 2)
    assert q2 == pytest.approx(-math.pi / 2)
    # 32-bit wrap of the counter
    z.set(2**31 - 10, 0)
    q1, _ = z.angles(-(2**31) + 10, 0)
    assert q1 == pytest.approx(2 * math.pi * 20 / 8192)
    z.invalidate()
    assert z.state == L.ZERO_LOST and not z.valid
    with pytest.raises(ValueError):
        L.EncoderZero([0, 4096], [1, 1])
    with pytest.raises(ValueError):
        L.EncoderZero([4096, 4096], [1, 2])


def test_a_rigs_zero_pose_is_the_angle_it_zeroes_at():
    # a rig whose elbow hangs 12 mrad off the vertical: the zeroing pose reads as that
    z = L.EncoderZero([8192, 4096], [1, -1], pose=(0.0, 0.012))
    z.set(7, 9)
    assert z.angles(7, 9) == (0.0, 0.012)
    q1, q2 = z.angles(7 + 2048, 9 - 1024)
    assert q1 == pytest.approx(math.pi / 2) and q2 == pytest.approx(0.012 + math.pi / 2)
    with pytest.raises(ValueError, match='zero_pose'):
        L.EncoderZero([8192, 4096], [1, 1], pose=(0.0, math.nan))


def test_effort_scaling_and_clamp():
    kt, ka = 0.141, 1.25
    assert L.effort_to_mv(0.17625, kt, ka) == 1000
    assert L.effort_to_mv(100.0, kt, ka) == 10000
    assert L.effort_to_mv(-100.0, kt, ka, v_limit=5.0) == -5000
    assert L.effort_to_mv(float('nan'), kt, ka) == 0
    assert L.effort_to_mv(float('inf'), kt, ka) == 0
    assert L.mv_to_effort(1000, kt, ka) == pytest.approx(0.17625)


def test_gains_from_plant():
    class V:
        input_unit, input_gain = 'V', 0.48072

    class NM:
        input_unit, input_gain = 'N*m', 1.0
    assert L.gains_from_plant(V, 0.141, 1.25) == (0.48072, 1.0)
    assert L.gains_from_plant(NM, 0.141, 1.25) == (0.141, 1.25)
    assert L.gains_from_plant(None, 0.2, 1.0) == (0.2, 1.0)


def test_rest_detector():
    r = L.RestDetector(rest_time=0.5, tolerance=2)
    assert not r.update(0, 0, 0.0)
    assert not r.update(1, -2, 0.3)
    assert r.update(2, 0, 0.6)
    assert r.at_rest
    assert not r.update(10, 0, 0.7)       # moved: restart
    assert not r.at_rest
    assert r.update(10, 0, 1.3)


def test_device_clock_unwrap_and_offset():
    c = L.DeviceClock(slew=0.0)
    assert c.device_seconds(2**32 - 1000) == pytest.approx((2**32 - 1000) * 1e-6)
    assert c.device_seconds(1000) == pytest.approx((2**32 + 1000) * 1e-6)
    c.reset()
    s0 = c.stamp(0, 100.0 + 0.002)            # 2 ms transport delay
    s1 = c.stamp(1000, 100.001 + 0.0005)      # a faster one defines the offset
    assert s0 == pytest.approx(100.002)
    assert s1 == pytest.approx(100.0015)
    s2 = c.stamp(2000, 100.002 + 0.003)       # a slow one does not move it
    assert s2 == pytest.approx(100.0025)


def test_same_session():
    assert L.same_session(1_000_000, 10.0, 3_000_000, 12.0)
    assert not L.same_session(1_000_000, 10.0, 5_000, 12.0)      # clock restarted
    assert not L.same_session(None, None, 5_000, 12.0)
    assert L.same_session(2**32 - 500_000, 10.0, 500_000, 11.0)  # across the u32 wrap


def test_latency_tracker():
    t = L.LatencyTracker()
    t.sent(5, 1.000)
    assert t.echo(5, 1.0015) == pytest.approx(0.0015)
    assert t.echo(5, 1.0025) is None         # same echo again: not a new value
    assert t.echo(9, 1.003) is None          # never sent
    w = t.window.take()
    assert w['n'] == 1 and w['max'] == pytest.approx(0.0015)
    assert t.window.take() == {'n': 0}


def test_link_health_state_machine():
    h = L.LinkHealth(timeout=0.1)
    assert h.state == L.DOWN
    h.opening()
    h.down(0.0, 'no PONG')
    assert h.c.handshake_failures == 1
    h.opening()
    h.up(1.0)
    assert h.state == L.UP and h.c.reconnects == 0
    h.sample(1.05)
    assert not h.check(1.1)
    assert h.check(1.2)
    h.down(1.2, 'timeout')
    assert h.c.disconnects == 1
    h.opening()
    h.up(2.0)
    assert h.c.reconnects == 1


def test_command_gate():
    """The device-enable rule on top of the torque gate's decision."""
    g = L.CommandGate()
    assert g.output(0.5, 0.0) == 0.0            # output not enabled yet
    g.open(0.005)
    assert g.output(0.5, 0.004) == 0.0          # command older than the (re)enable
    assert g.output(0.5, None) == 0.0           # no command in force
    assert g.output(0.7, 0.007) == 0.7
    assert g.output(-0.7, 0.005) == -0.7        # received at the enable: counts
    g.close()
    assert g.output(0.7, 0.007) == 0.0
    g.open(0.02)
    assert g.output(0.7, 0.007) == 0.0          # re-enabled: the old command stays out


def test_command_gate_under_torque_gate():
    """How the driver combines them: the torque gate's timeout is THE command timeout."""
    from pendubot_model.torque_gate import Enable, TorqueGate
    tg, dg = TorqueGate(command_timeout=0.012), L.CommandGate()
    out = lambda t: dg.output(tg.effort(t), tg.cmd_time)  # noqa: E731
    tg.sample(0.0, 100.0, [0.0, 0.0])
    tg.command(0.001, 0.5, 100.0)
    dg.open(0.0)
    assert out(0.002) == 0.0                    # no enable: refused
    tg.enable(0.003, Enable(True, lease=0.1))
    tg.command(0.004, 0.5, 100.0)
    assert out(0.005) == 0.5
    assert out(0.0165) == 0.0                   # the gate's command timeout
    tg.command(0.017, 0.5, 100.0)
    dg.open(0.018)                              # device re-enabled after that command
    assert out(0.019) == 0.0


def test_check_config_and_flags():
    assert L.check_config(1000, 50, [8192, 4096]) is None
    assert L.check_config(1250, 50, [8192, 4096]) is None
    assert 'invalid' in L.check_config(999, 50, [8192, 4096])
    assert 'invalid' in L.check_config(1000, 0, [8192, 4096])
    assert L.flag_names(P.FLAG_ENABLED | P.FLAG_WATCHDOG_TRIPPED) == ['enabled', 'watchdog_tripped']
