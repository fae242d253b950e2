"""Unit tests of the supervisor's pure safety checks and setpoint cycler (no ROS)."""
import math

import pytest

from pendubot_control import safety as S
from pendubot_control.safety import Safety, SafetyConfig, SetpointCycler


def healthy(now=0.0, limit=5.0):
    s = Safety(SafetyConfig(effort_limit=limit, startup_grace=0.0))
    s.arm()
    s.joint_state(now, now, [math.pi, 0.0], [], [0.0, 0.0])
    s.controller_state(now, S.MODE_BALANCE, [math.pi, 0.0, 0.0, 0.0])
    return s


def test_forwards_when_armed_and_healthy():
    s = healthy()
    assert s.command(0.001, 0.0, 1.5) == (1.5, False)
    assert not s.fault


def test_nothing_forwarded_before_inputs_or_when_disarmed():
    s = Safety(SafetyConfig(effort_limit=5.0))
    s.arm()
    assert s.command(0.0, None, 1.0)[0] is None
    assert S.WAITING_JOINT_STATES in s.active_conditions(0.0)
    s = healthy()
    s.disarm()
    eff, latched = s.command(0.001, 0.0, 1.0)
    assert eff is None and not latched and not s.fault
    assert S.NOT_ARMED in s.active_conditions(0.001)


@pytest.mark.parametrize('effort,reason', [(math.nan, S.NONFINITE_COMMAND),
                                           (math.inf, S.NONFINITE_COMMAND),
                                           (5.01, S.EFFORT_LIMIT), (-6.0, S.EFFORT_LIMIT)])
def test_bad_command_latches(effort, reason):
    s = healthy()
    eff, latched = s.command(0.001, 0.0, effort)
    assert eff is None and latched and s.fault and s.fault_reason.startswith(reason)
    # latched: a good command is not forwarded until re-armed
    assert s.command(0.002, 0.0, 1.0) == (None, False)
    s.arm()
    assert s.command(0.003, 0.0, 1.0) == (1.0, False)
    assert s.faults_total == 1


def test_nonfinite_joint_state_latches():
    s = healthy()
    assert s.joint_state(0.005, 0.005, [math.nan, 0.0])
    assert s.fault_reason.startswith(S.NONFINITE_JOINT_STATES)
    s = healthy()
    assert s.joint_state(0.005, 0.005, [1.0, 0.0], [math.inf, 0.0])


def test_out_of_bounds_only_in_balance():
    s = healthy()
    assert not s.joint_state(0.01, 0.01, [math.pi + 0.99, 0.0])
    assert s.joint_state(0.02, 0.02, [math.pi + 1.01, 0.0])
    assert s.fault_reason.startswith(S.OUT_OF_BOUNDS)
    s = healthy()
    s.controller_state(0.01, 1, [math.pi, 0, 0, 0])  # swingup: far from the setpoint is fine
    assert not s.joint_state(0.02, 0.02, [0.0, 0.0])
    # wrapped difference: 2*pi away is the same place
    s = healthy()
    assert not s.joint_state(0.02, 0.02, [3 * math.pi + 0.5, 0.0])


def test_stale_inputs_latch_after_two_checks():
    s = healthy(now=0.0)
    assert s.command(0.049, 0.0, 1.0)[0] == 1.0
    assert not s.check(0.051)            # first sighting: suspect only
    assert s.command(0.052, 0.0, 1.0)[0] is None   # but not forwarded
    assert s.check(0.056)                # confirmed
    assert s.fault and s.fault_reason.startswith(S.STALE_JOINT_STATES) or \
        s.fault_reason.startswith(S.STALE_CONTROLLER_STATE)


def test_stale_controller_state_alone():
    s = healthy(now=0.0)
    for k in range(1, 20):  # joint states keep coming, controller state stops
        t = 0.005 * k
        s.joint_state(t, t, [math.pi, 0.0])
        s.check(t)
    assert s.fault and s.fault_reason.startswith(S.STALE_CONTROLLER_STATE)


def test_stale_command_by_stamp():
    s = healthy(now=0.0)
    s.joint_state(0.04, 0.10, [math.pi, 0.0])
    eff, latched = s.command(0.041, 0.04, 1.0)
    assert eff is None and latched and s.fault_reason.startswith(S.STALE_COMMAND)


def test_no_latch_while_disarmed_and_arm_clears():
    s = healthy()
    s.disarm()
    s.command(0.001, 0.0, math.nan)
    assert not s.fault
    s.arm()
    s.command(0.002, 0.0, math.nan)
    assert s.fault
    assert 'cleared' in s.arm() and not s.fault


def test_config_validation():
    with pytest.raises(ValueError):
        Safety(SafetyConfig(effort_limit=0.0))
    with pytest.raises(ValueError):
        Safety(SafetyConfig(effort_limit=1.0, stale_timeout=0.0))


def test_cycler_jump_and_hold():
    c = SetpointCycler([2.8, 3.4], cycle_period=2.0)
    assert c.update(0.0, True, math.pi) is None      # holding the initial setpoint
    assert c.update(1.9, True, math.pi) is None
    assert c.update(2.0, True, math.pi) == 2.8 and c.index == 1
    assert c.update(2.5, False, 2.8) is None         # not balanced: hold timer resets
    assert c.update(3.0, True, 2.8) is None
    assert c.update(5.0, True, 2.8) == 3.4 and c.index == 2
    assert c.update(6.0, True, 3.4) is None          # hold timer starts once reached
    assert c.update(8.0, True, 3.4) == 2.8 and c.index == 1   # wraps


def test_cycler_small_steps_and_trigger():
    c = SetpointCycler([math.pi - 0.2], cycle_period=0.0, step=0.0873, step_period=2.0)
    assert c.next(math.pi) == pytest.approx(math.pi - 0.2)
    sent = [c.update(t, True, None) for t in (0.0, 1.0, 2.0, 4.0, 6.0)]
    assert sent[0] == pytest.approx(math.pi - 0.0873)
    assert sent[1] is None
    assert sent[2] == pytest.approx(math.pi - 0.1746)
    assert sent[3] == pytest.approx(math.pi - 0.2)
    assert sent[4] is None
    with pytest.raises(ValueError):
        SetpointCycler([]).next(0.0)


def test_startup_grace_blocks_but_does_not_latch():
    s = Safety(SafetyConfig(effort_limit=5.0, startup_grace=2.0))
    s.arm()
    s.joint_state(0.0, 0.0, [0.0, 0.0])
    s.controller_state(0.0, 1, [math.pi, 0, 0, 0])
    assert not s.check(0.5) and not s.check(0.6) and not s.fault
    assert s.command(0.6, None, 1.0)[0] is None      # stale: not forwarded
    assert not s.check(2.1) and s.check(2.2) and s.fault
