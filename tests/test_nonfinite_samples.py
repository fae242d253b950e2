"""A joint sample with a non-finite position (a NaN from a driver, the sim's inject_nan) is
dropped by the controller's observer and counted, never filtered: the estimate and the laws
never see it, and the controller goes on from the next good sample (pendubot_control
Observer.sample, PendubotController.step)."""
import math

import pytest

from pendubot_control import PendubotController
from pendubot_control.parameters import ControllerConfig
from pendubot_model import load_plant

RIG = "block1996_energy"
TS = 0.005  # the rig's 200 Hz samples


def _controller(**extra):
    p = load_plant(RIG)
    return PendubotController(p, ControllerConfig.for_plant(RIG, extra))


def _feed(ctl, t0, n, q):
    """n samples of q from t0, one step each; the results and the next time."""
    out = []
    for k in range(n):
        t = t0 + k * TS
        out.append(ctl.step(t, q, t_now=t + 0.0015))
    return out, t0 + n * TS


@pytest.mark.parametrize("estimator", ["kalman", "fd3", "luenberger"])
def test_a_nan_stream_in_the_swingup_gives_zero_input_then_goes_on(estimator):
    """Hanging, 1.5 s of NaN positions, hanging again: no exception (the swing-up's lift of
    q1 raised on a NaN estimate), input 0 and x_hat nan once the last good sample is more
    than max_prediction back, and from the good samples on a finite estimate at the
    measured angles and the swing-up pumping again."""
    ctl = _controller(estimator=estimator)
    assert ctl.mode == "swingup"
    r, t = _feed(ctl, 0.0, 40, (0.01, 0.0))
    assert all(math.isfinite(s.u) for s in r)
    nan, t = _feed(ctl, t, 300, (math.nan, math.nan))
    assert ctl.observer.rejected == 300
    late = [s for k, s in enumerate(nan) if k * TS > ctl.config.max_prediction + TS]
    assert late and all(s.u == 0.0 and all(math.isnan(v) for v in s.x_hat) for s in late)
    back, t = _feed(ctl, t, 40, (0.02, -0.01))
    assert all(math.isfinite(v) for s in back for v in s.x_hat)
    # the first good sample starts the estimator as a new one does: no velocity from
    # across the gap
    fresh = _controller(estimator=estimator).step(t - 40 * TS, (0.02, -0.01),
                                                  t_now=t - 40 * TS + 0.0015)
    assert back[0].x_hat == pytest.approx(fresh.x_hat, abs=1e-3), (back[0], fresh)
    assert any(s.u != 0.0 for s in back) and ctl.mode == "swingup"


def test_a_dropped_sample_in_balance_is_bridged_by_the_prediction():
    """Two NaN samples in balance (10 ms, under max_prediction): the estimate is predicted
    from the last good sample, the input stays the balance law's (finite, not zeroed), and
    the estimator goes on without a restart."""
    ctl = _controller(start_mode="balance")
    x_sp = ctl.setpoint[0]
    q = (x_sp[0] + 0.01, x_sp[1] - 0.01)
    r, t = _feed(ctl, 0.0, 100, q)
    nan, t = _feed(ctl, t, 2, (math.nan, 0.0))
    assert ctl.observer.rejected == 2 and ctl.mode == "balance"
    assert all(math.isfinite(s.u) and s.u != 0.0 for s in nan)
    assert all(math.isfinite(v) for s in nan for v in s.x_hat)
    back, t = _feed(ctl, t, 5, q)
    assert back[-1].u == pytest.approx(r[-1].u, rel=0.2, abs=0.05)


def test_a_nan_velocity_is_dropped_with_the_measured_estimator():
    ctl = _controller(estimator="measured")
    ctl.step(0.0, (0.0, 0.0), dq=(0.0, 0.0))
    ctl.step(TS, (0.0, 0.0), dq=(math.inf, 0.0))
    assert ctl.observer.rejected == 1
