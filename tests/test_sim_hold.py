"""The sim node's zero-order hold is causal: a command acts from the first integration step
that starts at or after its arrival, also when the sim integrates late steps in a catch-up
burst (before, it acted from the step being integrated, up to a step before it arrived)."""
import math
import time

import pytest

rclpy = pytest.importorskip("rclpy")


def test_command_acts_from_the_first_step_after_its_arrival(ros_env):
    from pendubot_msgs.msg import EffortCommand, TorqueEnable
    from pendubot_sim.sim_node import SimNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = SimNode(context=ctx, parameter_overrides=[
            rclpy.parameter.Parameter("plant", value="block1996_energy")])
        h, every = node.h, node.pub_every
        assert every > 1  # samples are published between integration steps
        inputs, samples = [], []   # the input each step is integrated with; published samples
        plant_sim = node.plant_sim
        integ = plant_sim.integ

        class Recording:
            def step(self, x, u, dt):
                inputs.append(u)
                return integ.step(x, u, dt)
        plant_sim.integ = Recording()
        publish = node.js_pub.publish
        node.js_pub.publish = lambda m: (samples.append((plant_sim.n, m.effort[0])), publish(m))[1]

        # the sim is 10.2 steps behind wall time (a late tick): the enable and the command
        # arrive at sim time ~10.2 h while the steps from 0 are still to be integrated
        node.t0_mono = time.monotonic() - 10.2 * h
        node.io._enable(TorqueEnable(            # through the sim's supervisor/enable input
            enabled=True, lease=1.0, effort_limit=5.0, max_command_age=0.05, arm_id=1,
            q1_setpoint=math.nan, max_balance_error=1.0))
        msg = EffortCommand()
        msg.effort = 1.0
        first_sample = node.epoch  # stamp of the sample at t = 0, the one it answers
        msg.header.stamp.sec = int(first_sample)
        msg.header.stamp.nanosec = int(round((first_sample % 1) * 1e9)) % 1_000_000_000
        node._on_command(msg)
        # one tick integrates the catch-up burst: 16 steps, from 0 to 16 h
        node.t0_mono = time.monotonic() - 16.5 * h
        node._tick()
        assert plant_sim.n == 16, plant_sim.n
        assert node.gate.fault == '', node.gate.fault
        u = 1.0 / node.plant.input_gain
        first = next((i for i, v in enumerate(inputs) if v != 0.0), None)
        assert first == 11, inputs           # the step starting at 11 h, not step 0 or 10
        assert all(v == pytest.approx(u) for v in inputs[first:]), inputs
        # each sample goes out right after it is integrated, with the effort applied from it
        # on: zero up to the one at 10 h, the command from the next (15 h)
        assert [n for n, _ in samples] == list(range(every, 17, every)), samples  # (0: at start)
        assert all(e == 0.0 for n, e in samples if n <= 10), samples
        assert all(e == pytest.approx(1.0) for n, e in samples if n > 11), samples
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
