"""Timed commands (controller ``command_latency``, EffortCommand ``act_delay``): the input
answering a sample acts a fixed time after the sample's stamp, whatever the transport and
the scheduling did in between (docs/controller.md 'Timed commands'; the gate's side:
tests/test_torque_gate.py)."""
import pytest

from pendubot_control import PendubotController
from pendubot_control.parameters import ControllerConfig
from pendubot_model import load_plant
from pendubot_tools.bench import timing

Q_HANG = (0.0, 0.0)


def controller(rig, **cfg):
    return PendubotController(load_plant(rig), ControllerConfig.for_plant(rig, cfg))


def test_without_a_latency_the_input_acts_input_delay_after_the_step():
    c = controller('block1996_energy')
    r = c.step(1.0, Q_HANG, t_now=1.003)
    assert r.t_act == 1.003 + c.config.input_delay


def test_with_a_latency_a_step_on_time_predicts_to_stamp_plus_latency():
    # block1996_energy: 200 Hz samples, rate 500: the fill-in steps of the sample period
    # keep their offsets after the sample's own input
    c = controller('block1996_energy', command_latency=0.008)
    r = c.step(1.0, Q_HANG, t_now=1.0025)
    assert r.t_act == pytest.approx(1.008, abs=1e-12)
    r2 = c.step(1.0, Q_HANG, t_now=1.0025 + 0.002)        # the same sample, planned ahead
    assert r2.t_act == pytest.approx(1.010, abs=1e-12)
    # the next sample, answered late: its input cannot act before the step + input_delay
    r3 = c.step(1.005, Q_HANG, t_now=1.0125)
    assert r3.t_act == pytest.approx(1.0125 + c.config.input_delay, abs=1e-12)


def test_command_latency_is_range_checked():
    with pytest.raises(ValueError, match='command_latency'):
        ControllerConfig.for_plant('block1996_energy', {'command_latency': 0.06})


def test_timed_commands_make_the_pfl_shot_on_kourtikakis2014_robust_to_the_graphs_timing():
    # the aimed PFL shot is sensitive to the step's timing on this rig: under the graph's
    # timing (transport 0.5-3 ms each way, 1 ms mean scheduling jitter, 1 % of samples
    # dropped) it passed 17 of 32 runs acting on arrival and 31 of 32 with the input 8 ms
    # after its sample (bench timing --plants kourtikakis2014 --rates 500
    # --set swingup_method=pfl --set command_latency=0.008 --runs 32)
    cfg = {'swingup_method': 'pfl', 'command_latency': 0.008}
    runs = [timing.one('kourtikakis2014', 500.0, seed, config=cfg) for seed in range(12)]
    passed = sum(r['ok'] for r in runs)
    assert passed >= 10, runs
