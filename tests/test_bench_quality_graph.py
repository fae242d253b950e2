"""`bench quality`'s ROS row: the sim and controller nodes as processes, recorded by
ros_probe; the record holds the whole trial from the switch to swing-up."""
import pytest

pytest.importorskip('rclpy')

from pendubot_bringup.bench import quality  # noqa: E402


def test_the_ros_row_records_the_trial_from_its_start(ros_env, tmp_path):
    # the controller starts idle and the recorder starts the trial once it hears it: before,
    # a controller/state discovered late cut the swing-up off (a row began in balance, with
    # a swing-up and settle time of 0 s)
    ros = quality.ros('kourtikakis2014', 'top', T=3.0, log_dir=str(tmp_path))
    assert 'error' not in ros, ros
    pure = quality.pure('kourtikakis2014', 'top', T=3.0)
    assert ros['_first_mode'] == 'swingup' and ros['_final_mode'] == 'balance', ros
    # kourtikakis2014 catches on its first pass, at 0.40-0.56 s in both paths (before, 2 of 3
    # runs of this test failed here: a swing-up time of 0 s, or none in the record)
    assert ros['swingup_time'] == pytest.approx(pure['swingup_time'], abs=0.15), (ros, pure)
    assert ros['swingup_time'] > 0.2
