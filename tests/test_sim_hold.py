"""The sim node's zero-order hold is causal: a command acts from the first integration step
that starts at or after its arrival, also when the sim integrates late steps in a catch-up
burst (before, it acted from the step being integrated, up to a step before it arrived)."""
import time

import pytest

rclpy = pytest.importorskip("rclpy")


def test_command_acts_from_the_first_step_after_its_arrival(ros_env):
    from pendubot_msgs.msg import EffortCommand
    from pendubot_sim.sim_node import SimNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = SimNode(context=ctx, parameter_overrides=[
            rclpy.parameter.Parameter("plant", value="block1996_energy")])
        h = node.h
        # the sim is 10.2 steps behind wall time (a late tick): the command arrives at sim
        # time ~10.2 h while the steps from 0 are still to be integrated
        node.t0_mono = time.monotonic() - 10.2 * h
        msg = EffortCommand()
        msg.effort = 1.0
        node._on_command(msg)
        applied = []
        for _ in range(14):
            node._step()
            applied.append(node.u_applied)
        u = 1.0 / node.plant.input_gain
        first = next(i for i, v in enumerate(applied) if v != 0.0)
        assert first == 11, applied          # the step starting at 11 h, not step 0
        assert all(v == pytest.approx(u) for v in applied[first:])
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
