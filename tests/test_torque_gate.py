"""The plant side of the command path (pendubot_model.torque_gate), pure: the guarantees the
sim and the driver give, whatever the rest of the graph does."""
import math

import pytest

from pendubot_model import torque_gate as G
from pendubot_model.torque_gate import Enable, TorqueGate

LEASE = 0.1
T0 = 1000.0   # sample stamps: seconds on a plant clock well away from 0


def grant(arm_id=1, **kw):
    return Enable(**{'enabled': True, 'lease': LEASE, 'effort_limit': 5.0,
                     'max_command_age': 0.05, 'arm_id': arm_id, **kw})


def open_gate(t=0.0, **kw):
    g = TorqueGate(command_timeout=0.012)
    g.enable(t, grant(**kw))
    g.sample(t, T0 + t, [math.pi, 0.0])
    return g


def test_nothing_moves_without_an_enable():
    g = TorqueGate(command_timeout=0.012)
    g.sample(0.0, T0, [0.0, 0.0])
    assert g.command(0.001, 1.0, T0) == G.DISABLED
    assert g.effort(0.002) == 0.0 and not g.fault
    assert g.refused[G.DISABLED] == 1


def test_a_fresh_command_acts_until_its_timeout():
    g = open_gate()
    assert g.command(0.001, 1.5, T0) is None
    assert g.effort(0.002) == 1.5
    assert g.effort(0.001 + 0.012) == 1.5
    assert g.effort(0.001 + 0.013) == 0.0       # a dead controller: zero
    assert g.timeouts == 1


def test_the_enable_lapses_without_renewal_and_holds_with_it():
    g = open_gate()
    for k in range(1, 20):                       # renewed every 40 ms: never lapses
        t = 0.04 * k
        g.enable(t, grant())
        g.command(t, 1.0, T0 + t)
        g.sample(t, T0 + t, [math.pi, 0.0])
        assert g.effort(t + 0.001) == 1.0
    t_last = 0.04 * 19
    g.command(t_last + 0.05, 1.0, T0 + t_last + 0.04)
    assert g.effort(t_last + 0.06) == 1.0
    assert g.effort(t_last + LEASE + 0.001) == 0.0   # a dead supervisor: zero
    assert g.lapses == 1 and 'lapsed' in g.closed_reason(t_last + LEASE + 0.001)
    # commands while lapsed are refused; the next enable opens again, with no old command
    assert g.command(t_last + 0.2, 1.0, T0 + t_last + 0.2) == G.DISABLED
    g.enable(t_last + 0.3, grant())
    assert g.effort(t_last + 0.3) == 0.0


def test_a_disable_zeroes_at_once_and_drops_the_command_in_force():
    g = open_gate()
    g.command(0.001, 2.0, T0)
    g.enable(0.002, Enable(enabled=False, lease=LEASE, reason='not armed'))
    assert g.effort(0.003) == 0.0 and g.closed_reason(0.003) == 'not armed'
    g.enable(0.004, grant())
    assert g.effort(0.005) == 0.0   # the old command does not come back


@pytest.mark.parametrize('effort,stamp,reason,says', [
    (math.nan, T0, G.NONFINITE_COMMAND, 'nan'),
    (math.inf, T0, G.NONFINITE_COMMAND, 'inf'),
    (5.01, T0, G.EFFORT_LIMIT, '|5.01| N*m > 5'),
    (-6.0, T0, G.EFFORT_LIMIT, '|-6| N*m > 5'),
    (1.0, None, G.BAD_COMMAND_STAMP, 'unstamped'),
    (1.0, 0.0, G.BAD_COMMAND_STAMP, 'unstamped'),
    (1.0, -1.0, G.BAD_COMMAND_STAMP, 'unstamped'),
    (1.0, math.nan, G.BAD_COMMAND_STAMP, 'unstamped'),
    (1.0, T0 + 0.051, G.BAD_COMMAND_STAMP, 's ahead'),  # answers a sample not yet taken
])
def test_a_bad_command_zeroes_at_once_and_latches_until_a_later_arming(effort, stamp, reason, says):
    g = open_gate()
    assert g.command(0.001, 1.0, T0) is None
    assert g.command(0.002, effort, stamp) == reason
    assert g.effort(0.002) == 0.0 and g.fault.startswith(reason) and says in g.fault
    # latched: good commands are refused, a renewal of the same arming does not clear it
    assert g.command(0.003, 1.0, T0) == G.DISABLED
    g.enable(0.004, grant(arm_id=1))
    assert g.command(0.005, 1.0, T0) == G.DISABLED and g.effort(0.006) == 0.0
    g.enable(0.007, grant(arm_id=2))
    assert not g.fault and g.command(0.008, 1.0, T0) is None and g.effort(0.009) == 1.0


