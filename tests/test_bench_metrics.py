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


def test_soak_puts_each_gap_over_the_limit_down_to_the_machine_the_sim_or_the_graph():
    from pendubot_tools.bench import soak

    # 25 Hz status rows, period 2 ms (limit 4 ms): gaps of 7 ms reported at 12.0, 13.0, 14.0 s
    plant = [(10.0 + 0.04 * k, 0, 0.007 if k in (50, 75, 100) else 0.0024, 0)
             for k in range(200)]
    stalls = [(11.99, 0.0035), (13.5, 0.009),  # inside the first gap; far from any gap
              (12.99, 0.001)]                  # inside the second, shorter than its 3 ms excess
    sim_late = [(13.6, 0.0032)]   # the sim's report for the second before 13.6 s
    a = soak.attribute(plant, 11.0, 18.0, 0.002, stalls, sim_late)
    assert a["gaps_over_limit"] == 3
    assert a["gap_causes"] == {"machine": 1, "sim": 1, "graph": 1}
    assert abs(a["probe_worst_ms"] - 9.0) < 1e-9 and a["probe_stalls_over_1ms"] == 3
    assert abs(a["sim_tick_late_max_ms"] - 3.2) < 1e-9
    # outside [t0, t1] nothing counts
    assert soak.attribute(plant, 14.5, 18.0, 0.002, stalls, sim_late)["gaps_over_limit"] == 0
    # no probe: nothing is put down to the machine, and no floor is reported
    b = soak.attribute(plant, 11.0, 18.0, 0.002, None, sim_late)
    assert b["gap_causes"] == {"machine": 0, "sim": 1, "graph": 2} and "probe_worst_ms" not in b
    assert a["machine_storms"] == 0 == b["machine_storms"]


def test_soak_puts_a_gap_inside_a_storm_of_short_stalls_down_to_the_machine():
    """A vCPU run in slices: one CPU's probe wakes 1.4 ms late again and again inside a
    7 ms gap (excess 3 ms), no single stall as long. Summed on that CPU they account for it;
    the same stalls spread over two CPUs, each CPU's sum short of the excess, do not."""
    from pendubot_tools.bench import soak

    plant = [(10.0 + 0.04 * k, 0, 0.007 if k == 50 else 0.0024, 0) for k in range(100)]
    storm = [(11.97 + 0.002 * i, 0.0014) for i in range(3)]
    a = soak.attribute(plant, 11.0, 13.5, 0.002, storm, [], by_cpu={0: storm, 1: []})
    assert a["gap_causes"] == {"machine": 1, "sim": 0, "graph": 0} and a["machine_storms"] == 1
    split = {0: storm[:2], 1: storm[2:]}   # 2.8 ms and 1.4 ms: neither is 3 ms
    b = soak.attribute(plant, 11.0, 13.5, 0.002, storm, [], by_cpu=split)
    assert b["gap_causes"] == {"machine": 0, "sim": 0, "graph": 1} and b["machine_storms"] == 0
    # without each CPU's stalls only a single long stall counts
    c = soak.attribute(plant, 11.0, 13.5, 0.002, storm, [])
    assert c["gap_causes"]["graph"] == 1


def test_jitter_probe_reports_its_late_wakeups_and_bins_every_one():
    import io

    from pendubot_tools.bench import jitter

    out = io.StringIO()
    s = jitter.probe(period=0.002, duration=0.3, threshold=0.0, out=out)  # every wake-up
    stalls, summary = jitter.read(out.getvalue().splitlines())
    assert summary == s and 0 < s["wakeups"] <= 150
    assert sum(s["bins"].values()) == s["wakeups"] == len(stalls)
    assert max(late for _, late in stalls) == s["worst_s"]
    stalls, summary = jitter.read(['{"t": 5.0, "late": 0.002}', "noise",
                                   '{"summary": true, "wakeups": 3, "worst_s": 0.002}'])
    assert stalls == [(5.0, 0.002)] and summary["wakeups"] == 3


def test_jitter_merges_the_cpus_probes():
    from pendubot_tools.bench import jitter

    def summary(cpu, worst, bins):
        labels = [jitter.bin_label(i) for i in range(len(jitter.BINS_MS) + 1)]
        return {"summary": True, "seconds": 10.0 + cpu, "period_s": 0.001,
                "wakeups": sum(bins), "worst_s": worst, "worst_at_s": 3.0 + cpu, "cpu": cpu,
                "bins": dict(zip(labels, bins))}

    a = summary(0, 0.0021, [900, 50, 20, 10, 15, 5, 0])   # 20 wake-ups >= 1 ms, worst 2.1
    b = summary(1, 0.0052, [950, 30, 10, 5, 3, 1, 1])     # 5 >= 1 ms, worst 5.2 ms
    m = jitter.merge([a, b])
    assert m["wakeups"] == 2000 and m["bins"]["<0.1ms"] == 1850 and m["bins"][">=4ms"] == 1
    assert m["worst_s"] == 0.0052 and m["worst_cpu"] == 1 and m["worst_at_s"] == 4.0
    assert [(c["cpu"], c["over_1ms"]) for c in m["per_cpu"]] == [(0, 20), (1, 5)]
    assert jitter.over(a["bins"], 2.0) == 5 and jitter.over(b["bins"], 0.5) == 10
    assert "CPU 1: worst 5.20 ms" in jitter.table(m)


@pytest.mark.process
def test_jitter_probes_one_pinned_to_each_cpu():
    """bench jitter's probes: a child process per CPU, each pinned to its own (its summary's
    affinity is that CPU alone), their late wake-ups merged in time order."""
    import subprocess

    from pendubot_tools.bench import jitter

    on = jitter.cpus()
    p = jitter.Probe(priority=0, period=0.002, duration=0.3, threshold=0.0)  # every wake-up
    p.wait()
    assert p.summary is not None, p.error
    assert [c["cpu"] for c in p.summary["per_cpu"]] == on
    assert p.summary["wakeups"] == len(p.stalls) > 50 * len(on)
    assert [t for t, _ in p.stalls] == sorted(t for t, _ in p.stalls)
    for c in on:
        r = subprocess.run(jitter.command(0, 0.002, 0.1, 1.0, cpu=c), capture_output=True,
                           text=True, timeout=60)
        stalls, s = jitter.read(r.stdout.splitlines())
        assert s["affinity"] == [c] and s["cpu"] == c and stalls == []
