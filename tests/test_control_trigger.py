"""When the controller steps (pendubot_control.trigger), and the pure closed loop's model of
it (closed_loop.run): decimation on stamps, fill-in between slow samples, the timer mode."""
import math

import pytest

from pendubot_control import closed_loop
from pendubot_control.parameters import ControllerConfig
from pendubot_control import PendubotController
from pendubot_control.trigger import StepTrigger
from pendubot_model import load_plant


def _steps(trig, stamps):
    return [s for s in stamps if trig.sample(s)]


def test_fast_samples_are_decimated_to_the_rate_on_their_stamps():
    """1250 Hz samples at rate 500: every 2nd or 3rd sample steps, 500 per second on average."""
    tr = StepTrigger(500.0, "sample")
    stamps = [k * 0.0008 for k in range(1250 * 2)]
    got = _steps(tr, stamps)
    assert 995 <= len(got) <= 1001
    gaps = {round((b - a) / 0.0008) for a, b in zip(got, got[1:])}
    assert gaps <= {2, 3}
    assert not tr.fill_in


def test_samples_at_the_rate_all_step_and_slow_samples_are_filled_in():
    tr = StepTrigger(200.0, "sample")
    assert _steps(tr, [k * 0.005 for k in range(100)]) == [k * 0.005 for k in range(100)]
    assert not tr.fill_in and tr.fill_offsets() == [] and not tr.timer()
    # 200 Hz samples at rate 500: each sample steps once; with fill_in it plans the steps of
    # the rest of its period, at 2 and 4 ms (the next sample comes at 5 ms)
    for fill_in in (False, True):
        slow = StepTrigger(500.0, "sample", fill_in=fill_in)
        assert len(_steps(slow, [k * 0.005 for k in range(100)])) == 100
        assert slow.fill_in is fill_in and not slow.timer()
        assert slow.fill_offsets() == (pytest.approx([0.002, 0.004]) if fill_in else [])
    # 100 Hz samples: 4 planned steps, all before the next sample
    slower = StepTrigger(500.0, "sample", fill_in=True)
    _steps(slower, [k * 0.01 for k in range(50)])
    assert slower.fill_offsets() == pytest.approx([0.002, 0.004, 0.006, 0.008])
    # samples at the rate are not filled in
    at_rate = StepTrigger(200.0, "sample", fill_in=True)
    assert len(_steps(at_rate, [k * 0.005 for k in range(100)])) == 100
    assert not at_rate.fill_in and at_rate.fill_offsets() == []


def test_gap_and_clock_reset_restart_the_schedule():
    tr = StepTrigger(500.0, "sample")
    _steps(tr, [k * 0.0008 for k in range(100)])
    assert tr.sample(10.0)            # after a 10 s gap: the next sample steps at once
    assert not tr.sample(10.0008)
    assert tr.sample(0.5)             # stamps went back (sim time reset): steps at once


def test_timer_mode_never_steps_on_samples():
    tr = StepTrigger(500.0, "timer")
    assert _steps(tr, [k * 0.001 for k in range(50)]) == []
    assert tr.timer()
    with pytest.raises(ValueError, match="trigger"):
        StepTrigger(500.0, "sometimes")


@pytest.mark.parametrize("trigger", ["sample", "timer"])
def test_closed_loop_step_times_follow_the_trigger(trigger):
    """closed_loop.run steps where the node would: at sample arrivals (+ fill-in) or on the timer."""
    p = load_plant("kourtikakis2014")  # 1250 Hz samples
    c = PendubotController(p, ControllerConfig.for_plant(p.name, {
        "rate": 500.0, "trigger": trigger, "start_mode": "balance"}))
    r = closed_loop.run(p, c, x0=(math.pi, 0.0, 0.0, 0.0), T=1.0, meas_delay=0.0011, input_delay=0.001)
    t = r["t"]
    assert 490 <= len(t) <= 501
    # sample-triggered steps happen exactly at arrivals (k * 0.8 ms + 1.1 ms); timer ticks at
    # k * 2 ms, which never coincide with those (up to float rounding)
    on_arrival = [abs((v - 0.0011) / 0.0008 - round((v - 0.0011) / 0.0008)) < 1e-6 for v in t]
    assert all(on_arrival) if trigger == "sample" else not any(on_arrival[1:])
    assert r["mode"][-1] == "balance"


def test_dropped_samples_and_jitter_are_reproducible_by_seed():
    p = load_plant("block1996_energy")
    runs = []
    for seed in (1, 1, 2):
        c = PendubotController(p, {"rate": 500.0, "start_mode": "balance"})
        runs.append(closed_loop.run(p, c, x0=(math.pi + 0.05, 0.0, 0.0, 0.0), T=0.5, jitter=0.001,
                            drop=0.2, seed=seed))
    assert list(runs[0]["t"]) == list(runs[1]["t"])
    assert list(runs[0]["t"]) != list(runs[2]["t"])