def test_a_late_command_is_refused_and_counted_without_a_latch():
    # a burst: the plant has taken samples up to T0 + 0.2 before the controller's answers
    # to the earlier ones arrive; those answers are late, the answer to the newest is good
    g = open_gate()
    assert g.command(0.001, 1.0, T0) is None and g.effort(0.002) == 1.0
    g.sample(0.003, T0 + 0.2, [0.0, 0.0])
    for k in range(5):
        assert g.command(0.004 + 1e-4 * k, 2.0, T0 + 0.01 * k) == G.STALE_COMMAND
        assert g.effort(0.004 + 1e-4 * k) == 0.0   # the late answer zeroes what was in force
    assert not g.fault and g.open_at(0.005)
    assert g.refused[G.STALE_COMMAND] == 5
    assert g.command(0.006, 3.0, T0 + 0.2) is None and g.effort(0.006) == 3.0
    # younger than max_command_age is on time
    g.sample(0.007, T0 + 0.24, [0.0, 0.0])
    assert g.command(0.007, 1.5, T0 + 0.2) is None


def test_a_command_without_the_enables_token_neither_acts_nor_disturbs():
    """A stray publisher (no token, an old arming's token, a bad one) is refused and
    counted, and the controller's command in force keeps acting: it can neither drive nor
    stop the arm, and it latches nothing, not even with an effort far over the limit."""
    g = open_gate(command_token=0xfeed)
    assert g.command(0.001, 1.0, T0, token=0xfeed) is None and g.effort(0.002) == 1.0
    for k, token in enumerate((0, 0xbeef, 0xfeed + 1)):
        t = 0.003 + 1e-3 * k
        assert g.command(t, 100.0, T0, token=token) == G.FOREIGN_COMMAND
        assert g.command(t, math.nan, None, token=token) == G.FOREIGN_COMMAND
        assert g.effort(t) == 1.0
    assert g.refused[G.FOREIGN_COMMAND] == 6 and not g.fault and g.open_at(0.006)
    assert g.refused[G.EFFORT_LIMIT] == 0 and g.refused[G.NONFINITE_COMMAND] == 0
    assert g.report(0.006)['refused_foreign_command'] == '6'
    # a new arming's token: the old one is foreign from its enable on
    g.enable(0.007, grant(arm_id=2, command_token=0xcafe))
    assert g.command(0.008, 2.0, T0, token=0xfeed) == G.FOREIGN_COMMAND
    assert g.command(0.009, 2.0, T0, token=0xcafe) is None and g.effort(0.009) == 2.0


def test_an_enable_without_a_token_checks_none_and_neither_does_a_gate_without_enables():
    g = open_gate()                               # command_token 0: no check
    assert g.command(0.001, 1.0, T0, token=12345) is None and g.effort(0.001) == 1.0
    g = TorqueGate(command_timeout=0.012, require_enable=False)
    g.sample(0.0, T0, [0.0, 0.0])
    assert g.command(0.001, 1.0, T0, token=7) is None and g.effort(0.001) == 1.0


@pytest.mark.parametrize('ahead', [0.005, 0.04])
def test_a_command_slightly_ahead_of_the_newest_sample_is_fine(ahead):
    # the controller may answer a sample the plant has published but whose successor the
    # gate has not yet been told of: only more than max_command_age ahead is a fault
    g = open_gate()
    assert g.command(0.001, 1.0, T0 + ahead) is None and not g.fault


