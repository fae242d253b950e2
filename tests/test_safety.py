"""Unit tests of the supervisor's pure safety checks and setpoint cycler (no ROS)."""
import math

import pytest

from pendubot_control import safety as S
from pendubot_control.safety import Safety, SafetyConfig, SetpointCycler


T0 = 1000.0  # the plant's stamp clock at receive time 0 (stamps <= 0 mean 'unstamped')


def healthy(now=0.0, limit=5.0):
    s = Safety(SafetyConfig(effort_limit=limit, startup_grace=0.0))
    s.arm()
    s.joint_state(now, T0 + now, [math.pi, 0.0], [], [0.0, 0.0])
    s.controller_state(now, S.MODE_BALANCE, [math.pi, 0.0, 0.0, 0.0])
    return s


def test_forwards_when_armed_and_healthy():
    s = healthy()
    assert s.command(0.001, T0, 1.5) == (1.5, False)
    assert not s.fault


def test_nothing_forwarded_before_inputs_or_when_disarmed():
    s = Safety(SafetyConfig(effort_limit=5.0))
    s.arm()
    assert s.command(0.0, None, 1.0)[0] is None
    assert S.WAITING_JOINT_STATES in s.active_conditions(0.0)
    s = healthy()
    s.disarm()
    eff, latched = s.command(0.001, T0, 1.0)
    assert eff is None and not latched and not s.fault
    assert S.NOT_ARMED in s.active_conditions(0.001)


@pytest.mark.parametrize('effort,reason', [(math.nan, S.NONFINITE_COMMAND),
                                           (math.inf, S.NONFINITE_COMMAND),
                                           (5.01, S.EFFORT_LIMIT), (-6.0, S.EFFORT_LIMIT)])
def test_bad_command_latches(effort, reason):
    s = healthy()
    eff, latched = s.command(0.001, T0, effort)
    assert eff is None and latched and s.fault and s.fault_reason.startswith(reason)
    # latched: a good command is not forwarded until re-armed
    assert s.command(0.002, T0, 1.0) == (None, False)
    s.arm()
    assert s.command(0.003, T0, 1.0) == (1.0, False)
    assert s.faults_total == 1


def test_nonfinite_joint_state_latches():
    s = healthy()
    assert s.joint_state(0.005, T0 + 0.005, [math.nan, 0.0])
    assert s.fault_reason.startswith(S.NONFINITE_JOINT_STATES)
    s = healthy()
    assert s.joint_state(0.005, T0 + 0.005, [1.0, 0.0], [math.inf, 0.0])


def test_out_of_bounds_only_in_balance():
    s = healthy()
    assert not s.joint_state(0.01, T0 + 0.01, [math.pi + 0.99, 0.0])
    assert s.joint_state(0.02, T0 + 0.02, [math.pi + 1.01, 0.0])
    assert s.fault_reason.startswith(S.OUT_OF_BOUNDS)
    s = healthy()
    s.controller_state(0.01, 1, [math.pi, 0, 0, 0])  # swingup: far from the setpoint is fine
    assert not s.joint_state(0.02, T0 + 0.02, [0.0, 0.0])
    # wrapped difference: 2*pi away is the same place
    s = healthy()
    assert not s.joint_state(0.02, T0 + 0.02, [3 * math.pi + 0.5, 0.0])


def test_stale_inputs_latch_after_two_checks():
    s = healthy(now=0.0)
    assert s.command(0.049, T0, 1.0)[0] == 1.0
    assert not s.check(0.051)            # first sighting: suspect only
    assert s.command(0.052, T0, 1.0)[0] is None   # but not forwarded
    assert s.check(0.056)                # confirmed
    assert s.fault and s.fault_reason.startswith(S.STALE_JOINT_STATES) or \
        s.fault_reason.startswith(S.STALE_CONTROLLER_STATE)


def test_stale_controller_state_alone():
    s = healthy(now=0.0)
    for k in range(1, 20):  # joint states keep coming, controller state stops
        t = 0.005 * k
        s.joint_state(t, T0 + t, [math.pi, 0.0])
        s.check(t)
    assert s.fault and s.fault_reason.startswith(S.STALE_CONTROLLER_STATE)


def test_stale_command_by_stamp():
    s = healthy(now=0.0)
    s.joint_state(0.04, T0 + 0.10, [math.pi, 0.0])
    eff, latched = s.command(0.041, T0 + 0.04, 1.0)
    assert eff is None and latched and s.fault_reason.startswith(S.STALE_COMMAND)


def test_no_latch_while_disarmed_and_arm_clears():
    s = healthy()
    s.disarm()
    s.command(0.001, T0, math.nan)
    assert not s.fault
    s.arm()
    s.command(0.002, T0, math.nan)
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
    s.joint_state(0.0, T0, [0.0, 0.0])
    s.controller_state(0.0, 1, [math.pi, 0, 0, 0])
    assert not s.check(0.5) and not s.check(0.6) and not s.fault
    assert s.command(0.6, T0, 1.0) == (None, False)   # stale: not forwarded
    assert not s.check(2.1) and s.check(2.2) and s.fault


# -- holes found by feeding the class bad sequences -------------------------------------

