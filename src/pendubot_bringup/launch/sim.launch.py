"""Simulated pendubot graph on a stock ROS 2 install: sim, supervisor, controller with the
same executables and config/*.yaml files that `pendubot up` uses (config/<node>.yaml, then
the plant's overlay config/<node>/<plant>.yaml where there is one).

    ros2 launch pendubot_bringup sim.launch.py plant:=quanser_mck target:=top
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch_ros.actions import Node


def _nodes(context):
    config = os.environ.get('PENDUBOT_CONFIG_DIR') or os.path.join(
        get_package_share_directory('pendubot_bringup'), 'config')
    plant = context.launch_configurations['plant']
    target = context.launch_configurations['target']

    def node(package, executable, extra):
        files = [os.path.join(config, f'{executable}.yaml')]
        overlay = os.path.join(config, executable, f'{plant}.yaml')
        if os.path.isfile(overlay):
            files.append(overlay)
        return Node(package=package, executable=executable, name=executable, output='screen',
                    parameters=files + [{'plant': plant, **extra}])

    return [
        node('pendubot_sim', 'sim', {}),
        node('pendubot_control', 'supervisor', {}),
        node('pendubot_control', 'controller', {'target': target}),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('plant', default_value='block1996_energy'),
        DeclareLaunchArgument('target', default_value='top', choices=['top', 'mid']),
        OpaqueFunction(function=_nodes),
    ])
