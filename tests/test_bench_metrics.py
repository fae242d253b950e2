"""Bench metric functions on hand-computed trajectories (pendubot_tools.bench.metrics)."""
import math

import numpy as np
import pytest

from pendubot_tools.bench import metrics as m

T = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
SP = [math.pi, 0.0, 0.0, 0.0]


def traj(q1, q2=None, dq1=None, dq2=None):
    n = len(q1)
    z = [0.0] * n
    return np.array([q1, q2 or z, dq1 or z, dq2 or z]).T


def test_hold_times_last_is_median():
    assert m.hold_times(T) == pytest.approx([0.1] * 5)


def test_swingup_time_requires_staying():
    # in region at 0.1, leaves at 0.2, back from 0.3 to the end -> 0.3
    x = traj([math.pi, math.pi - 0.1, 2.0, math.pi + 0.2, math.pi - 0.3])
    assert m.swingup_time(T, x, SP) == pytest.approx(0.3)
    # wrapped: -pi is the same as pi
    x = traj([0.0, 0.0, -math.pi, -math.pi, math.pi])
    assert m.swingup_time(T, x, SP) == pytest.approx(0.2)
    # not in the region at the end -> None
    x = traj([math.pi, math.pi, math.pi, math.pi, 0.0])
    assert m.swingup_time(T, x, SP) is None


def test_settling_time_uses_velocity():
    x = traj([math.pi] * 5, dq1=[0.0, 0.0, 1.2, 0.4, 0.1])
    assert m.settling_time(T, x, SP) == pytest.approx(0.3)
    # the band is above the balance's quantisation chatter (0.42-0.63 rad/s in the graph)
    x = traj([math.pi] * 5, dq2=[0.0, 0.0, 0.6, 0.4, 0.1])
    assert m.settling_time(T, x, SP) == pytest.approx(0.0)
    assert m.settling_time(T, x, SP, tol_dq=0.5) == pytest.approx(0.3)


def test_effort_metrics_by_hand():
    u = np.array([1.0, -2.0, 0.0, 3.0, 1.0])
    x = traj([0.0, 0.5, 0.25, 0.25, 1.25])
    assert m.max_abs_u(u) == 3.0
    # sum |u_k (q1_{k+1} - q1_k)| = |1*0.5| + |-2*-0.25| + |0*0| + |3*1.0| = 4.0
    assert m.energy_abs_work(x, u) == pytest.approx(4.0)
    # sum |u| dt = (1 + 2 + 0 + 3 + 1) * 0.1
    assert m.integral_abs_u(T, u) == pytest.approx(0.7)
    # sum u^2 dt = (1 + 4 + 0 + 9 + 1) * 0.1
    assert m.integral_u2(T, u) == pytest.approx(1.5)
    # du = [-3, 2, 3, -2]: mean 0, std sqrt((9 + 4 + 9 + 4) / 4)
    assert m.torque_smoothness(u) == pytest.approx(math.sqrt(6.5))


def test_velocity_cost_by_hand():
    x = traj([0.0] * 5, dq1=[1.0, 2.0, 0.0, 0.0, 0.0], dq2=[0.0, 1.0, 0.0, 3.0, 0.0])
    # (1 + 4 + 1 + 0 + 9) * 0.1
    assert m.velocity_cost(T, x) == pytest.approx(1.5)


def test_agreement_and_percentiles():
    assert m.agreement(2.0, 1.0) == pytest.approx(0.5)
    assert m.agreement(None, None) == 0.0
    assert m.agreement(None, 1.0) == 1.0
    p = m.percentiles([1.0, 2.0, 3.0])
    assert p["p50"] == 2.0 and p["max"] == 3.0 and p["n"] == 3
    assert math.isnan(m.percentiles([])["p99"])


def test_the_default_configuration_scores_about_one():
    """SCORE_REFERENCE is the default's figures: a change of the defaults that moves them
    must move the reference too, or the score stops meaning 'against the default'."""
    from pendubot_tools.bench import quality
    row = quality.pure("quanser_mck", "top")
    assert row["score"] == pytest.approx(1.0, abs=0.15), row


def test_soak_counts_over_the_balance_and_fails_on_any_dropout_gap_or_fault():
    from pendubot_tools.bench import soak

    # plant/status rows (wall, samples_starved, command_gap_max, commands_late) at 25 Hz;
    # the controller entered balance at 10 s: counting starts at 11 s
    plant = [(10.0 + 0.04 * k, 7 if k < 40 else 9, 0.006 if k != 60 else 0.012, 0)
             for k in range(1 + 60 * 25)]
    state = [(10.0 + 0.04 * k, "balance", 0.0006, 0.002) for k in range(1 + 60 * 25)]
    fig = soak.analyse(plant, state, 10.0, 0.005)
    assert fig["dropouts"] == 2 and abs(fig["balance_s"] - 59.0) < 0.05
    assert abs(fig["worst_gap_periods"] - 2.4) < 1e-9
    assert abs(fig["compute_max_ms"] - 2.0) < 1e-9 and fig["left_balance"] == 0
    good = {"faults": [], "balanced": True}
    v = soak.verdict(fig, good)
    assert not v["ok"] and "2 torque dropouts" in v["problems"]
    assert "a command gap of 2.4 periods" in v["problems"]
    quiet = [(t, 9, 0.005, 0) for t, *_ in plant]
    assert soak.verdict(soak.analyse(quiet, state, 10.0, 0.005), good)["ok"]
    assert not soak.verdict(soak.analyse(quiet, state, 10.0, 0.005),
                            {"faults": ["stale_joint_states: 0.2 s old"],
                             "balanced": False})["ok"]
    assert soak.analyse(quiet, state, None, 0.005) == {"balance_s": 0.0}
    # the graph stopping: the controller's reports end, the plant's samples go on starved
    stop = plant + [(70.0 + 0.04 * k, 9 + 5 * k, 0.0, 0) for k in range(1, 6)]
    assert soak.analyse(stop, state, 10.0, 0.005)["dropouts"] == 2


def test_soak_counts_gaps_in_the_controllers_periods():
    """A 200 Hz rig's controller (rate 500, trigger sample) answers each sample, with the
    steps of its sample period: its period is the sample's. At 1250 Hz it steps at 500 Hz
    (every 2 or 3 samples)."""
    from pendubot_tools.bench import soak

    assert soak.command_period("block1996_energy") == 0.005
    assert abs(soak.command_period("kourtikakis2014") - 0.002) < 1e-12
