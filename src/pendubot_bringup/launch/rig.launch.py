"""The pendubot rig on a stock ROS 2 install: the driver on the board's serial device in
place of the simulator, with the supervisor and controller that ``pendubot up --device``
starts (``pendubot_bringup.graph_spec``); ``autostart:=true`` runs its start-up sequence
(arm, swing-up), off by default on a real arm.

    ros2 launch pendubot_bringup rig.launch.py device:=/dev/ttyACM0 plant:=kourtikakis2014
    ros2 launch pendubot_bringup rig.launch.py device:=/dev/serial/by-id/usb-rig2 namespace:=rig2

Arguments: ``ros2 launch pendubot_bringup rig.launch.py --show-args``.
"""
from pendubot_bringup.launch_actions import launch_description


def generate_launch_description():
    return launch_description(rig=True)
