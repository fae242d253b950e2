"""The simulated pendubot on a stock ROS 2 install: the graph ``pendubot up`` starts
(``pendubot_bringup.graph_spec``: sim, supervisor, controller, the same executables and
config files), and with ``autostart`` its start-up sequence (reset, arm, swing-up).

    ros2 launch pendubot_bringup sim.launch.py plant:=quanser_mck target:=top
    ros2 launch pendubot_bringup sim.launch.py namespace:=rig1 record:=runs/rig1 autostart:=false

Arguments: ``ros2 launch pendubot_bringup sim.launch.py --show-args``.
"""
from pendubot_bringup.launch_actions import launch_description


def generate_launch_description():
    return launch_description(rig=False)
