"""The simulated plant's timing rules (pendubot_model.plant_stepper), pure: causal pickup,
catch-up, command timeout, saturation, the samples and their applied input, and the one
encoder quantiser (pendubot_model.encoder) with its tie rule."""
import math

import pytest

from pendubot_model import Integrator, TorqueGate, load_plant
from pendubot_model.encoder import TWO_PI, encoder_count, quantise
from pendubot_model.plant_stepper import HeldCommand, PlantStepper
from pendubot_model.torque_gate import Enable

H = 0.001
EPOCH = 100.0   # sample stamps are EPOCH + t: a command stamped EPOCH answers the first


@pytest.fixture(scope='module')
def plant():
    return load_plant('block1996_energy')


def open_stepper(plant, timeout=0.012, **kw):
    """A stepper behind a gate without the enable (a bench's sim), fed N*m."""
    return PlantStepper(plant, H, TorqueGate(timeout, require_enable=False), epoch=EPOCH, **kw)


def run_steps(s, steps, sample=False):
    """Begin and integrate `steps` steps; the input of each."""
    inputs = []
    for _ in range(steps):
        s.begin_step(sample)
        inputs.append(s.u_applied)
        s.integrate()
    return inputs


def test_a_command_acts_from_the_first_step_that_starts_at_or_after_its_arrival(plant):
    s = open_stepper(plant)
    nm = 1.0
    s.command(2.5 * H, nm, EPOCH)        # between the starts of steps 2 and 3
    u = run_steps(s, 5)
    assert u[:3] == [0.0, 0.0, 0.0] and u[3] == pytest.approx(nm / plant.input_gain), u
    s = open_stepper(plant)
    s.command(3 * H, nm, EPOCH)          # exactly at the start of step 3 (float sums of delays)
    u = run_steps(s, 5)
    assert u[2] == 0.0 and u[3] != 0.0, u


def test_the_queue_is_fifo_an_event_never_overtakes_the_one_before(plant):
    s = PlantStepper(plant, H, HeldCommand(), input_gain=1.0)
    assert s.command(4.2 * H, 1.0) == 4.2 * H
    assert s.command(1.0 * H, 2.0) == 4.2 * H    # arrived earlier, queued later: waits
    u = run_steps(s, 6)
    assert u == [0.0] * 5 + [2.0], u              # both taken at step 5; the newest holds


def test_catch_up_burst_applies_nothing_before_its_arrival(plant):
    """The caller is 10.2 steps behind: the enable and the command arrive at 10.2 h while
    the steps from 0 are still to be integrated; a burst of 16 steps gives them to the steps
    from 11 on, never to the late ones."""
    s = PlantStepper(plant, H, TorqueGate(0.012), sample_every=5, epoch=EPOCH)
    s.begin_step(True)
    assert s.steps_due(10.2 * H) == 10
    s.enable(10.2 * H, Enable(enabled=True, lease=1.0, effort_limit=5.0))
    s.command(10.2 * H, 1.0, EPOCH)               # answers the sample at 0
    assert s.steps_due(16.5 * H) == 16
    inputs, samples = [], []
    for _ in range(16):
        inputs.append(s.u_applied)
        s.integrate()
        smp = s.begin_step(s.sample_due)
        if smp is not None:
            samples.append((s.n, smp.effort))
    inputs.append(s.u_applied)
    assert s.gate.fault == ''
    first = next(i for i, v in enumerate(inputs) if v != 0.0)
    assert first == 11, inputs
    assert [n for n, _ in samples] == [5, 10, 15]
    assert samples[0][1] == samples[1][1] == 0.0 and samples[2][1] == pytest.approx(1.0)


def test_the_command_times_out_in_plant_time(plant):
    s = open_stepper(plant, timeout=0.012)
    s.command(0.0, 1.0, EPOCH)
    u = run_steps(s, 20)
    on = [v != 0.0 for v in u]
    assert on == [True] * 13 + [False] * 7, u     # age <= 12 ms: steps 0..12
    assert s.gate.timeouts == 1


def test_saturation_and_the_reported_effort(plant):
    s = open_stepper(plant, sample_every=2)
    s.command(0.0, 100.0, EPOCH)                    # N*m, far beyond u_max
    smp = s.begin_step(True)
    assert s.u_applied == plant.u_max
    assert smp.effort == plant.u_max * plant.input_gain
    x0 = s.x
    s.integrate()
    assert s.x == Integrator(plant).step(x0, plant.u_max, H)
    # a torque given to integrate() (an actuator model after the clamp) is not clamped
    y0 = s.x
    s.begin_step(False)
    s.integrate(3.0 * plant.u_max)
    assert s.x == Integrator(plant.replace(u_max=math.inf)).step(y0, 3.0 * plant.u_max, H)