@pytest.mark.parametrize('grace', [0.0, 2.0])
def test_controller_state_stale_before_any_joint_state(grace):
    """Grace is per input, from its own first arrival; no joint sample is needed."""
    s = Safety(SafetyConfig(effort_limit=5.0, startup_grace=grace))
    s.arm()
    s.controller_state(0.0, 1, [math.pi, 0, 0, 0])
    t = grace + 0.1
    if grace:
        assert not s.check(grace - 0.1) and not s.check(grace - 0.05) and not s.fault
    assert not s.check(t)
    assert s.check(t + 0.005) and s.fault_reason.startswith(S.STALE_CONTROLLER_STATE)


def _forwarded_after_step_back(arm_after_step):
    s = healthy(now=100.0)
    assert s.command(100.001, T0 + 100.0, 1.0)[0] == 1.0
    if arm_after_step:
        s.disarm()
    sent = 0
    for k in range(2000):  # the clock stepped back 100 s; no joint sample for 2 s
        now = 0.001 * k
        if k == 1 and arm_after_step:
            s.arm()
        if k % 5 == 0:
            s.check(now)
        sent += s.command(now, T0 + 100.0, 1.0)[0] is not None
    return s, sent


def test_clock_step_backwards_latches_and_never_keeps_forwarding():
    s, sent = _forwarded_after_step_back(arm_after_step=False)
    assert sent == 0 and s.fault_reason.startswith(S.CLOCK_BACKWARDS)
    # disarmed across the step: no latch, but ages continue, so the dead stream goes stale
    s, sent = _forwarded_after_step_back(arm_after_step=True)
    assert sent <= 50 and s.fault_reason.startswith(S.STALE_JOINT_STATES)
    assert not s.fresh(-1.0)   # before the newest time seen: never fresh


@pytest.mark.parametrize('position', [[math.pi + 1.5, 0.0], [math.nan, 0.0]])
def test_arm_relatches_a_standing_condition(position):
    s = healthy()
    s.disarm()
    assert not s.joint_state(0.002, T0 + 0.002, position)   # disarmed: no latch
    msg = s.arm()
    assert s.fault and 'fault again' in msg
    assert s.command(0.003, T0 + 0.002, 1.0)[0] is None
    # a latched fault, re-armed while the condition stands, latches again too
    s = healthy()
    assert s.joint_state(0.002, T0 + 0.002, position)
    s.arm()
    assert s.fault and s.command(0.003, T0 + 0.002, 1.0)[0] is None
    assert s.faults_total == 2


@pytest.mark.parametrize('x_setpoint', [[math.nan, 0, 0, 0], [math.inf, 0, 0, 0], []])
def test_nonfinite_setpoint_in_balance_latches(x_setpoint):
    s = healthy()
    assert s.controller_state(0.001, S.MODE_BALANCE, x_setpoint)
    assert s.fault_reason.startswith(S.OUT_OF_BOUNDS) and 'non-finite setpoint' in s.fault_reason
    assert s.command(0.002, T0, 1.0)[0] is None
    s = healthy()
    assert not s.controller_state(0.001, 1, x_setpoint)   # swingup: no bound to check


@pytest.mark.parametrize('stamp', [None, 0.0, -1.0, math.nan])
def test_unstamped_command_latches(stamp):
    s = healthy()
    eff, latched = s.command(0.001, stamp, 1.0)
    assert eff is None and latched and s.fault_reason.startswith(S.STALE_COMMAND)
    assert 'unstamped' in s.fault_reason


def test_unstamped_answer_to_a_sample_stamped_zero_is_dropped_not_latched():
    s = Safety(SafetyConfig(effort_limit=5.0, startup_grace=0.0))   # sim time starts at 0
    s.arm()
    s.joint_state(0.0, 0.0, [math.pi, 0.0])
    s.controller_state(0.0, S.MODE_BALANCE, [math.pi, 0, 0, 0])
    assert s.command(0.001, None, 1.0) == (None, False) and not s.fault
    s.joint_state(0.002, 0.002, [math.pi, 0.0])
    assert s.command(0.003, 0.002, 1.0) == (1.0, False)


def test_command_stamped_in_the_future_latches():
    s = healthy()
    assert s.command(0.001, T0 + 0.04, 1.0) == (1.0, False)   # a little ahead: fine
    eff, latched = s.command(0.002, T0 + 0.051, 1.0)
    assert eff is None and latched and s.fault_reason.startswith(S.STALE_COMMAND)
    assert 'after the newest joint sample' in s.fault_reason


@pytest.mark.parametrize('stamp', [math.nan, math.inf, None])
def test_nonfinite_joint_stamp_latches(stamp):
    s = healthy()
    assert s.joint_state(0.001, stamp, [math.pi, 0.0])
    assert s.fault_reason.startswith(S.NONFINITE_JOINT_STATES) and 'stamp' in s.fault_reason


@pytest.mark.parametrize('kw', [dict(max_balance_error=math.pi), dict(max_balance_error=4.0),
                                dict(max_balance_error=math.inf), dict(stale_timeout=math.inf),
                                dict(startup_grace=math.nan), dict(startup_grace=-1.0),
                                dict(startup_grace=math.inf)])
def test_config_refuses_values_where_a_check_can_never_fire(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        Safety(SafetyConfig(effort_limit=1.0, **kw))


def test_config_refuses_out_of_range_assignment_once_validated():
    s = healthy()
    with pytest.raises(ValueError, match='pi'):
        s.config.max_balance_error = math.pi
    assert s.config.max_balance_error == 1.0
    s.config.max_balance_error = 0.5
    assert s.config.max_balance_error == 0.5