def test_the_answer_to_the_first_sample_of_sim_time_is_stamped():
    # with /clock the sim's first sample is stamped 0, which ROS also uses for "unset"
    g = TorqueGate(command_timeout=0.012)
    g.enable(0.0, grant())
    g.sample(0.0, 0.0, [0.0, 0.0])
    assert g.command(0.001, 1.0, 0.0) is None and g.effort(0.002) == 1.0
    assert not g.fault
    # the next sample is stamped after 0: its answer is stamped and acts
    g.sample(0.002, 0.002, [0.0, 0.0])
    assert g.command(0.003, 2.0, 0.002) is None and g.effort(0.004) == 2.0


def test_a_bad_sample_latches_while_open():
    g = open_gate()
    g.command(0.001, 1.0, T0)
    assert g.sample(0.005, T0 + 0.005, [math.nan, 0.0]) == G.NONFINITE_JOINT_STATES
    assert g.effort(0.005) == 0.0 and g.fault.startswith(G.NONFINITE_JOINT_STATES)


def test_out_of_bounds_only_while_the_enable_says_balance():
    g = open_gate()
    assert g.sample(0.005, T0 + 0.005, [math.pi + 1.5, 0.0]) is None   # swing-up: no bound
    g.enable(0.006, grant(balance=True, q1_setpoint=math.pi, max_balance_error=1.0))
    assert g.sample(0.007, T0 + 0.007, [math.pi + 0.99, 0.0]) is None
    assert g.sample(0.008, T0 + 0.008, [-math.pi + 0.99, 0.0]) is None  # wrapped: same angle
    assert g.sample(0.009, T0 + 0.009, [math.pi - 1.01, 0.0]) == G.OUT_OF_BOUNDS
    assert g.effort(0.009) == 0.0


def test_a_closed_gate_latches_nothing():
    g = TorqueGate(command_timeout=0.012)
    assert g.sample(0.0, T0, [math.nan, 0.0]) is None
    assert g.command(0.001, math.nan, T0) == G.DISABLED
    assert not g.fault


@pytest.mark.parametrize('bad', [
    dict(lease=math.inf), dict(lease=0.0), dict(lease=math.nan), dict(effort_limit=0.0),
    dict(max_command_age=0.0), dict(max_command_age=math.inf),
    dict(balance=True, q1_setpoint=math.nan, max_balance_error=1.0),
    dict(balance=True, q1_setpoint=math.pi, max_balance_error=math.pi),
])
def test_an_enable_that_cannot_bound_the_plant_closes_the_gate(bad):
    g = open_gate()
    g.command(0.001, 1.0, T0)
    g.enable(0.002, grant(**bad))
    assert g.effort(0.003) == 0.0 and g.command(0.004, 1.0, T0) == G.DISABLED
    assert g.closed_reason(0.004).startswith('enable')


def test_without_a_supervisor_commands_act_and_bad_ones_are_refused_one_by_one():
    g = TorqueGate(command_timeout=0.012, require_enable=False)
    g.sample(0.0, T0, [0.0, 0.0])
    assert g.command(0.001, 1.0, T0) is None and g.effort(0.002) == 1.0
    assert g.command(0.003, math.nan, T0) == G.NONFINITE_COMMAND and g.effort(0.004) == 0.0
    assert not g.fault   # nothing could clear a latch: the next good command acts
    assert g.command(0.005, 1.0, T0) is None and g.effort(0.006) == 1.0


def test_bad_configuration_is_refused():
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            TorqueGate(command_timeout=bad)


def test_report_names_the_state():
    g = open_gate()
    g.command(0.001, 9.0, T0)
    r = g.report(0.002)
    assert r['torque_enabled'] == 'False' and r['gate_closed_reason'].startswith('fault: effort_limit')
    assert r['refused_effort_limit'] == '1'


