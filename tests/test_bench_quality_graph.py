"""`bench quality`'s ROS row: the sim and controller nodes as processes, recorded by
ros_probe; the record holds the whole trial from the switch to swing-up."""
import itertools
import json
import math

import pytest

pytest.importorskip('rclpy')

from pendubot_tools.bench import quality  # noqa: E402

# Block's rig: 200 Hz joint_states (the 1250 Hz kourtikakis2014 graph is CPU-bound on 2 cores,
# and its swing-up after a missed first pass can take seconds); its swing-up is caught at
# 0.5-1.4 s in every case of `bench timing`, and the window leaves room for a late catch
RIG, T = 'block1996_energy', 4.0


def test_the_ros_row_records_the_trial_from_its_start(ros_env, tmp_path):
    # the controller starts idle and the recorder starts the trial once it hears it: before,
    # a controller/state discovered late cut the swing-up off (a row began in balance, with
    # a swing-up and settle time of 0 s)
    ros = quality.ros(RIG, 'top', T=T, log_dir=str(tmp_path))
    assert 'error' not in ros, ros
    pure = quality.pure(RIG, 'top', T=T)
    assert ros['_first_mode'] == 'swingup' and ros['_final_mode'] == 'balance', ros
    # the first recorded state is the arm still below horizontal: the swing-up takes it there
    # in ~0.15 s from hanging down, the trial's start is in the record
    cs = json.load(open(tmp_path / f'rec_{RIG}_top.json'))['controller_state']
    cs = list(itertools.dropwhile(lambda c: c[1] == 'idle', cs))  # as quality.ros does
    q1, q2 = cs[0][2], cs[0][3]
    assert abs(math.remainder(q1, 2 * math.pi)) < math.pi / 2 and abs(q2) < math.pi / 2, cs[0]
    assert cs[-1][0] - cs[0][0] > T                      # and the record spans the window
    # a record cut off at its start is short of the swing-up (0.64 s pure, caught on the first
    # pass); a later pass in the graph's timing only makes it longer
    assert ros['swingup_time'] > pure['swingup_time'] - 0.15, (ros, pure)
    assert ros['swingup_time'] > 0.2