def test_a_sample_carries_the_input_from_it_on_and_u_applied_before_begin_the_one_up_to_it(
        plant):
    s = PlantStepper(plant, H, HeldCommand(), sample_every=5, input_gain=1.0)
    run_steps(s, 5)
    s.command(4.5 * H, 2.0)
    before = s.u_applied                          # what the pure loop's sample carries
    smp = s.begin_step(True)                      # what the sim node's sample carries
    assert (before, s.picked, smp.effort) == (0.0, 1, 2.0)
    assert smp.t == s.t == 5 * H


def test_samples_are_encoder_quantised_and_the_gate_checks_them(plant):
    s = PlantStepper(plant, H, TorqueGate(0.012), x0=(0.3, -1.2, 0.5, -0.25))
    smp = s.begin_step(True)
    cpr = plant.counts_per_rev
    assert smp.position == (quantise(0.3, cpr[0]), quantise(-1.2, cpr[1]))
    assert smp.position != (0.3, -1.2) and smp.velocity == (0.5, -0.25)
    assert s.gate.sample_stamp == smp.stamp == s.epoch + s.t
    exact = PlantStepper(plant, H, HeldCommand(), x0=(0.3, -1.2, 0.0, 0.0), quantised=False)
    assert exact.measure()[0] == (0.3, -1.2)
    # a sensor fault: NaN positions, which the open gate latches
    s.enable(s.t, Enable(enabled=True, lease=1.0))
    s.nan_positions = True
    s.integrate()
    smp = s.begin_step(True)
    assert all(math.isnan(v) for v in smp.position)
    assert s.gate.fault.startswith('nonfinite_joint_states')


def test_reset_drops_queued_commands_and_the_one_in_force_not_enables(plant):
    s = PlantStepper(plant, H, TorqueGate(0.012), epoch=EPOCH)
    s.enable(0.0, Enable(enabled=True, lease=1.0))
    s.command(0.0, 1.0, EPOCH)
    s.begin_step(True)
    assert s.u_applied != 0.0
    s.integrate()
    s.command(1.5 * H, 2.0, EPOCH)
    s.enable(1.5 * H, Enable(enabled=True, lease=2.0))
    s.reset((0.1, 0.0, 0.0, 0.0))
    assert s.x == (0.1, 0.0, 0.0, 0.0)
    u = run_steps(s, 3)
    assert u == [0.0, 0.0, 0.0]
    assert s.gate.lease_until == pytest.approx(1.5 * H + 2.0)   # the queued enable stayed


def test_on_command_hears_each_command_as_it_is_taken_up(plant):
    s = open_stepper(plant)
    heard = []
    s.on_command = heard.append
    s.command(0.4 * H, 1.0, EPOCH)
    s.command(0.7 * H, 1.0, EPOCH)
    s.begin_step(False)
    assert heard == []
    s.integrate()
    s.begin_step(False)
    assert heard == [0.4 * H, 0.7 * H] and s.picked == 2


def test_skip_pauses_the_physics(plant):
    s = PlantStepper(plant, H, HeldCommand(), x0=(0.2, 0.0, 0.0, 0.0))
    s.skip(7)
    assert (s.n, s.t, s.x) == (7, 7 * H, (0.2, 0.0, 0.0, 0.0))
    assert s.steps_due(7 * H) == 0 and s.steps_due(9.99 * H) == 2


def test_the_quantiser_rounds_half_counts_up():
    cpr = 4096
    step = TWO_PI / cpr
    for m, want in ((0.5, 1), (2.5, 3), (-0.5, 0), (-1.5, -1), (0.49, 0), (-0.51, -1)):
        q = m * step
        assert q / step == m                      # an exact tie (or not) to the last bit
        assert encoder_count(q, cpr) == want, m
        assert quantise(q, cpr) == want * step
    # the start poses are whole counts
    assert [encoder_count(q, c) for q, c in ((math.pi, 4096), (-math.pi / 2, 8000),
                                             (math.pi, 4000))] == [2048, -2000, 2000]


def test_counts_are_the_one_rule_everywhere():
    """The virtual Arduino's counts and the protocol's emulator-side conversion use it."""
    from pendubot_driver import protocol as P
    from pendubot_sim.virtual_arduino import Device
    p = load_plant('block1996_energy')
    cpr = 4096
    half = 0.5 * TWO_PI / cpr
    assert P.rad_to_counts(half, cpr) == 1 and P.rad_to_counts(-half, cpr) == 0
    d = Device(p, kt=1.0, ka=1.0, cpr=(cpr, cpr), sign=(1, -1), x0=(0.0, 0.0, 0.0, 0.0))
    d.x = (5 * half, 5 * half, 0.0, 0.0)
    assert d.counts() == (3, encoder_count(-5 * half, cpr)) == (3, -2)