def test_samples_past_the_command_timeout_count_as_dropouts_and_gaps_are_measured():
    g = open_gate()
    for k in range(4):                      # a command per 5 ms sample: none starved
        t = 0.005 * k
        g.sample(t, T0 + t, [math.pi, 0.0])
        assert g.command(t + 0.001, 0.5, T0 + t) is None
    assert g.starved == 0 and abs(g.take_gap_max() - 0.005) < 1e-12
    assert g.take_gap_max() == 0.0          # reset by the read
    for k in range(4, 9):                   # the controller stalls 25 ms
        t = 0.005 * k
        g.sample(t, T0 + t, [math.pi, 0.0])
    assert g.starved == 3                   # 0.025, 0.030, 0.035 s: past 12 ms
    assert g.command(0.041, 0.5, T0 + 0.040) is None
    assert abs(g.take_gap_max() - (0.041 - 0.016)) < 1e-12
    g.enable(0.05, Enable(enabled=False, lease=LEASE))
    g.sample(0.06, T0 + 0.06, [math.pi, 0.0])  # closed: zero torque, but no dropout
    assert g.starved == 3


def test_a_timed_command_acts_at_its_stamp_plus_act_delay_on_the_receive_clock():
    # receive clock = stamp clock + 0.5 s here: the gate maps stamp + act_delay through its
    # newest sample (received at 0.0, stamped T0)
    g = TorqueGate(command_timeout=0.012)
    g.enable(0.5, grant())
    g.sample(0.5, T0, [math.pi, 0.0])
    assert g.command(0.5015, 1.0, T0) is None            # on arrival
    assert g.effort(0.502) == 1.0
    g.sample(0.505, T0 + 0.005, [math.pi, 0.0])
    # answers the sample at T0 + 0.005, arrives 2 ms after it, acts 8 ms after it
    assert g.command(0.507, 2.0, T0 + 0.005, act_delay=0.008) is None
    assert g.effort(0.508) == 1.0 and g.effort(0.5129) == 1.0   # the one before, meanwhile
    assert g.effort(0.513) == 2.0 and g.effort(0.5185) == 2.0
    # its freshness counts from its arrival (a dead controller: zero 12 ms after it)
    assert g.effort(0.507 + 0.013) == 0.0


def test_a_timed_command_arriving_after_its_time_acts_on_arrival_and_plans_keep_offsets():
    g = open_gate()
    # late: stamp + act_delay already past when it arrives
    assert g.command(0.009, 1.0, T0, act_delay=0.004) is None and g.effort(0.009) == 1.0
    # a plan: effort at T0 + 0.010, the next values 2 ms apart from there
    g.sample(0.010, T0 + 0.010, [math.pi, 0.0])
    assert g.command(0.012, 2.0, T0 + 0.010, (3.0, 4.0), 0.002, act_delay=0.006) is None
    assert [g.effort(t) for t in (0.0155, 0.016, 0.018, 0.020, 0.0215)] == [1.0, 2.0, 3.0, 4.0, 4.0]


def test_a_newer_timed_command_supersedes_the_older_ones_not_yet_acting():
    g = open_gate()
    assert g.command(0.001, 1.0, T0, act_delay=0.008) is None   # pending until 0.008
    assert g.command(0.002, 2.0, T0, act_delay=0.004) is None   # earlier: replaces it
    assert g.command(0.003, 3.0, T0, act_delay=0.006) is None   # after it: queued behind
    assert [g.effort(t) for t in (0.0035, 0.004, 0.0055, 0.006, 0.009)] == [0.0, 2.0, 2.0, 3.0, 3.0]
    # a disable drops what waits too
    assert g.command(0.010, 5.0, T0, act_delay=0.012) is None
    g.enable(0.011, Enable(enabled=False, lease=LEASE))
    g.enable(0.0115, grant())
    assert g.effort(0.0125) == 0.0


@pytest.mark.parametrize('act_delay', [-0.001, 0.051, math.nan, math.inf])
def test_a_bad_act_delay_latches_with_the_reason(act_delay):
    g = open_gate()
    assert g.command(0.001, 1.0, T0) is None
    assert g.command(0.002, 1.0, T0, act_delay=act_delay) == G.BAD_COMMAND_STAMP
    assert g.effort(0.002) == 0.0 and 'act_delay' in g.fault and 'max_command_age' in g.fault
