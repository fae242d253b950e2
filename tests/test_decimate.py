"""pendubot_common.decimate: publishing every period of a stream's stamps (pure)."""
from pendubot_common.decimate import StampDecimator


def test_every_period_on_the_stamps_forced_items_and_a_reset():
    d = StampDecimator(0.04)
    stamps = [1000.0 + 0.005 * k for k in range(40)]          # 200 Hz for 0.2 s
    out = [s for s in stamps if d.due(s)]
    assert len(out) == 5 and all(abs(b - a - 0.04) < 1e-9 for a, b in zip(out, out[1:]))
    assert d.due(1000.196, now=True)                          # a change goes out at once
    assert not d.due(1000.2) and d.due(1000.236)              # and the schedule follows it
    assert d.due(5.0)                                         # stamps went back: restart
    assert all(StampDecimator(0.0).due(s) for s in stamps)    # period 0: every one
