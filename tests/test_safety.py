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


def enables(s, now):
    """What the supervisor's enable is computed from."""
    return s.may_forward() and s.fresh(now)


def test_enables_when_armed_and_healthy():
    s = healthy()
    assert not s.check(0.001) and enables(s, 0.001)
    assert not s.fault


def test_no_enable_before_inputs_or_when_disarmed():
    s = Safety(SafetyConfig(effort_limit=5.0))
    s.arm()
    assert not s.check(0.0) and not enables(s, 0.0)
    assert S.WAITING_JOINT_STATES in s.active_conditions(0.0)
    s = healthy()
    s.disarm()
    assert not s.check(0.001) and not enables(s, 0.001) and not s.fault
    assert S.NOT_ARMED in s.active_conditions(0.001)


# -- faults the plant's torque gate latched and reported (plant/status) -----------------

@pytest.mark.parametrize('fault', [
    'nonfinite_command: nan',
    'effort_limit: |5.01| N*m > 5',
    'bad_command_stamp: unstamped',
    'bad_command_stamp: stamped 0.060 s ahead',
    'nonfinite_joint_states: position [nan, 0.0]',
    'out_of_bounds: |q1 - q1_setpoint| = 1.500 rad > 1',
])
def test_plant_fault_latches_its_reason_with_detail_while_armed(fault):
    s = healthy()
    assert s.plant_fault(0.001, fault)
    assert s.fault and s.fault_reason == fault
    assert fault.partition(': ')[0] in S.FAULTS
    # latched: no enable until re-armed, though the inputs stay fresh and in bounds
    s.joint_state(0.002, T0 + 0.002, [math.pi, 0.0])
    s.controller_state(0.002, S.MODE_BALANCE, [math.pi, 0.0, 0.0, 0.0])
    assert not s.check(0.003) and not enables(s, 0.003)
    assert S.FAULT_LATCHED in s.active_conditions(0.003)
    # the plant reports its latched fault on every status: one fault, counted once
    assert not s.plant_fault(0.004, fault) and s.fault_reason == fault
    assert s.faults_total == 1


def test_plant_fault_without_detail_latches_the_bare_reason():
    s = healthy()
    assert s.plant_fault(0.001, S.BAD_COMMAND_STAMP)
    assert s.fault_reason == S.BAD_COMMAND_STAMP


def test_plant_fault_does_not_latch_while_disarmed():
    s = healthy()
    s.disarm()
    assert not s.plant_fault(0.001, 'effort_limit: |9| N*m > 5')
    assert not s.fault and s.fault_reason == '' and s.faults_total == 0
    assert S.EFFORT_LIMIT in s.active_conditions(0.001)   # seen, for status
    s.arm()
    assert not s.fault and enables(s, 0.002)


def test_a_new_arming_clears_a_plant_fault_and_faults_total_counts_each():
    s = healthy()
    assert s.plant_fault(0.001, 'nonfinite_command: inf')
    assert s.faults_total == 1
    msg = s.arm()
    assert 'cleared fault: nonfinite_command: inf' in msg
    assert not s.fault and s.fault_reason == '' and enables(s, 0.002)
    assert s.plant_fault(0.003, 'effort_limit: |-6| N*m > 5')
    assert s.fault_reason == 'effort_limit: |-6| N*m > 5' and not enables(s, 0.003)
    assert s.faults_total == 2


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
    assert not s.check(0.049) and enables(s, 0.049)
    assert not s.check(0.051)            # first sighting: suspect only
    assert not enables(s, 0.052)         # but no enable
    assert s.check(0.056)                # confirmed
    assert s.fault and (s.fault_reason.startswith(S.STALE_JOINT_STATES)
                        or s.fault_reason.startswith(S.STALE_CONTROLLER_STATE))


def test_stale_controller_state_alone():
    s = healthy(now=0.0)
    for k in range(1, 20):  # joint states keep coming, controller state stops
        t = 0.005 * k
        s.joint_state(t, T0 + t, [math.pi, 0.0])
        s.check(t)
    assert s.fault and s.fault_reason.startswith(S.STALE_CONTROLLER_STATE)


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
    assert not enables(s, 0.6) and not s.fault   # stale: no enable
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


def _enabled_after_step_back(arm_after_step):
    """Milliseconds enabled in the 2 s after the clock stepped back 100 s, with no new
    joint sample or controller state (the watchdog checks every 5 ms)."""
    s = healthy(now=100.0)
    assert not s.check(100.001) and enables(s, 100.001)
    if arm_after_step:
        s.disarm()
    enabled = 0
    for k in range(2000):
        now = 0.001 * k
        if k == 1 and arm_after_step:
            s.arm()
        if k % 5 == 0:
            s.check(now)
        enabled += enables(s, now)
    return s, enabled


def test_after_a_clock_step_backwards_the_enable_never_stays_without_new_samples():
    s, enabled = _enabled_after_step_back(arm_after_step=False)
    assert enabled == 0 and s.fault_reason.startswith(S.CLOCK_BACKWARDS)
    # disarmed across the step: no latch, but ages continue, so the dead stream goes stale
    s, enabled = _enabled_after_step_back(arm_after_step=True)
    assert enabled <= 50 and s.fault_reason.startswith(S.STALE_JOINT_STATES)
    assert not s.fresh(-1.0)   # before the newest time seen: never fresh


@pytest.mark.parametrize('position', [[math.pi + 1.5, 0.0], [math.nan, 0.0]])
def test_arm_relatches_a_standing_condition(position):
    s = healthy()
    s.disarm()
    assert not s.joint_state(0.002, T0 + 0.002, position)   # disarmed: no latch
    msg = s.arm()
    assert s.fault and 'fault again' in msg
    assert not enables(s, 0.003)
    # a latched fault, re-armed while the condition stands, latches again too
    s = healthy()
    assert s.joint_state(0.002, T0 + 0.002, position)
    s.arm()
    assert s.fault and not enables(s, 0.003)
    assert s.faults_total == 2


@pytest.mark.parametrize('x_setpoint', [[math.nan, 0, 0, 0], [math.inf, 0, 0, 0], []])
def test_nonfinite_setpoint_in_balance_latches(x_setpoint):
    s = healthy()
    assert s.controller_state(0.001, S.MODE_BALANCE, x_setpoint)
    assert s.fault_reason.startswith(S.OUT_OF_BOUNDS) and 'non-finite setpoint' in s.fault_reason
    assert not enables(s, 0.002)
    s = healthy()
    assert not s.controller_state(0.001, 1, x_setpoint)   # swingup: no bound to check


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
